"""The voxel baseline of the thesis's Chapter II: Huber prior, box constraints.

``J(f) = ||d - A f||^2 + lam sum_{i~j} phi_T(f_i - f_j) + mu sum_i f_i`` over
``f in [0, 1]^n`` (its (II.10)-(II.11)), with ``A`` the exact ray/voxel chord lengths
(`system_matrix`, a sparse matrix built by the slab method), ``i~j`` the 6-neighbours,
``phi_T(t) = t^2 / T^2`` for ``|t| < T`` and ``2 |t| / T - 1`` beyond (Huber), minimised
by `scipy.optimize`'s L-BFGS-B with the bounds ``[0, 1]`` (a projected quasi-Newton
method, in place of the thesis's projected gradient with a bisector direction).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .geometry import Geometry, View


def _view_matrix(view: View, lower: np.ndarray, pitch: float, shape: tuple[int, int, int]):  # noqa: ANN202
    """Return the (pixels, voxels) chord-length entries of one view (rows, cols, values)."""
    nx, ny, nz = shape
    index = np.arange(nx * ny * nz)
    ijk = np.stack(np.unravel_index(index, shape), axis=1)
    centres = lower + pitch * (ijk + 0.5)
    local = view.to_detector(centres)
    x = (local[:, 0] - view.origin[0]) / view.pitch[0]
    y = (local[:, 1] - view.origin[1]) / view.pitch[1]
    hx = pitch / 2 * np.abs(view.u).sum() / view.pitch[0]
    hy = pitch / 2 * np.abs(view.v).sum() / view.pitch[1]
    nu, nv = view.size
    i0 = np.clip(np.ceil(x - hx), 0, nu).astype(np.int64)
    i1 = np.clip(np.floor(x + hx), -1, nu - 1).astype(np.int64)
    j0 = np.clip(np.ceil(y - hy), 0, nv).astype(np.int64)
    j1 = np.clip(np.floor(y + hy), -1, nv - 1).astype(np.int64)
    ni, nj = np.maximum(i1 - i0 + 1, 0), np.maximum(j1 - j0 + 1, 0)
    counts = ni * nj
    voxel = np.repeat(index, counts)
    offsets = np.repeat(np.cumsum(counts) - counts, counts)
    k = np.arange(len(voxel)) - offsets
    pi = i0[voxel] + k // nj[voxel]
    pj = j0[voxel] + k % nj[voxel]
    start = view.ray_points(
        view.origin[0] + pi * view.pitch[0], view.origin[1] + pj * view.pitch[1]
    )
    w = view.direction
    low = centres[voxel] - pitch / 2 - start
    high = low + pitch
    t_min = np.full(len(voxel), -np.inf)
    t_max = np.full(len(voxel), np.inf)
    for axis in range(3):
        if w[axis] != 0:
            t1, t2 = low[:, axis] / w[axis], high[:, axis] / w[axis]
            t_min = np.maximum(t_min, np.minimum(t1, t2))
            t_max = np.minimum(t_max, np.maximum(t1, t2))
        else:
            outside = (low[:, axis] > 0) | (high[:, axis] <= 0)
            t_max = np.where(outside, -np.inf, t_max)
    chord = np.maximum(t_max - t_min, 0.0)
    keep = chord > 0
    return pi[keep] * nv + pj[keep], voxel[keep], chord[keep]


def system_matrix(geometry: Geometry, lower: Sequence[float], pitch: float, shape: Sequence[int]):  # noqa: ANN201
    """Return the sparse (views * nu * nv, nx * ny * nz) matrix of ray/voxel chords.

    Voxel ``(i, j, k)`` (C order in the columns) is the cube of side `pitch` at
    ``lower + pitch * (i, j, k)``; a row is a pixel ray (view-major, then ``i * nv + j``).
    A ray on a voxel's face counts for the voxel on its upper side (half-open cubes).
    """
    from scipy.sparse import csr_matrix

    shape = tuple(int(n) for n in shape)
    lower = np.asarray(lower, dtype=np.float64)
    rows, cols, values = [], [], []
    pixels = geometry.shape[1] * geometry.shape[2]
    for index, view in enumerate(geometry.views):
        r, c, v = _view_matrix(view, lower, float(pitch), shape)
        rows.append(r + index * pixels)
        cols.append(c)
        values.append(v)
    return csr_matrix(
        (np.concatenate(values), (np.concatenate(rows), np.concatenate(cols))),
        shape=(len(geometry) * pixels, int(np.prod(shape))),
    )


def huber(t: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Return the Huber potential ``phi_T(t)`` and its derivative (the thesis's (II.7))."""
    a = np.abs(t)
    small = a < threshold
    value = np.where(small, t**2 / threshold**2, 2 * a / threshold - 1)
    slope = np.where(small, 2 * t / threshold**2, 2 * np.sign(t) / threshold)
    return value, slope


