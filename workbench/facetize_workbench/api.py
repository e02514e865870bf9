"""The workbench's functions for the Python console, macros and ``freecadcmd``.

`make_facetized`, `make_voxel_preview` and `export_step` are what the toolbar commands
call; none of them needs the GUI.
"""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Any, Callable, Optional, Union

import FreeCAD as App  # noqa: N813 (FreeCAD's own convention)

from facetize.errors import FacetizeError, InputError, named
from facetize.segment import ThicknessLike

from . import engine
from .feature import Facetized, attach_view_provider, is_facetized
from .progress import Cancelled, FreeCADProgress

ProgressCallback = Callable[[str], None]
STEP_SUFFIXES = (".step", ".stp")


# --------------------------------------------------------------------------- feature inputs


def settings_of(obj: Any) -> engine.Settings:
    """Return the `engine.Settings` that a result feature's properties describe.

    Raises
    ------
    InputError
        For a bad Thickness, Resolution or Pitch, naming the feature.
    """
    try:
        if obj.SizeMode == "Pitch":
            return engine.Settings.make(
                pitch=obj.Pitch.Value, thickness=obj.Thickness, fill=obj.Fill
            )
        return engine.Settings.make(
            resolution=obj.Resolution, thickness=obj.Thickness, fill=obj.Fill
        )
    except FacetizeError as error:
        raise named(f"{obj.Label} ({obj.TypeId})", error) from error


def input_key(obj: Any) -> tuple:
    """Return what a result depends on: its source's name and its settings."""
    source = getattr(obj, "Source", None)
    return (None if source is None else source.Name, settings_of(obj))


def run_for(obj: Any) -> engine.Built:
    """Run the pipeline for a result feature (its ``execute``), with FreeCAD's progress."""
    if obj.Source is None:
        raise InputError(f"{obj.Label} ({obj.TypeId}): its Source is not set")
    settings = settings_of(obj)
    source = engine.read_source(obj.Source)
    with FreeCADProgress(f"facetize {obj.Source.Label}", len(engine.STAGES)) as progress:
        return engine.run(source, settings, progress)


# --------------------------------------------------------------------------- documents


def _objects(source: Any) -> list[Any]:
    """Return the source objects of a call: one object, or a list of them."""
    objects = list(source) if isinstance(source, (list, tuple)) else [source]
    if not objects:
        raise InputError("nothing to facetize: the selection is empty")
    for obj in objects:
        if obj is None:
            raise InputError("nothing to facetize: no object given")
        if not isinstance(obj, App.DocumentObject):
            engine.read_source(obj)  # names what it is if it is no input at all
            raise InputError(
                f"{type(obj).__module__}.{type(obj).__name__}: not a document object; add it "
                "to a document first (e.g. Part.show(shape))"
            )
        if obj.Document is not objects[0].Document:
            raise InputError(f"{obj.Label}: not in the same document as {objects[0].Label}")
    return objects


@contextmanager
def transaction(doc: Any, name: str) -> Any:
    """Group document changes into one undo step; undo them all if the body fails.

    Joins the caller's transaction when one is already open (a macro's own).
    """
    own = not doc.HasPendingTransaction
    if own:
        doc.openTransaction(name)
    try:
        yield
    except BaseException:
        if own:
            doc.abortTransaction()
        raise
    if own:
        doc.commitTransaction()


def _hide(obj: Any) -> None:
    view = getattr(obj, "ViewObject", None) if App.GuiUp else None
    if view is not None:
        view.Visibility = False
    elif "Visibility" in obj.PropertiesList:
        obj.Visibility = False


