"""CT scans: anisotropic resampling, component cleaning and the L1 voxel distance.

The steps a reconstructed density volume needs before and after the planar pipeline:

- `resample_isotropic`: grey values on anisotropic voxels, linearly interpolated
  (``scipy.ndimage.affine_transform``, order 1) onto cubic voxels, before thresholding.
- `clean_occupancy` / `clean_grid`: keep the largest component, remove set components
  (speckles) and fill cavities smaller than a volume, with counts for the report.
- `l1_distance`: the symmetric difference, in voxels, between the thresholded scan and
  the output solid re-voxelised on the scan's own grid.

Connectivity: set voxels are grouped into components by **26-connectivity** (voxels
sharing a face, an edge or a corner) and background voxels into cavities by
**6-connectivity** (sharing a face), the complementary pair of digital topology, so
that each component's boundary separates its cavities from the outside. 26 for the set
because a thin slanted wall of a scan is a naive digital plane, which is only 18-/26-
connected: with 6-connectivity such a wall would fall apart into "speckles".
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .errors import InputError
from .types import VoxelGrid

#: Connectivity of set components (26: faces, edges, corners) and of cavities (6: faces).
SET_CONNECTIVITY = 26
CAVITY_CONNECTIVITY = 6
#: The interpolation used by `resample_isotropic`, as the report names it.
RESAMPLING = "linear (scipy.ndimage.affine_transform, order 1, mode 'nearest')"
#: A resampled volume larger than this many voxels is refused (ask for a coarser pitch).
RESAMPLE_MAX_VOXELS = 1 << 30


def _structure(connectivity: int) -> np.ndarray:
    from scipy import ndimage

    return ndimage.generate_binary_structure(3, 1 if connectivity == 6 else 3)


def resample_isotropic(
    values: np.ndarray, spacing: np.ndarray | tuple[float, float, float], pitch: float
) -> np.ndarray:
    """Resample grey values on voxels of size `spacing` onto cubic voxels of edge `pitch`.

    The new grid covers the same box (the same corner, ``round(n * spacing / pitch)``
    voxels along each axis, so its far side moves by less than half a new voxel), and
    each new voxel takes the trilinear interpolation of the old voxel values at its
    centre (``scipy.ndimage.affine_transform`` with ``order=1``; outside the outermost
    old centres, the border values are repeated, ``mode='nearest'``).

    Parameters
    ----------
    values : (nx, ny, nz) ndarray
        Bool or numeric voxel values, index ``(i, j, k)`` is voxel ``(x, y, z)``.
    spacing : (3,) float
        Voxel size along x, y and z.
    pitch : float
        Edge of the cubic voxels wanted.

    Returns
    -------
    ndarray
        float32 values (float64 for 32- and 64-bit input types, so integers stay exact).

    Raises
    ------
    InputError
        When the resampled grid would hold more than `RESAMPLE_MAX_VOXELS` voxels.

    Examples
    --------
    >>> import numpy as np
    >>> values = np.array([[[0, 10]]], dtype=np.uint8)  # 1 x 1 x 2 voxels of 1 x 1 x 2
    >>> resample_isotropic(values, (1.0, 1.0, 2.0), 1.0).ravel().tolist()
    [0.0, 2.5, 7.5, 10.0]
    """
    from scipy import ndimage

    values = np.asarray(values)
    spacing = np.asarray(spacing, dtype=np.float64)
    shape = tuple(max(1, int(round(n * s / pitch))) for n, s in zip(values.shape, spacing))
    if math.prod(shape) > RESAMPLE_MAX_VOXELS:
        sizes = " x ".join(map(str, shape))
        raise InputError(
            f"resampling to a pitch of {pitch:g} would make {sizes} voxels, more than "
            f"{RESAMPLE_MAX_VOXELS}; give a coarser pitch"
        )
    wide = values.dtype.kind in "iuf" and values.dtype.itemsize >= 4 and values.dtype != np.float32
    dtype = np.float64 if wide else np.float32
    # New voxel j's centre (j + 1/2) * pitch from the corner is at old index
    # (j + 1/2) * pitch / spacing - 1/2.
    scale = pitch / spacing
    return ndimage.affine_transform(
        values.astype(dtype, copy=False),
        scale,
        offset=scale / 2.0 - 0.5,
        output_shape=shape,
        order=1,
        mode="nearest",
        prefilter=False,
    )


def check_min_volume(min_volume: object) -> float | None:
    """Return `min_volume` as a float (or None), or raise `InputError` if it is negative.

    Parameters
    ----------
    min_volume : object
        None, or a finite number >= 0 (model units cubed).

    Returns
    -------
    float or None
        The volume.
    """
    if min_volume is None:
        return None
    try:
        value = float(min_volume)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError(f"min-volume must be a number, got {min_volume!r}") from None
    if not math.isfinite(value) or value < 0:
        raise InputError(f"min-volume must be a finite number >= 0, got {min_volume!r}")
    return value


def clean_occupancy(
    occupancy: np.ndarray,
    pitch: float,
    *,
    largest: bool = False,
    min_volume: float | None = None,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Keep the largest component, remove speckles and fill cavities below `min_volume`.

    In this order: with `largest`, every set component but the largest (26-connected;
    the first in array order among equals) is removed; with `min_volume`, every set
    component whose volume (voxels x pitch^3) is below it is removed, then every cavity
    (a 6-connected background component that does not reach the border of the array)
    below it is filled.

    Parameters
    ----------
    occupancy : (nx, ny, nz) bool
        The set voxels.
    pitch : float
        Voxel edge, so that a voxel holds ``pitch ** 3``.
    largest : bool
        Keep only the largest set component.
    min_volume : float, optional
        Components and cavities strictly smaller than this volume go (model units cubed).

    Returns
    -------
    occupancy : ndarray of bool
        The cleaned voxels (a new array).
    report : dict
        ``connectivity`` (set and cavity), ``components`` (before), ``largest``,
        ``components_removed`` (by `largest`), ``min_volume`` and ``min_voxels``,
        ``speckles_removed`` and ``speckle_voxels``, ``cavities_filled`` and
        ``cavity_voxels``, ``voxels_before`` and ``voxels_after``.

    Raises
    ------
    InputError
        For a negative `min_volume`, or one that would remove every set voxel.

    Examples
    --------
    >>> import numpy as np
    >>> grid = np.zeros((9, 9, 9), bool)
    >>> grid[1:6, 1:6, 1:6] = True
    >>> grid[3, 3, 3] = False  # a one-voxel cavity
    >>> grid[7, 7, 7] = True  # a one-voxel speckle
    >>> cleaned, report = clean_occupancy(grid, 1.0, min_volume=2)
    >>> report["speckles_removed"], report["cavities_filled"], int(cleaned.sum())
    (1, 1, 125)
    """
    from scipy import ndimage

    min_volume = check_min_volume(min_volume)
    occupancy = np.array(occupancy, dtype=bool)
    before = int(np.count_nonzero(occupancy))
    labels, count = ndimage.label(occupancy, structure=_structure(SET_CONNECTIVITY))
    sizes = np.bincount(labels.ravel(), minlength=count + 1)[1:]
    keep = np.ones(count, dtype=bool)
    removed = 0
    if largest and count > 1:
        keep[:] = False
        keep[int(np.argmax(sizes))] = True
        removed = count - 1
    unit = pitch**3
    min_voxels = None if min_volume is None else math.ceil(min_volume / unit - 1e-9)
    speckles = 0
    speckle_voxels = 0
    if min_voxels is not None:
        small = keep & (sizes < min_voxels)
        if not (keep & ~small).any():
            biggest = int(sizes[keep].max()) if keep.any() else 0
            raise InputError(
                f"min-volume {min_volume:g} removes every component: the largest holds "
                f"{biggest * unit:g} units^3 ({biggest} voxels of {unit:g})"
            )
        speckles = int(small.sum())
        speckle_voxels = int(sizes[small].sum())
        keep &= ~small
    if not keep.all():
        occupancy = np.concatenate([[False], keep])[labels]
    cavities = 0
    cavity_voxels = 0
    if min_voxels is not None:
        holes, found = ndimage.label(~occupancy, structure=_structure(CAVITY_CONNECTIVITY))
        if found:
            hole_sizes = np.bincount(holes.ravel(), minlength=found + 1)
            outside = np.zeros(found + 1, dtype=bool)
            for axis in range(3):
                for index in (0, -1):
                    outside[np.unique(holes.take(index, axis=axis))] = True
            fill = (~outside) & (hole_sizes < min_voxels)
            fill[0] = False
            cavities = int(fill.sum())
            cavity_voxels = int(hole_sizes[fill].sum())
            if cavities:
                occupancy |= fill[holes]
    report = {
        "connectivity": {"set": SET_CONNECTIVITY, "cavities": CAVITY_CONNECTIVITY},
        "components": int(count),
        "largest": bool(largest),
        "components_removed": removed,
        "min_volume": min_volume,
        "min_voxels": min_voxels,
        "speckles_removed": speckles,
        "speckle_voxels": speckle_voxels,
        "cavities_filled": cavities,
        "cavity_voxels": cavity_voxels,
        "voxels_before": before,
        "voxels_after": int(np.count_nonzero(occupancy)),
    }
    return occupancy, report


