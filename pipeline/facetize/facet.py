"""Facet stage: `Segmentation` -> a watertight planar `FacetModel` (arrangement route)."""

from __future__ import annotations

import numpy as np

from . import _core
from .types import FacetModel, Segmentation, area_vector


def build_facets(segmentation: Segmentation) -> FacetModel:
    """Build the watertight planar solid bounded by the segments' planes.

    The grid box is cut by every segment plane into convex cells (exactly, in integer
    arithmetic), each cell is labelled inside or outside by the voxel centres it holds,
    and the faces between inside and outside cells, merged per plane, are the facets.

    Parameters
    ----------
    segmentation : Segmentation
        The segments and their fitted planes.

    Returns
    -------
    FacetModel
        One polygon (with holes) per connected planar region, in model units.

    Raises
    ------
    ResourceError
        When there are more planes than the arrangement allows.
    """
    grid = segmentation.surfels.grid
    rows = np.column_stack([segmentation.normals, segmentation.offsets]).astype(np.int64)
    vertices, loop_vertices, loop_starts, face_loop_starts, face_plane = _core.build_facets(
        grid.words, grid.shape, np.ascontiguousarray(rows)
    )
    xyz = grid.to_model(vertices)
    loops = [
        loop_vertices[loop_starts[n] : loop_starts[n + 1]].astype(np.int64)
        for n in range(len(loop_starts) - 1)
    ]
    faces = [loops[face_loop_starts[f] : face_loop_starts[f + 1]] for f in range(len(face_plane))]
    model_planes = segmentation.planes()[face_plane.astype(np.int64)]
    for f, face in enumerate(faces):
        # The core orients loops counter-clockwise from outside; the plane follows them.
        if area_vector(xyz[face[0]]) @ model_planes[f, :3] < 0:
            model_planes[f] = -model_planes[f]
    return FacetModel(xyz, faces, model_planes, face_plane.astype(np.int64))
