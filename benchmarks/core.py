"""Digital-plane recognition from Python: points per second on dense naive planes.

The inputs are those of Charrier's Tables 4.1-4.3: shuffled points of a naive plane whose
(x, y) fill a D x D square, with a random normal (|a|, |b| <= c <= 3 D). For each D and
algorithm it prints: recognition of all points at once (`extend_many` on a new
recogniser), incremental recognition in batches of rows, the rejection of a non-plane
(one point moved by 2), and COBA's batch `is_digital_plane` (reduced initial domain).
Compare with `cargo bench` in core/ for the Python overhead.

Usage: python benchmarks/core.py [--sizes 200 500 1000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import random
import time

import numpy as np

from facetize.core import NaivePlaneRecognizer, is_digital_plane


def naive_plane(size: int, rng: random.Random) -> np.ndarray:
    """Shuffled points of a random naive plane over a size x size square."""
    c = rng.randint(1, 3 * size)
    a, b = rng.randint(-c, c), rng.randint(-c, c)
    mu = rng.randint(-c * size, c * size)
    x, y = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
    z = -((a * x + b * y + mu) // c)
    points = np.column_stack([x.ravel(), y.ravel(), z.ravel()]).astype(np.int64)
    return points[np.random.default_rng(rng.randrange(2**32)).permutation(len(points))]


def best_of(repeat: int, run) -> float:
    """Return the best wall time of `repeat` runs of `run()`, in seconds."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return min(times)


def measure(size: int, algorithm: str, repeat: int, rng: random.Random) -> dict:
    points = naive_plane(size, rng)
    moved = points.copy()
    moved[len(moved) // 2, 2] += 2
    batches = np.array_split(points, size)

    def incremental() -> None:
        recognizer = NaivePlaneRecognizer(algorithm=algorithm)
        for batch in batches:
            assert recognizer.extend_many(batch)

    def all_at_once(chosen: np.ndarray) -> bool:
        return NaivePlaneRecognizer(algorithm=algorithm).extend_many(chosen)

    full = best_of(repeat, lambda: all_at_once(points))
    batched = best_of(repeat, incremental)
    rejected = best_of(repeat, lambda: all_at_once(moved))
    assert all_at_once(points) and not all_at_once(moved)
    n = len(points)
    row = {
        "D": size,
        "algorithm": algorithm,
        "points": n,
        "all at once ms": full * 1e3,
        "all at once Mpt/s": n / full / 1e6,
        "by rows Mpt/s": n / batched / 1e6,
        "reject ms": rejected * 1e3,
    }
    if algorithm == "coba":
        row["is_digital_plane ms"] = best_of(repeat, lambda: is_digital_plane(points)) * 1e3
    else:
        row["is_digital_plane ms"] = float("nan")
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="*", default=[200, 500, 1000])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--algorithms", nargs="*", default=["coba", "chord"])
    args = parser.parse_args()
    rng = random.Random(2009)
    rows = [
        measure(size, algorithm, args.repeat, rng)
        for size in args.sizes
        for algorithm in args.algorithms
    ]
    columns = list(rows[0])
    print(" | ".join(columns))
    print("|".join("---" for _ in columns))
    for row in rows:
        print(" | ".join(f"{v:.3g}" if isinstance(v, float) else str(v) for v in row.values()))


if __name__ == "__main__":
    main()
