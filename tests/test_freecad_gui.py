"""The FreeCAD workbench in the GUI: ``xvfb-run freecad`` with a script, its own process.

One FreeCAD session activates the workbench, checks its toolbar and menu, runs the
commands on selections through their task panels (errors, cancel, Facetize, segment
colours, Voxel preview, undo, Export simplified STEP) and saves screenshots as test
artifacts (``$FACETIZE_TEST_ARTIFACTS``, default ``build/test-artifacts``): the 3D view
(``freecad-view.png``) and the whole window (``freecad-window.png``, the README's).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from test_freecad_headless import REPO, install_workbench, run_script

ARTIFACTS = Path(os.environ.get("FACETIZE_TEST_ARTIFACTS", REPO / "build" / "test-artifacts"))

SESSION = """
import FreeCADGui as Gui
import Part
from PySide import QtCore, QtGui

ARTIFACTS = {artifacts!r}

def pump(times=30):
    for _ in range(times):
        QtGui.QApplication.processEvents()

def names(doc):
    return sorted(o.Name for o in doc.Objects)

def bracket():
    shape = Part.makeBox(60, 40, 8).fuse(Part.makeBox(8, 40, 40)).removeSplitter()
    shape = shape.cut(Part.makeBox(30, 20, 4, App.Vector(20, 10, 4)))
    top = [
        e for e in shape.Edges
        if e.BoundBox.XLength < 1e-9 and e.BoundBox.ZLength < 1e-9
        and abs(e.BoundBox.XMin) < 1e-9 and abs(e.BoundBox.ZMin - 40) < 1e-9
    ]
    shape = shape.makeChamfer(5, top)
    shape.rotate(App.Vector(0, 0, 0), App.Vector(0, 0, 1), 20)
    return shape

