"""Exact parallel-beam projection of a closed triangle mesh, and its vertex gradient.

For a closed, outward-oriented mesh and a ray ``x = o + s w``, the chord length is
``p = sum_t sign(n_t . w) * s_t`` over the triangles ``t`` the ray crosses, ``s_t`` the
ray parameter of the crossing (exit facets count ``+s``, entry facets ``-s``; the
report's signed form of the thesis's P3). Each triangle is rasterised onto each
detector: its pixel centres are found by edge functions in pixel units, and the depth by
barycentric interpolation, so the cost is O(triangles + covered pixels) per view.

Singular rays (a pixel centre exactly on a projected edge or vertex) are decided by a
symbolic perturbation: the pixel centre is moved to ``(x + eps, y + eps^2)``. An edge
function that is exactly zero takes the sign of its perturbation, and each edge's
function is computed once in a canonical direction (lower vertex index first) and
negated for the other triangle, so the two triangles that share an edge never both
claim, or both miss, a pixel centre on it: every ray crosses a closed mesh an even
number of times, as in the voxeliser's rule (``core/src/voxel.rs``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .geometry import Geometry, View

#: Pixel-triangle pairs handled at once (bounds the working memory to ~100 MB).
CHUNK = 1 << 21


@dataclass(frozen=True)
class Hits:
    """The ray/triangle crossings of one view.

    Attributes
    ----------
    triangle : (h,) int64
        The triangle crossed.
    pixel : (h,) int64
        Flat pixel index ``i * nv + j``.
    sign : (h,) float64
        +1 where the ray leaves the solid (``n . w > 0``), -1 where it enters.
    depth : (h,) float64
        ``x . w`` of the crossing point.
    weights : (h, 3) float64
        Barycentric coordinates of the crossing in the triangle.
    """

    triangle: np.ndarray
    pixel: np.ndarray
    sign: np.ndarray
    depth: np.ndarray
    weights: np.ndarray


def check_mesh(vertices: object, triangles: object) -> tuple[np.ndarray, np.ndarray]:
    """Return `vertices` as (n, 3) float64 and `triangles` as (m, 3) int64, checked."""
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles)
    if v.ndim != 2 or v.shape[1] != 3 or not np.all(np.isfinite(v)):
        raise InputError(f"vertices must be a finite (n, 3) array, got shape {v.shape}")
    if t.ndim != 2 or t.shape[1] != 3 or (t.size and not np.issubdtype(t.dtype, np.integer)):
        raise InputError(f"triangles must be an (m, 3) integer array, got shape {t.shape}")
    t = t.astype(np.int64)
    if t.size and (t.min() < 0 or t.max() >= len(v)):
        raise InputError("triangles refer to vertices that do not exist")
    return v, t


def _edge_sign(e: np.ndarray, dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """Return the sign of an edge function after the symbolic perturbation."""
    tie = np.where(dy != 0, -np.sign(dy), np.sign(dx))
    return np.where(e != 0, np.sign(e), tie)


def view_hits(
    vertices: np.ndarray, triangles: np.ndarray, view: View, shift: np.ndarray | None = None
) -> Hits:
    """Return every crossing of the view's pixel rays with the mesh's triangles.

    Parameters
    ----------
    vertices : (n, 3) float64
        Vertex positions.
    triangles : (m, 3) int64
        Outward oriented (counter-clockwise seen from outside).
    view : View
        The view.
    shift : (3,) float64, optional
        The vertices are ``x - shift`` (for precision): the rays are moved to match,
        and depths are measured from ``shift``.

    Returns
    -------
    Hits
    """
    vertices, triangles = check_mesh(vertices, triangles)
    local = view.to_detector(vertices)
    origin = view.origin
    if shift is not None:
        origin = origin - np.array([shift @ view.u, shift @ view.v])
    x = (local[:, 0] - origin[0]) / view.pitch[0]  # pixel units: centres at integers
    y = (local[:, 1] - origin[1]) / view.pitch[1]
    depth = local[:, 2]
    nu, nv = view.size
    tx, ty = x[triangles], y[triangles]
    i0 = np.clip(np.ceil(tx.min(axis=1)), 0, nu).astype(np.int64)
    i1 = np.clip(np.floor(tx.max(axis=1)), -1, nu - 1).astype(np.int64)
    j0 = np.clip(np.ceil(ty.min(axis=1)), 0, nv).astype(np.int64)
    j1 = np.clip(np.floor(ty.max(axis=1)), -1, nv - 1).astype(np.int64)
    ni = np.maximum(i1 - i0 + 1, 0)
    nj = np.maximum(j1 - j0 + 1, 0)
    counts = ni * nj
    # Canonical edges: (k, k+1) from the lower vertex index to the higher.
    a = triangles
    b = np.roll(triangles, -1, axis=1)
    flip = a > b
    start = np.where(flip, b, a)
    end = np.where(flip, a, b)
    orient = np.where(flip, -1.0, 1.0)
    edx, edy = x[end] - x[start], y[end] - y[start]
    sx, sy = x[start], y[start]
    parts: list[tuple[np.ndarray, ...]] = []
    order = np.flatnonzero(counts)
    bounds = np.cumsum(counts[order])
    first = 0
    while first < len(order):
        last = int(np.searchsorted(bounds, (bounds[first - 1] if first else 0) + CHUNK))
        last = max(last, first + 1)
        tri = order[first:last]
        parts.append(
            _chunk_hits(tri, counts, i0, j0, nj, sx, sy, edx, edy, orient, triangles, depth, nv)
        )
        first = last
    if not parts:
        empty = np.zeros(0)
        return Hits(empty.astype(np.int64), empty.astype(np.int64), empty, empty, np.zeros((0, 3)))
    return Hits(*(np.concatenate(column) for column in zip(*parts)))


def _chunk_hits(
    tri: np.ndarray,
    counts: np.ndarray,
    i0: np.ndarray,
    j0: np.ndarray,
    nj: np.ndarray,
    sx: np.ndarray,
    sy: np.ndarray,
    edx: np.ndarray,
    edy: np.ndarray,
    orient: np.ndarray,
    triangles: np.ndarray,
    depth: np.ndarray,
    nv: int,
) -> tuple[np.ndarray, ...]:
    c = counts[tri]
    t = np.repeat(tri, c)
    offsets = np.repeat(np.cumsum(c) - c, c)
    k = np.arange(len(t)) - offsets
    pi = i0[t] + k // nj[t]
    pj = j0[t] + k % nj[t]
    px = pi.astype(np.float64)[:, None]
    py = pj.astype(np.float64)[:, None]
    dx, dy = edx[t], edy[t]
    e = dx * (py - sy[t]) - dy * (px - sx[t])  # canonical edge functions (h, 3)
    s = np.sign(e)
    if not np.all(s):
        s = _edge_sign(e, dx, dy)
    o = orient[t]
    side = (s * o).sum(axis=1)
    keep = np.abs(side) == 3
    e = e[keep] * o[keep]
    t, pi, pj = t[keep], pi[keep], pj[keep]
    sign = np.sign(side[keep])
    # Edge k runs from vertex k to k+1: its function is the weight of vertex k+2.
    total = e.sum(axis=1)
    good = total != 0
    weights = e[good][:, [1, 2, 0]] / total[good, None]
    t = t[good]
    z = (weights * depth[triangles[t]]).sum(axis=1)
    return t, pi[good] * nv + pj[good], sign[good], z, weights


def project_view(vertices: np.ndarray, triangles: np.ndarray, view: View) -> np.ndarray:
    """Return the (nu, nv) chord lengths of the mesh along the view's pixel rays."""
    vertices, triangles = check_mesh(vertices, triangles)
    shift = vertices.mean(axis=0) if len(vertices) else np.zeros(3)
    hits = view_hits(vertices - shift, triangles, view, shift)
    image = np.bincount(hits.pixel, hits.sign * hits.depth, minlength=view.size[0] * view.size[1])
    return image.reshape(view.size)


