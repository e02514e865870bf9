"""The piecewise-planar prior: vertices pulled onto planes found on the voxelised estimate.

The thesis's solid-angle prior rounds off sharp edges (its conclusion, L3033-L3037).
For machined parts the digest suggests instead to penalise the distance of vertices to
fitted face planes. Here the planes come from facetize's own plane-recognition core:

1. voxelise the current estimate (`facetize.voxelise`), extract its surfels and
   segment them into digital planes (`facetize.segment_planes`);
2. keep the segments holding at least `min_fraction` of the surfels (the part's faces;
   the small segments of rounded edges are dropped), with their fitted planes;
3. assign vertex ``i`` to plane ``k`` when it is within `reach` voxels of the plane and
   of one of the segment's surfels: a vertex on a face gets one plane, one on an edge
   two, one at a corner three;
4. minimise ``||d - A(V)||^2 + weight sum_(i,k) (n_k . V_i + d_k)^2 + lam_s R(V)``
   (``R`` the solid-angle prior, at a small weight to keep the unassigned vertices
   regular), then repeat from 1 on the new estimate (`rounds` times).

Vertices on two or three planes are drawn to the planes' intersection: the edges and
corners come out sharp.
"""

from __future__ import annotations

import numpy as np

from .geometry import Geometry
from .map import Term, admissible, descend, map_energy


def fit_planes(
    vertices: np.ndarray,
    triangles: np.ndarray,
    *,
    resolution: int = 48,
    min_fraction: float = 0.02,
    reach: float = 1.5,
    angle: float = 10.0,
    thickness: tuple[int, int] = (2, 1),
) -> tuple[np.ndarray, np.ndarray]:
    """Return the planar faces of a mesh's voxelisation and the vertices on each.

    Parameters
    ----------
    vertices : (n, 3) float64
        Vertex positions.
    triangles : (m, 3) int64
        Triangles as vertex indices, counter-clockwise seen from outside.
    resolution : int, default 48
        Voxels along the mesh's largest extent.
    min_fraction : float, default 0.02
        Smallest segment kept, as a fraction of the surfels.
    reach : float, default 1.5
        Assignment distance, in voxels.
    angle : float, default 10
        Segments whose planes differ by less than this (degrees) and whose surfels lie
        within `reach` voxels of each other's plane are merged into one face.
    thickness : (int, int), default (2, 1)
        Digital plane thickness of the segmentation (thicker than naive: the estimate
        is noisy).

    Returns
    -------
    planes : (k, 4) float64
        Unit outward normal and offset, ``n . x + d = 0``, largest segment first.
    pairs : (p, 2) int64
        ``(vertex, plane)`` assignments.
    """
    from scipy.spatial import cKDTree

    from ..segment import segment_planes
    from ..surface import surfels
    from ..types import Mesh
    from ..voxel import voxelise

    grid = voxelise(Mesh(vertices, triangles), resolution=resolution)
    surface = surfels(grid)
    segmentation = segment_planes(surface, thickness=thickness)
    centres = surface.centres()
    labels = np.asarray(segmentation.labels, dtype=np.int64)
    limit = reach * grid.pitch
    groups = merge_segments(segmentation, centres, labels, min_fraction, angle, limit)
    planes, pairs = [], []
    for members_of_group in groups:
        points = centres[np.isin(labels, members_of_group)]
        plane = fit_plane(points, segmentation.planes()[members_of_group[0], :3])
        near_plane = np.abs(vertices @ plane[:3] + plane[3]) <= limit
        distance, _ = cKDTree(points).query(vertices, distance_upper_bound=limit)
        members = np.flatnonzero(near_plane & np.isfinite(distance))
        if len(members) < 3:
            continue
        index = len(planes)
        planes.append(plane)
        pairs += [(int(i), index) for i in members]
    return np.array(planes).reshape(-1, 4), np.array(pairs, dtype=np.int64).reshape(-1, 2)


def fit_plane(points: np.ndarray, hint: np.ndarray) -> np.ndarray:
    """Return the total-least-squares plane ``(n, d)`` of (k, 3) points, ``n . hint > 0``."""
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    normal = vt[-1] if vt[-1] @ hint >= 0 else -vt[-1]
    return np.r_[normal, -normal @ centre]


def merge_segments(
    segmentation: object,
    centres: np.ndarray,
    labels: np.ndarray,
    min_fraction: float,
    angle: float,
    limit: float,
) -> list[list[int]]:
    """Group the large segments that lie on one plane (greedy, largest first)."""
    sizes = np.asarray(segmentation.sizes)
    planes = segmentation.planes()
    groups: list[list[int]] = []
    fitted: list[np.ndarray] = []
    cosine = np.cos(np.radians(angle))
    for k in np.flatnonzero(sizes >= min_fraction * sizes.sum()):
        points = centres[labels == k]
        own = fit_plane(points, planes[k, :3])
        for index, plane in enumerate(fitted):
            close = np.median(np.abs(points @ plane[:3] + plane[3])) <= limit
            if own[:3] @ plane[:3] >= cosine and close:
                groups[index].append(int(k))
                merged = centres[np.isin(labels, groups[index])]
                fitted[index] = fit_plane(merged, plane[:3])
                break
        else:
            groups.append([int(k)])
            fitted.append(own)
    return groups