def clean_grid(
    grid: VoxelGrid, *, largest: bool = False, min_volume: float | None = None
) -> tuple[VoxelGrid, dict[str, Any]]:
    """Apply `clean_occupancy` to a grid (same origin, pitch and shape).

    Parameters
    ----------
    grid : VoxelGrid
        The thresholded scan.
    largest : bool
        Keep only the largest 26-connected component.
    min_volume : float, optional
        Remove components and fill cavities smaller than this (model units cubed).

    Returns
    -------
    grid : VoxelGrid
        The cleaned grid.
    report : dict
        As `clean_occupancy`.
    """
    occupancy, report = clean_occupancy(
        grid.occupancy, grid.pitch, largest=largest, min_volume=min_volume
    )
    return VoxelGrid(grid.origin, grid.pitch, occupancy), report


def revoxelise(shape: Any, grid: VoxelGrid) -> np.ndarray:
    """Voxelise a solid on the frame of `grid` (same origin, pitch and shape).

    Parameters
    ----------
    shape : OCP TopoDS_Shape or other shape `backends.ocp.mesh_of` takes
        A planar solid (its tessellation is exact).
    grid : VoxelGrid
        The frame.

    Returns
    -------
    ndarray of bool
        Which voxel centres of `grid` are inside `shape` (parity for a closed
        tessellation, else the generalised winding number).
    """
    from . import _core
    from .backends import ocp
    from .voxel import choose_fill

    mesh = ocp.mesh_of(shape, deflection=grid.pitch * 0.1)
    voxeliser = _core.voxelise if choose_fill(mesh) == "parity" else _core.voxelise_winding
    words = voxeliser(
        mesh.vertices,
        mesh.triangles.astype(np.uint32),
        tuple(float(c) for c in grid.origin),
        float(grid.pitch),
        tuple(int(n) for n in grid.shape),
    )
    return VoxelGrid.from_words(words, grid.shape, grid.origin, grid.pitch).occupancy


