"""Few radiographs to a polyhedron: the thesis's synthetic setting (Soussen 2000, Chapter VI).

Nine parallel views of 64 x 64 pixels along the directions of the thesis's Table VI.1,
white Gaussian noise at 10 dB (``SNR = 10 log10(||p||^2 / ||b||^2)``), two objects in
the unit cube: a smooth non-convex polyhedron of 194 vertices (`synthetic.blob`) and the
tests' L-prism machined part (`synthetic.machined_part`, 8 planar faces, rotated). For
each: the MAP with the smooth solid-angle prior, the MAP with the piecewise-planar prior,
and the voxel baseline (64^3, Huber prior, box constraints). Reported per run:

- L1: voxel centres of a 128^3 grid over the unit cube that are in one solid and not in
  the other (the thesis's metric), and that count over the truth's voxels;
- Hausdorff: symmetric distance between the surfaces (5000 samples a side plus the
  vertices, exact point-to-surface distances), in units and in detector pixels;
- time: wall seconds of the reconstruction (initialisation included);
- for the part: its 8 faces matched by the planar prior's planes under the strict
  rule (normal within 2 degrees, within 1.5 detector pixels of the face's centroid,
  and over half of the face's area within 1.5 pixels of the mesh's triangles on that
  plane: `synthetic.match_faces`, the segmentation issue's rule) and under the loose
  one (within 10 degrees and 0.04 in offset), the worst angle and offset of the strict
  matches, and the faces of facetize's planar proxy.

Usage: python benchmarks/tomography.py [--size 64] [--snr 10] [--seed 0] [--repeat 1]
       [--json FILE]

With ``--repeat N`` each MAP is run N times (the results are deterministic) and the
wall and CPU times are the median, with the range of the wall times.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import facetize
from facetize.tomography import project, thesis_geometry
from facetize.tomography.cli import model_result
from facetize.tomography.map import default_lambda, reconstruct
from facetize.tomography.mesh import hausdorff, occupancy
from facetize.tomography.planar import planar_solid
from facetize.tomography.proxy import planar_model
from facetize.tomography.synthetic import (
    add_noise,
    blob,
    face_planes,
    machined_part,
    match_faces,
    stepped_block,
)
from facetize.tomography.voxel import reconstruct_voxels

EVAL = 128


def match_planes(found: np.ndarray, truth: np.ndarray) -> tuple[int, float]:
    """The loose rule: faces with a plane within 10 degrees and 0.04 in offset."""
    matched, angles = 0, []
    for face in truth:
        if len(found) == 0:
            break
        angle = np.degrees(np.arccos(np.clip(found[:, :3] @ face[:3], -1, 1)))
        ok = (angle < 10) & (np.abs(found[:, 3] - face[3]) < 0.04)
        if ok.any():
            matched += 1
            angles.append(float(angle[ok].min()))
    return matched, float(np.mean(angles)) if angles else float("nan")


def strict_row(planes, vertices, triangles, truth, pixel) -> dict:
    """The strict rule's figures: faces matched, of how many, worst angle and offset."""
    strict = match_faces(planes, vertices, triangles, truth, pixel)
    good = strict["matched"]
    return {
        "strict": int(good.sum()),
        "true_faces": len(good),
        "worst_angle": float(strict["angle"][good].max()) if good.any() else 0.0,
        "worst_offset": float(strict["offset"][good].max()) if good.any() else 0.0,
    }


def evaluate_mesh(vertices, triangles, truth, reference) -> dict:
    grid = occupancy(vertices, triangles, (0, 0, 0), 1 / EVAL, (EVAL,) * 3)
    return {
        "l1": int((grid ^ reference).sum()),
        "hausdorff": hausdorff((vertices, triangles), truth, 5000),
    }


