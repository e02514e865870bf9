"""The whole pipeline in one call: a source (file, shape, mesh, grid) -> planar solid."""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union

import numpy as np

from ._version import __version__
from .errors import FacetizeError, FacetizeWarning, InputError, named
from .facet import BOX_PLANE, EXTRA_PLANE, build_facets
from .progress import StageProgress
from .segment import ThicknessLike, parse_thickness, segment_planes
from .shells import topology
from .surface import nearest_surfels, surfels
from .types import FacetModel, Mesh, Segmentation, VoxelGrid
from .voxel import choose_fill, choose_pitch, voxelise

Source = Union[str, Path, Mesh, VoxelGrid, Any]

#: Tessellation deflection as a fraction of the pitch, so it never dominates voxel error.
DEFLECTION_PER_PITCH = 0.1


@dataclass
class Result:
    """What `simplify` returns.

    Attributes
    ----------
    facets : FacetModel
        The planar model, in model units.
    shape : OCP.TopoDS.TopoDS_Shape
        The same model as an OpenCascade solid.
    report : dict
        Figures of the run (see the README for every key).
    mesh : Mesh or None
        The tessellated input (None for voxel input).
    segmentation : Segmentation
        The digital-plane segments behind the facets.
    """

    facets: FacetModel
    shape: Any
    report: dict
    mesh: Mesh | None = None
    segmentation: Segmentation | None = field(default=None, repr=False)

    def export(self, path: str | Path) -> Path:
        """Write the solid to `path` (.step .stp .brep .stl .obj), atomically."""
        from .export import export

        return export(self.shape, path)


class _Timer:
    """Seconds per stage, in the order the stages ran."""

    def __init__(self, progress: StageProgress) -> None:
        self.seconds: dict[str, float] = {}
        self.progress = progress

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        self.progress.start(name)
        start = time.perf_counter()
        yield
        self.seconds[name] = round(time.perf_counter() - start, 4)
        self.progress.done(name)


def _is_path(source: object) -> bool:
    return isinstance(source, (str, Path))


@dataclass(frozen=True)
class _VolumeOptions:
    """The options that apply to voxel volume files only."""

    threshold: float | None = None
    raw_shape: str | Sequence[int] | None = None
    raw_dtype: str | np.dtype | None = None
    largest: bool = False
    min_volume: float | None = None


def _read_source(source: Source, pitch: float | None, options: _VolumeOptions) -> tuple[str, Any]:
    """Return ``(kind, value)``.

    The kinds: ('volume', `io.Volume`), ('grid', VoxelGrid), ('mesh', Mesh) or
    ('shape', shape).
    """
    from . import io

    if _is_path(source):
        path = io.check_input_path(source)
        suffix = path.suffix.lower()
        if suffix in io.VOLUME_SUFFIXES:
            volume = io.open_volume(
                path,
                threshold=options.threshold,
                pitch=pitch,
                raw_shape=options.raw_shape,
                raw_dtype=options.raw_dtype,
            )
            return "volume", volume
    io.reject_volume_options(
        _name_of(source),
        threshold=options.threshold,
        raw_shape=options.raw_shape,
        raw_dtype=options.raw_dtype,
    )
    if _is_path(source):
        if path.suffix.lower() in io.BREP_SUFFIXES:
            from .backends import ocp

            return "shape", ocp.read_shape(path)
        return "mesh", io.read_mesh(path)
    if isinstance(source, Mesh):
        return "mesh", source
    if isinstance(source, VoxelGrid):
        return "grid", source
    return "shape", source


def _name_of(source: Source) -> str:
    return str(source) if _is_path(source) else type(source).__name__


