"""Few radiographs to a polyhedron: the thesis's stage R1 (Soussen 2000).

- `Geometry`, `View`, `thesis_geometry`: parallel-beam views and detectors;
- `project`: exact chord lengths of a closed triangle mesh; `data_term`: the
  least-squares data term and its exact vertex gradient;
- `ellipsoid_of_projections`, `harmonic_surface`: moments to an ellipsoid, and a
  star-shaped spherical-harmonic surface fitted to the data (the initialisation);
- `reconstruct`: the vertex-position MAP with the solid-angle (smooth) or the
  piecewise-planar prior; `planar_solid`: the planar faces it found, as a voxel solid;
- `reconstruct_voxels`: the voxel baseline (Huber prior, box constraints);
- `read_views`, `write_views`: ``VIEWS.json`` with ``.npy`` or TIFF images.

See ``docs/tomography.md``.
"""

from __future__ import annotations

from .geometry import THESIS_ANGLES, Geometry, View, thesis_geometry
from .gradient import data_term
from .init import Ellipsoid, ellipsoid_of_projections, harmonic_surface
from .io import Radiographs, read_views, write_views
from .map import Reconstruction, admissible, reconstruct
from .mesh import box_mesh, hausdorff, icosphere, occupancy
from .planar import planar_solid
from .projector import project
from .voxel import VoxelReconstruction, reconstruct_voxels

__all__ = [
    "THESIS_ANGLES",
    "Ellipsoid",
    "Geometry",
    "Radiographs",
    "Reconstruction",
    "View",
    "VoxelReconstruction",
    "admissible",
    "box_mesh",
    "data_term",
    "ellipsoid_of_projections",
    "harmonic_surface",
    "hausdorff",
    "icosphere",
    "occupancy",
    "planar_solid",
    "project",
    "read_views",
    "reconstruct",
    "reconstruct_voxels",
    "thesis_geometry",
    "write_views",
]
