"""Initialisation: moments to an ellipsoid, then a star-shaped harmonic surface.

- `projection_moments` / `ellipsoid_of_projections`: the volume, centroid and central
  second moments of the object from its projections' moments of orders 0-2 (the
  thesis's Annex B, solved by least squares over the views), and the ellipsoid with
  the same moments: axes the eigenvectors of the central covariance ``C``, semi-axes
  ``sqrt(5 lambda_i / volume)``.
- `harmonic_surface`: ``x(omega) = G + Q diag(a) rho(omega) omega`` on the directions
  ``omega`` of an icosphere, ``rho`` a real spherical-harmonic series of degree ``<= L``
  (``(L + 1)^2`` coefficients), fitted to the data by least squares with the
  star-shaped constraint ``rho >= rho_min`` at the samples (the thesis's III.4 / VI.3,
  with spherical harmonics instead of its tensor-product Fourier basis).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .geometry import Geometry
from .gradient import data_term
from .mesh import icosphere


@dataclass(frozen=True)
class Ellipsoid:
    """An ellipsoid ``{G + Q diag(a) s : |s| <= 1}``.

    Attributes
    ----------
    centre : (3,) float64
    axes : (3, 3) float64
        Orthonormal columns: the principal directions.
    radii : (3,) float64
        Semi-axes along the columns of `axes`.
    """

    centre: np.ndarray
    axes: np.ndarray
    radii: np.ndarray

    @property
    def volume(self) -> float:
        """``4/3 pi a b c``."""
        return float(4.0 / 3.0 * np.pi * np.prod(self.radii))


def projection_moments(
    data: np.ndarray, geometry: Geometry, *, shadows: bool | None = True
) -> tuple[float, np.ndarray, np.ndarray]:
    """Return the object's volume, centroid and central covariance from its projections.

    Parameters
    ----------
    data : (views, nu, nv) float
        The measured projections, one image per view.
    geometry : Geometry
        The views.
    shadows : bool or None, default True
        Sum over each image's shadow only (`shadow`) instead of the whole detector.
        Outside the shadow the pixels hold noise alone, which the second moments weigh
        by the squared distance: at 10 dB it made the covariance indefinite on some
        draws, and the L-prism's radii 15 % off on others (3 % over the shadows), which
        cost the planar prior faces on 4 of 10 draws. None: the whole detector unless
        its covariance is not clearly positive definite (an eigenvalue under 1 % of the
        largest).

    Returns
    -------
    volume : float
        Mean over the views of ``sum p * ray_area`` (``du dv`` for a detector
        perpendicular to the rays).
    centroid : (3,) float64
        Least-squares solution of ``(G . u_k, G . v_k) = first moments / volume``.
    covariance : (3, 3) float64
        ``C = int (x - G)(x - G)^T dx``, least squares from every view's
        ``P_k^T C P_k`` (``P_k = [u_k v_k]``).
    """
    data = np.asarray(data, dtype=np.float64)
    if shadows is None:
        moments = projection_moments(data, geometry, shadows=False)
        eigenvalues = np.linalg.eigvalsh(moments[2])
        if eigenvalues.min() > 0.01 * eigenvalues.max():
            return moments
        shadows = True
    if shadows:
        data = np.stack([image * shadow(image) for image in data])
    masses, rows, values = [], [], []
    for image, view in zip(data, geometry.views):
        centres = view.pixel_centres()
        mass = float(image.sum() * view.ray_area)  # du dv, or du dv cos(phi) oblique
        if mass <= 0:
            raise InputError("a projection has no positive mass: nothing to reconstruct")
        masses.append(mass)
        mean = (centres * image[..., None]).sum(axis=(0, 1)) / image.sum()
        rows += [view.u, view.v]
        values += list(mean)
    volume = float(np.mean(masses))
    centroid = np.linalg.lstsq(np.array(rows), np.array(values), rcond=None)[0]
    pairs = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)]
    system, targets = [], []
    for image, view in zip(data, geometry.views):
        centres = view.pixel_centres() - np.array([centroid @ view.u, centroid @ view.v])
        area = view.ray_area
        second = np.einsum("ija,ijb,ij->ab", centres, centres, image) * area
        frame = (view.u, view.v)
        for p, q in ((0, 0), (1, 1), (0, 1)):
            a, b = frame[p], frame[q]
            system.append([a[r] * b[s] + (a[s] * b[r] if r != s else 0.0) for r, s in pairs])
            targets.append(second[p, q])
    entries = np.linalg.lstsq(np.array(system), np.array(targets), rcond=None)[0]
    covariance = np.zeros((3, 3))
    for (r, s), value in zip(pairs, entries):
        covariance[r, s] = covariance[s, r] = value
    return volume, centroid, covariance


def shadow(image: np.ndarray, *, level: float = 0.2, margin: int = 3) -> np.ndarray:
    """Return a boolean mask holding the object's shadow in a noisy projection.

    The image smoothed over 5 x 5 pixels, thresholded at `level` times its maximum,
    then dilated by `margin` pixels (so the mask holds the whole shadow: the pixels it
    drops hold noise of zero mean only, and dropping them does not bias the moments).
    """
    from scipy.ndimage import binary_dilation, uniform_filter

    smooth = uniform_filter(np.asarray(image, dtype=np.float64), size=5, mode="constant")
    peak = float(smooth.max())
    if not peak > 0:
        return np.ones(np.shape(image), dtype=bool)
    return binary_dilation(smooth > level * peak, iterations=margin)


def ellipsoid_of_projections(data: np.ndarray, geometry: Geometry) -> Ellipsoid:
    """Return the ellipsoid with the object's moments of orders 0-2 (see the module)."""
    volume, centroid, covariance = projection_moments(data, geometry)
    eigenvalues, vectors = np.linalg.eigh(covariance)
    # A noisy estimate can still be nearly flat: keep every axis at least a quarter of
    # the longest (the harmonic fit corrects the shape; a flat start it cannot).
    radii = np.sqrt(5.0 * np.maximum(eigenvalues, 0.0625 * eigenvalues.max()) / volume)
    if np.linalg.det(vectors) < 0:
        vectors[:, 0] = -vectors[:, 0]
    return Ellipsoid(centroid, vectors, radii)


