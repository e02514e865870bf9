"""Per-stage times and peak memory of the pipeline, printed as a table.

Inputs: the demo bracket at resolutions 64, 128, 256, and the DGtal voxel volumes in
../shared/data/dgtal-samples at their own resolution. Each run is a fresh subprocess, so
its peak resident memory (ru_maxrss) is its own; the figure includes the interpreter and
the imported libraries (about the "baseline" row).

Usage: python benchmarks/pipeline.py [--resolutions 64 128 256] [--volumes a.vol ...]
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DGTAL = ROOT.parent / "shared" / "data" / "dgtal-samples"
STAGES = ("tessellate", "voxelise", "surfels", "segment", "facets", "brep")
#: Inside iff value >= threshold: 41 keeps the voxels of the earlier "> 40" runs.
THRESHOLDS = {"lobster.vol": 41.0}


def measure(kind: str, argument: str, resolution: int | None) -> dict:
    """Run one input stage by stage in this process and return times and counts."""
    import facetize
    from facetize import ResourceError
    from facetize.backends import ocp

    row: dict = {"input": argument if kind == "volume" else "demo bracket"}
    seconds: dict[str, float] = {}

    def timed(stage: str, function, *args, **kwargs):
        start = time.perf_counter()
        value = function(*args, **kwargs)
        seconds[stage] = time.perf_counter() - start
        return value

    if kind == "demo":
        from facetize.demo import demo_part

        part = demo_part()
        extent = max(
            part.val().BoundingBox().xlen,
            part.val().BoundingBox().ylen,
            part.val().BoundingBox().zlen,
        )
        pitch = extent / resolution
        mesh = timed("tessellate", facetize.mesh_of, part, deflection=pitch / 10)
        grid = timed("voxelise", facetize.voxelise, mesh, resolution=resolution)
    else:
        from facetize.io import read_volume

        name = Path(argument).name
        grid = timed("load", read_volume, argument, threshold=THRESHOLDS.get(name))
    surface = timed("surfels", facetize.surfels, grid)
    segmentation = timed("segment", facetize.segment_planes, surface)
    row.update(
        grid=" x ".join(map(str, grid.shape)),
        voxels=grid.count(),
        surfels=len(surface),
        segments=len(segmentation),
    )
    try:
        facets = timed("facets", facetize.build_facets, segmentation)
        timed("brep", ocp.to_shape, facets)
        row["faces"] = len(facets)
    except ResourceError as err:
        row["faces"] = f"n/a: {str(err).split(';')[0]}"
    row["seconds"] = seconds
    row["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return row


def run_child(kind: str, argument: str, resolution: int | None) -> dict:
    """Measure one input in a fresh interpreter, so peak memory is its own."""
    command = [sys.executable, __file__, "--child", kind, argument, str(resolution or 0)]
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        return {"input": argument, "error": done.stderr.strip().splitlines()[-1]}
    return json.loads(done.stdout)


def baseline_rss() -> float:
    """Peak memory of an interpreter that only imports facetize and OCP."""
    code = (
        "import resource, facetize, facetize.backends.ocp; "
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)"
    )
    return float(subprocess.check_output([sys.executable, "-c", code], text=True))


def print_table(rows: list[dict]) -> None:
    columns = [
        "input",
        "res",
        "grid",
        "voxels",
        "surfels",
        "segments",
        "faces",
        *STAGES,
        "load",
        "total s",
        "peak MiB",
    ]
    table = []
    for row in rows:
        seconds = row.get("seconds", {})
        cells = [
            row.get("input", ""),
            row.get("res", "-"),
            row.get("grid", ""),
            row.get("voxels", ""),
            row.get("surfels", ""),
            row.get("segments", ""),
            row.get("faces", row.get("error", "")),
        ]
        cells += [f"{seconds[s]:.3f}" if s in seconds else "-" for s in (*STAGES, "load")]
        cells += [
            f"{sum(seconds.values()):.3f}" if seconds else "-",
            f"{row['peak_rss_mib']:.0f}" if "peak_rss_mib" in row else "-",
        ]
        table.append([str(c) for c in cells])
    widths = [max(len(h), *(len(r[i]) for r in table)) for i, h in enumerate(columns)]
    print(" | ".join(h.ljust(w) for h, w in zip(columns, widths)))
    print("-|-".join("-" * w for w in widths))
    for r in table:
        print(" | ".join(c.ljust(w) for c, w in zip(r, widths)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolutions", type=int, nargs="*", default=[64, 128, 256])
    parser.add_argument(
        "--volumes", nargs="*", default=[str(p) for p in sorted(DGTAL.glob("*.vol"))]
    )
    parser.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        kind, argument, resolution = args.child
        print(json.dumps(measure(kind, argument, int(resolution) or None)))
        return
    print(
        f"# facetize pipeline benchmark on {platform.processor() or platform.machine()}, "
        f"{platform.python_implementation()} {platform.python_version()}; "
        f"baseline peak RSS {baseline_rss():.0f} MiB"
    )
    rows = []
    for resolution in args.resolutions:
        row = run_child("demo", "demo", resolution)
        row["res"] = resolution
        rows.append(row)
    for volume in args.volumes:
        row = run_child("volume", volume, None)
        row["input"] = Path(volume).name
        rows.append(row)
    print_table(rows)


if __name__ == "__main__":
    main()
