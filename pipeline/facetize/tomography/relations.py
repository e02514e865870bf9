"""Design intent for the planar prior: exact parallel and orthogonal faces, if the data agree.

At 10 dB a small face of a machined part can come out a few degrees off (a riser of a
stepped block, 5 pixels high: 4-10 degrees on some noise draws) while the fitted solid
explains the projections as well as the true one does: the data cannot tell the two
apart. Machined faces are mostly parallel or orthogonal to larger ones, so, as the
segmentation's regularisation does for voxel planes (`facetize.regularise`), each plane,
largest first, takes the nearest of

- a larger plane's normal (parallel), or the cross product of two larger normals, then
- the projection of its normal orthogonal to a larger one,

within `RELATION_ANGLE`. Whether the relations hold is then left to the data: the planes
are fitted again with every normal held (the related ones, and the others where the free
fit put them, so that the relations stay exact; `planar.fit_cells`), and the related solid
is kept when Akaike's criterion prefers it, i.e. when its data term exceeds the free fit's
by less than ``2 sigma^2`` per degree of freedom the relations remove (two for a parallel
or cross-product normal, one for an orthogonal one).
"""

from __future__ import annotations

import numpy as np

#: Largest angle, in degrees, between a plane's fitted normal and a related one.
RELATION_ANGLE = 10.0


def _angle(u: np.ndarray, v: np.ndarray) -> float:
    """Angle between two unit vectors, in degrees."""
    return float(np.degrees(np.arccos(np.clip(u @ v, -1.0, 1.0))))


def related_normal(
    normal: np.ndarray,
    larger: list[np.ndarray],
    angle: float = RELATION_ANGLE,
    meets: list[bool] | None = None,
) -> tuple[np.ndarray, int] | None:
    """Return the related normal nearest `normal` within `angle`, and the freedom it removes.

    Parameters
    ----------
    normal : (3,) float64
        A unit normal.
    larger : list of (3,) float64
        The unit normals of the larger planes, already related.
    angle : float
        Degrees.
    meets : list of bool, optional
        Per larger plane, whether the plane meets it (at a corner of the solid): it
        cannot be parallel to those.

    Returns
    -------
    (normal, removed) or None
        The related unit normal, on the side of `normal`, and the degrees of freedom it
        removes (2: parallel or cross product; 1: orthogonal); None when none is within
        `angle`.
    """
    meets = meets if meets is not None else [False] * len(larger)
    full = [
        np.sign(normal @ m) * m for m, met in zip(larger, meets) if normal @ m != 0 and not met
    ]
    for a in range(len(larger)):
        for b in range(a + 1, len(larger)):
            cross = np.cross(larger[a], larger[b])
            length = np.linalg.norm(cross)
            if length > 1e-6:  # two parallel normals have no cross product
                cross = cross / length
                full.append(cross if cross @ normal >= 0 else -cross)
    best = min(full, key=lambda m: _angle(normal, m), default=None)
    if best is not None and _angle(normal, best) <= angle:
        return best, 2
    orthogonal = []
    for m in larger:
        projected = normal - (normal @ m) * m
        length = np.linalg.norm(projected)
        if length > 1e-6:
            orthogonal.append(projected / length)
    best = min(orthogonal, key=lambda m: _angle(normal, m), default=None)
    if best is not None and _angle(normal, best) <= angle:
        return best, 1
    return None


def related_normals(
    planes: np.ndarray,
    meeting: set[tuple[int, int]] | None = None,
    angle: float = RELATION_ANGLE,
) -> dict[int, tuple[np.ndarray, int]]:
    """Relate each plane to the ones before it (see the module).

    Parameters
    ----------
    planes : (k, 4) float64
        Unit normals and offsets, largest face first (as `planar.fit_planes` gives them).
    meeting : set of (int, int), optional
        Pairs ``(i, j)``, ``i < j``, of planes that meet at a corner of the solid (never
        made parallel).
    angle : float
        Degrees.

    Returns
    -------
    dict of int to ((3,) float64, int)
        The planes that take a related normal: that normal and the degrees of freedom
        it removes (`related_normal`).
    """
    normals: dict[int, tuple[np.ndarray, int]] = {}
    larger: list[np.ndarray] = []
    for index in range(len(planes)):
        own = planes[index, :3] / np.linalg.norm(planes[index, :3])
        meets = [(other, index) in (meeting or set()) for other in range(index)]
        related = related_normal(own, larger, angle, meets)
        if related is None:
            larger.append(own)
            continue
        normals[index] = related
        larger.append(related[0])
    return normals


def prefer_related(free: float, related: float, removed: int, sigma2: float) -> bool:
    """Return whether Akaike's criterion prefers the related fit to the free one.

    It does when the related data term exceeds the free one by less than ``2 sigma^2``
    per degree of freedom the relations remove.
    """
    return related < free + 2.0 * sigma2 * removed