def run(size: int, snr: float, seed: int, repeat: int = 1) -> list[dict]:
    from skimage.measure import marching_cubes

    geometry = thesis_geometry(size)
    pixel = float(geometry.views[0].pitch[0])
    rows = []
    for name, truth, machined in (
        ("polyhedron (194 vertices)", blob(), False),
        ("machined L-prism", machined_part(), True),
        ("stepped block", stepped_block(), True),
    ):
        data = add_noise(project(*truth, geometry), snr, seed=seed)
        reference = occupancy(*truth, (0, 0, 0), 1 / EVAL, (EVAL,) * 3)
        planes_true = face_planes(*truth)[0] if machined else None
        for prior in ("smooth", "planar"):
            walls, cpus = [], []
            for _ in range(max(1, repeat)):
                cpu = time.process_time()
                result = reconstruct(data, geometry, prior=prior)
                walls.append(result.seconds)
                cpus.append(time.process_time() - cpu)
            row = {
                "object": name,
                "method": f"MAP, {prior} prior",
                "seconds": float(np.median(walls)),
                "range": (min(walls), max(walls)),
                "cpu": float(np.median(cpus)),
            }
            row.update(evaluate_mesh(result.vertices, result.triangles, truth, reference))
            row["vertices"] = len(result.vertices)
            row["lambda"] = default_lambda(data)
            if planes_true is not None:
                if prior == "planar":
                    row["planes"] = len(result.planes)
                    row["matched"], row["angle"] = match_planes(result.planes, planes_true)
                    row.update(
                        strict_row(result.planes, result.vertices, result.triangles, truth, pixel)
                    )
                    source = planar_solid(result.vertices, result.triangles, result.planes)
                    mesh = facetize.Mesh(result.vertices, result.triangles)
                    proxy = model_result(planar_model(source, result.planes), mesh)
                    cells = planar_solid(
                        result.vertices,
                        result.triangles,
                        result.planes,
                        grid=((0, 0, 0), 1 / EVAL, (EVAL,) * 3),
                    )
                    tessellated = facetize.mesh_of(proxy.shape)
                    proxy_planes = face_planes(tessellated.vertices, tessellated.triangles)[0]
                    extra = {
                        "object": name,
                        "method": "  its planar proxy (STEP)",
                        "seconds": float(np.median(walls)),
                        "l1": int((cells.occupancy ^ reference).sum()),
                        "hausdorff": hausdorff(
                            (tessellated.vertices, tessellated.triangles), truth, 5000
                        ),
                        "faces": proxy.report["faces"],
                        **strict_row(
                            proxy_planes,
                            tessellated.vertices,
                            tessellated.triangles,
                            truth,
                            pixel,
                        ),
                    }
                else:
                    proxy = facetize.simplify(
                        facetize.Mesh(result.vertices, result.triangles),
                        resolution=64,
                        progress=False,
                    )
                row["faces"] = proxy.report["faces"]
            rows.append(row)
            if prior == "planar" and planes_true is not None:
                rows.append(extra)
        start, cpu = time.perf_counter(), time.process_time()
        voxels = reconstruct_voxels(data, geometry, resolution=64)
        seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
        fine = voxels.occupancy().repeat(2, 0).repeat(2, 1).repeat(2, 2)
        padded = np.pad(voxels.values, 1)
        verts, faces, _, _ = marching_cubes(padded, 0.5, spacing=(voxels.pitch,) * 3)
        verts += voxels.lower - voxels.pitch / 2
        rows.append(
            {
                "object": name,
                "method": "voxels 64^3, Huber",
                "seconds": seconds,
                "cpu": cpu,
                "l1": int((fine ^ reference).sum()),
                "hausdorff": hausdorff((verts, faces.astype(np.int64)), truth, 5000),
            }
        )
        for row in rows:
            row.setdefault("truth_voxels", int(reference.sum()))
            row.setdefault("pixel", pixel)
    return rows


def wall_text(row: dict) -> str:
    low, high = row.get("range", (row["seconds"], row["seconds"]))
    text = f"{row['seconds']:.2f}"
    return text if high - low < 0.005 else f"{text} ({low:.2f}-{high:.2f})"


def cpu_text(row: dict) -> str:
    return f"{row['cpu']:.2f}" if "cpu" in row else "-"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=64)
    parser.add_argument("--snr", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=1, help="runs of each MAP (timing)")
    parser.add_argument("--json", help="also write the rows as JSON")
    args = parser.parse_args()
    rows = run(args.size, args.snr, args.seed, args.repeat)
    print(
        "| object | method | L1 voxels (128^3) | L1 / truth | Hausdorff | in pixels | wall s "
        "| CPU s | faces matched, strict | loose | faces |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for row in rows:
        strict = (
            f"{row['strict']}/{row['true_faces']} (<= {row['worst_angle']:.1f} deg, "
            f"{row['worst_offset']:.2f} px)"
            if "strict" in row
            else "-"
        )
        loose = (
            f"{row['matched']}/{row['true_faces']} ({row['angle']:.1f} deg)"
            if "matched" in row
            else "-"
        )
        print(
            f"| {row['object']} | {row['method']} | {row['l1']} | "
            f"{100 * row['l1'] / row['truth_voxels']:.1f} % | {row['hausdorff']:.4f} | "
            f"{row['hausdorff'] / row['pixel']:.2f} | {wall_text(row)} | "
            f"{cpu_text(row)} | {strict} | {loose} | "
            f"{row.get('faces', '-')} |"
        )
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(rows, handle, indent=2)


if __name__ == "__main__":
    main()