@dataclass
class VoxelReconstruction:
    """What `reconstruct_voxels` returns.

    Attributes
    ----------
    values : (nx, ny, nz) float64
        The densities in ``[0, 1]``.
    lower : (3,) float64
        Corner of voxel ``(0, 0, 0)``.
    pitch : float
    seconds : float
        Wall time (matrix included).
    iterations : int
    """

    values: np.ndarray
    lower: np.ndarray
    pitch: float
    seconds: float
    iterations: int

    def occupancy(self, level: float = 0.5) -> np.ndarray:
        """Return the voxels whose density is at least `level`."""
        return self.values >= level


def reconstruct_voxels(
    data: np.ndarray,
    geometry: Geometry,
    *,
    lower: Sequence[float] = (0.0, 0.0, 0.0),
    upper: Sequence[float] = (1.0, 1.0, 1.0),
    resolution: int = 64,
    lam: float | None = None,
    mu: float | None = None,
    threshold: float = 0.2,
    iterations: int = 60,
) -> VoxelReconstruction:
    """Reconstruct voxel densities in ``[0, 1]`` from projections (see the module).

    Parameters
    ----------
    data : (views, nu, nv) float
        The measured projections, one image per view.
    geometry : Geometry
        The views.
    lower, upper : (3,) float
        The reconstruction box; ``resolution`` voxels along its largest side.
    resolution : int, default 64
        Voxels along the largest extent.
    lam : float, optional
        Huber weight; default ``5 ||d||^2 T^2 / n_edges`` (``n_edges = 3 n``, the
        neighbour pairs), so that the prior's weight does not depend on the grid size
        (chosen on the thesis's 9-view 64 x 64 setting at 10 dB).
    mu : float, optional
        Sparsity weight; default ``lam / 3`` (the thesis's Chapter VI).
    threshold : float, default 0.2
        ``T`` of the Huber potential (the thesis's ~1/5).
    iterations : int, default 60
        L-BFGS-B iterations.

    Returns
    -------
    VoxelReconstruction
    """
    from scipy.optimize import minimize

    start = time.perf_counter()
    data = np.asarray(data, dtype=np.float64)
    if data.shape != geometry.shape:
        raise InputError(f"the data have shape {data.shape}, the geometry {geometry.shape}")
    lo = np.asarray(lower, dtype=np.float64)
    extent = np.asarray(upper, dtype=np.float64) - lo
    pitch = float(extent.max()) / resolution
    shape = tuple(int(n) for n in np.maximum(np.round(extent / pitch), 1).astype(int))
    matrix = system_matrix(geometry, lo, pitch, shape)
    d = data.reshape(-1)
    edges = 3 * int(np.prod(shape))
    weight = 5.0 * float(d @ d) * threshold**2 / edges if lam is None else float(lam)
    sparsity = weight / 3.0 if mu is None else float(mu)
    transpose = matrix.T.tocsr()

    def objective(f: np.ndarray) -> tuple[float, np.ndarray]:
        residual = matrix @ f - d
        value = float(residual @ residual)
        grad = 2.0 * (transpose @ residual)
        volume = f.reshape(shape)
        grid_grad = np.zeros(shape)
        for axis in range(3):
            diff = np.diff(volume, axis=axis)
            phi, slope = huber(diff, threshold)
            value += weight * float(phi.sum())
            pad = [(0, 0)] * 3
            pad[axis] = (1, 0)
            before = np.pad(slope, pad)
            pad[axis] = (0, 1)
            after = np.pad(slope, pad)
            grid_grad += weight * (before - after)
        value += sparsity * float(f.sum())
        return value, grad + grid_grad.reshape(-1) + sparsity

    result = minimize(
        objective,
        np.zeros(matrix.shape[1]),
        jac=True,
        method="L-BFGS-B",
        bounds=[(0.0, 1.0)] * matrix.shape[1],
        options={"maxiter": iterations},
    )
    values = result.x.reshape(shape)
    return VoxelReconstruction(values, lo, pitch, time.perf_counter() - start, int(result.nit))
