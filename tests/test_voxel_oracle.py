"""Voxelisation against OpenCascade's point-in-solid classifier, ties included.

The parts are planar, so their tessellation is exact and OpenCascade's
`BRepClass3d_SolidClassifier` on the B-rep is an independent oracle for the
centre-inside rule. Centres that lie on the boundary (faces, edges and vertices placed
on voxel centres on purpose) are classified at the perturbed point the voxeliser uses,
``c + (d, d^2, d^3)`` for a small ``d``.
"""

from __future__ import annotations

import cadquery as cq
import numpy as np
import pytest
from OCP.BRepClass3d import BRepClass3d_SolidClassifier
from OCP.gp import gp_Pnt
from OCP.TopAbs import TopAbs_IN, TopAbs_ON

from facetize import VoxelGrid, _core, mesh_of, voxelise
from facetize.backends.ocp import as_topods

PITCH = 0.25
#: The perturbation of the voxeliser, made finite: far below a pitch, above the tolerance.
NUDGE = 1e-3


def classify(solid, points: np.ndarray) -> np.ndarray:
    """Inside (True) / outside per point; boundary points are nudged as the voxeliser does."""
    classifier = BRepClass3d_SolidClassifier(solid)
    nudge = np.array([NUDGE, NUDGE**2, NUDGE**3])
    inside = np.empty(len(points), dtype=bool)
    for n, (x, y, z) in enumerate(points.tolist()):
        classifier.Perform(gp_Pnt(x, y, z), 1e-9)
        state = classifier.State()
        if state == TopAbs_ON:
            px, py, pz = np.array([x, y, z]) + nudge
            classifier.Perform(gp_Pnt(px, py, pz), 1e-12)
            state = classifier.State()
            assert state != TopAbs_ON, (x, y, z)
        inside[n] = state == TopAbs_IN
    return inside


def grid_on(part: cq.Workplane, origin, shape) -> VoxelGrid:
    """Voxelise `part` into a frame chosen by the test (centres at known places)."""
    mesh = mesh_of(part)
    words = _core.voxelise(
        mesh.vertices, mesh.triangles.astype(np.uint32), tuple(origin), PITCH, shape
    )
    return VoxelGrid.from_words(words, shape, origin, PITCH)


def centres(grid: VoxelGrid, index: np.ndarray) -> np.ndarray:
    return grid.origin + (index + 0.5) * grid.pitch


def box_through_centres() -> cq.Workplane:
    # Corner and every face on voxel centres (centres at multiples of 0.25 + 0.125).
    return cq.Workplane("XY").box(1.0, 0.75, 1.25, centered=False).translate((0.125,) * 3)


def wedge_with_vertices_on_centres() -> cq.Workplane:
    # A triangular prism whose slanted face passes through a diagonal of centres and whose
    # vertices are centres.
    profile = [(0.125, 0.125), (1.625, 0.125), (0.125, 1.125)]
    return cq.Workplane("XZ").polyline(profile).close().extrude(-1.0).translate((0, 0.125, 0))


def notched_block() -> cq.Workplane:
    # Concave edges on centres: a block with a step cut out.
    block = cq.Workplane("XY").box(1.5, 1.0, 1.0, centered=False).translate((0.125,) * 3)
    notch = cq.Workplane("XY").box(0.75, 1.0, 0.5, centered=False).translate((0.875, 0.125, 0.625))
    return block.cut(notch)


@pytest.mark.parametrize(
    "build", [box_through_centres, wedge_with_vertices_on_centres, notched_block]
)
def test_every_centre_matches_the_classifier(build) -> None:
    part = build()
    grid = grid_on(part, origin=(-0.5, -0.5, -0.5), shape=(12, 10, 11))
    index = np.argwhere(np.ones(grid.shape, dtype=bool))
    expected = classify(as_topods(part), centres(grid, index))
    assert np.array_equal(grid.occupancy.reshape(-1), expected)
    assert grid.count() == int(expected.sum()) > 0


def test_random_centres_of_a_large_grid_match_the_classifier() -> None:
    # A rotated part at 160^3-ish voxels: 10^5 random centres against the classifier.
    part = notched_block().rotate((0, 0, 0), (1, 1, 0), 27).rotate((0, 0, 0), (0, 0, 1), 11)
    bounds = mesh_of(part).bounds()
    grid = voxelise(mesh_of(part), resolution=160)
    rng = np.random.default_rng(4)
    index = rng.integers(0, grid.shape, size=(100_000, 3))
    expected = classify(as_topods(part), centres(grid, index))
    got = grid.occupancy[index[:, 0], index[:, 1], index[:, 2]]
    assert np.array_equal(got, expected)
    assert 1_000 < expected.sum() < 99_000 and (bounds[1] > bounds[0]).all()


def test_unit_cube_at_pitch_a_quarter_is_64_voxels() -> None:
    cube = cq.Workplane("XY").box(1, 1, 1, centered=False)
    assert voxelise(mesh_of(cube), pitch=0.25).count() == 64
    # Faces exactly on centres: the half-open rule still gives 4 per axis.
    shifted = grid_on(cube.translate((0.125,) * 3), (-0.5, -0.5, -0.5), (10, 10, 10))
    assert shifted.count() == 64
