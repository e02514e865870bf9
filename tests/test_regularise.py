"""Regularisation: symmetric faces get exactly symmetric normals (exact integer mirrors)."""

from __future__ import annotations

import cadquery as cq
import numpy as np
import pytest

from facetize.backends import ocp
from facetize.regularise import MAX_NORMAL, mirror, regularise_planes, share_planes
from facetize.segment import segment_planes
from facetize.surface import surfels
from facetize.types import Segmentation
from facetize.voxel import voxelise


def dovetail() -> cq.Workplane:
    """A long trapezoid prism: two slanted sides with normals (+-4, 0, 3), symmetric."""
    outline = [(0, 0), (40, 0), (31, 12), (9, 12)]
    return cq.Workplane("XZ").polyline(outline).close().extrude(-120)


@pytest.fixture(scope="module")
def segmentation() -> Segmentation:
    mesh = ocp.mesh_of(dovetail(), deflection=0.05)
    return segment_planes(surfels(voxelise(mesh, pitch=0.5)))


def test_mirror_is_a_half_turn_about_the_axis() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        normal, axis = rng.integers(-50, 51, (2, 3))
        if not axis.any() or not normal.any():
            continue
        turned = mirror(normal, axis).astype(np.float64)
        n, d = normal.astype(np.float64), axis / np.linalg.norm(axis)
        # Rodrigues' rotation by pi about d: 2 (n.d) d - n.
        want = 2 * (n @ d) * d - n
        assert np.allclose(np.cross(turned, want), 0, atol=1e-6 * np.linalg.norm(want) ** 2)
        assert turned @ want > 0
        assert np.isclose(turned @ d / np.linalg.norm(turned), n @ d / np.linalg.norm(n))


def _slanted(segmentation: Segmentation) -> tuple[int, int]:
    """Labels of the two slanted sides (x and z both non-zero in the normal)."""
    labels = [g for g, n in enumerate(segmentation.normals) if n[0] != 0 and n[2] != 0]
    assert len(labels) == 2, segmentation.normals
    return labels[0], labels[1]


def test_dovetail_sides_come_out_exact_mirrors(segmentation: Segmentation) -> None:
    first, second = _slanted(segmentation)
    bottom = next(g for g, n in enumerate(segmentation.normals) if n.tolist() == [0, 0, -1])
    normals = segmentation.normals
    assert np.cross(mirror(normals[first], normals[bottom]), normals[second]).tolist() == [0] * 3


def test_a_side_off_by_a_fraction_of_a_degree_is_made_the_mirror(
    segmentation: Segmentation,
) -> None:
    """The smaller slanted side, fitted 0.3 degrees off, takes the exact mirror of the other."""
    first, second = _slanted(segmentation)
    normals = segmentation.normals.copy()
    exact = normals[second].copy()
    # Tilt the second side by about 0.3 degrees about the prism's axis (y) and a little
    # about x: a least-squares normal on a noisy scan is off like this.
    off = exact * 1000 + np.array([12, 10, -16])
    assert 0.2 < np.degrees(np.arccos(off @ exact / np.linalg.norm(off) / np.linalg.norm(exact)))
    normals[second] = off
    centres = segmentation.surfels.doubled_centres()[segmentation.labels == second]
    offsets = segmentation.offsets.copy()
    offsets[second] = -int(np.round((centres @ off).mean()))
    tilted = Segmentation(
        segmentation.surfels,
        segmentation.labels,
        normals,
        offsets,
        segmentation.digital,
        segmentation.bounds,
        segmentation.sizes,
        segmentation.thickness,
    )
    group = share_planes(tilted)
    roots = np.flatnonzero(group == np.arange(len(group)))
    rows = regularise_planes(tilted, group, roots)
    made = rows[np.searchsorted(roots, second), :3]
    assert np.cross(made, exact).tolist() == [0, 0, 0] and made @ exact > 0
    # The first side is not moved: it is the larger, visited before.
    assert np.cross(rows[np.searchsorted(roots, first), :3], normals[first]).tolist() == [0] * 3


def test_mirror_table_leaves_out_mirrors_too_long_for_the_exact_kernel() -> None:
    from facetize.regularise import mirror_table

    short = mirror_table(np.array([[0, 0, 1], [1, 0, 1]]))
    # (1, 0, 1) about z is (-1, 0, 1); z about (1, 0, 1) is x.
    assert {tuple(row) for row in short.tolist()} == {
        (-1, 0, 1),
        (1, 0, -1),
        (1, 0, 0),
        (-1, 0, 0),
    }
    normal = np.array([MAX_NORMAL // 3, 1, 7], dtype=np.int64)
    axis = np.array([901, -77, 1000], dtype=np.int64)
    assert max(abs(int(v)) for v in mirror(normal, axis)) > MAX_NORMAL
    assert len(mirror_table(np.array([axis, normal]))) == 0


@pytest.mark.parametrize("count", [5, 70_000])
def test_grouped_lists_each_keys_items_in_order(count: int) -> None:
    from facetize.regularise import grouped

    rng = np.random.default_rng(count)
    keys = rng.integers(-1, count, 50_000)
    order, starts = grouped(keys, count)
    assert len(starts) == count + 1
    for k in rng.choice(count, 5):
        np.testing.assert_array_equal(order[starts[k] : starts[k + 1]], np.flatnonzero(keys == k))
    # The -1s ("none") fall outside every range, before the first.
    assert starts[0] == np.count_nonzero(keys == -1)


def test_mirror_table_grown_one_normal_at_a_time_is_the_table_built_at_once() -> None:
    from facetize.regularise import mirror_table

    rng = np.random.default_rng(2)
    normals = rng.integers(-6, 7, (9, 3))
    normals[normals.sum(axis=1) == 0, 0] += 1  # no zero normal
    known: dict = {}
    for r in range(1, len(normals) + 1):
        grown = mirror_table(normals[:r], known)
        np.testing.assert_array_equal(grown, mirror_table(normals[:r]))
    assert len(known) == len(normals) * (len(normals) - 1)
