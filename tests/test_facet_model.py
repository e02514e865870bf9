"""FacetModel's whole-array geometry (edges, shells, volumes, area vectors, frames)."""

from __future__ import annotations

import cadquery as cq
import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from test_fidelity import cuboid_facets

from facetize import simplify
from facetize.backends import ocp
from facetize.errors import InputError
from facetize.types import (
    FacetModel,
    area_vector,
    component_roots,
    inside_loops,
    outer_area_vectors,
    plane_bases,
)


def merged(models: list[FacetModel], order: np.ndarray) -> FacetModel:
    """One model of the faces of `models` (vertices renumbered), faces in `order`."""
    vertices, faces, planes, shift = [], [], [], 0
    for model in models:
        vertices.append(model.vertices)
        faces += [[loop + shift for loop in face] for face in model.faces]
        planes.append(model.planes)
        shift += len(model.vertices)
    planes = np.vstack(planes)[order]
    return FacetModel(
        np.vstack(vertices), [faces[f] for f in order], planes, np.arange(len(order))
    )


def inverted(model: FacetModel) -> FacetModel:
    """The model with every loop reversed and every plane flipped (a cavity's wall)."""
    faces = [[loop[::-1] for loop in face] for face in model.faces]
    return FacetModel(model.vertices, faces, -model.planes, model.segments)


@pytest.mark.parametrize("seed", range(6))
def test_component_roots_are_the_components_and_their_smallest_items(seed: int) -> None:
    rng = np.random.default_rng(seed)
    count = int(rng.integers(1, 400))
    pairs = rng.integers(0, count, size=(int(rng.integers(0, 2 * count)), 2))
    roots = component_roots(count, pairs[:, 0], pairs[:, 1])
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(count, count))
    _, label = connected_components(graph, directed=False)
    # Same partition as scipy's, and each root is the smallest item of its component.
    assert (label[roots] == label).all()
    smallest = {int(c): int(np.flatnonzero(label == c).min()) for c in np.unique(label)}
    assert roots.tolist() == [smallest[int(c)] for c in label]


def test_shells_of_shuffled_boxes_are_the_boxes_with_their_volumes() -> None:
    # Two solid boxes and a cavity inside the first, their 18 faces shuffled.
    boxes = [
        cuboid_facets(np.zeros(3), np.array([4.0, 3.0, 2.0])),
        cuboid_facets(np.array([10.0, 0, 0]), np.array([11.0, 5.0, 1.0])),
        inverted(cuboid_facets(np.array([1.0, 1, 0.5]), np.array([2.0, 2, 1.5]))),
    ]
    order = np.random.default_rng(3).permutation(18)
    model = merged(boxes, order)
    position = np.argsort(order)  # where each box's faces went
    expected = sorted(sorted(position[6 * b : 6 * b + 6].tolist()) for b in range(3))
    shells = model.shells()
    assert shells == expected
    volumes = {tuple(s): v for s, v in zip(shells, model.shell_volumes(shells))}
    for b, want in enumerate([24.0, 5.0, -1.0]):
        assert volumes[tuple(sorted(position[6 * b : 6 * b + 6].tolist()))] == pytest.approx(want)
    assert model.volume() == pytest.approx(28.0)
    assert len(model.solids()) == 2


def test_watertight_only_with_every_edge_once_each_way() -> None:
    box = cuboid_facets(np.zeros(3), np.ones(3))
    assert box.is_watertight()
    open_box = FacetModel(box.vertices, box.faces[1:], box.planes[1:], box.segments[1:])
    assert not open_box.is_watertight()
    doubled = merged([box], np.array([0, 1, 2, 3, 4, 5, 5]))
    assert not doubled.is_watertight()
    # Reversed loops are still closed; they enclose minus the volume (a cavity's wall).
    assert inverted(box).is_watertight()
    assert inverted(box).volume() == pytest.approx(-1.0)


def test_area_vector_of_a_tilted_regular_polygon() -> None:
    sides, radius = 7, 2.0
    angles = 2 * np.pi * np.arange(sides) / sides
    flat = np.column_stack([radius * np.cos(angles), radius * np.sin(angles), np.zeros(sides)])
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    frame = np.vstack([plane_bases(axis[None])[0], axis])  # rows u, v, n
    polygon = flat @ frame + np.array([5.0, -1.0, 3.0])
    area = sides * radius**2 * np.sin(2 * np.pi / sides) / 2
    assert area_vector(polygon) == pytest.approx(area * axis)
    assert area_vector(polygon[::-1]) == pytest.approx(-area * axis)


def test_plane_bases_are_right_handed_orthonormal_frames() -> None:
    normals = np.random.default_rng(5).normal(size=(50, 3))
    normals = np.vstack([normals / np.linalg.norm(normals, axis=1)[:, None], np.eye(3)])
    for normal, basis in zip(normals, plane_bases(normals)):
        frame = np.vstack([basis, normal])
        assert frame @ frame.T == pytest.approx(np.eye(3), abs=1e-12)
        assert np.linalg.det(frame) == pytest.approx(1.0)


@pytest.fixture(scope="module")
def holed_part() -> tuple[FacetModel, object]:
    """A real facet model with holes and a cavity-free genus, and its B-rep."""
    part = (
        cq.Workplane()
        .box(30, 20, 10)
        .faces(">Z")
        .workplane()
        .hole(6)
        .rotate((0, 0, 0), (1, 2, 3), 29)
    )
    result = simplify(part, resolution=64, progress=False)
    return result.facets, result.shape


