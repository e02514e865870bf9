"""The vertex-position MAP of the thesis's Chapter V, with either prior.

``J(V) = ||d - A(V)||^2 + lam R(V) [+ lam_planar P(V)]`` over the vertex positions
of a mesh of fixed connectivity, minimised by global gradient descent with the cubic
line search of the thesis's Prop. 6 (``method="gradient"``) or by L-BFGS
(``method="lbfgs"``, `scipy.optimize`). Every accepted step keeps the mesh admissible
(`admissible`: no ray sees it self-intersect or fold).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from .geometry import Geometry
from .gradient import evaluate, rays_admissible
from .init import ellipsoid_of_projections, harmonic_surface
from .prior import smooth_prior
from .projector import check_mesh, views_hits

Energy = Callable[[np.ndarray], tuple[float, np.ndarray, bool]]
Term = Callable[[np.ndarray], tuple[float, np.ndarray]]


def admissible(vertices: np.ndarray, triangles: np.ndarray, geometry: Geometry) -> bool:
    """Return whether every pixel ray of `geometry` sees the mesh as a valid solid.

    Along each ray, sorted by depth, the crossings must alternate entry, exit, entry,
    ... (`rays_admissible`): a self-intersection, a fold or a flipped triangle that a
    ray meets breaks this. The test is necessary, not sufficient (the thesis's G3);
    degenerate (zero-area) triangles also make a mesh inadmissible.
    """
    vertices, triangles = check_mesh(vertices, triangles)
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    if np.any(np.all(np.cross(b - a, c - a) == 0, axis=1)):
        return False
    return rays_admissible(views_hits(vertices, triangles, geometry.views))


@dataclass
class Reconstruction:
    """What `reconstruct` returns.

    Attributes
    ----------
    vertices : (n, 3) float64
    triangles : (m, 3) int64
        The reconstructed closed mesh (outward oriented).
    initial : (n, 3) float64
        The harmonic initialisation's vertices.
    history : list of float
        ``J`` after each iteration (the first entry: at the initialisation).
    prior : str
        ``"smooth"`` or ``"planar"``.
    seconds : float
        Wall time, initialisation included.
    planes : (k, 4) float64
        The planar prior's planes (unit normal, offset: ``n . x + d = 0``); empty for
        the smooth prior.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    initial: np.ndarray
    history: list[float] = field(default_factory=list)
    prior: str = "smooth"
    seconds: float = 0.0
    planes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))


def map_energy(
    triangles: np.ndarray,
    geometry: Geometry,
    data: np.ndarray,
    lam: float,
    extra: Term | None = None,
) -> Energy:
    """Return ``V -> (J(V), dJ/dV, admissible)``: data term plus ``lam`` times the prior.

    `extra`, when given, is another ``V -> (energy, gradient)`` term added to ``J``.
    The admissibility (`rays_admissible` on the data's rays) comes free with the data
    term's ray crossings.
    """

    def energy(vertices: np.ndarray) -> tuple[float, np.ndarray, bool]:
        k, grad, _, ok = evaluate(vertices, triangles, geometry, data)
        if not ok:
            return np.inf, grad, False
        if lam:
            r, grad_r = smooth_prior(vertices, triangles)
            k += lam * r
            grad = grad + lam * grad_r
        if extra is not None:
            e, grad_e = extra(vertices)
            k += e
            grad = grad + grad_e
        return k, grad, True

    return energy


