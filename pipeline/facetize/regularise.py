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

import dataclasses
import math
from collections.abc import Iterator
from fractions import Fraction

import numpy as np

from . import _core
from .types import DIRECTIONS, Segmentation, integer_plane, principal_plane

#: Segments smaller than this (the core's smallest segment size) may join a plane they
#: face away from: on a scan they are the undersides of one-voxel overhangs.
MIN_SEGMENT_SIZE: int = _core.MIN_SEGMENT_SIZE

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
    voxels of that group's plane (the plane of the group's first, largest, segment; or as
    close as they are to their own plane, for a noisy segment spread wider) and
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
    centres = surfels.doubled_centres().astype(np.float64)
    order, starts = grouped(labels, count)
    normals = segmentation.normals.astype(np.float64)
    lengths = np.linalg.norm(normals, axis=1)
    offsets = segmentation.offsets.astype(np.float64)
    # Distances are in doubled units: a voxel is 2.
    limit = 2.0 * tolerance
    neighbours = _adjacent_segments(labels, surfels.neighbours.astype(np.int64), count)
    steps = DIRECTIONS[surfels.direction]
    facing = np.column_stack(  # sum of the surfel directions
        [np.bincount(labels, weights=steps[:, a], minlength=count) for a in range(3)]
    )
    units = normals / lengths[:, None]
    # A noisy segment's own surfels can spread beyond the tolerance around its own plane:
    # a plane that keeps them as close is as good.
    spread = np.array(
        [
            np.abs(centres[order[starts[g] : starts[g + 1]]] @ normals[g] + offsets[g]).max()
            / lengths[g]
            for g in range(count)
        ]
    )
    for g in range(1, count):
        mine = centres[order[starts[g] : starts[g + 1]]]
        roots = {int(group[a]) for a in neighbours[g] if a < g}
        # Coplanar segments apart share a plane too: a plane extends through every cell
        # its box meets, and two planes a few hundredths of a voxel apart would split a
        # face between them there.
        near = np.flatnonzero(units[:g] @ units[g] > PARALLEL_COSINE)
        roots.update(np.unique(group[near]).tolist())
        for root in sorted(roots):
            if facing[g] @ normals[root] <= 0.0 and segmentation.sizes[g] >= MIN_SEGMENT_SIZE:
                continue  # the other side of a thin wall (a speck facing away is noise)
            gaps = np.abs(mine @ normals[root] + offsets[root]) / lengths[root]
            if gaps.max() <= max(limit, spread[g]):
                group[g] = root
                break
    return group


