"""The console entry point `facetize.cli.run`: `main`'s work, then an exit that loses nothing.

`run` leaves with ``os._exit`` (the interpreter's teardown after importing OCP costs most
of a second), so these tests run the real console path in a subprocess and check that
everything a normal exit would have finished is there: the status, complete output and
report files, stdout, atexit handlers, a thread still running; and that the `simplify`
path imports none of the heavy modules it does not need.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cadquery as cq
import pytest

from facetize.backends import ocp
from facetize.cli import main, summary_table

ROOT = Path(__file__).resolve().parents[1]

#: The two ways users start the command line: the console script (pip's wrapper imports
#: the entry of ``[project.scripts]`` and calls it) and ``python -m facetize``.
ENTRIES = {
    "console script": [sys.executable, "-c", "from facetize.cli import run; run()"],
    "python -m facetize": [sys.executable, "-m", "facetize"],
}

#: Modules `facetize simplify` of a STEP file has no use for (without --picture).
HEAVY = (
    "scipy",
    "pandas",
    "pyarrow",
    "dask",
    "distributed",
    "pyvista",
    "vtkmodules",
    "matplotlib",
    "cadquery",
    "build123d",
    "trimesh",
    "skimage",
    "facetize.tomography",
    "facetize.batch",
    "facetize.freecad_setup",
)

RESOLUTION = "48"


#: The environment of the subprocesses: stdout block-buffered into its pipe, as users have
#: it (PYTHONUNBUFFERED would hide an exit that does not flush it).
ENV = {key: value for key, value in os.environ.items() if key != "PYTHONUNBUFFERED"}


def python(*args: object) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, *map(str, args)], capture_output=True, text=True, timeout=600, env=ENV
    )


def facetize(entry: str, *args: object) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*ENTRIES[entry], *map(str, args)], capture_output=True, text=True, timeout=600, env=ENV
    )


@pytest.fixture(scope="module")
def part(tmp_path_factory) -> Path:
    """A box with a square through hole: 10 planar faces, genus 1."""
    holed = cq.Workplane("XY").box(40, 30, 20).faces(">Z").workplane().rect(12, 8).cutThruAll()
    path = tmp_path_factory.mktemp("in") / "holed_box.step"
    cq.exporters.export(holed, str(path))
    return path


@pytest.fixture(scope="module")
def reference(part: Path, tmp_path_factory) -> dict:
    """The report and the output solid of the same command run in-process by `main`."""
    folder = tmp_path_factory.mktemp("reference")
    out, report = folder / "out.step", folder / "r.json"
    arguments = ["simplify", str(part), "-o", str(out), "--resolution", RESOLUTION]
    assert main([*arguments, "-q", "--report", str(report)]) == 0
    return {
        "report": json.loads(report.read_text()),
        "shape": ocp.shape_report(ocp.read_shape(out)),
    }


def test_the_console_script_is_the_entry_with_the_fast_exit() -> None:
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert project["project"]["scripts"]["facetize"] == "facetize.cli:run"


@pytest.mark.parametrize("entry", ENTRIES)
def test_simplify_output_report_and_summary_are_complete(
    entry: str, part: Path, reference: dict, tmp_path: Path
) -> None:
    out, report_path = tmp_path / "out.step", tmp_path / "r.json"
    run = facetize(
        entry, "simplify", part, "-o", out, "--resolution", RESOLUTION, "--report", report_path
    )
    assert run.returncode == 0, run.stderr
    assert sorted(path.name for path in tmp_path.iterdir()) == ["out.step", "r.json"]
    assert out.read_text().rstrip().endswith("END-ISO-10303-21;")
    shape = ocp.shape_report(ocp.read_shape(out))
    assert shape["valid"] and shape["closed"] and shape["solids"] == 1
    assert shape["faces"] == reference["shape"]["faces"] == 10
    assert shape["volume"] == pytest.approx(reference["shape"]["volume"], rel=1e-9)
    report = json.loads(report_path.read_text())
    assert report.keys() == reference["report"].keys()
    same = {key: value for key, value in report.items() if key not in ("timings", "total_seconds")}
    assert same == {key: reference["report"][key] for key in same}
    assert report["timings"].keys() == reference["report"]["timings"].keys()
    # The summary goes to a pipe, block-buffered: all of it must have been flushed.
    assert run.stdout == summary_table(report) + "\n"


def bad_input(tmp: Path, case: str) -> Path:
    if case == "missing":
        return tmp / "missing.step"
    path = tmp / "not_a_part.step"
    path.write_text("this is not ISO-10303-21\n")
    return path


@pytest.mark.parametrize("case", ["missing", "not STEP"])
@pytest.mark.parametrize("entry", ENTRIES)
def test_bad_input_fails_with_its_name_and_leaves_nothing(
    entry: str, case: str, tmp_path: Path
) -> None:
    path = bad_input(tmp_path, case)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    run = facetize(
        entry,
        "simplify",
        path,
        "-o",
        out_dir / "x.step",
        "--resolution",
        RESOLUTION,
        "--report",
        out_dir / "x.json",
    )
    assert run.returncode == 2, run.stderr
    assert run.stderr.startswith("facetize: error: ") and path.name in run.stderr, run.stderr
    assert list(out_dir.iterdir()) == []


# After `main`, what the fast exit would cut short: heavy modules aside, open files (their
# buffers are flushed only by a normal exit) and threads other than the main one.
PROBE = """
import gc, io, json, sys, threading
from facetize.cli import main
status = main(sys.argv[2:])
heavy = tuple(sys.argv[1].split(","))
std = {sys.stdin, sys.stdout, sys.stderr}
std |= {getattr(s, "buffer", None) for s in list(std)}
std |= {getattr(s, "raw", None) for s in list(std)}
FILES = (io.FileIO, io.BufferedWriter, io.BufferedRandom, io.TextIOWrapper)
files = [
    repr(o) for o in gc.get_objects()
    if isinstance(o, FILES) and o not in std and not o.closed and o.writable()
]
print(json.dumps({
    "status": status,
    "heavy": sorted(m for m in sys.modules if m.startswith(heavy)),
    "ocp": "OCP" in sys.modules,
    "open files": files,
    "threads": [t.name for t in threading.enumerate() if t is not threading.main_thread()],
}))
"""


def test_simplify_imports_nothing_heavy_and_leaves_nothing_open(
    part: Path, tmp_path: Path
) -> None:
    run = python(
        "-c",
        PROBE,
        ",".join(HEAVY),
        "simplify",
        part,
        "-o",
        tmp_path / "out.step",
        "--resolution",
        RESOLUTION,
        "--report",
        tmp_path / "r.json",
    )
    assert run.returncode == 0, run.stderr
    probe = json.loads(run.stdout.splitlines()[-1])
    assert probe["status"] == 0 and probe["ocp"]
    assert probe["heavy"] == []
    assert probe["open files"] == []
    assert probe["threads"] == []


# An object freed by the interpreter's teardown says so; an atexit handler prints to stdout.
TEARDOWN = """
import atexit, os, runpy, sys
class Teardown:
    def __del__(self, write=os.write):
        write(2, b"torn down\\n")