def descend(
    vertices: np.ndarray,
    triangles: np.ndarray,
    geometry: Geometry,
    energy: Energy,
    *,
    iterations: int = 20,
    method: str = "lbfgs",
    step: float | None = None,
) -> tuple[np.ndarray, list[float]]:
    """Minimise `energy` over the vertex positions, keeping the mesh admissible.

    Parameters
    ----------
    vertices : (n, 3) float64
        The start, admissible (any array of variables that `energy` takes).
    triangles : (m, 3) int64
        Triangles as vertex indices, counter-clockwise seen from outside.
    geometry : Geometry
        Its pixel pitch scales the first trial step.
    energy : callable
        ``V -> (J, dJ/dV, admissible)`` (see `map_energy`).
    iterations : int
        Iterations of the descent.
    method : {"lbfgs", "gradient"}
        ``"gradient"``: steepest descent with the thesis's cubic line search (Prop. 6);
        ``"lbfgs"``: `scipy.optimize`'s L-BFGS-B, with an inadmissible trial point, or
        one that moves a coordinate more than four pixels from the best point so far,
        valued as ``10 J(start)`` so that the line search backs off.
    step : float, optional
        First trial displacement of the fastest coordinate (default: half a pixel;
        for L-BFGS, the trust bound is eight times it, default four pixels).

    Returns
    -------
    vertices : (n, 3) float64
    history : list of float
    """
    if method not in ("lbfgs", "gradient"):
        raise InputError(f"unknown method {method!r}; expected lbfgs or gradient")
    shape = vertices.shape
    j0, g0, ok = energy(vertices)
    if not ok:
        raise InputError("the starting mesh is not admissible (it self-intersects)")
    history = [j0]
    if method == "lbfgs":
        from scipy.optimize import minimize

        best = {"x": vertices.copy(), "j": j0}

        pitch = geometry.min_pitch
        reach = 4.0 * pitch if step is None else 8.0 * step

        # L-BFGS-B's first trial moves the variables by a unit length: in units of
        # half a pixel (`step`) that trial is a sensible one instead of a wild one
        # that the line search would have to back off from (later steps are scale-free).
        unit = 0.5 * pitch if step is None else float(step)

        def objective(scaled: np.ndarray) -> tuple[float, np.ndarray]:
            v = (scaled * unit).reshape(shape)
            if np.max(np.abs(v - best["x"])) > reach:  # a wild trial: refuse it cheaply
                return 10.0 * abs(j0) + 1.0, np.zeros_like(scaled)
            j, g, ok = energy(v)
            if not ok:
                return 10.0 * abs(j0) + 1.0, np.zeros_like(scaled)
            if j < best["j"]:
                best["x"], best["j"] = v.copy(), j
            return j, g.reshape(-1) * unit

        def record(_: np.ndarray) -> None:
            history.append(best["j"])

        # A refused trial (inadmissible, or too far) can end L-BFGS-B early (a failed
        # line search, or no decrease): restart it from the best point with a fresh
        # memory while iterations remain and the last run made progress.
        left = iterations
        for _ in range(4):
            before = best["j"]
            result = minimize(
                objective,
                best["x"].reshape(-1) / unit,
                jac=True,
                method="L-BFGS-B",
                callback=record,
                # maxfun: a line search stuck against refused trials is cut short.
                options={"maxiter": left, "maxcor": 20, "maxfun": 2 * left + 10},
            )
            left -= max(int(result.nit), 1)
            if left <= 0 or not best["j"] < before - 1e-9 * abs(before):
                break
        return best["x"], history
    pitch = geometry.min_pitch
    displacement = step if step is not None else 0.5 * pitch
    v, j, g = vertices, j0, g0
    for _ in range(iterations):
        norm = float(np.max(np.abs(g)))
        if norm == 0:
            break
        accepted = False
        for _ in range(8):
            s1 = displacement / norm
            candidates = []
            for s in (s1, 2 * s1):
                trial = v - s * g
                candidates.append((energy(trial), s, trial))
            j1, j2 = candidates[0][0][0], candidates[1][0][0]
            if np.isfinite(j1) and np.isfinite(j2):
                s_star = _cubic_minimum(j, -float(np.sum(g**2)), s1, j1, 2 * s1, j2)
                if s_star is not None and s_star > 0:
                    trial = v - s_star * g
                    candidates.append((energy(trial), s_star, trial))
            (jb, gb, _), sb, vb = min(candidates, key=lambda item: item[0][0])
            if jb < j:
                v, j, g = vb, jb, gb
                displacement = sb * norm
                accepted = True
                break
            displacement /= 4.0
        history.append(j)
        if not accepted:
            break
    return v, history


def _cubic_minimum(
    j0: float, slope: float, s1: float, j1: float, s2: float, j2: float
) -> float | None:
    """Return the positive minimiser of the cubic through the data (the thesis's Prop. 6)."""
    # h(s) = a s^3 + b s^2 + slope s + j0 through (s1, j1) and (s2, j2).
    matrix = np.array([[s1**3, s1**2], [s2**3, s2**2]])
    rhs = np.array([j1 - j0 - slope * s1, j2 - j0 - slope * s2])
    try:
        a, b = np.linalg.solve(matrix, rhs)
    except np.linalg.LinAlgError:
        return None
    if abs(a) < 1e-300:
        return -slope / (2 * b) if b > 0 else None
    disc = b * b - 3 * a * slope
    if disc < 0:
        return None
    return float((-b + np.sqrt(disc)) / (3 * a))


