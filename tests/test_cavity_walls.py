"""The voxel walls of lost cavities: exact shells, added only where they fit."""

from __future__ import annotations

import numpy as np
import pytest

import facetize
from facetize import VoxelGrid, cavity_walls, facet
from facetize.surface import surface_components

#: A staircase cavity whose floor squares at z = 4 touch at a corner only (the voxels
#: (7, 6, 4) and (6, 5, 4) are joined through (7, 5, 4), and (7, 5, 3) below it keeps
#: the corner from being a pinch of the wall: no edge has two hollow voxels diagonal).
CORNER_CONTACT = [(6, 5, 4), (7, 5, 4), (7, 6, 4), (7, 5, 3)]


def _block(hollow: list[tuple[int, int, int]]) -> np.ndarray:
    occupancy = np.zeros((20, 18, 16), bool)
    occupancy[2:18, 2:16, 2:14] = True
    for voxel in hollow:
        occupancy[voxel] = False
    return occupancy


def _box(low: tuple, size: tuple) -> list[tuple[int, int, int]]:
    return [
        (low[0] + i, low[1] + j, low[2] + k)
        for i in range(size[0])
        for j in range(size[1])
        for k in range(size[2])
    ]


#: A ring of 8 voxels around a set one: a torus-shaped cavity, its floor a face with a hole.
RING = [v for v in _box((6, 5, 4), (3, 3, 1)) if v != (7, 6, 4)]


def _cavity(occupancy: np.ndarray):
    segmentation = facetize.segment_planes(
        facetize.surfels(VoxelGrid(np.zeros(3), 1.0, occupancy))
    )
    labels, components = surface_components(segmentation.surfels)
    (cavity,) = [i for i, c in enumerate(components) if c.cavity]
    return segmentation, labels == cavity, components[cavity]


def _planar_pieces(hollow: list[tuple[int, int, int]]) -> int:
    """Oracle: the edge-connected pieces of the cavity's voxel faces within each plane."""
    from scipy import ndimage

    inside = set(hollow)
    count = 0
    for axis in range(3):
        for sign in (1, -1):
            squares: dict[int, list[tuple[int, int]]] = {}
            for v in hollow:
                beyond = list(v)
                beyond[axis] += sign
                if tuple(beyond) in inside:
                    continue
                other = [v[a] for a in range(3) if a != axis]
                squares.setdefault(v[axis], []).append((other[0], other[1]))
            for plane in squares.values():
                image = np.zeros((32, 32), bool)
                for u, w in plane:
                    image[u, w] = True
                count += ndimage.label(image)[1]  # 4-connected: pieces sharing an edge
    return count


@pytest.mark.parametrize(
    "hollow",
    [
        _box((6, 5, 4), (2, 2, 2)),
        _box((6, 5, 4), (3, 3, 1)),
        [(6, 5, 4), (7, 5, 4), (7, 6, 4), (8, 6, 4), (8, 7, 4), (9, 7, 4)],
        CORNER_CONTACT,
        RING,
    ],
    ids=["cube", "flat", "stair", "corner-contact", "ring"],
)
def test_a_wall_shell_is_the_cavity_exactly(hollow) -> None:
    segmentation, wall, component = _cavity(_block(hollow))
    shell = cavity_walls.wall_shell(segmentation.surfels, wall, facet.EXTRA_PLANE)
    assert shell is not None
    assert shell.is_watertight() and len(shell.shells()) == 1
    assert shell.shell_genera() == [component.genus]
    # The volume of the voxels, exactly (oriented outward from the material: negative).
    assert shell.volume() == pytest.approx(-len(hollow), abs=1e-9)
    # One face per planar piece of the wall, each on its voxel plane.
    assert len(shell) == _planar_pieces(hollow)
    assert shell.max_plane_distance() < 1e-12
    # No vertex inside a straight run of an edge: every vertex is a corner of a face.
    assert len(shell.vertices) < 4 * len(shell)


def test_a_wall_meeting_itself_at_an_edge_is_no_shell() -> None:
    # (6, 5, 4) and (7, 6, 4) are hollow, (7, 5, 4) and (6, 6, 4) set: diagonal across
    # the edge x = 7, y = 6 (joined through the layer above), so four of the wall's
    # squares meet there, which no 2-manifold shell has.
    hollow = [(6, 5, 4), (6, 5, 5), (7, 5, 5), (7, 6, 5), (7, 6, 4)]
    segmentation, wall, _ = _cavity(_block(hollow))
    assert cavity_walls.wall_shell(segmentation.surfels, wall, facet.EXTRA_PLANE) is None