marker = Teardown()
atexit.register(print, "atexit handler ran")
from facetize.cli import main, run
{call}
"""


@pytest.mark.parametrize(
    ("call", "torn_down"),
    [
        ("run()", False),
        ("runpy.run_module('facetize', run_name='__main__')", False),  # python -m facetize
        ("runpy.run_module('facetize.cli', run_name='__main__')", False),  # -m facetize.cli
        ("sys.exit(main())", True),
    ],
    ids=["run", "-m facetize", "-m facetize.cli", "main"],
)
def test_run_skips_the_teardown_but_not_atexit(call: str, torn_down: bool, part: Path) -> None:
    run = python("-c", TEARDOWN.format(call=call), "info", part)
    assert run.returncode == 0, run.stderr
    assert "faces" in run.stdout and run.stdout.endswith("atexit handler ran\n"), run.stdout
    assert ("torn down" in run.stderr) is torn_down, run.stderr


# A non-daemon thread still running when `main` returns: `run` must wait for it.
LATE_THREAD = """
import sys, threading, time
from pathlib import Path
import facetize.cli as cli
returned = threading.Event()
command = cli.main
def main(argv=None):
    try:
        return command(argv)
    finally:
        returned.set()
cli.main = main
def late():
    returned.wait()
    time.sleep(0.5)
    Path(sys.argv[1]).write_text("done")
threading.Thread(target=late).start()
cli.run(sys.argv[2:])
"""


def test_run_waits_for_a_running_thread(part: Path, tmp_path: Path) -> None:
    flag = tmp_path / "flag.txt"
    run = python("-c", LATE_THREAD, flag, "info", part)
    assert run.returncode == 0, run.stderr
    assert flag.read_text() == "done"


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
@pytest.mark.parametrize("call", ["run()", "sys.exit(main())"])
def test_an_unwritable_stdout_gives_status_120_as_a_normal_exit(call: str, part: Path) -> None:
    code = f"import sys\nfrom facetize.cli import main, run\n{call}\n"
    with open("/dev/full", "w") as full:
        run = subprocess.run(
            [sys.executable, "-c", code, "info", str(part)],
            stdout=full,
            stderr=subprocess.PIPE,
            text=True,
            timeout=600,
            env=ENV,
        )
    assert run.returncode == 120, run.stderr
    assert "No space left on device" in run.stderr


def test_the_help_lists_every_command(capsys) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    listed = capsys.readouterr().out
    for command in ("simplify", "egi", "demo", "info", "freecad", "batch", "radiographs"):
        assert command in listed
    with pytest.raises(SystemExit):
        main(["radiographs", "--help"])
    assert "VIEWS.json" in capsys.readouterr().out


def test_opencascade_loads_with_the_collector_paused_and_left_on() -> None:
    # OCP makes some 10^5 objects as it loads; the collector would run about 290 times
    # over them (a tenth of the import). Counted in a fresh interpreter.
    code = (
        "import gc, numpy\n"
        "starts = []\n"
        "gc.callbacks.append(lambda phase, info: phase == 'start' and starts.append(1))\n"
        "import facetize.backends.ocp\n"
        "young = len(gc.get_objects(0)) + len(gc.get_objects(1))\n"
        "print(len(starts), gc.isenabled(), young, len(gc.get_objects(2)))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    collections, enabled, young, old = done.stdout.split()
    assert int(collections) < 30
    assert enabled == "True"
    # OCP's objects sit in the oldest generation, out of the young collections' way.
    assert int(old) > 50_000 and int(young) < 5_000
