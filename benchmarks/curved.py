"""Curved parts across pitches: the segmentation issue's curved target (within 1.5 pitch).

For each curved part (at a generic orientation) and resolution it prints the faces out,
the two-sided Hausdorff distance in pitches (`facetize.metrics.hausdorff`, `--samples`
points a side), the volume error, validity and closure, and seconds. The pitch is the
longest side of the part's B-rep box over the resolution, so that neighbouring
resolutions give different voxelisations of one part: the distance depends on where the
grid falls, and a single pitch can hide a failure.

Usage: python benchmarks/curved.py [--resolutions 96 128 160 192] [--samples 4000]
       [--parts NAME ...]
"""

from __future__ import annotations

import argparse
import time
import warnings

import cadquery as cq
from fidelity import domed_cylinder, solid_figures, table_row, tilt

from facetize import simplify

PARTS = {
    "sphere": lambda: cq.Workplane().sphere(15),
    "torus": lambda: tilt(cq.Workplane().add(cq.Solid.makeTorus(20, 6))),
    "cone": lambda: tilt(cq.Workplane().add(cq.Solid.makeCone(15, 5, 30))),
    "cylinder": lambda: tilt(cq.Workplane().cylinder(30, 10)),
    "filleted box": lambda: tilt(cq.Workplane().box(40, 30, 20).edges().fillet(5)),
    "domed cylinder": domed_cylinder,
}


def measure(name: str, resolution: int, samples: int) -> dict:
    """Simplify one part at one resolution and measure it against the original."""
    part = PARTS[name]()
    box = part.val().BoundingBox()
    pitch = max(box.xlen, box.ylen, box.zlen) / resolution
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = simplify(part, pitch=pitch, progress=False)
    seconds = time.perf_counter() - start
    return {
        "part": name,
        "resolution": resolution,
        "faces out": result.report["faces"],
        **solid_figures(part, result, samples),
        "seconds": seconds,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolutions", type=int, nargs="*", default=[96, 128, 160, 192])
    parser.add_argument("--samples", type=int, default=4000)
    parser.add_argument("--parts", nargs="*", default=list(PARTS))
    args = parser.parse_args()
    columns = ["part", "resolution", "faces out", "Hausdorff / pitch", "volume error %",
               "valid", "seconds"]  # fmt: skip
    print(" | ".join(columns))
    print("|".join("---" for _ in columns))
    for name in args.parts:
        for resolution in args.resolutions:
            print(table_row(measure(name, resolution, args.samples), columns), flush=True)


if __name__ == "__main__":
    main()
