"""Chamfer planes across far vertices (facetize.chamfer): which vertices get one, where."""

from __future__ import annotations

import cadquery as cq
import numpy as np
import pytest
from test_fidelity import cuboid_facets, tilted

import facetize
from facetize import chamfer, facet
from facetize.backends import ocp
from facetize.surface import SurfaceComponent
from facetize.types import FacetModel


def _segmentation(part: cq.Workplane, pitch: float):
    return facetize.simplify(part, pitch=pitch, progress=False).segmentation


def _notched_cube(size: float, notch: float) -> FacetModel:
    """The cube `[0, size]^3` with the cube `[0, notch]^3` taken out of its corner."""
    s, n = size, notch
    vertices = np.array(
        [
            [s, 0, 0],
            [s, s, 0],
            [0, s, 0],
            [0, n, 0],
            [n, n, 0],
            [n, 0, 0],  # 0-5 bottom
            [s, 0, s],
            [s, s, s],
            [0, s, s],
            [0, 0, s],  # 6-9 top
            [0, 0, n],
            [n, 0, n],
            [0, n, n],
            [n, n, n],
        ],  # 10-13 notch
        dtype=float,
    )
    loops = [
        [0, 5, 4, 3, 2, 1],  # z = 0, seen from below
        [6, 7, 8, 9],  # z = s
        [0, 6, 9, 10, 11, 5],  # y = 0, seen from -y
        [1, 2, 8, 7],  # y = s
        [2, 3, 12, 10, 9, 8],  # x = 0, seen from -x
        [0, 1, 7, 6],  # x = s
        [5, 11, 13, 4],  # notch x = n, facing -x
        [3, 4, 13, 12],  # notch y = n, facing -y
        [10, 12, 13, 11],  # notch z = n, facing -z
    ]
    normals = np.array(
        [
            [0, 0, -1],
            [0, 0, 1],
            [0, -1, 0],
            [0, 1, 0],
            [-1, 0, 0],
            [1, 0, 0],
            [-1, 0, 0],
            [0, -1, 0],
            [0, 0, -1],
        ],
        dtype=float,
    )
    offsets = [-(vertices[loop[0]] @ normal) for loop, normal in zip(loops, normals)]
    planes = np.hstack([normals, np.array(offsets)[:, None]])
    model = FacetModel(vertices, [[np.array(loop)] for loop in loops], planes, np.arange(9))
    assert model.is_watertight()
    assert model.volume() == pytest.approx(s**3 - n**3)
    return model


def _kind(model: FacetModel, vertex: int) -> int:
    fans = chamfer.VertexFans(model)
    return chamfer._vertex_kind(
        model.vertices[fans.neighbours(vertex)], model.planes[fans.faces(vertex)], 1.0
    )


def test_vertex_kinds_of_a_notched_cube() -> None:
    model = _notched_cube(10.0, 3.0)
    assert _kind(model, 7) == 1  # an outer corner
    assert _kind(model, 13) == -1  # the notch's inner corner
    assert _kind(model, 4) == 0  # the notch meets the bottom: one edge in, two out


def test_a_box_around_a_sphere_gets_a_chamfer_at_each_corner() -> None:
    # A cube circumscribing the sphere's voxels stands (sqrt 3 - 1) r out at its corners,
    # with unset voxel centres between its faces: one chamfer per corner, normal along
    # the corner's diagonal, through the sphere's surface.
    radius, pitch = 10.0, 0.5
    segmentation = _segmentation(cq.Workplane().sphere(radius), pitch)
    grid = segmentation.surfels.grid
    cube = cuboid_facets(np.full(3, -radius), np.full(3, radius))
    _, shift = facet.padded_grid(segmentation)
    rows, regions = chamfer.chamfer_planes(cube, segmentation, shift)
    assert len(rows) == len(regions) == 8
    normals = rows[:, :3] / np.linalg.norm(rows[:, :3], axis=1, keepdims=True)
    diagonals = cube.vertices / np.linalg.norm(cube.vertices, axis=1, keepdims=True)
    cosines = normals @ diagonals.T
    assert sorted(np.argmax(cosines, axis=1).tolist()) == list(range(8))
    assert np.all(cosines.max(axis=1) > np.cos(np.radians(5)))
    # The plane a X + d = 0 in doubled coordinates: its distance from the sphere's centre.
    centre = grid.to_doubled(np.zeros((1, 3)))[0]
    reach = -(rows[:, :3] @ centre + rows[:, 3]) / np.linalg.norm(rows[:, :3], axis=1) / 2
    assert np.all(np.abs(reach * pitch - radius) < 1.5 * pitch)
    # Each region is a box around its corner, in the padded grid.
    corners = grid.to_doubled(cube.vertices) + 2 * shift
    held = np.all((regions[:, None, :3] <= corners) & (corners <= regions[:, None, 3:]), axis=2)
    assert (held.sum(axis=1) == 1).all()