def simplify(
    source: Source,
    *,
    pitch: float | None = None,
    resolution: int | None = None,
    thickness: ThicknessLike = (1, 1),
    max_memory: int | None = None,
    threshold: float | None = None,
    raw_shape: str | Sequence[int] | None = None,
    raw_dtype: str | np.dtype | None = None,
    fill: str = "auto",
    progress: bool = True,
    convex: bool = False,
    largest: bool = False,
    min_volume: float | None = None,
) -> Result:
    """Turn a solid into a planar solid: voxelise, segment into digital planes, rebuild.

    Parameters
    ----------
    source : str or Path or Mesh or VoxelGrid or shape
        A file (.step .stp .iges .igs .brep .stl .obj .ply .off, or the voxel volumes
        .npy .vol .raw .nrrd .nhdr), a cadquery Workplane or Shape, a build123d shape, an
        OCP ``TopoDS_Shape``, a `Mesh` or a `VoxelGrid`.
    pitch : float, optional
        Voxel edge length in model units. Exclusive with `resolution`. For a volume file
        it is the voxel size when the file carries none (a pitch that disagrees with the
        file's is refused); for a `VoxelGrid` it replaces the grid's pitch.
    resolution : int, optional
        Voxels along the largest extent (default 128). Ignored for voxel input.
    thickness : (int, int) or int or str, default (1, 1)
        Digital plane thickness as a multiple of the naive one (thicker for noisy input).
    max_memory : int, optional
        Memory allowed for the voxel grid, in bytes (default 2 GiB).
    threshold : float, optional
        Volume files only: a voxel is inside iff its value is ``>= threshold``. Default:
        1 for binary volumes (bool, or integers all 0 or 1), Otsu's threshold otherwise.
    raw_shape : str or sequence of int, optional
        ``.raw`` files only, and required for them: ``(nx, ny, nz)``, x fastest.
    raw_dtype : str or numpy dtype, optional
        ``.raw`` files only: the voxel type (default ``uint8``; little-endian unless the
        name starts with ``>``).
    fill : {"auto", "parity", "winding"}
        Meshes and B-reps only: how the mesh is filled (see `voxelise`); "auto" uses
        parity for closed meshes and the generalised winding number otherwise.
    progress : bool, default True
        Show a progress bar on stderr (only when stderr is a terminal).
    convex : bool, default False
        Replace the planar model by the convex polyhedron with the same EGI (its faces'
        normals and areas, parallel faces merged; `facetize.egi.convex_proxy`), placed on
        its centroid. The report's ``convex`` then says how the reconstruction went, and
        ``distance_bound`` is null (the bound holds for the planar model only).
    largest : bool, default False
        Voxel input only: keep the largest 26-connected component of set voxels
        (`facetize.ct.clean_occupancy`); the report counts the ``components_removed``.
    min_volume : float, optional
        Voxel input only: remove set components (26-connected) and fill cavities
        (6-connected) whose volume is below this, in model units cubed; the report
        counts ``speckles_removed`` and ``cavities_filled``.

    Returns
    -------
    Result
        ``.facets``, ``.shape``, ``.report`` and ``.export(path)``.

    Raises
    ------
    InputError
        A bad source or option; the message names the source.
    ResourceError
        The grid would exceed `max_memory`, or too many planes for the facet stage.
    """
    name = _name_of(source)
    options = _VolumeOptions(threshold, raw_shape, raw_dtype, bool(largest), min_volume)
    try:
        return _simplify(
            source, name, pitch, resolution, thickness, max_memory, options, fill, progress, convex
        )
    except FacetizeError as err:
        raise named(name, err) from err


def _simplify(
    source: Source,
    name: str,
    pitch: float | None,
    resolution: int | None,
    thickness: ThicknessLike,
    max_memory: int | None,
    options: _VolumeOptions,
    fill: str,
    progress: bool,
    convex: bool = False,
) -> Result:
    from .backends import ocp

    thickness = parse_thickness(thickness)
    timer = _Timer(StageProgress(enabled=progress))
    mesh: Mesh | None = None
    faces_in: int | None = None
    made: dict[str, Any] = {"threshold": None, "threshold_method": None, "fill": None, "ct": {}}
    with timer.progress:
        with timer.stage("load"):
            kind, value = _read_source(source, pitch, options)
        if kind in ("mesh", "shape"):
            from .ct import reject_cleaning

            reject_cleaning(name, options.largest, options.min_volume)
        if kind in ("grid", "volume"):
            if fill != "auto":
                raise InputError("fill applies to meshes and B-reps, not to voxel input")
            if resolution is not None:
                raise InputError("resolution does not apply to voxel input; use pitch")
        if kind == "volume":
            grid = value.grid
            made.update(
                threshold=value.threshold,
                threshold_method=value.threshold_method,
                pitch_source=value.pitch_source,
            )
            volume_in = grid.volume()
        elif kind == "grid":
            grid = value
            if pitch is not None:
                grid = VoxelGrid.from_words(value.words, value.shape, value.origin, pitch)
            made["pitch_source"] = "grid" if pitch is None else "option"
            volume_in = grid.volume()
        else:
            made["pitch_source"] = "resolution" if pitch is None else "option"
            if kind == "shape":
                info = ocp.shape_report(ocp.as_topods(value))
                faces_in, volume_in = info["faces"], info["volume"]
                bounds = np.asarray(info["bbox"], dtype=np.float64)
                step = choose_pitch(float((bounds[1] - bounds[0]).max()), pitch, resolution)
                with timer.stage("tessellate"):
                    mesh = ocp.mesh_of(value, deflection=step * DEFLECTION_PER_PITCH)
            else:
                mesh = value
                volume_in = mesh.volume()
            made["fill"] = choose_fill(mesh, fill)
            with timer.stage("voxelise"):
                grid = voxelise(
                    mesh,
                    pitch=pitch,
                    resolution=resolution,
                    max_memory=max_memory,
                    fill=made["fill"],
                )
        if kind == "volume":
            from .ct import volume_keys

            made["ct"].update(volume_keys(value))
        if options.largest or options.min_volume is not None:
            from .ct import clean_grid

            with timer.stage("clean"):
                grid, cleaning = clean_grid(
                    grid, largest=options.largest, min_volume=options.min_volume
                )
            made["ct"]["cleaning"] = cleaning
            made["ct"].update(
                speckles_removed=cleaning["speckles_removed"],
                cavities_filled=cleaning["cavities_filled"],
                components_removed=cleaning["components_removed"],
            )
            volume_in = grid.volume()
        with timer.stage("surfels"):
            surface = surfels(grid)
        if len(surface) == 0:
            raise InputError("no voxel is set: the part is smaller than one voxel or empty")
        with timer.stage("segment"):
            segmentation = segment_planes(surface, thickness=thickness)
        with timer.stage("facets"):
            facets = build_facets(segmentation)
        if convex:
            from .egi import convex_proxy

            with timer.stage("convex"):
                facets = convex_proxy(facets)
        with timer.stage("brep"):
            shape = ocp.to_shape(facets)
            info_out = ocp.shape_report(shape, checked=True)
        if kind == "volume":
            from .ct import l1_distance

            with timer.stage("l1"):
                made["ct"].update(l1_distance(value.grid, shape))
        made["distance"] = (None, None)  # a convex proxy has no bound nor topology to keep
        if not convex:
            with timer.stage("check"):
                made["distance"] = distance_bound(segmentation, facets)
                made["topology"] = _topology(segmentation, facets)
    report = _report(
        name, grid, segmentation, facets, info_out, volume_in, faces_in, timer.seconds, made
    )
    if made["ct"]:
        from .ct import insert_keys

        report = insert_keys(report, made["ct"], before="valid")
    return Result(facets, shape, report, mesh, segmentation)


