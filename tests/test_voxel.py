"""The voxel stage at the Python edge: frame, options, memory guard, centre-inside rule."""

from __future__ import annotations

import numpy as np
import pytest

from facetize import InputError, Mesh, ResourceError, VoxelGrid, voxelise
from facetize.voxel import grid_frame

TETRA = Mesh(
    np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float),
    np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]),
)


def centres(grid: VoxelGrid) -> np.ndarray:
    index = np.indices(grid.shape).reshape(3, -1).T
    return grid.origin + (index + 0.5) * grid.pitch


def test_tetrahedron_matches_the_analytic_inside_test() -> None:
    grid = voxelise(TETRA, resolution=16)
    c = centres(grid)
    inside = (c > 0).all(axis=1) & (c.sum(axis=1) < 1)
    assert np.array_equal(grid.occupancy.reshape(-1), inside)
    assert grid.count() == int(inside.sum()) > 0


def test_grid_has_an_empty_layer_all_round() -> None:
    grid = voxelise(TETRA, resolution=12)
    occ = grid.occupancy
    for axis in range(3):
        assert not np.take(occ, 0, axis=axis).any()
        assert not np.take(occ, -1, axis=axis).any()


def test_frame_is_centred_and_covers_the_bounds() -> None:
    bounds = np.array([[1.0, 2.0, 3.0], [11.0, 7.0, 4.0]])
    frame = grid_frame(bounds, 0.5)
    assert frame.shape == (22, 12, 4)
    lo = frame.origin + 0.5 * 0.5
    hi = frame.origin + (np.array(frame.shape) - 0.5) * 0.5
    assert (lo < bounds[0]).all() and (hi > bounds[1]).all()
    np.testing.assert_allclose(frame.origin + np.array(frame.shape) * 0.25, bounds.mean(axis=0))


def test_pitch_sets_the_voxel_size() -> None:
    grid = voxelise(TETRA, pitch=0.1)
    assert grid.pitch == 0.1 and grid.shape == (12, 12, 12)


@pytest.mark.parametrize("pitch", [0, -1.0, float("nan"), float("inf"), "abc"])
def test_bad_pitch(pitch: object) -> None:
    with pytest.raises(InputError, match="pitch"):
        voxelise(TETRA, pitch=pitch)  # type: ignore[arg-type]


@pytest.mark.parametrize("resolution", [3, 0, -5, 12.5, "64", True])
def test_bad_resolution(resolution: object) -> None:
    with pytest.raises(InputError, match="resolution"):
        voxelise(TETRA, resolution=resolution)  # type: ignore[arg-type]


def test_pitch_and_resolution_together() -> None:
    with pytest.raises(InputError, match="not both"):
        voxelise(TETRA, pitch=0.1, resolution=10)


def test_memory_guard_suggests_a_pitch_that_fits() -> None:
    limit = 2**20
    with pytest.raises(ResourceError, match="use a pitch of at least") as caught:
        voxelise(TETRA, resolution=200, max_memory=limit)
    suggested = float(str(caught.value).rsplit(" ", 1)[-1])
    assert voxelise(TETRA, pitch=suggested, max_memory=limit).count() > 0


def test_mesh_rejects_nan_and_empty() -> None:
    with pytest.raises(InputError, match="NaN"):
        Mesh(np.array([[0, 0, 0], [np.nan, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]))
    with pytest.raises(InputError, match="no triangles"):
        Mesh(np.zeros((3, 3)), np.zeros((0, 3), dtype=int))
    with pytest.raises(InputError, match="does not exist"):
        Mesh(np.zeros((3, 3)), np.array([[0, 1, 3]]))


def test_padded_grid_is_numpys_pad_of_the_occupancy() -> None:
    rng = np.random.default_rng(11)
    occupancy = rng.random((67, 5, 4)) < 0.4
    grid = VoxelGrid(np.array([1.0, -2.0, 0.5]), 0.25, occupancy)
    padded = grid.padded([2, 0, 3], [1, 4, 0])
    want = np.pad(occupancy, [(2, 1), (0, 4), (3, 0)])
    np.testing.assert_array_equal(padded.occupancy, want)
    np.testing.assert_allclose(padded.origin, grid.origin - np.array([2, 0, 3]) * 0.25)
    # The same points are inside: a voxel centre keeps its model-space place.
    np.testing.assert_array_equal(
        padded.is_set(np.array([[2, 0, 3], [68, 4, 6]])), [occupancy[0, 0, 0], occupancy[66, 4, 3]]
    )
    with pytest.raises(InputError, match="non-negative"):
        grid.padded([0, -1, 0], [0, 0, 0])