def planar_term(planes: np.ndarray, pairs: np.ndarray, weight: float) -> Term:
    """Return ``V -> (weight sum_(i,k) (n_k . V_i + d_k)^2, gradient)`` for fixed planes."""

    def term(vertices: np.ndarray) -> tuple[float, np.ndarray]:
        energy, gradient, _ = plane_distances(vertices, planes, pairs, weight)
        return energy, gradient

    return term


def plane_distances(
    vertices: np.ndarray, planes: np.ndarray, pairs: np.ndarray, weight: float
) -> tuple[float, np.ndarray, np.ndarray]:
    """Return ``weight sum (m_k . V_i + d_k)^2 / |m_k|^2`` and its gradients.

    Parameters
    ----------
    vertices : (n, 3) float64
        Vertex positions.
    planes : (k, 4) float64
        ``(m, d)``, ``m`` any non-zero normal (the distance is normalised).
    pairs : (p, 2) int64
        ``(vertex, plane)`` assignments.
    weight : float
        Weight of the squared distances.

    Returns
    -------
    energy : float
    vertex_gradient : (n, 3) float64
    plane_gradient : (k, 4) float64
    """
    vertex_gradient = np.zeros_like(vertices)
    plane_gradient = np.zeros_like(planes)
    if len(pairs) == 0:
        return 0.0, vertex_gradient, plane_gradient
    i, k = pairs[:, 0], pairs[:, 1]
    m = planes[:, :3]
    length = np.linalg.norm(m, axis=1)
    unit = m / length[:, None]
    distance = np.einsum("ij,ij->i", vertices[i], unit[k]) + planes[k, 3] / length[k]
    factor = 2.0 * weight * distance
    for axis in range(3):
        vertex_gradient[:, axis] = np.bincount(i, factor * unit[k, axis], minlength=len(vertices))
    # d distance / d m = (V - distance * unit) / |m|, d distance / d d = 1 / |m|.
    dm = (vertices[i] - distance[:, None] * unit[k]) / length[k, None] * factor[:, None]
    for axis in range(3):
        plane_gradient[:, axis] = np.bincount(k, dm[:, axis], minlength=len(planes))
    plane_gradient[:, 3] = np.bincount(k, factor / length[k], minlength=len(planes))
    return weight * float(np.sum(distance**2)), vertex_gradient, plane_gradient


def snap_to_planes(
    vertices: np.ndarray, planes: np.ndarray, pairs: np.ndarray, limit: float
) -> np.ndarray:
    """Move each assigned vertex onto its planes (their intersection for two or three).

    Each vertex goes to the nearest point of its planes' intersection (least squares
    when they have no common point), unless that is farther than `limit`.
    """
    snapped = vertices.copy()
    if len(pairs) == 0:
        return snapped
    order = np.argsort(pairs[:, 0], kind="stable")
    pairs = pairs[order]
    starts = np.flatnonzero(np.r_[True, pairs[1:, 0] != pairs[:-1, 0]])
    for first, last in zip(starts, np.r_[starts[1:], len(pairs)]):
        i = pairs[first, 0]
        a = planes[pairs[first:last, 1], :3]
        b = -planes[pairs[first:last, 1], 3]
        move = np.linalg.pinv(a) @ (b - a @ vertices[i])
        if np.linalg.norm(move) <= limit:
            snapped[i] = vertices[i] + move
    return snapped