@pytest.mark.parametrize(
    "hollow",
    [_box((6, 5, 4), (2, 2, 2)), _box((6, 5, 4), (3, 3, 1)), RING],
    ids=["cube", "flat", "ring"],
)
def test_a_lost_cavity_gets_its_wall_where_it_fits(hollow) -> None:
    from facetize.brep import to_shape

    occupancy = _block(hollow)
    segmentation, wall, component = _cavity(occupancy)
    # Without the repairs (no cavity planes) the cell labels seal the cavity.
    sealed = facet.build_facets(segmentation, spike_repair=False)
    standing = facet._Standing.of(sealed, segmentation)
    assert len(standing.lost) == 1
    walled = facet._with_cavity_walls(segmentation, sealed, standing)
    assert walled.is_watertight()
    assert len(walled.shells()) == 2
    assert facet._Standing.of(walled, segmentation).lost == []
    volumes = sorted(walled.shell_volumes(walled.shells()))
    assert volumes[0] == pytest.approx(-len(hollow), abs=1e-9)
    assert sum(walled.shell_genera()) == component.genus
    assert sum(volumes) == pytest.approx(occupancy.sum(), abs=1e-6)
    assert (walled.segments[len(sealed) :] == facet.EXTRA_PLANE).all()
    # OpenCascade's own check: `to_shape` raises unless BRepCheck_Analyzer passes.
    from facetize.backends.ocp import shape_report

    report = shape_report(to_shape(walled), checked=True)
    assert (report["solids"], report["shells"]) == (1, 2)
    assert report["volume"] == pytest.approx(occupancy.sum(), rel=1e-9)
    # The same wall does not fit twice: the first one's faces lie on the voxels.
    again = cavity_walls.cavity_wall(
        walled, segmentation.surfels, wall, component.genus, facet.EXTRA_PLANE
    )
    assert again is None


def test_a_wall_outside_the_material_does_not_fit() -> None:
    segmentation, wall, component = _cavity(_block(_box((6, 5, 4), (2, 2, 2))))
    # A closed model clear of the cavity's voxels, but not around them: a block beside.
    beside = np.zeros((50, 18, 16), bool)
    beside[30:40, 2:10, 2:10] = True
    model = facetize.simplify(VoxelGrid(np.zeros(3), 1.0, beside), progress=False).facets
    assert model.volume() == pytest.approx(beside.sum())
    fits = cavity_walls.cavity_wall(
        model, segmentation.surfels, wall, component.genus, facet.EXTRA_PLANE
    )
    assert fits is None


def test_a_wall_meeting_a_face_does_not_fit() -> None:
    hollow = _box((6, 5, 4), (2, 2, 2))
    segmentation, wall, component = _cavity(_block(hollow))
    sealed = facet.build_facets(segmentation, spike_repair=False)
    args = (segmentation.surfels, wall, component.genus, facet.EXTRA_PLANE)
    assert cavity_walls.cavity_wall(sealed, *args) is not None
    # A one-voxel void at the cavity's far corner: its faces meet the cavity's voxels,
    # while the parity ray from the first voxel (6, 5, 4) still starts in material.
    speck, speck_wall, _ = _cavity(_block([(7, 6, 5)]))
    void = cavity_walls.wall_shell(speck.surfels, speck_wall, facet.EXTRA_PLANE)
    crowded = cavity_walls.joined(sealed, void)
    assert cavity_walls.inside_solid(crowded, np.array([6.5, 5.5, 4.5]) + cavity_walls.RAY_START)
    assert cavity_walls.cavity_wall(crowded, *args) is None


@pytest.mark.parametrize("seed", range(3))
def test_inside_solid_agrees_with_the_voxels(seed) -> None:
    # Oracle: the voxel set itself. The model of an L-shaped block with a cavity, built
    # by the pipeline, holds exactly the set voxels' centres (its faces lie on voxel
    # planes).
    occupancy = _block(_box((6, 5, 4), (3, 3, 3)))
    occupancy[2:9, 10:16, 2:14] = False  # an L
    result = facetize.simplify(VoxelGrid(np.zeros(3), 1.0, occupancy), progress=False)
    rng = np.random.default_rng(seed)
    voxels = rng.integers(0, [20, 18, 16], size=(40, 3))
    for v in voxels:
        point = v + 0.5 + cavity_walls.RAY_START
        assert cavity_walls.inside_solid(result.facets, point) == bool(occupancy[tuple(v)])
