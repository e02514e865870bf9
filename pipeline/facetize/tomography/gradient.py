"""The data term ``K(V) = ||A(V) - d||^2`` of a mesh and its exact vertex gradient.

With point detectors, a pixel's chord ``p`` is a continuous, piecewise smooth function
of the vertex positions: where a pixel centre crosses a projected edge between two
facets both facets have the same depth there, and at a silhouette edge the entry and
exit depths coincide. So, away from the measure-zero configurations where a pixel
centre lies exactly on a projected edge (the thesis's Prop. 10), the derivative is the
interior term alone, with **no boundary (silhouette) term** to add:

``dp/dV_k = sum_{facets f containing k crossed by the ray} lambda_k n_f / |n_f . w|``

(``lambda_k`` the barycentric weight of vertex ``k`` at the crossing, ``n_f`` the
outward normal). A silhouette term only appears for detectors that integrate over the
pixel area, which this model (the thesis's) does not do.
"""

from __future__ import annotations

import numpy as np

from .geometry import Geometry
from .projector import Hits, check_mesh, view_hits, views_hits


def data_term(
    vertices: object, triangles: object, geometry: Geometry, data: np.ndarray
) -> tuple[float, np.ndarray, np.ndarray]:
    """Return ``K = ||A(V) - d||^2``, its gradient and the projections ``A(V)``.

    See `evaluate`, which also says whether the mesh is admissible.
    """
    k, gradient, projections, _ = evaluate(vertices, triangles, geometry, data, check=False)
    return k, gradient, projections


def evaluate(
    vertices: object,
    triangles: object,
    geometry: Geometry,
    data: np.ndarray,
    *,
    check: bool = True,
) -> tuple[float, np.ndarray, np.ndarray, bool]:
    """Return ``K = ||A(V) - d||^2``, its gradient and the projections ``A(V)``.

    Parameters
    ----------
    vertices : (n, 3) float
        Vertex positions.
    triangles : (m, 3) int
        A closed, outward-oriented mesh.
    geometry : Geometry
        The views.
    data : (views, nu, nv) float
        The measured projections ``d``.
    check : bool, default True
        Also test admissibility (`rays_admissible`) on the same ray crossings.

    Returns
    -------
    K : float
    gradient : (n, 3) float64
        ``dK/dV``, exact wherever ``A`` is differentiable (see the module notes).
    projections : (views, nu, nv) float64
    admissible : bool
        ``rays_admissible`` of every view's crossings (True when `check` is False).
    """
    vertices, triangles = check_mesh(vertices, triangles)
    shift = vertices.mean(axis=0) if len(vertices) else np.zeros(3)
    local = vertices - shift
    a, b, c = local[triangles[:, 0]], local[triangles[:, 1]], local[triangles[:, 2]]
    normals = np.cross(b - a, c - a)
    ok = not check or bool(np.all(np.any(normals != 0, axis=1)))
    hits = views_hits(local, triangles, geometry.views, shift)  # all views in one pass
    if check and ok:
        ok = rays_admissible(hits)
    size = geometry.shape[1] * geometry.shape[2]
    flat = np.bincount(hits.pixel, hits.sign * hits.depth, minlength=len(geometry) * size)
    projections = flat.reshape(geometry.shape)
    residual = flat - np.asarray(data, dtype=np.float64).reshape(-1)
    directions = np.stack([view.direction for view in geometry.views])
    n = normals[hits.triangle]
    slope = np.abs(np.einsum("ij,ij->i", n, directions[hits.pixel // size]))
    scale = 2.0 * residual[hits.pixel] / slope
    # The normal is per triangle: sum the hits' barycentric weights per triangle and
    # corner first, then scatter the (triangle, corner) sums times the normal.
    count = len(triangles)
    corner_sums = np.stack(
        [
            np.bincount(hits.triangle, hits.weights[:, k] * scale, minlength=count)
            for k in range(3)
        ],
        axis=1,
    )
    contributions = corner_sums[:, :, None] * normals[:, None, :]  # (m, 3, 3)
    index = (3 * triangles[:, :, None] + np.arange(3)).reshape(-1)
    gradient = np.bincount(index, contributions.reshape(-1), minlength=3 * len(vertices))
    return float(np.sum(residual**2)), gradient.reshape(-1, 3), projections, ok


def rays_admissible(hits: Hits) -> bool:
    """Return whether, along every ray, the crossings alternate entry, exit, entry, ...

    Sorted by depth, the winding number must stay 0 or 1 and end at 0: a
    self-intersection, a fold or a flipped triangle that a ray meets breaks this.
    """
    return len(bad_rays(hits)) == 0


def bad_rays(hits: Hits) -> np.ndarray:
    """Return the pixels (as in ``hits.pixel``) whose rays break `rays_admissible`'s rule.

    Most rays cross a near-convex mesh twice; those are checked without sorting (one
    entry and one exit, the exit not in front of the entry: a non-negative chord), and
    only the rays with more crossings are sorted by depth.
    """
    if len(hits.pixel) == 0:
        return np.zeros(0, dtype=np.int64)
    size = int(hits.pixel.max()) + 1
    count = np.bincount(hits.pixel, minlength=size)
    balance = np.bincount(hits.pixel, hits.sign, minlength=size)
    chord = np.bincount(hits.pixel, hits.sign * hits.depth, minlength=size)
    bad = (count % 2 == 1) | (balance != 0) | ((count == 2) & (chord < 0))
    many = count[hits.pixel] > 2
    if np.any(many):
        pixel, depth = hits.pixel[many], hits.depth[many]
        order = np.argsort(depth, kind="stable")
        order = order[np.argsort(pixel[order], kind="stable")]  # by pixel, then depth
        pixel, step = pixel[order], -hits.sign[many][order]  # entry +1, exit -1
        winding = np.cumsum(step)
        starts = np.flatnonzero(np.r_[True, pixel[1:] != pixel[:-1]])
        base = np.repeat(winding[starts] - step[starts], np.diff(np.r_[starts, len(pixel)]))
        local = winding - base
        bad[pixel[(local < -0.5) | (local > 1.5)]] = True
    return np.flatnonzero(bad)


def projection_jacobian_column(
    vertices: object, triangles: object, geometry: Geometry, vertex: int, axis: int
) -> np.ndarray:
    """Return ``dA(V)/dV[vertex, axis]`` as a (views, nu, nv) array (for tests and checks)."""
    vertices, triangles = check_mesh(vertices, triangles)
    column = np.zeros(geometry.shape)
    normals = np.cross(
        vertices[triangles[:, 1]] - vertices[triangles[:, 0]],
        vertices[triangles[:, 2]] - vertices[triangles[:, 0]],
    )
    for index, view in enumerate(geometry.views):
        hits = view_hits(vertices, triangles, view)
        corner = triangles[hits.triangle] == vertex
        weight = (hits.weights * corner).sum(axis=1)
        n = normals[hits.triangle]
        values = weight * n[:, axis] / np.abs(n @ view.direction)
        size = view.size[0] * view.size[1]
        column[index] = np.bincount(hits.pixel, values, minlength=size).reshape(view.size)
    return column
