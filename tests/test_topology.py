"""Surface components, Euler characteristic and genus of voxelised real parts."""

from __future__ import annotations

import cadquery as cq
import numpy as np
import pytest

from facetize import VoxelGrid, mesh_of, surface_components, surfels, voxelise


def components_of(part: cq.Workplane, resolution: int = 64):
    grid = voxelise(mesh_of(part), resolution=resolution)
    return grid, surface_components(surfels(grid))


def torus() -> cq.Workplane:
    return cq.Workplane("XY").add(cq.Solid.makeTorus(20, 6))


def hollow_sphere() -> cq.Workplane:
    return cq.Workplane("XY").sphere(20).cut(cq.Workplane("XY").sphere(12))


def bracket_with_two_holes() -> cq.Workplane:
    plate = cq.Workplane("XY").box(60, 30, 8)
    return plate.faces(">Z").workplane().pushPoints([(-15, 0), (15, 0)]).hole(10)


@pytest.mark.parametrize(
    ("build", "genera", "cavities"),
    [
        (torus, [1], 0),
        (hollow_sphere, [0, 0], 1),
        (bracket_with_two_holes, [2], 0),
        (lambda: cq.Workplane("XY").box(30, 20, 10), [0], 0),
    ],
    ids=["torus", "hollow_sphere", "bracket_two_holes", "box"],
)
def test_parts_are_told_apart_by_their_topology(build, genera, cavities) -> None:
    grid, (labels, components) = components_of(build())
    assert sorted(c.genus for c in components) == genera
    assert sum(c.cavity for c in components) == cavities
    for c in components:
        assert c.euler == 2 - 2 * c.genus
    # Each surfel belongs to one component and the counts add up.
    assert len(labels) == sum(c.surfels for c in components)
    assert np.bincount(labels).tolist() == [c.surfels for c in components]
    # The signed volumes of the shells add up to the set voxels (cavities negative).
    assert sum(c.volume for c in components) == grid.count()


def test_cavity_volume_matches_the_voxel_count_of_the_hole() -> None:
    # Independent oracle: the voxels of the cavity are the unset voxels not reachable
    # from the grid border (scipy's 6-connected labelling).
    from scipy import ndimage

    grid, (_, components) = components_of(hollow_sphere())
    empty, _ = ndimage.label(~grid.occupancy)
    border = set(np.unique(np.concatenate([empty[0].ravel(), empty[-1].ravel()])))
    hole = sum(int((empty == k).sum()) for k in np.unique(empty) if k and k not in border)
    (cavity,) = [c for c in components if c.cavity]
    assert -cavity.volume == hole > 0


def test_two_voxels_sharing_an_edge_form_one_surface() -> None:
    occupancy = np.zeros((4, 4, 3), bool)
    occupancy[1, 1, 1] = occupancy[2, 2, 1] = True
    _, components = surface_components(surfels(VoxelGrid(np.zeros(3), 1.0, occupancy.copy())))
    assert [(c.surfels, c.genus, c.volume) for c in components] == [(12, 0, 2)]
    occupancy[2, 2, 1] = False
    occupancy[2, 2, 2] = True  # now only a vertex is shared: two spheres
    _, components = surface_components(surfels(VoxelGrid(np.zeros(3), 1.0, occupancy)))
    assert [(c.surfels, c.genus) for c in components] == [(6, 0), (6, 0)]
