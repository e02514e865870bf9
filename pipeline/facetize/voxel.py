"""Voxelisation stage: `Mesh` -> `VoxelGrid` (a voxel is set iff its centre is inside)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import _core
from .errors import InputError, ResourceError
from .types import Mesh, VoxelGrid

#: Voxels along the largest extent when neither pitch nor resolution is given.
DEFAULT_RESOLUTION = 128
#: How a mesh is filled (see `voxelise`).
FILL_MODES = ("auto", "parity", "winding")
#: Memory allowed for one grid when the caller sets no limit, in bytes.
DEFAULT_MAX_MEMORY = 2 * 1024**3
#: Bytes per voxel of a grid at its peak: the packed words held by Python (1 bit) plus
#: the core's copy of them while a stage reads the grid (1 bit).
BYTES_PER_VOXEL = 0.25


@dataclass(frozen=True)
class GridFrame:
    """Where a grid sits: the corner of voxel (0, 0, 0), the pitch, the size in voxels."""

    origin: np.ndarray
    pitch: float
    shape: tuple[int, int, int]

    @property
    def voxels(self) -> int:
        """Number of voxels of the grid."""
        return self.shape[0] * self.shape[1] * self.shape[2]

    def memory(self) -> int:
        """Return the estimated peak memory of voxelising into this frame, in bytes."""
        return int(self.voxels * BYTES_PER_VOXEL)


def check_pitch(pitch: object) -> float:
    """Return `pitch` as a float, or raise `InputError` unless it is positive and finite."""
    try:
        value = float(pitch)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError(f"pitch must be a number, got {pitch!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise InputError(f"pitch must be a positive finite number, got {pitch!r}")
    return value


def check_resolution(resolution: object) -> int:
    """Return `resolution` as an int, or raise `InputError` unless it is an integer >= 4."""
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)):
        if isinstance(resolution, float) and resolution.is_integer():
            resolution = int(resolution)
        else:
            raise InputError(f"resolution must be an integer >= 4, got {resolution!r}")
    if resolution < 4:
        raise InputError(f"resolution must be an integer >= 4, got {resolution!r}")
    return int(resolution)


def choose_pitch(extent: float, pitch: object = None, resolution: object = None) -> float:
    """Return the pitch: `pitch` if given, else the largest extent over `resolution` voxels.

    Parameters
    ----------
    extent : float
        Largest side of the part's bounding box, in model units.
    pitch : float, optional
        Voxel edge length in model units. Exclusive with `resolution`.
    resolution : int, optional
        Voxels along the largest extent (default 128).

    Raises
    ------
    InputError
        If both are given, or either is out of range.
    """
    if pitch is not None and resolution is not None:
        raise InputError("give either pitch or resolution, not both")
    if pitch is not None:
        return check_pitch(pitch)
    voxels = check_resolution(DEFAULT_RESOLUTION if resolution is None else resolution)
    if not extent > 0:
        raise InputError("the part has no extent (all its points coincide)")
    return extent / voxels


def grid_frame(bounds: np.ndarray, pitch: float) -> GridFrame:
    """Return the frame of a grid of `pitch` around `bounds`, centred, one empty layer more.

    Parameters
    ----------
    bounds : (2, 3) float64
        Lowest and highest corner of the part.
    pitch : float
        Voxel edge length.
    """
    bounds = np.asarray(bounds, dtype=np.float64)
    extent = bounds[1] - bounds[0]
    # +2: every voxel centre of the first and last layer lies outside the bounds.
    shape = tuple(int(math.ceil(e / pitch)) + 2 for e in extent)
    centre = (bounds[0] + bounds[1]) / 2.0
    origin = centre - np.array(shape, dtype=np.float64) * pitch / 2.0
    return GridFrame(origin, pitch, shape)  # type: ignore[arg-type]


def check_memory(frame: GridFrame, max_memory: int | None) -> None:
    """Raise `ResourceError` if `frame` needs more than `max_memory` bytes; suggest a pitch."""
    limit = DEFAULT_MAX_MEMORY if max_memory is None else int(max_memory)
    need = frame.memory()
    if need > limit:
        fitting = frame.pitch * (need / limit) ** (1.0 / 3.0) * 1.05
        raise ResourceError(
            f"a grid of {frame.shape[0]} x {frame.shape[1]} x {frame.shape[2]} voxels needs "
            f"about {need / 2**20:.0f} MiB, more than the limit of {limit / 2**20:.0f} MiB; "
            f"use a pitch of at least {fitting:.4g}"
        )


def choose_fill(mesh: Mesh, fill: str = "auto") -> str:
    """Return the filling rule for `mesh`.

    `fill` itself, or for "auto": parity when the mesh is closed, winding otherwise.

    Parameters
    ----------
    mesh : Mesh
        The mesh to voxelise.
    fill : {"auto", "parity", "winding"}
        The rule asked for.

    Returns
    -------
    str
        "parity" or "winding".
    """
    if fill not in FILL_MODES:
        raise InputError(f"fill must be one of {', '.join(FILL_MODES)}, got {fill!r}")
    if fill != "auto":
        return fill
    return "parity" if mesh.is_closed() else "winding"


def voxelise(
    mesh: Mesh,
    *,
    pitch: float | None = None,
    resolution: int | None = None,
    max_memory: int | None = None,
    fill: str = "auto",
) -> VoxelGrid:
    """Voxelise a mesh: a voxel is set iff its centre is inside.

    Parameters
    ----------
    mesh : Mesh
        Triangle mesh, outward oriented: closed for parity filling, or anything (scans
        with holes, soups, overlapping shells) for winding filling.
    pitch : float, optional
        Voxel edge length, in model units. Exclusive with `resolution`.
    resolution : int, optional
        Voxels along the largest extent of the mesh (default 128).
    max_memory : int, optional
        Largest memory the grid may take, in bytes (default 2 GiB).
    fill : {"auto", "parity", "winding"}
        "parity": exact scanline parity with a symbolic-perturbation tie-break (closed
        meshes; inside where the winding number is non-zero). "winding": generalised
        winding number at least 1/2 (fast winding numbers), for meshes that are not
        closed: a few missing triangles do not change the grid. "auto" (default): parity
        if the mesh is closed, else winding.

    Returns
    -------
    VoxelGrid
        With one empty voxel layer (at least) around the solid.

    Raises
    ------
    InputError
        Bad pitch or resolution, or both given.
    ResourceError
        The grid would not fit in `max_memory`; the message suggests a pitch that does.

    Examples
    --------
    >>> import numpy as np
    >>> from facetize import Mesh, voxelise
    >>> v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    >>> t = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> voxelise(Mesh(v, t), resolution=8).count()  # volume 1/6 in voxels of 1/512
    84
    """
    bounds = mesh.bounds()
    step = choose_pitch(float((bounds[1] - bounds[0]).max()), pitch, resolution)
    frame = grid_frame(bounds, step)
    check_memory(frame, max_memory)
    voxeliser = _core.voxelise if choose_fill(mesh, fill) == "parity" else _core.voxelise_winding
    words = voxeliser(
        mesh.vertices, mesh.triangles.astype(np.uint32), tuple(frame.origin), step, frame.shape
    )
    return VoxelGrid.from_words(words, frame.shape, frame.origin, step)
