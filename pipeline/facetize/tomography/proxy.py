"""The planar proxy of a reconstruction: a B-rep with one face per fitted plane.

The planes of the piecewise-planar prior cut space into convex cells, and the cells the
mesh mostly fills make the planar solid (`planar.planar_solid`, as voxels). Rather than
segmenting those voxels again, which finds the planes back up to the voxels but adds a
sliver face at sharp edges where the voxel staircase makes a segment of its own (0.1 %
of the area, 20-30 degrees off every plane: 9-15 faces for the 8-10 of the parts in the
benchmark), the planes themselves, rounded to integers in the grid's doubled coordinates
(normals within 0.03 degree, parallel planes kept parallel), go to the exact facet stage
of the core with the planar solid's voxels labelling the cells: each face lies on one of
the planes.
"""

from __future__ import annotations

import numpy as np

from ..types import FacetModel, VoxelGrid

#: Largest component of a rounded normal: the rounding turns a normal by at most about
#: ``1 / NORMAL_SCALE`` radian (0.03 degree at 2^11).
NORMAL_SCALE = 2**11


def grid_rows(planes: np.ndarray, grid: VoxelGrid) -> np.ndarray:
    """Return `planes` as integer rows ``[a, b, c, d]`` in `grid`'s doubled coordinates.

    Parameters
    ----------
    planes : (k, 4) float64
        Unit normals and offsets in model space, ``n . x + d = 0``.
    grid : VoxelGrid
        Model point ``x = origin + pitch X / 2`` at doubled grid coordinate ``X``.

    Returns
    -------
    (k, 4) int64
        ``a X + b Y + c Z + d = 0``, same orientation. A normal and its negative (two
        parallel planes) round to opposite integer vectors.
    """
    planes = np.asarray(planes, dtype=np.float64).reshape(-1, 4)
    normals = planes[:, :3] / np.linalg.norm(planes[:, :3], axis=1)[:, None]
    offsets = planes[:, 3] / np.linalg.norm(planes[:, :3], axis=1)
    # n . (origin + pitch X / 2) + d = 0, scaled so that the largest component is fixed.
    scale = NORMAL_SCALE / np.abs(normals).max(axis=1)
    integer = np.rint(normals * scale[:, None])
    # The offset of the rounded plane through the same point of the grid's centre.
    centre = grid.origin + grid.pitch * np.asarray(grid.shape, dtype=np.float64) / 2.0
    nearest = centre - (normals @ centre + offsets)[:, None] * normals
    doubled = 2.0 * (nearest - grid.origin) / grid.pitch
    d = -np.rint(np.einsum("ij,ij->i", integer, doubled))
    return np.c_[integer, d].astype(np.int64)


def planar_model(grid: VoxelGrid, planes: np.ndarray) -> FacetModel:
    """Return the B-rep model of the voxels of `grid` bounded by `planes`.

    Parameters
    ----------
    grid : VoxelGrid
        The planar solid (`planar.planar_solid`): voxels whose boundary follows the
        planes; its border layers must be empty.
    planes : (k, 4) float64
        At most 64 planes, unit normals and offsets in model space.

    Returns
    -------
    FacetModel
        Each face on one of `planes` (`segments` holds its row in `planes`), or, where
        the planes leave a cell open, on the planar solid's box (rows from ``k`` on).
    """
    from ..facet import build_closed, core_faces

    # Where the planes leave a cell open (a sliver between two nearly parallel planes that
    # runs out of the part, cut by the planar solid's box), the box closes it.
    rows = grid_rows(planes, grid)
    built, rows, _ = build_closed(grid, rows, np.argwhere(grid.occupancy))
    xyz, faces, face_row, planes = core_faces(built, rows, grid)
    return FacetModel(xyz, faces, planes, face_row)