def grouped(keys: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(order, starts)``: the items of key ``k`` are ``order[starts[k]:starts[k+1]]``.

    Keys outside ``0 .. count - 1`` (a -1 for "none") fall outside every range.
    """
    keys = np.asarray(keys)
    if count < RADIX_KEYS and len(keys) and keys.min() >= -1 and keys.max() < count:
        # numpy's stable sort is a radix sort on 16-bit keys (2-3 times faster here);
        # the shift by one keeps the -1s first, the order the same.
        order = np.argsort((keys + 1).astype(np.uint16), kind="stable")
    else:
        order = np.argsort(keys, kind="stable")
    return order, np.searchsorted(keys[order], np.arange(count + 1))


#: `grouped` sorts keys of fewer than this many values as 16-bit integers.
RADIX_KEYS = (1 << 16) - 1


def _adjacent_segments(labels: np.ndarray, neighbours: np.ndarray, count: int) -> list[np.ndarray]:
    """Return, per segment, the labels of the segments sharing a surfel edge with it."""
    first = np.repeat(labels, neighbours.shape[1])
    second = labels[neighbours.ravel()]
    across = first != second  # only the edges on segment borders: few of all
    keys = np.unique(first[across] * count + second[across])
    first, second = np.divmod(keys, count)
    starts = np.searchsorted(first, np.arange(count + 1))
    return [second[starts[g] : starts[g + 1]] for g in range(count)]


#: Planes whose normals are within this angle (degrees) of parallel or orthogonal to a
#: larger plane's are made exactly parallel or orthogonal to it, when their surfels allow.
REGULARISE_ANGLE = 1.0

#: Largest component of a regularised integer normal (the facet stage's exact arithmetic
#: is sized for normals of this order).
MAX_NORMAL = 1 << 20


def regularise_planes(
    segmentation: Segmentation,
    group: np.ndarray,
    roots: np.ndarray,
    tolerance: float | None = None,
) -> np.ndarray:
    """Return the planes of the groups `roots`, made parallel, orthogonal or symmetric.

    Groups are visited largest first. A group's normal is replaced, in this order of
    preference, by the normal of a larger group within `REGULARISE_ANGLE` of parallel
    (same or opposite orientation), by the cross product of two larger groups' normals
    it is nearly orthogonal to, by the mirror of a larger group's normal about another's
    (:func:`mirror`: symmetric about it) within that angle, or by its own normal
    projected exactly orthogonal to one larger group's normal (a small integer vector
    orthogonal to it); the first candidate
    whose refitted plane (mean offset) moves no surfel centre of the group by more than
    half of `tolerance` voxels is taken, else the group keeps its plane. Integer normals
    keep the relations exact: parallel planes share a normal, orthogonal ones have a zero
    dot product, symmetric ones are exact mirrors (CGAL's shape regularisation does the
    same in floating point).

    Parameters
    ----------
    segmentation : Segmentation
        The segments and their planes.
    group : (s,) int64
        First segment of each segment's group (:func:`share_planes`).
    roots : (r,) int64
        The groups to regularise (their first segments, increasing, so largest first).
    tolerance : float, optional
        In voxels; default :func:`sharing_tolerance`.

    Returns
    -------
    (r, 4) int64
        ``normal . X + offset == 0`` per group in doubled grid coordinates, normals
        gcd-reduced.
    """
    if tolerance is None:
        tolerance = sharing_tolerance(segmentation)
    rows = np.column_stack([segmentation.normals, segmentation.offsets]).astype(np.int64)[roots]
    if len(roots) < 2:
        return rows
    centres = segmentation.surfels.doubled_centres()
    index = np.full(len(group), -1, dtype=np.int64)
    index[roots] = np.arange(len(roots))
    order, starts = grouped(index[group[segmentation.labels.astype(np.int64)]], len(roots))
    cos_near = np.cos(np.radians(REGULARISE_ANGLE))
    sin_near = np.sin(np.radians(REGULARISE_ANGLE))
    units = rows[:, :3] / np.linalg.norm(rows[:, :3], axis=1)[:, None]
    mirrors = np.zeros((0, 3), dtype=np.int64)
    turned: dict[tuple[int, int], np.ndarray | None] = {}
    for r in range(1, len(roots)):
        mine = centres[order[starts[r] : starts[r + 1]]]
        # Mirrors among the largest planes (final once visited: the table is kept).
        if r <= SYMMETRY_PLANES:
            mirrors = mirror_table(rows[:r, :3], turned)
        for candidate in _candidates(rows, units, r, mirrors, cos_near, sin_near):
            plane = _refit(candidate, rows[r], mine, tolerance / 2)
            if plane is not None:
                rows[r] = plane
                units[r] = plane[:3] / np.linalg.norm(plane[:3])
                break
    return rows


def _candidates(
    rows: np.ndarray,
    units: np.ndarray,
    r: int,
    mirrors: np.ndarray,
    cos_near: float,
    sin_near: float,
) -> Iterator[np.ndarray]:
    """Yield the regularised normals offered to plane `r`, most relations first.

    Lazily: the orthogonal lattice search costs most and is rarely reached.
    """
    cosines = units[:r] @ units[r]
    for e in np.flatnonzero(np.abs(cosines) >= cos_near):
        yield rows[e, :3] * np.sign(cosines[e])
    square = np.flatnonzero(np.abs(cosines) <= sin_near)[:8]
    for i, e in enumerate(square):
        for f in square[i + 1 :]:
            yield _cross(rows[e, :3].tolist(), rows[f, :3].tolist())
    # A mirror longer than the plane's own fitted normal would only trade a fit for a
    # symmetry the exact kernel pays for (on scans, components of 10^5 and more).
    own = int(np.abs(rows[r, :3]).max())
    yield from _near(mirrors[np.abs(mirrors).max(axis=1, initial=0) <= own], units[r], cos_near)
    for e in square:
        yield _orthogonal_near(rows[e, :3], rows[r, :3])


def _cross(u: list[int], v: list[int]) -> np.ndarray:
    """Exact integer cross product (numpy's general one costs more on one pair)."""
    return np.array(
        [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]],
        dtype=np.int64,
    )


#: Larger planes whose normals serve as mirrors and symmetry axes (the largest ones).
SYMMETRY_PLANES = 16