def main():
    window = Gui.getMainWindow()
    window.showNormal()
    window.resize(1280, 800)
    window.move(0, 0)
    out["listed"] = "FacetizeWorkbench" in Gui.listWorkbenches()
    Gui.activateWorkbench("FacetizeWorkbench")
    pump()
    out["active"] = Gui.activeWorkbench().name()
    from facetize_workbench import api, commands, gui, taskpanel

    out["commands"] = [name for name in commands.COMMANDS if name in Gui.listCommands()]
    toolbars = {{bar.windowTitle(): [a.text() for a in bar.actions() if a.text()]
                for bar in window.findChildren(QtGui.QToolBar)}}
    out["toolbar"] = toolbars.get("facetize")
    out["menu"] = None
    for action in window.menuBar().actions():
        if action.text() == "&facetize":
            out["menu"] = [a.text() for a in action.menu().actions() if a.text()]

    errors = []
    gui.show_error = lambda title, message: errors.append([title, message])
    doc = App.newDocument("gui")
    box = doc.addObject("Part::Feature", "Box")
    box.Shape = Part.makeBox(40, 30, 20).cut(Part.makeBox(12, 10, 20, App.Vector(14, 10, 0)))
    plate = doc.addObject("Part::Feature", "Plate")
    plate.Shape = Part.makePlane(10, 10, App.Vector(0, 0, -20))
    doc.recompute()
    pump()

    # errors: nothing selected, a face selected, export without results
    Gui.Selection.clearSelection()
    Gui.runCommand("Facetize_Facetize")
    out["empty"] = errors[-1] if errors else None
    out["panel_after_error"] = bool(Gui.Control.activeDialog())
    Gui.Selection.addSelection(plate)
    Gui.runCommand("Facetize_Facetize")
    out["face"] = errors[-1]
    Gui.Selection.clearSelection()
    Gui.Selection.addSelection(box)
    Gui.runCommand("Facetize_ExportStep")
    out["export_nothing"] = errors[-1]

    # Facetize on the selection, through the task panel; first cancelled
    Gui.runCommand("Facetize_Facetize")
    panel = taskpanel.ACTIVE
    out["panel"] = panel is not None and bool(Gui.Control.activeDialog())
    panel.resolution.setValue(32)
    out["estimate"] = panel.estimate.text()
    out["pitch_shown"] = panel.pitch.value()
    before = (names(doc), doc.UndoCount, box.ViewObject.Visibility)
    real = gui.ProgressDialog.cancelled
    gui.ProgressDialog.cancelled = property(lambda self: self.done >= 3)
    out["cancel_accept"] = panel.accept()
    gui.ProgressDialog.cancelled = real
    out["cancel_unchanged"] = before == (names(doc), doc.UndoCount, box.ViewObject.Visibility)
    out["panel_open_after_cancel"] = bool(Gui.Control.activeDialog())
    out["accepted"] = panel.accept()
    out["panel_closed"] = not Gui.Control.activeDialog()
    pump()
    results = [o for o in doc.Objects if api.results_in([o])]
    result = results[0]
    out["result"] = {{
        "count": len(results), "faces": result.FaceCount, "valid": result.Shape.isValid(),
        "solids": len(result.Shape.Solids), "source": result.Source.Name,
        "bound": result.DistanceBound.Value, "volume": result.Shape.Volume,
        "source_visible": box.ViewObject.Visibility, "resolution": result.Resolution,
        "colours": len({{tuple(c) for c in result.ViewObject.DiffuseColor}}),
        "colour_count": len(result.ViewObject.DiffuseColor),
        "undo": list(doc.UndoNames), "tree_children": [
            o.Name for o in result.ViewObject.claimChildren()],
    }}

    # segment colours off and on again
    Gui.Selection.clearSelection()
    Gui.Selection.addSelection(result)
    Gui.runCommand("Facetize_ToggleSegments")
    pump()
    out["segments_off"] = [result.ViewObject.ShowSegments,
                           len({{tuple(c) for c in result.ViewObject.DiffuseColor}})]
    Gui.runCommand("Facetize_ToggleSegments")
    out["segments_on"] = [result.ViewObject.ShowSegments,
                          len({{tuple(c) for c in result.ViewObject.DiffuseColor}})]

    # export the selected result through the command (the file dialog answered)
    step = os.path.join(os.getcwd(), "gui.step")
    QtGui.QFileDialog.getSaveFileName = staticmethod(lambda *args, **kwargs: (step, ""))
    Gui.runCommand("Facetize_ExportStep")
    read = Part.read(step)
    out["export"] = [len(read.Solids), read.isValid()]

    # voxel preview through its panel, then undone
    Gui.Selection.clearSelection()
    Gui.Selection.addSelection(box)
    Gui.runCommand("Facetize_VoxelPreview")
    preview_panel = taskpanel.ACTIVE
    preview_panel.resolution.setValue(16)
    out["preview_accepted"] = preview_panel.accept()
    previews = [o for o in doc.Objects if o.TypeId == "Mesh::Feature"]
    out["preview"] = [len(previews), previews[0].Mesh.isSolid() if previews else None]
    Gui.runCommand("Std_Undo")
    out["preview_undone"] = not [o for o in doc.Objects if o.TypeId == "Mesh::Feature"]
    out["errors"] = errors[3:]
    view = os.path.join(ARTIFACTS, "freecad-view.png")
    Gui.ActiveDocument.ActiveView.viewIsometric()
    Gui.SendMsgToActiveView("ViewFit")
    Gui.ActiveDocument.ActiveView.saveImage(view, 800, 600, "White")

    # the README's picture: a bracket, its result beside it, the panel on the source
    shot = App.newDocument("bracket")
    source = shot.addObject("Part::Feature", "Bracket")
    source.Shape = bracket()
    shot.recompute()
    from facetize_workbench import make_facetized
    proxy = make_facetized(source, resolution=48)
    out["bracket"] = [proxy.FaceCount, proxy.Shape.isValid(), proxy.VolumeError]
    proxy.Placement.Base = App.Vector(90, 0, 0)
    source.ViewObject.Visibility = True
    shot.recompute()
    Gui.Selection.clearSelection()
    Gui.Selection.addSelection(source)
    Gui.runCommand("Facetize_Facetize")
    taskpanel.ACTIVE.resolution.setValue(48)
    Gui.ActiveDocument.ActiveView.viewIsometric()
    Gui.SendMsgToActiveView("ViewFit")
    Gui.Selection.clearSelection()
    for dock in window.findChildren(QtGui.QDockWidget):
        if dock.isVisible() and dock.widget() is not None and dock.x() < 100:
            window.resizeDocks([dock], [340], QtCore.Qt.Horizontal)
    pump(40)
    Gui.SendMsgToActiveView("ViewFit")
    pump(80)
    screen = QtGui.QGuiApplication.primaryScreen().grabWindow(0)
    window_png = os.path.join(ARTIFACTS, "freecad-window.png")
    screen.copy(window.frameGeometry()).save(window_png)
    taskpanel.ACTIVE.reject()
    out["artifacts"] = [view, window_png]
