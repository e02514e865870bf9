"""Robustness: boxes and L-prisms at random orientations keep one face per planar face."""

from __future__ import annotations

import random

import pytest
from parts import box, l_prism

import facetize
from facetize.backends import ocp

CASES = [(seed, shape) for seed in range(6) for shape in ("box", "l_prism")]


@pytest.mark.parametrize(("seed", "shape"), CASES)
def test_random_orientation(seed: int, shape: str) -> None:
    rng = random.Random(seed)
    axis = tuple(rng.uniform(-1, 1) for _ in range(3))
    part = (box() if shape == "box" else l_prism()).rotate((0, 0, 0), axis, rng.uniform(0, 180))
    result = facetize.simplify(part, resolution=64, progress=False)
    expected = 6 if shape == "box" else 8
    assert result.report["faces"] == expected
    checked = ocp.shape_report(result.shape)
    assert checked["valid"] and checked["closed"] and checked["faces"] == expected
    assert result.report["volume_error"] < 0.015
    # Each output plane is parallel to one input face, to within the voxel resolution.
    normals = ocp.plane_normals(part)[0]
    for plane in result.facets.planes:
        assert max(abs(plane[:3] @ n) for n in normals) > 0.995
