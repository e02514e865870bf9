"""The parametric result: a ``Part::FeaturePython`` linked to its source.

Its inputs are ``Source``, ``SizeMode``, ``Resolution``, ``Pitch``, ``Thickness`` and
``Fill``; changing one (or the source) and recomputing re-runs the pipeline. Its outputs
(``FaceCount``, ``Segments``, ``VolumeError``, ``DistanceBound``, ``GridShape``,
``Valid``, ``FaceSegments``) are read-only. The view provider colours the faces by
segment when ``ShowSegments`` is on.
"""

from __future__ import annotations

from typing import Any, Optional

import FreeCAD as App  # noqa: N813 (FreeCAD's own convention)

from .paths import icon

#: The proxy's type name, stored in documents (``obj.Proxy.Type``).
TYPE = "Facetize::Facetized"
SIZE_MODES = ("Resolution", "Pitch")
FILL_MODES = ("auto", "parity", "winding")
INPUT_GROUP = "Facetize"
OUTPUT_GROUP = "Result"

#: (type, name, group, tooltip) of the inputs.
_INPUTS = (
    ("App::PropertyLink", "Source", INPUT_GROUP, "The solid, Mesh or Points object simplified"),
    (
        "App::PropertyEnumeration",
        "SizeMode",
        INPUT_GROUP,
        "Which of Resolution and Pitch sets the voxel size (the other shows the value used)",
    ),
    (
        "App::PropertyIntegerConstraint",
        "Resolution",
        INPUT_GROUP,
        "Voxels along the largest extent of the source",
    ),
    ("App::PropertyLength", "Pitch", INPUT_GROUP, "Voxel edge length"),
    (
        "App::PropertyString",
        "Thickness",
        INPUT_GROUP,
        "Digital-plane thickness as a multiple of the naive plane: 1, 2, 3/2 (thicker for "
        "noisy input)",
    ),
    (
        "App::PropertyEnumeration",
        "Fill",
        INPUT_GROUP,
        "How a mesh is filled: parity (closed meshes), winding (open ones), auto (either)",
    ),
)
#: (type, name, tooltip) of the read-only outputs.
_OUTPUTS = (
    ("App::PropertyInteger", "FaceCount", "Planar faces of the result"),
    ("App::PropertyInteger", "Segments", "Digital-plane segments found on the voxel surface"),
    (
        "App::PropertyFloat",
        "VolumeError",
        "Relative volume difference between the result and the source",
    ),
    (
        "App::PropertyLength",
        "DistanceBound",
        "Guaranteed bound on the distance between the source's surface and the result's",
    ),
    ("App::PropertyString", "GridShape", "Voxel grid size nx x ny x nz"),
    ("App::PropertyBool", "Valid", "OpenCascade's check of the result passed"),
    ("App::PropertyIntegerList", "FaceSegments", "Segment of each face, for colouring"),
)
MAX_RESOLUTION = 4096


class Facetized:
    """Proxy of a facetize result (``obj.Proxy``): runs the pipeline in ``execute``.

    Parameters
    ----------
    obj : Part::FeaturePython
        The new feature; the proxy adds its properties to it.
    """

    Type = TYPE

    def __init__(self, obj: Any) -> None:
        self._pending: Any = None
        self._writing = False
        obj.Proxy = self
        self.add_properties(obj)

    @staticmethod
    def add_properties(obj: Any) -> None:
        """Add the inputs and outputs that `obj` lacks (also for older documents)."""
        for kind, name, group, tip in _INPUTS:
            if name not in obj.PropertiesList:
                obj.addProperty(kind, name, group, tip)
                if name == "SizeMode":
                    obj.SizeMode = list(SIZE_MODES)
                elif name == "Resolution":
                    obj.Resolution = (128, 4, MAX_RESOLUTION, 8)
                elif name == "Thickness":
                    obj.Thickness = "1"
                elif name == "Fill":
                    obj.Fill = list(FILL_MODES)
        for kind, name, tip in _OUTPUTS:
            if name not in obj.PropertiesList:
                obj.addProperty(kind, name, OUTPUT_GROUP, tip)
                obj.setEditorMode(name, 2 if name == "FaceSegments" else 1)

    # ------------------------------------------------------------------ FreeCAD's API

    def onDocumentRestored(self, obj: Any) -> None:  # noqa: N802 (FreeCAD's API)
        """Re-create the transient state after a document is opened."""
        self._pending = None
        self._writing = False
        self.add_properties(obj)

    def onChanged(self, obj: Any, prop: str) -> None:  # noqa: N802 (FreeCAD's API)
        """Let a user's edit of Resolution or Pitch choose the SizeMode."""
        if getattr(self, "_writing", False) or "Restore" in obj.State:
            return
        if prop in SIZE_MODES and "SizeMode" in obj.PropertiesList and obj.SizeMode != prop:
            obj.SizeMode = prop

    def execute(self, obj: Any) -> None:
        """Re-run the pipeline (or take the result computed just before creation)."""
        from . import api

        built = self.take_pending(obj)
        if built is None:
            built = api.run_for(obj)
        self.apply(obj, built)

    def __getstate__(self) -> None:
        """Nothing to store: every input is a property."""
        return None

    def __setstate__(self, state: object) -> None:
        """Restore from a document (nothing stored)."""
        self._pending = None
        self._writing = False

    dumps = __getstate__
    loads = __setstate__

    # ------------------------------------------------------------------ results

    def set_pending(self, built: Any, key: tuple) -> None:
        """Hand over a result computed before the feature existed (used once)."""
        self._pending = (key, built)

    def take_pending(self, obj: Any) -> Optional[Any]:
        """Return the pending result if it matches the feature's inputs now, else None."""
        from . import api

        pending, self._pending = getattr(self, "_pending", None), None
        if pending is None:
            return None
        key, built = pending
        return built if key == api.input_key(obj) else None

    def apply(self, obj: Any, built: Any) -> None:
        """Store a finished run's solid and figures on the feature."""
        report = built.report
        placement = obj.Placement
        self._writing = True
        try:
            obj.Shape = built.shape
            obj.Placement = placement
            if obj.SizeMode == "Resolution":
                obj.Pitch = report["pitch"]
            else:
                obj.Resolution = min(max(4, int(report["resolution"])), MAX_RESOLUTION)
            obj.FaceCount = int(report["faces"])
            obj.Segments = int(report["segments"])
            obj.VolumeError = float(report["volume_error"])
            obj.DistanceBound = float(report["distance_bound"])
            obj.GridShape = " x ".join(str(n) for n in report["grid_shape"])
            obj.Valid = bool(report["valid"] and report["closed"])
            obj.FaceSegments = list(built.face_segments)
        finally:
            self._writing = False


