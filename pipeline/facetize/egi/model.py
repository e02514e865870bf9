"""The extended Gaussian image (EGI) of a convex polyhedron: unit normals and face areas."""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import ConvexHull, QhullError

from ..errors import InputError
from ..types import FacetModel, area_vector

#: Closure residuals ``|sum a_i n_i| / sum a_i`` up to this are rounding: closed silently.
CLOSURE_ROUNDING = 1e-9
#: Closure residuals above this are refused; between the two a warning is given.
MAX_CLOSURE_ERROR = 0.05
#: Normals closer than this angle (radians) are duplicates.
DUPLICATE_ANGLE = 1e-6


class ClosureWarning(UserWarning):
    """The areas did not close (``sum a_i n_i != 0``) and were corrected."""


class Egi:
    """An extended Gaussian image: the outward unit normals and areas of a polyhedron's faces.

    The data are checked and closed once, when the image is made: by Minkowski's theorem
    they then determine one convex polyhedron, up to translation (see `reconstruct`).

    Parameters
    ----------
    normals : (k, 3) array_like
        Outward face normals, of any non-zero length (they are normalised).
    areas : (k,) array_like
        Positive, finite face areas.
    merge_duplicates : bool, default False
        Sum the areas of normals that point the same way (within `DUPLICATE_ANGLE`)
        instead of refusing them.
    closure_tolerance : float, default `MAX_CLOSURE_ERROR`
        The largest closure residual ``|sum a_i n_i| / sum a_i`` accepted. Above
        `CLOSURE_ROUNDING` the areas are replaced by the least-squares-closest areas
        that close, with a `ClosureWarning`.

    Attributes
    ----------
    normals : (k, 3) float64
        Unit normals, read-only.
    areas : (k,) float64
        Areas that close exactly (to rounding), read-only.
    closure_error : float
        The closure residual of the given data, relative to the total area.
    area_correction : float
        The largest change made to an area by the closure, relative to that area.
    rows : list of list of int
        The input rows behind each normal (several when duplicates were merged).

    Raises
    ------
    InputError
        Wrong shapes, NaN or infinite values, a zero normal, an area that is not positive,
        fewer than 4 normals, duplicate normals (without `merge_duplicates`), normals all
        in one closed half-space, or a closure residual above `closure_tolerance` (or one
        whose correction would make an area non-positive).

    Examples
    --------
    >>> egi = Egi([[1, 0, 0], [-1, 0, 0], [0, 2, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]],
    ...           [6, 6, 3, 3, 2, 2])
    >>> len(egi), egi.total_area()
    (6, 22.0)
    """

    def __init__(
        self,
        normals: ArrayLike,
        areas: ArrayLike,
        *,
        merge_duplicates: bool = False,
        closure_tolerance: float = MAX_CLOSURE_ERROR,
    ) -> None:
        normals, areas = _checked(normals, areas)
        normals, areas, rows = _merged(normals, areas, merge_duplicates)
        if len(normals) < 4:
            raise InputError(
                f"an EGI needs at least 4 distinct normals to bound a polyhedron, "
                f"got {len(normals)}"
            )
        _check_spanning(normals)
        self.closure_error = float(np.linalg.norm(areas @ normals) / areas.sum())
        closed = _closed(normals, areas, self.closure_error, closure_tolerance)
        self.area_correction = float((np.abs(closed - areas) / areas).max())
        normals.setflags(write=False)
        closed.setflags(write=False)
        self.normals, self.areas, self.rows = normals, closed, rows

    @classmethod
    def from_area_vectors(cls, vectors: ArrayLike, **options: object) -> Egi:
        """Make an EGI from area vectors ``a_i n_i`` (k, 3): areas are their lengths."""
        vectors = np.asarray(vectors, dtype=np.float64)
        if vectors.ndim != 2 or vectors.shape[1] != 3:
            raise InputError(f"area vectors must be (k, 3), got shape {vectors.shape}")
        return cls(vectors, np.linalg.norm(vectors, axis=1), **options)  # type: ignore[arg-type]

    def __len__(self) -> int:
        return len(self.normals)

    def __repr__(self) -> str:
        return (
            f"Egi({len(self)} normals, total area {self.total_area():.6g}, "
            f"closure error {self.closure_error:.2g})"
        )

    def total_area(self) -> float:
        """Return the sum of the areas."""
        return float(self.areas.sum())

    def area_vectors(self) -> np.ndarray:
        """Return the (k, 3) area vectors ``a_i n_i``."""
        return self.normals * self.areas[:, None]


