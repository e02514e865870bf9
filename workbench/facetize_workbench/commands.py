"""The workbench's commands: Facetize, Voxel preview, Export STEP, segments, EGI."""

from __future__ import annotations

from typing import Any

import FreeCAD as App  # noqa: N813 (FreeCAD's own convention)
import FreeCADGui as Gui  # noqa: N813

from facetize.errors import FacetizeError, InputError

from . import api, engine, gui
from .feature import is_facetized
from .paths import icon

#: Command names, in toolbar order.
COMMANDS = (
    "Facetize_Facetize",
    "Facetize_VoxelPreview",
    "Facetize_ExportStep",
    "Facetize_ToggleSegments",
    "Facetize_PolyhedronFromEgi",
)


def selected_sources() -> list[tuple[Any, engine.Source]]:
    """Return the selected objects with their `engine.Source`.

    Raises
    ------
    InputError
        For an empty selection or an object that is no Part solid, Mesh or Points.
    """
    selection = Gui.Selection.getSelection()
    if not selection:
        raise InputError(
            "nothing is selected: select one or more Part solids, Mesh objects or Points "
            "in the tree or the 3D view first"
        )
    return [(obj, engine.read_source(obj)) for obj in selection]


def _open(mode: str, title: str) -> None:
    if Gui.Control.activeDialog():
        gui.show_error(title, "another task panel is open: finish or close it first")
        return
    try:
        pairs = selected_sources()
    except FacetizeError as error:
        gui.show_error(title, str(error))
        return
    from .taskpanel import open_panel

    open_panel(pairs, mode)


class _Command:
    """Common parts: active with a document."""

    def IsActive(self) -> bool:  # noqa: N802 (FreeCAD's API)
        """Active whenever a document is open (errors explain a wrong selection)."""
        return App.ActiveDocument is not None


class FacetizeCommand(_Command):
    """Facetize the selected objects: one parametric planar result each."""

    def GetResources(self) -> dict[str, str]:  # noqa: N802 (FreeCAD's API)
        """Return the icon, menu text and tooltip."""
        return {
            "Pixmap": icon("facetize.svg"),
            "MenuText": "Facetize",
            "ToolTip": "Replace the selected Part solids, Mesh objects or Points by planar "
            "solids (one face per exact digital plane); the sources are hidden",
        }

    def Activated(self) -> None:  # noqa: N802 (FreeCAD's API)
        """Open the Facetize task panel on the selection."""
        _open("facetize", "Facetize")


class VoxelPreviewCommand(_Command):
    """Show the voxel surface of the selected objects as Mesh objects."""

    def GetResources(self) -> dict[str, str]:  # noqa: N802 (FreeCAD's API)
        """Return the icon, menu text and tooltip."""
        return {
            "Pixmap": icon("voxel_preview.svg"),
            "MenuText": "Voxel preview",
            "ToolTip": "Show the voxel surface Facetize would segment, as a Mesh object",
        }

    def Activated(self) -> None:  # noqa: N802 (FreeCAD's API)
        """Open the Voxel preview task panel on the selection."""
        _open("preview", "Voxel preview")


class ExportStepCommand(_Command):
    """Write the selected facetize results to one STEP file."""

    def GetResources(self) -> dict[str, str]:  # noqa: N802 (FreeCAD's API)
        """Return the icon, menu text and tooltip."""
        return {
            "Pixmap": icon("export_step.svg"),
            "MenuText": "Export simplified STEP",
            "ToolTip": "Write the selected facetize results to one STEP file",
        }

    def Activated(self) -> None:  # noqa: N802 (FreeCAD's API)
        """Ask for a file name and export."""
        selection = Gui.Selection.getSelection()
        results = api.results_in(selection)
        if not results:
            gui.show_error(
                "Export simplified STEP",
                "no facetize result is selected: select results of Facetize first",
            )
            return
        _, qtgui = gui.qt()
        path, _ = qtgui.QFileDialog.getSaveFileName(
            Gui.getMainWindow(),
            "Export simplified STEP",
            f"{results[0].Label}.step",
            "STEP (*.step *.stp)",
        )
        if not path:
            return
        if not path.lower().endswith((".step", ".stp")):
            path += ".step"
        try:
            written = api.export_step(results, path)
        except FacetizeError as error:
            gui.show_error("Export simplified STEP", str(error))
            return
        gui.show_message(f"wrote {len(results)} solid(s) to {written}")


class ToggleSegmentsCommand(_Command):
    """Switch segment colours of the selected results (all results without selection)."""

    def GetResources(self) -> dict[str, str]:  # noqa: N802 (FreeCAD's API)
        """Return the icon, menu text and tooltip."""
        return {
            "Pixmap": icon("segments.svg"),
            "MenuText": "Show segments",
            "ToolTip": "Colour the faces of facetize results by digital-plane segment, or not",
        }

    def Activated(self) -> None:  # noqa: N802 (FreeCAD's API)
        """Flip ShowSegments."""
        doc = App.ActiveDocument
        results = api.results_in(Gui.Selection.getSelection()) or [
            obj for obj in doc.Objects if is_facetized(obj)
        ]
        if not results:
            gui.show_error("Show segments", "the document has no facetize result")
            return
        show = not all(obj.ViewObject.ShowSegments for obj in results)
        for obj in results:
            obj.ViewObject.ShowSegments = show


class PolyhedronFromEgiCommand(_Command):
    """Build the convex polyhedron of a table of face normals and areas (CSV or JSON)."""

    def GetResources(self) -> dict[str, str]:  # noqa: N802 (FreeCAD's API)
        """Return the icon, menu text and tooltip."""
        return {
            "Pixmap": icon("egi.svg"),
            "MenuText": "Polyhedron from EGI",
            "ToolTip": "Rebuild the convex polyhedron whose faces have the normals and areas "
            "of a CSV (nx, ny, nz, area) or JSON file (Minkowski's problem)",
        }

    def IsActive(self) -> bool:  # noqa: N802 (FreeCAD's API)
        """Stay active without a document: one is made when none is open."""
        return True

    def Activated(self) -> None:  # noqa: N802 (FreeCAD's API)
        """Ask for the file and add the polyhedron."""
        from .egi import make_polyhedron_from_egi

        _, qtgui = gui.qt()
        path, _ = qtgui.QFileDialog.getOpenFileName(
            Gui.getMainWindow(),
            "Polyhedron from EGI",
            "",
            "EGI tables (*.csv *.json)",
        )
        if not path:
            return
        try:
            obj = make_polyhedron_from_egi(path)
        except FacetizeError as error:
            gui.show_error("Polyhedron from EGI", str(error))
            return
        gui.show_message(f"{obj.Label}: {obj.FaceCount} faces, volume {obj.Volume:.6g}")


def register() -> None:
    """Add the commands to FreeCAD (once)."""
    known = set(Gui.listCommands())
    for name, command in zip(
        COMMANDS,
        (
            FacetizeCommand(),
            VoxelPreviewCommand(),
            ExportStepCommand(),
            ToggleSegmentsCommand(),
            PolyhedronFromEgiCommand(),
        ),
    ):
        if name not in known:
            Gui.addCommand(name, command)
