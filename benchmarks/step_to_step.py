"""STEP in to STEP out, end to end: wall time of the CLI and the share of each stage.

Input: the rotated 20-face planar part of `voxel.py` (octagonal prism with a pocket, a
square through hole and a chamfer), written to STEP by cadquery, simplified by

    facetize simplify part.step -o out.step --resolution 256 -q --report report.json

in a fresh interpreter each run, as a user would call it. Printed per run: the wall time
of the whole command; "imports" (facetize, numpy and OCP, measured in the same process:
OpenCascade's one extension module is most of it); per stage, the seconds the report's
``timings`` give (load, tessellate, voxelise, surfels, segment, facets, brep, check:
the distance bound, export: writing the STEP file); "command" (the command's own work
beyond the stages: argument parsing, its lazy imports, writing the report); and
"start-up and exit" (the wall time outside: starting the interpreter, freeing
everything at exit). The table gives the median of each over the runs and its share of
the median wall time (medians do not add up exactly).

Usage: python benchmarks/step_to_step.py [--runs 5] [--resolution 256]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from voxel import twenty_face_part

# The CLI, with the wall time of its imports measured in the same process (to stderr).
RUN_CLI = """
import sys, time
start = time.perf_counter()
import facetize.simplify, facetize.backends.ocp
imported = time.perf_counter()
from facetize.cli import main
status = main(sys.argv[1:])
print(imported - start, time.perf_counter() - imported, file=sys.stderr)
sys.exit(status)
"""


def run_once(step: Path, out: Path, report: Path, resolution: int) -> tuple[dict, dict]:
    """One CLI run in a fresh interpreter: wall, imports and stage seconds, and the report."""
    command = [sys.executable, "-c", RUN_CLI, "simplify", str(step), "-o", str(out)]
    command += ["--resolution", str(resolution), "-q", "--report", str(report)]
    start = time.perf_counter()
    done = subprocess.run(command, check=True, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    figures = json.loads(report.read_text())
    imports, command_seconds = map(float, done.stderr.split())
    row = {"wall": seconds, "imports": imports, **figures["timings"]}
    # The command's own work beyond the stages, and what is outside it.
    row["command"] = command_seconds - sum(figures["timings"].values())
    row["start-up and exit"] = seconds - imports - command_seconds
    return row, figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--resolution", type=int, default=256)
    args = parser.parse_args()
    import cadquery as cq

    with tempfile.TemporaryDirectory() as folder:
        here = Path(folder)
        step = here / "part.step"
        cq.exporters.export(twenty_face_part(), str(step))
        runs = [
            run_once(step, here / "out.step", here / "report.json", args.resolution)
            for _ in range(args.runs)
        ]
    rows = [row for row, _ in runs]
    report = runs[0][1]
    parts = [key for key in rows[0] if key != "wall"]
    median = {key: statistics.median(row[key] for row in rows) for key in rows[0]}
    print(
        f"20-face part at {args.resolution}: {report['surfels']} surfels, "
        f"{report['faces']} faces out; {args.runs} runs, median wall "
        f"{median['wall']:.2f} s (min {min(r['wall'] for r in rows):.2f}, "
        f"max {max(r['wall'] for r in rows):.2f})"
    )
    print("| part | seconds | share |")
    print("|---|---|---|")
    for key in parts:
        print(f"| {key} | {median[key]:.3f} | {100 * median[key] / median['wall']:.0f} % |")
    print(f"| **wall** | {median['wall']:.3f} | 100 % |")


if __name__ == "__main__":
    main()
