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
    """Return ``Omega(a, b, c)`` and its gradients in `b` and `c` (rows of vectors)."""
    la = np.linalg.norm(a, axis=1)
    lb = np.linalg.norm(b, axis=1)
    lc = np.linalg.norm(c, axis=1)
    ab = np.einsum("ij,ij->i", a, b)
    ac = np.einsum("ij,ij->i", a, c)
    bc = np.einsum("ij,ij->i", b, c)
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = la * lb * lc + ab * lc + ac * lb + bc * la
    omega = 2.0 * np.arctan2(det, den)
    scale = 2.0 / np.maximum(det**2 + den**2, 1e-300)
    ub = b / np.maximum(lb, 1e-300)[:, None]
    uc = c / np.maximum(lc, 1e-300)[:, None]
    d_det_b = np.cross(c, a)
    d_det_c = np.cross(a, b)
    d_den_b = (la * lc + ac)[:, None] * ub + lc[:, None] * a + la[:, None] * c
    d_den_c = (la * lb + ab)[:, None] * uc + lb[:, None] * a + la[:, None] * b
    grad_b = scale[:, None] * (den[:, None] * d_det_b - det[:, None] * d_den_b)
    grad_c = scale[:, None] * (den[:, None] * d_det_c - det[:, None] * d_den_c)
    return omega, grad_b, grad_c


def solid_angles(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Return the (n,) solid angles ``A_i`` at the vertices, modulo ``4 pi`` and sign.

    Use ``np.mod(A, 4 pi)`` for the angle of one side; ``1 + cos(A / 2)`` is the same for
    both sides.
    """
    return _angles(vertices, triangles)[0]


def _angles(
    vertices: np.ndarray, triangles: np.ndarray
) -> tuple[np.ndarray, list[tuple[np.ndarray, ...]]]:
    tau = vertex_normals(vertices, triangles)
    tau /= np.maximum(np.linalg.norm(tau, axis=1), 1e-300)[:, None]
    angles = np.zeros(len(vertices))
    parts = []
    for k in range(3):
        i = triangles[:, k]
        b = triangles[:, (k + 1) % 3]
        c = triangles[:, (k + 2) % 3]
        omega, gb, gc = _solid_angle_terms(
            tau[i], vertices[b] - vertices[i], vertices[c] - vertices[i]
        )
        angles += np.bincount(i, omega, minlength=len(vertices))
        parts.append((i, b, c, gb, gc))
    return angles, parts


def smooth_prior(vertices: np.ndarray, triangles: np.ndarray) -> tuple[float, np.ndarray]:
    """Return ``R(V) = sum_i (1 + cos(A_i/2))^2`` and its (n, 3) gradient.

    Parameters
    ----------
    vertices : (n, 3) float64
        Vertex positions.
    triangles : (m, 3) int64
        A closed mesh.
    """
    angles, parts = _angles(vertices, triangles)
    kappa = 1.0 + np.cos(angles / 2.0)
    weight = -kappa * np.sin(angles / 2.0)  # dR/dA_i = 2 kappa * (-sin(A/2) / 2)
    gradient = np.zeros_like(vertices)
    for i, b, c, gb, gc in parts:
        w = weight[i][:, None]
        for axis in range(3):
            n = len(vertices)
            gradient[:, axis] += np.bincount(b, w[:, 0] * gb[:, axis], minlength=n)
            gradient[:, axis] += np.bincount(c, w[:, 0] * gc[:, axis], minlength=n)
            gradient[:, axis] -= np.bincount(i, w[:, 0] * (gb[:, axis] + gc[:, axis]), minlength=n)
    return float(np.sum(kappa**2)), gradient
