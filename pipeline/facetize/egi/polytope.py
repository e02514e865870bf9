"""The polytope of a support vector: ``P(h) = {x : N x <= h}``, its areas and derivatives.

This is the hot part of the reconstruction. `support_polytope` builds ``P(h)`` through the
polar dual (Lemordant, Pham Dinh & Zouaki 1993, section 3.3): with the origin strictly
inside (``h > 0``), ``P(h)`` is the polar of ``D = conv{N_i / h_i}``. One Qhull call
(`scipy.spatial.ConvexHull`) gives ``D``; everything else is vectorised numpy:

- a hull triangle ``t`` (outward unit normal ``n_t``, plane ``n_t . y = e_t``) is the
  vertex ``x_t = n_t / e_t`` of ``P`` (a vertex of degree more than 3 is several
  triangles with the same dual point);
- a hull vertex ``i`` is the face ``i`` of ``P``; the triangles around it, in order, are
  the face's loop; a point ``N_i / h_i`` that is not a hull vertex is a face that does not
  exist (area 0);
- a hull edge ``(i, j)`` between the triangles ``t`` and ``u`` is the edge ``x_t x_u``
  between the faces ``i`` and ``j``.

Face membership is combinatorial (from the hull's incidences), never decided by a
tolerance on ``|N_i . x - h_i|``, so areas, the Hessian and the face loops agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sparse
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, QhullError

from ..errors import InputError, InternalError
from ..types import FacetModel


@dataclass(frozen=True)
class SupportPolytope:
    """The polytope ``P(h) = {x : normals . x <= h}`` with the origin strictly inside.

    Attributes
    ----------
    normals : (k, 3) float64
        Unit outward normals.
    support : (k,) float64
        The support vector ``h`` (all positive).
    points : (m, 3) float64
        The vertices of ``P``, one per triangle of the dual hull (a vertex where more than
        three faces meet appears once per triangle, at the same place up to rounding).
    corners : (m, 3) int64
        The faces (normal indices) meeting at each vertex: the dual hull's triangles,
        counter-clockwise seen from outside.
    following : (m, 3) int64
        ``following[t, p]``: the vertex after ``t`` on the loop of face ``corners[t, p]``.
    areas : (k,) float64
        Face areas ``S_i(h)``; 0 for a face that does not exist.
    volume : float
        ``V(h) = (1/3) sum h_i S_i(h)``.
    centroid : (3,) float64
        The centre of mass of ``P``.
    """

    normals: np.ndarray
    support: np.ndarray
    points: np.ndarray
    corners: np.ndarray
    following: np.ndarray
    areas: np.ndarray
    volume: float
    centroid: np.ndarray

    @property
    def present(self) -> np.ndarray:
        """The (k,) bool mask of the faces that are vertices of the dual hull."""
        mask = np.zeros(len(self.normals), dtype=bool)
        mask[self.corners.ravel()] = True
        return mask

    def _segments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(face, other, start, end)`` of every loop segment (3 per triangle).

        Segment ``(t, p)`` runs on face ``corners[t, p]`` from vertex ``t`` to vertex
        ``following[t, p]``, along the edge shared with face ``corners[t, (p + 2) % 3]``.
        """
        face = self.corners.ravel()
        other = np.roll(self.corners, -2, axis=1).ravel()
        start = np.repeat(np.arange(len(self.corners)), 3)
        return face, other, start, self.following.ravel()

    def hessian(self) -> sparse.csr_matrix:
        """Return the (k, k) sparse Hessian of the volume, ``d S_i / d h_j``.

        Off the diagonal ``H_ij = L_ij / sin(theta_ij)`` (``L_ij`` the length of the edge
        between faces i and j, ``theta_ij`` the angle between their normals), 0 for faces
        that are not adjacent; on the diagonal ``H_ii = -sum_j H_ij <N_i, N_j>``, from
        the translation invariance ``H N = 0``. Then also ``H h = 2 S(h)``.
        """
        face, other, start, end = self._segments()
        lengths = np.linalg.norm(self.points[end] - self.points[start], axis=1)
        sines = np.linalg.norm(np.cross(self.normals[face], self.normals[other]), axis=1)
        values = lengths / sines
        k = len(self.normals)
        cosines = np.einsum("ij,ij->i", self.normals[face], self.normals[other])
        diagonal = -np.bincount(face, weights=values * cosines, minlength=k)
        rows = np.concatenate([face, np.arange(k)])
        cols = np.concatenate([other, np.arange(k)])
        return sparse.csr_matrix((np.concatenate([values, diagonal]), (rows, cols)), (k, k))

    def support_of(self, indices: np.ndarray) -> np.ndarray:
        """Return ``max_x N_i . x`` over the vertices of ``P``, for the given normals."""
        return (self.normals[indices] @ self.points.T).max(axis=1)

    def diameter(self) -> float:
        """Return the largest distance between two vertices (exact, from the hull)."""
        unique = self.points
        if len(unique) > 400:
            unique = unique[ConvexHull(unique).vertices]
        gaps = unique[:, None, :] - unique[None, :, :]
        return float(np.sqrt(np.einsum("ijk,ijk->ij", gaps, gaps).max()))


