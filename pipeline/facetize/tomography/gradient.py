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
from .projector import Hits, check_mesh, view_hits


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
    gradient = np.zeros_like(vertices)
    projections = np.zeros(geometry.shape)
    for index, view in enumerate(geometry.views):
        hits = view_hits(local, triangles, view, shift)
        if check and ok:
            ok = rays_admissible(hits)
        size = view.size[0] * view.size[1]
        image = np.bincount(hits.pixel, hits.sign * hits.depth, minlength=size)
        projections[index] = image.reshape(view.size)
        residual = image - np.asarray(data[index], dtype=np.float64).reshape(-1)
        n = normals[hits.triangle]
        scale = 2.0 * residual[hits.pixel] / np.abs(n @ view.direction)
        weights = hits.weights * scale[:, None]  # (h, 3)
        corners = triangles[hits.triangle].reshape(-1)
        contributions = (weights[:, :, None] * n[:, None, :]).reshape(-1, 3)
        for axis in range(3):
            gradient[:, axis] += np.bincount(
                corners, contributions[:, axis], minlength=len(vertices)
            )
    residual = projections - data
    return float(np.sum(residual**2)), gradient, projections, ok


def rays_admissible(hits: Hits) -> bool:
    """Return whether, along every ray, the crossings alternate entry, exit, entry, ...

    Sorted by depth, the winding number must stay 0 or 1 and end at 0: a
    self-intersection, a fold or a flipped triangle that a ray meets breaks this.
    """
    if len(hits.pixel) == 0:
        return True
    order = np.lexsort((hits.depth, hits.pixel))
    pixel, step = hits.pixel[order], -hits.sign[order]  # entry +1, exit -1
    winding = np.cumsum(step)
    starts = np.flatnonzero(np.r_[True, pixel[1:] != pixel[:-1]])
    base = np.repeat(winding[starts] - step[starts], np.diff(np.r_[starts, len(pixel)]))
    local = winding - base
    if np.any((local < -0.5) | (local > 1.5)):
        return False
    ends = np.r_[starts[1:] - 1, len(pixel) - 1]
    return not np.any(np.abs(local[ends]) > 0.5)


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
