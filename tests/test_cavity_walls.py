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


def _is_two_manifold(cells: set) -> bool:
    """Oracle: whether the union of the cubes `cells` has a 2-manifold boundary.

    Every edge of the boundary squares is in exactly two of them, and around every
    vertex the squares through it form one cycle (joined through the edges they share).
    """
    squares = []
    for x, y, z in cells:
        for axis in range(3):
            for side in (0, 1):
                beyond = [x, y, z]
                beyond[axis] += 1 if side else -1
                if tuple(beyond) in cells:
                    continue
                base = [x, y, z]
                base[axis] += side
                a, b = [o for o in range(3) if o != axis]
                ring = []
                for da, db in ((0, 0), (1, 0), (1, 1), (0, 1)):
                    p = list(base)
                    p[a] += da
                    p[b] += db
                    ring.append(tuple(p))
                squares.append(ring)
    edges: dict = {}
    at_vertex: dict = {}
    for n, ring in enumerate(squares):
        for i in range(4):
            edge = frozenset((ring[i], ring[(i + 1) % 4]))
            edges.setdefault(edge, []).append(n)
            at_vertex.setdefault(ring[i], []).append(n)
    if any(len(owners) != 2 for owners in edges.values()):
        return False
    for vertex, around in at_vertex.items():
        # Squares through the vertex, joined when they share an edge at the vertex.
        seen, todo = {around[0]}, [around[0]]
        while todo:
            n = todo.pop()
            for edge, owners in edges.items():
                if vertex in edge and n in owners:
                    for m in owners:
                        if m not in seen:
                            seen.add(m)
                            todo.append(m)
        if len(seen) != len(around):
            return False
    return True


@pytest.mark.parametrize("seed", range(40))
def test_a_pinch_is_found_exactly_where_the_cubes_are_no_manifold(seed) -> None:
    rng = np.random.default_rng(seed)
    box = rng.random((3, 3, 3)) < rng.uniform(0.3, 0.7)
    cells = {tuple(int(c) for c in v) for v in np.argwhere(box)}
    if not cells:
        return
    pinch = cavity_walls._pinch(cells)
    assert (pinch == []) == _is_two_manifold(cells)
    # Every cell offered lies in the pinch's square or block, outside `cells`.
    assert all(c not in cells for c in pinch)
    # Opening up in a grid where every other voxel is material gives a manifold.
    grid = VoxelGrid(np.zeros(3), 1.0, np.ones((5, 5, 5), bool))
    hollow = np.array(sorted(cells)) + 1
    opened = cavity_walls.opened_up(grid, hollow)
    if opened is not None:
        assert (opened[: len(hollow)] == hollow).all()
        assert _is_two_manifold({tuple(v) for v in opened.tolist()})


#: Hollow (6, 5, 4) and (7, 6, 4) diagonal across the edge x = 7, y = 6 (joined
#: through the layer above), (7, 5, 4) and (6, 6, 4) set; 8 voxels, so not a speck.
PINCHED = [(5, 5, 4), (6, 5, 4), (6, 5, 5), (7, 5, 5), (7, 6, 5), (7, 6, 4), (7, 7, 4), (8, 6, 4)]


def test_a_pinched_cavity_opens_up_by_the_voxel_with_most_faces_on_it() -> None:
    grid = VoxelGrid(np.zeros(3), 1.0, _block(PINCHED))
    opened = cavity_walls.opened_up(grid, np.array(PINCHED))
    # (7, 5, 4) has three faces on the cavity, (6, 6, 4) two.
    assert opened[len(PINCHED) :].tolist() == [[7, 5, 4]]
    # No material to open it with (the other cells are a second void): none.
    occupancy = _block(PINCHED)
    occupancy[7, 5, 4] = occupancy[6, 6, 4] = False
    assert (
        cavity_walls.opened_up(VoxelGrid(np.zeros(3), 1.0, occupancy), np.array(PINCHED)) is None
    )


def test_a_lost_pinched_cavity_gets_the_wall_of_its_opened_up_voxels() -> None:
    from facetize.backends.ocp import shape_report
    from facetize.brep import to_shape

    occupancy = _block(PINCHED)
    segmentation, wall, component = _cavity(occupancy)
    assert cavity_walls.wall_shell(segmentation.surfels, wall, facet.EXTRA_PLANE) is None
    sealed = facet.build_facets(segmentation, spike_repair=False)
    standing = facet._Standing.of(sealed, segmentation)
    assert len(standing.lost) == 1
    walled = facet._with_cavity_walls(segmentation, sealed, standing)
    assert len(walled) > len(sealed) and walled.is_watertight()
    assert len(walled.shells()) == 2
    volumes = sorted(walled.shell_volumes(walled.shells()))
    # The cavity and the voxel that opened it up, exactly.
    assert volumes[0] == pytest.approx(-(len(PINCHED) + 1), abs=1e-9)
    assert sum(walled.shell_genera()) == component.genus
    report = shape_report(to_shape(walled), checked=True)
    assert (report["solids"], report["shells"]) == (1, 2)
    assert report["volume"] == pytest.approx(occupancy.sum() - 1, rel=1e-9)


def test_a_thick_cavity_is_not_opened_up() -> None:
    # A 3x3x3 cavity with a pinched bud (the pattern of `PINCHED`): the centre voxel
    # faces no wall surfel, so the wall's voxels are not the whole cavity and its wall,
    # which pinches, does not fit.
    bud = [(9, 5, 4), (9, 5, 5), (10, 5, 5), (10, 6, 5), (10, 6, 4)]
    hollow = _box((6, 5, 4), (3, 3, 3)) + bud
    segmentation, wall, _ = _cavity(_block(hollow))
    surfels = segmentation.surfels
    assert cavity_walls.wall_shell(surfels, wall, facet.EXTRA_PLANE) is None
    voxels = cavity_walls.hollow_voxels(surfels, wall)
    assert len(voxels) == len(hollow) - 1
    assert not cavity_walls._is_whole_cavity(surfels, wall, voxels)
    # Whole: the voxels of `PINCHED` are.
    pinched, pinched_wall, _ = _cavity(_block(PINCHED))
    every = cavity_walls.hollow_voxels(pinched.surfels, pinched_wall)
    assert cavity_walls._is_whole_cavity(pinched.surfels, pinched_wall, every)