def create_features(pairs: Sequence[tuple[Any, engine.Built]]) -> list[Any]:
    """Add one result feature per ``(source, built)`` pair in one transaction.

    The features take their precomputed result (no second run), the sources are hidden.
    If anything fails, whatever was added is removed again.
    """
    if not pairs:
        return []
    doc = pairs[0][0].Document
    created: list[Any] = []
    hidden: list[tuple[Any, bool]] = []
    try:
        with transaction(doc, "Facetize"):
            for source, built in pairs:
                feature = doc.addObject("Part::FeaturePython", "Facetized")
                created.append(feature)
                Facetized(feature)
                attach_view_provider(feature)
                settings = built.computed.settings
                feature.Label = f"{source.Label} facetized"
                feature.Source = source
                if settings.pitch is not None:
                    feature.SizeMode = "Pitch"
                    feature.Pitch = settings.pitch
                else:
                    feature.SizeMode = "Resolution"
                    feature.Resolution = built.report["resolution"]
                feature.Thickness = settings.thickness_text
                feature.Fill = settings.fill
                feature.Proxy.set_pending(built, input_key(feature))
                hidden.append((source, bool(getattr(source, "Visibility", True))))
                _hide(source)
            doc.recompute(created)
            for feature in created:
                if "Invalid" in feature.State or "Error" in feature.State:
                    raise FacetizeError(f"{feature.Label}: the result could not be stored")
    except BaseException:
        for feature in created:
            if doc.getObject(feature.Name) is not None:
                doc.removeObject(feature.Name)
        for source, visible in hidden:
            source.Visibility = visible
        raise
    return created


def _progress_for(source: engine.Source, given: Optional[ProgressCallback], steps: int) -> Any:
    if given is not None:
        return nullcontext(given)
    return FreeCADProgress(f"facetize {source.name}", steps)


def make_facetized(
    source: Any,
    resolution: Optional[int] = None,
    pitch: Optional[float] = None,
    thickness: ThicknessLike = (1, 1),
    *,
    fill: str = "auto",
    progress: Optional[ProgressCallback] = None,
) -> Union[Any, list[Any]]:
    """Simplify a Part solid, Mesh or Points object into a parametric planar solid.

    The result is a ``Part::FeaturePython`` linked to `source` (its ``Source``), with the
    inputs ``SizeMode``, ``Resolution``, ``Pitch``, ``Thickness``, ``Fill`` and the
    read-only figures ``FaceCount``, ``Segments``, ``VolumeError``, ``DistanceBound``,
    ``GridShape``, ``Valid``; change an input and recompute to re-run it. The source is
    hidden, not deleted. All of it is one undo step.

    Parameters
    ----------
    source : App.DocumentObject or list of App.DocumentObject
        A Part feature holding solids, a Mesh feature or a Points feature (or several,
        in one document: one result each).
    resolution : int, optional
        Voxels along the largest extent (default 128). Exclusive with `pitch`.
    pitch : float, optional
        Voxel edge length in model units.
    thickness : (int, int) or int or str, default (1, 1)
        Digital-plane thickness as a multiple of the naive plane (thicker for noise).
    fill : {"auto", "parity", "winding"}
        How meshes are filled (see `facetize.voxelise`).
    progress : callable, optional
        Called with each stage's name before it runs; raise `Cancelled` in it to stop.
        Default: FreeCAD's progress indicator (Esc in the GUI cancels).

    Returns
    -------
    App.DocumentObject or list of App.DocumentObject
        The result, or a list of results when `source` is a list.

    Raises
    ------
    InputError
        For an empty selection, a non-solid, bad settings; the message names the object.
    ResourceError
        When the grid would not fit in memory or there are too many planes.
    Cancelled
        When the run was stopped; the document is then unchanged.

    Examples
    --------
    >>> import FreeCAD as App, Part
    >>> from facetize_workbench import make_facetized
    >>> doc = App.newDocument()
    >>> box = doc.addObject("Part::Feature", "Box")
    >>> box.Shape = Part.makeBox(40, 30, 20).cut(Part.makeBox(10, 10, 20, App.Vector(15, 10, 0)))
    >>> make_facetized(box, resolution=32).FaceCount
    10
    """
    settings = engine.Settings.make(resolution, pitch, thickness, fill)
    objects = _objects(source)
    sources = [engine.read_source(obj) for obj in objects]
    for item in sources:
        engine.plan(item, settings)  # refuse a grid that does not fit before any work
    pairs = []
    for obj, item in zip(objects, sources):
        with _progress_for(item, progress, len(engine.STAGES)) as callback:
            pairs.append((obj, engine.run(item, settings, callback)))
    features = create_features(pairs)
    return features if isinstance(source, (list, tuple)) else features[0]


