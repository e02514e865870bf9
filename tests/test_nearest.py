"""Nearest surfel centres (the facet stage's spike check and the report's checked distance)."""

from __future__ import annotations

import numpy as np
import pytest

from facetize import VoxelGrid, surfels
from facetize.errors import InputError
from facetize.surface import near_surfels, nearest_surfels, surfels_near, surfels_near_each


@pytest.fixture(scope="module")
def blob():
    """Surfels of a random lumpy blob on a grid with a non-unit pitch and origin."""
    rng = np.random.default_rng(7)
    x, y, z = np.mgrid[0:24, 0:20, 0:18]
    radius = 7 + 2 * np.sin(x / 3.0) * np.cos(y / 4.0)
    occupancy = (x - 12) ** 2 + (y - 10) ** 2 + 1.5 * (z - 9) ** 2 < radius**2
    occupancy |= rng.random(occupancy.shape) < 0.01  # specks far from the body
    grid = VoxelGrid(np.array([-3.0, 2.5, 10.0]), 0.37, occupancy)
    return surfels(grid)


def test_nearest_matches_brute_force(blob):
    centres = blob.centres()
    rng = np.random.default_rng(0)
    low, high = centres.min(axis=0) - 2.0, centres.max(axis=0) + 2.0
    # Points near the surface (as model vertices are) and anywhere in and around the box.
    queries = np.vstack(
        [
            centres[rng.integers(0, len(centres), 300)] + rng.normal(0, 0.5, (300, 3)),
            rng.uniform(low, high, (200, 3)),
        ]
    )
    distance, index = nearest_surfels(blob, queries)
    gaps = np.linalg.norm(queries[:, None, :] - centres[None, :, :], axis=2)
    np.testing.assert_allclose(distance, gaps.min(axis=1), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(gaps[np.arange(len(queries)), index], distance, atol=1e-12)


def test_surfels_near_matches_brute_force(blob):
    centres = blob.centres()
    rng = np.random.default_rng(1)
    queries = centres[rng.integers(0, len(centres), 20)] + rng.normal(0, 0.4, (20, 3))
    for radius in (0.0, 0.2, 0.9, 2.5):
        gaps = np.linalg.norm(queries[:, None, :] - centres[None, :, :], axis=2)
        want = np.flatnonzero((gaps <= radius).any(axis=0))
        np.testing.assert_array_equal(surfels_near(blob, queries, radius), want)


def test_near_surfels_matches_brute_force(blob):
    centres = blob.centres()
    rng = np.random.default_rng(4)
    queries = centres[rng.integers(0, len(centres), 400)] + rng.normal(0, 1.0, (400, 3))
    gaps = np.linalg.norm(queries[:, None, :] - centres[None, :, :], axis=2).min(axis=1)
    for radius in (0.2, 0.5, 1.0):
        near = near_surfels(blob, queries, radius)
        # Away from ties (a thousandth of the pitch), the answer is the brute force's.
        clear = np.abs(gaps - radius) > 1e-3 * blob.grid.pitch
        np.testing.assert_array_equal(near[clear], gaps[clear] <= radius)
        assert near.any() and not near.all()


def test_surfels_near_each_lists_each_point_s_surfels(blob):
    centres = blob.centres()
    rng = np.random.default_rng(2)
    queries = centres[rng.integers(0, len(centres), 15)] + rng.normal(0, 0.4, (15, 3))
    radius = 0.9
    starts, found = surfels_near_each(blob, queries, radius)
    assert starts[0] == 0 and starts[-1] == len(found) and len(starts) == len(queries) + 1
    gaps = np.linalg.norm(queries[:, None, :] - centres[None, :, :], axis=2)
    for i in range(len(queries)):
        want = np.flatnonzero(gaps[i] <= radius)
        np.testing.assert_array_equal(found[starts[i] : starts[i + 1]], want)
    assert (np.diff(starts) > 0).any()


def test_no_surfels():
    empty = surfels(VoxelGrid(np.zeros(3), 1.0, np.zeros((2, 2, 2), bool)))
    distance, index = nearest_surfels(empty, np.zeros((2, 3)))
    assert np.isinf(distance).all() and (index == -1).all()
    assert len(surfels_near(empty, np.zeros((1, 3)), 5.0)) == 0


def test_bad_direction_is_refused(blob):
    from facetize import _core

    direction = blob.direction.copy()
    direction[0] = 9
    with pytest.raises(InputError, match="direction 9"):
        _core.SurfelCentres(blob.voxel, direction)
    with pytest.raises(InputError, match="differ in length"):
        _core.SurfelCentres(blob.voxel, direction[:-1])


def test_index_is_built_once_and_answers_like_a_fresh_one(blob):
    from facetize import _core

    rng = np.random.default_rng(3)
    queries = blob.grid.to_doubled(
        blob.centres()[rng.choice(len(blob), 50)] + rng.normal(size=(50, 3))
    )
    assert blob.centre_index is blob.centre_index
    assert len(blob.centre_index) == len(blob)
    cached = blob.centre_index.nearest(np.ascontiguousarray(queries))
    fresh = _core.SurfelCentres(blob.voxel, blob.direction).nearest(np.ascontiguousarray(queries))
    np.testing.assert_array_equal(cached[0], fresh[0])
    np.testing.assert_array_equal(cached[1], fresh[1])


def test_centres_are_read_only(blob):
    with pytest.raises(ValueError):
        blob.centres()[0, 0] = 1.0
