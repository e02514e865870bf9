"""Minkowski's problem: the convex polyhedron with given face normals and areas.

With ``P(h) = {x : N x <= h}``, ``V(h)`` its volume and ``S(h) = grad V`` its face areas,
the polyhedron sought is homothetic to the maximiser of ``V(h)^(1/3)`` subject to
``<a, h> = 1`` (Lemordant, Pham Dinh & Zouaki, M2AN 1993; see
``../shared/notes/seed-egi.md``). Two independent solvers:

- ``"newton"`` (the paper's method): Newton steps on ``g = V^(1/3)`` with the explicit
  Hessian ``H_ij = L_ij / sin(theta_ij)``, restricted to ``<a, d> = 0`` and to the
  complement of the translations (``N^T d = 0``), solved as one sparse KKT system; faces
  that do not exist get the curvature ``-kappa`` (so that their support value is lowered
  until they appear) and their support value is tightened to the polytope's; the line
  search keeps ``h > 0`` and every step is re-centred on the centroid.
- ``"convex"``: the equivalent unconstrained convex problem
  ``min <a, h> / A - log V(h)`` (Lagrangian of ``min <a, h>`` s.t. ``V(h) >= 1``; ``log V``
  is concave by Brunn-Minkowski), solved by ``scipy.optimize.minimize`` (L-BFGS-B) with
  the gradient ``a / A - S(h) / V(h)`` only: no Hessian, no face bookkeeping.

Both end with the final scaling ``h <- sqrt(A / sum S(h)) h``, so that the areas are the
given ones.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import scipy.sparse as sparse
from scipy.optimize import linprog, minimize, root
from scipy.sparse.linalg import spsolve

from ..errors import InputError
from ..types import FacetModel
from .model import Egi
from .polytope import SupportPolytope, facet_model, support_polytope

Method = Literal["newton", "convex"]
METHODS = ("newton", "convex")
#: Halvings of a Newton step tried before a step that loses faces is accepted anyway.
KEEP_FACES_HALVINGS = 6


@dataclass(frozen=True)
class Reconstruction:
    """How a reconstruction went.

    Attributes
    ----------
    method : str
        ``"newton"`` or ``"convex"``.
    converged : bool
        Whether the area residual is within 1000 times the tolerance (rounding stops
        the last digits) with every face present.
    iterations : int
        Newton steps, or L-BFGS-B iterations.
    evaluations : int
        Polytopes built (``support_polytope`` calls).
    area_residual : float
        ``max_i |S_i - a_i| / max_i a_i`` of the result.
    support : (k,) float64
        The support vector ``h`` of the result (its centroid at the origin).
    vanished : list of int
        EGI indices whose face does not exist in the result (or shrank below the vertex
        merging tolerance).
    volume : float
        The volume of the result.
    seconds : float
        Wall time.
    history : list of dict
        Per iteration: ``faces`` present, ``residual``, ``step`` (Newton only).
    """

    method: str
    converged: bool
    iterations: int
    evaluations: int
    area_residual: float
    support: np.ndarray
    vanished: list
    volume: float
    seconds: float
    history: list = field(default_factory=list, repr=False)

    def to_dict(self) -> dict:
        """Return the report as JSON-ready plain types (without the history)."""
        return {
            "method": self.method,
            "converged": self.converged,
            "iterations": self.iterations,
            "evaluations": self.evaluations,
            "area_residual": self.area_residual,
            "vanished": list(self.vanished),
            "volume": self.volume,
            "seconds": round(self.seconds, 4),
        }


@dataclass(frozen=True)
class ConvexPolyhedron(FacetModel):
    """A `FacetModel` rebuilt from an EGI, with the report of its reconstruction.

    ``segments[f]`` is the EGI index (normal) of face ``f``.
    """

    reconstruction: Reconstruction | None = None


def reconstruct(
    egi: Egi,
    *,
    method: Method = "newton",
    tolerance: float = 1e-12,
    max_iterations: int | None = None,
    merge_tolerance: float = 1e-9,
) -> ConvexPolyhedron:
    """Rebuild the convex polyhedron whose faces have the EGI's normals and areas.

    Parameters
    ----------
    egi : Egi
        Normals and (closed) areas.
    method : {"newton", "convex"}
        The solver (see the module): Newton on ``V^(1/3)`` with the explicit Hessian, or
        L-BFGS-B on the convex formulation.
    tolerance : float
        Stop when ``max |S_i - alpha a_i| / max(alpha a)`` is below it (``alpha`` the best
        scale) and every face is present.
    max_iterations : int, optional
        Default 200 for Newton, 20000 for the convex method.
    merge_tolerance : float
        Vertices of the result closer than this times the diameter are merged (a vertex
        where more than three faces meet is found as several close ones).

    Returns
    -------
    ConvexPolyhedron
        A convex `FacetModel` centred on its centroid, one face per normal whose face
        does not vanish; ``.reconstruction`` says how it went (``vanished``,
        ``converged``, ``area_residual``, ...). A face with a positive area never vanishes
        at the exact solution, so ``vanished`` is empty unless it did not converge or a
        face is below the merging tolerance.

    Raises
    ------
    InputError
        For an unknown method.
    """
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}")
    start = time.perf_counter()
    target = egi.areas / egi.total_area()
    solver = _newton if method == "newton" else _convex
    limit = (
        max_iterations if max_iterations is not None else (200 if method == "newton" else 20000)
    )
    support, iterations, evaluations, history = solver(egi.normals, target, tolerance, limit)
    polytope = support_polytope(egi.normals, support)
    # The final scaling: areas grow as the square of the size.
    scale = np.sqrt(egi.total_area() / polytope.areas.sum())
    polytope = support_polytope(egi.normals, scale * (support - egi.normals @ polytope.centroid))
    residual = float(np.abs(polytope.areas - egi.areas).max() / egi.areas.max())
    model, vanished = facet_model(polytope, tolerance=merge_tolerance)
    report = Reconstruction(
        method=method,
        converged=bool(
            _residual(polytope.areas, target)[0] <= 1e3 * tolerance and not len(vanished)
        ),
        iterations=iterations,
        evaluations=evaluations + 2,
        area_residual=residual,
        support=polytope.support,
        vanished=[int(n) for n in vanished],
        volume=polytope.volume,
        seconds=time.perf_counter() - start,
        history=history,
    )
    return ConvexPolyhedron(
        model.vertices, model.faces, model.planes, model.segments, reconstruction=report
    )


def _residual(areas: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """Return ``(residual, alpha)``: the relative area error after the best scale ``alpha``."""
    alpha = float(areas @ target / (target @ target))
    return float(np.abs(areas - alpha * target).max() / (alpha * target.max())), alpha


def _recentred(normals: np.ndarray, support: np.ndarray) -> SupportPolytope:
    """Build ``P(h)`` and translate it onto its centroid (``h <- h - N c``)."""
    polytope = support_polytope(normals, support)
    return support_polytope(normals, support - normals @ polytope.centroid)


# --------------------------------------------------------------------------- Newton


def _newton(
    normals: np.ndarray, target: np.ndarray, tolerance: float, limit: int
) -> tuple[np.ndarray, int, int, list]:
    """Maximise ``V(h)^(1/3)`` on ``<target, h> = 1``.

    Returns ``h``, the iterations, the polytopes built and the history.
    """
    k = len(normals)
    constraints = np.column_stack([target, normals])  # <a, d> = 0 and N^T d = 0
    gram = constraints.T @ constraints
    polytope = _recentred(normals, np.ones(k) / target.sum())
    evaluations, history = 2, []
    iteration = 0
    best: tuple[float, SupportPolytope] | None = None
    for iteration in range(1, limit + 1):
        areas, support = polytope.areas, polytope.support
        missing = ~polytope.present | (areas <= 1e-14 * areas.max())
        residual = _residual(areas, target)[0]
        history.append({"faces": int(k - missing.sum()), "residual": residual})
        if residual <= tolerance and not missing.any():
            iteration -= 1
            break
        if not missing.any() and (best is None or residual < best[0]):
            best = (residual, polytope)
        direction = _newton_direction(polytope, missing, constraints)
        # Near the solution the slope is at rounding level: keep the Newton step there.
        if direction is None or (areas @ direction <= 0 and residual > 1e-6):
            # Not an ascent direction: the projected gradient instead.
            direction = areas - constraints @ np.linalg.solve(gram, constraints.T @ areas)
            direction *= np.linalg.norm(support) / max(np.linalg.norm(direction), 1e-300)
        history[-1]["step"] = float(np.linalg.norm(direction) / np.linalg.norm(support))
        polytope, built = _line_search(polytope, direction)
        evaluations += built
        polytope = _tightened(polytope, target)
        evaluations += 2
    if best is not None and best[0] < _residual(polytope.areas, target)[0]:
        polytope = best[1]
    return polytope.support, iteration, evaluations, history


def _newton_direction(
    polytope: SupportPolytope, missing: np.ndarray, constraints: np.ndarray
) -> np.ndarray | None:
    """Solve the Newton model of ``g = V^(1/3)`` on ``C^T d = 0`` as one sparse KKT system.

    Up to the positive factor ``V^(-2/3) / 3``, ``grad g = S`` and
    ``hess g = H - (2 / 3) S S^T / V``. The rank-one term enters through an extra unknown
    ``mu = S^T d``, so the matrix stays sparse and symmetric::

        [ H - kappa D   C   -beta S ] [ d      ]   [ -S ]
        [ C^T           0    0      ] [ lambda ] = [  0 ]
        [ -beta S^T     0    beta   ] [ mu     ]   [  0 ]

    with ``beta = 2 / (3 V)`` and ``D`` the missing faces' diagonal.
    """
    k = len(polytope.normals)
    hessian = polytope.hessian()
    present = ~missing
    kappa = float(np.abs(hessian.diagonal()[present]).mean()) if present.any() else 1.0
    hessian = hessian + sparse.diags(np.where(missing, -kappa, 0.0))
    beta = 2.0 / (3.0 * polytope.volume)
    areas = polytope.areas[:, None]
    matrix = sparse.bmat(
        [
            [hessian, sparse.csr_matrix(constraints), sparse.csr_matrix(-beta * areas)],
            [sparse.csr_matrix(constraints.T), None, None],
            [sparse.csr_matrix(-beta * areas.T), None, sparse.csr_matrix([[beta]])],
        ],
        format="csc",
    )
    rhs = np.concatenate([-polytope.areas, np.zeros(constraints.shape[1] + 1)])
    with np.errstate(all="ignore"):
        solution = spsolve(matrix, rhs)
    direction = solution[:k]
    if not np.isfinite(direction).all():
        return None
    return direction


def _line_search(polytope: SupportPolytope, direction: np.ndarray) -> tuple[SupportPolytope, int]:
    """Step along `direction` keeping ``h > 0`` (the origin inside); Armijo on ``V^(1/3)``."""
    support, normals = polytope.support, polytope.normals
    falling = direction < 0
    limit = float((support[falling] / -direction[falling]).min()) if falling.any() else np.inf
    step = min(1.0, 0.9 * limit)
    slope = polytope.areas @ direction / (3.0 * polytope.volume ** (2.0 / 3.0))
    value = polytope.volume ** (1.0 / 3.0)
    tiny = np.linalg.norm(direction) <= 1e-6 * np.linalg.norm(support) or slope <= 0
    built = 0
    faces = int(polytope.present.sum())
    for halving in range(60):
        candidate = support_polytope(normals, support + step * direction)
        built += 1
        gain = candidate.volume ** (1.0 / 3.0) - value
        # A step that makes present faces vanish is shortened first (a barrier on the
        # faces: otherwise Newton oscillates between face sets with tiny steps).
        keeps = int(candidate.present.sum()) >= faces or halving >= KEEP_FACES_HALVINGS
        if tiny or (keeps and gain >= 1e-4 * step * slope):
            return candidate, built
        step /= 2.0
    return candidate, built


def _tightened(polytope: SupportPolytope, target: np.ndarray) -> SupportPolytope:
    """Re-centre; lower absent faces' support values to the polytope's; renormalise.

    Tightening leaves ``P`` unchanged and, after the renormalisation ``<a, h> = 1``,
    never lowers ``V``; an absent face then touches ``P`` and the next step brings it in.
    """
    normals = polytope.normals
    support = polytope.support - normals @ polytope.centroid
    absent = np.flatnonzero(~polytope.present)
    if len(absent):
        reach = polytope.support_of(absent) - normals[absent] @ polytope.centroid
        support[absent] = np.minimum(support[absent], reach + 1e-12 * support.max())
    support /= support @ target
    return support_polytope(normals, support)


# --------------------------------------------------------------------------- convex


def _convex(
    normals: np.ndarray, target: np.ndarray, tolerance: float, limit: int
) -> tuple[np.ndarray, int, int, list]:
    """Minimise ``<a, h> - log V(h)`` (``sum a = 1``) with L-BFGS-B; ``S = V a`` at the optimum."""
    k = len(normals)
    counter = {"builds": 0}
    history: list = []

    def objective(support: np.ndarray) -> tuple[float, np.ndarray]:
        polytope = _polytope_anywhere(normals, support)
        counter["builds"] += 1
        if polytope is None:
            return 1e30, target.copy()
        gradient = target - polytope.areas / polytope.volume
        return float(target @ support - np.log(polytope.volume)), gradient

    def record(support: np.ndarray) -> None:
        history.append({"evaluations": counter["builds"]})

    start = np.full(k, 3.0)  # <a, h> = 3 at the optimum
    result = minimize(
        objective,
        start,
        jac=True,
        method="L-BFGS-B",
        callback=record,
        options={
            "maxiter": limit,
            "maxfun": 4 * limit,
            "ftol": 1e-15,
            "gtol": tolerance / k,
            "maxcor": 30,
        },
    )
    support, iterations = result.x, int(result.nit)
    polytope = _polytope_anywhere(normals, support)
    if polytope is None:
        raise InputError("the convex solver left the domain (no polytope): " + result.message)
    if _residual(polytope.areas, target)[0] > tolerance:
        # Polish: F is flat to second order at its minimum, so its values cannot resolve
        # the last digits; solve the optimality condition S(h) / V(h) = a directly, by
        # Jacobian-free Newton-Krylov (finite differences of the residual).
        def optimality(support: np.ndarray) -> np.ndarray:
            polytope = _polytope_anywhere(normals, support)
            counter["builds"] += 1
            if polytope is None:
                return np.full(k, 1e3)
            return polytope.areas / polytope.volume - target

        try:
            polished = root(
                optimality,
                polytope.support,
                method="krylov",
                options={"fatol": tolerance * target.max() / 3, "maxiter": 100},
            )
            candidate = _polytope_anywhere(normals, polished.x)
        except (ValueError, np.linalg.LinAlgError):
            candidate = None
        if candidate is not None:
            polytope = candidate
            iterations += int(getattr(polished, "nit", 0))
    support = polytope.support - normals @ polytope.centroid
    return support, iterations, counter["builds"] + 1, history


def _polytope_anywhere(normals: np.ndarray, support: np.ndarray) -> SupportPolytope | None:
    """Build ``P(h)`` for any ``h``: translate an interior point to the origin first.

    Returns None when ``P(h)`` has no interior.
    """
    if (support > 1e-9 * np.abs(support).max()).all():
        return support_polytope(normals, support)
    # Chebyshev centre: max r subject to N x + r <= h.
    k = len(normals)
    result = linprog(
        np.array([0.0, 0.0, 0.0, -1.0]),
        A_ub=np.column_stack([normals, np.ones(k)]),
        b_ub=support,
        bounds=[(None, None)] * 3 + [(None, None)],
        method="highs",
    )
    if result.status != 0 or result.x[3] <= 1e-12 * np.abs(support).max():
        return None
    centre = result.x[:3]
    return support_polytope(normals, support - normals @ centre)


def convex_proxy(facets: FacetModel, *, method: Method = "newton") -> ConvexPolyhedron:
    """Return the convex polyhedron with the EGI of a closed model, placed on its centroid.

    Parameters
    ----------
    facets : FacetModel
        A watertight model (convex or not): its faces' area vectors, parallel ones
        merged, are the EGI (`egi_of`).
    method : {"newton", "convex"}
        The solver of `reconstruct`.

    Returns
    -------
    ConvexPolyhedron
        Its centroid is the centroid of `facets`.
    """
    from .model import egi_of

    polyhedron = reconstruct(egi_of(facets), method=method)
    shift = _centroid(facets) - _centroid(polyhedron)
    planes = polyhedron.planes.copy()
    planes[:, 3] -= planes[:, :3] @ shift
    return ConvexPolyhedron(
        polyhedron.vertices + shift,
        polyhedron.faces,
        planes,
        polyhedron.segments,
        reconstruction=polyhedron.reconstruction,
    )


def _centroid(facets: FacetModel) -> np.ndarray:
    """Return the centre of mass of a closed model (fan tetrahedra from the origin)."""
    moment, volume = np.zeros(3), 0.0
    for face in facets.faces:
        for loop in face:
            p = facets.vertices[loop]
            a, b, c = p[0], p[1:-1], p[2:]
            v = np.einsum("ij,ij->i", np.cross(b, c), np.broadcast_to(a, b.shape)) / 6.0
            moment += (v[:, None] * (a + b + c)).sum(axis=0) / 4.0
            volume += v.sum()
    return moment / volume
