"""Fidelity of the simplified solids against their originals, as the segmentation issue
measures it.

For each part (mostly planar, at a generic orientation) and resolution it prints: planar
faces in, faces out and their ratio; the share of the original's planar area matched by
an output face of the same plane (normal within 2 degrees, offset within 1.5 pitch), over
all planar faces and for the worst large face; the two-sided Hausdorff distance in
pitches (surface samples, exact point-to-shape distances by OpenCascade); the volume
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

from facetize import FacetizeError, Mesh, mesh_of, simplify
from facetize.backends import ocp
from facetize.demo import demo_part

#: A matched face: normal within this angle, offset within this many pitches.
MAX_ANGLE_DEG = 2.0
MAX_OFFSET_PITCH = 1.5
#: Faces of at least this share of the planar area count as large.
LARGE_FACE_SHARE = 0.05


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


def planar_faces(shape) -> list[tuple[np.ndarray, float, np.ndarray, float]]:
    """(unit outward normal, offset, sample points, area) of each planar face."""
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopoDS import TopoDS

    topods = ocp.as_topods(shape)
    mesh_of(topods)  # triangulates the faces in place
    faces = []
    for face in ocp._explore(topods, TopAbs_FACE):
        face = TopoDS.Face_s(face)
        normal = ocp._outward_normal(face)
        if normal is None:
            continue
        props = GProp_GProps()
        BRepGProp.SurfaceProperties_s(face, props)
        tris = ocp._face_triangles(face)
        if tris is None:
            continue
        vertices, triangles = tris
        offset = -float(vertices[0] @ normal)
        faces.append((normal, offset, (vertices, triangles), float(props.Mass())))
    return faces


def sample_triangles(vertices: np.ndarray, triangles: np.ndarray, n: int, rng) -> np.ndarray:
    """`n` area-uniform random points on a triangle set."""
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    areas = np.linalg.norm(np.cross(b - a, c - a), axis=1) / 2
    pick = rng.choice(len(areas), size=n, p=areas / areas.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    return a[pick] + u[:, None] * (b - a)[pick] + v[:, None] * (c - a)[pick]


def matched_share(part, result, pitch: float, samples: int, rng) -> tuple[float, float]:
    """Area share of the planar faces matched by an output face of the same plane."""
    from scipy.spatial import cKDTree

    facets = result.facets
    planes = facets.planes / np.linalg.norm(facets.planes[:, :3], axis=1)[:, None]
    # Dense samples of the output faces, labelled by face.
    points, labels = [], []
    for index, face in enumerate(facets.faces):
        outline = facets.vertices[face[0]]
        fan = np.array([[0, k, k + 1] for k in range(1, len(outline) - 1)])
        count = max(8, int(samples * 4 / len(facets)))
        points.append(sample_triangles(outline, fan, count, rng))
        labels.append(np.full(count, index))
    tree = cKDTree(np.concatenate(points))
    labels = np.concatenate(labels)
    faces = planar_faces(part)
    total = sum(area for *_, area in faces)
    matched_area, worst_large = 0.0, 1.0
    for normal, offset, (vertices, triangles), area in faces:
        count = max(20, int(samples * area / total))
        probe = sample_triangles(vertices, triangles, count, rng)
        _, nearest = tree.query(probe)
        out = planes[labels[nearest]]
        angle = np.degrees(np.arccos(np.clip(out[:, :3] @ normal, -1, 1)))
        gap = np.abs(out[:, 3] - offset)
        share = float(np.mean((angle <= MAX_ANGLE_DEG) & (gap <= MAX_OFFSET_PITCH * pitch)))
        matched_area += share * area
        if area >= LARGE_FACE_SHARE * total:
            worst_large = min(worst_large, share)
    return matched_area / total, worst_large


def hausdorff(part, result, samples: int, rng) -> float:
    """Two-sided Hausdorff distance estimated from surface samples (exact distances)."""
    source = mesh_of(part)
    there = ocp.distances_to_shape(
        sample_triangles(source.vertices, source.triangles, samples, rng), result.shape
    )
    output = mesh_of(result.shape)
    back = ocp.distances_to_shape(
        sample_triangles(output.vertices, output.triangles, samples, rng), part
    )
    return float(max(there.max(), back.max()))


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


def measure(
    name: str,
    resolution: int,
    samples: int,
    kind: str = "brep",
    noise: float = 0.25,
    thickness: str = "1",
) -> dict:
    part = PARTS[name]()
    rng = np.random.default_rng(1)
    planar = len(planar_faces(part))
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
    share, worst = matched_share(part, result, pitch, samples, rng)
    return {
        "part": name,
        "planar faces": planar,
        "faces out": report["faces"],
        "ratio": report["faces"] / planar,
        "area matched": share,
        "worst large face": worst,
        "Hausdorff / pitch": hausdorff(part, result, samples // 4, rng) / pitch,
        "volume error %": 100 * report["volume_error"],
        "valid": report["valid"] and report["closed"],
        "seconds": seconds,
    }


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
        row = measure(name, args.resolution, args.samples, args.source, args.noise, thickness)
        if "error" in row:
            print(f"{name} | {row['planar faces']} | error: {row['error']}")
            continue
        print(
            " | ".join(
                f"{row[c]:.3g}" if isinstance(row[c], float) else str(row[c]) for c in columns
            )
        )


if __name__ == "__main__":
    main()
