"""Design intent in the planar prior: exact parallel and orthogonal faces, if the data agree."""

from __future__ import annotations

import numpy as np
import pytest

import facetize
from facetize.tomography import box_mesh, project, thesis_geometry
from facetize.tomography.cli import model_result
from facetize.tomography.map import reconstruct
from facetize.tomography.planar import arrangement_cells, fit_cells, planar_solid
from facetize.tomography.proxy import planar_model
from facetize.tomography.relations import prefer_related, related_normal, related_normals
from facetize.tomography.synthetic import add_noise, face_planes, match_faces, stepped_block


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def degrees(u: np.ndarray, v: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(u @ v, -1.0, 1.0))))


def test_related_normal_takes_the_nearest_exact_relation() -> None:
    z, x = unit([0, 0, 1]), unit([1, 0, 0])
    # 3 degrees off -z: parallel (on the normal's side), two degrees of freedom.
    tilted = unit([np.sin(np.radians(3)), 0, -np.cos(np.radians(3))])
    normal, removed = related_normal(tilted, [z])
    assert np.array_equal(normal, -z) and removed == 2
    # Near y with x and z larger: the cross product of the two, exactly.
    near_y = unit([0.05, 1, 0.04])
    normal, removed = related_normal(near_y, [z, x])
    assert removed == 2 and np.allclose(normal, [0, 1, 0], atol=1e-15)
    # 40 degrees from z in the xz-plane, 4 degrees out of it: only orthogonal to y.
    y = unit([0, 1, 0])
    slanted = unit([np.sin(np.radians(40)), np.sin(np.radians(4)), np.cos(np.radians(40))])
    normal, removed = related_normal(slanted, [y])
    assert removed == 1 and abs(normal @ y) < 1e-15
    assert degrees(normal, slanted) == pytest.approx(4.0, abs=0.01)
    # Nothing within the angle: no relation.
    assert related_normal(slanted, [y], angle=3.0) is None
    assert related_normal(unit([1, 1, 1]), [z]) is None


def test_a_plane_is_never_made_parallel_to_one_it_meets() -> None:
    z = unit([0, 0, 1])
    near_z = unit([0.02, 0, 1])
    assert related_normal(near_z, [z], meets=[True]) is None
    planes = np.array([[0, 0, 1, 0], [*near_z, 0.1]])
    assert related_normals(planes, meeting={(0, 1)}) == {}
    ((normal, removed),) = related_normals(planes).values()
    assert np.array_equal(normal, z) and removed == 2


def test_held_normals_do_not_move_and_the_offsets_fit() -> None:
    """A tilted box at 30 dB, its planes started a degree and a pixel off: with the true
    normals held, the cell fit brings the offsets back and leaves the normals as held,
    and the criterion keeps that fit; a normal held 3 degrees off is refused."""
    geometry = thesis_geometry(32)
    pixel = geometry.views[0].pitch[0]
    rotation = np.linalg.qr(np.random.default_rng(4).normal(size=(3, 3)))[0]
    box, triangles = box_mesh((-0.2, -0.15, -0.1), (0.2, 0.15, 0.1))
    vertices = 0.5 + box @ rotation.T
    data = add_noise(project(vertices, triangles, geometry), 30.0, seed=1)
    truth, _ = face_planes(vertices, triangles)
    rng = np.random.default_rng(5)
    start = truth.copy()
    start[:, :3] += rng.normal(0, 0.015, (6, 3))  # about a degree
    start[:, :3] /= np.linalg.norm(start[:, :3], axis=1)[:, None]
    start[:, 3] += rng.choice([-1, 1], 6) * pixel
    cells = arrangement_cells(vertices, triangles, start)[:3]
    held = {index: truth[index, :3] for index in range(6)}
    fitted, before, after = fit_cells(start, cells, geometry, data, iterations=60, normals=held)
    unit_truth = truth[:, :3] / np.linalg.norm(truth[:, :3], axis=1)[:, None]
    assert np.allclose(fitted[:, :3], unit_truth, rtol=0, atol=1e-14)
    assert np.all(np.abs(fitted[:, 3] - truth[:, 3]) < 0.05 * pixel)
    free, _, free_fit = fit_cells(start, cells, geometry, data, iterations=60)
    sigma2 = free_fit / data.size
    # The true normals: the related fit is as good as the free one and is kept.
    assert prefer_related(free_fit, after, 12, sigma2)
    # A wrong relation (one normal 3 degrees off the truth): refused by the data.
    wrong = dict(held)
    turn = np.radians(3.0)
    n = truth[0, :3]
    other = unit(np.cross(n, [1.0, 0.0, 0.0]))
    wrong[0] = np.cos(turn) * n + np.sin(turn) * other
    _, _, wrong_fit = fit_cells(start, cells, geometry, data, iterations=60, normals=wrong)
    assert not prefer_related(free_fit, wrong_fit, 12, sigma2)


@pytest.fixture(scope="module")
def stepped() -> dict:
    """The stepped block at 10 dB on the noise draw where, without relations, three of
    its small faces come out 6-10 degrees off (the data cannot place them alone)."""
    geometry = thesis_geometry(64)
    truth = stepped_block()
    data = add_noise(project(*truth, geometry), 10.0, seed=2)
    return {"geometry": geometry, "truth": truth, "data": data}


def strict_matches(result, stepped: dict) -> dict:
    pixel = stepped["geometry"].views[0].pitch[0]
    return match_faces(result.planes, result.vertices, result.triangles, stepped["truth"], pixel)


def test_relations_place_the_small_faces_of_a_stepped_block(stepped: dict) -> None:
    result = reconstruct(stepped["data"], stepped["geometry"], prior="planar")
    strict = strict_matches(result, stepped)
    assert len(strict["angle"]) == 10
    assert np.all(strict["angle"] < 1.0), strict["angle"]
    assert np.all(strict["offset"] < 0.5), strict["offset"]
    # The relations are exact: every pair of planes is parallel or orthogonal to 1e-12.
    normals = result.planes[:, :3]
    cosines = np.abs(normals @ normals.T)
    assert np.all((cosines < 1e-12) | (cosines > 1 - 1e-12)), cosines
    # The planar proxy (what `facetize radiographs` writes) has every face strictly.
    grid = planar_solid(result.vertices, result.triangles, result.planes)
    proxy = model_result(
        planar_model(grid, result.planes), facetize.Mesh(result.vertices, result.triangles)
    )
    assert proxy.report["faces"] == 10  # one face per plane
    mesh = facetize.mesh_of(proxy.shape)
    pixel = stepped["geometry"].views[0].pitch[0]
    planes = face_planes(mesh.vertices, mesh.triangles)[0]
    matched = match_faces(planes, mesh.vertices, mesh.triangles, stepped["truth"], pixel)
    assert matched["matched"].all(), matched
    assert proxy.report["valid"] and proxy.report["closed"]


def test_without_relations_the_small_faces_stay_off(stepped: dict) -> None:
    result = reconstruct(
        stepped["data"], stepped["geometry"], prior="planar", planar_options={"relations": False}
    )
    strict = strict_matches(result, stepped)
    assert np.sum(strict["angle"] > 2.0) >= 2, strict["angle"]
