"""GUI helpers: error reports, and runs behind a progress dialog that can be cancelled.

The long part of a run (voxels, segments, facets: numpy and the Rust core, which
releases the GIL) goes to a worker thread while FreeCAD's thread keeps the progress
dialog alive; tessellation and the B-rep stay on FreeCAD's thread. Cancel stops waiting
at once and drops the worker's result: the document is not touched until every source
has finished.
"""

from __future__ import annotations

import threading
from typing import Any, Callable

import FreeCAD as App  # noqa: N813 (FreeCAD's own convention)
import FreeCADGui as Gui  # noqa: N813

from . import engine
from .progress import Cancelled

#: Stage names as the progress dialog shows them.
STAGE_TEXT = {
    "tessellate": "tessellating",
    "voxelise": "voxelising",
    "surfels": "finding the voxel surface",
    "segment": "segmenting into digital planes",
    "facets": "building the facets",
    "brep": "building the solid",
}


def qt() -> tuple[Any, Any]:
    """Return FreeCAD's ``(QtCore, QtGui)`` (QtGui holds the widgets too)."""
    from PySide import QtCore, QtGui

    return QtCore, QtGui


def show_error(title: str, message: str) -> None:
    """Report an error: on the Report view and in a message box."""
    App.Console.PrintError(f"facetize: {message}\n")
    _, qtgui = qt()
    qtgui.QMessageBox.critical(Gui.getMainWindow(), title, message)


def show_message(message: str) -> None:
    """Print a message on the Report view and the status bar."""
    App.Console.PrintMessage(f"facetize: {message}\n")
    bar = Gui.getMainWindow().statusBar()
    if bar is not None:
        bar.showMessage(message, 8000)


class ProgressDialog:
    """A modal progress dialog over the stages of all the runs of one command.

    Parameters
    ----------
    title : str
        The dialog's text before the first stage.
    steps : int
        Stages in all.
    """

    def __init__(self, title: str, steps: int) -> None:
        qtcore, qtgui = qt()
        self.dialog = qtgui.QProgressDialog(title, "Cancel", 0, steps, Gui.getMainWindow())
        self.dialog.setWindowTitle("facetize")
        self.dialog.setWindowModality(qtcore.Qt.WindowModal)
        self.dialog.setMinimumDuration(0)
        self.dialog.setAutoClose(False)
        self.dialog.setAutoReset(False)
        self.done = 0
        self.name = ""
        self.dialog.show()
        self.pump()

    def pump(self) -> None:
        """Let the GUI paint and take the Cancel click."""
        qtcore, qtgui = qt()
        qtgui.QApplication.processEvents(qtcore.QEventLoop.AllEvents, 50)

    @property
    def cancelled(self) -> bool:
        """Whether Cancel was pressed."""
        return bool(self.dialog.wasCanceled())

    def stage(self, stage: str) -> None:
        """Show `stage` of the current source; raise `Cancelled` if Cancel was pressed."""
        if self.cancelled:
            raise Cancelled(f"{self.name}: cancelled before {stage}")
        self.dialog.setLabelText(f"{self.name}: {STAGE_TEXT.get(stage, stage)}")
        self.dialog.setValue(min(self.done, self.dialog.maximum()))
        self.done += 1
        self.pump()

    def close(self) -> None:
        """Close the dialog."""
        self.dialog.close()
        self.dialog.deleteLater()


def in_worker(work: Callable[[Callable[[str], None]], Any], dialog: ProgressDialog) -> Any:
    """Run ``work(progress)`` on a worker thread while the dialog stays responsive.

    Raises
    ------
    Cancelled
        As soon as Cancel is pressed (the worker's result is then dropped).
    """
    cancel = threading.Event()
    stages: list[str] = []
    outcome: dict[str, Any] = {}

    def progress(stage: str) -> None:
        if cancel.is_set():
            raise Cancelled(f"cancelled before {stage}")
        stages.append(stage)

    def target() -> None:
        try:
            outcome["value"] = work(progress)
        except BaseException as error:  # handed to FreeCAD's thread below
            outcome["error"] = error

    worker = threading.Thread(target=target, name="facetize", daemon=True)
    worker.start()
    shown = 0
    while worker.is_alive():
        worker.join(0.03)
        while shown < len(stages):
            dialog.stage(stages[shown])
            shown += 1
        dialog.pump()
        if dialog.cancelled:
            cancel.set()
            raise Cancelled(f"{dialog.name}: cancelled")
    while shown < len(stages):
        dialog.stage(stages[shown])
        shown += 1
    if "error" in outcome:
        raise outcome["error"]
    return outcome["value"]


def facetize_with_dialog(
    pairs: list[tuple[Any, engine.Source]], settings: engine.Settings
) -> list[tuple[Any, engine.Built]]:
    """Run every source behind one progress dialog; return ``(object, built)`` pairs.

    Raises
    ------
    Cancelled
        When Cancel was pressed; nothing was changed.
    """
    dialog = ProgressDialog("facetize", len(pairs) * len(engine.STAGES))
    try:
        results = []
        for obj, source in pairs:
            dialog.name = obj.Label
            engine.prepare(source, settings, dialog.stage)

            def work(progress: Callable[[str], None], source: engine.Source = source) -> Any:
                return engine.compute(source, settings, progress)

            computed = in_worker(work, dialog)
            results.append((obj, engine.build(computed, dialog.stage)))
        return results
    finally:
        dialog.close()


def preview_with_dialog(
    pairs: list[tuple[Any, engine.Source]], settings: engine.Settings
) -> list[tuple[Any, Any, Any]]:
    """Compute the voxel surfaces behind a progress dialog: ``(object, mesh, grid)``."""
    dialog = ProgressDialog("voxel preview", len(pairs) * len(engine.PREVIEW_STAGES))
    try:
        results = []
        for obj, source in pairs:
            dialog.name = obj.Label
            engine.prepare(source, settings, dialog.stage)

            def work(progress: Callable[[str], None], source: engine.Source = source) -> Any:
                grid, _ = engine.voxels(source, settings, progress)
                return engine.surfel_mesh(engine.surface(grid, source, progress)), grid

            mesh, grid = in_worker(work, dialog)
            results.append((obj, mesh, grid))
        return results
    finally:
        dialog.close()
