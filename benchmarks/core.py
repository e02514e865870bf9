"""Digital-plane recognition from Python: points per second on dense naive planes.

The inputs are those of Charrier's Tables 4.1-4.3: shuffled points of a naive plane whose
(x, y) fill a D x D square, with a random normal (|a|, |b| <= c <= 3 D). For each D and
algorithm it prints: recognition of all points at once (`extend_many` on a new
recogniser), incremental recognition in batches of rows, the rejection of a non-plane
(one point moved by 2), and COBA's batch `is_digital_plane` (reduced initial domain).
Compare with `cargo bench` in core/ for the Python overhead.

With ``--compare-rust`` it also writes each input to a file, times the same points in
Rust (``cargo bench --bench coba`` with ``COBA_POINTS``) and prints the Python overhead of
``extend_many`` and ``is_digital_plane`` on identical inputs.

Usage: python benchmarks/core.py [--sizes 200 500 1000] [--repeat 3] [--compare-rust]
"""

from __future__ import annotations

import argparse
import os
import random
import subprocess
import tempfile
import time
from pathlib import Path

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
        row["is_digital_plane ms"] = best_of(repeat, lambda p=points: is_digital_plane(p)) * 1e3
    else:
        row["is_digital_plane ms"] = float("nan")
    return row


CORE = Path(__file__).resolve().parent.parent / "core"


def rust_times(inputs: dict[int, np.ndarray]) -> dict[int, tuple[float, float]]:
    """Time the same point sets in Rust: {D: (extend_many ms, batch ms)}, best of 5."""
    with tempfile.TemporaryDirectory() as folder:
        files = {}
        for size, points in inputs.items():
            files[size] = str(Path(folder) / f"plane-{size}.bin")
            points.astype("<i8").tofile(files[size])
        env = dict(os.environ, COBA_POINTS=",".join(files.values()))
        out = subprocess.run(
            ["cargo", "bench", "-q", "--bench", "coba"],
            cwd=CORE,
            env=env,
            check=True,
            capture_output=True,
            text=True,
        ).stdout
    by_file = {line.split()[0]: line.split() for line in out.splitlines()[1:] if line}
    return {size: (float(by_file[f][2]), float(by_file[f][3])) for size, f in files.items()}


def compare_rust(sizes: list[int], repeat: int, rng: random.Random) -> None:
    """Print Python against Rust on identical inputs (COBA, axis unknown)."""
    inputs = {size: naive_plane(size, rng) for size in sizes}
    rust = rust_times(inputs)
    print(
        "\nD | points | extend_many Python ms | Rust ms | overhead | batch Python ms | Rust ms"
        " | overhead"
    )
    print("|".join("---" for _ in range(8)))
    for size, points in inputs.items():
        many = 1e3 * best_of(
            max(repeat, 5), lambda p=points: NaivePlaneRecognizer().extend_many(p)
        )
        batch = 1e3 * best_of(max(repeat, 5), lambda p=points: is_digital_plane(p))
        rust_many, rust_batch = rust[size]
        print(
            f"{size} | {len(points)} | {many:.2f} | {rust_many:.2f} | "
            f"{100 * (many / rust_many - 1):+.1f} % | {batch:.2f} | {rust_batch:.2f} | "
            f"{100 * (batch / rust_batch - 1):+.1f} %"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="*", default=[200, 500, 1000])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--algorithms", nargs="*", default=["coba", "chord"])
    parser.add_argument(
        "--compare-rust",
        action="store_true",
        help="also time the same points in Rust (needs cargo) and print the overhead",
    )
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
    if args.compare_rust:
        compare_rust(args.sizes, args.repeat, rng)


if __name__ == "__main__":
    main()