def planar_refine(
    vertices: np.ndarray,
    triangles: np.ndarray,
    geometry: Geometry,
    data: np.ndarray,
    *,
    lam: float,
    iterations: int = 40,
    method: str = "lbfgs",
    rounds: int = 3,
    weight: float | None = None,
    smooth_fraction: float = 0.1,
    resolution: int = 48,
    min_fraction: float | tuple[float, ...] = (0.06, 0.04, 0.02),
    reach: float = 1.5,
) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """Refine a mesh estimate under the piecewise-planar prior (see the module).

    Parameters
    ----------
    vertices : (n, 3) float64
        The estimate to start from (the smooth MAP), admissible.
    triangles : (m, 3) int64
        Triangles as vertex indices, counter-clockwise seen from outside.
    geometry : Geometry
        The views.
    data : (views, nu, nv) float
        The measured projections, one image per view.
    lam : float
        The smooth prior's weight; ``smooth_fraction * lam`` is kept.
    iterations : int
        Descent iterations per round.
    method : {"lbfgs", "gradient"}
        See `descend`.
    rounds : int, default 3
        Plane-fitting rounds (voxelise, segment, descend).
    weight : float, optional
        Weight of the plane distances (default ``10 ||d||^2 / pitch``, with ``pitch``
        the detector pixel: a vertex one pixel off its plane costs about as much as
        the data term's total).
    min_fraction : float or tuple of float, default (0.06, 0.04, 0.02)
        Smallest segment kept, per round (the last value for later rounds): large faces
        first, so that the edges between them sharpen before smaller faces are let in
        (a rounded edge's segments would otherwise become chamfers).
    smooth_fraction, resolution, reach
        See the module and `fit_planes`.

    Returns
    -------
    vertices : (n, 3) float64
    planes : (k, 4) float64
        The last round's planes.
    history : list of float
    """
    pitch = float(np.min([view.pitch.min() for view in geometry.views]))
    if weight is None:
        weight = 10.0 * float(np.sum(np.asarray(data) ** 2)) / pitch
    history: list[float] = []
    planes = np.zeros((0, 4))
    n = len(vertices)
    fractions = np.asarray(min_fraction, dtype=np.float64).ravel()
    for index in range(rounds):
        planes, pairs = fit_planes(
            vertices,
            triangles,
            resolution=resolution,
            min_fraction=float(fractions[min(index, len(fractions) - 1)]),
            reach=reach,
        )
        base = map_energy(triangles, geometry, data, lam * smooth_fraction)
        k = len(planes)

        def energy(x: np.ndarray, base=base, pairs=pairs, k=k) -> tuple[float, np.ndarray, bool]:
            v, p = x[: 3 * n].reshape(n, 3), x[3 * n :].reshape(k, 4)
            j, grad, ok = base(v)
            if not ok:
                return j, np.zeros_like(x), False
            e, gv, gp = plane_distances(v, p, pairs, weight)
            return j + e, np.r_[(grad + gv).ravel(), gp.ravel()], True

        x, more = descend(
            np.r_[vertices.ravel(), planes.ravel()],
            triangles,
            geometry,
            energy,
            iterations=iterations,
            method=method,
        )
        vertices = x[: 3 * n].reshape(n, 3)
        planes = x[3 * n :].reshape(k, 4)
        planes = planes / np.linalg.norm(planes[:, :3], axis=1)[:, None]
        history += more
    snapped = snap_to_planes(vertices, planes, pairs, reach * pitch)
    if admissible(snapped, triangles, geometry):
        vertices = snapped
    return vertices, planes, history


def planar_solid(
    vertices: np.ndarray,
    triangles: np.ndarray,
    planes: np.ndarray,
    *,
    resolution: int = 96,
    grid: tuple[np.ndarray, float, tuple[int, int, int]] | None = None,
) -> object:
    """Return the union of the planes' arrangement cells that the mesh mostly fills.

    The planes cut space into convex cells; each voxel centre of a grid over the mesh
    is labelled by its side of every plane, and a cell is kept when more than half of
    its voxel centres are inside the mesh. The result's boundary lies on the planes (up
    to the voxels), so its planar segmentation finds one face per plane and side: the
    faces the piecewise-planar prior found, with sharp edges.

    Parameters
    ----------
    vertices : (n, 3) float64
        Vertex positions.
    triangles : (m, 3) int64
        Triangles as vertex indices, counter-clockwise seen from outside.
    planes : (k, 4) float64
        At most 62 planes.
    resolution : int, default 96
        Voxels along the mesh's largest extent.
    grid : (lower, pitch, shape), optional
        Use this grid instead (corner of voxel 0, voxel size, voxels per axis); its
        border layers are not cleared.

    Returns
    -------
    VoxelGrid
    """
    from ..types import VoxelGrid
    from .mesh import occupancy

    if len(planes) > 62:
        planes = planes[:62]
    if grid is None:
        lower, upper = vertices.min(axis=0), vertices.max(axis=0)
        pitch = float(np.max(upper - lower)) / resolution
        corner = lower - 2 * pitch
        shape = tuple(int(n) for n in np.ceil((upper - lower) / pitch).astype(int) + 4)
    else:
        corner = np.asarray(grid[0], dtype=np.float64)
        pitch = float(grid[1])
        shape = tuple(int(n) for n in grid[2])
    inside = occupancy(vertices, triangles, corner, pitch, shape).reshape(-1)
    axes = [corner[a] + pitch * (np.arange(shape[a]) + 0.5) for a in range(3)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    sides = (points @ planes[:, :3].T + planes[:, 3]) > 0
    keys = sides.astype(np.int64) @ (np.int64(1) << np.arange(len(planes), dtype=np.int64))
    _, cell = np.unique(keys, return_inverse=True)
    fraction = np.bincount(cell, inside) / np.bincount(cell)
    solid = (fraction[cell] > 0.5).reshape(shape)
    if grid is None:  # cells reaching beyond the mesh's box are cut by it
        for axis in range(3):
            index = [slice(None)] * 3
            index[axis] = np.r_[0, 1, shape[axis] - 2, shape[axis] - 1]
            solid[tuple(index)] = False
    return VoxelGrid(corner, pitch, solid)
