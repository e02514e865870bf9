"""Exact digital-plane recognition and lattice tools from the Rust core, for Python.

    >>> from facetize.core import NaivePlaneRecognizer
    >>> r = NaivePlaneRecognizer()
    >>> r.extend_many([[0, 0, 0], [1, 0, 0], [2, 0, 1], [0, 1, 0], [1, 1, 0], [2, 1, 1]])
    True
    >>> r.extend((3, 1, 5))
    False
    >>> len(r), r.plane(), r.bound()
    (6, (-1, 0, 2, 1), 2)

Points are integer triples; arrays are taken as (n, 3) int64 without a Python loop.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from fractions import Fraction
from typing import Literal, Optional, Union

import numpy as np

from . import _core
from .segment import ThicknessLike, parse_thickness

Algorithm = Literal["coba", "chord"]
AxisLike = Optional[Union[int, str]]
PointsLike = Union[np.ndarray, Sequence[Sequence[int]]]

#: Largest absolute coordinate the recognisers accept (exact answers guaranteed).
COORDINATE_LIMIT = 2**20
ALGORITHMS = ("coba", "chord")
_AXES = {"x": 0, "y": 1, "z": 2, 0: 0, 1: 1, 2: 2}


def _axis(axis: AxisLike) -> int | None:
    if axis is None:
        return None
    if isinstance(axis, bool) or axis not in _AXES:
        raise ValueError(f"axis must be None, 0, 1, 2, 'x', 'y' or 'z', got {axis!r}")
    return _AXES[axis]


def _thickness(thickness: ThicknessLike) -> tuple[int, int]:
    try:
        return parse_thickness(thickness)
    except ValueError as err:
        raise ValueError(str(err)) from None


def as_points(points: PointsLike) -> np.ndarray:
    """Return `points` as a C-contiguous (n, 3) int64 array, or raise ValueError.

    Floats are accepted only when they hold integers. An int64 C-contiguous array is
    returned as is (no copy, no pass over it): the core borrows it and checks in the same
    pass that every coordinate is within ``COORDINATE_LIMIT`` in absolute value.
    """
    array = np.asarray(points)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"points must be an (n, 3) array, got shape {array.shape}")
    if array.dtype.kind == "f":
        if not np.isfinite(array).all() or not (array == np.round(array)).all():
            raise ValueError("points must be integers; got non-integer or non-finite floats")
        if array.size and np.abs(array).max() > COORDINATE_LIMIT:
            raise ValueError(f"point coordinates must be within +-{COORDINATE_LIMIT} (2^20)")
    elif array.dtype.kind == "u" and array.size and array.max() > np.iinfo(np.int64).max:
        raise ValueError(f"point coordinates must be within +-{COORDINATE_LIMIT} (2^20)")
    elif array.dtype.kind not in "iub":
        raise ValueError(f"points must be integers, got dtype {array.dtype}")
    return np.ascontiguousarray(array, dtype=np.int64)


def _point(point: Iterable[int]) -> tuple[int, int, int]:
    return tuple(int(c) for c in as_points([list(point)])[0])  # type: ignore[return-value]


class _Recognizer:
    """Shared body of the naive and standard recognisers (see their docstrings)."""

    _kind = "naive"

    def __init__(
        self,
        axis: AxisLike = None,
        thickness: ThicknessLike = (1, 1),
        algorithm: Algorithm = "coba",
    ) -> None:
        if algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {ALGORITHMS}, got {algorithm!r}")
        p, q = _thickness(thickness)
        self.axis = _axis(axis)
        self.thickness = Fraction(p, q)
        self.algorithm = algorithm
        self._inner = _core.PlaneRecognizer(self._kind, self.axis, p, q, algorithm)

    def extend(self, point: Iterable[int]) -> bool:
        """Add `point` if the set stays a digital plane; on False nothing changed."""
        return self._inner.extend(*_point(point))

    def extend_many(self, points: PointsLike) -> bool:
        """Add all `points` ((n, 3) integers) or none of them."""
        return self._inner.extend_many(as_points(points))

    def is_extendable(self, point: Iterable[int]) -> bool:
        """Whether `extend(point)` would succeed; never changes the recogniser."""
        return self._inner.is_extendable(*_point(point))

    def plane(self) -> tuple[int, int, int, int] | None:
        """Return ``(a, b, c, mu)``, gcd-reduced, with every point in the plane, or None."""
        found = self._inner.plane()
        return None if found is None else tuple(found[:4])  # type: ignore[return-value]

    def bound(self) -> int | None:
        """Return the plane's bound: ``0 <= a x + b y + c z + mu < bound`` for every point."""
        found = self._inner.plane()
        return None if found is None else int(found[4])

    def preimage(self, axis: AxisLike = None) -> list[tuple[Fraction, Fraction]] | None:
        """Return the exact preimage for a dominant axis, as a convex polygon (naive planes).

        Parameters
        ----------
        axis : {None, 0, 1, 2, 'x', 'y', 'z'}
            The dominant axis; defaults to the recogniser's own.

        Returns
        -------
        list of (Fraction, Fraction) or None
            Counter-clockwise vertices ``(alpha, beta)`` of the closure of the set of
            normals ``(alpha, beta, 1)`` (the coefficients of the other two axes in
            increasing order, then 1 on `axis`) consistent with every point; None when no
            plane with that dominant axis holds the points.
        """
        chosen = self.axis if axis is None else _axis(axis)
        if chosen is None:
            raise ValueError("preimage needs a dominant axis: pass axis='x', 'y' or 'z'")
        vertices = self._inner.preimage(chosen)
        if vertices is None:
            return None
        return [(Fraction(a, d), Fraction(b, d)) for a, b, d in vertices]

    def simplest_normal(self) -> tuple[int, int, int] | None:
        """Return the consistent normal with the smallest dominant component (naive planes).

        This is the normal design-intent snapping uses: an axis-aligned face gives
        ``(0, 0, 1)``, a 45-degree chamfer ``(1, 0, 1)``.
        """
        found = self._inner.simplest_normal()
        if found is None:
            return None
        # A point set gives a normal up to sign: report the dominant component positive.
        sign = 1 if max(found, key=abs) > 0 else -1
        return tuple(sign * int(c) for c in found)  # type: ignore[return-value]

    def memory(self) -> dict[str, int]:
        """Return the bytes held by the state.

        Returns
        -------
        dict
            ``domain``: the search domains and the certificate, independent of the
            number of points (a few kB); ``points``: the stored points (24 bytes each,
            allocated capacity), which an incremental recogniser must keep to re-check
            them after a cut.
        """
        domain, points = self._inner.memory()
        return {"domain": domain, "points": points}

    def copy(self) -> _Recognizer:
        """Return an independent copy (cheap: the state is small)."""
        twin = object.__new__(type(self))
        twin.__dict__.update(self.__dict__)
        twin._inner = self._inner.copy()
        return twin

    def __len__(self) -> int:
        return len(self._inner)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(axis={self.axis}, thickness={self.thickness}, "
            f"algorithm={self.algorithm!r}, points={len(self)})"
        )


