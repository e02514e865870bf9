"""STEP in to STEP out, end to end: wall time of the CLI and the share of each stage.

Input: the rotated 20-face planar part of `voxel.py` (octagonal prism with a pocket, a
square through hole and a chamfer), written to STEP by cadquery, simplified by

    facetize simplify part.step -o out.step --resolution 256 -q --report report.json

in a fresh interpreter each run, as a user would call it: through the console script's
entry `facetize.cli.run` (`main`, then the fast exit that skips the interpreter's
teardown; ``--normal-exit``: `main`, then ``sys.exit``, as before session 7). Printed per
run: the wall time
of the whole command; "imports" (facetize, numpy and OCP, measured in the same process:
OpenCascade's one extension module is most of it); per stage, the seconds the report's
``timings`` give (load, tessellate, voxelise, surfels, segment, facets, brep, check:
the distance bound, export: writing the STEP file); "command" (the command's own work
beyond the stages: argument parsing, its lazy imports, writing the report); and
"start-up and exit" (the wall time outside: starting the interpreter, the atexit
handlers, and with ``--normal-exit`` freeing everything at exit). The table gives the
median of each over the runs and its share of the median wall time (medians do not add
up exactly).

Python's bytecode is cached as on a user's installation (pip compiles it when it installs):
this machine sets PYTHONDONTWRITEBYTECODE, so the runs get a cache folder of their own
(PYTHONPYCACHEPREFIX) and one warm-up run that is not counted. ``--no-bytecode-cache``
keeps the environment as it is, as in sessions 5 and 6: every run then compiles the
modules whose cached bytecode is missing or stale (facetize's, in a fresh worktree all).

``--against DIR`` times another facetize beside this one, runs alternated (this, that,
this, ...) so that both see the same load: DIR is that checkout's ``pipeline`` folder,
its core built in place (``pipeline/facetize/_core.abi3.so``), put first on PYTHONPATH.

Usage: python benchmarks/step_to_step.py [--runs 5] [--resolution 256] [--normal-exit]
                                         [--no-bytecode-cache] [--against DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from voxel import twenty_face_part

# The CLI as the console script runs it, with the wall time of its imports measured in the
# same process; an atexit handler prints it and the command's seconds (to stderr) as soon
# as the command is over, before the exit (`run` runs the atexit handlers too).
RUN_CLI = """
import atexit, sys, time
start = time.perf_counter()
import facetize.cli, facetize.simplify, facetize.backends.ocp
imported = time.perf_counter()
atexit.register(lambda: print(imported - start, time.perf_counter() - imported, file=sys.stderr))
{ending}
"""
FAST_EXIT = "facetize.cli.run(sys.argv[1:])"
NORMAL_EXIT = "sys.exit(facetize.cli.main(sys.argv[1:]))"


def run_once(
    step: Path,
    out: Path,
    report: Path,
    resolution: int,
    ending: str = FAST_EXIT,
    env: dict[str, str] | None = None,
) -> tuple[dict, dict]:
    """One CLI run in a fresh interpreter: wall, imports and stage seconds, and the report."""
    code = RUN_CLI.format(ending=ending)
    command = [sys.executable, "-c", code, "simplify", str(step), "-o", str(out)]
    command += ["--resolution", str(resolution), "-q", "--report", str(report)]
    start = time.perf_counter()
    done = subprocess.run(command, check=True, capture_output=True, text=True, env=env)
    seconds = time.perf_counter() - start
    figures = json.loads(report.read_text())
    imports, command_seconds = map(float, done.stderr.split())
    row = {"wall": seconds, "imports": imports, **figures["timings"]}
    # The command's own work beyond the stages, and what is outside it.
    row["command"] = command_seconds - sum(figures["timings"].values())
    row["start-up and exit"] = seconds - imports - command_seconds
    return row, figures


def cached_bytecode(folder: Path) -> dict[str, str]:
    """Return the environment with Python's bytecode cached under `folder`."""
    env = {key: value for key, value in os.environ.items() if key != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPYCACHEPREFIX"] = str(folder)
    return env


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--resolution", type=int, default=256)
    parser.add_argument(
        "--normal-exit",
        action="store_true",
        help="main() then sys.exit, the interpreter's teardown included (before session 7)",
    )
    parser.add_argument(
        "--no-bytecode-cache",
        action="store_true",
        help="keep the environment's PYTHONDONTWRITEBYTECODE (as in sessions 5 and 6)",
    )
    parser.add_argument(
        "--against",
        type=Path,
        help="another checkout's pipeline folder (its core built), timed in alternation",
    )
    args = parser.parse_args()
    ending = NORMAL_EXIT if args.normal_exit else FAST_EXIT
    import cadquery as cq

    with tempfile.TemporaryDirectory() as folder:
        here = Path(folder)
        step = here / "part.step"
        cq.exporters.export(twenty_face_part(), str(step))
        env = None if args.no_bytecode_cache else cached_bytecode(here / "pycache")
        builds = {"this": env}
        if args.against is not None:
            other = dict(os.environ if env is None else env)
            other["PYTHONPATH"] = str(args.against.resolve())
            if env is not None:
                other["PYTHONPYCACHEPREFIX"] = str(here / "pycache-against")
            builds[str(args.against)] = other
        once = [step, here / "out.step", here / "report.json", args.resolution, ending]
        if env is not None:
            for build_env in builds.values():
                run_once(*once, build_env)  # warm-up: fills the bytecode cache
        load = os.getloadavg()[0]
        runs: dict[str, list] = {name: [] for name in builds}
        for _ in range(args.runs):
            for name, build_env in builds.items():
                runs[name].append(run_once(*once, build_env))
        load = (load, os.getloadavg()[0])
    for name, results in runs.items():
        if len(builds) > 1:
            print(f"\n{name}:")
        print_table(results, args, env is not None, load)


def print_table(runs: list, args: argparse.Namespace, cached: bool, load: tuple) -> None:
    """Print the medians of `runs` (rows and reports of `run_once`) as a markdown table."""
    rows = [row for row, _ in runs]
    report = runs[0][1]
    parts = [key for key in rows[0] if key != "wall"]
    median = {key: statistics.median(row[key] for row in rows) for key in rows[0]}
    print(
        f"20-face part at {args.resolution}: {report['surfels']} surfels, "
        f"{report['faces']} faces out; {'normal' if args.normal_exit else 'fast'} exit; "
        f"{args.runs} runs, median wall "
        f"{median['wall']:.2f} s (min {min(r['wall'] for r in rows):.2f}, "
        f"max {max(r['wall'] for r in rows):.2f}); bytecode "
        f"{'cached' if cached else 'compiled each run'}; load (1 min) "
        f"{load[0]:.2f} before, {load[1]:.2f} after"
    )
    print("| part | seconds | share |")
    print("|---|---|---|")
    for key in parts:
        print(f"| {key} | {median[key]:.3f} | {100 * median[key] / median['wall']:.0f} % |")
    print(f"| **wall** | {median['wall']:.3f} | 100 % |")


if __name__ == "__main__":
    main()