def mirror(normal: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Return `normal` turned half a turn about `axis`, exactly: ``2 (n.d) d - (d.d) n``.

    Two faces are symmetric about an axis (the two sides of a gable about its ridge's
    vertical, a chamfer's neighbours about the chamfer, an octagon's sides about the one
    between them) when one normal is the other turned by half a turn about it. For
    integer vectors the turned vector is an integer multiple of the exact one.

    Parameters
    ----------
    normal, axis : (3,) int64
        Integer vectors (`axis` not zero).

    Returns
    -------
    (3,) int64
        The turned normal, gcd-reduced.

    Examples
    --------
    >>> mirror(np.array([1, 0, 1]), np.array([0, 0, 1])).tolist()
    [-1, 0, 1]
    """
    n = [int(v) for v in normal]  # Python integers: no overflow
    d = [int(v) for v in axis]
    along = sum(a * b for a, b in zip(n, d))
    length = sum(b * b for b in d)
    turned = [2 * along * b - length * a for a, b in zip(n, d)]
    divisor = math.gcd(*turned) or 1
    return np.array([v // divisor for v in turned], dtype=object)


def mirror_table(
    normals: np.ndarray, known: dict[tuple[int, int], np.ndarray | None] | None = None
) -> np.ndarray:
    """Return every exact mirror of one of `normals` about another, both orientations.

    Mirrors whose components exceed `MAX_NORMAL` are left out: on a part at a generic
    orientation the exact symmetric normal is usually that long (about the cube of the
    normals' size), and the relation cannot be kept exactly there.

    Parameters
    ----------
    normals : (k, 3) int64
        Integer normals (the largest planes').
    known : dict, optional
        The mirrors of an earlier call on a prefix of the same `normals`, by ``(d, m)``
        (``None`` for one too long); filled in, so that growing the table one normal at a
        time turns each pair once.

    Returns
    -------
    (m, 3) int64
        The mirrors ``+-mirror(normals[m], normals[d])``, ``m != d``, by ``d`` then ``m``.
    """
    known = {} if known is None else known
    table = []
    for d, axis in enumerate(normals):
        for m, normal in enumerate(normals):
            if m == d:
                continue
            if (d, m) not in known:
                turned = mirror(normal, axis)
                short = max(abs(int(v)) for v in turned) <= MAX_NORMAL
                known[d, m] = turned.astype(np.int64) if short else None
            turned = known[d, m]
            if turned is not None:
                table += [turned, -turned]
    return np.array(table, dtype=np.int64).reshape(-1, 3)


def _near(vectors: np.ndarray, unit: np.ndarray, cos_near: float) -> list[np.ndarray]:
    """Return the `vectors` within the angle of `cos_near` of `unit`, closest first."""
    if len(vectors) == 0:
        return []
    floats = vectors.astype(np.float64)
    cosines = floats @ unit / np.linalg.norm(floats, axis=1)
    close = np.flatnonzero(cosines >= cos_near)
    return [vectors[i] for i in close[np.argsort(-cosines[close], kind="stable")]]


def _orthogonal_near(normal: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Return a short integer vector exactly orthogonal to `normal`, near `target`.

    The integer vectors orthogonal to a primitive ``m = (a, b, c)`` form a plane lattice
    with the basis ``(b / g, -a / g, 0)`` and ``(-c x, -c y, g)``, ``g = gcd(a, b) =
    a x + b y``; Lagrange-reduced, short vectors near any direction have small
    coordinates, found as the best rational approximations of the ratio of the
    coordinates of `target`'s projection, until the direction is within a tenth of
    `REGULARISE_ANGLE` of it (a zero vector if none is up to `MAX_NORMAL`, which `_refit`
    refuses).
    """
    m = np.asarray(normal, dtype=np.int64) // max(1, int(np.gcd.reduce(np.abs(normal))))
    basis = _reduced(*_orthogonal_basis(int(m[0]), int(m[1]), int(m[2])))
    t = np.asarray(target, dtype=np.float64)
    t = t - (t @ m) / float(m @ m) * m
    cx, cy = np.linalg.lstsq(basis.T.astype(np.float64), t, rcond=None)[0]
    cos_goal = np.cos(np.radians(REGULARISE_ANGLE / 10.0))
    # The direction cx u + cy v by the best rational approximations of the ratio of its
    # coordinates (continued fractions): shortest lattice vectors first.
    swap = abs(cy) > abs(cx)
    lead, ratio = (cy, cx / cy) if swap else (cx, cy / cx)
    limit = 1
    while limit * np.abs(basis).max() <= MAX_NORMAL:
        f = Fraction(ratio).limit_denominator(limit)
        x, y = (f.numerator, f.denominator) if swap else (f.denominator, f.numerator)
        candidate = int(np.sign(lead)) * (x * basis[0] + y * basis[1])
        length = np.linalg.norm(candidate)
        if length > 0 and candidate @ t / (length * np.linalg.norm(t)) >= cos_goal:
            return candidate
        limit *= 2
    return np.zeros(3, dtype=np.int64)


def _orthogonal_basis(a: int, b: int, c: int) -> tuple[np.ndarray, np.ndarray]:
    """Return a basis of the integer vectors orthogonal to the primitive ``(a, b, c)``."""
    if a == 0 and b == 0:
        return np.array([1, 0, 0], dtype=np.int64), np.array([0, 1, 0], dtype=np.int64)
    g, x, y = _extended_gcd(a, b)
    first = np.array([b // g, -a // g, 0], dtype=np.int64)
    second = np.array([-c * x, -c * y, g], dtype=np.int64)
    return first, second


def _extended_gcd(a: int, b: int) -> tuple[int, int, int]:
    """Return ``(g, x, y)`` with ``g = gcd(a, b) = a x + b y``, ``g > 0``."""
    old, r, old_x, x, old_y, y = a, b, 1, 0, 0, 1
    while r:
        q = old // r
        old, r = r, old - q * r
        old_x, x = x, old_x - q * x
        old_y, y = y, old_y - q * y
    if old < 0:
        old, old_x, old_y = -old, -old_x, -old_y
    return old, old_x, old_y


def _reduced(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Lagrange-reduce the plane lattice basis ``(u, v)``: shortest vectors first."""
    u, v = u.copy(), v.copy()
    if u @ u > v @ v:
        u, v = v, u
    while True:
        q = int(np.round((u @ v) / (u @ u)))
        v = v - q * u
        if v @ v >= u @ u:
            return np.array([u, v])
        u, v = v, u


def _refit(
    normal: np.ndarray, plane: np.ndarray, centres: np.ndarray, shift: float
) -> np.ndarray | None:
    """Return the plane of `normal` through the mean of `centres`, or None if it is off.

    The plane is ``[a, b, c, offset]``, `normal` reduced and turned to `plane`'s; None
    unless the normal is within `REGULARISE_ANGLE` of `plane`'s, small enough
    (`MAX_NORMAL`), and no centre is `shift` voxels nearer to or farther from it than
    from `plane`: the face moves by at most that much.
    """
    normal = np.asarray(normal, dtype=np.int64)
    divisor = np.gcd.reduce(np.abs(normal))
    if divisor == 0:
        return None
    normal = normal // divisor
    towards = plane[:3]
    if normal @ towards < 0:
        normal = -normal
    if np.abs(normal).max() > MAX_NORMAL:
        return None
    length = float(np.linalg.norm(normal))
    cosine = float(normal @ towards) / (length * float(np.linalg.norm(towards)))
    if cosine < np.cos(np.radians(REGULARISE_ANGLE)):
        return None
    values = centres @ normal
    offset = -int(np.floor(values.mean() + 0.5))
    before = (centres @ towards + plane[3]) / np.linalg.norm(towards)
    after = (values + offset) / length
    if np.abs(after - before).max() > 2.0 * shift:  # doubled units
        return None
    return np.array([*normal, offset], dtype=np.int64)


#: Groups whose first segment has fewer surfels than this have a poorly held plane (a
#: narrow face cut into pieces by its neighbours): `join_small_groups` may refit them.
JOIN_SIZE = 64

#: Small groups join only when their boxes are this close (voxels) and their planes this
#: close to parallel (degrees).
JOIN_GAP = 2
JOIN_ANGLE = 15.0

#: A joined group's integer normal is its unit normal times this, rounded.
JOIN_NORMAL_SCALE = 1024


def join_small_groups(
    segmentation: Segmentation, group: np.ndarray, tolerance: float | None = None
) -> tuple[np.ndarray, Segmentation]:
    """Join small groups that one refitted plane explains; return the groups and planes.

    A face a few voxels wide between two large faces (the top of a bracket's wall past
    its chamfer) loses its edge surfels to them, and what is left is cut into pieces of
    10-30 surfels that touch only the large faces, each with a plane tilted by up to 10
    degrees across the face: none is within the tolerance of another's plane, so
    `share_planes` leaves each its own face. Here groups whose first segment has fewer
    than `JOIN_SIZE` surfels (and is no speck), visited largest first, take in the
    small groups whose
    boxes come within `JOIN_GAP` voxels of theirs and whose planes are within
    `JOIN_ANGLE` degrees of parallel, when their inner voxels are one digital plane of
    the segments' thickness (as one segment's are: only the adjacency kept them apart)
    and the least-squares plane of all their surfel centres holds every one within
    `tolerance` voxels, and they face its side. The joined group's plane is that fit
    (its normal rounded at `JOIN_NORMAL_SCALE`). The facet stage keeps the result only
    where it builds better (`facet._with_joined_pieces`).

    Parameters
    ----------
    segmentation : Segmentation
        The segments and their planes.
    group : (s,) int64
        First segment of each segment's group (:func:`share_planes`).
    tolerance : float, optional
        In voxels; default :func:`sharing_tolerance`.

    Returns
    -------
    group : (s,) int64
        The groups, the joined ones under the first segment of the largest.
    segmentation : Segmentation
        `segmentation` with the refitted planes on those first segments.
    """
    if tolerance is None:
        tolerance = sharing_tolerance(segmentation)
    sizes = segmentation.sizes
    small = (sizes >= MIN_SEGMENT_SIZE) & (sizes < JOIN_SIZE)  # specks get no plane anyway
    roots = np.flatnonzero((group == np.arange(len(group))) & small)
    if len(roots) < 2:
        return group, segmentation
    labels = segmentation.labels.astype(np.int64)
    centres = segmentation.surfels.doubled_centres().astype(np.float64)
    voxels = segmentation.surfels.voxel.astype(np.int64)
    steps = DIRECTIONS[segmentation.surfels.direction].astype(np.float64)
    p, q = segmentation.thickness
    order, starts = grouped(group[labels], len(group))
    members = [order[starts[r] : starts[r + 1]] for r in roots]
    low = np.array([centres[m].min(axis=0) for m in members])
    high = np.array([centres[m].max(axis=0) for m in members])
    normals = segmentation.normals[roots].astype(np.float64)
    units = normals / np.linalg.norm(normals, axis=1)[:, None]
    alive = np.ones(len(roots), dtype=bool)
    cos_join = math.cos(math.radians(JOIN_ANGLE))
    gap = 2.0 * (JOIN_GAP + 1)  # doubled units, box to box (centres are half a voxel in)
    group = group.copy()
    fitted: dict[int, np.ndarray] = {}
    for i in range(len(roots)):
        if not alive[i]:
            continue
        tried = np.zeros(len(roots), dtype=bool)
        while True:
            near = (
                alive
                & ~tried
                & (np.arange(len(roots)) > i)
                & (units @ units[i] >= cos_join)
                & (low - gap <= high[i]).all(axis=1)
                & (low[i] - gap <= high).all(axis=1)
            )
            if not near.any():
                break
            j = int(np.flatnonzero(near)[0])
            tried[j] = True
            union = np.concatenate([members[i], members[j]])
            plane = _fit_within(centres[union], steps[union], units[i], 2.0 * tolerance)
            if plane is None or not _core.is_digital_plane(
                np.unique(voxels[union], axis=0), "naive", None, p, q
            ):
                continue
            group[group == roots[j]] = roots[i]
            members[i], alive[j] = union, False
            low[i], high[i] = np.minimum(low[i], low[j]), np.maximum(high[i], high[j])
            units[i] = plane[:3] / np.linalg.norm(plane[:3])
            fitted[int(roots[i])] = plane
            tried[:] = False  # the grown box and the new plane may reach others
    if not fitted:
        return group, segmentation
    new_normals = segmentation.normals.copy()
    new_offsets = segmentation.offsets.copy()
    for a, plane in fitted.items():
        new_normals[a], new_offsets[a] = plane[:3], plane[3]
    return group, dataclasses.replace(segmentation, normals=new_normals, offsets=new_offsets)


def _fit_within(
    points: np.ndarray, steps: np.ndarray, facing: np.ndarray, limit: float
) -> np.ndarray | None:
    """Return the integer least-squares plane of `points` when it holds them all.

    The plane (doubled coordinates, ``normal . X + offset == 0``, gcd-reduced, turned
    along the surfels' directions `steps`) must face the way of `facing` and keep every
    point within `limit`. None otherwise.
    """
    unit, centre = principal_plane(points, steps)
    if unit @ facing <= 0:
        return None
    plane = integer_plane(unit, centre, JOIN_NORMAL_SCALE)
    gaps = np.abs(points @ plane[:3] + plane[3]) / np.linalg.norm(plane[:3])
    return plane if gaps.max() <= limit else None