def l1_distance(grid: VoxelGrid, shape: Any) -> dict[str, Any]:
    """Return the L1 (symmetric-difference) voxel distance between a scan and a solid.

    Parameters
    ----------
    grid : VoxelGrid
        The thresholded scan (before any cleaning).
    shape : OCP TopoDS_Shape
        The output solid, re-voxelised on `grid`'s own frame (`revoxelise`).

    Returns
    -------
    dict
        ``l1_voxels`` (voxels set in one and not the other), ``l1_fraction`` (that over
        the scan's set voxels), ``l1_volume`` (``l1_voxels * pitch ** 3``),
        ``l1_missing`` (set in the scan only) and ``l1_extra`` (in the solid only).
    """
    scan = grid.occupancy
    model = revoxelise(shape, grid)
    missing = int(np.count_nonzero(scan & ~model))
    extra = int(np.count_nonzero(model & ~scan))
    total = missing + extra
    count = int(np.count_nonzero(scan))
    return {
        "l1_voxels": total,
        "l1_fraction": total / count if count else math.inf,
        "l1_volume": total * grid.pitch**3,
        "l1_missing": missing,
        "l1_extra": extra,
    }


def reject_cleaning(name: str, largest: bool, min_volume: object) -> None:
    """Raise `InputError` when `largest` or `min_volume` is given for a non-voxel input.

    Parameters
    ----------
    name : str
        The input, for the message.
    largest : bool
        The ``--largest`` flag.
    min_volume : object
        The ``--min-volume`` value, None when unset.
    """
    given = (["largest"] if largest else []) + ([] if min_volume is None else ["min-volume"])
    if given:
        verb = "applies" if len(given) == 1 else "apply"
        raise InputError(
            f"{name}: {' and '.join(given)} {verb} to voxel volumes only "
            "(.npy .vol .raw .nrrd .nhdr, or a VoxelGrid), not to meshes or B-reps"
        )


def volume_keys(volume: Any) -> dict[str, Any]:
    """Report keys of a volume file: its voxel ``spacing``, ``anisotropic``, ``resampling``.

    Parameters
    ----------
    volume : facetize.io.Volume
        The volume read.

    Returns
    -------
    dict
        ``spacing`` (the file's voxel size along x, y, z), ``anisotropic`` and
        ``resampling`` (None, or how the grey values were resampled onto cubic voxels).
    """
    spacing = volume.spacing or (volume.grid.pitch,) * 3
    return {
        "spacing": [float(s) for s in spacing],
        "anisotropic": volume.resampling is not None,
        "resampling": volume.resampling,
    }


def insert_keys(report: dict[str, Any], keys: dict[str, Any], before: str) -> dict[str, Any]:
    """Return `report` with `keys` added just before the key `before` (else at the end).

    Parameters
    ----------
    report : dict
        A run's report.
    keys : dict
        The keys to add (they replace keys of the same name).
    before : str
        The key to put them in front of.

    Returns
    -------
    dict
        A new dict.
    """
    out: dict[str, Any] = {}
    for key, value in report.items():
        if key == before:
            out.update(keys)
        if key not in keys:
            out[key] = value
    out.update({key: value for key, value in keys.items() if key not in out})
    return out
