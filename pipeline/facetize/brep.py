"""B-rep edges of the pipeline: shapes in (tessellation), solids out, by backend.

Only `backends/` import a CAD kernel, and only when asked, so ``import facetize`` loads
none: FreeCAD and cadquery-ocp each bring their own OpenCascade, never both in one process.
"""

from __future__ import annotations

from typing import Any, Literal

from .errors import InputError
from .types import FacetModel, Mesh

Backend = Literal["ocp", "freecad"]
#: ``"ocp"``: cadquery-ocp's OpenCascade; ``"freecad"``: FreeCAD's ``Part`` (inside FreeCAD).
BACKENDS = ("ocp", "freecad")


def _check_backend(backend: str) -> None:
    if backend not in BACKENDS:
        raise InputError(f"unknown backend {backend!r}; expected one of {', '.join(BACKENDS)}")


def _backend(backend: str) -> Any:
    """Import and return the backend module (only now: it loads a CAD kernel)."""
    _check_backend(backend)
    if backend == "freecad":
        from .backends import freecad

        return freecad
    from .backends import ocp

    return ocp


def mesh_of(shape: Any, deflection: float | None = None, backend: Backend = "ocp") -> Mesh:
    """Tessellate a solid into a closed, outward `Mesh`.

    Parameters
    ----------
    shape : cadquery.Workplane or cadquery.Shape or build123d.Shape or OCP.TopoDS.TopoDS_Shape
        The solid (``"ocp"``); for ``"freecad"``, a ``Part.Shape``, a FreeCAD document
        object with a ``Shape`` or a ``Mesh``, or a ``Mesh.Mesh``.
    deflection : float, optional
        Largest distance between the surface and its triangles, in model units (default:
        the bounding-box diagonal / 1280, a tenth of a voxel at resolution 128).
    backend : {"ocp", "freecad"}
        The kernel to tessellate with.
    """
    return _backend(backend).mesh_of(shape, deflection=deflection)


def to_shape(facets: FacetModel, backend: Backend = "ocp") -> Any:
    """Return the B-rep solid of `facets`: one planar face per facet, shared edges.

    Parameters
    ----------
    facets : FacetModel
        A watertight planar model.
    backend : {"ocp", "freecad"}
        The kernel to build with: ``"ocp"`` gives an ``OCP.TopoDS.TopoDS_Solid``,
        ``"freecad"`` a ``Part.Solid`` (only inside FreeCAD, whose ``Part`` it uses).
    """
    return _backend(backend).to_shape(facets)
