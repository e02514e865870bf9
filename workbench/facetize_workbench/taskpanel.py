"""The task panel of Facetize and Voxel preview: settings with live grid estimates."""

from __future__ import annotations

import math
from typing import Any, Optional

import FreeCAD as App  # noqa: N813 (FreeCAD's own convention)
import FreeCADGui as Gui  # noqa: N813

from facetize.errors import FacetizeError

from . import api, engine, gui
from .paths import icon
from .progress import Cancelled

#: Where the last settings are kept between sessions.
PARAMETERS = "User parameter:BaseApp/Preferences/Mod/facetize"
#: The panel open now (for macros and tests), or None.
ACTIVE: Optional[TaskPanel] = None


def _size(count: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if count < 1024 or unit == "GiB":
            return f"{count:.0f} {unit}" if unit == "B" else f"{count:.1f} {unit}"
        count /= 1024.0
    return f"{count:.1f} GiB"


class TaskPanel:
    """Settings of a run on the selected objects, with the grid each would need.

    Parameters
    ----------
    pairs : list of (App.DocumentObject, engine.Source)
        The selected objects, already read (so they are valid inputs).
    mode : {"facetize", "preview"}
        What OK does: add results, or add voxel previews.
    """

    def __init__(self, pairs: list[tuple[Any, engine.Source]], mode: str = "facetize") -> None:
        self.pairs = pairs
        self.mode = mode
        self.form = self._build()
        self.update()

    # ------------------------------------------------------------------ widgets

    def _build(self) -> Any:
        _, qtgui = gui.qt()
        preview = self.mode == "preview"
        form = qtgui.QWidget()
        form.setWindowTitle("Voxel preview" if preview else "Facetize")
        form.setWindowIcon(qtgui.QIcon(icon("voxel_preview.svg" if preview else "facetize.svg")))
        column = qtgui.QVBoxLayout(form)
        self.sources = qtgui.QLabel(", ".join(obj.Label for obj, _ in self.pairs))
        self.sources.setWordWrap(True)
        column.addWidget(self.sources)

        parameters = App.ParamGet(PARAMETERS)
        size = qtgui.QGroupBox("Voxel size")
        grid = qtgui.QGridLayout(size)
        self.by_resolution = qtgui.QRadioButton("Resolution")
        self.by_pitch = qtgui.QRadioButton("Pitch")
        self.resolution = qtgui.QSpinBox()
        self.resolution.setRange(4, 4096)
        self.resolution.setSingleStep(8)
        self.resolution.setValue(parameters.GetInt("Resolution", engine.DEFAULT_RESOLUTION))
        self.resolution.setToolTip("Voxels along the largest extent of each object")
        self.pitch = qtgui.QDoubleSpinBox()
        self.pitch.setDecimals(4)
        self.pitch.setRange(1e-4, 1e6)
        self.pitch.setSuffix(" mm")
        self.pitch.setToolTip("Voxel edge length")
        self.extent = max(source.extent for _, source in self.pairs)
        self.pitch.setValue(max(1e-4, self.extent / self.resolution.value()))
        grid.addWidget(self.by_resolution, 0, 0)
        grid.addWidget(self.resolution, 0, 1)
        grid.addWidget(self.by_pitch, 1, 0)
        grid.addWidget(self.pitch, 1, 1)
        column.addWidget(size)
        if parameters.GetString("SizeMode", "Resolution") == "Pitch":
            self.by_pitch.setChecked(True)
        else:
            self.by_resolution.setChecked(True)

        options = qtgui.QFormLayout()
        self.thickness = qtgui.QLineEdit(parameters.GetString("Thickness", "1"))
        self.thickness.setToolTip(
            "Digital-plane thickness as a multiple of the naive plane: 1, 2, 3/2 "
            "(thicker for noisy input)"
        )
        self.fill = qtgui.QComboBox()
        self.fill.addItems(["auto", "parity", "winding"])
        self.fill.setToolTip(
            "Meshes: parity for closed meshes, winding for open ones, auto picks either"
        )
        if not preview:
            options.addRow("Thickness:", self.thickness)
        options.addRow("Fill:", self.fill)
        column.addLayout(options)

        estimate = qtgui.QGroupBox("Estimated grid")
        self.estimate = qtgui.QLabel()
        self.estimate.setWordWrap(True)
        qtgui.QVBoxLayout(estimate).addWidget(self.estimate)
        column.addWidget(estimate)
        if not preview:
            self.preview_button = qtgui.QPushButton("Preview voxels")
            self.preview_button.setToolTip("Add the voxel surface as a Mesh object first")
            self.preview_button.clicked.connect(self.preview)
            column.addWidget(self.preview_button)
        column.addStretch(1)

        self.resolution.valueChanged.connect(lambda *_: self._chosen(self.by_resolution))
        self.pitch.valueChanged.connect(lambda *_: self._chosen(self.by_pitch))
        self.by_resolution.toggled.connect(self.update)
        self.thickness.textChanged.connect(self.update)
        return form

    def _chosen(self, button: Any) -> None:
        """Make the edited spin box's radio button the size mode."""
        if not button.isChecked():
            button.setChecked(True)  # updates through `toggled`
        else:
            self.update()

    def _sync(self) -> None:
        """Show in the other spin box what the chosen one amounts to."""
        shown = self.pitch if self.by_resolution.isChecked() else self.resolution
        shown.blockSignals(True)
        try:
            if self.by_resolution.isChecked():
                self.pitch.setValue(max(1e-4, self.extent / self.resolution.value()))
            else:
                voxels = math.ceil(self.extent / self.pitch.value() - 1e-9)
                self.resolution.setValue(min(max(4, voxels), self.resolution.maximum()))
        finally:
            shown.blockSignals(False)

    # ------------------------------------------------------------------ values

    def settings(self) -> engine.Settings:
        """Return the settings the panel shows (raises `InputError` for bad ones)."""
        if self.by_pitch.isChecked():
            return engine.Settings.make(
                pitch=self.pitch.value(),
                thickness=self.thickness.text().strip(),
                fill=self.fill.currentText(),
            )
        return engine.Settings.make(
            resolution=self.resolution.value(),
            thickness=self.thickness.text().strip(),
            fill=self.fill.currentText(),
        )

    def update(self, *_: object) -> None:
        """Refresh the estimated grid size and memory."""
        self._sync()
        try:
            settings = self.settings()
            lines, total = [], 0
            for obj, source in self.pairs:
                frame = engine.plan(source, settings)
                total += frame.memory()
                size = " x ".join(str(n) for n in frame.shape)
                lines.append(f"{obj.Label}: {size}")
                lines.append(f"    {frame.voxels:,} voxels, pitch {frame.pitch:.4g} mm")
            lines.append(f"memory about {_size(total)}")
            self.estimate.setStyleSheet("")
            self.estimate.setText("\n".join(lines))
        except FacetizeError as error:
            self.estimate.setStyleSheet("color: #c00")
            self.estimate.setText(str(error))

    def _remember(self, settings: engine.Settings) -> None:
        parameters = App.ParamGet(PARAMETERS)
        parameters.SetInt("Resolution", self.resolution.value())
        parameters.SetString("SizeMode", "Pitch" if settings.pitch is not None else "Resolution")
        parameters.SetString("Thickness", settings.thickness_text)

    # ------------------------------------------------------------------ actions

    def preview(self) -> bool:
        """Add voxel previews of the objects; return whether it happened."""
        try:
            settings = self.settings()
            results = gui.preview_with_dialog(self.pairs, settings)
            objects = [obj for obj, _, _ in results]
            meshes = [_freecad_mesh(mesh) for _, mesh, _ in results]
            api.create_previews(objects, meshes, [grid for _, _, grid in results], True)
        except Cancelled:
            gui.show_message("voxel preview cancelled; nothing was changed")
            return False
        except FacetizeError as error:
            gui.show_error("Voxel preview", str(error))
            return False
        self._remember(settings)
        return True

    def run(self) -> bool:
        """Add the results; return whether it happened (False if cancelled or failed)."""
        try:
            settings = self.settings()
            results = gui.facetize_with_dialog(self.pairs, settings)
            features = api.create_features(results)
        except Cancelled:
            gui.show_message("facetize cancelled; nothing was changed")
            return False
        except FacetizeError as error:
            gui.show_error("Facetize", str(error))
            return False
        self._remember(settings)
        for feature in features:
            gui.show_message(
                f"{feature.Label}: {feature.FaceCount} faces, volume error "
                f"{100 * feature.VolumeError:.3f} %, distance bound "
                f"{feature.DistanceBound.UserString}"
            )
        return True

    # ------------------------------------------------------------------ FreeCAD's API

    def accept(self) -> bool:
        """OK: run; close the panel only when it worked."""
        done = self.preview() if self.mode == "preview" else self.run()
        if done:
            self.close()
        return done

    def reject(self) -> bool:
        """Cancel: close, nothing changes."""
        self.close()
        return True

    def close(self) -> None:
        """Close the panel."""
        global ACTIVE
        ACTIVE = None
        Gui.Control.closeDialog()
        if App.ActiveDocument is not None:
            Gui.SendMsgToActiveView("ViewFit")

    def getStandardButtons(self) -> int:  # noqa: N802 (FreeCAD's API)
        """Offer OK and Cancel."""
        _, qtgui = gui.qt()
        return int(qtgui.QDialogButtonBox.Ok | qtgui.QDialogButtonBox.Cancel)


def _freecad_mesh(mesh: Any) -> Any:
    from facetize.backends import freecad

    return freecad.to_freecad_mesh(mesh)


def open_panel(pairs: list[tuple[Any, engine.Source]], mode: str) -> TaskPanel:
    """Open the task panel for `pairs` (closing a facetize panel left open)."""
    global ACTIVE
    panel = TaskPanel(pairs, mode)
    Gui.Control.showDialog(panel)
    ACTIVE = panel
    return panel