def real_harmonics(directions: np.ndarray, degree: int) -> np.ndarray:
    """Return the (n, (degree + 1)^2) real spherical harmonics at unit `directions`."""
    from scipy.special import sph_harm_y

    polar = np.arccos(np.clip(directions[:, 2], -1, 1))
    azimuth = np.arctan2(directions[:, 1], directions[:, 0])
    columns = []
    for n in range(degree + 1):
        for m in range(-n, n + 1):
            y = sph_harm_y(n, abs(m), polar, azimuth)
            if m < 0:
                columns.append(np.sqrt(2) * y.imag)
            elif m == 0:
                columns.append(y.real)
            else:
                columns.append(np.sqrt(2) * y.real)
    basis = np.column_stack(columns)
    return basis / basis[:, :1]  # the constant harmonic is 1: rho = c_0 + ...


def harmonic_surface(
    data: np.ndarray,
    geometry: Geometry,
    *,
    degree: int = 3,
    subdivisions: int = 2,
    rho_min: float = 0.1,
    ellipsoid: Ellipsoid | None = None,
    iterations: int = 25,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fit a star-shaped spherical-harmonic surface to the projections.

    Parameters
    ----------
    data : (views, nu, nv) float
        The measured projections, one image per view.
    geometry : Geometry
        The views.
    degree : int, default 3
        Harmonics up to this degree: ``(degree + 1)^2`` coefficients (0: the ellipsoid).
    subdivisions : int, default 2
        The icosphere whose directions sample the surface (2: 162 vertices, 320
        triangles).
    rho_min : float, default 0.1
        Lower bound on ``rho`` at the samples (the thesis's (VI.8)).
    ellipsoid : Ellipsoid, optional
        The frame; by default `ellipsoid_of_projections`.
    iterations : int
        L-BFGS-B iterations (25: the fit has converged to 1e-4 by then on the thesis's
        setting; it is only the start of the MAP).

    Returns
    -------
    vertices : (n, 3) float64
    triangles : (m, 3) int64
    coefficients : ((degree + 1)^2,) float64
    """
    from scipy.optimize import minimize

    data = np.asarray(data, dtype=np.float64)
    frame = ellipsoid if ellipsoid is not None else ellipsoid_of_projections(data, geometry)
    directions, triangles = icosphere(subdivisions)
    basis = real_harmonics(directions, degree)
    shaped = directions * frame.radii @ frame.axes.T  # Q diag(a) omega, (n, 3)
    penalty = 1e3 * float(np.sum(data**2))

    def vertices_of(c: np.ndarray) -> np.ndarray:
        return frame.centre + (basis @ c)[:, None] * shaped

    def objective(c: np.ndarray) -> tuple[float, np.ndarray]:
        rho = basis @ c
        k, grad_v, _ = data_term(vertices_of(c), triangles, geometry, data)
        grad = basis.T @ np.einsum("ij,ij->i", grad_v, shaped)
        short = np.minimum(rho - rho_min, 0.0)
        k += penalty * float(np.sum(short**2))
        grad += penalty * 2.0 * (basis.T @ short)
        return k, grad

    start = np.zeros(basis.shape[1])
    start[0] = 1.0
    if degree > 0:
        # L-BFGS-B's first trial moves the coefficients by a unit length, which is the
        # whole radius: in units of `unit` it is a few percent instead (a wild first
        # trial made the line search fail outright on some noise draws).
        unit = 0.02

        def scaled(z: np.ndarray) -> tuple[float, np.ndarray]:
            k, grad = objective(z * unit)
            return k, grad * unit

        result = minimize(
            scaled, start / unit, jac=True, method="L-BFGS-B", options={"maxiter": iterations}
        )
        coefficients = result.x * unit
    else:
        coefficients = start
    return vertices_of(coefficients), triangles, coefficients
