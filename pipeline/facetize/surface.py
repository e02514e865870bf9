"""Digital-surface stage: `VoxelGrid` -> `Surfels` (oriented boundary faces, adjacency)."""

from __future__ import annotations

from . import _core
from .types import Surfels, VoxelGrid


def surfels(grid: VoxelGrid) -> Surfels:
    """Return the oriented surfels of `grid` with their four edge-neighbours each.

    Parameters
    ----------
    grid : VoxelGrid
        The voxel model.

    Returns
    -------
    Surfels
        One surfel per pair (set voxel, unset 6-neighbour), sorted by z, y, x, direction.

    Examples
    --------
    >>> import numpy as np
    >>> from facetize import VoxelGrid, surfels
    >>> occupancy = np.zeros((3, 3, 3), bool); occupancy[1, 1, 1] = True
    >>> len(surfels(VoxelGrid(np.zeros(3), 1.0, occupancy)))
    6
    """
    voxel, direction, neighbours = _core.surfels(grid.flat_x_fastest(), grid.shape)
    return Surfels(grid, voxel, direction, neighbours)
