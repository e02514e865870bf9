"""The facet stage's last two repairs: surfels far from every face get their segments'
planes back (`facet._covering_surfels`), and the pieces of a narrow face share one
refitted plane (`regularise.join_small_groups`, `facet._with_joined_pieces`)."""

from __future__ import annotations

import cadquery as cq
import numpy as np
import pytest
from test_fidelity import cuboid_facets, narrow_topped_wall, turned_boxes
from test_noisy import scan_of

import facetize
from facetize import facet, metrics, regularise
from facetize.backends import ocp
from facetize.brep import to_shape


def box_surface_distance(points: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Distance of each point to the surface of the box [low, high] (analytic)."""
    outside = np.maximum(np.maximum(low - points, points - high), 0.0)
    beyond = np.linalg.norm(outside, axis=1)
    inside_depth = np.minimum(points - low, high - points).min(axis=1)
    return np.where((outside > 0).any(axis=1), beyond, inside_depth)


@pytest.mark.parametrize("chunk", [facet.DISTANCE_CHUNK, 7])
def test_uncovered_surfels_are_those_far_from_every_face(chunk: int, monkeypatch) -> None:
    monkeypatch.setattr(facet, "DISTANCE_CHUNK", chunk)
    cube = cq.Workplane("XY").box(10, 10, 10, centered=False)
    segmentation = facetize.simplify(cube, pitch=0.5, progress=False).segmentation
    group = regularise.share_planes(segmentation)
    # The cube's own faces leave nothing uncovered; a box 3 units lower leaves the top
    # and the sides' upper parts farther than (0.75 + 1/2) voxels from it.
    whole = cuboid_facets([0, 0, 0], [10, 10, 10])
    assert len(facet._uncovered_surfels(whole, segmentation, group)) == 0
    low, high = np.zeros(3), np.array([10.0, 10.0, 7.0])
    found = facet._uncovered_surfels(cuboid_facets(low, high), segmentation, group)
    distances = box_surface_distance(segmentation.surfels.centres(), low, high)
    expected = np.flatnonzero(distances > (facet.UNCOVERED_GAP + 0.5) * 0.5)
    assert len(expected) == 400 + 4 * 20 * 5  # the top and 5 rows of each side
    assert np.array_equal(found, expected)


def test_face_distances_are_opencascades() -> None:
    part = cq.Workplane("XY").box(30, 20, 10).faces(">Z").workplane().rect(8, 6).cutThruAll()
    part = part.rotate((0, 0, 0), (1, 1, 0), 27)
    model = facetize.simplify(part, resolution=48, progress=False).facets
    rng = np.random.default_rng(3)
    low, high = model.vertices.min(axis=0) - 3, model.vertices.max(axis=0) + 3
    points = rng.uniform(low, high, size=(300, 3))
    ours = np.min([facet._face_distances(model, f, points) for f in range(len(model))], axis=0)
    theirs = ocp.distances_to_shape(points, to_shape(model))
    assert np.allclose(ours, theirs, rtol=0, atol=1e-7)


def test_a_joined_build_is_kept_only_with_fewer_faces_and_the_same_topology() -> None:
    segmentation = facetize.simplify(narrow_topped_wall(), resolution=192, progress=False)
    segmentation = segmentation.segmentation
    group = regularise.share_planes(segmentation)
    joined, refitted = regularise.join_small_groups(segmentation, group)
    # The wall's top is in pieces that join, under refitted planes of their roots.
    assert not np.array_equal(joined, group)
    moved = np.flatnonzero(refitted.offsets != segmentation.offsets)
    assert len(moved) > 0 and all(joined[g] == g for g in moved)
    grid, shift = facet.padded_grid(segmentation)
    boxes = facet.padded_regions(segmentation, shift)
    genus = facet.voxel_genus(segmentation.surfels)

    def build(planes, grouping: np.ndarray, kept: np.ndarray):
        return facet._facets_of(planes, grouping, kept, grid, shift, boxes, None, genus)

    roots = facet.supported_groups(segmentation, group)
    model = build(segmentation, group, roots)
    model_out, group_out, roots_out, planes_out = facet._with_joined_pieces(
        segmentation, group, roots, model, build
    )
    assert len(model_out) < len(model)
    assert np.array_equal(group_out, joined) and planes_out is not segmentation
    assert set(roots_out.tolist()) == set(joined[roots].tolist())
    # As many faces, or fewer with another genus (a box for the plate with its hole):
    # refused.
    for again in (model, cuboid_facets([0, 0, 0], [1, 1, 1])):
        kept = facet._with_joined_pieces(
            segmentation, group, roots, model, lambda *_, again=again: again
        )
        assert kept[0] is model and kept[3] is segmentation


@pytest.mark.parametrize("tolerance", [0.25, 1.0])
def test_joined_planes_hold_every_surfel_of_their_groups(tolerance: float) -> None:
    result = facetize.simplify(narrow_topped_wall(), resolution=192, progress=False)
    segmentation = result.segmentation
    group = regularise.share_planes(segmentation)
    joined, refitted = regularise.join_small_groups(segmentation, group, tolerance)
    centres = segmentation.surfels.doubled_centres().astype(float)
    labels = segmentation.labels.astype(np.int64)
    for root in np.flatnonzero(refitted.offsets != segmentation.offsets):
        mine = centres[joined[labels] == root]
        normal = refitted.normals[root].astype(float)
        gaps = np.abs(mine @ normal + refitted.offsets[root]) / np.linalg.norm(normal)
        assert gaps.max() <= 2 * tolerance + 1e-9  # doubled units


def test_a_noisy_scan_gets_no_speck_planes_back() -> None:
    # Three turned boxes (a random draw) scanned with noise and simplified with thick
    # planes: the surfels standing out of the model are the noise's, and the specks
    # near them are too; their planes took it from 26 faces to 62 for 23 planar ones.
    # Written to the last digit: at three decimals the scan gives 20-26 faces either way.
    boxes = [
        (
            (26.244091164935142, 35.189141823351406, 15.89888340631477),
            (30.010539441823223, 8.054977814449384, 26.19761153642527),
            (-4.945932577944626, -6.061259467969245, 0.8027748048760035),
        ),
        (
            (19.736863351072497, 33.72199945640858, 42.85943191393751),
            (0.0838443291188673, 30.559022783815017, 17.72416058473409),
            (-2.8938607240647, -2.422583419803166, 3.9654166343299124),
        ),
        (
            (44.21372910834873, 42.0613836493336, 47.29009239048793),
            (10.079225931795994, 31.887775776764705, 5.835744540472989),
            (-7.222418851253089, -1.4133721447819951, -4.611355249737258),
        ),
    ]
    part = turned_boxes(boxes, (14.855107207338003, 89.39976367111207, 42.11806981806672))
    box = part.val().BoundingBox()
    pitch = max(box.xlen, box.ylen, box.zlen) / 192
    result = facetize.simplify(scan_of(part, pitch, 0), pitch=pitch, thickness=2, progress=False)
    assert result.report["valid"] and result.report["closed"]
    assert result.report["faces"] <= 1.5 * len(metrics.planar_faces(part))
