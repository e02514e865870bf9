"""Small closed meshes, voxelisation by ray parity, and comparison metrics."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .geometry import View
from .projector import check_mesh, view_hits


def box_mesh(lower: Sequence[float], upper: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Return the 8 vertices and 12 outward triangles of the box ``[lower, upper]``."""
    lo = np.asarray(lower, dtype=np.float64)
    hi = np.asarray(upper, dtype=np.float64)
    corners = np.array([[(i >> k) & 1 for k in range(3)] for i in range(8)], dtype=np.float64)
    vertices = lo + corners * (hi - lo)
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    triangles = [(a, b, c) for a, b, c, d in quads] + [(a, c, d) for a, b, c, d in quads]
    return vertices, np.array(triangles, dtype=np.int64)


def prism_mesh(
    outline: Sequence[Sequence[float]], height: float, *, kernel: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Return the closed mesh of a counter-clockwise outline extruded along +z.

    Parameters
    ----------
    outline : (k, 2) float
        A simple polygon, counter-clockwise, star-shaped about its vertex `kernel`
        (the caps are fans from it).
    height : float
        Extrusion height.
    kernel : int
        Index of the outline vertex the caps fan from.
    """
    ring = np.asarray(outline, dtype=np.float64)
    k = len(ring)
    vertices = np.vstack(
        [np.column_stack([ring, np.zeros(k)]), np.column_stack([ring, np.full(k, height)])]
    )
    triangles = []
    for i in range(k):
        j = (i + 1) % k
        triangles += [(i, j, k + j), (i, k + j, k + i)]
    for step in range(1, k - 1):
        a, b = (kernel + step) % k, (kernel + step + 1) % k
        triangles += [(kernel, b, a), (k + kernel, k + a, k + b)]
    return vertices, np.array(triangles, dtype=np.int64)


def icosphere(subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Return a unit icosphere: ``10 * 4**s + 2`` vertices, outward triangles."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    return np.asarray(sphere.vertices, dtype=np.float64), np.asarray(sphere.faces, np.int64)


def uv_sphere(rings: int, segments: int) -> tuple[np.ndarray, np.ndarray]:
    """Return a unit latitude-longitude sphere: ``rings * segments + 2`` vertices."""
    theta = np.pi * np.arange(1, rings + 1) / (rings + 1)
    phi = 2 * np.pi * np.arange(segments) / segments
    t, p = np.meshgrid(theta, phi, indexing="ij")
    body = np.column_stack(
        [(np.sin(t) * np.cos(p)).ravel(), (np.sin(t) * np.sin(p)).ravel(), np.cos(t).ravel()]
    )
    vertices = np.vstack([[0, 0, 1.0], body, [0, 0, -1.0]])
    south = len(vertices) - 1
    triangles = []

    def index(r: int, s: int) -> int:
        return 1 + r * segments + s % segments

    for s in range(segments):
        triangles.append((0, index(0, s), index(0, s + 1)))
        triangles.append((south, index(rings - 1, s + 1), index(rings - 1, s)))
        for r in range(rings - 1):
            a, b = index(r, s), index(r, s + 1)
            c, d = index(r + 1, s), index(r + 1, s + 1)
            triangles += [(a, c, d), (a, d, b)]
    return vertices, np.array(triangles, dtype=np.int64)


def volume(vertices: object, triangles: object) -> float:
    """Return the signed volume of a closed mesh (positive when outward oriented)."""
    v, t = check_mesh(vertices, triangles)
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def occupancy(
    vertices: object,
    triangles: object,
    lower: Sequence[float],
    pitch: float,
    shape: Sequence[int],
) -> np.ndarray:
    """Return the (nx, ny, nz) bool grid of voxel centres inside a closed mesh.

    Voxel ``(i, j, k)`` has its centre at ``lower + pitch * (i, j, k) + pitch / 2``.
    The rule is ray parity along +z with the projector's crossings (a centre exactly on
    the surface is decided by the same perturbation), i.e. the thesis's binarisation
    "f_i = 1 iff the voxel centre is inside".
    """
    v, t = check_mesh(vertices, triangles)
    nx, ny, nz = (int(n) for n in shape)
    lo = np.asarray(lower, dtype=np.float64) + pitch / 2.0
    # A view along +z whose detector axes are x and y.
    view = View(
        np.array([0.0, 0.0, 1.0]),
        np.array([1.0, 0.0, 0.0]),
        np.array([0.0, 1.0, 0.0]),
        lo[:2],
        np.array([pitch, pitch]),
        (nx, ny),
    )
    hits = view_hits(v, t, view)
    # A centre at height z is inside iff sum of signs of crossings above it is 1.
    above = np.clip(np.ceil((hits.depth - lo[2]) / pitch), 0, nz).astype(np.int64)
    counts = np.zeros((nx * ny, nz + 1))
    np.add.at(counts, (hits.pixel, np.zeros_like(above)), hits.sign)
    np.add.at(counts, (hits.pixel, above), -hits.sign)
    winding = np.cumsum(counts[:, :nz], axis=1)
    return (winding > 0.5).reshape(nx, ny, nz)


def sample_surface(vertices: object, triangles: object, count: int, seed: int = 0) -> np.ndarray:
    """Return `count` points spread uniformly by area on the mesh's surface."""
    v, t = check_mesh(vertices, triangles)
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(t), size=count, p=area / area.sum())
    r1, r2 = rng.random(count), rng.random(count)
    s = np.sqrt(r1)
    return (
        (1 - s)[:, None] * a[pick]
        + (s * (1 - r2))[:, None] * b[pick]
        + (s * r2)[:, None] * c[pick]
    )


