"""B-rep edges of the pipeline: shapes in (tessellation), solids out, by backend.

Only `backends/` import a CAD kernel, and only when asked, so ``import facetize`` loads
none: FreeCAD and cadquery-ocp each bring their own OpenCascade, never both in one process.
"""

from __future__ import annotations

from typing import Any, Literal

from .errors import InputError
from .types import FacetModel, Mesh

Backend = Literal["ocp"]
BACKENDS = ("ocp",)


def _check_backend(backend: str) -> None:
    if backend not in BACKENDS:
        raise InputError(f"unknown backend {backend!r}; expected one of {', '.join(BACKENDS)}")


def mesh_of(shape: Any, deflection: float | None = None) -> Mesh:
    """Tessellate a cadquery, build123d or OCP shape into a closed, outward `Mesh`.

    Parameters
    ----------
    shape : cadquery.Workplane or cadquery.Shape or build123d.Shape or OCP.TopoDS.TopoDS_Shape
        The solid.
    deflection : float, optional
        Largest distance between the surface and its triangles, in model units (default:
        the bounding-box diagonal / 1280, a tenth of a voxel at resolution 128).
    """
    from .backends import ocp

    return ocp.mesh_of(shape, deflection=deflection)


def to_shape(facets: FacetModel, backend: Backend = "ocp") -> Any:
    """Return the B-rep solid of `facets`: one planar face per facet, shared edges.

    Parameters
    ----------
    facets : FacetModel
        A watertight planar model.
    backend : {"ocp"}
        The kernel to build with (``"ocp"``: an ``OCP.TopoDS.TopoDS_Solid``).
    """
    _check_backend(backend)
    from .backends import ocp

    return ocp.to_shape(facets)
