"""Random mostly planar parts at random orientations against the segmentation issue's
fidelity targets.

The issue's parts are tested on shapes the code has not seen; this draws such shapes:
brackets (a plate with 1-3 rectangular holes, a wall, a chamfer), stepped blocks of 2-4
steps, star prisms of 5-8 points and unions of 2-3 turned boxes, each turned at random,
voxelised at 192 along its longest side. Each line is one part and the targets it misses
(valid and closed; faces at most 1.25 times the planar faces; matched area at least 0.9
and every large face at least 0.8; Hausdorff distance at most 1.5 pitch; volume within
1.5 %; for `--source noisy`, Gaussian vertex noise of 0.25 pitch simplified with thick
planes, only validity and faces at most 1.5 times the planar ones, as the issue asks),
then a count of misses per family. Draws are
reproducible: part `k` of family `f` comes from seed ``1000 k + crc32(f) % 997``.

Usage: python benchmarks/random_parts.py [--seeds 0 30] [--source brep|stl|noisy]
       [--families bracket stepped star boxes]
"""

from __future__ import annotations

import argparse
import zlib
from collections import Counter

import cadquery as cq
import numpy as np
from fidelity import measure_part, tilt


def bracket(rng: np.random.Generator) -> cq.Workplane:
    """A plate with 1-3 rectangular holes, a wall at one end, its top edge chamfered."""
    length, width, thick = rng.uniform(50, 90), rng.uniform(30, 50), rng.uniform(6, 12)
    plate = cq.Workplane("XY").box(length, width, thick)
    holes = int(rng.integers(1, 4))
    xs = np.linspace(-length / 3, length / 3, holes) if holes > 1 else [rng.uniform(-10, 10)]
    side = rng.uniform(6, 12)
    centres = [(float(x), float(rng.uniform(-width / 6, width / 6))) for x in xs]
    plate = (
        plate.faces(">Z")
        .workplane()
        .pushPoints(centres)
        .rect(side, side * rng.uniform(0.7, 1.3))
        .cutThruAll()
    )
    height, wall_thick = rng.uniform(20, 40), rng.uniform(6, 10)
    wall = cq.Workplane("XY").box(wall_thick, width, height)
    wall = wall.translate((-length / 2 + wall_thick / 2, 0, height / 2 + thick / 2))
    part = plate.union(wall)
    try:
        return part.edges("|Y").edges(">Z").chamfer(rng.uniform(1.5, 4))
    except Exception:  # noqa: BLE001 - OpenCascade refuses some chamfers; keep the part
        return part


def stepped(rng: np.random.Generator) -> cq.Workplane:
    """A block of 2-4 steps."""
    steps = int(rng.integers(2, 5))
    length, width, height = rng.uniform(50, 80), rng.uniform(30, 50), rng.uniform(6, 12)
    part = None
    for k in range(steps):
        block = cq.Workplane("XY").box(length * (1 - k / steps), width, height, centered=False)
        block = block.translate((0, 0, k * height))
        part = block if part is None else part.union(block)
    return part


def star(rng: np.random.Generator) -> cq.Workplane:
    """A star prism of 5-8 points."""
    points = int(rng.integers(5, 9))
    outer = rng.uniform(25, 35)
    inner = outer * rng.uniform(0.35, 0.6)
    corners = []
    for i in range(2 * points):
        radius = outer if i % 2 == 0 else inner
        angle = np.pi / 2 + i * np.pi / points
        corners.append((radius * np.cos(angle), radius * np.sin(angle)))
    return cq.Workplane("XY").polyline(corners).close().extrude(rng.uniform(10, 20))


def boxes(rng: np.random.Generator) -> cq.Workplane:
    """The union of 2-3 boxes, each turned by up to 40 degrees about each axis and moved."""
    part = None
    for _ in range(int(rng.integers(2, 4))):
        box = cq.Workplane("XY").box(*rng.uniform(15, 50, 3))
        for axis in ((1, 0, 0), (0, 1, 0), (0, 0, 1)):
            box = box.rotate((0, 0, 0), axis, float(rng.uniform(0, 40)))
        box = box.translate(tuple(rng.uniform(-8, 8, 3)))
        part = box if part is None else part.union(box)
    return part


FAMILIES = {"bracket": bracket, "stepped": stepped, "star": star, "boxes": boxes}


def draw(family: str, seed: int) -> cq.Workplane:
    """Part `seed` of `family`, turned at random."""
    rng = np.random.default_rng(1000 * seed + zlib.crc32(family.encode()) % 997)
    return tilt(FAMILIES[family](rng), *rng.uniform(0, 90, 3))


def misses(part: cq.Workplane, source: str, seed: int) -> tuple[list[str], str]:
    """The targets `part` misses, and a line of its figures."""
    thickness = "2" if source == "noisy" else "1"
    row = measure_part(part, "", 192, 4000, source, 0.25, thickness, seed)
    if "error" in row:
        return ["error"], f"error: {row['error']}"
    checks = {
        "valid": row["valid"],
        "faces": row["ratio"] <= (1.5 if source == "noisy" else 1.25),
    }
    if source != "noisy":  # the issue asks only for the face count of noisy scans
        checks |= {
            "area": row["area matched"] >= 0.9,
            "large face": row["worst large face"] >= 0.8,
            "Hausdorff": row["Hausdorff / pitch"] <= 1.5,
            "volume": abs(row["volume error %"]) <= 1.5,
        }
    line = (
        f"planar {row['planar faces']}, faces {row['faces out']}, "
        f"area {row['area matched']:.3f}, worst {row['worst large face']:.3f}, "
        f"Hausdorff {row['Hausdorff / pitch']:.2f} pitch, "
        f"volume {row['volume error %']:.3f} %, {row['seconds']:.1f} s"
    )
    return [name for name, ok in checks.items() if not ok], line


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs=2, default=(0, 30), metavar=("FROM", "TO"))
    parser.add_argument("--source", choices=("brep", "stl", "noisy"), default="brep")
    parser.add_argument("--families", nargs="*", default=list(FAMILIES), choices=FAMILIES)
    args = parser.parse_args()
    failed: Counter[str] = Counter()
    drawn: Counter[str] = Counter()
    for seed in range(*args.seeds):
        for family in args.families:
            missed, line = misses(draw(family, seed), args.source, seed)
            drawn[family] += 1
            failed[family] += bool(missed)
            status = f"MISSES {', '.join(missed)}" if missed else "ok"
            print(f"{family} {seed}: {line}: {status}", flush=True)
    for family in args.families:
        print(f"{family}: {failed[family]} of {drawn[family]} miss a target")


if __name__ == "__main__":
    main()