def test_volumes_match_opencascade_on_a_real_model(holed_part) -> None:
    model, shape = holed_part
    assert any(len(face) > 1 for face in model.faces)  # faces with holes
    assert model.volume() == pytest.approx(ocp._volume(ocp.as_topods(shape)), rel=1e-9)
    shells = model.shells()
    assert len(shells) == 1 and sorted(shells[0]) == list(range(len(model)))
    assert model.is_watertight()


def test_outer_area_vectors_are_each_outer_loops_area_vector(holed_part) -> None:
    model, _ = holed_part
    vectors = outer_area_vectors(model.vertices, model.faces)
    for face, vector in zip(model.faces, vectors):
        assert vector == pytest.approx(area_vector(model.vertices[face[0]]), abs=1e-9)
    # Outer loops turn counter-clockwise seen from outside: along the outward normals.
    assert ((vectors * model.planes[:, :3]).sum(axis=1) > 0).all()


def corner_by_corner_euler(faces: list, shell: list[int]) -> int:
    """``V - E + F`` of one shell, corner by corner (the oracle): fans of corners joined
    where two corners at a vertex touch the same edge, one surface vertex per fan."""
    edges: set[tuple[int, int]] = set()
    fan_of: dict[int, int] = {}
    parent: list[int] = []

    def root(c: int) -> int:
        while parent[c] != c:
            c = parent[c]
        return c

    chi = 0
    at_edge: dict[tuple[int, int], int] = {}
    for f in shell:
        chi += 2 - len(faces[f])
        for loop in faces[f]:
            ring = [int(v) for v in loop]
            for i, v in enumerate(ring):
                corner = len(parent)
                parent.append(corner)
                for other in (ring[i - 1], ring[(i + 1) % len(ring)]):
                    edges.add((min(v, other), max(v, other)))
                    seen = at_edge.setdefault((v, other), corner)
                    parent[root(seen)] = root(corner)
    for c in range(len(parent)):
        fan_of[c] = root(c)
    return chi + len(set(fan_of.values())) - len(edges)


def test_shell_genera_count_fans_like_the_corner_by_corner_oracle(holed_part) -> None:
    model, _ = holed_part
    torus = simplify(
        cq.Workplane().add(cq.Solid.makeTorus(10, 4)), resolution=40, progress=False
    ).facets
    # The hexagonal prism of test_topology glued at two far vertices: two pinches.
    angles = np.arange(6) * np.pi / 3
    ring = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(6)])
    top, bottom = list(range(6)), list(range(6, 12))
    faces = [[top], [bottom[::-1]]]
    faces += [[[bottom[i], bottom[(i + 1) % 6], top[(i + 1) % 6], top[i]]] for i in range(6)]
    glue = {9: 0, 11: 2}
    faces = [[np.array([glue.get(v, v) for v in loop]) for loop in face] for face in faces]
    pinched = FacetModel(np.vstack([ring + [0, 0, 1], ring]), faces, np.zeros((8, 4)), np.zeros(8))
    boxes = merged(
        [cuboid_facets([0, 0, 0], [3, 3, 3]), cuboid_facets([5, 0, 0], [6, 1, 1])],
        np.random.default_rng(3).permutation(12),
    )
    for each in (model, torus, pinched, boxes):
        shells = each.shells()
        expected = [(2 - corner_by_corner_euler(each.faces, shell)) // 2 for shell in shells]
        assert each.shell_genera(shells) == expected
        assert each.shell_genera(shells[::-1]) == expected[::-1]  # any order of shells
        assert each.shell_genera(shells[:1]) == expected[:1]  # and a subset
    assert sum(torus.shell_genera()) == 1
    assert pinched.shell_genera() == [0]
    assert sum(model.shell_genera()) == 1  # the through hole


def _even_odd(points: np.ndarray, loops: list[np.ndarray]) -> np.ndarray:
    """The even-odd test in numpy, the same arithmetic as the core's: the oracle."""
    inside = np.zeros(len(points), dtype=bool)
    x, y = points[:, 0:1], points[:, 1:2]
    for loop in loops:
        a, b = loop, np.roll(loop, -1, axis=0)
        crosses = (a[:, 1] > y) != (b[:, 1] > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            at = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
        inside ^= (crosses & (x < at)).sum(axis=1) % 2 == 1
    return inside


def test_inside_loops_agrees_with_numpy_even_odd_on_every_point() -> None:
    rng = np.random.default_rng(5)
    for _ in range(20):
        # A random star-shaped outer loop and a hole, with points on a lattice through
        # the loops' own vertices (ties on edges and vertices must go the same way).
        count = int(rng.integers(3, 12))
        angles = np.sort(rng.uniform(0, 2 * np.pi, count))
        outer = np.column_stack([np.cos(angles), np.sin(angles)]) * rng.uniform(2, 4, (count, 1))
        outer = np.round(outer * 4) / 4
        hole = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])[
            :: rng.choice([1, -1])
        ]
        axis = np.arange(-4.5, 4.5, 0.25)
        points = np.column_stack([np.repeat(axis, len(axis)), np.tile(axis, len(axis))])
        points = np.vstack([points, rng.uniform(-4, 4, (500, 2))])
        for loops in ([outer], [outer, hole]):
            np.testing.assert_array_equal(inside_loops(points, loops), _even_odd(points, loops))


def test_inside_loops_refuses_loop_starts_that_do_not_fit() -> None:
    from facetize import _core

    xy = np.zeros((4, 2))
    with pytest.raises(InputError, match="loop starts"):
        _core.inside_loops(np.zeros((1, 2)), xy, np.array([0, 3], dtype=np.int64))
