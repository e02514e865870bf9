"""Batch throughput: parts per minute with 1 and 2 workers, against `simplify` alone.

Generates N parts (boxes, prisms and L-shapes at random orientations, as in
tests/test_batch.py) as STEP files, then

- times `simplify` + export of every part in this process, one after the other (warm: the
  imports and a first part are paid before the clock starts);
- times the same parts in N plain processes (no Dask), the machine's own scaling;
- runs ``facetize.batch`` on a fresh LocalCluster with 1 and with 2 workers and takes the
  wall time (cluster start included) and the time from the first part's start to the end
  (cluster start excluded).

The overhead per part is the batch's time per part (wall time x workers / parts, i.e. the
worker-seconds each part cost) against `simplify` alone.

Usage: python benchmarks/batch.py [--parts 200] [--resolution 128] [--workers 1 2]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def generate(folder: Path, count: int, seed: int) -> list[Path]:
    from test_batch import write_parts

    return write_parts(folder, count, seed)


def alone(paths: list[Path], resolution: int, out: Path) -> float:
    """Seconds per part of `simplify` + export, in this process."""
    import facetize

    out.mkdir(parents=True, exist_ok=True)
    facetize.simplify(paths[0], resolution=resolution, progress=False).export(out / "warm.step")
    start = time.perf_counter()
    for index, path in enumerate(paths):
        result = facetize.simplify(path, resolution=resolution, progress=False)
        result.export(out / f"{index}.step")
    return (time.perf_counter() - start) / len(paths)


def _alone_worker(paths, resolution, out, barrier, results) -> None:
    import facetize

    out.mkdir(parents=True, exist_ok=True)
    facetize.simplify(paths[0], resolution=resolution, progress=False).export(out / "warm.step")
    barrier.wait()
    start = time.perf_counter()
    for index, path in enumerate(paths):
        facetize.simplify(path, resolution=resolution, progress=False).export(
            out / f"{index}.step"
        )
    results.put(time.perf_counter() - start)


def alone_parallel(paths: list[Path], resolution: int, out: Path, processes: int) -> float:
    """Wall seconds per part of `processes` plain processes sharing the parts (no Dask)."""
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    barrier = context.Barrier(processes)
    results = context.Queue()
    jobs = [
        context.Process(
            target=_alone_worker,
            args=(paths[i::processes], resolution, out / str(i), barrier, results),
        )
        for i in range(processes)
    ]
    for job in jobs:
        job.start()
    times = [results.get() for _ in jobs]
    for job in jobs:
        job.join()
    return max(times) / len(paths)


def batched(folder: Path, out: Path, resolution: int, workers: int) -> dict:
    import facetize

    start = time.perf_counter()
    frame = facetize.batch(
        folder, out, resolution=resolution, workers=workers, progress=False, retries=0
    )
    wall = time.perf_counter() - start
    ok = int((frame["status"] == "ok").sum())
    # Each part's row holds its seconds on the worker; the first starts after the cluster.
    busy = float(frame["seconds"].sum())
    steady = busy / workers
    return {
        "workers": workers,
        "parts": len(frame),
        "ok": ok,
        "wall": wall,
        "per_minute": 60.0 * len(frame) / wall,
        "per_minute_steady": 60.0 * len(frame) / steady,
        "worker_seconds_per_part": wall * workers / len(frame),
        "task_seconds_mean": busy / len(frame),
        "simplify_seconds_mean": float(frame["total_seconds"].astype(float).mean()),
        "peak_mib": float(frame["peak_memory"].max()) / 2**20,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", type=int, default=200)
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    print(f"# {platform.processor() or platform.machine()}, Python {platform.python_version()}")
    print(f"# load average before: {os.getloadavg()}")
    with tempfile.TemporaryDirectory() as scratch:
        root = Path(scratch)
        paths = generate(root / "parts", args.parts, args.seed)
        single = alone(paths, args.resolution, root / "alone")
        print(
            f"simplify alone: {single:.3f} s per part ({60 / single:.0f} parts/min), "
            f"{args.parts} parts at resolution {args.resolution}"
        )
        rows = []
        for workers in args.workers:
            plain = alone_parallel(paths, args.resolution, root / f"plain{workers}", workers)
            row = batched(root / "parts", root / f"out{workers}", args.resolution, workers)
            row["plain_per_minute"] = 60.0 / plain
            row["overhead_per_part"] = row["worker_seconds_per_part"] - single
            rows.append(row)
            print(json.dumps({k: round(v, 3) for k, v in row.items()}), flush=True)
        print(f"# load average after: {os.getloadavg()}")
        print()
        print(
            "| workers | parts (ok) | wall s | parts/min | parts/min after start "
            "| plain processes, parts/min | worker-s per part | task s (mean) "
            "| overhead per part vs alone |"
        )
        print("|---|---|---|---|---|---|---|---|---|")
        for row in rows:
            ratio = row["worker_seconds_per_part"] / single
            print(
                f"| {row['workers']} | {row['parts']} ({row['ok']}) | {row['wall']:.1f} "
                f"| {row['per_minute']:.0f} | {row['per_minute_steady']:.0f} "
                f"| {row['plain_per_minute']:.0f} "
                f"| {row['worker_seconds_per_part']:.3f} | {row['task_seconds_mean']:.3f} "
                f"| {row['overhead_per_part']:+.3f} s ({ratio:.2f}x) |"
            )


if __name__ == "__main__":
    main()
