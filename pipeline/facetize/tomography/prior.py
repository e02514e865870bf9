"""The thesis's smoothness prior on vertex solid angles, and its gradient.

``R(V) = sum_i (1 + cos(A_i / 2))^2`` with ``A_i`` the solid angle of the mesh at
vertex ``i`` (the thesis's (V.10)-(V.14)): 0 where the mesh is flat (``A = 2 pi``), up
to 4 at a needle; symmetric in ``A <-> 4 pi - A``, so convex and concave vertices cost
the same.

``A_i`` is the signed sum, over the triangles ``(i, b, c)`` around ``i``, of the solid
angle of the fan triangle ``(tau_i, V_b - V_i, V_c - V_i)`` seen from ``V_i``
(Van Oosterom-Strackee: ``2 atan2(det, den)``, the thesis's (E.5)), with ``tau_i`` the
vertex normal. Any ``tau_i`` gives the same ``A_i`` modulo ``4 pi`` and up to its sign,
and ``cos(A_i / 2)`` is blind to both, so ``R`` does not depend on ``tau_i`` and its
gradient is taken with ``tau_i`` fixed (no fictitious point ``W_i`` to place).
"""

from __future__ import annotations

import numpy as np

from .mesh import vertex_normals


def _solid_angle_terms(
    a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return ``Omega(a, b, c)`` and its gradients in `b` and `c`.

    The vectors are columns of (3, N) arrays (component-major: reductions over the
    three components are then plain vector additions, much cheaper than ``axis=1``
    reductions of (N, 3) arrays); the gradients are (3, N) too.
    """
    la = np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    lb = np.sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2])
    lc = np.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
    ab = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    ac = a[0] * c[0] + a[1] * c[1] + a[2] * c[2]
    bc = b[0] * c[0] + b[1] * c[1] + b[2] * c[2]
    d_det_c = _cross(a, b)  # d det / d c
    det = d_det_c[0] * c[0] + d_det_c[1] * c[1] + d_det_c[2] * c[2]
    den = la * lb * lc + ab * lc + ac * lb + bc * la
    omega = 2.0 * np.arctan2(det, den)
    scale = 2.0 / np.maximum(det**2 + den**2, 1e-300)
    ub = b / np.maximum(lb, 1e-300)
    uc = c / np.maximum(lc, 1e-300)
    d_det_b = _cross(c, a)
    d_den_b = (la * lc + ac) * ub + lc * a + la * c
    d_den_c = (la * lb + ab) * uc + lb * a + la * b
    grad_b = scale * (den * d_det_b - det * d_den_b)
    grad_c = scale * (den * d_det_c - det * d_den_c)
    return omega, grad_b, grad_c


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products of the columns of two (3, N) arrays."""
    return np.stack(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def solid_angles(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Return the (n,) solid angles ``A_i`` at the vertices, modulo ``4 pi`` and sign.

    Use ``np.mod(A, 4 pi)`` for the angle of one side; ``1 + cos(A / 2)`` is the same for
    both sides.
    """
    return _angles(vertices, triangles)[0]


def _angles(
    vertices: np.ndarray, triangles: np.ndarray
) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    tau = vertex_normals(vertices, triangles)
    tau /= np.maximum(np.linalg.norm(tau, axis=1), 1e-300)[:, None]
    # The three corners of every triangle at once: fan triangle (i, b, c).
    i = triangles.T.reshape(-1)
    b = np.roll(triangles, -1, axis=1).T.reshape(-1)
    c = np.roll(triangles, -2, axis=1).T.reshape(-1)
    columns = vertices.T
    at = columns[:, i]
    omega, gb, gc = _solid_angle_terms(tau.T[:, i], columns[:, b] - at, columns[:, c] - at)
    angles = np.bincount(i, omega, minlength=len(vertices))
    return angles, (i, b, c, gb, gc)


def smooth_prior(vertices: np.ndarray, triangles: np.ndarray) -> tuple[float, np.ndarray]:
    """Return ``R(V) = sum_i (1 + cos(A_i/2))^2`` and its (n, 3) gradient.

    Parameters
    ----------
    vertices : (n, 3) float64
        Vertex positions.
    triangles : (m, 3) int64
        A closed mesh.
    """
    angles, (i, b, c, gb, gc) = _angles(vertices, triangles)
    kappa = 1.0 + np.cos(angles / 2.0)
    weight = -kappa * np.sin(angles / 2.0)  # dR/dA_i = 2 kappa * (-sin(A/2) / 2)
    w = weight[i]
    n = len(vertices)
    index = np.concatenate([b, c, i])
    gradient = np.empty((n, 3))
    for axis in range(3):
        wb, wc = w * gb[axis], w * gc[axis]
        values = np.concatenate([wb, wc, -(wb + wc)])
        gradient[:, axis] = np.bincount(index, values, minlength=n)
    return float(np.sum(kappa**2)), gradient
