"""The facetize FreeCAD workbench: planar proxies of solids, meshes and point clouds.

For the Python console, macros and ``freecadcmd`` (no GUI needed)::

    from facetize_workbench import make_facetized
    result = make_facetized(App.ActiveDocument.Box, resolution=64)
    result.FaceCount, result.VolumeError, result.DistanceBound

- `make_facetized(source, resolution=None, pitch=None, thickness=(1, 1))`: a parametric
  ``Part::FeaturePython`` result per source (see `api.make_facetized`).
- `make_voxel_preview(source, resolution=None, pitch=None)`: the voxel surface as a Mesh.
- `export_step(results, path)`: results to one STEP file.
- `make_polyhedron_from_egi(path_or_normals_and_areas)`: the convex polyhedron of an EGI.
- `Cancelled`: raised when a run is stopped (the document is then unchanged).

The names load on first use, so FreeCAD starts without loading the pipeline.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

_API = {
    "make_facetized": "api",
    "make_voxel_preview": "api",
    "export_step": "api",
    "make_polyhedron_from_egi": "egi",
    "results_in": "api",
    "Cancelled": "progress",
    "is_facetized": "feature",
}

__all__ = sorted(_API)


def __getattr__(name: str) -> Any:
    """Import the public functions lazily (PEP 562)."""
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'facetize_workbench' has no attribute {name!r}")
    from importlib import import_module

    value = getattr(import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(list(globals()) + list(_API))