def surface_distance(points: np.ndarray, vertices: object, triangles: object) -> np.ndarray:
    """Return the exact distance of each of (k, 3) `points` to a mesh's surface.

    Brute force over point-triangle pairs (chunked): the distance to the triangle's
    plane where the foot falls inside it, else to the nearest of its three edges.
    """
    v, t = check_mesh(vertices, triangles)
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    normal = np.cross(b - a, c - a)
    normal /= np.maximum(np.linalg.norm(normal, axis=1), 1e-300)[:, None]
    edges = [(a, b), (b, c), (c, a)]
    result = np.empty(len(points))
    chunk = max(1, 2_000_000 // max(len(t), 1))
    for first in range(0, len(points), chunk):
        p = np.asarray(points[first : first + chunk], dtype=np.float64)[:, None, :]
        height = np.einsum("ijk,jk->ij", p - a, normal)
        foot = p - height[..., None] * normal
        inside = np.ones(height.shape, dtype=bool)
        best = np.full(height.shape, np.inf)
        for start, end in edges:
            edge = end - start
            side = np.einsum("ijk,jk->ij", np.cross(edge, foot - start), normal)
            inside &= side >= 0
            length2 = np.maximum(np.einsum("jk,jk->j", edge, edge), 1e-300)
            s = np.clip(np.einsum("ijk,jk->ij", p - start, edge) / length2, 0.0, 1.0)
            gap = p - (start + s[..., None] * edge)
            best = np.minimum(best, np.einsum("ijk,ijk->ij", gap, gap))
        best = np.where(inside, height**2, best)
        result[first : first + chunk] = np.sqrt(best.min(axis=1))
    return result


def hausdorff(
    first: tuple[np.ndarray, np.ndarray], second: tuple[np.ndarray, np.ndarray], count: int = 5000
) -> float:
    """Return the symmetric Hausdorff distance between two meshes' surfaces.

    Each surface is sampled with `count` points (plus its vertices), and each sample's
    distance to the other surface is exact (`surface_distance`), so the result is a
    lower bound that converges as `count` grows.
    """
    worst = 0.0
    for a, b in ((first, second), (second, first)):
        points = np.vstack([sample_surface(*a, count), a[0]])
        worst = max(worst, float(np.max(surface_distance(points, *b))))
    return worst


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Return the (n, 3) area-weighted outward vertex normals (not normalised)."""
    a, b, c = vertices[triangles[:, 0]], vertices[triangles[:, 1]], vertices[triangles[:, 2]]
    n = np.cross(b - a, c - a)
    index = triangles.reshape(-1)
    normals = np.empty_like(vertices)
    for axis in range(3):  # bincount: several times faster than np.add.at
        normals[:, axis] = np.bincount(index, np.repeat(n[:, axis], 3), minlength=len(vertices))
    return normals
