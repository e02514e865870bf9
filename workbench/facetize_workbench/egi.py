"""Polyhedron from EGI: the convex solid of given face normals and areas, in FreeCAD.

The reconstruction is `facetize.egi` (Minkowski's problem, Newton on V^(1/3)); the solid
is built with FreeCAD's own ``Part`` (the ``freecad`` backend), like every result here.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, Optional, Union

import FreeCAD as App  # noqa: N813 (FreeCAD's own convention)

from .api import transaction

EgiSource = Union[str, Path, tuple[Sequence[Sequence[float]], Sequence[float]]]


def _egi_of(source: EgiSource, merge_duplicates: bool) -> tuple[Any, str]:
    """Return the checked `Egi` of `source` (a CSV/JSON path, or normals and areas)."""
    from facetize.egi import Egi, read_egi
    from facetize.errors import InputError, named

    if isinstance(source, (str, Path)):
        return read_egi(source, merge_duplicates=merge_duplicates), Path(source).stem
    try:
        normals, areas = source
    except (TypeError, ValueError):
        raise InputError("an EGI is a CSV or JSON file, or a pair (normals, areas)") from None
    try:
        return Egi(normals, areas, merge_duplicates=merge_duplicates), "EGI"
    except InputError as error:
        raise named("EGI", error) from error


def make_polyhedron_from_egi(
    source: EgiSource,
    *,
    method: str = "newton",
    merge_duplicates: bool = False,
    doc: Optional[Any] = None,
) -> Any:
    """Add the convex polyhedron with the given EGI to a document.

    Parameters
    ----------
    source : str or Path or (normals, areas)
        A CSV file (header naming ``nx, ny, nz, area``) or a JSON file, as read by
        ``facetize egi``; or the outward normals (k, 3) and face areas (k,) themselves.
    method : {"newton", "convex"}
        The reconstruction method of `facetize.egi.reconstruct`.
    merge_duplicates : bool
        Sum the areas of repeated normals instead of refusing them.
    doc : App.Document, optional
        Where to add it (default: the active document, or a new one).

    Returns
    -------
    Part::Feature
        The solid (centred on its centroid), with properties FaceCount, Volume,
        VanishedFaces and Iterations in the group "EGI". One undo step.

    Raises
    ------
    facetize.InputError
        For a bad file or EGI, with the message of ``facetize egi``.
    """
    from facetize.backends import freecad
    from facetize.egi import reconstruct

    egi, label = _egi_of(source, merge_duplicates)
    polyhedron = reconstruct(egi, method=method)
    shape = freecad.to_shape(polyhedron)
    doc = doc or App.ActiveDocument or App.newDocument("EGI")
    info = polyhedron.reconstruction
    with transaction(doc, "Polyhedron from EGI"):
        obj = doc.addObject("Part::Feature", "EgiPolyhedron")
        obj.Label = f"{label} polyhedron"
        obj.Shape = shape
        for kind, name, tip in (
            ("App::PropertyInteger", "FaceCount", "faces of the polyhedron"),
            ("App::PropertyFloat", "Volume", "volume, model units cubed"),
            ("App::PropertyString", "VanishedFaces", "EGI rows whose face did not appear"),
            ("App::PropertyInteger", "Iterations", "iterations of the reconstruction"),
        ):
            obj.addProperty(kind, name, "EGI", tip)
        obj.FaceCount = len(shape.Faces)
        obj.Volume = float(shape.Volume)
        obj.VanishedFaces = ", ".join(map(str, info.vanished)) or "none"
        obj.Iterations = int(info.iterations)
        for name in ("FaceCount", "Volume", "VanishedFaces", "Iterations"):
            obj.setEditorMode(name, 1)  # read-only: the result of the reconstruction
    doc.recompute()
    return obj