@pytest.mark.parametrize("pitch", [0.37, 0.4, 0.55])
def test_the_part_s_own_sharp_corners_get_no_chamfer(pitch: float) -> None:
    # A sharp wedge (15 degrees) at a generic placement: its tips stand more than a voxel
    # from the surfel centres, but the voxel centres between its faces are set (or
    # there are none): the part's own exact faces get no chamfer.
    tip = cq.Workplane("XY").polyline([(0, 0), (30, 4), (30, -4)]).close().extrude(10)
    part = tilted(tip, (23, 31, 11))
    model = ocp.facets_of(part)
    segmentation = _segmentation(part, pitch)
    assert len(chamfer.far_vertices(model, segmentation, chamfer.CHAMFER_GAP)) > 0
    _, shift = facet.padded_grid(segmentation)
    rows, _ = chamfer.chamfer_planes(model, segmentation, shift)
    assert len(rows) == 0


def test_a_notch_inside_the_voxels_gets_a_chamfer_at_its_inner_corner() -> None:
    # The cube's voxels with a model missing a 3-unit notch: its inner corner is concave,
    # 3 units inside the voxels, and the set centres in the notch contradict it.
    pitch = 0.5
    segmentation = _segmentation(cq.Workplane("XY").box(10, 10, 10, centered=False), pitch)
    model = _notched_cube(10.0, 3.0)
    far = chamfer.far_vertices(model, segmentation, chamfer.CHAMFER_GAP)
    assert 13 in far.tolist()
    _, shift = facet.padded_grid(segmentation)
    rows, _ = chamfer.chamfer_planes(model, segmentation, shift)
    assert len(rows) == 1
    normal = rows[0, :3] / np.linalg.norm(rows[0, :3])
    # Fitted to one of the three faces nearest the corner: their outward normals.
    assert max(abs(normal @ axis) for axis in np.eye(3)) > np.cos(np.radians(2))
    assert np.all(normal <= 1e-9)


def test_a_round_of_extra_planes_is_kept_only_with_fewer_far_vertices_and_the_same_topology(
    monkeypatch,
) -> None:
    pitch = 0.5
    segmentation = _segmentation(cq.Workplane("XY").box(10, 10, 10, centered=False), pitch)
    notched = _notched_cube(10.0, 3.0)
    exact = cuboid_facets([0, 0, 0], [10, 10, 10])
    inner = cuboid_facets([0.2, 0.2, 0.2], [0.5, 0.5, 0.5])
    with_cavity = FacetModel(
        np.vstack([exact.vertices, inner.vertices]),
        list(exact.faces) + [[loop[::-1] + 8 for loop in face] for face in inner.faces],
        np.vstack([exact.planes, -inner.planes]),
        np.concatenate([exact.segments, exact.segments]),
    )
    _, shift = facet.padded_grid(segmentation)

    def rebuilt(again: FacetModel) -> FacetModel:
        return facet._with_extra_planes(segmentation, shift, notched, lambda extra: again)[0]

    assert rebuilt(exact) is exact  # no far vertex left, one shell as before
    assert rebuilt(with_cavity) is notched  # a second shell: refused
    assert rebuilt(notched) is notched  # as many far vertices: refused


def test_a_build_may_trade_cavities_but_never_a_body_or_a_solid() -> None:
    # Components 3, 5 and 8 are cavities, 7 a body.
    components = [
        SurfaceComponent(6, 2, 0, -9 if c in (3, 5, 8) else 50, c in (3, 5, 8)) for c in range(10)
    ]

    def standing(far: int, lost: list[int], shells: int, solids: int = 2) -> facet._Standing:
        return facet._Standing(far, 1.0, lost, shells, 0, solids, np.zeros(0), components, ())

    before = standing(10, [3, 5], 6)
    assert before.improved_by(standing(10, [5], 7))  # cavity 3 found: one more shell
    assert before.improved_by(standing(4, [3, 5], 6))  # fewer far vertices
    assert before.improved_by(standing(10, [8], 6))  # 3 and 5 found, cavity 8 lost
    assert before.improved_by(standing(4, [5, 8], 6))  # one cavity for another, fewer far
    assert not before.improved_by(standing(10, [3, 5], 6))  # nothing better
    assert not before.improved_by(standing(10, [5, 8], 6))  # one cavity for another only
    assert not before.improved_by(standing(4, [5, 7], 6))  # 3 found but body 7 lost
    assert not before.improved_by(standing(10, [5], 6, solids=1))  # 3 found, a solid merged
    assert not before.improved_by(standing(4, [3, 5], 7))  # a new shell, nothing found
    assert not before.improved_by(standing(10, [8], 8))  # net one found, two new shells
    assert not before.improved_by(standing(11, [5], 7))  # more far vertices
