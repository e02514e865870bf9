"""The piecewise-planar prior: faces found on the estimate, then fitted to the data.

The thesis's solid-angle prior rounds off sharp edges (its conclusion, L3033-L3037).
For machined parts the digest suggests a prior that keeps vertices on fitted face
planes. Here the planes come from facetize's own plane-recognition core and are then
estimated from the projections themselves:

1. voxelise the current estimate (`facetize.voxelise`), extract its surfels and segment
   them into digital planes (`facetize.segment_planes`); keep the segments holding at
   least a fraction of the surfels, with their fitted planes; assign vertex ``i`` to plane
   ``k`` when it is near the plane and the segment (`fit_planes`);
2. put the assigned vertices *on* their planes (`constrained_vertices`: a free point
   projected onto the flat of one, two or three planes) and minimise the data term (plus
   a little of the solid-angle prior) over the free points and the planes together
   (`constrained_round`); repeat from 1 with smaller faces let in;
3. the planes cut space into convex cells; the union of the cells the mesh mostly fills
   is a polyhedron whose corners are intersections of three planes, an exact function of
   the planes: fit the planes to the data with it (`fit_cells`);
4. if that solid explains the data better than the mesh, make planes exactly parallel
   or orthogonal to larger ones where the data allow it (`relations`), and snap every
   vertex onto the nearest boundary facet's plane (`facet_pairs`).

Vertices on two or three planes lie on the planes' intersection: the edges and corners
come out sharp.
"""

from __future__ import annotations

import numpy as np

from .geometry import Geometry
from .gradient import data_term
from .map import descend, map_energy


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