def single_threaded_blas() -> contextlib.AbstractContextManager:
    """Return a context in which BLAS runs on one thread (threadpoolctl).

    Every matrix here is tiny (L-BFGS-B's ``m x n`` updates, 3 x 3 frames): OpenBLAS's
    thread pool only adds hand-offs, and on a busy 2-core machine each hand-off waits
    for a core. Profiled on the planar prior: 3.2 ms per L-BFGS-B step with threads,
    0.05 ms without; the reconstruction's wall time drops by about 2.5x under load.
    """
    # threadpoolctl only limits the libraries already loaded: load scipy's own OpenBLAS
    # (L-BFGS-B's) first, or a fresh process (the CLI) keeps its threads.
    import scipy.linalg  # noqa: F401
    import scipy.optimize  # noqa: F401
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


def reconstruct(
    data: np.ndarray,
    geometry: Geometry,
    *,
    prior: str = "smooth",
    lam: float | None = None,
    iterations: int = 40,
    degree: int = 3,
    subdivisions: int = 2,
    method: str = "lbfgs",
    planar_options: dict | None = None,
) -> Reconstruction:
    """Reconstruct a closed polyhedron from parallel-beam projections (MAP, Chapter V).

    Parameters
    ----------
    data : (views, nu, nv) float
        The projections: chord lengths (``-log(I / I0)`` divided by the attenuation).
    geometry : Geometry
        The views.
    prior : {"smooth", "planar"}
        ``"smooth"``: the thesis's solid-angle prior; ``"planar"``: the smooth MAP, then
        the piecewise-planar prior (`facetize.tomography.planar`).
    lam : float, optional
        Weight of the solid-angle prior; by default ``default_lambda(data)``.
    iterations : int, default 40
        Descent iterations (per stage for ``"planar"``).
    degree, subdivisions : int
        Of the harmonic initialisation (`harmonic_surface`).
    method : {"lbfgs", "gradient"}
        See `descend`.
    planar_options : dict, optional
        Keyword arguments of `planar.planar_refine`, and ``smooth_iterations``: the
        iterations of the smooth MAP that starts the planar prior (default half of
        `iterations`).

    Returns
    -------
    Reconstruction
    """
    if prior not in ("smooth", "planar"):
        raise InputError(f"unknown prior {prior!r}; expected smooth or planar")
    with single_threaded_blas():
        return _reconstruct(
            data, geometry, prior, lam, iterations, degree, subdivisions, method, planar_options
        )


def _reconstruct(
    data: np.ndarray,
    geometry: Geometry,
    prior: str,
    lam: float | None,
    iterations: int,
    degree: int,
    subdivisions: int,
    method: str,
    planar_options: dict | None,
) -> Reconstruction:
    start = time.perf_counter()
    data = np.asarray(data, dtype=np.float64)
    if data.shape != geometry.shape:
        raise InputError(f"the data have shape {data.shape}, the geometry {geometry.shape}")
    if not np.all(np.isfinite(data)):
        raise InputError("the projections hold NaN or infinite values")
    weight = default_lambda(data) if lam is None else float(lam)
    frame = ellipsoid_of_projections(data, geometry)
    vertices, triangles, _ = harmonic_surface(
        data, geometry, degree=degree, subdivisions=subdivisions, ellipsoid=frame
    )
    initial = vertices.copy()
    options = {"iterations": iterations, "method": method, **(planar_options or {})}
    first = iterations
    if prior == "planar":  # the smooth MAP only has to show the faces to the segmentation
        first = int(options.pop("smooth_iterations", max(1, iterations // 2)))
    energy = map_energy(triangles, geometry, data, weight)
    vertices, history = descend(
        vertices, triangles, geometry, energy, iterations=first, method=method
    )
    planes = np.zeros((0, 4))
    if prior == "planar":
        from .planar import planar_refine

        vertices, planes, more = planar_refine(
            vertices, triangles, geometry, data, lam=weight, **options
        )
        history += more
    return Reconstruction(
        vertices, triangles, initial, history, prior, time.perf_counter() - start, planes
    )


def default_lambda(data: np.ndarray) -> float:
    """Return the default weight of the solid-angle prior: ``1e-3 ||d||^2``.

    Scaled with the data so that it means the same at any detector size or unit.
    """
    return 1e-3 * float(np.sum(np.asarray(data, dtype=np.float64) ** 2))
