"""Voxelisation and surfel extraction: time and peak memory, against trimesh.

Inputs: a rotated 20-face part (octagonal prism with a pocket, a square through hole
and a chamfer, all planar) and a 100 000-triangle torus mesh, at 128³ ... 1024³.
facetize's figures are the `voxelise` and `surfels` stages from Python (bit-packed
grid, parallel rows); the reference is trimesh's ``mesh.voxelized(pitch).fill()`` in
the same run, up to the largest resolution given by ``--trimesh-max`` (it takes minutes
beyond 256³). Each measurement is a fresh subprocess, so its peak resident memory
(``ru_maxrss``, including the interpreter and its libraries: see the baseline row) is
its own.

Usage: python benchmarks/voxel.py [--resolutions 128 256 512 1024] [--trimesh-max 256]
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import subprocess
import sys
import time

TORUS_SECTIONS = (250, 200)  # 2 * 250 * 200 = 100 000 triangles


def twenty_face_part():
    """The 20-face part, rotated about two axes so no face is axis-aligned."""
    import cadquery as cq

    part = cq.Workplane("XY").polygon(8, 60).extrude(30)
    part = part.faces(">Z").workplane().rect(20, 14).cutBlind(-12)
    part = part.faces(">Z").workplane().pushPoints([(18, 0)]).rect(6, 6).cutThruAll()
    part = part.edges("|Z").edges("<X").chamfer(4)
    part = part.rotate((0, 0, 0), (1, 0, 0), 23).rotate((0, 0, 0), (0, 1, 0), 31)
    assert len(part.val().Faces()) == 20, len(part.val().Faces())
    return part


def load_mesh(name: str, resolution: int):
    """Return the input as a facetize Mesh (tessellated at pitch / 10 for the part)."""
    import numpy as np

    import facetize

    if name == "part":
        part = twenty_face_part()
        box = part.val().BoundingBox()
        pitch = max(box.xlen, box.ylen, box.zlen) / resolution
        return facetize.mesh_of(part, deflection=pitch / 10)
    import trimesh

    torus = trimesh.creation.torus(30.0, 10.0, *TORUS_SECTIONS)
    return facetize.Mesh(np.asarray(torus.vertices), np.asarray(torus.faces))


def measure(name: str, resolution: int, tool: str) -> dict:
    """Voxelise one input in this process; return seconds, counts and peak memory."""
    import cadquery  # noqa: F401  (every run imports the same libraries as the baseline)
    import trimesh  # noqa: F401

    import facetize

    mesh = load_mesh(name, resolution)
    row = {"input": name, "triangles": len(mesh.triangles), "res": resolution, "tool": tool}
    if tool == "facetize":
        start = time.perf_counter()
        grid = facetize.voxelise(mesh, resolution=resolution)
        row["voxelise s"] = time.perf_counter() - start
        row["voxels"] = grid.count()
        row["grid"] = "x".join(map(str, grid.shape))
        start = time.perf_counter()
        surface = facetize.surfels(grid)
        row["surfels s"] = time.perf_counter() - start
        row["surfels"] = len(surface)
        cells = grid.shape[0] * grid.shape[1] * grid.shape[2]
        row["surfels Mvoxel/s"] = cells / row["surfels s"] / 1e6
    else:
        import trimesh

        tm = trimesh.Trimesh(mesh.vertices, mesh.triangles, process=False)
        pitch = float((mesh.bounds()[1] - mesh.bounds()[0]).max()) / resolution
        start = time.perf_counter()
        filled = tm.voxelized(pitch).fill()
        row["voxelise s"] = time.perf_counter() - start
        row["voxels"] = int(filled.filled_count)
    row["peak MiB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return row


def baseline() -> float:
    """Peak MiB of an interpreter that imported facetize, cadquery and trimesh only."""
    code = (
        "import resource, cadquery, trimesh, facetize;"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    return float(out.stdout)


def run(name: str, resolution: int, tool: str) -> dict:
    out = subprocess.run(
        [sys.executable, __file__, "--one", name, str(resolution), tool],
        capture_output=True,
        text=True,
    )
    if out.returncode != 0:
        return {"input": name, "res": resolution, "tool": tool, "error": out.stderr[-300:]}
    return json.loads(out.stdout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolutions", type=int, nargs="*", default=[128, 256, 512, 1024])
    parser.add_argument("--trimesh-max", type=int, default=256)
    parser.add_argument("--one", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        name, resolution, tool = args.one
        print(json.dumps(measure(name, int(resolution), tool)))
        return
    print(f"# {platform.processor() or platform.machine()}, Python {platform.python_version()}")
    print(f"# baseline peak (interpreter + cadquery + trimesh + facetize): {baseline():.0f} MiB")
    columns = ["input", "triangles", "res", "tool", "grid", "voxels", "voxelise s", "surfels",
               "surfels s", "surfels Mvoxel/s", "peak MiB"]  # fmt: skip
    print(" | ".join(columns))
    print("|".join("---" for _ in columns))
    for name in ("part", "torus"):
        for resolution in args.resolutions:
            tools = ["facetize"] + (["trimesh"] if resolution <= args.trimesh_max else [])
            for tool in tools:
                row = run(name, resolution, tool)
                if "error" in row:
                    print(f"{name} | | {resolution} | {tool} | error: {row['error']!r}")
                    continue
                cells = [row.get(c, "") for c in columns]
                print(" | ".join(f"{v:.3g}" if isinstance(v, float) else str(v) for v in cells))


if __name__ == "__main__":
    main()
