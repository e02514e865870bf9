"""Plane sharing: adjacent segments that one plane explains get that one plane.

Exact recognition splits a face in two wherever one more surfel would break the digital
plane: a noisy scan leaves specks of a few surfels on every face, and a clean face can
come out as two segments whose planes differ by a tenth of a degree. Each such piece
would become a face of its own. Here a segment joins the group of a larger neighbour when
every one of its surfel centres lies within the distance tolerance of that group's plane,
so the facet stage sees one plane and builds one face (CGAL's shape regularisation calls
this coplanarity). The tolerance is the half-width of the segments' own digital planes,
so the distance bound of the result does not grow.
"""

from __future__ import annotations

import numpy as np

from .types import DIRECTIONS, Segmentation

#: Segments smaller than this (the core's smallest segment size) may join a plane they
#: face away from: on a scan they are the undersides of one-voxel overhangs.
MIN_SEGMENT_SIZE = 8

#: Segments that are not adjacent share a plane only when their normals are this close
#: (cosine; about 2.6 degrees).
PARALLEL_COSINE = 0.999


def sharing_tolerance(segmentation: Segmentation) -> float:
    """Return the plane-sharing tolerance in voxels: ``(t + 1) / 2`` for thickness ``t``.

    The surfel centres of a digital plane of thickness ``t`` (in naive widths) spread
    over about ``t + 1`` voxels across its plane (the inner voxels over ``t``, the half
    voxel to each surfel centre on top), so a segment's own surfels are within this
    distance of its fitted plane.
    """
    p, q = segmentation.thickness
    return (p / q + 1.0) / 2.0


def share_planes(segmentation: Segmentation, tolerance: float | None = None) -> np.ndarray:
    """Return the group of each segment: the largest segment whose plane it shares.

    Segments are visited largest first (the order of their labels); each joins the group
    of an already visited segment when all its surfel centres are within `tolerance`
    voxels of that group's plane (the plane of the group's first, largest, segment) and
    its surfels face the plane's side (not required of specks under `MIN_SEGMENT_SIZE`),
    trying the largest such group first; otherwise it starts a group of its own. The
    candidates are the groups of adjacent segments and of nearly parallel ones anywhere
    (a plane cuts every cell its box meets, however far the cell reaches). A segment is
    never moved onto a plane it is not within `tolerance` of, so there is no drift along
    chains of nearly coplanar pieces.

    Parameters
    ----------
    segmentation : Segmentation
        The segments and their planes.
    tolerance : float, optional
        Largest distance, in voxels, of a joining segment's surfel centres from the
        group's plane; default :func:`sharing_tolerance`.

    Returns
    -------
    (s,) int64
        ``group[g]`` is the label of the segment whose plane segment ``g`` takes
        (``group[g] == g`` for the first segment of each group, ``group[g] <= g``).
    """
    count = len(segmentation)
    group = np.arange(count, dtype=np.int64)
    if count < 2:
        return group
    if tolerance is None:
        tolerance = sharing_tolerance(segmentation)
    surfels = segmentation.surfels
    labels = segmentation.labels.astype(np.int64)
    # Surfel centres in doubled grid coordinates, grouped by segment.
    centres = (2 * surfels.voxel.astype(np.int64) + 1 + DIRECTIONS[surfels.direction]).astype(
        np.float64
    )
    order = np.argsort(labels, kind="stable")
    starts = np.searchsorted(labels[order], np.arange(count + 1))
    normals = segmentation.normals.astype(np.float64)
    lengths = np.linalg.norm(normals, axis=1)
    offsets = segmentation.offsets.astype(np.float64)
    # Distances are in doubled units: a voxel is 2.
    limit = 2.0 * tolerance
    neighbours = _adjacent_segments(labels, surfels.neighbours.astype(np.int64), count)
    facing = np.zeros((count, 3), dtype=np.float64)  # sum of the surfel directions
    np.add.at(facing, labels, DIRECTIONS[surfels.direction].astype(np.float64))
    units = normals / lengths[:, None]
    for g in range(1, count):
        mine = centres[order[starts[g] : starts[g + 1]]]
        roots = {int(group[a]) for a in neighbours[g] if a < g}
        # Coplanar segments apart share a plane too: a plane extends through every cell
        # its box meets, and two planes a few hundredths of a voxel apart would split a
        # face between them there.
        near = np.flatnonzero(units[:g] @ units[g] > PARALLEL_COSINE)
        roots.update(int(group[a]) for a in near)
        for root in sorted(roots):
            if facing[g] @ normals[root] <= 0.0 and segmentation.sizes[g] >= MIN_SEGMENT_SIZE:
                continue  # the other side of a thin wall (a speck facing away is noise)
            gaps = np.abs(mine @ normals[root] + offsets[root]) / lengths[root]
            if gaps.max() <= limit:
                group[g] = root
                break
    return group


def _adjacent_segments(labels: np.ndarray, neighbours: np.ndarray, count: int) -> list[np.ndarray]:
    """Return, per segment, the labels of the segments sharing a surfel edge with it."""
    first = np.repeat(labels, neighbours.shape[1])
    second = labels[neighbours.ravel()]
    pairs = np.unique(np.column_stack([first, second])[first != second], axis=0)
    starts = np.searchsorted(pairs[:, 0], np.arange(count + 1))
    return [pairs[starts[g] : starts[g + 1], 1] for g in range(count)]
