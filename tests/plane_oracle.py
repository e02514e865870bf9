"""An exact, independent oracle for digital-plane recognition (pure Python fractions).

For a dominant axis z and normal ``(alpha, beta, 1)`` the thickness of a point set is the
convex, piecewise-linear ``W(alpha, beta) = max f - min f`` with
``f = alpha x + beta y + z`` (minus nothing for naive planes; the standard bound is
``t (|alpha| + |beta| + 1)``, so ``W - t (|alpha| + |beta|)`` is tested against ``t``).
Its minimum over the square ``[-1, 1]^2`` is reached at a vertex of the arrangement of
the breakpoint lines ``alpha dx + beta dy + dz = 0`` of every chord, the lines
``alpha = 0``, ``beta = 0`` and the square's sides; enumerating those vertices decides
recognition exactly. Exponential in nothing, but O(n^4) vertices: small sets only.
"""

from __future__ import annotations

from fractions import Fraction
from itertools import combinations

Point = tuple[int, int, int]


def _lines(points: list[Point]) -> set[tuple[int, int, int]]:
    """Lines u alpha + v beta = w (integers) where the thickness can bend."""
    lines = {(1, 0, 1), (1, 0, -1), (0, 1, 1), (0, 1, -1), (1, 0, 0), (0, 1, 0)}
    for p, q in combinations(set(points), 2):
        dx, dy, dz = p[0] - q[0], p[1] - q[1], p[2] - q[2]
        if dx or dy:
            lines.add((dx, dy, -dz))
    return lines


def _vertices(lines: set[tuple[int, int, int]]) -> set[tuple[Fraction, Fraction]]:
    found = set()
    for (a1, b1, c1), (a2, b2, c2) in combinations(lines, 2):
        det = a1 * b2 - a2 * b1
        if det == 0:
            continue
        alpha = Fraction(c1 * b2 - c2 * b1, det)
        beta = Fraction(a1 * c2 - a2 * c1, det)
        if abs(alpha) <= 1 and abs(beta) <= 1:
            found.add((alpha, beta))
    return found


def min_excess(points: list[Point], kind: str, thickness: Fraction) -> Fraction:
    """Return min over the square of (thickness of the set) - (allowed thickness), z-major."""
    best = None
    for alpha, beta in _vertices(_lines(points)):
        values = [alpha * x + beta * y + z for x, y, z in points]
        allowed = thickness * (abs(alpha) + abs(beta) + 1 if kind == "standard" else 1)
        excess = max(values) - min(values) - allowed
        best = excess if best is None else min(best, excess)
    assert best is not None
    return best


def permute(points: list[Point], axis: int) -> list[Point]:
    """Move coordinate `axis` last, so that it plays the role of z."""
    order = [a for a in range(3) if a != axis] + [axis]
    return [tuple(p[a] for a in order) for p in points]  # type: ignore[misc]


def is_digital_plane(
    points: list[Point], kind: str = "naive", thickness: Fraction = Fraction(1), axis=None
) -> bool:
    """Whether `points` lie in one digital plane of the kind and thickness (exact)."""
    axes = range(3) if axis is None else [axis]
    return any(min_excess(permute(points, a), kind, Fraction(thickness)) < 0 for a in axes)
