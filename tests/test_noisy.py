"""Noisy scans: thick planes, least-squares planes and plane sharing give one face per face.

A scan-like mesh is a fine tessellation (edges under half a voxel) whose vertices move by
Gaussian noise of a quarter voxel, as the segmentation issue's fidelity target states.
"""

from __future__ import annotations

import random
import warnings

import numpy as np
import pytest
import trimesh
from parts import box, l_prism

import facetize
from facetize.backends import ocp
from facetize.errors import FacetizeWarning
from facetize.regularise import share_planes, sharing_tolerance
from facetize.segment import segment_planes
from facetize.surface import surfels
from facetize.types import Mesh, Segmentation
from facetize.voxel import voxelise

RESOLUTION = 96
NOISE = 0.25  # pitches


def scan_of(part, pitch: float, seed: int) -> Mesh:
    """A fine tessellation of `part` (edges under half a pitch) with vertex noise."""
    mesh = ocp.mesh_of(part, deflection=pitch / 10)
    vertices, triangles = trimesh.remesh.subdivide_to_size(
        mesh.vertices, mesh.triangles, max_edge=pitch / 2
    )
    noise = np.random.default_rng(seed).normal(0.0, NOISE * pitch, vertices.shape)
    return Mesh(vertices + noise, triangles)


def tilted(shape: str, seed: int):
    rng = random.Random(seed)
    axis = tuple(rng.uniform(-1, 1) for _ in range(3))
    part = box() if shape == "box" else l_prism()
    return part.rotate((0, 0, 0), axis, rng.uniform(0, 180))


def pitch_of(part) -> float:
    bbox = part.val().BoundingBox()
    return max(bbox.xlen, bbox.ylen, bbox.zlen) / RESOLUTION


@pytest.mark.parametrize(("seed", "shape"), [(1, "box"), (2, "l_prism"), (3, "l_prism")])
def test_noisy_scan_gives_one_face_per_face(seed: int, shape: str) -> None:
    part = tilted(shape, seed)
    pitch = pitch_of(part)
    scan = scan_of(part, pitch, seed)
    result = facetize.simplify(scan, pitch=pitch, thickness=2, progress=False)
    expected = 6 if shape == "box" else 8
    assert result.report["faces"] <= 1.5 * expected  # the target for noisy scans
    checked = ocp.shape_report(result.shape)
    assert checked["valid"] and checked["closed"] and checked["solids"] == 1
    assert abs(checked["volume"] - ocp.shape_report(part)["volume"]) < 0.015 * checked["volume"]
    # The bound covers every segment's own digital plane (least-squares planes of thick
    # segments may need more than the thickness asked for) and the measured vertices.
    report, segmentation = result.report, result.segmentation
    own = segmentation.bounds / np.abs(segmentation.normals).max(axis=1)
    assert report["distance_bound"] >= (max(2.0, own.max()) + 1) * pitch - 1e-9
    assert report["distance_bound"] >= report["distance_checked"]
    # Every output plane is within 2 degrees of a face of the original, and every face of
    # the original has an output plane within 2 degrees (least-squares planes: the
    # simplest normal of a thick preimage misses tilted faces by degrees).
    normals = ocp.plane_normals(part)[0]
    cosines = np.array([[plane[:3] @ n for n in normals] for plane in result.facets.planes])
    limit = np.cos(np.radians(2.0))
    assert (cosines.max(axis=1) > limit).all()
    assert (cosines.max(axis=0) > limit).all()
    # Design intent: the faces of a box or an L-prism are pairwise parallel or orthogonal,
    # and the regularised integer normals make them exactly so (to rounding of the unit
    # vectors), where the fitted planes alone are a few tenths of a degree off.
    units = result.facets.planes[:, :3]
    dots = np.abs(units @ units.T)
    assert np.all((dots < 1e-12) | (dots > 1 - 1e-12)), dots


def _segmentation_of(part, pitch: float, thickness: int) -> Segmentation:
    grid = voxelise(ocp.mesh_of(part, deflection=pitch / 10), pitch=pitch)
    return segment_planes(surfels(grid), thickness=thickness)


def _with_labels(segmentation: Segmentation, labels: np.ndarray, keep: np.ndarray) -> Segmentation:
    """The segmentation relabelled: segment ``g`` keeps the plane of ``keep[g]``."""
    return Segmentation(
        segmentation.surfels,
        labels.astype(np.uint32),
        segmentation.normals[keep],
        segmentation.offsets[keep],
        segmentation.digital[keep],
        segmentation.bounds[keep],
        np.bincount(labels, minlength=len(keep)).astype(np.int64),
        segmentation.thickness,
    )


