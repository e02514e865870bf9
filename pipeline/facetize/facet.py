"""Facet stage: `Segmentation` -> a watertight planar `FacetModel` (arrangement route)."""

from __future__ import annotations

import numpy as np

from . import _core
from .types import DIRECTIONS, FacetModel, Segmentation, area_vector

#: How far (in voxels) beyond its segment's box a segment's plane cuts the cells.
REGION_MARGIN = 4


def segment_regions(segmentation: Segmentation, margin: int = REGION_MARGIN) -> np.ndarray:
    """Return each segment's box, widened by `margin` voxels, in doubled grid coordinates.

    Parameters
    ----------
    segmentation : Segmentation
        The segments.
    margin : int
        Voxels added on every side.

    Returns
    -------
    (s, 6) int64
        ``[x0, y0, z0, x1, y1, z1]`` per segment: the voxels on both sides of its surfels.
    """
    surfels = segmentation.surfels
    inner = surfels.voxel.astype(np.int64)
    outer = inner + DIRECTIONS[surfels.direction]
    count = len(segmentation)
    lo = np.full((count, 3), np.iinfo(np.int64).max, dtype=np.int64)
    hi = np.full((count, 3), np.iinfo(np.int64).min, dtype=np.int64)
    labels = segmentation.labels.astype(np.int64)
    for voxels in (inner, outer):
        np.minimum.at(lo, labels, voxels)
        np.maximum.at(hi, labels, voxels)
    return np.hstack([2 * (lo - margin), 2 * (hi + 1 + margin)])


def build_facets(segmentation: Segmentation, *, margin: int | None = REGION_MARGIN) -> FacetModel:
    """Build the watertight planar solid bounded by the segments' planes.

    The grid box is cut by the segment planes into convex cells (exactly, in integer
    arithmetic), each plane cutting only the cells within `margin` voxels of its segment's
    box; each cell is labelled inside or outside by the voxel centres it holds, and the
    faces between inside and outside cells, merged per plane, are the facets.

    Parameters
    ----------
    segmentation : Segmentation
        The segments and their fitted planes.
    margin : int or None
        How far beyond its segment's box each plane cuts, in voxels; ``None`` cuts the
        whole box by every plane (the full arrangement, at most 64 planes).

    Returns
    -------
    FacetModel
        One polygon (with holes) per connected planar region, in model units.

    Raises
    ------
    ResourceError
        When the cells would be too many (more than 64 planes without `margin`).
    """
    grid = segmentation.surfels.grid
    rows = np.column_stack([segmentation.normals, segmentation.offsets]).astype(np.int64)
    regions = None if margin is None else segment_regions(segmentation, margin)
    vertices, loop_vertices, loop_starts, face_loop_starts, face_plane = _core.build_facets(
        grid.words, grid.shape, np.ascontiguousarray(rows), regions
    )
    xyz = grid.to_model(vertices)
    loops = [
        loop_vertices[loop_starts[n] : loop_starts[n + 1]].astype(np.int64)
        for n in range(len(loop_starts) - 1)
    ]
    faces = [loops[face_loop_starts[f] : face_loop_starts[f + 1]] for f in range(len(face_plane))]
    faces, face_plane = split_pinched_faces(xyz, faces, face_plane.astype(np.int64))
    model_planes = segmentation.planes()[face_plane.astype(np.int64)]
    for f, face in enumerate(faces):
        # The core orients loops counter-clockwise from outside; the plane follows them.
        if area_vector(xyz[face[0]]) @ model_planes[f, :3] < 0:
            model_planes[f] = -model_planes[f]
    model = FacetModel(xyz, faces, model_planes, face_plane.astype(np.int64))
    return drop_crumbs(model, grid.pitch**3)


