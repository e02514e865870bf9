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
    return FacetModel(xyz, faces, model_planes, face_plane.astype(np.int64))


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


def split_pinched_faces(
    vertices: np.ndarray, faces: list[list[np.ndarray]], face_plane: np.ndarray
) -> tuple[list[list[np.ndarray]], np.ndarray]:
    """Split every hole-free face whose outer loop touches itself at a vertex.

    A planar region of the arrangement can pinch at a vertex (two parts of a face meeting
    at one point); a B-rep wire may not visit a vertex twice, so such a face becomes one
    face per part, on the same plane, when every part turns the same way as the whole.
    Faces with holes, and loops whose parts turn both ways (a hole touching the outer
    boundary), are left as they are.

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
        parts = _split_at_repeats(face[0]) if len(face) == 1 else [face[0]]
        if len(parts) > 1:
            whole = area_vector(vertices[face[0]])
            if any(area_vector(vertices[p]) @ whole <= 0 for p in parts):
                parts = [face[0]]
        if len(parts) == 1:
            out_faces.append(face)
            out_planes.append(plane)
            continue
        for part in parts:
            out_faces.append([part])
            out_planes.append(plane)
    return out_faces, np.asarray(out_planes, dtype=np.int64)
