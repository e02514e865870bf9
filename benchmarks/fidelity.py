"""Fidelity of the simplified solids against their originals, as the segmentation issue
measures it.

For each part (mostly planar, at a generic orientation) and resolution it prints: planar
faces in, faces out and their ratio; the share of the original's planar area matched by
an output face of the same plane (normal within 2 degrees, plane within 1.5 pitch of the
sample; each sample tested against the face's polygon), over all planar faces and for
the worst large face; the two-sided Hausdorff distance in pitches (`--samples` points on
each surface, exact point-to-shape distances by OpenCascade); see `facetize.metrics`; the volume
error; validity and closure; seconds. A part whose facet stage refuses it is listed with
the reason.

With `--source stl` each part is simplified from a fine STL-like tessellation (a tenth
of a pitch) instead of its B-rep; with `--source noisy` from a scan-like mesh: that
tessellation subdivided to edges under half a pitch, every vertex moved by Gaussian noise
of standard deviation `--noise` pitches (0.25 by default), simplified with `--thickness`
(2 by default for noisy input). The curved part (a cylinder with a domed top) has one
planar face, so its ratio and matched area say little: its figures are the faces, the
Hausdorff distance and the volume.

Usage: python benchmarks/fidelity.py [--resolution 192] [--samples 4000]
       [--source brep|stl|noisy] [--noise 0.25] [--thickness 2] [--parts NAME ...]
"""

from __future__ import annotations

import argparse
import time

import cadquery as cq
import numpy as np

from facetize import FacetizeError, Mesh, mesh_of, metrics, simplify
from facetize.demo import demo_part


def tilt(part: cq.Workplane, ax: float = 23.0, ay: float = 31.0, az: float = 11.0):
    """Rotate about x, y and z (degrees) so that no face is axis-aligned."""
    for axis, angle in (((1, 0, 0), ax), ((0, 1, 0), ay), ((0, 0, 1), az)):
        part = part.rotate((0, 0, 0), axis, angle)
    return part


def stepped_block() -> cq.Workplane:
    block = cq.Workplane("XY").box(60, 40, 10, centered=False)
    block = block.union(cq.Workplane("XY").box(40, 40, 10, centered=False).translate((0, 0, 10)))
    return tilt(
        block.union(cq.Workplane("XY").box(20, 40, 10, centered=False).translate((0, 0, 20)))
    )


def star_prism() -> cq.Workplane:
    points = []
    for k in range(10):
        radius = 30 if k % 2 == 0 else 13
        angle = np.pi / 2 + k * np.pi / 5
        points.append((radius * np.cos(angle), radius * np.sin(angle)))
    return tilt(cq.Workplane("XY").polyline(points).close().extrude(15))


def tilted_boxes() -> cq.Workplane:
    a = cq.Workplane("XY").box(50, 20, 20).rotate((0, 0, 0), (0, 0, 1), 17)
    b = cq.Workplane("XY").box(20, 45, 25).rotate((0, 0, 0), (1, 0, 0), 29).translate((10, 5, 5))
    return tilt(a.union(b), 7, 13, 3)


def bracket_with_holes() -> cq.Workplane:
    plate = cq.Workplane("XY").box(70, 40, 8)
    plate = plate.faces(">Z").workplane().pushPoints([(-20, 0), (20, 0)]).rect(10, 10).cutThruAll()
    wall = cq.Workplane("XY").box(8, 40, 30).translate((-31, 0, 19))
    part = plate.union(wall).edges("|Y").edges(">Z").chamfer(3)
    return tilt(part)


PARTS = {
    "demo bracket": demo_part,
    "bracket with holes": bracket_with_holes,
    "stepped block": stepped_block,
    "star prism": star_prism,
    "tilted boxes": tilted_boxes,
}


def domed_cylinder() -> cq.Workplane:
    """A cylinder with a hemispherical top, tilted: the issue's curved part."""
    body = cq.Workplane().cylinder(40, 15).union(cq.Workplane().sphere(15).translate((0, 0, 20)))
    return tilt(body)


