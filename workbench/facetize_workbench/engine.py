"""The pipeline as the workbench runs it, on FreeCAD's own kernel.

A run has three parts, so that the GUI can keep the long middle one off its thread:

1. `read_source` and `prepare` (FreeCAD's thread: they read the document and tessellate
   with ``Part``): a `Source` and its `Mesh` (or points).
2. `compute` (any thread: numpy and the Rust core only): voxels, surfels, digital-plane
   segments, facets, report figures.
3. `build` (FreeCAD's thread): the ``Part.Solid`` and its check.

`run` chains them. Every stage calls ``progress(stage)`` first; a progress callback
stops the run by raising `Cancelled`, and nothing of the document is touched before
`build` has succeeded.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Optional

import numpy as np

from facetize import FacetModel, Mesh, Segmentation, Surfels, VoxelGrid
from facetize.errors import FacetizeError, InputError, named
from facetize.facet import build_facets
from facetize.segment import ThicknessLike, parse_thickness, segment_planes
from facetize.surface import surfels as find_surfels
from facetize.types import DIRECTIONS
from facetize.voxel import (
    DEFAULT_RESOLUTION,
    FILL_MODES,
    GridFrame,
    check_memory,
    check_pitch,
    check_resolution,
    choose_fill,
    choose_pitch,
    grid_frame,
    voxelise,
)

from .progress import Cancelled

#: Tessellation deflection per pitch: a tenth of a voxel, so it never dominates.
DEFLECTION_PER_PITCH = 0.1
#: The stages of a run from a Part solid, in order (meshes and points skip some).
STAGES = ("tessellate", "voxelise", "surfels", "segment", "facets", "brep")
#: The stages of a voxel preview.
PREVIEW_STAGES = ("tessellate", "voxelise", "surfels")

Progress = Callable[[str], None]


def _no_progress(stage: str) -> None:
    """Do nothing (the default progress callback)."""


# --------------------------------------------------------------------------- settings


def thickness_text(thickness: tuple[int, int]) -> str:
    """Return ``"1"``, ``"2"`` or ``"3/2"`` for a reduced thickness ``(p, q)``."""
    p, q = thickness
    return str(p) if q == 1 else f"{p}/{q}"


@dataclass(frozen=True)
class Settings:
    """How fine and how thick a run is.

    Attributes
    ----------
    resolution : int or None
        Voxels along the largest extent (used when `pitch` is None; default 128).
    pitch : float or None
        Voxel edge in model units (exclusive with `resolution`).
    thickness : (int, int)
        Digital-plane thickness ``p / q`` as a multiple of the naive plane.
    fill : str
        Meshes and solids: ``"auto"``, ``"parity"`` or ``"winding"`` (see `voxelise`).
    max_memory : int or None
        Memory allowed for the voxel grid, in bytes (default 2 GiB).
    """

    resolution: Optional[int] = None
    pitch: Optional[float] = None
    thickness: tuple[int, int] = (1, 1)
    fill: str = "auto"
    max_memory: Optional[int] = None

    @classmethod
    def make(
        cls,
        resolution: object = None,
        pitch: object = None,
        thickness: ThicknessLike = (1, 1),
        fill: str = "auto",
        max_memory: Optional[int] = None,
    ) -> Settings:
        """Return checked settings.

        Raises
        ------
        InputError
            For both `resolution` and `pitch`, either out of range, a bad thickness or
            fill rule.
        """
        if resolution is not None and pitch is not None:
            raise InputError("give either resolution or pitch, not both")
        if fill not in FILL_MODES:
            raise InputError(f"fill must be one of {', '.join(FILL_MODES)}, got {fill!r}")
        return cls(
            resolution=None if resolution is None else check_resolution(resolution),
            pitch=None if pitch is None else check_pitch(pitch),
            thickness=parse_thickness(thickness),
            fill=fill,
            max_memory=max_memory,
        )

    @property
    def thickness_text(self) -> str:
        """The thickness as text: ``"1"``, ``"3/2"``."""
        return thickness_text(self.thickness)


# --------------------------------------------------------------------------- sources


@dataclass
class Source:
    """What a run reads from one document object (or bare shape, mesh or cloud).

    Attributes
    ----------
    name : str
        The object as errors name it, e.g. ``"Box (Part::Box)"``.
    kind : str
        ``"shape"`` (Part solids), ``"mesh"`` or ``"points"``.
    bounds : (2, 3) float64
        Bounding box, model units.
    shape : Part.Shape or None
        The solids (shapes only).
    mesh : Mesh or None
        The triangles (meshes at once; shapes after `prepare`).
    points : (n, 3) float64 or None
        The cloud (points only).
    volume : float or None
        The input volume (None for points: the grid's is used).
    faces_in : int or None
        Input B-rep faces (shapes only).
    """

    name: str
    kind: str
    bounds: np.ndarray
    shape: Any = None
    mesh: Optional[Mesh] = None
    points: Optional[np.ndarray] = None
    volume: Optional[float] = None
    faces_in: Optional[int] = None

    @property
    def extent(self) -> float:
        """Largest side of the bounding box."""
        return float((self.bounds[1] - self.bounds[0]).max())


def read_source(thing: object) -> Source:
    """Read a Part solid, a Mesh or a Points object (or a bare shape, mesh, cloud).

    Parameters
    ----------
    thing : App.DocumentObject or Part.Shape or Mesh.Mesh or Points.Points
        The input. Part objects must hold at least one solid.

    Returns
    -------
    Source
        Cheap to make: no tessellation yet (see `prepare`).

    Raises
    ------
    InputError
        For anything else, a shape without solid, an empty mesh or cloud; the message
        names the object.
    """
    from facetize.backends import freecad

    if thing is None:
        raise InputError("nothing to facetize: no object given")
    name = freecad.describe(thing)
    kind = freecad.source_kind(thing)
    if kind == "shape":
        # A copy without triangulation: its optimal box is the exact one (no display
        # mesh tolerance), and tessellating it leaves the source's display mesh alone.
        solids = freecad.solids_of(thing).copy(True, False)
        box = solids.optimalBoundingBox() if hasattr(solids, "optimalBoundingBox") else None
        box = box if box is not None and box.isValid() else solids.BoundBox
        bounds = np.array([[box.XMin, box.YMin, box.ZMin], [box.XMax, box.YMax, box.ZMax]])
        return Source(
            name, kind, bounds, shape=solids, volume=abs(solids.Volume), faces_in=len(solids.Faces)
        )
    if kind == "mesh":
        mesh = freecad.mesh_of(thing)
        return Source(name, kind, mesh.bounds(), mesh=mesh, volume=mesh.volume())
    points = freecad.points_of(thing)
    bounds = np.array([points.min(axis=0), points.max(axis=0)])
    return Source(name, kind, bounds, points=points)


def plan(source: Source, settings: Settings) -> GridFrame:
    """Return the grid a run would use: origin, pitch and size, before any work.

    Raises
    ------
    InputError
        For a bad pitch or resolution, or a part without extent.
    ResourceError
        When the grid would exceed the memory limit (the message suggests a pitch).
    """
    try:
        pitch = choose_pitch(source.extent, settings.pitch, settings.resolution)
        frame = grid_frame(source.bounds, pitch)
        check_memory(frame, settings.max_memory)
    except FacetizeError as error:
        raise named(source.name, error) from error
    return frame


def effective_resolution(source: Source, pitch: float) -> int:
    """Return the resolution that a pitch amounts to (voxels along the largest extent)."""
    return max(1, int(math.ceil(source.extent / pitch - 1e-9)))


def prepare(source: Source, settings: Settings, progress: Progress = _no_progress) -> Mesh | None:
    """Return the triangles to voxelise: a solid is tessellated now, at pitch / 10.

    Runs on FreeCAD's thread (it uses ``Part``). None for points.
    """
    if source.kind == "points":
        return None
    if source.kind == "mesh":
        return source.mesh
    from facetize.backends import freecad

    frame = plan(source, settings)
    progress("tessellate")
    try:
        source.mesh = freecad.mesh_of(source.shape, frame.pitch * DEFLECTION_PER_PITCH)
    except FacetizeError as error:
        raise named(source.name, error) from error
    return source.mesh


# --------------------------------------------------------------------------- compute


@dataclass
class Computed:
    """What `compute` gives: the facets and the figures of the run.

    Attributes
    ----------
    source : Source
        The input.
    settings : Settings
        The settings it ran with.
    grid : VoxelGrid
        The voxel model.
    segmentation : Segmentation
        The digital-plane segments.
    facets : FacetModel
        The planar model.
    report : dict
        ``pitch``, ``resolution``, ``grid_shape``, ``voxels``, ``surfels``, ``segments``,
        ``faces``, ``faces_in``, ``volume_in``, ``volume_out``, ``volume_error``,
        ``distance_bound``, ``distance_checked``, ``thickness``, ``fill``, ``timings``.
    """

    source: Source
    settings: Settings
    grid: VoxelGrid
    segmentation: Segmentation
    facets: FacetModel
    report: dict = field(default_factory=dict)


def points_grid(points: np.ndarray, frame: GridFrame) -> VoxelGrid:
    """Voxelise a point cloud: each point sets its voxel, enclosed voxels are filled.

    A voxel is inside when a point falls in it or when the empty voxels around it do
    not reach the grid's border (6-connected), so a scan whose points are closer than a
    pitch gives a solid, and a filled cloud gives itself.
    """
    shape = frame.shape
    index = np.floor((points - frame.origin) / frame.pitch).astype(np.int64)
    index = np.clip(index, 1, np.array(shape) - 2)
    occupancy = np.zeros(shape, dtype=bool)
    occupancy[index[:, 0], index[:, 1], index[:, 2]] = True
    return VoxelGrid(frame.origin, frame.pitch, _fill_enclosed(occupancy))


def _fill_enclosed(occupancy: np.ndarray) -> np.ndarray:
    """Return `occupancy` with every empty region that does not touch the border set."""
    try:
        from scipy.ndimage import binary_fill_holes
    except ImportError:
        binary_fill_holes = None
    if binary_fill_holes is not None:
        return binary_fill_holes(occupancy)
    outside = np.zeros_like(occupancy)
    outside[[0, -1], :, :] = outside[:, [0, -1], :] = outside[:, :, [0, -1]] = True
    outside &= ~occupancy
    while True:
        grown = outside.copy()
        grown[1:] |= outside[:-1]
        grown[:-1] |= outside[1:]
        grown[:, 1:] |= outside[:, :-1]
        grown[:, :-1] |= outside[:, 1:]
        grown[:, :, 1:] |= outside[:, :, :-1]
        grown[:, :, :-1] |= outside[:, :, 1:]
        grown &= ~occupancy
        if np.array_equal(grown, outside):
            return ~outside
        outside = grown


def distance_bound(segmentation: Segmentation, facets: FacetModel) -> tuple[float, float]:
    """Return ``(bound, checked)`` as `facetize.simplify.distance_bound` does.

    With scipy it is that function; without (a FreeCAD without scipy), the nearest
    surfel centre of each vertex is found by brute force in numpy, in blocks.
    """
    try:
        import scipy.spatial  # noqa: F401
    except ImportError:
        pass
    else:
        from facetize.simplify import distance_bound as with_scipy

        return with_scipy(segmentation, facets)
    pitch = segmentation.surfels.grid.pitch
    p, q = segmentation.thickness
    bound = (p / q + 1.0) * pitch
    centres = segmentation.surfels.centres()
    gaps = np.empty(len(facets.vertices))
    block = max(1, 2**20 // max(1, len(centres)))
    for start in range(0, len(facets.vertices), block):
        chunk = facets.vertices[start : start + block]
        squared = ((chunk[:, None, :] - centres[None, :, :]) ** 2).sum(axis=2)
        gaps[start : start + block] = np.sqrt(squared.min(axis=1))
    checked = float(gaps.max()) + pitch / 2.0 if len(gaps) else 0.0
    return max(bound, checked), checked


def voxels(
    source: Source, settings: Settings, progress: Progress = _no_progress
) -> tuple[VoxelGrid, dict[str, Any]]:
    """Return the voxel grid of a prepared source and what was chosen on the way.

    Thread-safe: numpy and the core only (`prepare` must have run for solids).
    """
    frame = plan(source, settings)
    progress("voxelise")
    made: dict[str, Any] = {"fill": None}
    try:
        if source.kind == "points":
            grid = points_grid(source.points, frame)
        else:
            if source.mesh is None:
                raise InputError("the solid was not tessellated (call prepare first)")
            made["fill"] = choose_fill(source.mesh, settings.fill)
            grid = voxelise(
                source.mesh,
                pitch=frame.pitch,
                max_memory=settings.max_memory,
                fill=made["fill"],
            )
    except FacetizeError as error:
        raise named(source.name, error) from error
    return grid, made


def surface(grid: VoxelGrid, source: Source, progress: Progress = _no_progress) -> Surfels:
    """Return the surfels of `grid`; refuse an empty one, naming the source."""
    progress("surfels")
    found = find_surfels(grid)
    if len(found) == 0:
        raise InputError(
            f"{source.name}: no voxel is set: the part is smaller than one voxel or empty; "
            "use a finer resolution or a smaller pitch"
        )
    return found


def compute(source: Source, settings: Settings, progress: Progress = _no_progress) -> Computed:
    """Run voxels, surfels, segments and facets on a prepared source.

    Thread-safe (numpy and the core only); `prepare` must have run.

    Raises
    ------
    Cancelled
        When `progress` raises it.
    InputError, ResourceError
        As the stages do, the message naming the source.
    """
    timings: dict[str, float] = {}
    start = time.perf_counter()
    grid, made = voxels(source, settings, progress)
    timings["voxelise"] = round(time.perf_counter() - start, 4)
    start = time.perf_counter()
    found = surface(grid, source, progress)
    timings["surfels"] = round(time.perf_counter() - start, 4)
    try:
        progress("segment")
        start = time.perf_counter()
        segmentation = segment_planes(found, thickness=settings.thickness)
        timings["segment"] = round(time.perf_counter() - start, 4)
        progress("facets")
        start = time.perf_counter()
        facets = build_facets(segmentation)
        timings["facets"] = round(time.perf_counter() - start, 4)
    except FacetizeError as error:
        raise named(source.name, error) from error
    bound, checked = distance_bound(segmentation, facets)
    volume_in = source.volume if source.volume is not None else grid.volume()
    volume_out = facets.volume()
    report = {
        "input": source.name,
        "pitch": grid.pitch,
        "resolution": effective_resolution(source, grid.pitch),
        "grid_shape": list(grid.shape),
        "voxels": grid.count(),
        "surfels": len(found),
        "segments": len(segmentation),
        "faces": len(facets),
        "faces_in": source.faces_in,
        "volume_in": float(volume_in),
        "volume_out": float(volume_out),
        "volume_error": abs(volume_out - volume_in) / volume_in if volume_in else math.inf,
        "distance_bound": bound,
        "distance_checked": checked,
        "thickness": settings.thickness_text,
        "fill": made["fill"],
        "timings": timings,
    }
    return Computed(source, settings, grid, segmentation, facets, report)


@dataclass
class Built:
    """A finished run: the solid, its faces' segments and the full report.

    Attributes
    ----------
    computed : Computed
        The run.
    shape : Part.Solid
        The planar solid.
    face_segments : list of int
        Segment label of each face of `shape`, in the shape's face order.
    report : dict
        `Computed.report` plus ``valid``, ``closed``, ``planar`` and the B-rep volume.
    """

    computed: Computed
    shape: Any
    face_segments: list[int]
    report: dict


def build(computed: Computed, progress: Progress = _no_progress) -> Built:
    """Build the ``Part.Solid`` of a computed run (FreeCAD's thread) and check it."""
    from facetize.backends import freecad

    progress("brep")
    start = time.perf_counter()
    try:
        shape = freecad.to_shape(computed.facets)
        order = freecad.face_order(shape, computed.facets)
    except FacetizeError as error:
        raise named(computed.source.name, error) from error
    info = freecad.shape_report(shape)
    report = dict(computed.report)
    report["timings"] = dict(report["timings"], brep=round(time.perf_counter() - start, 4))
    report["volume_out"] = info["volume"]
    volume_in = report["volume_in"]
    report["volume_error"] = abs(info["volume"] - volume_in) / volume_in if volume_in else math.inf
    report.update(valid=info["valid"], closed=info["closed"], planar=info["planar"])
    report["total_seconds"] = round(sum(report["timings"].values()), 4)
    segments = [int(computed.facets.segments[index]) for index in order]
    return Built(computed, shape, segments, report)


def run(source: Source, settings: Settings, progress: Progress = _no_progress) -> Built:
    """Run the whole pipeline on FreeCAD's thread: prepare, compute, build."""
    start = time.perf_counter()
    prepare(source, settings, progress)
    tessellated = round(time.perf_counter() - start, 4)
    computed = compute(source, settings, progress)
    if source.kind == "shape":
        computed.report["timings"] = {"tessellate": tessellated, **computed.report["timings"]}
    return build(computed, progress)


# --------------------------------------------------------------------------- preview


def surfel_mesh(found: Surfels) -> Mesh:
    """Return the voxel surface as triangles: two per surfel, outward, shared corners.

    Parameters
    ----------
    found : Surfels
        The surfels of a grid.

    Returns
    -------
    Mesh
        Closed and outward oriented, in model units.
    """
    step = DIRECTIONS[found.direction]
    axis = np.abs(step).argmax(axis=1)
    sign = step[np.arange(len(step)), axis]
    centre = 2 * found.voxel.astype(np.int64) + 1 + step  # doubled coordinates
    u = np.eye(3, dtype=np.int64)[(axis + 1) % 3]
    w = np.eye(3, dtype=np.int64)[(axis + 2) % 3]
    corners = np.stack([centre - u - w, centre + u - w, centre + u + w, centre - u + w], axis=1)
    backwards = sign < 0
    corners[backwards] = corners[backwards][:, ::-1]
    unique, inverse = np.unique(corners.reshape(-1, 3), axis=0, return_inverse=True)
    quads = inverse.reshape(-1, 4)
    triangles = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    return Mesh(found.grid.to_model(unique), triangles)


def preview(
    source: Source, settings: Settings, progress: Progress = _no_progress
) -> tuple[Mesh, VoxelGrid]:
    """Return the voxel surface mesh of a source and its grid (FreeCAD's thread)."""
    prepare(source, settings, progress)
    grid, _ = voxels(source, settings, progress)
    return surfel_mesh(surface(grid, source, progress)), grid


def check_not_cancelled(cancelled: Callable[[], bool]) -> Progress:
    """Return a progress callback that raises `Cancelled` once ``cancelled()`` is true."""

    def progress(stage: str) -> None:
        if cancelled():
            raise Cancelled(f"cancelled before {stage}")

    return progress


__all__ = [
    "DEFAULT_RESOLUTION",
    "STAGES",
    "Built",
    "Cancelled",
    "Computed",
    "Settings",
    "Source",
    "build",
    "compute",
    "plan",
    "prepare",
    "preview",
    "read_source",
    "run",
]