def test_a_face_split_in_two_shares_one_plane() -> None:
    part = tilted("box", 4)
    segmentation = _segmentation_of(part, pitch_of(part), 1)
    assert len(segmentation) == 6
    # Split the largest face in two halves along its surfel order: same plane twice.
    labels = segmentation.labels.astype(np.int64).copy()
    first = np.flatnonzero(labels == 0)
    centres = segmentation.surfels.centres()[first]
    spread = centres - centres.mean(axis=0)
    axis = np.linalg.svd(spread, full_matrices=False)[2][0]
    labels[first[spread @ axis > 0]] = 6
    split = _with_labels(segmentation, labels, np.array([0, 1, 2, 3, 4, 5, 0]))
    group = share_planes(split)
    assert group[6] == 0 and (group[:6] == np.arange(6)).all()
    result = facetize.build_facets(split)
    assert len(result.faces) == 6  # one face, not two, on the shared plane


def test_a_shifted_plane_beyond_the_tolerance_is_not_shared() -> None:
    part = tilted("box", 4)
    segmentation = _segmentation_of(part, pitch_of(part), 1)
    labels = segmentation.labels.astype(np.int64).copy()
    first = np.flatnonzero(labels == 0)
    labels[first[: len(first) // 3]] = 6
    split = _with_labels(segmentation, labels, np.array([0, 1, 2, 3, 4, 5, 0]))
    assert share_planes(split)[6] == 0
    # Move plane 0 by more than the tolerance (doubled units): segment 6's surfels, close
    # to their own plane, are now off plane 0, so it keeps its own.
    length = np.linalg.norm(split.normals[0])
    shifted = split.offsets.copy()
    shifted[0] += int(np.ceil(2 * (sharing_tolerance(split) + 1) * length))
    moved = Segmentation(
        split.surfels,
        split.labels,
        split.normals,
        shifted,
        split.digital,
        split.bounds,
        split.sizes,
        split.thickness,
    )
    assert share_planes(moved)[6] == 6


def test_the_two_faces_of_a_thin_plate_keep_their_planes() -> None:
    import cadquery as cq

    plate = cq.Workplane().box(40, 40, 1.2).rotate((0, 0, 0), (1, 2, 3), 20)
    pitch = 0.5  # the plate is about 2.4 voxels thick, within twice the tolerance
    segmentation = _segmentation_of(plate, pitch, 3)
    group = share_planes(segmentation)
    assert sharing_tolerance(segmentation) == 2.0
    big = np.flatnonzero(segmentation.sizes > 1000)
    assert len(big) == 2 and len(set(group[big])) == 2
    # The thick planes of the two faces swallow the plate's sides (2.4 voxels tall): the
    # facet stage closes the solid with the planes of the voxels' box.
    with pytest.warns(FacetizeWarning, match="swallowed a side"):
        result = facetize.simplify(plate, pitch=pitch, thickness=3, progress=False)
    assert result.report["valid"] and result.report["closed"]
    assert result.report["box_faces"] == (result.facets.segments == -1).sum() > 0
    assert result.report["volume_error"] < 0.5  # coarse, as the warning says
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # naive planes keep the sides: no warning
        naive = facetize.simplify(plate, pitch=pitch, progress=False)
    assert naive.report["box_faces"] == 0 and naive.report["faces"] == 6
    top = [n for n, s in zip(result.facets.planes, result.facets.segments) if s in group[big]]
    assert len(top) == 2 and top[0][:3] @ top[1][:3] < -0.999


def test_orthogonal_lattice_basis_and_nearest_orthogonal_normal() -> None:
    from facetize.regularise import REGULARISE_ANGLE, _orthogonal_basis, _orthogonal_near, _reduced

    rng = np.random.default_rng(0)
    for _ in range(200):
        m = rng.integers(-300, 300, 3)
        if not m.any():
            continue
        m = m // np.gcd.reduce(np.abs(m))
        u, v = _reduced(*_orthogonal_basis(*map(int, m)))
        # Orthogonal to m, and a basis of all such integer vectors: u x v = +-m.
        assert u @ m == 0 and v @ m == 0
        assert (np.abs(np.cross(u, v)) == np.abs(m)).all()
        assert u @ u <= v @ v and 2 * abs(u @ v) <= u @ u  # Lagrange-reduced
        target = rng.normal(size=3)
        near = _orthogonal_near(m, target)
        assert near @ m == 0
        projected = target - (target @ m) / (m @ m) * m
        cosine = near @ projected / np.linalg.norm(near) / np.linalg.norm(projected)
        assert cosine >= np.cos(np.radians(REGULARISE_ANGLE / 10))


def test_the_cli_says_the_box_warning_once(tmp_path) -> None:
    import subprocess
    import sys

    import cadquery as cq

    source, out = tmp_path / "plate.step", tmp_path / "plate_out.step"
    plate = cq.Workplane().box(40, 40, 1.2).rotate((0, 0, 0), (1, 2, 3), 20)
    cq.exporters.export(plate, str(source))
    run = subprocess.run(
        [sys.executable, "-m", "facetize", "simplify", str(source), "-o", str(out)]
        + ["--pitch", "0.5", "--thickness", "3", "--quiet"],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    lines = run.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"facetize: warning: {source}: planes 3/1")
    assert ocp.shape_report(ocp.read_shape(out))["valid"]
