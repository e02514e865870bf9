"""Save the STEP-to-STEP part's voxel grid for the core's segmentation profile.

The core's `segment_profile` target (``SEG_CASE=file SEG_FILE=grid``) reads a grid as
three little-endian u64 sizes, then one byte per voxel, x fastest. This writes the rotated
20-face part of `voxel.py` in that layout, voxelised as the CLI does at the resolution
given (275 992 surfels at 256), so the segmentation can be profiled without Python:

    python benchmarks/save_grid.py /tmp/part20.grid
    cd core && SEG_CASE=file SEG_FILE=/tmp/part20.grid SEG_ITERS=7 \
        cargo test --release --lib -- --ignored --nocapture segment_profile

Usage: python benchmarks/save_grid.py OUT [--resolution 256]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from voxel import twenty_face_part

from facetize.backends import ocp
from facetize.surface import surfels
from facetize.voxel import voxelise


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="grid file to write")
    parser.add_argument("--resolution", type=int, default=256)
    args = parser.parse_args()
    shape = twenty_face_part().val().wrapped
    box = np.asarray(ocp.shape_report(shape)["bbox"])
    pitch = float((box[1] - box[0]).max()) / args.resolution
    grid = voxelise(ocp.mesh_of(shape, deflection=pitch / 10), resolution=args.resolution)
    sizes = np.asarray(grid.shape, dtype="<u8")
    voxels = np.ascontiguousarray(grid.occupancy.transpose(2, 1, 0), dtype=np.uint8)
    args.out.write_bytes(sizes.tobytes() + voxels.tobytes())
    print(f"{args.out}: {grid.shape} voxels, {len(surfels(grid))} surfels")


if __name__ == "__main__":
    main()