def project(vertices: object, triangles: object, geometry: Geometry) -> np.ndarray:
    """Return the exact projections of a closed mesh: an (m, nu, nv) array of chords.

    Parameters
    ----------
    vertices : (n, 3) float
        Vertex positions.
    triangles : (m, 3) int
        A closed, outward-oriented triangle mesh.
    geometry : Geometry
        The views.

    Returns
    -------
    (m, nu, nv) float64
        ``p[k, i, j]``: length of the mesh's interior along the ray of pixel ``[i, j]``
        of view ``k``. A mesh that is not closed, or whose orientation is inconsistent,
        gives signed winding-weighted lengths instead (see `admissible`).

    Examples
    --------
    >>> import numpy as np
    >>> from facetize.tomography import View, Geometry, project, box_mesh
    >>> view = View.from_direction((0, 0, 1), origin=(-1, -1), pitch=0.5, size=3)
    >>> v, t = box_mesh((0.1, 0.1, 0.1), (0.9, 0.9, 0.6))
    >>> project(v, t, Geometry((view,)))[0]
    array([[0. , 0. , 0. ],
           [0. , 0.5, 0. ],
           [0. , 0. , 0. ]])
    """
    vertices, triangles = check_mesh(vertices, triangles)
    return np.stack([project_view(vertices, triangles, view) for view in geometry.views])
