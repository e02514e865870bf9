"""facetize: turn solids, meshes and voxel scans into light, exact, planar CAD parts."""

from __future__ import annotations

from .errors import InternalError, FacetizeError, InputError, OutputError, ResourceError
from .types import FacetModel, Mesh, Segmentation, Surfels, VoxelGrid

__version__ = "0.1.0"

__all__ = [
    "InternalError",
    "FacetModel",
    "FacetizeError",
    "InputError",
    "Mesh",
    "OutputError",
    "ResourceError",
    "Segmentation",
    "Surfels",
    "VoxelGrid",
]