def _checked(normals: ArrayLike, areas: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Return unit normals and areas as float64 arrays, or raise `InputError`."""
    try:
        normals = np.array(normals, dtype=np.float64)
        areas = np.array(areas, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise InputError(f"normals and areas must be numbers: {err}") from None
    if normals.ndim != 2 or normals.shape[1] != 3:
        raise InputError(f"normals must be (k, 3), got shape {normals.shape}")
    if areas.shape != (len(normals),):
        raise InputError(f"areas must be ({len(normals)},), one per normal, got {areas.shape}")
    bad = ~np.isfinite(normals).all(axis=1)
    if bad.any():
        raise InputError(f"normal {int(np.flatnonzero(bad)[0])} has a NaN or infinite value")
    bad = ~np.isfinite(areas)
    if bad.any():
        index = int(np.flatnonzero(bad)[0])
        raise InputError(f"area {index} is {areas[index]}: areas must be finite")
    bad = areas <= 0
    if bad.any():
        index = int(np.flatnonzero(bad)[0])
        raise InputError(f"area {index} is {areas[index]:g}: every face needs a positive area")
    lengths = np.linalg.norm(normals, axis=1)
    bad = lengths <= 1e-300
    if bad.any():
        raise InputError(f"normal {int(np.flatnonzero(bad)[0])} is zero: it has no direction")
    return normals / lengths[:, None], areas


def _merged(
    normals: np.ndarray, areas: np.ndarray, merge: bool
) -> tuple[np.ndarray, np.ndarray, list[list[int]]]:
    """Group normals within `DUPLICATE_ANGLE`; sum their areas or refuse them."""
    from scipy.spatial import cKDTree

    radius = 2.0 * np.sin(DUPLICATE_ANGLE / 2.0)
    pairs = cKDTree(normals).query_pairs(radius, output_type="ndarray")
    if len(pairs) == 0:
        return normals, areas, [[n] for n in range(len(normals))]
    if not merge:
        i, j = (int(n) for n in pairs[np.lexsort(pairs.T[::-1])][0])
        raise InputError(
            f"normals {i} and {j} are the same direction {np.round(normals[i], 9).tolist()}: "
            "give each direction once, or merge them (merge_duplicates=True, "
            "--merge-duplicates)"
        )
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    k = len(normals)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), (k, k))
    count, label = connected_components(graph, directed=False)
    order = np.unique(label, return_index=True)[1]  # keep the input order of first rows
    renumber = np.empty(count, dtype=np.int64)
    renumber[label[np.sort(order)]] = np.arange(count)
    label = renumber[label]
    vectors = np.zeros((count, 3))
    np.add.at(vectors, label, normals * areas[:, None])
    summed = np.bincount(label, weights=areas, minlength=count)
    merged = vectors / np.linalg.norm(vectors, axis=1)[:, None]
    rows: list[list[int]] = [[] for _ in range(count)]
    for n, group in enumerate(label.tolist()):
        rows[group].append(n)
    return merged, summed, rows


def _check_spanning(normals: np.ndarray) -> None:
    """Refuse normals that lie in one closed half-space (no bounded polyhedron has them).

    They positively span space iff the origin is strictly inside their convex hull.
    """
    try:
        hull = ConvexHull(normals)
    except QhullError:
        hull = None
    if hull is not None:
        offsets = hull.equations[:, 3]
        worst = int(np.argmax(offsets))
        if offsets[worst] < -1e-9:
            return
        direction = hull.equations[worst, :3]
    else:
        direction = np.linalg.svd(normals)[2][-1]
        if (normals @ direction).sum() > 0:
            direction = -direction
    raise InputError(
        "the normals all lie in one closed half-space (n . u <= 0 for u = "
        f"{np.round(direction, 6).tolist()}): no bounded polyhedron has these faces"
    )


def _closed(normals: np.ndarray, areas: np.ndarray, error: float, tolerance: float) -> np.ndarray:
    """Return the least-squares-closest areas with ``sum a_i n_i = 0``, or raise."""
    if error > tolerance:
        raise InputError(
            f"the areas do not close: |sum a_i n_i| is {error:.3g} of the total area "
            f"(at most {tolerance:g} is accepted); the faces of a closed polyhedron "
            "must balance (check for missing faces, flipped normals or wrong areas)"
        )
    # min |a - areas|^2 subject to N^T a = 0: a = areas - N (N^T N)^-1 N^T areas.
    closed = areas - normals @ np.linalg.solve(normals.T @ normals, normals.T @ areas)
    if (closed <= 0).any():
        index = int(np.flatnonzero(closed <= 0)[0])
        raise InputError(
            f"the areas do not close (residual {error:.3g} of the total area), and the "
            f"closest areas that do would make area {index} non-positive"
        )
    if error > CLOSURE_ROUNDING:
        change = float((np.abs(closed - areas) / areas).max())
        warnings.warn(
            f"the areas do not close: |sum a_i n_i| is {error:.3g} of the total area; "
            f"using the closest areas that do (largest change {100 * change:.3g} %)",
            ClosureWarning,
            stacklevel=3,
        )
    return closed


def egi_of(facets: FacetModel, *, closure_tolerance: float = MAX_CLOSURE_ERROR) -> Egi:
    """Return the EGI of a closed facet model: one area vector per face, parallel ones merged.

    The area vector of a face (outer loop minus holes, Newell's method) is its area times
    its outward unit normal; faces with the same normal (coplanar or parallel, within
    `DUPLICATE_ANGLE`) are merged by summing their areas, so the image of a non-convex
    part is that of the convex polyhedron with the same normals and areas.

    Parameters
    ----------
    facets : FacetModel
        A watertight, outward oriented model.
    closure_tolerance : float
        See `Egi`. A closed model closes to rounding.

    Returns
    -------
    Egi
        ``rows`` name the faces behind each normal.

    Raises
    ------
    InputError
        When the model is not watertight or its faces do not bound a polyhedron.
    """
    if len(facets) == 0 or not facets.is_watertight():
        raise InputError("the EGI needs a closed (watertight) facet model")
    vectors = np.array(
        [sum(area_vector(facets.vertices[loop]) for loop in face) for face in facets.faces]
    ).reshape(-1, 3)
    lengths = np.linalg.norm(vectors, axis=1)
    keep = np.flatnonzero(lengths > 1e-12 * lengths.max())
    egi = Egi(
        vectors[keep], lengths[keep], merge_duplicates=True, closure_tolerance=closure_tolerance
    )
    egi.rows = [[int(keep[n]) for n in rows] for rows in egi.rows]
    return egi
