"""Few radiographs to a polyhedron: the thesis's stage R1 (Soussen 2000).

- `Geometry`, `View`, `thesis_geometry`: parallel-beam views and detectors;
- `project`: exact chord lengths of a closed triangle mesh; `data_term`: the
  least-squares data term and its exact vertex gradient;
- `ellipsoid_of_projections`, `harmonic_surface`: moments to an ellipsoid, and a
  star-shaped spherical-harmonic surface fitted to the data (the initialisation);
- `reconstruct`: the vertex-position MAP with the solid-angle (smooth) or the
  piecewise-planar prior;
- `reconstruct_voxels`: the voxel baseline (Huber prior, box constraints).
"""

from __future__ import annotations

from .geometry import THESIS_ANGLES, Geometry, View, thesis_geometry
from .gradient import data_term
from .mesh import box_mesh, icosphere, occupancy
from .project import project

__all__ = [
    "THESIS_ANGLES",
    "Geometry",
    "View",
    "box_mesh",
    "data_term",
    "icosphere",
    "occupancy",
    "project",
    "thesis_geometry",
]