"""


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> dict:
    assert shutil.which("xvfb-run"), "xvfb-run not found: install Debian's xvfb"
    home = tmp_path_factory.mktemp("freecad-gui-home")
    install_workbench(home)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    for name in ("freecad-view.png", "freecad-window.png"):
        (ARTIFACTS / name).unlink(missing_ok=True)
    body = SESSION.format(artifacts=str(ARTIFACTS))
    return run_script(body, home, tmp_path_factory.mktemp("gui"), gui=True, name="gui")


def test_workbench_activates_with_its_toolbar_and_menu(session: dict) -> None:
    assert session["listed"] is True
    assert session["active"] == "FacetizeWorkbench"
    assert session["commands"] == [
        "Facetize_Facetize",
        "Facetize_VoxelPreview",
        "Facetize_ExportStep",
        "Facetize_ToggleSegments",
        "Facetize_PolyhedronFromEgi",
    ]
    texts = [
        "Facetize",
        "Voxel preview",
        "Export simplified STEP",
        "Show segments",
        "Polyhedron from EGI",
    ]
    assert session["toolbar"] == texts
    assert session["menu"] == texts


def test_wrong_selections_give_clear_errors(session: dict) -> None:
    assert session["empty"][0] == "Facetize"
    assert "nothing is selected" in session["empty"][1]
    assert session["panel_after_error"] is False
    assert "Plate (Part::Feature)" in session["face"][1]
    assert "face with no solid" in session["face"][1]
    assert "no facetize result is selected" in session["export_nothing"][1]
    assert session["errors"] == []


def test_facetize_runs_on_the_selection(session: dict) -> None:
    assert session["panel"] is True
    assert "Box: 34 x 26 x 18\n    15,912 voxels, pitch 1.25 mm" in session["estimate"]
    assert "memory about" in session["estimate"]
    assert session["pitch_shown"] == pytest.approx(1.25)
    assert session["accepted"] is True and session["panel_closed"] is True
    result = session["result"]
    assert result["count"] == 1 and result["faces"] == 10 and result["resolution"] == 32
    assert result["valid"] and result["solids"] == 1
    assert result["bound"] == pytest.approx(2 * 1.25, abs=1e-6)
    assert result["volume"] == pytest.approx(21500)
    assert result["source"] == "Box" and result["source_visible"] is False
    assert result["tree_children"] == ["Box"]
    assert result["undo"][0] == "Facetize"
    assert result["colour_count"] == 10 and result["colours"] == 10


def test_cancel_leaves_the_document_unchanged(session: dict) -> None:
    assert session["cancel_accept"] is False
    assert session["cancel_unchanged"] is True
    assert session["panel_open_after_cancel"] is True


def test_segment_colours_toggle(session: dict) -> None:
    assert session["segments_off"] == [False, 1]
    assert session["segments_on"] == [True, 10]


def test_export_and_voxel_preview_commands(session: dict) -> None:
    assert session["export"] == [1, True]
    assert session["preview_accepted"] is True
    assert session["preview"] == [1, True]
    assert session["preview_undone"] is True


def test_screenshots_are_saved(session: dict) -> None:
    faces, valid, volume_error = session["bracket"]
    assert valid and faces >= 12 and volume_error < 0.1
    for path in map(Path, session["artifacts"]):
        assert path.is_file() and path.stat().st_size > 2_000, path
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