def distance_bound(segmentation: Segmentation, facets: FacetModel) -> tuple[float, float]:
    """Return ``(bound, checked)``: the guaranteed distance and the measured vertex distance.

    Each surfel centre lies within ``t + 1/2`` voxels of its segment's plane (``t`` the
    plane thickness, or the widest segment's own bound where a thick segment needs more)
    and the input surface within half a voxel of every surfel centre, so each face's plane
    stays within ``(t + 1) * pitch`` of the input around its segment.
    ``checked`` bounds the distance of every output vertex from the input surface (the
    distance to the nearest surfel centre plus half a voxel); the bound is raised to it
    where a vertex strays further.
    """
    pitch = segmentation.surfels.grid.pitch
    p, q = segmentation.thickness
    # A thick segment's plane may need more than the thickness asked for (a least-squares
    # normal outside its preimage): its own bound over its largest component says how much.
    big = np.abs(segmentation.normals).max(axis=1)
    asked = -((-p * big) // q)  # ceil(t * big): the bound of a plane in its preimage
    wider = segmentation.bounds > asked
    thickness = max([p / q, *(segmentation.bounds[wider] / big[wider]).tolist()])
    bound = (thickness + 1.0) * pitch
    gaps, _ = nearest_surfels(segmentation.surfels, facets.vertices)
    checked = float(gaps.max()) + pitch / 2.0 if len(gaps) else 0.0
    return max(bound, checked), checked


def _topology(segmentation: Segmentation, facets: FacetModel) -> dict[str, Any]:
    """`topology`, with a warning when the result's differs."""
    found = topology(segmentation, facets)
    if not found["topology_kept"]:
        lost = found["components_lost"]
        warnings.warn(
            f"the result has {found['shells']} shells of total genus {found['genus']} where "
            f"the voxels have {found['voxel_shells']} of genus {found['voxel_genus']}"
            + (f", and {lost} of the voxels' components have no shell" if lost else "")
            + " (features thinner than the planes can follow: a smaller pitch keeps them)",
            FacetizeWarning,
            stacklevel=4,
        )
    return found


def _report(
    name: str,
    grid: VoxelGrid,
    segmentation: Segmentation,
    facets: FacetModel,
    info_out: dict,
    volume_in: float,
    faces_in: int | None,
    timings: dict[str, float],
    made: dict[str, Any],
) -> dict:
    reconstruction = getattr(facets, "reconstruction", None)
    bound, checked = made["distance"]
    volume_out = float(info_out["volume"])
    return {
        "input": name,
        "units": "model units (lengths), model units^3 (volumes), seconds (timings)",
        "pitch": grid.pitch,
        "pitch_source": made["pitch_source"],
        "threshold": made["threshold"],
        "threshold_method": made["threshold_method"],
        "fill": made["fill"],
        "grid_shape": list(grid.shape),
        "voxels": grid.count(),
        "surfels": len(segmentation.surfels),
        "segments": len(segmentation),
        "faces_in": faces_in,
        "faces": len(facets),
        "box_faces": int((facets.segments == BOX_PLANE).sum()),
        "extra_faces": int((facets.segments == EXTRA_PLANE).sum()),
        "volume_in": float(volume_in),
        "volume_out": volume_out,
        "volume_error": abs(volume_out - volume_in) / volume_in if volume_in else math.inf,
        "distance_bound": bound,
        "distance_checked": checked,
        "thickness": f"{segmentation.thickness[0]}/{segmentation.thickness[1]}",
        **({} if reconstruction is None else {"convex": reconstruction.to_dict()}),
        **made.get("topology", {}),
        "valid": bool(info_out["valid"]),
        "closed": bool(info_out["closed"]),
        "timings": timings,
        "total_seconds": round(sum(timings.values()), 4),
        "version": __version__,
    }
