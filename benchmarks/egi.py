"""Convex polyhedra from their EGI: reconstruction times for both methods.

The inputs are random convex polytopes: the hull of n/2 + 2 random points on the unit
sphere (n triangular faces, vertices where about six faces meet), its EGI, then
`facetize.egi.reconstruct` with ``method="newton"`` and ``method="convex"``. It prints,
per size and method: seconds (best of --repeat), iterations, polytopes built, the area
residual and whether it converged; and the time of one `support_polytope` (the hot part:
one Qhull call and vectorised numpy) and of its sparse Hessian.

Usage: python benchmarks/egi.py [--faces 20 100 500 2000] [--repeat 3] [--methods newton convex]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.spatial import ConvexHull

from facetize.egi import Egi, reconstruct, support_polytope


def sphere_polytope(faces: int, seed: int) -> Egi:
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(faces // 2 + 2, 3))
    points /= np.linalg.norm(points, axis=1)[:, None]
    hull = ConvexHull(points)
    a, b, c = (points[hull.simplices[:, n]] for n in range(3))
    vectors = np.cross(b - a, c - a) / 2
    vectors *= np.sign(np.einsum("ij,ij->i", vectors, hull.equations[:, :3]))[:, None]
    return Egi.from_area_vectors(vectors)


def best_of(repeat: int, call) -> tuple[float, object]:
    times, value = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        value = call()
        times.append(time.perf_counter() - start)
    return min(times), value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--faces", type=int, nargs="+", default=[20, 100, 500, 2000])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--methods", nargs="+", default=["newton", "convex"])
    args = parser.parse_args()
    print(
        "| faces | method | seconds | iterations | polytopes built | area residual | converged |"
    )
    print("|---|---|---|---|---|---|---|")
    hot = []
    for faces in args.faces:
        egi = sphere_polytope(faces, seed=faces)
        for method in args.methods:
            repeat = 1 if method == "convex" and faces >= 1000 else args.repeat
            seconds, model = best_of(
                repeat, lambda egi=egi, method=method: reconstruct(egi, method=method)
            )
            report = model.reconstruction
            print(
                f"| {faces} | {method} | {seconds:.3f} | {report.iterations} | "
                f"{report.evaluations} | {report.area_residual:.1e} | {report.converged} |"
            )
        support = model.reconstruction.support
        build, polytope = best_of(
            20, lambda egi=egi, support=support: support_polytope(egi.normals, support)
        )
        hessian, _ = best_of(20, polytope.hessian)
        hot.append((faces, build, hessian))
    print()
    print("| faces | support_polytope ms | hessian ms |")
    print("|---|---|---|")
    for faces, build, hessian in hot:
        print(f"| {faces} | {1e3 * build:.2f} | {1e3 * hessian:.2f} |")


if __name__ == "__main__":
    main()