def make_voxel_preview(
    source: Any,
    resolution: Optional[int] = None,
    pitch: Optional[float] = None,
    *,
    fill: str = "auto",
    progress: Optional[ProgressCallback] = None,
) -> Union[Any, list[Any]]:
    """Show the voxel surface that Facetize would segment, as a Mesh object.

    Parameters
    ----------
    source : App.DocumentObject or list of App.DocumentObject
        As for `make_facetized`.
    resolution, pitch : int or float, optional
        As for `make_facetized`.
    fill : {"auto", "parity", "winding"}
        How meshes are filled.
    progress : callable, optional
        As for `make_facetized`.

    Returns
    -------
    Mesh::Feature or list of Mesh::Feature
        Named ``<label> voxels``: two triangles per boundary face of the voxels.
    """
    from facetize.backends import freecad

    settings = engine.Settings.make(resolution, pitch, (1, 1), fill)
    objects = _objects(source)
    sources = [engine.read_source(obj) for obj in objects]
    for item in sources:
        engine.plan(item, settings)
    meshes = []
    for item in sources:
        with _progress_for(item, progress, len(engine.PREVIEW_STAGES)) as callback:
            meshes.append(engine.preview(item, settings, callback))
    return create_previews(
        objects,
        [freecad.to_freecad_mesh(mesh) for mesh, _ in meshes],
        [grid for _, grid in meshes],
        isinstance(source, (list, tuple)),
    )


def create_previews(objects: list[Any], meshes: list[Any], grids: list[Any], many: bool) -> Any:
    """Add one ``Mesh::Feature`` per source in one transaction; return it (or the list)."""
    doc = objects[0].Document
    created = []
    with transaction(doc, "Voxel preview"):
        for obj, mesh, grid in zip(objects, meshes, grids):
            feature = doc.addObject("Mesh::Feature", "Voxels")
            feature.Label = f"{obj.Label} voxels"
            feature.Mesh = mesh
            shape = " x ".join(str(n) for n in grid.shape)
            feature.Label2 = f"voxel preview: {shape} voxels, pitch {grid.pitch:.4g}"
            if App.GuiUp and feature.ViewObject is not None:
                feature.ViewObject.ShapeColor = (0.95, 0.65, 0.25)
            created.append(feature)
        doc.recompute(created)
    return created if many else created[0]


def results_in(objects: Sequence[Any]) -> list[Any]:
    """Return the facetize results among `objects` (a selection), in order."""
    return [obj for obj in objects if is_facetized(obj)]


def export_step(objects: Any, path: Union[str, Path]) -> Path:
    """Write facetize results to one STEP file (one named solid each), atomically.

    Parameters
    ----------
    objects : App.DocumentObject or list of App.DocumentObject
        Results of `make_facetized`.
    path : str or Path
        A ``.step`` or ``.stp`` file.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    InputError
        When nothing is given, an object is not a facetize result or has no valid
        shape, or the extension is not STEP.
    OutputError
        When the file cannot be written.
    """
    from facetize.export import check_output_path, write_atomically

    items = list(objects) if isinstance(objects, (list, tuple)) else [objects]
    if not items or any(obj is None for obj in items):
        raise InputError("nothing to export: select one or more facetize results")
    for obj in items:
        if not is_facetized(obj):
            what = f"{obj.Label} ({obj.TypeId})" if hasattr(obj, "TypeId") else repr(obj)
            raise InputError(f"{what}: not a facetize result; select results of Facetize")
        if obj.Shape.isNull() or not obj.Shape.Solids:
            raise InputError(f"{obj.Label}: has no solid yet (recompute it first)")
    target = check_output_path(path, STEP_SUFFIXES)

    def write(temporary: Path) -> None:
        if App.GuiUp:
            import ImportGui  # keeps the segment colours

            ImportGui.export(items, str(temporary))
        else:
            import Import

            Import.export(items, str(temporary))

    return write_atomically(target, write)


__all__ = [
    "Cancelled",
    "create_features",
    "export_step",
    "make_facetized",
    "make_voxel_preview",
    "results_in",
    "run_for",
    "settings_of",
]
