"""The command line through a subprocess: success paths and every kind of bad input."""

from __future__ import annotations

import json
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import cadquery as cq
import nrrd
import numpy as np
import pytest
from conftest import DGTAL
from parts import box, l_prism

from facetize import ResourceError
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
    "raw without shape",
    "corrupt nrrd header",
    "oblique nrrd",
    "blank volume",
]

NRRD_HEAD = b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n"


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
        "raw without shape": (write_file(tmp / "scan.raw", bytes(64)), "--shape NX,NY,NZ"),
        "corrupt nrrd header": (
            write_file(tmp / "corrupt.nrrd", NRRD_HEAD + b"sizes 2 2 2\n\n" + bytes(8)),
            "bad NRRD header",
        ),
        "oblique nrrd": (
            write_file(
                tmp / "oblique.nrrd",
                NRRD_HEAD
                + b"space: RAS\nspace directions: (0,1,1) (0,-1,1) (1,0,0)\n\n"
                + bytes(8),
            ),
            "oblique",
        ),
        "blank volume": (write_file(tmp / "blank.nrrd", NRRD_HEAD + b"\n" + bytes(8)), "no voxel"),
    }


def write_file(path: Path, content: bytes) -> Path:
    path.write_bytes(content)
    return path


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
        (["--max-memory", "64KiB"], "use a pitch of at least"),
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


