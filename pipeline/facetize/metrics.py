"""Fidelity of a simplified solid against its original B-rep.

The segmentation issue's figures: the share of the original's planar area that an output
face of the same plane covers, over all planar faces and for the worst large face, and
the two-sided Hausdorff distance. Both sample the surfaces at random (seeded) and decide
each sample exactly: a sample of an original face is matched when it lies inside the
polygon (outer loop less its holes) of an output face whose normal is within
`max_angle` degrees of the face's and whose plane passes within `max_offset` of the
sample; distances are OpenCascade's (``BRepExtrema_DistShapeShape``), the farthest
confirmed at nudged copies of its point (`largest_distance`: OpenCascade's face
classifier misplaces rare points).

Needs OpenCascade (OCP); importing this module loads it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .backends import ocp
from .types import FacetModel, inside_loops, plane_basis

__all__ = [
    "hausdorff",
    "inside_loops",
    "largest_distance",
    "matched_area",
    "planar_faces",
    "sample_triangles",
]

#: Matching tolerances of the segmentation issue: normal within 2 degrees, plane within
#: 1.5 pitch of the sample.
MAX_ANGLE_DEG = 2.0
MAX_OFFSET_PITCH = 1.5
#: Faces of at least this share of the planar area count as large.
LARGE_FACE_SHARE = 0.05


@dataclass(frozen=True)
class PlanarFace:
    """A planar face of a B-rep: unit outward normal, area and its triangulation."""

    normal: np.ndarray
    area: float
    vertices: np.ndarray
    triangles: np.ndarray


def planar_faces(shape: object) -> list[PlanarFace]:
    """Return the planar faces of a shape, triangulated.

    Parameters
    ----------
    shape : cadquery.Workplane, cadquery.Shape, build123d.Shape or TopoDS_Shape
        The original part.

    Returns
    -------
    list of PlanarFace
        In OpenCascade's exploration order; curved faces are left out.
    """
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopoDS import TopoDS

    topods = ocp.triangulated(shape)
    faces = []
    for explored in ocp._explore(topods, TopAbs_FACE):
        face = TopoDS.Face_s(explored)
        normal = ocp._outward_normal(face)
        triangulated = ocp._face_triangles(face)
        if normal is None or triangulated is None:
            continue
        props = GProp_GProps()
        BRepGProp.SurfaceProperties_s(face, props)
        faces.append(PlanarFace(normal, float(props.Mass()), *triangulated))
    return faces


def sample_triangles(
    vertices: np.ndarray, triangles: np.ndarray, count: int, rng: np.random.Generator
) -> np.ndarray:
    """Return `count` area-uniform random points (count, 3) on a triangle set."""
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    areas = np.linalg.norm(np.cross(b - a, c - a), axis=1) / 2
    pick = rng.choice(len(areas), size=count, p=areas / areas.sum())
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    return a[pick] + u[:, None] * (b - a)[pick] + v[:, None] * (c - a)[pick]


def _covered(
    samples: np.ndarray, normal: np.ndarray, facets: FacetModel, tol: float
) -> np.ndarray:
    """Whether each sample lies in an output face of the same plane (see the module)."""
    covered = np.zeros(len(samples), dtype=bool)
    cos_max = np.cos(np.radians(MAX_ANGLE_DEG))
    for loops, plane in zip(facets.faces, facets.planes):
        out_normal = plane[:3] / np.linalg.norm(plane[:3])
        if out_normal @ normal < cos_max:
            continue
        near = np.abs(samples @ plane[:3] + plane[3]) / np.linalg.norm(plane[:3]) <= tol
        if not near.any():
            continue
        frame = plane_basis(out_normal)
        polygon = [facets.vertices[loop] @ frame.T for loop in loops]
        todo = near & ~covered
        covered[todo] = inside_loops(samples[todo] @ frame.T, polygon)
    return covered


def matched_area(
    original: object, facets: FacetModel, pitch: float, samples: int = 4000, seed: int = 1
) -> tuple[float, float]:
    """Share of the original's planar area matched by output faces of the same plane.

    Parameters
    ----------
    original : cadquery.Workplane, cadquery.Shape, build123d.Shape or TopoDS_Shape
        The part before simplification.
    facets : FacetModel
        The simplified model (``Result.facets``).
    pitch : float
        Voxel pitch of the simplification (the offset tolerance is 1.5 pitch).
    samples : int
        Samples over the planar area (each face gets its share, at least 20).
    seed : int
        Seed of the sampling.

    Returns
    -------
    share : float
        Matched share of all the planar area, in [0, 1].
    worst_large : float
        The smallest matched share among faces of at least 5 % of the planar area.
    """
    rng = np.random.default_rng(seed)
    faces = planar_faces(original)
    total = sum(face.area for face in faces)
    matched, worst_large = 0.0, 1.0
    for face in faces:
        count = max(20, int(samples * face.area / total))
        probe = sample_triangles(face.vertices, face.triangles, count, rng)
        share = float(_covered(probe, face.normal, facets, MAX_OFFSET_PITCH * pitch).mean())
        matched += share * face.area
        if face.area >= LARGE_FACE_SHARE * total:
            worst_large = min(worst_large, share)
    return matched / total, worst_large


def hausdorff(original: object, result: object, samples: int = 1000, seed: int = 1) -> float:
    """Two-sided Hausdorff distance between two shapes' surfaces, from samples.

    The points measured are random samples of each surface and the vertices of both
    meshes: a polyhedron's corners are where it stands farthest from a curved surface it
    approximates, the original's corners where a small feature the result misses stands
    farthest from it, and a random sample almost never falls on one.

    Parameters
    ----------
    original, result : cadquery.Workplane, cadquery.Shape, build123d.Shape or TopoDS_Shape
        The two shapes (for example the part and ``Result.shape``).
    samples : int
        Random points on each surface; each distance is exact (OpenCascade).
    seed : int
        Seed of the sampling.

    Returns
    -------
    float
        The largest distance from a sample of either surface to the other, in model units.
    """
    rng = np.random.default_rng(seed)
    there, back = ocp.mesh_of(original), ocp.mesh_of(result)
    on_original = sample_triangles(there.vertices, there.triangles, samples, rng)
    on_result = sample_triangles(back.vertices, back.triangles, samples, rng)
    corners = np.vstack([there.vertices, back.vertices])
    nudge = NUDGE_SHARE * float(np.linalg.norm(corners.max(axis=0) - corners.min(axis=0)))
    return max(
        largest_distance(np.vstack([on_original, there.vertices]), result, nudge, rng),
        largest_distance(np.vstack([on_result, back.vertices]), original, nudge, rng),
    )


#: Radius, as a share of the shapes' bounding box diagonal, of the nudged copies of a
#: point that `largest_distance` measures again (`hausdorff`).
NUDGE_SHARE = 1e-5

#: Nudged copies measured per point, and most points measured again.
NUDGES = 4
MOST_RECHECKS = 64


def largest_distance(
    points: np.ndarray, shape: object, nudge: float, rng: np.random.Generator
) -> float:
    """Return the largest distance from `points` to the surface of `shape`, confirmed.

    OpenCascade's face classifier can put the projection of a point inside a planar face
    outside it (seen on a face with a notched outer loop and a hole): the distance then
    comes out as the distance to an edge, several voxels for a point on the face. Such a
    point sits in a band far thinner than a voxel, so the farthest point is measured
    again at `NUDGES` copies moved by ``r`` = `nudge`: the distance is 1-Lipschitz, so
    ``min(d, d_copy + r)`` is still an upper bound of the true distance. The farthest
    point is rechecked until it holds its distance (at most `MOST_RECHECKS` times).

    Parameters
    ----------
    points : (n, 3) float64
        Points, in model units.
    shape : cadquery.Workplane, cadquery.Shape, build123d.Shape or TopoDS_Shape
        The target.
    nudge : float
        How far the copies of a point are moved, in model units (far below the
        distances that matter, far above the classifier's tolerance).
    rng : numpy.random.Generator
        Source of the nudge directions.

    Returns
    -------
    float
        The largest distance, in model units (0 without points).
    """
    distances = ocp.distances_to_shape(points, shape)
    if len(distances) == 0:
        return 0.0
    for _ in range(MOST_RECHECKS):
        far = int(distances.argmax())
        steps = rng.normal(size=(NUDGES, 3))
        copies = points[far] + nudge * steps / np.linalg.norm(steps, axis=1)[:, None]
        bound = ocp.distances_to_shape(copies, shape).min() + nudge
        if bound >= distances[far]:
            break
        distances[far] = bound
    return float(distances.max())
