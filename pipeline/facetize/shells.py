"""Which shells of a result stand for which components of the voxel surface.

The voxel surface (its components: bodies and cavity walls, with their genus) is what a
result should keep; where a feature is thinner than the planes can follow the cell
labels can cut it off, seal a small cavity or open a tunnel. The report compares the
two (`topology`), and the facet stage looks for the cavities the planes lost
(`unmatched_components`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .surface import SPECK_VOXELS, SurfaceComponent, nearest_surfels, surface_components
from .types import FacetModel, Segmentation, Surfels


@dataclass(frozen=True)
class ShellMatch:
    """A result's shells matched with the components of its voxel surface.

    Attributes
    ----------
    labels : (n,) int
        Per surfel its component (`surface_components`).
    components : list of SurfaceComponent
        The voxel surface's components.
    counted : (c,) bool
        Whether each component counts (encloses at least `SPECK_VOXELS` voxels).
    shells : list of list of int
        The result's shells (faces each).
    volumes : list of float
        The signed volume each shell encloses (`FacetModel.shell_volumes`).
    along : list of int
        Per shell the component most of its vertices' nearest surfel centres are on.
    kept : list of int
        The shells that count, increasing.
    """

    labels: np.ndarray
    components: list[SurfaceComponent]
    counted: np.ndarray
    shells: list[list[int]]
    volumes: list[float]
    along: list[int]
    kept: list[int]


def match_shells(
    segmentation: Segmentation, facets: FacetModel, nearest: np.ndarray | None = None
) -> ShellMatch:
    """Match the shells of `facets` with the components of the voxel surface.

    `nearest` is the nearest surfel of each vertex (`nearest_surfels`'s second array),
    when the caller has it.

    A component enclosing fewer than `SPECK_VOXELS` voxels is a speck and not counted. A
    shell is counted when it encloses at least that volume, or when it is the largest
    shell along a counted component (its vertices' nearest surfel centres mostly on it)
    that no counted shell lies along: a cavity of 9 voxels whose planes enclose the
    volume of 6 is still that cavity.
    """
    labels, components = surface_components(segmentation.surfels)
    counted = np.array([abs(c.volume) >= SPECK_VOXELS for c in components], dtype=bool)
    shells = facets.shells()
    speck = SPECK_VOXELS * segmentation.surfels.grid.pitch**3
    volumes = facets.shell_volumes(shells)
    along = shell_components(facets, shells, segmentation.surfels, labels, nearest)
    kept = {n for n, volume in enumerate(volumes) if abs(volume) >= speck}
    matched = {along[n] for n in kept}
    # A counted component that no counted shell lies along takes its largest small one.
    for n in sorted(range(len(shells)), key=lambda n: -abs(volumes[n])):
        if along[n] >= 0 and counted[along[n]] and along[n] not in matched:
            kept.add(n)
            matched.add(along[n])
    return ShellMatch(labels, components, counted, shells, volumes, along, sorted(kept))


def topology(segmentation: Segmentation, facets: FacetModel) -> dict[str, Any]:
    """Return the shells and genus of the voxel surface and of the result.

    Counted as `match_shells` counts them.

    Parameters
    ----------
    segmentation : Segmentation
        The segments (their surfels are the voxel surface).
    facets : FacetModel
        The result.

    Returns
    -------
    dict
        ``voxel_shells``, ``voxel_genus`` (summed over components), ``shells``,
        ``genus`` (of the result), ``components_lost`` (counted components of the voxels
        no counted shell lies along: a result can have as many shells as the voxels with
        two along one component and none along another) and ``topology_kept`` (both
        pairs equal and no component lost).
    """
    match = match_shells(segmentation, facets)
    genera = facets.shell_genera([match.shells[n] for n in match.kept])
    keys = {
        "voxel_shells": int(match.counted.sum()),
        "voxel_genus": sum(c.genus for c, big in zip(match.components, match.counted) if big),
        "shells": len(genera),
        "genus": sum(genera),
        "components_lost": len(unmatched_components(match)),
    }
    same = (keys["shells"], keys["genus"]) == (keys["voxel_shells"], keys["voxel_genus"])
    return {**keys, "topology_kept": same and keys["components_lost"] == 0}


def unmatched_components(match: ShellMatch) -> list[int]:
    """Return the counted components (bodies and cavities) no counted shell lies along."""
    found = {match.along[n] for n in match.kept}
    return [i for i in range(len(match.components)) if match.counted[i] and i not in found]


def shell_components(
    facets: FacetModel,
    shells: list[list[int]],
    surface: Surfels,
    labels: np.ndarray,
    nearest: np.ndarray | None = None,
) -> list[int]:
    """Return, per shell, the voxel-surface component most of its vertices are nearest.

    Parameters
    ----------
    facets : FacetModel
        The result.
    shells : list of list of int
        Its shells (`FacetModel.shells`).
    surface : Surfels
        The voxel surface.
    labels : (n,) int
        Per surfel its component (`surface_components`).
    nearest : (v,) int, optional
        The nearest surfel of each vertex, when the caller has it.

    Returns
    -------
    list of int
        Per shell its component (-1 for a shell without a vertex near a surfel).
    """
    if not shells or len(surface) == 0:
        return [-1] * len(shells)
    if nearest is None:
        _, nearest = nearest_surfels(surface, facets.vertices)
    component = np.where(nearest >= 0, labels.astype(np.int64)[np.maximum(nearest, 0)], -1)
    found = []
    for shell in shells:
        votes = component[facets.face_vertices(shell)]
        votes = votes[votes >= 0]
        found.append(int(np.bincount(votes).argmax()) if len(votes) else -1)
    return found