def support_polytope(normals: np.ndarray, support: np.ndarray) -> SupportPolytope:
    """Build ``P(h)`` for unit `normals` (k, 3) and a positive `support` vector (k,).

    Parameters
    ----------
    normals : (k, 3) float64
        Unit outward normals that positively span space.
    support : (k,) float64
        ``h_i > 0``: the origin is strictly inside ``P(h)``.

    Returns
    -------
    SupportPolytope
        Vertices, face incidences, areas, volume and centroid.

    Raises
    ------
    InputError
        When some ``h_i <= 0`` or the polytope is flat or unbounded.
    """
    if not (support > 0).all():
        raise InputError("the support vector must be positive (the origin inside)")
    dual = normals / support[:, None]
    try:
        hull = ConvexHull(dual)
    except QhullError as err:
        raise InputError(f"the polytope of the support vector is degenerate: {err}") from None
    corners = hull.simplices.astype(np.int64)
    beside = hull.neighbors.astype(np.int64)
    planes = hull.equations
    if not (planes[:, 3] < 0).all():
        raise InputError("the origin is not inside the dual hull: the polytope is unbounded")
    a, b, c = (dual[corners[:, n]] for n in range(3))
    flipped = np.einsum("ij,ij->i", np.cross(b - a, c - a), planes[:, :3]) < 0
    corners[flipped] = corners[flipped][:, [0, 2, 1]]
    beside[flipped] = beside[flipped][:, [0, 2, 1]]
    points = planes[:, :3] / -planes[:, 3:4]
    # Around corner p of a counter-clockwise triangle (v0, v1, v2), the next triangle
    # counter-clockwise is the one across the edge (v_p, v_{p+2}), opposite v_{p+1}.
    following = np.roll(beside, -1, axis=1)
    face = corners.ravel()
    start = np.repeat(np.arange(len(corners)), 3)
    end = following.ravel()
    k = len(normals)
    moments = np.cross(points[start], points[end])
    areas = np.bincount(face, weights=np.einsum("ij,ij->i", moments, normals[face]), minlength=k)
    areas /= 2.0
    volume = float(support @ areas) / 3.0
    # Tetrahedra (0, foot of face, start, end): volume h_i * fan area / 3, centroid at the
    # mean of the four corners.
    foot = normals[face] * support[face, None]
    fan = np.einsum("ij,ij->i", np.cross(points[start] - foot, points[end] - foot), normals[face])
    weights = support[face] * fan / 6.0
    centroid = (weights[:, None] * (foot + points[start] + points[end])).sum(axis=0) / 4.0
    if volume <= 0 or not np.isfinite(volume):
        raise InternalError(f"the polytope of a support vector has volume {volume}")
    centroid /= volume
    return SupportPolytope(normals, support, points, corners, following, areas, volume, centroid)


def facet_model(
    polytope: SupportPolytope, *, tolerance: float = 1e-9
) -> tuple[FacetModel, np.ndarray]:
    """Return the `FacetModel` of a support polytope and the faces that vanished.

    Vertices closer than ``tolerance * diameter`` (the several dual triangles of a vertex
    where more than three faces meet, or an edge that shrank to nothing) become one
    shared vertex; a face left with fewer than three vertices vanishes.

    Parameters
    ----------
    polytope : SupportPolytope
        The polytope, e.g. at the end of `reconstruct`.
    tolerance : float
        Vertex merging distance, relative to the diameter.

    Returns
    -------
    facets : FacetModel
        One face per surviving normal: outer loop counter-clockwise from outside, plane
        ``(N_i, -h_i)``, ``segments`` the index of the normal.
    vanished : (j,) int64
        The normals whose face does not exist or shrank below the tolerance.

    Raises
    ------
    InternalError
        When the merged model is not watertight (a bug).
    """
    points, corners, following = polytope.points, polytope.corners, polytope.following
    m = len(corners)
    scale = polytope.diameter()
    near = np.linalg.norm(points[following] - points[:, None, :], axis=2) <= tolerance * scale
    rows = np.repeat(np.arange(m), 3)[near.ravel()]
    graph = sparse.coo_matrix(
        (np.ones(len(rows)), (rows, following.ravel()[near.ravel()])), (m, m)
    )
    count, cluster = connected_components(graph, directed=False)
    sums = np.zeros((count, 3))
    np.add.at(sums, cluster, points)
    vertices = sums / np.bincount(cluster, minlength=count)[:, None]
    # The corner position of each (triangle, face) pair, to walk a face's loop.
    where: dict[tuple[int, int], int] = {}
    for t, row in enumerate(corners.tolist()):
        for p, f in enumerate(row):
            where[(t, f)] = p
    first: dict[int, int] = {}
    for (t, f), _ in where.items():
        first.setdefault(f, t)
    faces, planes, kept = [], [], []
    next_of = following.tolist()
    for f in range(len(polytope.normals)):
        if f not in first:
            continue
        loop, t = [], first[f]
        while True:
            loop.append(int(cluster[t]))
            t = next_of[t][where[(t, f)]]
            if t == first[f]:
                break
            if len(loop) > m:
                raise InternalError(f"the loop of face {f} does not close")
        distinct = [v for n, v in enumerate(loop) if v != loop[n - 1]]
        if len(distinct) < 3:
            continue
        faces.append([np.array(distinct, dtype=np.int64)])
        planes.append([*polytope.normals[f], -polytope.support[f]])
        kept.append(f)
    used = np.unique(np.concatenate([face[0] for face in faces]))
    renumber = np.full(count, -1, dtype=np.int64)
    renumber[used] = np.arange(len(used))
    model = FacetModel(
        vertices[used],
        [[renumber[face[0]]] for face in faces],
        np.array(planes, dtype=np.float64).reshape(-1, 4),
        np.array(kept, dtype=np.int64),
    )
    if not model.is_watertight():
        raise InternalError("the reconstructed polytope is not watertight after merging")
    vanished = np.setdiff1d(np.arange(len(polytope.normals)), kept)
    return model, vanished
