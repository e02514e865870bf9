"""The command line through a subprocess: success paths and every kind of bad input."""

from __future__ import annotations

import json
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import cadquery as cq
import pytest
from parts import box, l_prism

from facetize.backends import ocp


def facetize(*args: object, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "facetize.cli", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=600,
    )


@pytest.fixture(scope="module")
def step_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("in") / "l_prism.step"
    cq.exporters.export(l_prism(), str(path))
    return path


@pytest.fixture(scope="module")
def stl_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("in") / "box.stl"
    cq.exporters.export(box(), str(path))
    return path


def assert_bad(run: subprocess.CompletedProcess, name: str, fragment: str, out_dir: Path) -> None:
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1, run.stderr
    assert lines[0].startswith("facetize: error: "), lines[0]
    assert name in lines[0] and fragment in lines[0], lines[0]
    assert list(out_dir.iterdir()) == [], "a failed run left files behind"


def test_console_script_is_installed() -> None:
    assert shutil.which("facetize") is not None
    run = subprocess.run(["facetize", "--help"], capture_output=True, text=True)
    assert run.returncode == 0 and "simplify" in run.stdout and "demo" in run.stdout


def test_simplify_writes_step_report_and_picture(step_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "proxy.step"
    run = facetize(
        "simplify",
        step_file,
        "-o",
        out,
        "--report",
        tmp_path / "r.json",
        "--picture",
        tmp_path / "p.png",
        "--resolution",
        "64",
    )
    assert run.returncode == 0, run.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["faces"] == 8 and report["faces_in"] == 8
    assert report["grid_shape"] == [66, 50, 34]  # 40 x 30 x 20 mm at 0.625 mm, +2
    back = ocp.shape_report(ocp.read_shape(out))
    assert back["valid"] and back["faces"] == 8
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "faces out" in run.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.png", "proxy.step", "r.json"]


@pytest.mark.parametrize("suffix", [".stl", ".obj", ".brep"])
def test_simplify_output_formats(stl_file: Path, tmp_path: Path, suffix: str) -> None:
    out = tmp_path / f"proxy{suffix}"
    run = facetize("simplify", stl_file, "-o", out, "--pitch", "1.25", "--quiet")
    assert run.returncode == 0, run.stderr
    assert run.stdout == ""
    assert out.stat().st_size > 0


def test_thickness_option_is_reported(stl_file: Path, tmp_path: Path) -> None:
    run = facetize(
        "simplify",
        stl_file,
        "-o",
        tmp_path / "a.step",
        "--thickness",
        "3/2",
        "--resolution",
        "32",
        "--report",
        tmp_path / "a.json",
        "-q",
    )
    assert run.returncode == 0, run.stderr
    report = json.loads((tmp_path / "a.json").read_text())
    assert report["thickness"] == "3/2" and report["faces"] == 6
    assert report["distance_bound"] >= 2.5 * report["pitch"]


def info_fields(path: Path) -> dict[str, str]:
    run = facetize("info", path)
    assert run.returncode == 0, run.stderr
    return dict(line.split(None, 1) for line in run.stdout.strip().splitlines())


def test_info_describes_step_and_stl(step_file: Path, stl_file: Path) -> None:
    step = info_fields(step_file)
    assert step["kind"] == "brep" and step["faces"] == "8" and step["valid"] == "True"
    assert float(step["volume"]) == pytest.approx(12800)
    stl = info_fields(stl_file)
    assert stl["kind"] == "mesh" and stl["closed"] == "True" and stl["triangles"] == "12"
    assert float(stl["volume"]) == pytest.approx(24000)


def write_binary_stl(path: Path, triangles: list, declared: int | None = None) -> Path:
    data = b"\0" * 80 + struct.pack("<I", len(triangles) if declared is None else declared)
    for tri in triangles:
        data += struct.pack("<12fH", 0, 0, 0, *[c for v in tri for c in v], 0)
    path.write_bytes(data)
    return path


TRIANGLE = [(0, 0, 0), (1, 0, 0), (0, 1, 0)]


BAD_FILE_CASES = [
    "missing",
    "empty",
    "garbage step",
    "truncated stl",
    "unknown extension",
    "no triangles",
    "nan",
]


def bad_inputs(tmp: Path) -> dict[str, tuple[Path, str]]:
    (tmp / "empty.stl").write_bytes(b"")
    (tmp / "garbage.step").write_text("this is not ISO-10303-21\n")
    (tmp / "part.xyz").write_text("1 2 3\n")
    (tmp / "none.stl").write_text("solid none\nendsolid none\n")
    return {
        "missing": (tmp / "missing.step", "no such file"),
        "empty": (tmp / "empty.stl", "empty"),
        "garbage step": (tmp / "garbage.step", "STEP"),
        "truncated stl": (
            write_binary_stl(tmp / "cut.stl", [TRIANGLE] * 3, declared=10),
            "truncated",
        ),
        "unknown extension": (tmp / "part.xyz", "unknown extension"),
        "no triangles": (tmp / "none.stl", "no triangles"),
        "nan": (
            write_binary_stl(tmp / "nan.stl", [[(0, 0, 0), (float("nan"), 0, 0), (0, 1, 0)]]),
            "NaN",
        ),
    }


@pytest.mark.parametrize("case", BAD_FILE_CASES)
def test_bad_input_files(case: str, tmp_path: Path) -> None:
    inputs = tmp_path / "in"
    inputs.mkdir()
    path, fragment = bad_inputs(inputs)[case]
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    run = facetize("simplify", path, "-o", out_dir / "x.step", "--report", out_dir / "x.json")
    assert_bad(run, path.name, fragment, out_dir)


@pytest.mark.parametrize(
    ("options", "fragment"),
    [
        (["--pitch", "0"], "pitch"),
        (["--pitch", "-1"], "pitch"),
        (["--pitch", "nan"], "pitch"),
        (["--pitch", "inf"], "pitch"),
        (["--resolution", "3"], "resolution"),
        (["--resolution", "12.5"], "resolution"),
        (["--pitch", "1", "--resolution", "32"], "not both"),
        (["--thickness", "1/2"], "thickness"),
        (["--thickness", "abc"], "thickness"),
        (["--max-memory", "1MiB"], "use a pitch of at least"),
        (["--max-memory", "lots"], "max-memory"),
    ],
)
def test_bad_options(options: list[str], fragment: str, stl_file: Path, tmp_path: Path) -> None:
    run = facetize("simplify", stl_file, "-o", tmp_path / "x.step", *options)
    assert_bad(run, stl_file.name, fragment, tmp_path)


def test_missing_output_directory(stl_file: Path, tmp_path: Path) -> None:
    run = facetize("simplify", stl_file, "-o", tmp_path / "nowhere" / "x.step")
    assert_bad(run, "x.step", "does not exist", tmp_path)


def test_unknown_output_extension(stl_file: Path, tmp_path: Path) -> None:
    run = facetize("simplify", stl_file, "-o", tmp_path / "x.dwg")
    assert_bad(run, "x.dwg", "unknown output extension", tmp_path)


def test_failure_in_a_late_stage_leaves_nothing(tmp_path: Path) -> None:
    # A sphere segments into far more planes than the arrangement allows: the facet
    # stage fails after voxels and segments were made, and no file may appear.
    inputs = tmp_path / "in"
    inputs.mkdir()
    sphere = inputs / "sphere.step"
    cq.exporters.export(cq.Workplane().sphere(10), str(sphere))
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    run = facetize(
        "simplify",
        sphere,
        "-o",
        out_dir / "s.step",
        "--resolution",
        "48",
        "--report",
        out_dir / "s.json",
    )
    assert_bad(run, "sphere.step", "planes", out_dir)


def test_demo_writes_its_four_files(tmp_path: Path) -> None:
    run = facetize("demo", "-o", tmp_path / "demo", "--resolution", "64", "-q")
    assert run.returncode == 0, run.stderr
    names = sorted(p.name for p in (tmp_path / "demo").iterdir())
    assert names == ["demo-facets.step", "demo-input.step", "demo-report.json", "demo.png"]
    report = json.loads((tmp_path / "demo" / "demo-report.json").read_text())
    assert report["valid"] and report["closed"]
    assert "faces out" in run.stdout