class NaivePlaneRecognizer(_Recognizer):
    """Incremental exact recogniser of naive digital planes.

    A naive plane ``(a, b, c, mu)`` holds the points with
    ``0 <= a x + b y + c z + mu < t * max(|a|, |b|, |c|)`` (``t`` the thickness).

    Parameters
    ----------
    axis : {None, 0, 1, 2, 'x', 'y', 'z'}
        Dominant axis of the normal, if known (None tries all three).
    thickness : (int, int) or int or str, default (1, 1)
        ``t`` as a multiple of the naive thickness.
    algorithm : {'coba', 'chord'}
        COBA (centre-of-gravity cuts) or the chords algorithm; both are exact.
    """

    _kind = "naive"


class StandardPlaneRecognizer(_Recognizer):
    """Incremental exact recogniser of standard digital planes (bound ``|a| + |b| + |c|``).

    Parameters are those of `NaivePlaneRecognizer`.
    """

    _kind = "standard"


def is_digital_plane(
    points: PointsLike,
    kind: Literal["naive", "standard"] = "naive",
    thickness: ThicknessLike = (1, 1),
    axis: AxisLike = None,
) -> bool:
    """Whether `points` ((n, 3) integers) are a piece of one digital plane.

    Examples
    --------
    >>> square = [[0, 0, 0], [1, 0, 0], [2, 0, 1], [0, 1, 0], [1, 1, 0], [2, 1, 1]]
    >>> is_digital_plane(square)
    True
    >>> is_digital_plane(square + [[3, 1, 5]])
    False
    """
    if kind not in ("naive", "standard"):
        raise ValueError(f"kind must be 'naive' or 'standard', got {kind!r}")
    p, q = _thickness(thickness)
    return _core.is_digital_plane(as_points(points), kind, _axis(axis), p, q)


def best_rational(x: float | Fraction, max_den: int) -> Fraction:
    """Return the fraction closest to `x` with denominator at most `max_den` (exact).

    Ties go to the smaller denominator, then to the lower value.

    Examples
    --------
    >>> best_rational(Fraction(779, 207), 80)
    Fraction(143, 38)
    """
    if isinstance(max_den, bool) or not isinstance(max_den, (int, np.integer)) or max_den < 1:
        raise ValueError(f"max_den must be a positive integer, got {max_den!r}")
    value = Fraction(x)
    num, den = _core.best_rational(value.numerator, value.denominator, int(max_den))
    return Fraction(num, den)


def lattice_width(points: PointsLike) -> int:
    """Return the lattice width of the points: min over integer directions of max - min.

    Examples
    --------
    >>> lattice_width([[0, 0, 0], [3, 0, 0], [0, 3, 0], [0, 0, 3]])
    3
    """
    return int(_core.lattice_width(as_points(points))[0])
