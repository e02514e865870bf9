"""facetize.core: the exact recognisers and lattice tools, against independent oracles."""

from __future__ import annotations

import itertools
import random
from fractions import Fraction

import numpy as np
import pytest
from plane_oracle import is_digital_plane as oracle

from facetize.core import (
    COORDINATE_LIMIT,
    NaivePlaneRecognizer,
    StandardPlaneRecognizer,
    best_rational,
    is_digital_plane,
    lattice_width,
)

ALGORITHMS = ["coba", "chord"]


def naive_plane_patch(rng: random.Random, size: int, axis: int = 2) -> np.ndarray:
    """Points of a random naive plane over a size x size patch, dominant `axis`."""
    c = rng.randint(1, 3 * size)
    a, b = rng.randint(-c, c), rng.randint(-c, c)
    mu = rng.randint(-c * size, c * size)
    points = []
    for x in range(size):
        for y in range(size):
            z = -((a * x + b * y + mu) // c)  # 0 <= a x + b y + c z + mu < c
            p = [x, y]
            p.insert(axis, z)
            points.append(p)
    return np.array(points, dtype=np.int64)


def small_random_set(rng: random.Random) -> list[tuple[int, int, int]]:
    n = rng.randint(1, 6)
    if rng.random() < 0.5:
        patch = naive_plane_patch(rng, 3, rng.randrange(3)).tolist()
        rng.shuffle(patch)
        chosen = patch[:n]
        if rng.random() < 0.5:
            k = rng.randrange(len(chosen))
            chosen[k][rng.randrange(3)] += rng.choice([-1, 1])
        return [tuple(p) for p in chosen]
    return [tuple(rng.randint(-2, 2) for _ in range(3)) for _ in range(n)]


@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize(
    ("kind", "thickness"), [("naive", 1), ("naive", Fraction(3, 2)), ("standard", 1)]
)
def test_agrees_with_the_exact_oracle(algorithm: str, kind: str, thickness: Fraction) -> None:
    rng = random.Random(f"{algorithm}{kind}{thickness}")
    cls = NaivePlaneRecognizer if kind == "naive" else StandardPlaneRecognizer
    for _ in range(400):
        points = small_random_set(rng)
        expected = oracle(points, kind, Fraction(thickness))
        assert is_digital_plane(points, kind, thickness) == expected, points
        recognizer = cls(thickness=thickness, algorithm=algorithm)
        incremental = all(recognizer.extend(p) for p in points)
        assert incremental == expected, points


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_planes_are_accepted_and_bounds_hold(algorithm: str) -> None:
    rng = random.Random(7)
    for axis in range(3):
        points = naive_plane_patch(rng, 30, axis)
        points = points[np.random.default_rng(axis).permutation(len(points))]
        recognizer = NaivePlaneRecognizer(algorithm=algorithm)
        assert recognizer.extend_many(points)
        a, b, c, mu = recognizer.plane()
        values = points @ np.array([a, b, c]) + mu
        assert values.min() >= 0 and values.max() < recognizer.bound()
        assert recognizer.bound() == max(abs(a), abs(b), abs(c))
        # One point moved off by 2 along the dominant axis: refused, state unchanged.
        moved = points[0].copy()
        moved[axis] += 2
        before = (len(recognizer), recognizer.plane())
        assert not recognizer.extend(moved)
        assert (len(recognizer), recognizer.plane()) == before
        assert not is_digital_plane(np.vstack([points, [moved]]))


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_axis_fixture_p12(algorithm: str) -> None:
    points = [(0, 0, -2), (0, 1, -2), (1, 0, -1), (1, 1, 0)]
    assert not NaivePlaneRecognizer(axis="z", algorithm=algorithm).extend_many(points)
    assert NaivePlaneRecognizer(algorithm=algorithm).extend_many(points)


def test_coba_and_chord_agree_on_larger_sets() -> None:
    rng = random.Random(11)
    for _ in range(60):
        points = naive_plane_patch(rng, rng.randint(2, 12), rng.randrange(3))
        if rng.random() < 0.5:
            points[rng.randrange(len(points)), rng.randrange(3)] += rng.choice([-1, 1, 2])
        answers = {a: NaivePlaneRecognizer(algorithm=a).extend_many(points) for a in ALGORITHMS}
        assert answers["coba"] == answers["chord"]


def test_copy_is_independent() -> None:
    recognizer = NaivePlaneRecognizer()
    recognizer.extend_many([[0, 0, 0], [1, 0, 0]])
    twin = recognizer.copy()
    assert twin.extend((2, 0, 1)) and len(twin) == 3 and len(recognizer) == 2


def test_far_coordinates_are_exact() -> None:
    rng = random.Random(3)
    points = naive_plane_patch(rng, 20) + COORDINATE_LIMIT - 40
    assert is_digital_plane(points)


def sparse_plane_over_the_full_range(rng: random.Random, n: int) -> list[list[int]]:
    """`n` points of a random naive z-major plane, x and y anywhere in +-2^20."""
    limit = COORDINATE_LIMIT
    c = rng.randint(1, 5000)
    a, b = rng.randint(-c, c) // 2, rng.randint(-c, c) // 2  # keeps |z| <= 2^20
    points = []
    for _ in range(n):
        x, y = rng.randint(-limit, limit), rng.randint(-limit, limit)
        if rng.random() < 0.3:  # corners of the range too
            x, y = rng.choice([-limit, limit]), rng.choice([-limit, limit])
        points.append([x, y, -((a * x + b * y) // c)])
    return points


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_full_coordinate_range_against_the_oracle(algorithm: str) -> None:
    # Sets spanning the whole +-2^20 range (COBA's search grid then needs its 256-bit
    # polygons): same answers as the exact fraction oracle, planes moved off by 1 or 2.
    rng = random.Random(f"range{algorithm}")
    accepted = rejected = 0
    for _ in range(40):
        points = sparse_plane_over_the_full_range(rng, rng.randint(3, 7))
        if rng.random() < 0.5:
            points[rng.randrange(len(points))][2] += rng.choice([-2, -1, 1, 2])
        expected = oracle([tuple(p) for p in points], "naive", Fraction(1))
        recognizer = NaivePlaneRecognizer(algorithm=algorithm)
        assert recognizer.extend_many(points) == expected, points
        assert is_digital_plane(points) == expected, points
        if expected:
            a, b, c, mu = recognizer.plane()
            values = np.array(points, dtype=object) @ np.array([a, b, c], dtype=object) + mu
            assert min(values) >= 0 and max(values) < recognizer.bound()
        accepted += expected
        rejected += not expected
    assert accepted >= 10 and rejected >= 10


def test_a_rejected_first_batch_leaves_the_recogniser_empty() -> None:
    rng = random.Random(21)
    points = naive_plane_patch(rng, 40)  # 1600 points: the batch path
    moved = points.copy()
    moved[800, 2] += 2
    recognizer = NaivePlaneRecognizer()
    assert not recognizer.extend_many(moved)
    assert len(recognizer) == 0 and recognizer.plane() is None
    assert recognizer.extend_many(points) and len(recognizer) == len(points)
    assert not recognizer.extend(moved[800])


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_state_memory_is_reported(algorithm: str) -> None:
    rng = random.Random(5)
    small, large = (
        NaivePlaneRecognizer(algorithm=algorithm),
        NaivePlaneRecognizer(algorithm=algorithm),
    )
    assert small.extend_many(naive_plane_patch(rng, 4))
    points = naive_plane_patch(rng, 100)
    assert large.extend_many(points)
    # The domain part does not grow with the points; the points take 24 bytes each.
    assert 0 < small.memory()["domain"] <= 16_384
    assert large.memory()["domain"] <= 4 * small.memory()["domain"]
    assert large.memory()["points"] >= 24 * len(points)


@pytest.mark.parametrize(
    ("points", "fragment"),
    [
        (np.zeros((3, 2), dtype=np.int64), "shape"),
        (np.array([[0.5, 0, 0]]), "integers"),
        (np.array([[np.nan, 0, 0]]), "integers"),
        (np.array([["a", "b", "c"]]), "dtype"),
        (np.array([[2**21, 0, 0]]), "must be within"),
    ],
)
def test_bad_points(points: np.ndarray, fragment: str) -> None:
    with pytest.raises(ValueError, match=fragment):
        is_digital_plane(points)
    with pytest.raises(ValueError, match=fragment):
        NaivePlaneRecognizer().extend_many(points)


@pytest.mark.parametrize(
    "options",
    [{"axis": 3}, {"axis": "w"}, {"thickness": "1/2"}, {"algorithm": "dgtal"}],
)
def test_bad_options(options: dict) -> None:
    with pytest.raises(ValueError):
        NaivePlaneRecognizer(**options)


def test_best_rational_fixture_and_brute_force() -> None:
    assert best_rational(Fraction(779, 207), 80) == Fraction(143, 38)
    rng = random.Random(5)
    for _ in range(300):
        x = Fraction(rng.randint(-(10**6), 10**6), rng.randint(1, 10**6))
        max_den = rng.randint(1, 60)
        candidates = [
            Fraction(p, q)
            for q in range(1, max_den + 1)
            for p in (int(x * q) - 1, int(x * q), int(x * q) + 1)
        ]
        best = min(candidates, key=lambda f: (abs(f - x), f.denominator, f))
        assert best_rational(x, max_den) == best
    with pytest.raises(ValueError):
        best_rational(0.5, 0)


def test_lattice_width_against_brute_force() -> None:
    rng = random.Random(9)
    directions = np.array([d for d in itertools.product(range(-8, 9), repeat=3) if any(d)])
    for _ in range(60):
        count = rng.randint(1, 7)
        points = np.array([[rng.randint(-4, 4) for _ in range(3)] for _ in range(count)])
        if np.linalg.matrix_rank(points - points[0]) < 3:
            assert lattice_width(points) == 0  # flat: the normal of its plane
            continue
        values = points @ directions.T
        assert lattice_width(points) == int((values.max(axis=0) - values.min(axis=0)).min())


def thickness_at(points: list, alpha: Fraction, beta: Fraction) -> Fraction:
    values = [alpha * x + beta * y + z for x, y, z in points]
    return max(values) - min(values)


def test_preimage_is_the_exact_feasible_polygon() -> None:
    rng = random.Random(21)
    checked = 0
    for _ in range(300):
        points = small_random_set(rng)
        recognizer = NaivePlaneRecognizer(axis="z")
        if not recognizer.extend_many(points):
            assert recognizer.preimage() is None or oracle(points, axis=2) is False
            continue
        polygon = recognizer.preimage()
        assert polygon is not None and oracle(points, axis=2)
        # Closure: thickness at most 1 at every vertex; inside: below 1 at the centroid.
        assert all(thickness_at(points, a, b) <= 1 for a, b in polygon)
        centre_a = sum(a for a, _ in polygon) / len(polygon)
        centre_b = sum(b for _, b in polygon) / len(polygon)
        assert thickness_at(points, centre_a, centre_b) < 1
        # Maximal: just outside each edge's midpoint the thickness reaches 1 or the
        # normal leaves the square.
        for (a0, b0), (a1, b1) in zip(polygon, polygon[1:] + polygon[:1]):
            mid_a, mid_b = (a0 + a1) / 2, (b0 + b1) / 2
            out_a = mid_a + (b1 - b0) / 1000
            out_b = mid_b - (a1 - a0) / 1000
            assert abs(out_a) > 1 or abs(out_b) > 1 or thickness_at(points, out_a, out_b) >= 1
        checked += 1
    assert checked > 50


def naive_thickness_ok(points: np.ndarray, normal: tuple[int, int, int]) -> bool:
    values = points @ np.array(normal)
    return int(values.max() - values.min()) < max(abs(c) for c in normal)


def test_simplest_normal_has_the_smallest_dominant_component() -> None:
    rng = random.Random(4)
    for _ in range(60):
        points = naive_plane_patch(rng, 4)
        recognizer = NaivePlaneRecognizer(axis="z")
        assert recognizer.extend_many(points)
        normal = recognizer.simplest_normal()
        size = max(abs(c) for c in normal)
        assert naive_thickness_ok(points, normal)
        # No integer normal with a smaller largest component holds the points.
        for smaller in itertools.product(range(-size + 1, size), repeat=3):
            if any(smaller):
                assert not naive_thickness_ok(points, smaller), (normal, smaller)


def test_simplest_normal_snaps_axis_faces_and_chamfers() -> None:
    flat = NaivePlaneRecognizer()
    flat.extend_many([[x, y, 7] for x in range(9) for y in range(5)])
    assert flat.simplest_normal() == (0, 0, 1)
    chamfer = NaivePlaneRecognizer()
    chamfer.extend_many([[x, y, 10 - x] for x in range(9) for y in range(5)])
    assert chamfer.simplest_normal() in {(1, 0, 1), (-1, 0, -1)}
    with pytest.raises(ValueError, match="dominant axis"):
        flat.preimage()
    with pytest.raises(ValueError, match="naive"):
        StandardPlaneRecognizer().preimage("z")
