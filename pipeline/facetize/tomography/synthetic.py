"""Synthetic test objects and noise for the thesis's simulated setting (its Chapter VI)."""

from __future__ import annotations

import numpy as np

from .mesh import prism_mesh, uv_sphere

#: The outline of ``tests/parts.py``'s ``l_prism`` (40 x 30, 20 high), counter-clockwise.
L_OUTLINE = ((0, 0), (40, 0), (40, 10), (12, 10), (12, 30), (0, 30))


def add_noise(projections: np.ndarray, snr_db: float, seed: int = 0) -> np.ndarray:
    """Return `projections` plus white Gaussian noise at ``snr_db`` decibels.

    ``SNR = 10 log10(||p||^2 / ||b||^2)``: the noise variance is
    ``||p||^2 / (size * 10^(snr_db / 10))``.
    """
    p = np.asarray(projections, dtype=np.float64)
    sigma = np.sqrt(np.sum(p**2) / (p.size * 10.0 ** (snr_db / 10.0)))
    return p + np.random.default_rng(seed).normal(0.0, sigma, p.shape)


def blob(rings: int = 12, segments: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Return a smooth, non-convex star-shaped polyhedron in the unit cube.

    A latitude-longitude sphere (``rings * segments + 2`` vertices: 194 by default)
    whose radius varies with direction: a lobed "potato" with a dent, about 0.6 across,
    centred at (0.5, 0.5, 0.5).
    """
    vertices, triangles = uv_sphere(rings, segments)
    x, y, z = vertices.T
    radius = (
        0.26
        + 0.05 * x * y
        + 0.07 * z**2
        - 0.05 * x
        + 0.04 * np.cos(3 * np.arctan2(y, x)) * (1 - z**2)
    )
    return 0.5 + vertices * radius[:, None], triangles


#: A block of three steps (40 x 30, 20 high), counter-clockwise, star-shaped about (0, 0).
STAIRS_OUTLINE = ((0, 0), (40, 0), (40, 10), (26, 10), (26, 20), (12, 20), (12, 30), (0, 30))


def machined_part(
    angles: tuple[float, float, float] = (0.5, 0.3, 0.2),
    outline: tuple = L_OUTLINE,
    kernel: int = 3,
) -> tuple[np.ndarray, np.ndarray]:
    """Return ``tests/parts.py``'s L-prism, scaled into the unit cube and rotated.

    The 40 x 30 x 20 L-prism becomes 0.6 x 0.45 x 0.3, centred at (0.5, 0.5, 0.5), then
    turned by `angles` (radians, about x, y, z) so that no face is axis-aligned. It has
    8 planar faces. Another `outline` (counter-clockwise, star-shaped about its vertex
    `kernel`) is extruded the same way.
    """
    vertices, triangles = prism_mesh(outline, 20.0, kernel=kernel)
    vertices = (vertices - vertices.mean(axis=0)) * 0.015
    ax, ay, az = angles
    rx = np.array([[1, 0, 0], [0, np.cos(ax), -np.sin(ax)], [0, np.sin(ax), np.cos(ax)]])
    ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])
    rz = np.array([[np.cos(az), -np.sin(az), 0], [np.sin(az), np.cos(az), 0], [0, 0, 1]])
    rotated = vertices @ (rz @ ry @ rx).T
    return rotated - rotated.mean(axis=0) + 0.5, triangles


def stepped_block(
    angles: tuple[float, float, float] = (0.5, 0.3, 0.2),
) -> tuple[np.ndarray, np.ndarray]:
    """Return a block of three steps placed as `machined_part`: 10 planar faces.

    Its risers and treads are 10 x 20 (about 5.5 x 11 pixels of the thesis's 64 x 64
    views): small faces that the data at 10 dB place only to a few degrees on their own.
    """
    return machined_part(angles, STAIRS_OUTLINE, kernel=0)


def face_planes(vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the distinct planes of a polyhedron's triangles and each triangle's plane.

    Returns
    -------
    planes : (k, 4) float64
        Unit outward normal and offset, ``n . x + d = 0`` (rounded to 1e-9 to merge the
        triangles of one face).
    face : (m,) int64
        The plane of each triangle.
    """
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1)[:, None]
    keys = np.round(np.c_[n, -np.einsum("ij,ij->i", n, a)], 9)
    planes, face = np.unique(keys, axis=0, return_inverse=True)
    return planes, face.reshape(-1)


def match_faces(
    planes: np.ndarray,
    vertices: np.ndarray,
    triangles: np.ndarray,
    truth: tuple[np.ndarray, np.ndarray],
    pitch: float,
    *,
    angle: float = 2.0,
    offset: float = 1.5,
    samples: int = 2000,
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """Match a reconstruction's planes to the true solid's planar faces (strict rule).

    The rule of the segmentation issue: a face is matched when a plane has its normal
    within `angle` degrees and passes within `offset` pitches of the face's centroid,
    and most of the face's area (over half of `samples` area-uniform points) lies within
    `offset` pitches of the reconstructed mesh's triangles on that plane (the
    triangles whose three vertices are within a quarter pitch of it).

    Parameters
    ----------
    planes : (p, 4) float64
        The reconstruction's planes (unit normals).
    vertices, triangles
        The reconstructed mesh.
    truth : (vertices, triangles)
        The true polyhedron.
    pitch : float
        The detector pixel.
    angle, offset : float
        Degrees; pitches.
    samples, seed : int
        Points per face for the area, and their random seed.

    Returns
    -------
    dict with (faces,) arrays
        ``angle`` (degrees) and ``offset`` (pitches) of the best plane, ``area`` (the
        matched share of the face), ``matched`` (bool).
    """
    from .mesh import sample_surface, surface_distance

    true_planes, face = face_planes(*truth)
    count = len(true_planes)
    result = {
        "angle": np.full(count, np.inf),
        "offset": np.full(count, np.inf),
        "area": np.zeros(count),
        "matched": np.zeros(count, dtype=bool),
    }
    planes = np.asarray(planes, dtype=np.float64).reshape(-1, 4)
    if len(planes) == 0:
        return result
    for index, plane in enumerate(true_planes):
        own = truth[1][face == index]
        points = sample_surface(truth[0], own, samples, seed=seed)
        centre = points.mean(axis=0)
        angles = np.degrees(np.arccos(np.clip(planes[:, :3] @ plane[:3], -1.0, 1.0)))
        offsets = np.abs(planes[:, :3] @ centre + planes[:, 3]) / pitch
        best = int(np.argmin(angles / angle + offsets / offset))
        result["angle"][index], result["offset"][index] = angles[best], offsets[best]
        on = np.abs(vertices @ planes[best, :3] + planes[best, 3]) <= 0.25 * pitch
        chosen = triangles[np.all(on[triangles], axis=1)]
        if len(chosen):
            near = surface_distance(points, vertices, chosen) <= offset * pitch
            result["area"][index] = float(np.mean(near))
        result["matched"][index] = (
            angles[best] < angle and offsets[best] < offset and result["area"][index] > 0.5
        )
    return result