def drop_crumbs(model: FacetModel, voxel_volume: float) -> FacetModel:
    """Drop the shells that enclose less than one voxel, unless every shell does.

    Where the voxel set is only edge- or vertex-connected, the cell labels can cut off a
    sliver holding a voxel centre as a body of its own (or leave such a cavity): a crumb
    smaller than a voxel, which no input feature explains and which a user would not want
    as a separate solid.

    Parameters
    ----------
    model : FacetModel
        A watertight model.
    voxel_volume : float
        The volume of one voxel (pitch cubed).

    Returns
    -------
    FacetModel
        The model without those shells (the same object when nothing is dropped).
    """
    shells = model.shells()
    if len(shells) < 2:
        return model
    volumes = [abs(sum(model._face_volume(f) for f in shell)) for shell in shells]
    kept = [shell for shell, volume in zip(shells, volumes) if volume >= voxel_volume]
    if not kept or len(kept) == len(shells):
        return model
    faces = sorted(f for shell in kept for f in shell)
    used = np.unique(np.concatenate([loop for f in faces for loop in model.faces[f]]))
    remap = np.full(len(model.vertices), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return FacetModel(
        model.vertices[used],
        [[remap[loop] for loop in model.faces[f]] for f in faces],
        model.planes[faces],
        model.segments[faces],
    )


def _split_at_repeats(loop: np.ndarray) -> list[np.ndarray]:
    """Split a closed loop that visits a vertex twice into loops that visit each once."""
    seen: dict[int, int] = {}
    for position, vertex in enumerate(loop.tolist()):
        if vertex in seen:
            start = seen[vertex]
            inner = loop[start:position]
            outer = np.concatenate([loop[:start], loop[position:]])
            return _split_at_repeats(inner) + _split_at_repeats(outer)
        seen[vertex] = position
    return [loop]


def _inside_polygon(point: np.ndarray, polygon: np.ndarray, normal: np.ndarray) -> bool:
    """Whether `point` lies inside the planar `polygon` (even-odd rule, seen along `normal`)."""
    drop = int(np.argmax(np.abs(normal)))
    u, v = [axis for axis in range(3) if axis != drop]
    x, y = point[u], point[v]
    xs, ys = polygon[:, u], polygon[:, v]
    xn, yn = np.roll(xs, -1), np.roll(ys, -1)
    crosses = (ys > y) != (yn > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        at = xs + (y - ys) * (xn - xs) / (yn - ys)
    return bool(np.count_nonzero(crosses & (x < at)) % 2)


def split_pinched_faces(
    vertices: np.ndarray, faces: list[list[np.ndarray]], face_plane: np.ndarray
) -> tuple[list[list[np.ndarray]], np.ndarray]:
    """Split every face whose loops touch themselves at a vertex into simple loops.

    A planar region of the complex can pinch at a vertex: two parts of a face meeting at
    one point, or a hole touching the outer boundary. A B-rep wire may not visit a vertex
    twice, so each loop is cut at its repeated vertices into simple loops; those turning
    like the face are outer boundaries, the others holes, each given to the outer loop
    around it: one face per outer loop, on the same plane.

    Parameters
    ----------
    vertices : (v, 3) float64
        The model's vertices.
    faces : list of list of (k,) int64
        Loops per face (outer first).
    face_plane : (f,) int64
        Plane index of each face.

    Returns
    -------
    faces, face_plane
        The faces with pinched ones split, and their plane indices.
    """
    out_faces, out_planes = [], []
    for face, plane in zip(faces, face_plane.tolist()):
        parts = [part for loop in face for part in _split_at_repeats(loop)]
        if len(parts) == len(face):
            out_faces.append(face)
            out_planes.append(plane)
            continue
        normal = area_vector(vertices[face[0]])
        turning = [area_vector(vertices[part]) @ normal for part in parts]
        outers = [part for part, turn in zip(parts, turning) if turn > 0]
        holes = [part for part, turn in zip(parts, turning) if turn <= 0]
        grouped: list[list[np.ndarray]] = [[outer] for outer in outers]
        for hole in holes:
            centre = vertices[hole].mean(axis=0)
            owner = next(
                (
                    n
                    for n, outer in enumerate(outers)
                    if _inside_polygon(centre, vertices[outer], normal)
                ),
                None,
            )
            if owner is None:
                break
            grouped[owner].append(hole)
        else:
            out_faces.extend(grouped)
            out_planes.extend([plane] * len(grouped))
            continue
        # A lobe outside every outer loop: not a region's boundary; left as it is.
        out_faces.append(face)
        out_planes.append(plane)
    return out_faces, np.asarray(out_planes, dtype=np.int64)
