"""Digital-surface stage: `VoxelGrid` -> `Surfels` (oriented boundary faces, adjacency)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
    voxel, direction, neighbours = _core.surfels(grid.words, grid.shape)
    return Surfels(grid, voxel, direction, neighbours)


@dataclass(frozen=True)
class SurfaceComponent:
    """One connected component of a digital surface (a closed orientable surface).

    Attributes
    ----------
    surfels : int
        Number of surfels (faces of the surfel complex).
    euler : int
        Euler characteristic ``V - E + F`` of the surfel complex (2 for a sphere).
    genus : int
        ``(2 - euler) / 2``: 0 for a sphere, 1 for a torus, 2 for a bracket with two holes.
    volume : int
        Signed volume it encloses, in voxels: positive for the outside of a solid,
        negative for the wall of a cavity.
    cavity : bool
        Whether it bounds a cavity (an inner shell).
    """

    surfels: int
    euler: int
    genus: int
    volume: int
    cavity: bool


def surface_components(surface: Surfels) -> tuple[np.ndarray, list[SurfaceComponent]]:
    """Split a digital surface into connected components with their topology.

    Parameters
    ----------
    surface : Surfels
        Surfels with their bel adjacency (from `surfels`).

    Returns
    -------
    labels : (n,) uint32
        Component index of each surfel.
    components : list of SurfaceComponent
        Ordered by their first surfel (z, y, x order), so the first one is the lowest.

    Examples
    --------
    >>> import numpy as np
    >>> from facetize import VoxelGrid, surfels
    >>> ring = np.zeros((5, 5, 3), bool); ring[1:4, 1:4, 1] = True; ring[2, 2, 1] = False
    >>> _, (torus,) = surface_components(surfels(VoxelGrid(np.zeros(3), 1.0, ring)))
    >>> torus.genus, torus.volume, torus.cavity
    (1, 8, False)
    """
    labels, table = surface.component_table
    components = [
        SurfaceComponent(int(f), int(chi), int(g), int(vol), bool(inner))
        for f, _v, _e, chi, g, vol, inner in table
    ]
    return labels, components


#: Shells enclosing fewer voxels than this are specks the topology leaves out, on both
#: sides: a voxel of noise sealed off as a cavity, which the facet stage drops.
SPECK_VOXELS = 8


def solid_components(surface: Surfels) -> list[SurfaceComponent]:
    """Return the components of `surface` that enclose at least `SPECK_VOXELS` voxels.

    These are the bodies and cavity walls whose topology the result keeps (the facet
    stage's repair and the report's ``voxel_shells`` and ``voxel_genus``).

    Parameters
    ----------
    surface : Surfels
        Surfels with their bel adjacency (from `surfels`).

    Returns
    -------
    list of SurfaceComponent
        In the order of `surface_components`.
    """
    _, components = surface_components(surface)
    return [c for c in components if abs(c.volume) >= SPECK_VOXELS]


def near_surfels(surface: Surfels, points: np.ndarray, radius: float) -> np.ndarray:
    """Return whether some surfel centre lies within `radius` of each point.

    Cheaper than `nearest_surfels` where only the threshold matters: the search stops at
    the first centre found.

    Parameters
    ----------
    surface : Surfels
        The surfels.
    points : (q, 3) float64
        Query points, in model space.
    radius : float
        Distance, in model units (inclusive).

    Returns
    -------
    (q,) bool
        Whether a centre lies within `radius`.
    """
    return surface.centre_index.any_within(
        _doubled(surface, points), _doubled_length(surface, radius)
    )


def surfels_near_each(
    surface: Surfels, points: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """Return, per point, the surfels whose centre lies within `radius` of it.

    Parameters
    ----------
    surface : Surfels
        The surfels.
    points : (q, 3) float64
        Query points, in model space.
    radius : float
        Distance, in model units (inclusive).

    Returns
    -------
    starts : (q + 1,) int64
        The surfels of point ``i`` are ``found[starts[i]:starts[i + 1]]``.
    found : (k,) int64
        Surfel indices, increasing for each point.
    """
    starts, found = surface.centre_index.within_each(
        _doubled(surface, points), _doubled_length(surface, radius)
    )
    return starts, found.astype(np.int64)


def _doubled(surface: Surfels, points: np.ndarray) -> np.ndarray:
    """Model-space points in the surfels' doubled grid coordinates, as the core takes them."""
    return np.ascontiguousarray(surface.grid.to_doubled(np.reshape(points, (-1, 3))))


def _doubled_length(surface: Surfels, length: float) -> float:
    """Return a model-space length in the surfels' doubled grid units (a voxel is 2)."""
    return float(length) * 2.0 / surface.grid.pitch


def nearest_surfels(surface: Surfels, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the distance to the nearest surfel centre of each point, and that surfel.

    Exact nearest-point search over the surfel centres (a bucket grid in the core, built
    once per surface: `Surfels.centre_index`).

    Parameters
    ----------
    surface : Surfels
        The surfels (their centres are the candidates).
    points : (q, 3) float64
        Query points, in model space.

    Returns
    -------
    distance : (q,) float64
        Distance to the nearest centre, in model units (``inf`` without surfels).
    surfel : (q,) int64
        Index of that surfel (the smallest on ties; -1 without surfels).

    Examples
    --------
    >>> import numpy as np
    >>> from facetize import VoxelGrid, surfels
    >>> occupancy = np.zeros((3, 3, 3), bool); occupancy[1, 1, 1] = True
    >>> cube = surfels(VoxelGrid(np.zeros(3), 1.0, occupancy))
    >>> distance, _ = nearest_surfels(cube, np.array([[1.5, 1.5, 4.0]]))
    >>> float(distance[0])  # the +z face's centre is at (1.5, 1.5, 2)
    2.0
    """
    distance, nearest = surface.centre_index.nearest(_doubled(surface, points))
    index = nearest.astype(np.int64)
    index[nearest == np.iinfo(np.uint32).max] = -1
    return distance * (surface.grid.pitch / 2.0), index


def surfels_near(surface: Surfels, points: np.ndarray, radius: float) -> np.ndarray:
    """Return the surfels whose centre lies within `radius` of any of `points`.

    Parameters
    ----------
    surface : Surfels
        The surfels.
    points : (q, 3) float64
        Query points, in model space.
    radius : float
        Distance, in model units (inclusive).

    Returns
    -------
    (k,) int64
        Surfel indices, increasing, without repeats.
    """
    _, found = surfels_near_each(surface, points, radius)
    return np.unique(found)
