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


def machined_part(
    angles: tuple[float, float, float] = (0.5, 0.3, 0.2),
) -> tuple[np.ndarray, np.ndarray]:
    """Return ``tests/parts.py``'s L-prism, scaled into the unit cube and rotated.

    The 40 x 30 x 20 L-prism becomes 0.6 x 0.45 x 0.3, centred at (0.5, 0.5, 0.5), then
    turned by `angles` (radians, about x, y, z) so that no face is axis-aligned. It has
    8 planar faces.
    """
    vertices, triangles = prism_mesh(L_OUTLINE, 20.0, kernel=3)
    vertices = (vertices - vertices.mean(axis=0)) * 0.015
    ax, ay, az = angles
    rx = np.array([[1, 0, 0], [0, np.cos(ax), -np.sin(ax)], [0, np.sin(ax), np.cos(ax)]])
    ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])
    rz = np.array([[np.cos(az), -np.sin(az), 0], [np.sin(az), np.cos(az), 0], [0, 0, 1]])
    rotated = vertices @ (rz @ ry @ rx).T
    return rotated - rotated.mean(axis=0) + 0.5, triangles