PARTS["domed cylinder"] = domed_cylinder


def scan_of(part, pitch: float, noise: float, rng) -> Mesh:
    """A scan-like mesh: fine tessellation, edges under pitch / 2, vertex noise."""
    import trimesh

    fine = mesh_of(part, deflection=pitch / 10)
    vertices, triangles = trimesh.remesh.subdivide_to_size(
        fine.vertices, fine.triangles, max_edge=pitch / 2
    )
    vertices = vertices + rng.normal(0.0, noise * pitch, vertices.shape)
    return Mesh(vertices, triangles)


def source_of(part, kind: str, pitch: float, noise: float, rng):
    """The input given to `simplify`: the B-rep, a fine tessellation or a noisy scan."""
    if kind == "brep":
        return part
    if kind == "stl":
        return mesh_of(part, deflection=pitch / 10)
    return scan_of(part, pitch, noise, rng)


def measure_part(
    part: cq.Workplane,
    name: str,
    resolution: int,
    samples: int,
    kind: str = "brep",
    noise: float = 0.25,
    thickness: str = "1",
    seed: int = 1,
) -> dict:
    """A table row of `part` simplified at `resolution` along its longest side from the
    source `kind` (noise drawn from `seed`): faces, matched area, Hausdorff distance in
    pitches, volume error, validity and seconds; ``error`` where `simplify` refuses it.
    """
    rng = np.random.default_rng(seed)
    planar = len(metrics.planar_faces(part))
    box = part.val().BoundingBox()
    pitch = max(box.xlen, box.ylen, box.zlen) / resolution
    source = source_of(part, kind, pitch, noise, rng)
    start = time.perf_counter()
    try:
        result = simplify(source, pitch=pitch, thickness=thickness, progress=False)
    except FacetizeError as err:
        return {"part": name, "planar faces": planar, "error": str(err)}
    seconds = time.perf_counter() - start
    report = result.report
    pitch = report["pitch"]
    share, worst = metrics.matched_area(part, result.facets, pitch, samples)
    return {
        "part": name,
        "planar faces": planar,
        "faces out": report["faces"],
        "ratio": report["faces"] / planar,
        "area matched": share,
        "worst large face": worst,
        **solid_figures(part, result, samples),
        "seconds": seconds,
    }


def solid_figures(part, result, samples: int) -> dict:
    """The Hausdorff distance in pitches, the volume error and validity of a result."""
    report = result.report
    return {
        "Hausdorff / pitch": metrics.hausdorff(part, result.shape, samples) / report["pitch"],
        "volume error %": 100 * report["volume_error"],
        "valid": report["valid"] and report["closed"],
    }


def table_row(row: dict, columns: list[str]) -> str:
    """One row of a markdown table: floats to three significant digits."""
    return " | ".join(
        f"{row[c]:.3g}" if isinstance(row[c], float) else str(row[c]) for c in columns
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", type=int, default=192)
    parser.add_argument("--samples", type=int, default=4000)
    parser.add_argument("--parts", nargs="*", default=list(PARTS))
    parser.add_argument("--source", choices=("brep", "stl", "noisy"), default="brep")
    parser.add_argument("--noise", type=float, default=0.25, help="pitches (noisy source)")
    parser.add_argument("--thickness", default=None, help="default 1, or 2 for noisy")
    args = parser.parse_args()
    thickness = args.thickness or ("2" if args.source == "noisy" else "1")
    columns = ["part", "planar faces", "faces out", "ratio", "area matched", "worst large face",
               "Hausdorff / pitch", "volume error %", "valid", "seconds"]  # fmt: skip
    print(f"resolution {args.resolution}, source {args.source}, thickness {thickness}")
    print(" | ".join(columns))
    print("|".join("---" for _ in columns))
    for name in args.parts:
        part = PARTS[name]()
        row = measure_part(
            part, name, args.resolution, args.samples, args.source, args.noise, thickness
        )
        if "error" in row:
            print(f"{name} | {row['planar faces']} | error: {row['error']}")
            continue
        print(table_row(row, columns))


if __name__ == "__main__":
    main()
