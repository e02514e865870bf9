"""Curved parts and real scans through `simplify`: faces, validity, errors and stage times.

Inputs: a sphere of radius 10 at resolution 48, the domed cylinder of `fidelity.py`
axis-aligned and tilted at 192, and the DGtal volumes in ``../shared/data/dgtal-samples``
(`Al.100.vol`, `bunny-128.vol` and `lobster.vol`, the last two with ``--largest`` and
``--min-volume 8`` as the CT issue runs them). Prints one Markdown row per input.

Usage: python benchmarks/scans.py [--only NAME ...]
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import cadquery as cq

import facetize

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "dgtal-samples"


def domed_cylinder() -> cq.Workplane:
    return cq.Workplane().cylinder(40, 15).union(cq.Workplane().sphere(15).translate((0, 0, 20)))


def inputs() -> dict[str, tuple[object, dict]]:
    tilted = domed_cylinder().rotate((0, 0, 0), (1, 2, 3), 37)
    return {
        "sphere r 10 at 48": (cq.Workplane().sphere(10), {"resolution": 48}),
        "domed cylinder at 192 (axis-aligned)": (domed_cylinder(), {"resolution": 192}),
        "domed cylinder at 192 (tilted)": (tilted, {"resolution": 192}),
        "DGtal Al.100.vol": (DATA / "Al.100.vol", {}),
        "DGtal bunny-128.vol": (
            DATA / "bunny-128.vol",
            {"threshold": 1, "largest": True, "min_volume": 8},
        ),
        "DGtal lobster.vol": (
            DATA / "lobster.vol",
            {"threshold": 40, "largest": True, "min_volume": 8},
        ),
    }


def row(name: str, source: object, options: dict) -> str:
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = facetize.simplify(source, progress=False, **options)
    seconds = time.perf_counter() - start
    report = result.report
    times = report["timings"]
    l1 = report.get("l1_fraction")
    cells = [
        name,
        f"{report['surfels']:,}".replace(",", " "),
        f"{report['segments']:,}".replace(",", " "),
        f"{report['faces']:,}".replace(",", " "),
        str(len(result.facets.solids())),
        f"{report['genus']} ({report['voxel_genus']})",
        f"{times['segment']:.2f} s",
        f"{times['facets']:.1f} s",
        f"{times['brep']:.1f} s",
        "yes" if report["valid"] and report["closed"] else "NO",
        f"{100 * report['volume_error']:.2f} %",
        "-" if l1 is None else f"{100 * l1:.1f} %",
        f"{report['distance_checked'] / report['pitch']:.2f}",
        f"{seconds:.1f} s",
    ]
    return "| " + " | ".join(cells) + " |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", help="names (substrings) of the inputs to run")
    args = parser.parse_args()
    print(
        "| input | surfels | segments | faces | solids | genus (voxels) | segment | facets "
        "| B-rep | valid, closed | volume error | L1 voxels | checked distance / pitch | total |"
    )
    print("|" + "---|" * 14)
    for name, (source, options) in inputs().items():
        if args.only and not any(part in name for part in args.only):
            continue
        print(row(name, source, options), flush=True)


if __name__ == "__main__":
    main()