def vertex_flats(
    vertices: np.ndarray,
    planes: np.ndarray,
    pairs: np.ndarray,
    triangles: np.ndarray | None = None,
    *,
    parallel: float = 20.0,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Group the assigned vertices by the planes they are constrained to.

    Each vertex keeps at most three of its planes, nearest first, skipping any within
    `parallel` degrees of one already kept (two nearly parallel planes meet far away:
    such a pair is a misassignment, not an edge). Only one vertex goes to each corner
    (three planes), and, given `triangles`, no triangle gets its three vertices on one
    line (two common planes): both would make degenerate triangles.

    Parameters
    ----------
    vertices : (n, 3) float64
        Vertex positions (for the distances to the planes).
    planes : (k, 4) float64
        Unit normals and offsets.
    pairs : (p, 2) int64
        ``(vertex, plane)`` assignments.
    triangles : (m, 3) int64, optional
        The mesh, for the collinearity rule.
    parallel : float, default 20
        Degrees.

    Returns
    -------
    list of (vertices (g,), planes (g, s)) for s = 1, 2, 3
        The vertices constrained to ``s`` planes and their plane indices.
    """
    groups: dict[int, tuple[list[int], list[list[int]]]] = {1: ([], []), 2: ([], []), 3: ([], [])}
    if len(pairs) == 0:
        return [(np.zeros(0, np.int64), np.zeros((0, s), np.int64)) for s in (1, 2, 3)]
    cosine = np.cos(np.radians(parallel))
    order = np.lexsort(
        (
            np.abs(
                np.einsum("ij,ij->i", vertices[pairs[:, 0]], planes[pairs[:, 1], :3])
                + planes[pairs[:, 1], 3]
            ),
            pairs[:, 0],
        )
    )
    pairs = pairs[order]
    starts = np.flatnonzero(np.r_[True, pairs[1:, 0] != pairs[:-1, 0]])
    for first, last in zip(starts, np.r_[starts[1:], len(pairs)]):
        kept: list[int] = []
        for k in pairs[first:last, 1]:
            if all(abs(planes[k, :3] @ planes[j, :3]) < cosine for j in kept):
                kept.append(int(k))
            if len(kept) == 3:
                break
        if len(kept) == 3 and abs(np.linalg.det(planes[kept, :3])) < 0.2:
            kept = kept[:2]  # three planes through one line: keep the edge
        groups[len(kept)][0].append(int(pairs[first, 0]))
        groups[len(kept)][1].append(kept)
    # One vertex per corner: others on the same three planes would collapse onto it
    # (degenerate triangles); they keep the corner's two nearest planes instead.
    corners: dict[tuple[int, ...], tuple[int, float]] = {}
    index, which = groups[3]
    for position, kept in enumerate(which):
        key = tuple(sorted(kept))
        vertex = index[position]
        a, b = planes[kept, :3], -planes[kept, 3]
        gap = float(np.linalg.norm(vertices[vertex] - np.linalg.solve(a, b)))
        if key not in corners or gap < corners[key][1]:
            corners[key] = (position, gap)
    chosen = {position for position, _ in corners.values()}
    for position in sorted(set(range(len(index))) - chosen, reverse=True):
        groups[2][0].append(index.pop(position))
        groups[2][1].append(which.pop(position)[:2])
    if triangles is not None:
        _split_collinear(vertices, triangles, planes, groups)
    return [
        (
            np.array(groups[s][0], dtype=np.int64),
            np.array(groups[s][1], dtype=np.int64).reshape(-1, s),
        )
        for s in (1, 2, 3)
    ]


def _split_collinear(
    vertices: np.ndarray,
    triangles: np.ndarray,
    planes: np.ndarray,
    groups: dict[int, tuple[list[int], list[list[int]]]],
) -> None:
    """Drop planes until no triangle has its three vertices on two common planes."""
    assigned: dict[int, list[int]] = {}
    for size in (1, 2, 3):
        for vertex, kept in zip(*groups[size]):
            assigned[vertex] = list(kept)
    changed = True
    while changed:
        changed = False
        for triangle in triangles:
            sets = [set(assigned.get(int(i), ())) for i in triangle]
            common = sets[0] & sets[1] & sets[2]
            if len(common) < 2:
                continue
            # The vertex farthest from the common line loses its farthest common plane.
            rows = sorted(common)
            gaps = [
                max(abs(vertices[i] @ planes[k, :3] + planes[k, 3]) for k in rows)
                for i in triangle
            ]
            vertex = int(triangle[int(np.argmax(gaps))])
            worst = max(rows, key=lambda k: abs(vertices[vertex] @ planes[k, :3] + planes[k, 3]))
            assigned[vertex].remove(worst)
            changed = True
    for size in (1, 2, 3):
        groups[size] = ([], [])
    for vertex, kept in sorted(assigned.items()):
        if kept:
            groups[len(kept)][0].append(vertex)
            groups[len(kept)][1].append(kept)


def constrained_vertices(
    free: np.ndarray,
    planes: np.ndarray,
    flats: list[tuple[np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, list[tuple[np.ndarray, ...]]]:
    """Return the vertices ``V_i``: `free` points projected onto their planes' flats.

    ``V_i = X_i - A^T (A A^T)^-1 (A X_i + d)``, with ``A`` the unit normals and ``d``
    the offsets of vertex ``i``'s planes (one plane: the foot on it; two: on their
    line; three: their common point). Unconstrained vertices are ``X_i``.

    Parameters
    ----------
    free : (n, 3) float64
        The free points ``X``.
    planes : (k, 4) float64
        ``(m, d)`` with any non-zero ``m`` (normalised here).
    flats : list
        `vertex_flats`'s groups.

    Returns
    -------
    vertices : (n, 3) float64
    cache : list
        What `constrained_gradient` needs.
    """
    length = np.linalg.norm(planes[:, :3], axis=1)
    unit = planes[:, :3] / length[:, None]
    delta = planes[:, 3] / length
    vertices = free.copy()
    cache = []
    for index, which in flats:
        if len(index) == 0:
            continue
        a = unit[which]  # (g, s, 3)
        x = free[index]
        inverse = np.linalg.inv(np.einsum("gsk,gtk->gst", a, a))
        lam = np.einsum("gst,gt->gs", inverse, np.einsum("gsk,gk->gs", a, x) + delta[which])
        vertices[index] = x - np.einsum("gsk,gs->gk", a, lam)
        cache.append((index, which, a, x, inverse, lam))
    return vertices, [(unit, delta, length), *cache]


def constrained_gradient(
    gradient: np.ndarray, planes: np.ndarray, cache: list[tuple[np.ndarray, ...]]
) -> tuple[np.ndarray, np.ndarray]:
    """Chain ``dJ/dV`` through `constrained_vertices` to ``dJ/dX`` and ``dJ/dplanes``.

    Parameters
    ----------
    gradient : (n, 3) float64
        ``dJ/dV`` at `constrained_vertices`'s result.
    planes : (k, 4) float64
        The planes given to `constrained_vertices`.
    cache : list
        Its second value.

    Returns
    -------
    grad_free : (n, 3) float64
    grad_planes : (k, 4) float64
    """
    unit, delta, length = cache[0]
    grad_free = gradient.copy()
    grad_unit = np.zeros_like(unit)
    grad_delta = np.zeros(len(unit))
    for index, which, a, x, inverse, lam in cache[1:]:
        g = gradient[index]
        mu = np.einsum("gst,gt->gs", inverse, np.einsum("gsk,gk->gs", a, g))
        grad_free[index] = g - np.einsum("gsk,gs->gk", a, mu)
        a_lam = np.einsum("gsk,gs->gk", a, lam)
        a_mu = np.einsum("gsk,gs->gk", a, mu)
        # d J / d A_k = -lam_k g + mu_k A^T lam + lam_k A^T mu - mu_k X.
        da = lam[:, :, None] * (a_mu - g)[:, None, :] + mu[:, :, None] * (a_lam - x)[:, None, :]
        flat = which.reshape(-1)
        for axis in range(3):
            grad_unit[:, axis] += np.bincount(
                flat, da[:, :, axis].reshape(-1), minlength=len(unit)
            )
        grad_delta += np.bincount(flat, -mu.reshape(-1), minlength=len(unit))
    # n = m / |m|, delta = d / |m|.
    radial = np.einsum("ij,ij->i", grad_unit, unit)
    grad_m = grad_unit - radial[:, None] * unit - (grad_delta * delta)[:, None] * unit
    grad_m /= length[:, None]
    return grad_free, np.c_[grad_m, grad_delta / length]


def arrangement_cells(
    vertices: np.ndarray,
    triangles: np.ndarray,
    planes: np.ndarray,
    *,
    resolution: int = 64,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return the cells of the planes' arrangement that the mesh mostly fills.

    Parameters
    ----------
    vertices : (n, 3) float64
        Vertex positions.
    triangles : (m, 3) int64
        A closed mesh (its parity occupancy decides each cell).
    planes : (k, 4) float64
        At most 62 planes.
    resolution : int, default 64
        Voxels along the mesh's largest extent.

    Returns
    -------
    signs : (c, k) float64
        Per kept cell, the side (+1 / -1) of each plane: the cell is
        ``{x : signs_k (n_k . x + d_k) >= 0}`` within the box.
    interior : (c, 3) float64
        A point inside each cell (the mean of its voxel centres).
    box : (6, 4) float64
        The grid's box as outward planes (cells are clipped by it).
    fraction : (c,) float64
        The share of each cell's voxel centres inside the mesh (all > 1/2).
    """
    from .mesh import occupancy

    lower, upper = vertices.min(axis=0), vertices.max(axis=0)
    pitch = float(np.max(upper - lower)) / resolution
    corner = lower - 2 * pitch
    shape = tuple(int(n) for n in np.ceil((upper - lower) / pitch).astype(int) + 4)
    inside = occupancy(vertices, triangles, corner, pitch, shape).reshape(-1)
    axes = [corner[a] + pitch * (np.arange(shape[a]) + 0.5) for a in range(3)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    sides = (points @ planes[:, :3].T + planes[:, 3]) > 0
    bits = np.int64(1) << np.arange(len(planes), dtype=np.int64)
    keys, first, cell = np.unique(sides @ bits, return_index=True, return_inverse=True)
    fraction = np.bincount(cell, inside) / np.bincount(cell)
    kept = np.flatnonzero(fraction > 0.5)
    total = np.bincount(cell, minlength=len(keys))[kept]
    interior = np.stack(
        [np.bincount(cell, points[:, a], minlength=len(keys))[kept] / total for a in range(3)],
        axis=1,
    )
    far = corner + pitch * np.asarray(shape)
    eye = np.eye(3)
    box = np.r_[np.c_[-eye, corner], np.c_[eye, -far]]
    return np.where(sides[first[kept]], 1.0, -1.0), interior, box, fraction[kept]


def cell_meshes(
    planes: np.ndarray,
    signs: np.ndarray,
    interior: np.ndarray,
    box: np.ndarray,
    merge: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return the kept cells as closed convex meshes with the planes of each vertex.

    Corners of a cell closer than `merge` are merged (the planes of both): a plane that
    passes that close to a corner would otherwise give the cell a sliver facet whose
    orientation flips under the slightest move.

    Parameters
    ----------
    planes : (k, 4) float64
        Unit normals and offsets.
    signs, interior, box
        The kept cells (`arrangement_cells`).
    merge : float, default 0
        Distance, in units.

    Returns
    -------
    vertices : (n, 3) float64
        Each cell's corners (cells do not share vertices).
    triangles : (m, 3) int64
        Outward oriented fans of each cell's facets.
    flats : (n, 3) int64
        The three planes through each vertex (indices into ``planes`` then ``box``,
        ``len(planes) + j`` for box plane ``j``).
    facet : (m,) int64
        The plane of each triangle.
    owner : (m,) int64
        The cell (row of `signs`) of each triangle.
    """
    from scipy.spatial import HalfspaceIntersection

    every = np.r_[planes, box]
    out_v, out_t, out_f, out_p, out_c = [], [], [], [], []
    offset = 0
    for number, (side, point) in enumerate(zip(signs, interior)):
        orient = np.r_[side, -np.ones(len(box))]
        # Inside: orient (n . x + d) >= 0, i.e. A x + b <= 0 with A = -orient n.
        halfspaces = np.c_[-orient[:, None] * every[:, :3], -orient * every[:, 3]]
        try:
            corners = HalfspaceIntersection(halfspaces, point).intersections
        except Exception:  # a degenerate (flat) cell
            continue
        scale = float(np.max(np.abs(corners))) + 1.0
        corners = np.unique(np.round(corners / scale, 10), axis=0) * scale
        residual = np.abs(corners @ halfspaces[:, :3].T + halfspaces[:, 3])
        active = residual <= 1e-8 * scale
        corners, active = _merge_corners(corners, active, merge)
        # A plane that only grazes the cell (a sliver facet) gets no facet and no corner.
        facets = active.sum(axis=0) >= 3
        local: list[tuple[int, int, int]] = []
        faces: list[int] = []
        for k in np.flatnonzero(facets):
            ring = np.flatnonzero(active[:, k])
            normal = halfspaces[k, :3] / np.linalg.norm(halfspaces[k, :3])  # outward
            centre = corners[ring].mean(axis=0)
            e1 = corners[ring[0]] - centre
            e1 -= normal * (e1 @ normal)
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(normal, e1)
            d = corners[ring] - centre
            ring = ring[np.argsort(np.arctan2(d @ e2, d @ e1))]  # counter-clockwise
            for a, b in zip(ring[1:-1], ring[2:]):
                local.append((int(ring[0]), int(a), int(b)))
                faces.append(int(k))
        flats = []
        for row in active:
            chosen: list[int] = []
            # The corner's own facets' planes first (a grazing plane would make a
            # corner move with a plane that bounds nothing there).
            for k in sorted(np.flatnonzero(row), key=lambda k: not facets[k]):
                trial = every[[*chosen, k], :3]
                if np.linalg.matrix_rank(trial, tol=1e-6) == len(chosen) + 1:
                    chosen.append(int(k))
                if len(chosen) == 3:
                    break
            flats.append(chosen)
        if any(len(f) < 3 for f in flats) or not local:
            continue
        out_v.append(corners)
        out_t.append(np.array(local) + offset)
        out_c.append(np.full(len(local), number))
        out_f.append(np.array(flats))
        out_p.append(np.array(faces))
        offset += len(corners)
    if not out_v:
        none = np.zeros(0, np.int64)
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros((0, 3), np.int64), none, none
    return (
        np.vstack(out_v),
        np.vstack(out_t),
        np.vstack(out_f),
        np.concatenate(out_p),
        np.concatenate(out_c),
    )


def _merge_corners(
    corners: np.ndarray, active: np.ndarray, merge: float
) -> tuple[np.ndarray, np.ndarray]:
    """Merge corners closer than `merge` (greedy), joining their active planes."""
    if merge <= 0 or len(corners) < 2:
        return corners, active
    label = np.arange(len(corners))
    for i in range(len(corners)):
        if label[i] != i:
            continue
        close = np.linalg.norm(corners - corners[i], axis=1) < merge
        label[close & (label == np.arange(len(corners)))] = i
    keys, label = np.unique(label, return_inverse=True)
    merged = np.stack([corners[label == j].mean(axis=0) for j in range(len(keys))])
    joined = np.stack([active[label == j].any(axis=0) for j in range(len(keys))])
    return merged, joined


def fit_cells(
    planes: np.ndarray,
    cells: tuple[np.ndarray, np.ndarray, np.ndarray],
    geometry: Geometry,
    data: np.ndarray,
    *,
    iterations: int = 30,
    normals: dict[int, np.ndarray] | None = None,
) -> tuple[np.ndarray, float, float]:
    """Fit the planes to the data, the solid being the union of the kept cells.

    Each kept cell of the planes' arrangement is a convex polytope whose corners are
    intersections of three planes, so the union (the planar solid) is an exact
    function of the planes: its projection is the sum of the cells' (they do not
    overlap), and its gradient with respect to the planes follows from the corners'
    (`constrained_gradient`). About 30 unknowns against all the pixels: the planes come
    out at a fraction of a pixel, however few mesh vertices their faces hold. The
    cells' combinatorics are those of the start; a step that flips a facet is refused.

    Parameters
    ----------
    planes : (k, 4) float64
        Unit normals and offsets.
    cells : (signs, interior, box)
        The kept cells (`arrangement_cells`).
    geometry : Geometry
        The views.
    data : (views, nu, nv) float
        The measured projections.
    iterations : int, default 30
        L-BFGS iterations.
    normals : dict of int to (3,) float64, optional
        Planes whose normal is held at the given unit vector (only their offset is
        fitted; see `relations`). They start through the same point at their facets'
        centre as the given plane.

    Returns
    -------
    planes : (k, 4) float64
        The fitted planes (unit normals).
    before, after : float
        The data term at the start and at the end.
    """
    from .gradient import evaluate

    signs, interior, box = cells
    pitch = geometry.min_pitch
    vertices, triangles, flats, facet, owner = cell_meshes(
        planes, signs, interior, box, merge=0.25 * pitch
    )
    if len(triangles) == 0:
        return planes, np.inf, np.inf
    k = len(planes)
    groups = [
        (np.zeros(0, np.int64), np.zeros((0, 1), np.int64)),
        (np.zeros(0, np.int64), np.zeros((0, 2), np.int64)),
        (np.arange(len(vertices)), flats),
    ]
    every = np.r_[planes, box]

    # Each triangle's outward facet normal is -side * n of its plane (box: +n).
    side = np.c_[signs, -np.ones((len(signs), len(box)))][owner, facet]

    def energy(x: np.ndarray) -> tuple[float, np.ndarray, bool]:
        current = np.r_[x.reshape(k, 4), box]
        try:
            v, cache = constrained_vertices(np.zeros((len(vertices), 3)), current, groups)
        except np.linalg.LinAlgError:  # three planes of a corner became dependent
            return np.inf, np.zeros_like(x), False
        a, b, c = (v[triangles[:, j]] for j in range(3))
        normal = np.cross(b - a, c - a)
        outward = -side[:, None] * current[facet, :3]
        if np.any(np.einsum("ij,ij->i", normal, outward) < -1e-12):  # a facet flipped
            return np.inf, np.zeros_like(x), False
        j, grad, _, _ = evaluate(v, triangles, geometry, data, check=False)
        _, grad_planes = constrained_gradient(grad, current, cache)
        return j, grad_planes[:k].ravel(), True

    v0, _ = constrained_vertices(np.zeros((len(vertices), 3)), every, groups)
    if not energy(planes.ravel())[2]:  # merged corners can fold a facet: no fit
        return planes, np.inf, np.inf
    # Variables: per plane, its normal times the facets' radius and its offset at the
    # facets' centre, so that a unit step moves every plane by about the same amount
    # (rotating about the world origin would couple the normal and the offset).
    centre = np.zeros((k, 3))
    radius = np.ones(k)
    for index in range(k):
        corners = v0[np.unique(triangles[facet == index])] if np.any(facet == index) else v0
        centre[index] = corners.mean(axis=0)
        radius[index] = max(
            float(np.sqrt(np.mean(np.sum((corners - centre[index]) ** 2, 1)))), 1e-3
        )

    def to_planes(y: np.ndarray) -> np.ndarray:
        y = y.reshape(k, 4)
        m = y[:, :3] / radius[:, None]
        return np.c_[m, y[:, 3] - np.einsum("ij,ij->i", m, centre)]

    start = np.c_[
        planes[:, :3] * radius[:, None],
        planes[:, 3] + np.einsum("ij,ij->i", planes[:, :3], centre),
    ]
    held = np.zeros((k, 4), dtype=bool)
    for index, normal in (normals or {}).items():
        start[index, :3] = np.asarray(normal) * radius[index]
        held[index, :3] = True
    held = held.ravel()
    fixed = start.ravel()[held]

    def energy_y(y: np.ndarray) -> tuple[float, np.ndarray, bool]:
        y = y.copy()
        y[held] = fixed  # held normals do not move, whatever the line search tries
        j, grad, ok = energy(to_planes(y).ravel())
        grad = grad.reshape(k, 4)
        gm = (grad[:, :3] - grad[:, 3:] * centre) / radius[:, None]
        grad = np.c_[gm, grad[:, 3]].ravel()
        grad[held] = 0.0
        return j, grad, ok

    j0 = energy(to_planes(start.ravel()).ravel())[0] if normals else energy(planes.ravel())[0]
    if not np.isfinite(j0):  # the held normals flip a facet at the start: no fit
        return planes, np.inf, np.inf
    y, history = descend(start.ravel(), triangles, geometry, energy_y, iterations=iterations)
    y[held] = fixed
    fitted = to_planes(y)
    fitted = fitted / np.linalg.norm(fitted[:, :3], axis=1)[:, None]
    return fitted, j0, history[-1]


def constrained_round(
    vertices: np.ndarray,
    triangles: np.ndarray,
    geometry: Geometry,
    data: np.ndarray,
    planes: np.ndarray,
    pairs: np.ndarray,
    *,
    lam: float,
    iterations: int = 40,
    method: str = "lbfgs",
    fixed: bool = False,
) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """Minimise ``||d - A(V)||^2 + lam R(V)`` with the assigned vertices on their planes.

    The variables are a free point ``X_i`` per vertex and the planes (unless `fixed`);
    ``V_i`` is ``X_i`` projected onto its planes' flat (`constrained_vertices`), so the
    data term moves whole faces, edges and corners directly (no stiff penalty between
    the vertices and the planes).

    Parameters
    ----------
    vertices : (n, 3) float64
        The estimate, admissible.
    triangles : (m, 3) int64
        Triangles as vertex indices, counter-clockwise seen from outside.
    geometry : Geometry
        The views.
    data : (views, nu, nv) float
        The measured projections.
    planes : (k, 4) float64
        Unit normals and offsets.
    pairs : (p, 2) int64
        ``(vertex, plane)`` assignments (see `vertex_flats` for the rules applied).
    lam : float
        Weight of the solid-angle prior.
    iterations : int, default 40
        Descent iterations (0: only snap the vertices onto their planes).
    method : {"lbfgs", "gradient"}
        See `descend`.
    fixed : bool, default False
        Keep the planes fixed.

    Returns
    -------
    vertices : (n, 3) float64
        On their planes.
    planes : (k, 4) float64
        Unit normals and offsets.
    history : list of float
        Empty when the start (the vertices snapped to their planes) is not admissible;
        the vertices are then returned unchanged.
    """
    n, k = len(vertices), len(planes)
    pairs = _fill_dents(triangles, pairs, n)
    base = map_energy(triangles, geometry, data, lam)
    start = vertices.copy()
    for attempt in range(6):
        flats = vertex_flats(start, planes, pairs, triangles)
        snapped, _ = constrained_vertices(start, planes, flats)
        if base(snapped)[2]:
            break
        culprits = _fold_vertices(snapped, triangles, geometry)
        if len(culprits) == 0:
            return vertices, planes, []
        if attempt < 3:  # snapping folds the mesh there: start those from their ring's centre
            start[culprits] = _ring_centres(start, triangles)[culprits]
        else:  # or leave them free
            pairs = pairs[~np.isin(pairs[:, 0], culprits)]
    else:
        return vertices, planes, []
    vertices = start

    def energy(x: np.ndarray) -> tuple[float, np.ndarray, bool]:
        free = x[: 3 * n].reshape(n, 3)
        current = planes if fixed else x[3 * n :].reshape(k, 4)
        v, cache = constrained_vertices(free, current, flats)
        j, grad, ok = base(v)
        if not ok:
            return j, np.zeros_like(x), False
        grad_free, grad_planes = constrained_gradient(grad, current, cache)
        if fixed:
            return j, grad_free.ravel(), True
        return j, np.r_[grad_free.ravel(), grad_planes.ravel()], True

    if iterations <= 0:
        return snapped, planes, [base(snapped)[0]]
    start = vertices.ravel() if fixed else np.r_[vertices.ravel(), planes.ravel()]
    x, history = descend(start, triangles, geometry, energy, iterations=iterations, method=method)
    if not fixed:
        planes = x[3 * n :].reshape(k, 4)
        planes = planes / np.linalg.norm(planes[:, :3], axis=1)[:, None]
    result, _ = constrained_vertices(x[: 3 * n].reshape(n, 3), planes, flats)
    return result, planes, history


def _fill_dents(triangles: np.ndarray, pairs: np.ndarray, count: int) -> np.ndarray:
    """Add plane ``k`` to each unassigned vertex whose neighbours all lie on plane ``k``.

    Left free, such a vertex would stay behind as a dent or a spike when its
    neighbours move onto the plane (the data see one vertex's cone only faintly).
    """
    if len(pairs) == 0:
        return pairs
    edges = np.r_[triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]
    assigned = np.zeros(count, dtype=bool)
    assigned[pairs[:, 0]] = True
    extra = []
    for vertex in np.flatnonzero(~assigned):
        around = np.unique(edges[edges[:, 0] == vertex, 1])
        planes_of = [set(pairs[pairs[:, 0] == b, 1].tolist()) for b in around]
        common = set.intersection(*planes_of) if planes_of else set()
        extra += [(int(vertex), k) for k in sorted(common)]
    if not extra:
        return pairs
    return np.r_[pairs, np.array(extra, dtype=np.int64)]


def _ring_centres(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Return the mean of each vertex's neighbours (over the triangles' edges)."""
    edges = np.r_[triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]
    count = np.bincount(edges[:, 0], minlength=len(vertices)).astype(np.float64)
    sums = np.stack(
        [np.bincount(edges[:, 0], vertices[edges[:, 1], a], len(vertices)) for a in range(3)],
        axis=1,
    )
    return sums / np.maximum(count, 1.0)[:, None]


def _fold_vertices(vertices: np.ndarray, triangles: np.ndarray, geometry: Geometry) -> np.ndarray:
    """Return the vertices of the triangles that an inadmissible ray meets (or degenerate)."""
    from .gradient import bad_rays
    from .projector import views_hits

    shift = vertices.mean(axis=0)  # as `evaluate` does, so that the verdicts agree
    local = vertices - shift
    a, b, c = (local[triangles[:, j]] for j in range(3))
    flat = np.all(np.cross(b - a, c - a) == 0, axis=1)
    hits = views_hits(local, triangles, geometry.views, shift)
    on_bad = np.isin(hits.pixel, bad_rays(hits))
    chosen = np.r_[hits.triangle[on_bad], np.flatnonzero(flat)]
    return np.unique(triangles[chosen])


def facet_pairs(
    vertices: np.ndarray,
    planes: np.ndarray,
    cells: tuple[np.ndarray, np.ndarray, np.ndarray],
    limit: float,
) -> np.ndarray:
    """Assign vertices to planes by the boundary facets of the arrangement's cells.

    Vertex ``i`` goes to the plane of the nearest of the cells' facets that lie on the
    solid's boundary (facets shared by two kept cells are inside the solid and are
    skipped), and to any other plane with such a facet within `limit`.

    Parameters
    ----------
    vertices : (n, 3) float64
        Vertex positions.
    planes : (k, 4) float64
        Unit normals and offsets.
    cells : (signs, interior, box)
        `arrangement_cells`'s first three values.
    limit : float
        Distance, in units.

    Returns
    -------
    (p, 2) int64
        ``(vertex, plane)`` assignments.
    """
    from .mesh import surface_distance

    signs = cells[0]
    cell_v, cell_t, _, facet, owner = cell_meshes(planes, *cells)
    if len(cell_t) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    kept = {tuple(row) for row in signs.astype(np.int64).tolist()}
    boundary = np.ones(len(cell_t), dtype=bool)
    for index in range(len(cell_t)):
        plane = facet[index]
        if plane >= len(planes):
            continue
        flipped = signs[owner[index]].astype(np.int64).copy()
        flipped[plane] = -flipped[plane]
        boundary[index] = tuple(flipped.tolist()) not in kept
    distance = np.full((len(vertices), len(planes)), np.inf)
    for plane in range(len(planes)):
        chosen = cell_t[boundary & (facet == plane)]
        if len(chosen):
            distance[:, plane] = surface_distance(vertices, cell_v, chosen)
    # Every vertex goes to the solid's boundary: to its nearest facet's plane, and to
    # any other within `limit` (edges and corners).
    close = distance <= limit
    nearest = np.argmin(distance, axis=1)
    close[np.arange(len(vertices)), nearest] |= np.isfinite(distance.min(axis=1))
    i, k = np.nonzero(close)
    return np.c_[i, k].astype(np.int64)


def planar_refine(
    vertices: np.ndarray,
    triangles: np.ndarray,
    geometry: Geometry,
    data: np.ndarray,
    *,
    lam: float,
    iterations: int = 40,
    method: str = "lbfgs",
    rounds: int = 2,
    smooth_fraction: float = 0.1,
    resolution: int = 48,
    min_fraction: float | tuple = ((0.06, 0.02), (0.04, 0.02)),
    reach: float = 1.5,
    cell_iterations: int = 40,
    final_iterations: int = 0,
    accept: float = 0.01,
    relations: bool = True,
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
    rounds : int, default 2
        Plane-finding rounds (voxelise, segment, constrained descent).
    min_fraction : float, tuple of float, or tuple of tuples
        Smallest segment kept, per round (the last value for later rounds): large faces
        first, so that the edges between them sharpen before smaller faces are let in
        (a rounded edge's segments would otherwise become chamfers). Several schedules
        (default ``((0.06, 0.02), (0.04, 0.02))``) are tried in turn from the start,
        until one's result fits the data to within `accept` of the noise floor
        (`noise_floor`); otherwise the best fit (the data term plus ``3 sigma^2`` per
        plane) is kept. Which small face a noisy smooth estimate shows, or rounds into
        a chamfer, depends on the noise draw, and the data tell the two apart (a
        chamfer instead of a face: 2.5 % above the floor; the right faces: 0.1 %).
    accept : float, default 0.01
        See `min_fraction`.
    cell_iterations : int, default 40
        Iterations of the planes' fit to the data with the arrangement's cells as the
        solid (`fit_cells`; 0 skips it).
    final_iterations : int, default 0
        Iterations of the last constrained descent, with the fitted planes fixed and
        every vertex on the solid's boundary (`facet_pairs`); 0 only snaps the vertices
        onto their planes (further iterations change the L1 error by under 0.1 %).
    relations : bool, default True
        After the cell fit, make planes exactly parallel or orthogonal to larger ones
        where the data allow it (`relations`).
    smooth_fraction, resolution, reach
        See the module and `fit_planes`.

    Returns
    -------
    vertices : (n, 3) float64
    planes : (k, 4) float64
        The last round's planes.
    history : list of float
    """
    schedules = np.asarray(min_fraction, dtype=np.float64)
    schedules = schedules.reshape(1, -1) if schedules.ndim < 2 else schedules
    options = dict(
        lam=lam * smooth_fraction,
        iterations=iterations,
        method=method,
        rounds=rounds,
        resolution=resolution,
        reach=reach,
        cell_iterations=cell_iterations,
        final_iterations=final_iterations,
        relations=relations,
    )
    floor = noise_floor(data)
    best = None
    for fractions in schedules:
        result = _planar_schedule(vertices, triangles, geometry, data, fractions, **options)
        if best is None or result[3] < best[3]:
            best = result
        if best[3] <= (1.0 + accept) * floor:  # fits down to the noise: look no further
            break
    return best[0], best[1], best[2]


def noise_floor(data: np.ndarray) -> float:
    """Return the data term expected of the true solid: ``sigma^2`` times the pixels.

    ``sigma^2`` is the mean square of the pixels outside every image's shadow
    (`init.shadow`), which hold noise alone (the thesis's white Gaussian noise);
    on the benchmark's 10 dB draws this matches ``||d - A(truth)||^2`` to 0.3 %.
    """
    from .init import shadow

    data = np.asarray(data, dtype=np.float64)
    outside = np.stack([~shadow(image) for image in data])
    if not np.any(outside):
        return 0.0
    return float(np.mean(data[outside] ** 2)) * data.size


def _planar_schedule(
    vertices: np.ndarray,
    triangles: np.ndarray,
    geometry: Geometry,
    data: np.ndarray,
    fractions: np.ndarray,
    *,
    lam: float,
    iterations: int,
    method: str,
    rounds: int,
    resolution: int,
    reach: float,
    cell_iterations: int,
    final_iterations: int,
    relations: bool,
) -> tuple[np.ndarray, np.ndarray, list[float], float]:
    """Run `planar_refine`'s rounds for one schedule; also return its score.

    The score is the data term of the result (the planar solid's when it replaced the
    mesh) plus ``3 sigma^2`` per plane (``sigma^2`` the residual's variance per pixel:
    each plane has three degrees of freedom), so that schedules whose segmentations found
    different faces are compared on the data.
    """
    history: list[float] = []
    planes = np.zeros((0, 4))
    pairs = np.zeros((0, 2), dtype=np.int64)
    limit = reach * _voxel(vertices, resolution)
    for index in range(rounds):
        planes, pairs = fit_planes(
            vertices,
            triangles,
            resolution=resolution,
            min_fraction=float(fractions[min(index, len(fractions) - 1)]),
            reach=reach,
        )
        if len(planes) == 0:
            break
        vertices, planes, more = constrained_round(
            vertices,
            triangles,
            geometry,
            data,
            planes,
            pairs,
            lam=lam,
            iterations=iterations,
            method=method,
        )
        history += more
    mesh_fit = data_term(vertices, triangles, geometry, data)[0]
    score = mesh_fit * (1.0 + 3.0 * len(planes) / np.size(data))
    if cell_iterations and 4 <= len(planes) <= 62:  # 62: the cells' keys are int64 bits
        cells = arrangement_cells(vertices, triangles, planes)[:3]
        fitted, before, after = fit_cells(
            planes, cells, geometry, data, iterations=cell_iterations
        )
        # The planar solid replaces the mesh only where it explains the data better (on a
        # smooth object the mesh does: the planes are only a polyhedral approximation).
        if after < before and after < mesh_fit:
            removed = 0
            if relations:
                fitted, after, removed = _relate(
                    fitted, after, cells, geometry, data, cell_iterations
                )
            score = after * (1.0 + (3.0 * len(planes) - removed) / np.size(data))
            planes = fitted
            pairs = facet_pairs(vertices, planes, cells, limit)
            vertices, planes, more = constrained_round(
                vertices,
                triangles,
                geometry,
                data,
                planes,
                pairs,
                lam=lam,
                iterations=final_iterations,
                method=method,
                fixed=True,
            )
            history += more
    return vertices, planes, history, score


#: Related fits tried before the free one is kept (each frees one more small plane).
RELATION_TRIES = 3


def _relate(
    planes: np.ndarray,
    fit: float,
    cells: tuple[np.ndarray, np.ndarray, np.ndarray],
    geometry: Geometry,
    data: np.ndarray,
    iterations: int,
) -> tuple[np.ndarray, float, int]:
    """Make the fitted planes exactly parallel or orthogonal where the data allow it.

    Returns the planes, their data term and the degrees of freedom the relations removed
    (0 when the free fit is kept; see `relations`).
    """
    from .relations import prefer_related, related_normals

    signs, interior, box = cells
    pitch = geometry.min_pitch
    flats = cell_meshes(planes, signs, interior, box, merge=0.25 * pitch)[2]
    k = len(planes)
    meeting = {
        (int(a), int(b))
        for corner in np.sort(flats, axis=1)
        for a, b in ((corner[0], corner[1]), (corner[0], corner[2]), (corner[1], corner[2]))
        if b < k
    }
    relations = related_normals(planes, meeting)
    for _ in range(RELATION_TRIES):
        if not relations:
            break
        # Every normal is held (the unrelated ones where the free fit put them) so that
        # the relations stay exact: a plane others are related to must not turn.
        held = {index: planes[index, :3] for index in range(k)}
        held.update({index: normal for index, (normal, _) in relations.items()})
        related, _, after = fit_cells(
            planes, cells, geometry, data, iterations=iterations, normals=held
        )
        if np.isfinite(after):
            removed = sum(freedom for _, freedom in relations.values())
            if prefer_related(fit, after, removed, fit / np.size(data)):
                return related, after, removed
            break
        # The held normals fold a facet (or make a corner's planes dependent) at the
        # start: free the smallest related plane and try again. Relations are made in
        # order of size, so no relation left depends on the plane freed.
        del relations[max(relations)]
    return planes, fit, 0


def _voxel(vertices: np.ndarray, resolution: int) -> float:
    """Return the voxel size of `fit_planes`'s voxelisation."""
    return float(np.max(vertices.max(axis=0) - vertices.min(axis=0))) / resolution


#: An open kept cell (one that reaches the planar solid's box) holding less than this
#: share of the solid's voxels is a sliver between nearly parallel planes, and dropped.
OPEN_SLIVER = 0.01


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
        # The mesh's corners are cut by about a pixel; the planes' corners stick out of
        # its box: a margin of an eighth of the extent keeps them inside the grid.
        margin = max(4, resolution // 8)
        corner = lower - margin * pitch
        size = np.ceil((upper - lower) / pitch).astype(int) + 2 * margin
        shape = tuple(int(n) for n in size)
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
    if grid is not None:
        kept = np.bincount(cell, inside) / np.bincount(cell) > 0.5
        return VoxelGrid(corner, pitch, kept[cell].reshape(shape))
    # Cells are labelled by the voxel centres within two voxels of the mesh's box; the
    # grid reaches further so that the planes' corners (which stick out of the mesh's
    # box where the mesh cuts them) stay inside.
    near = np.all((points >= lower - 2 * pitch) & (points <= upper + 2 * pitch), axis=1)
    counts = np.bincount(cell, near)
    kept = np.bincount(cell, inside & near) > 0.5 * counts
    # A kept cell that runs out of the grid is open: a sliver between two nearly
    # parallel planes is dropped; a large one is cut by the mesh's box (a face is
    # missing, and the proxy closes it on that box).
    border = np.zeros(shape, dtype=bool)
    for axis in range(3):
        index = [slice(None)] * 3
        index[axis] = np.r_[0, 1, shape[axis] - 2, shape[axis] - 1]
        border[tuple(index)] = True
    open_cells = np.zeros(len(counts), dtype=bool)
    open_cells[cell[border.reshape(-1)]] = True
    kept &= ~(open_cells & (counts < OPEN_SLIVER * counts[kept].sum()))
    solid = kept[cell] & (near | ~open_cells[cell])
    return VoxelGrid(corner, pitch, solid.reshape(shape))