def is_facetized(obj: object) -> bool:
    """Whether `obj` is a facetize result feature."""
    return getattr(getattr(obj, "Proxy", None), "Type", None) == TYPE


# --------------------------------------------------------------------------- view


def segment_colours(segments: list[int]) -> list[tuple[float, float, float]]:
    """Return one colour per face from its segment (golden-ratio hues, as the pictures)."""
    from facetize.picture import face_colours

    if not segments:
        return []
    palette = face_colours(max(segments) + 1) / 255.0
    return [tuple(float(c) for c in palette[max(0, s)]) for s in segments]


class ViewProviderFacetized:
    """View provider of a result: its icon, its source as child, segment colours.

    Parameters
    ----------
    vobj : Gui.ViewProviderDocumentObject
        The result's view object.
    """

    def __init__(self, vobj: Any) -> None:
        vobj.Proxy = self
        self.add_properties(vobj)

    @staticmethod
    def add_properties(vobj: Any) -> None:
        """Add ``ShowSegments`` (on by default)."""
        if "ShowSegments" not in vobj.PropertiesList:
            vobj.addProperty(
                "App::PropertyBool",
                "ShowSegments",
                "Display Options",
                "Colour each face by its digital-plane segment",
            )
            vobj.ShowSegments = True

    def attach(self, vobj: Any) -> None:
        """Keep the object; called when the view provider is made or restored."""
        self.Object = vobj.Object
        self.add_properties(vobj)

    def getIcon(self) -> str:  # noqa: N802 (FreeCAD's API)
        """Return the tree icon."""
        return icon("facetized.svg")

    def claimChildren(self) -> list[Any]:  # noqa: N802 (FreeCAD's API)
        """Show the source under the result in the tree, as Part's booleans do."""
        source = getattr(self.Object, "Source", None)
        return [source] if source is not None else []

    def updateData(self, obj: Any, prop: str) -> None:  # noqa: N802 (FreeCAD's API)
        """Re-colour after a recompute."""
        if prop in ("Shape", "FaceSegments"):
            self.colour(obj.ViewObject)

    def onChanged(self, vobj: Any, prop: str) -> None:  # noqa: N802 (FreeCAD's API)
        """Re-colour when ShowSegments is switched."""
        if prop in ("ShowSegments", "ShapeColor"):
            self.colour(vobj)

    def colour(self, vobj: Any) -> None:
        """Apply segment colours, or the plain shape colour when ShowSegments is off."""
        if vobj is None or "ShowSegments" not in vobj.PropertiesList:
            return
        obj = vobj.Object
        faces = len(obj.Shape.Faces) if not obj.Shape.isNull() else 0
        segments = list(obj.FaceSegments)
        if vobj.ShowSegments and faces and len(segments) == faces:
            colours = segment_colours(segments)
        else:
            colours = [tuple(vobj.ShapeColor)[:3]] * max(faces, 1)
        if [tuple(c)[:3] for c in vobj.DiffuseColor] != colours:
            vobj.DiffuseColor = colours

    def onDelete(self, vobj: Any, subelements: Any) -> bool:  # noqa: N802 (FreeCAD's API)
        """Show the source again when the result is deleted."""
        source = getattr(vobj.Object, "Source", None)
        if source is not None and source.ViewObject is not None:
            source.ViewObject.Visibility = True
        return True

    def __getstate__(self) -> None:
        """Nothing to store."""
        return None

    def __setstate__(self, state: object) -> None:
        """Restore from a document (nothing stored)."""
        return None

    dumps = __getstate__
    loads = __setstate__


def attach_view_provider(obj: Any) -> None:
    """Give `obj` its view provider when the GUI runs (no-op in ``freecadcmd``)."""
    if App.GuiUp and getattr(obj, "ViewObject", None) is not None:
        ViewProviderFacetized(obj.ViewObject)


__all__ = [
    "TYPE",
    "Facetized",
    "ViewProviderFacetized",
    "attach_view_provider",
    "is_facetized",
    "segment_colours",
]
