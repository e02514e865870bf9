"""facetize: turn solids, meshes and voxel scans into light, exact, planar CAD parts.

The pipeline is one function per stage over plain types::

    load / mesh_of -> Mesh -> voxelise -> VoxelGrid -> surfels -> Surfels
        -> segment_planes -> Segmentation -> build_facets -> FacetModel
        -> to_shape -> solid -> export

and `simplify` chains them; `batch` runs it over many parts on Dask. Importing facetize
loads no CAD kernel and no Dask.
"""

from __future__ import annotations

from ._version import __version__
from .brep import mesh_of, to_shape
from .errors import FacetizeError, InputError, InternalError, OutputError, ResourceError
from .export import export
from .facet import build_facets
from .io import load
from .segment import segment_planes
from .simplify import Result, simplify
from .surface import SurfaceComponent, surface_components, surfels
from .types import FacetModel, Mesh, Segmentation, Surfels, VoxelGrid
from .voxel import voxelise


def __getattr__(name: str) -> object:
    """Import `batch` (Dask and pandas come with running it) on first use."""
    if name == "batch":
        import importlib

        return importlib.import_module(".batch", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "__version__",
    "FacetModel",
    "FacetizeError",
    "InputError",
    "InternalError",
    "Mesh",
    "OutputError",
    "ResourceError",
    "Result",
    "Segmentation",
    "SurfaceComponent",
    "Surfels",
    "VoxelGrid",
    "batch",
    "build_facets",
    "export",
    "load",
    "mesh_of",
    "segment_planes",
    "simplify",
    "surface_components",
    "surfels",
    "to_shape",
    "voxelise",
]
