"""The planar proxy of a radiograph reconstruction: one B-rep face per fitted plane."""

from __future__ import annotations

import numpy as np
import pytest

from facetize.tomography import box_mesh
from facetize.tomography.cli import model_result
from facetize.tomography.mesh import volume
from facetize.tomography.planar import planar_solid
from facetize.tomography.proxy import NORMAL_SCALE, grid_rows, planar_model
from facetize.tomography.synthetic import face_planes, machined_part, stepped_block
from facetize.types import Mesh, VoxelGrid


def tilted_box() -> tuple[np.ndarray, np.ndarray]:
    rotation = np.linalg.qr(np.random.default_rng(4).normal(size=(3, 3)))[0]
    box, triangles = box_mesh((-0.2, -0.15, -0.1), (0.2, 0.15, 0.1))
    return 0.5 + box @ rotation.T, triangles


def unit_planes(planes: np.ndarray) -> np.ndarray:
    return planes / np.linalg.norm(planes[:, :3], axis=1)[:, None]


def test_grid_rows_round_planes_closely_and_keep_parallel_ones_parallel() -> None:
    rng = np.random.default_rng(3)
    grid = VoxelGrid((0.1, -0.2, 0.3), 0.01, np.zeros((50, 60, 70), dtype=bool))
    normals = rng.normal(size=(200, 3))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    centre = grid.origin + grid.pitch * np.array(grid.shape) / 2
    offsets = -normals @ centre + rng.uniform(-0.2, 0.2, 200)
    planes = np.c_[normals, offsets]
    rows = grid_rows(np.r_[planes, -planes], grid)
    assert rows.dtype == np.int64
    # A plane and its opposite round to opposite rows (parallel stays exactly parallel).
    assert np.array_equal(rows[:200, :3], -rows[200:, :3])
    rounded = rows[:200, :3] / np.linalg.norm(rows[:200, :3], axis=1)[:, None]
    turn = np.arccos(np.clip(np.einsum("ij,ij->i", rounded, normals), -1, 1))
    assert turn.max() <= 1.0 / NORMAL_SCALE
    assert np.abs(rows[:, :3]).max() == NORMAL_SCALE
    # Back in model space (x = origin + pitch X / 2), the plane passes where it did at the
    # grid's centre, to a thousandth of a voxel.
    model_normals = rows[:200, :3] * 2 / grid.pitch
    model_offsets = rows[:200, 3] - model_normals @ grid.origin
    shift = (model_normals @ centre + model_offsets) / np.linalg.norm(model_normals, axis=1)
    assert np.abs(shift - (normals @ centre + offsets)).max() < 1e-3 * grid.pitch


@pytest.mark.parametrize("part", ["box", "L-prism", "stepped block"])
def test_the_planar_model_has_one_face_per_plane(part: str) -> None:
    vertices, triangles = {
        "box": tilted_box,
        "L-prism": machined_part,
        "stepped block": stepped_block,
    }[part]()
    planes = unit_planes(face_planes(vertices, triangles)[0])
    grid = planar_solid(vertices, triangles, planes, resolution=64)
    model = planar_model(grid, planes)
    assert sorted(model.segments.tolist()) == list(range(len(planes)))
    # Each face lies on its plane, to the rounding of the plane's integer row.
    for face, plane in zip(model.faces, model.planes):
        points = model.vertices[np.concatenate(face)]
        assert np.abs(points @ plane[:3] + plane[3]).max() < 1e-9
    for segment, plane in zip(model.segments, model.planes):
        assert np.degrees(np.arccos(min(1.0, plane[:3] @ planes[segment, :3]))) < 0.05
    result = model_result(model, Mesh(vertices, triangles))
    assert result.report["valid"] and result.report["closed"]
    assert result.report["faces"] == len(planes) and result.report["solids"] == 1
    assert result.report["volume"] == pytest.approx(volume(vertices, triangles), rel=2e-3)


def test_a_plane_missing_closes_the_solid_on_its_box() -> None:
    """Without one of the box's planes the large cell is open: the planar solid cuts it at
    its grid, and the model closes it on that box instead of failing."""
    vertices, triangles = tilted_box()
    planes = unit_planes(face_planes(vertices, triangles)[0])
    grid = planar_solid(vertices, triangles, planes[1:], resolution=48)
    model = planar_model(grid, planes[1:])
    assert np.any(model.segments >= len(planes) - 1)  # faces on the box's planes
    result = model_result(model, Mesh(vertices, triangles))
    assert result.report["valid"] and result.report["closed"]
