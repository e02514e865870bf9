"""Segmentation and facets at the Python edge, on voxel models made by hand."""

from __future__ import annotations

import io
import os
import subprocess
import sys
from fractions import Fraction

import numpy as np
import pytest

from facetize import InputError, VoxelGrid, build_facets, facet, segment_planes, surfels
from facetize.segment import parse_thickness


def grid_of(occupancy: np.ndarray, pitch: float = 0.5) -> VoxelGrid:
    return VoxelGrid(np.array([1.0, -2.0, 0.5]), pitch, occupancy)


def l_grid() -> VoxelGrid:
    occ = np.zeros((20, 18, 10), dtype=bool)
    occ[2:17, 2:6, 2:8] = True
    occ[2:6, 2:15, 2:8] = True
    return grid_of(occ)


@pytest.mark.parametrize(
    ("given", "expected"),
    [((1, 1), (1, 1)), (2, (2, 1)), ("3/2", (3, 2)), ((6, 4), (3, 2)), (Fraction(5, 3), (5, 3))],
)
def test_parse_thickness(given: object, expected: tuple[int, int]) -> None:
    assert parse_thickness(given) == expected  # type: ignore[arg-type]


@pytest.mark.parametrize("given", ["1/2", 0, "x", (1, 0), (1.5, 1), True, "-2"])
def test_bad_thickness(given: object) -> None:
    with pytest.raises(InputError, match="thickness"):
        parse_thickness(given)  # type: ignore[arg-type]


def test_l_prism_segments_and_planes_hold_their_surfels() -> None:
    grid = l_grid()
    segmentation = segment_planes(surfels(grid))
    assert len(segmentation) == 8
    assert sorted(segmentation.sizes.tolist(), reverse=True) == segmentation.sizes.tolist()
    planes = segmentation.planes()
    np.testing.assert_allclose(np.linalg.norm(planes[:, :3], axis=1), 1.0)
    centres = segmentation.surfels.centres()
    gaps = np.abs(
        np.einsum("ij,ij->i", centres, planes[segmentation.labels, :3])
        + planes[segmentation.labels, 3]
    )
    # Axis-aligned voxel faces: every surfel centre lies on its plane.
    assert gaps.max() < 1e-9
    # Outward: each surfel's direction agrees with its plane's normal.
    assert (
        np.einsum("ij,ij->i", segmentation.surfels.normals(), planes[segmentation.labels, :3]) > 0
    ).all()


def test_l_prism_facets_are_exact() -> None:
    grid = l_grid()
    facets = build_facets(segment_planes(surfels(grid)))
    assert len(facets) == 8 and facets.is_watertight()
    assert facets.volume() == pytest.approx(grid.volume(), rel=1e-12)
    assert facets.max_plane_distance() < 1e-9
    # Loops run counter-clockwise seen from outside: their area vectors point outward.
    for face, plane in zip(facets.faces, facets.planes):
        p = facets.vertices[face[0]]
        area = np.cross(p, np.roll(p, -1, axis=0)).sum(axis=0) / 2
        assert area @ plane[:3] > 0


def test_digital_planes_bound_their_inner_voxels() -> None:
    occ = np.zeros((24, 24, 24), dtype=bool)
    index = np.indices(occ.shape).reshape(3, -1).T
    centre = index + 0.5
    inside = (
        (centre @ np.array([1, 2, 5]) < 70) & (centre.min(axis=1) > 2) & (centre.max(axis=1) < 21)
    )
    occ.reshape(-1)[:] = inside
    segmentation = segment_planes(surfels(grid_of(occ)))
    voxels = segmentation.surfels.voxel.astype(np.int64)
    for label in range(len(segmentation)):
        a, b, c, mu = segmentation.digital[label]
        values = voxels[segmentation.labels == label] @ np.array([a, b, c]) + mu
        assert values.min() >= 0 and values.max() < segmentation.bounds[label]


def test_one_thread_segments_as_all_cores() -> None:
    """`RAYON_NUM_THREADS=1` (the README's way to keep facetize to one core) gives the
    labels of the parallel first growth, on two turned boxes whose faces meet at generic
    angles, some of them shallow, and a ball, whose many small regions meet (there
    speculative regions are dropped and grown again)."""
    code = """
import sys
import numpy as np
from facetize import VoxelGrid, segment_planes, surfels

def turned(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k

centres = np.stack(np.meshgrid(*[np.arange(72) + 0.5] * 3, indexing="ij"), -1) - 36
inside = np.zeros(centres.shape[:3], bool)
for axis, angle, half, shift in [
    ((1, 2, 3), 0.6, (26, 17, 11), (0, 0, 0)),
    ((3, -1, 2), 0.45, (14, 20, 9), (6, 4, 9)),
]:
    local = (centres - np.asarray(shift)) @ turned(axis, angle)
    inside |= (np.abs(local) <= np.asarray(half)).all(-1)
inside |= (np.linalg.norm(centres - np.array([-14, -10, -12]), axis=-1) <= 15)
grid = VoxelGrid(np.zeros(3), 1.0, inside)
np.save(sys.stdout.buffer, segment_planes(surfels(grid)).labels)
"""

    def labels(threads: str) -> np.ndarray:
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        run = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, check=True
        )
        return np.load(io.BytesIO(run.stdout))

    one, two = labels("1"), labels("2")
    assert len(np.unique(one)) >= 12
    np.testing.assert_array_equal(one, two)


def test_planes_leaving_a_side_open_are_closed_by_the_voxels_box_only_when_allowed() -> None:
    # Five of a voxel cube's six side planes: the inside cell runs out through the missing
    # side to the grid's box. The voxels' box closes it by default; the facet stage's
    # repairs refuse it (`close_with_box=False`: None), and six planes need no box.
    occupancy = np.zeros((12, 12, 12), dtype=bool)
    occupancy[3:9, 3:9, 3:9] = True
    grid = grid_of(occupancy)
    voxels = np.argwhere(occupancy)
    sides = facet.voxel_box_rows(voxels)
    built, rows, boxed = facet.build_closed(grid, sides[:5], voxels)
    assert boxed and np.array_equal(rows, np.vstack([sides[:5], sides]))
    _, faces, face_row, _ = facet.core_faces(built, rows, grid)
    assert len(faces) == 6 and sorted(face_row) == [0, 1, 2, 3, 4, 10]
    assert facet.build_closed(grid, sides[:5], voxels, close_with_box=False) is None
    closed = facet.build_closed(grid, sides, voxels, close_with_box=False)
    assert closed is not None and not closed[2]
