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

from collections.abc import Sequence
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
        Flat pixel index ``i * nv + j`` (`views_hits`: ``k * nu * nv + i * nv + j``
        for view ``k``).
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
    return views_hits(vertices, triangles, (view,), shift)


def views_hits(
    vertices: np.ndarray,
    triangles: np.ndarray,
    views: Sequence[View],
    shift: np.ndarray | None = None,
) -> Hits:
    """Return the crossings of every view's pixel rays with the mesh, in one pass.

    The same crossings as `view_hits` view by view, with ``pixel`` indexing the
    stacked images: ``k * nu * nv + i * nv + j`` for pixel ``[i, j]`` of view ``k``.
    All the views are rasterised together so that the numpy overhead is paid once
    (a view of a few hundred triangles has only a few hundred crossings).

    Parameters
    ----------
    vertices : (n, 3) float64
        Vertex positions.
    triangles : (m, 3) int64
        Outward oriented (counter-clockwise seen from outside).
    views : sequence of View
        Views of one detector size.
    shift : (3,) float64, optional
        See `view_hits`.

    Returns
    -------
    Hits
    """
    vertices, triangles = check_mesh(vertices, triangles)
    nu, nv = views[0].size
    if any(v.size != (nu, nv) for v in views):
        raise InputError("every view must have the same detector size")
    frames = np.stack([np.stack([v.u, v.v, v.direction]) for v in views])  # (k, 3, 3)
    origin = np.stack([v.origin for v in views])
    pitch = np.stack([v.pitch for v in views])
    if shift is not None:
        origin = origin - frames[:, :2] @ np.asarray(shift, dtype=np.float64)
    local = frames.reshape(-1, 3) @ vertices.T  # (3 k, n): rows u, v, w of each view
    x = ((local[0::3] - origin[:, :1]) / pitch[:, :1]).reshape(-1)  # pixel units
    y = ((local[1::3] - origin[:, 1:]) / pitch[:, 1:]).reshape(-1)
    z = local[2::3].reshape(-1)
    count, n = len(triangles), len(vertices)
    # Pairs q = view * m + triangle; per-pair columns are 1-D arrays (structure of
    # arrays): row gathers and axis-1 reductions of (h, 3) arrays cost ten times more.
    corners = (np.arange(len(views))[:, None, None] * n + triangles[None]).reshape(-1, 3).T
    tx, ty = x[corners], y[corners]  # (3, k m)
    i0 = np.clip(np.ceil(np.minimum(np.minimum(tx[0], tx[1]), tx[2])), 0, nu).astype(np.int64)
    i1 = np.clip(np.floor(np.maximum(np.maximum(tx[0], tx[1]), tx[2])), -1, nu - 1)
    j0 = np.clip(np.ceil(np.minimum(np.minimum(ty[0], ty[1]), ty[2])), 0, nv).astype(np.int64)
    j1 = np.clip(np.floor(np.maximum(np.maximum(ty[0], ty[1]), ty[2])), -1, nv - 1)
    ni = np.maximum(i1.astype(np.int64) - i0 + 1, 0)
    nj = np.maximum(j1.astype(np.int64) - j0 + 1, 0)
    counts = ni * nj
    # Canonical edges: (k, k+1) from the lower vertex index to the higher.
    a = corners
    b = np.roll(corners, -1, axis=0)
    flip = a > b
    start = np.where(flip, b, a)
    end = np.where(flip, a, b)
    orient = np.where(flip, -1.0, 1.0)
    sx, sy = x[start], y[start]
    edges = (sx, sy, x[end] - sx, y[end] - sy, orient)
    parts: list[tuple[np.ndarray, ...]] = []
    order = np.flatnonzero(counts)
    bounds = np.cumsum(counts[order])
    first = 0
    while first < len(order):
        last = int(np.searchsorted(bounds, (bounds[first - 1] if first else 0) + CHUNK))
        last = max(last, first + 1)
        pairs = order[first:last]
        parts.append(_chunk_hits(pairs, counts, i0, j0, nj, edges, z[corners], count, nu, nv))
        first = last
    if not parts:
        empty = np.zeros(0)
        return Hits(empty.astype(np.int64), empty.astype(np.int64), empty, empty, np.zeros((0, 3)))
    return Hits(*(np.concatenate(column) for column in zip(*parts)))


def _chunk_hits(
    pairs: np.ndarray,
    counts: np.ndarray,
    i0: np.ndarray,
    j0: np.ndarray,
    nj: np.ndarray,
    edges: tuple[np.ndarray, ...],
    depth: np.ndarray,
    count: int,
    nu: int,
    nv: int,
) -> tuple[np.ndarray, ...]:
    sx, sy, edx, edy, orient = edges  # each (3, pairs)
    c = counts[pairs]
    q = np.repeat(pairs, c)
    offsets = np.repeat(np.cumsum(c) - c, c)
    k = np.arange(len(q)) - offsets
    width = nj[q]
    pi = i0[q] + k // width
    pj = j0[q] + k % width
    px, py = pi.astype(np.float64), pj.astype(np.float64)
    # Canonical edge functions, then oriented for this triangle.
    e = [edx[r][q] * (py - sy[r][q]) - edy[r][q] * (px - sx[r][q]) for r in range(3)]
    f = [e[r] * orient[r][q] for r in range(3)]
    if all(np.all(values != 0) for values in e):
        keep = ((f[0] > 0) & (f[1] > 0) & (f[2] > 0)) | ((f[0] < 0) & (f[1] < 0) & (f[2] < 0))
    else:
        s = [_edge_sign(e[r], edx[r][q], edy[r][q]) * orient[r][q] for r in range(3)]
        keep = np.abs(s[0] + s[1] + s[2]) == 3
    f = [values[keep] for values in f]
    q, pi, pj = q[keep], pi[keep], pj[keep]
    total = f[0] + f[1] + f[2]
    sign = np.sign(total)
    good = total != 0
    # Edge r runs from vertex r to r+1: its function is the weight of vertex r+2.
    inverse = 1.0 / total[good]
    weights = np.column_stack([f[1][good] * inverse, f[2][good] * inverse, f[0][good] * inverse])
    q = q[good]
    z = weights[:, 0] * depth[0][q] + weights[:, 1] * depth[1][q] + weights[:, 2] * depth[2][q]
    pixel = (q // count) * (nu * nv) + pi[good] * nv + pj[good]
    return q % count, pixel, sign[good], z, weights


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
    shift = vertices.mean(axis=0) if len(vertices) else np.zeros(3)
    hits = views_hits(vertices - shift, triangles, geometry.views, shift)
    images = np.bincount(
        hits.pixel, hits.sign * hits.depth, minlength=int(np.prod(geometry.shape))
    )
    return images.reshape(geometry.shape)
