"""Digital-plane recognition from Python: points per second on dense naive planes.

The inputs are those of Charrier's Tables 4.1-4.3: shuffled points of a naive plane whose
(x, y) fill a D x D square, with a random normal (|a|, |b| <= c <= 3 D). For each D and
algorithm it prints: full recognition (`is_digital_plane`), incremental recognition in
batches of rows (`extend_many`), and the rejection of a non-plane (one point moved by 2).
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
    rng.shuffle(points)
    return points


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

    full = best_of(repeat, lambda: is_digital_plane(points))
    batched = best_of(repeat, incremental)
    rejected = best_of(repeat, lambda: is_digital_plane(moved))
    assert not is_digital_plane(moved)
    n = len(points)
    return {
        "D": size,
        "algorithm": algorithm,
        "points": n,
        "full Mpt/s": n / full / 1e6,
        "full ms": full * 1e3,
        "batched Mpt/s": n / batched / 1e6,
        "reject ms": rejected * 1e3,
    }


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