def test_failure_in_a_late_stage_leaves_nothing(
    step_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    # The facet stage fails after voxels and segments were made (as when the cell complex
    # would outgrow its limit): exit 2, one error line, and no file may appear.
    from facetize.cli import main

    # The module, not the function `facetize.simplify` that shadows it.
    simplify_module = sys.modules["facetize.simplify"]

    def too_many_cells(segmentation: object) -> None:
        raise ResourceError("the cell complex would exceed 4000000 cells")

    monkeypatch.setattr(simplify_module, "build_facets", too_many_cells)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    status = main(
        ["simplify", str(step_file), "-o", str(out_dir / "s.step"), "--resolution", "24"]
        + ["--report", str(out_dir / "s.json"), "--picture", str(out_dir / "s.png")]
    )
    lines = capsys.readouterr().err.strip().splitlines()
    assert status == 2
    assert len(lines) == 1 and lines[0].startswith("facetize: error: "), lines
    assert step_file.name in lines[0] and "cells" in lines[0], lines[0]
    assert list(out_dir.iterdir()) == [], "a failed run left files behind"


def test_demo_writes_its_four_files(tmp_path: Path) -> None:
    run = facetize("demo", "-o", tmp_path / "demo", "--resolution", "64", "-q")
    assert run.returncode == 0, run.stderr
    names = sorted(p.name for p in (tmp_path / "demo").iterdir())
    assert names == ["demo-facets.step", "demo-input.step", "demo-report.json", "demo.png"]
    report = json.loads((tmp_path / "demo" / "demo-report.json").read_text())
    assert report["valid"] and report["closed"]
    assert "faces out" in run.stdout


# --------------------------------------------------------------------------- voxel volumes


def l_mask() -> np.ndarray:
    mask = np.zeros((20, 16, 12), dtype=bool)
    mask[2:17, 2:6, 3:9] = True
    mask[2:7, 6:13, 3:9] = True
    return mask


def noisy_l(low: float, high: float, spread: float) -> np.ndarray:
    rng = np.random.default_rng(7)
    return np.where(l_mask(), high, low) + rng.normal(0, spread, l_mask().shape)


def write_raw(path: Path, values: np.ndarray, dtype: str) -> Path:
    path.write_bytes(values.astype(dtype).ravel(order="F").tobytes())
    return path


def mask_bbox(mask: np.ndarray, origin, pitch: float) -> np.ndarray:
    index = np.argwhere(mask)
    return np.array([origin + index.min(axis=0) * pitch, origin + (index.max(axis=0) + 1) * pitch])


def test_simplify_raw_volume_with_otsu(tmp_path: Path) -> None:
    values = noisy_l(1000, 3000, 150).round()
    raw = write_raw(tmp_path / "scan.raw", values, "<u2")
    out = tmp_path / "out"
    out.mkdir()
    run = facetize(
        "simplify",
        raw,
        "-o",
        out / "l.step",
        "--report",
        out / "l.json",
        "--shape",
        "20,16,12",
        "--dtype",
        "<u2",
        "--pitch",
        "0.5",
    )
    assert run.returncode == 0, run.stderr
    report = json.loads((out / "l.json").read_text())
    mask = l_mask()
    assert report["pitch"] == 0.5 and report["pitch_source"] == "option"
    assert report["threshold_method"] == "otsu"
    assert values[~mask].max() < report["threshold"] <= values[mask].min()
    assert report["voxels"] == mask.sum() and report["faces"] == 8
    assert report["volume_in"] == pytest.approx(mask.sum() * 0.125)
    assert report["volume_out"] == pytest.approx(report["volume_in"])
    assert "threshold" in run.stdout and "(otsu)" in run.stdout
    back = ocp.shape_report(ocp.read_shape(out / "l.step"))
    assert np.allclose(back["bbox"], mask_bbox(mask, np.zeros(3), 0.5))


def test_simplify_nrrd_threshold_overrides_otsu(tmp_path: Path) -> None:
    # An L body at 100 with a brighter box at 200 inside it; background 0.
    bright = np.zeros((20, 16, 12), dtype=bool)
    bright[2:7, 7:13, 3:9] = True  # inside the L; at least 5 voxels thick
    values = (l_mask() * 100 + bright * 100).astype(np.uint8)
    path = tmp_path / "two.nrrd"
    origin = np.array([5.0, -3.0, 1.0])
    nrrd.write(
        str(path),
        values,
        {
            "space": "RAS",
            "space directions": np.eye(3) * 0.25,
            "space origin": origin,
        },
    )
    corner = origin - 0.125  # the space origin is the centre of voxel (0, 0, 0)
    reports = {}
    for threshold in (None, "100", "150"):
        out = tmp_path / f"out-{threshold}"
        out.mkdir()
        options = [] if threshold is None else ["--threshold", threshold]
        run = facetize(
            "simplify", path, "-o", out / "x.step", "--report", out / "r.json", "-q", *options
        )
        assert run.returncode == 0, run.stderr
        reports[threshold] = json.loads((out / "r.json").read_text())
        reports[threshold]["bbox"] = ocp.shape_report(ocp.read_shape(out / "x.step"))["bbox"]
    for threshold, mask in (("100", l_mask()), ("150", bright)):
        report = reports[threshold]
        assert report["threshold"] == float(threshold) and report["threshold_method"] == "given"
        assert report["voxels"] == mask.sum() and report["pitch_source"] == "file"
        assert np.allclose(report["bbox"], mask_bbox(mask, corner, 0.25))
    assert reports["150"]["faces"] == 6 and reports["100"]["faces"] == 8
    otsu = reports[None]
    assert otsu["threshold_method"] == "otsu" and otsu["threshold"] in (100, 200)


def test_info_describes_raw_and_nrrd(tmp_path: Path) -> None:
    values = noisy_l(0.1, 0.9, 0.05)
    raw = write_raw(tmp_path / "scan.raw", values, "float32")
    run = facetize("info", raw, "--shape", "20,16,12", "--dtype", "float32")
    assert run.returncode == 0, run.stderr
    fields = dict(line.split(None, 1) for line in run.stdout.strip().splitlines())
    assert fields["kind"] == "volume" and fields["shape"] == "[20, 16, 12]"
    assert fields["dtype"] == "float32" and fields["threshold_method"] == "otsu"
    assert fields["pitch"] == "1.0" and fields["pitch_source"] == "default"
    assert int(fields["voxels"]) == l_mask().sum()
    path = tmp_path / "scan.nrrd"
    nrrd.write(str(path), (l_mask() * 7).astype(np.int16), {"spacings": [0.3] * 3})
    fields = info_fields(path)
    assert fields["dtype"] == "int16" and fields["pitch"] == "0.3"
    assert fields["pitch_source"] == "file" and fields["threshold"] == "7"
    run = facetize("info", path, "--threshold", "8")
    assert run.returncode == 2 and "scan.nrrd: no voxel is set" in run.stderr


def test_info_on_the_real_samples() -> None:
    al = info_fields(DGTAL / "Al.100.vol")
    assert al["threshold_method"] == "binary" and al["threshold"] == "1"
    assert al["shape"] == "[100, 100, 100]" and al["grid_shape"] == "[102, 102, 102]"
    assert al["pitch"] == "1.0" and al["pitch_source"] == "file" and al["voxels"] == "70413"
    lobster = info_fields(DGTAL / "lobster.vol")
    assert lobster["threshold_method"] == "otsu" and lobster["threshold"] == "61"
    assert lobster["dtype"] == "uint8" and lobster["range"] == "[0, 255]"
    run = facetize("info", DGTAL / "lobster.vol", "--threshold", "40")
    fields = dict(line.split(None, 1) for line in run.stdout.strip().splitlines())
    assert fields["voxels"] == "269432" and fields["threshold_method"] == "given"


VOLUME_OPTION_CASES = {
    "size mismatch": ("scan.raw", ["--shape", "4,5,7"], "the file has 120 bytes"),
    "dtype size mismatch": ("scan.raw", ["--shape", "4,5,6", "--dtype", "uint16"], "dtype"),
    "unknown dtype": ("scan.raw", ["--shape", "4,5,6", "--dtype", "uint9"], "unknown dtype"),
    "complex dtype": ("scan.raw", ["--shape", "4,5,6", "--dtype", "c8"], "unsupported dtype"),
    "bad shape": ("scan.raw", ["--shape", "4x5x6"], "shape must be three positive integers"),
    "threshold leaves nothing": ("l.nrrd", ["--threshold", "300"], "no voxel is set"),
    "threshold not a number": ("l.nrrd", ["--threshold", "lots"], "threshold must be a number"),
    "threshold nan": ("l.nrrd", ["--threshold", "nan"], "threshold must be a finite number"),
    "shape for nrrd": ("l.nrrd", ["--shape", "1,2,3"], "apply to headerless .raw volumes only"),
    "pitch conflict": ("l.nrrd", ["--pitch", "2"], "voxel size of 0.5"),
    "bad pitch": ("l.nrrd", ["--pitch", "-1"], "pitch must be a positive"),
    "threshold for a mesh": ("box.stl", ["--threshold", "3"], "applies to volume files only"),
    "nan voxels": ("nan.raw", ["--shape", "4,5,6", "--dtype", "float32"], "NaN"),
}


def volume_inputs(tmp: Path) -> None:
    (tmp / "scan.raw").write_bytes(bytes(range(120)))
    nrrd.write(str(tmp / "l.nrrd"), (l_mask() * 200).astype(np.uint8), {"spacings": [0.5] * 3})
    cq.exporters.export(box(), str(tmp / "box.stl"))
    values = np.ones((4, 5, 6), dtype="<f4")
    values[1, 1, 1] = np.nan
    (tmp / "nan.raw").write_bytes(values.tobytes())


@pytest.mark.parametrize("command", ["simplify", "info"])
@pytest.mark.parametrize("case", sorted(VOLUME_OPTION_CASES))
def test_bad_volume_options(case: str, command: str, tmp_path: Path) -> None:
    inputs = tmp_path / "in"
    inputs.mkdir()
    volume_inputs(inputs)
    name, options, fragment = VOLUME_OPTION_CASES[case]
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    outputs = ["-o", out_dir / "x.step", "--report", out_dir / "x.json"]
    run = facetize(command, inputs / name, *(outputs if command == "simplify" else []), *options)
    assert_bad(run, name, fragment, out_dir)


@pytest.mark.parametrize("case", BAD_FILE_CASES)
def test_info_bad_input_files(case: str, tmp_path: Path) -> None:
    path, fragment = bad_inputs(tmp_path)[case]
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    assert_bad(facetize("info", path), path.name, fragment, out_dir)


def test_resolution_does_not_apply_to_volumes(tmp_path: Path) -> None:
    path = tmp_path / "l.nrrd"
    nrrd.write(str(path), l_mask().astype(np.uint8))
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    run = facetize("simplify", path, "-o", out_dir / "x.step", "--resolution", "64")
    assert_bad(run, "l.nrrd", "resolution does not apply", out_dir)
