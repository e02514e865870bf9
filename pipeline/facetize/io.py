"""Reading input files into the neutral types: meshes, B-rep files and voxel volumes.

No CAD kernel is imported here at module level; B-rep formats load `backends.ocp` lazily.
"""

from __future__ import annotations

import logging
import math
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import FacetizeError, InputError, named
from .types import Mesh, VoxelGrid
from .voxel import check_pitch

log = logging.getLogger(__name__)

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off")
BREP_SUFFIXES = (".step", ".stp", ".iges", ".igs", ".brep")
VOLUME_SUFFIXES = (".npy", ".vol", ".raw", ".nrrd", ".nhdr")
OUTPUT_SUFFIXES = (".step", ".stp", ".brep", ".stl", ".obj")
INPUT_SUFFIXES = MESH_SUFFIXES + BREP_SUFFIXES + VOLUME_SUFFIXES

#: Size of a binary STL header plus its triangle count, and of one triangle record.
_STL_HEADER, _STL_RECORD = 84, 50
#: A DGtal .vol header longer than this is not a header.
_VOL_HEADER_MAX = 1 << 16
#: How much of an NRRD file is checked for header lines.
_NRRD_HEADER_MAX = 1 << 16
#: NRRD voxel spacings equal within this relative tolerance are isotropic.
_ISOTROPY_RTOL = 1e-6
#: An NRRD space direction is along an axis if its other components are below this fraction.
_AXIS_RTOL = 1e-9
#: Integer volumes spanning more values than this are binned as floats for Otsu's method.
_OTSU_INTEGER_RANGE = 1 << 16
#: Histogram bins of Otsu's method for floating-point volumes (scikit-image's default).
_OTSU_BINS = 256


# --------------------------------------------------------------------------- paths


def check_input_path(path: str | Path) -> Path:
    """Check that `path` names a non-empty input file of a known kind.

    Parameters
    ----------
    path : str or Path
        The input file.

    Returns
    -------
    Path
        The same path, as a `Path`.

    Raises
    ------
    InputError
        ``"<path>: <problem>"`` for a missing file, a directory, an empty file or an
        unknown extension.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if path.is_dir():
        raise InputError(f"{path}: is a directory, not a file")
    if path.suffix.lower() not in INPUT_SUFFIXES:
        raise InputError(
            f"{path}: unknown extension {path.suffix!r}; expected one of "
            + ", ".join(INPUT_SUFFIXES)
        )
    if path.stat().st_size == 0:
        raise InputError(f"{path}: empty file")
    return path


def _suffix_in(path: Path, suffixes: tuple[str, ...], what: str) -> str:
    suffix = path.suffix.lower()
    if suffix not in suffixes:
        raise InputError(
            f"{path}: {suffix!r} is not a {what} extension; expected one of " + ", ".join(suffixes)
        )
    return suffix


# --------------------------------------------------------------------------- meshes


def merge_coincident(vertices: np.ndarray, triangles: np.ndarray) -> Mesh:
    """Merge vertices with exactly equal coordinates and drop triangles that collapse.

    Parameters
    ----------
    vertices : (n, 3) float64
        Vertex coordinates (finite).
    triangles : (m, 3) int64
        Vertex indices of each triangle.

    Returns
    -------
    Mesh
        The mesh on the distinct vertices, in sorted coordinate order.
    """
    mesh = Mesh(vertices, triangles)  # checks shapes, finiteness and indices first
    unique, inverse = np.unique(mesh.vertices + 0.0, axis=0, return_inverse=True)
    merged = inverse.reshape(-1)[mesh.triangles]
    keep = (
        (merged[:, 0] != merged[:, 1])
        & (merged[:, 1] != merged[:, 2])
        & (merged[:, 2] != merged[:, 0])
    )
    return Mesh(unique, merged[keep])


def _check_stl(path: Path) -> None:
    """Reject a binary STL whose size does not match its triangle count."""
    size = path.stat().st_size
    with path.open("rb") as stream:
        head = stream.read(_STL_HEADER)
    if len(head) == _STL_HEADER:
        (count,) = struct.unpack("<I", head[80:84])
        if size == _STL_HEADER + _STL_RECORD * count:
            return
    if head.lstrip()[:5].lower() == b"solid" and _looks_ascii(path):
        return
    if len(head) < _STL_HEADER:
        raise InputError(f"{path}: not a readable STL file (only {size} bytes)")
    raise InputError(
        f"{path}: truncated or corrupt binary STL: its header announces {count} triangles "
        f"({_STL_HEADER + _STL_RECORD * count} bytes) but the file has {size} bytes"
    )


def _looks_ascii(path: Path) -> bool:
    with path.open("rb") as stream:
        sample = stream.read(4096)
    try:
        sample.decode("ascii")
    except UnicodeDecodeError:
        return False
    return True


def _trimesh_arrays(path: Path, suffix: str) -> tuple[np.ndarray, np.ndarray]:
    """Load a mesh file with trimesh and return its raw vertices and faces."""
    import trimesh

    what = suffix.lstrip(".").upper()
    try:
        loaded = trimesh.load(str(path), file_type=suffix.lstrip("."), force="mesh", process=False)
    except Exception as error:  # trimesh raises many kinds on bad content
        raise InputError(f"{path}: not a readable {what} file ({error})") from error
    vertices = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), dtype=np.int64)
    if faces.size == 0:
        raise InputError(f"{path}: not a readable {what} file: it holds no triangles")
    return vertices.reshape(-1, 3), faces.reshape(-1, 3)


def read_mesh(path: str | Path) -> Mesh:
    """Read a triangle mesh file (STL, OBJ, PLY, OFF).

    Parameters
    ----------
    path : str or Path
        The mesh file.

    Returns
    -------
    Mesh
        Exactly coincident vertices merged, so a closed STL gives a closed mesh.

    Raises
    ------
    InputError
        For a missing, empty, truncated or unreadable file, no triangles, or NaN or
        infinite coordinates; the message starts with the path.
    """
    path = check_input_path(path)
    suffix = _suffix_in(path, MESH_SUFFIXES, "mesh")
    if suffix == ".stl":
        _check_stl(path)
    vertices, faces = _trimesh_arrays(path, suffix)
    try:
        mesh = merge_coincident(vertices, faces)
    except FacetizeError as error:
        raise named(path, error) from error
    log.debug("%s: %d vertices, %d triangles", path, len(mesh.vertices), len(mesh.triangles))
    return mesh


# --------------------------------------------------------------------------- volumes


@dataclass(frozen=True)
class Volume:
    """A voxel volume file, read and classified into inside and outside voxels.

    Attributes
    ----------
    grid : VoxelGrid
        The set voxels, padded by one empty layer when they touch the border.
    shape : (int, int, int)
        The file's array size ``(nx, ny, nz)``, before any padding.
    dtype : str
        The stored voxel type, as a numpy name (``'uint8'``, ``'float32'``, ...).
    value_range : (number, number)
        The smallest and largest voxel value.
    threshold : number
        A voxel is inside iff its value is ``>= threshold``.
    threshold_method : str
        ``'given'`` (by the caller), ``'otsu'`` (Otsu's method) or ``'binary'`` (bool
        voxels, or integers that are all 0 or 1: the threshold is 1).
    pitch_source : str
        Where the voxel size came from: ``'file'`` (its header), ``'option'`` (the
        caller's pitch) or ``'default'`` (1).
    origin : (3,) float64
        Corner of the file's voxel ``(0, 0, 0)``, in the volume's units (before padding).
    origin_source : str
        ``'file'`` (NRRD ``space origin``) or ``'default'`` (0).
    units : str or None
        The length unit the file names (NRRD ``space units``), if any.
    spacing : (float, float, float)
        The file's voxel size along x, y and z (all equal unless it is anisotropic).
    resampling : dict or None
        For anisotropic files, how the grey values were resampled onto cubic voxels
        before thresholding: ``from_spacing``, ``from_shape``, ``to_pitch``,
        ``to_shape``, ``method`` and the ``level`` the interpolated values are compared
        with (half-way between the largest value below the threshold and the smallest
        at or above it: 0.5 for binary volumes); None otherwise.
    """

    grid: VoxelGrid
    shape: tuple[int, int, int]
    dtype: str
    value_range: tuple[float, float]
    threshold: float
    threshold_method: str
    pitch_source: str
    origin: np.ndarray
    origin_source: str
    units: str | None = None
    spacing: tuple[float, float, float] | None = None
    resampling: dict[str, Any] | None = None

    @property
    def anisotropic(self) -> bool:
        """Whether the file's voxels were not cubes (and so were resampled)."""
        return self.resampling is not None


@dataclass(frozen=True)
class _Stored:
    """What a volume file holds: (x, y, z) values and what its header says of space."""

    values: np.ndarray
    pitch: float | None = None
    centre: np.ndarray | None = None  # centre of voxel (0, 0, 0)
    units: str | None = None
    spacing: np.ndarray | None = None  # (3,) voxel size along x, y, z, when anisotropic


def _number(value: Any) -> float:
    """Return a numpy scalar as a plain int (integer and bool types) or float."""
    value = np.asarray(value)
    return int(value) if value.dtype.kind in "biu" else float(value)


def _dtype_name(dtype: np.dtype) -> str:
    if dtype.byteorder == ">":
        return f"{dtype.name} (big-endian)"
    return dtype.name


def is_binary(values: np.ndarray) -> bool:
    """Whether `values` is a mask: bool, or integers that are all 0 or 1.

    Parameters
    ----------
    values : ndarray
        Voxel values.

    Returns
    -------
    bool
        True for bool arrays and for integer arrays holding only 0 and 1.
    """
    values = np.asarray(values)
    if values.dtype == bool:
        return True
    if values.dtype.kind not in "iu" or values.size == 0:
        return False
    return bool(values.min() >= 0 and values.max() <= 1)


def check_threshold(threshold: object) -> float:
    """Return `threshold` as a float, or raise `InputError` unless it is a finite number.

    Parameters
    ----------
    threshold : object
        The caller's threshold.

    Returns
    -------
    float
        The threshold.
    """
    try:
        value = float(threshold)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError(f"threshold must be a number, got {threshold!r}") from None
    if not math.isfinite(value):
        raise InputError(f"threshold must be a finite number, got {threshold!r}")
    return value


def threshold_volume(
    values: np.ndarray, threshold: float | None = None
) -> tuple[np.ndarray, float, str]:
    """Classify voxel values: a voxel is inside iff its value is ``>= threshold``.

    Parameters
    ----------
    values : ndarray
        Bool or numeric voxel values (finite).
    threshold : float, optional
        The threshold. When omitted, binary volumes (bool, or integers all 0 or 1) use 1
        and other volumes Otsu's threshold (``skimage.filters.threshold_otsu``), which
        splits a histogram of the values (one bin per integer value, or 256 bins for
        floating-point values and integers spanning more than 65536 values) in two
        classes. The threshold returned is the smallest voxel value of the upper class,
        so ``value >= threshold`` selects exactly the voxels Otsu's method put there.

    Returns
    -------
    occupancy : ndarray of bool
        Same shape as `values`: which voxels are inside.
    threshold : int or float
        The threshold used (an int for integer voxels when it was not given).
    method : str
        ``'given'``, ``'binary'`` or ``'otsu'``.

    Raises
    ------
    InputError
        For a threshold that is not a finite number, or a constant volume that is not
        binary and has no threshold (Otsu's method needs two values).

    Examples
    --------
    >>> import numpy as np
    >>> values = np.array([[[0, 10, 200, 210]]], dtype=np.uint8)
    >>> occupancy, threshold, method = threshold_volume(values)
    >>> occupancy.ravel().tolist(), threshold, method
    ([False, False, True, True], 200, 'otsu')
    >>> threshold_volume(values, 10)[0].ravel().tolist()
    [False, True, True, True]
    """
    values = np.asarray(values)
    if threshold is not None:
        limit = check_threshold(threshold)
        return values >= limit, limit, "given"
    if is_binary(values):
        return values.astype(bool), 1, "binary"
    low, high = values.min(), values.max()
    if low == high:
        raise InputError(
            f"no voxel is set: every voxel has the value {_number(low)} and Otsu's method "
            "needs at least two values; give a threshold"
        )
    upper = _otsu_upper_class(values, low, high)
    return upper, _number(values[upper].min()), "otsu"


def _otsu_upper_class(values: np.ndarray, low: Any, high: Any) -> np.ndarray:
    """Return which voxels Otsu's method (scikit-image) puts in the upper class.

    Integer values get one histogram bin each, and the upper class is ``value > t``.
    With 256 bins of floats, ``t`` is the centre of the last bin of the lower class, and
    the values above ``t`` in that bin were counted in the lower class: the upper class
    is the values from that bin's upper edge on.
    """
    from skimage.filters import threshold_otsu

    sample = values.ravel()  # 1-D: no colour-image guesses on (x, y, 3) volumes
    if sample.dtype.kind in "iu" and int(high) - int(low) <= _OTSU_INTEGER_RANGE:
        return values > threshold_otsu(sample)
    sample = sample.astype(np.float64)
    edges = np.histogram_bin_edges(sample, bins=_OTSU_BINS)
    counts, _ = np.histogram(sample, bins=edges)
    centres = (edges[:-1] + edges[1:]) / 2.0
    otsu = threshold_otsu(hist=(counts, centres))
    return values >= edges[int(np.searchsorted(centres, otsu)) + 1]


def _npy_values(path: Path) -> np.ndarray:
    try:
        values = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as error:
        raise InputError(f"{path}: not a readable .npy file ({error})") from error
    if not isinstance(values, np.ndarray):
        raise InputError(f"{path}: not a single .npy array")
    if values.ndim != 3:
        raise InputError(f"{path}: expected a 3-dimensional array, got shape {values.shape}")
    if values.dtype != bool and values.dtype.kind not in "iuf":
        raise InputError(f"{path}: expected bool or numeric voxels, got dtype {values.dtype}")
    return values


def _vol_header(data: bytes, path: Path) -> tuple[dict[str, str], bytes]:
    """Split a DGtal .vol file into its header fields and its voxel bytes."""
    end = data.find(b"\n.\n", 0, _VOL_HEADER_MAX)
    if end < 0:
        raise InputError(f"{path}: bad .vol header: no line holding a single '.' ends it")
    try:
        text = data[:end].decode("ascii")
    except UnicodeDecodeError as error:
        raise InputError(f"{path}: bad .vol header: not ASCII text") from error
    fields = {}
    for number, line in enumerate(text.splitlines(), start=1):
        key, colon, value = line.partition(":")
        if not colon or not key.strip():
            raise InputError(
                f"{path}: bad .vol header: line {number} {line!r} is not 'Key: value'"
            )
        fields[key.strip()] = value.strip()
    return fields, data[end + 3 :]


def _vol_int(fields: dict[str, str], key: str, path: Path) -> int:
    try:
        value = int(fields[key])
    except KeyError as error:
        raise InputError(f"{path}: bad .vol header: no {key!r} field") from error
    except ValueError as error:
        raise InputError(f"{path}: bad .vol header: {key} is {fields[key]!r}") from error
    if value <= 0:
        raise InputError(f"{path}: bad .vol header: {key} is {value}")
    return value


def _vol_pitch(fields: dict[str, str], path: Path) -> float | None:
    if "Voxel-Size" not in fields:
        return None
    try:
        pitch = float(fields["Voxel-Size"])
    except ValueError as error:
        text = fields["Voxel-Size"]
        raise InputError(f"{path}: bad .vol header: Voxel-Size is {text!r}") from error
    if not np.isfinite(pitch) or pitch <= 0:
        raise InputError(f"{path}: bad .vol header: Voxel-Size is {pitch}")
    return pitch


def _vol_body(body: bytes, version: int, expected: int, path: Path) -> np.ndarray:
    """Return the (expected,) uint8 voxel values of a .vol body (x fastest)."""
    if version == 3:
        try:
            body = zlib.decompress(body)
        except zlib.error as error:
            raise InputError(f"{path}: bad .vol data: not zlib compressed ({error})") from error
    elif version != 2:
        raise InputError(f"{path}: unsupported .vol Version {version}; expected 2 or 3")
    if len(body) != expected:
        raise InputError(
            f"{path}: bad .vol data: expected {expected} voxel bytes, got {len(body)}"
        )
    return np.frombuffer(body, dtype=np.uint8)


def _vol_values(path: Path) -> _Stored:
    """Read a DGtal .vol file: (X, Y, Z) uint8 values and its Voxel-Size, if any."""
    fields, body = _vol_header(path.read_bytes(), path)
    shape = tuple(_vol_int(fields, key, path) for key in ("X", "Y", "Z"))
    version = _vol_int(fields, "Version", path) if "Version" in fields else 2
    flat = _vol_body(body, version, shape[0] * shape[1] * shape[2], path)
    return _Stored(flat.reshape(shape, order="F"), pitch=_vol_pitch(fields, path))


# --------------------------------------------------------------------------- raw volumes


def parse_raw_shape(shape: str | Sequence[int]) -> tuple[int, int, int]:
    """Return the size ``(nx, ny, nz)`` of a headerless volume.

    Parameters
    ----------
    shape : str or sequence of int
        ``"NX,NY,NZ"`` (as ``--shape`` takes it) or three integers.

    Returns
    -------
    (int, int, int)
        Three positive integers.

    Raises
    ------
    InputError
        Unless the shape is three positive integers.
    """
    problem = f"shape must be three positive integers NX,NY,NZ, got {shape!r}"
    if isinstance(shape, str):
        parts = [part.strip() for part in shape.split(",")]
    else:
        parts = list(shape)
    if len(parts) != 3:
        raise InputError(problem)
    sizes = []
    for part in parts:
        if isinstance(part, (bool, np.bool_)) or isinstance(part, float):
            raise InputError(problem)
        try:
            size = int(part)
        except (TypeError, ValueError):
            raise InputError(problem) from None
        if size <= 0:
            raise InputError(problem)
        sizes.append(size)
    return (sizes[0], sizes[1], sizes[2])


def parse_dtype(dtype: str | np.dtype | type) -> np.dtype:
    """Return the numpy voxel type of a headerless volume.

    Parameters
    ----------
    dtype : str or numpy dtype
        A numpy name or code: ``uint8``, ``uint16``, ``int16``, ``float32``, ``bool``,
        ``<u2``, ``>f4``, ... A string without a byte-order prefix is read little-endian;
        ``>`` (or ``!``) means big-endian.

    Returns
    -------
    numpy.dtype
        A bool, integer or floating-point type with an explicit byte order.

    Raises
    ------
    InputError
        For an unknown name, or a type that is not bool, integer or floating point.
    """
    if isinstance(dtype, str):
        text = dtype.strip()
        try:
            parsed = np.dtype(text) if text else None
        except TypeError:
            parsed = None
        if parsed is None:
            raise InputError(
                f"unknown dtype {dtype!r}; expected a numpy name such as "
                "uint8, uint16, int16, float32 or '<u2'"
            )
        order = ">" if text[0] in ">!" else "<"
        parsed = parsed.newbyteorder(order) if parsed.itemsize > 1 else parsed
    else:
        try:
            parsed = np.dtype(dtype)
        except TypeError:
            raise InputError(f"unknown dtype {dtype!r}") from None
    if parsed.kind not in "biuf" or parsed.fields is not None or parsed.shape:
        raise InputError(
            f"unsupported dtype {dtype!r}: expected bool, an integer or a floating-point type"
        )
    return parsed


def _raw_values(path: Path, shape: tuple[int, int, int], dtype: np.dtype) -> _Stored:
    """Read a headerless volume: ``nx * ny * nz`` values of `dtype`, x fastest."""
    voxels = shape[0] * shape[1] * shape[2]
    expected = voxels * dtype.itemsize
    size = path.stat().st_size
    if size != expected:
        hint = ""
        if size % voxels == 0 and size // voxels in (1, 2, 4, 8):
            hint = f"; {size // voxels} bytes per voxel would fit: check the dtype"
        elif size % dtype.itemsize == 0:
            hint = f"; that is {size // dtype.itemsize} voxels of {dtype.name}: check the shape"
        raise InputError(
            f"{path}: the file has {size} bytes but shape {shape[0]}x{shape[1]}x{shape[2]} "
            f"of {_dtype_name(dtype)} needs {expected} ({voxels} voxels x {dtype.itemsize}){hint}"
        )
    mask = dtype.kind == "b"
    flat = np.fromfile(path, dtype=np.uint8 if mask else dtype, count=voxels)
    values = flat.reshape(shape, order="F")
    return _Stored(values != 0 if mask else values)


# --------------------------------------------------------------------------- NRRD volumes


def _check_nrrd_lines(path: Path) -> None:
    """Reject an NRRD header whose lines are not ``field: value`` or ``key:=value``."""
    with path.open("rb") as stream:
        head = stream.read(_NRRD_HEADER_MAX)
    lines = head.split(b"\n")
    if not lines[0].startswith(b"NRRD"):
        raise InputError(f"{path}: bad NRRD header: the first line is not 'NRRD000N'")
    for number, raw in enumerate(lines[1:], start=2):
        line = raw.rstrip(b"\r")
        if not line:
            return
        if line.startswith(b"#") or b": " in line or b":=" in line:
            continue
        text = line.decode("ascii", errors="replace")
        raise InputError(f"{path}: bad NRRD header: line {number} {text!r} is not 'field: value'")


def _nrrd_vector(header: dict[str, Any], key: str, path: Path) -> np.ndarray:
    vector = np.asarray(header[key], dtype=np.float64)
    if vector.shape != (3,) or not np.isfinite(vector).all():
        raise InputError(
            f"{path}: bad NRRD header: {key} must be 3 finite numbers, got {header[key]!r}"
        )
    return vector


def _nrrd_directions(header: dict[str, Any], path: Path) -> np.ndarray | None:
    """Return the (3, 3) step from voxel to voxel along each array axis, if given."""
    if "space directions" in header:
        matrix = np.asarray(header["space directions"], dtype=np.float64)
        if matrix.shape != (3, 3):
            raise InputError(
                f"{path}: bad NRRD header: space directions must be 3 vectors of 3 "
                f"coordinates, got an array of shape {matrix.shape}"
            )
        for axis in range(3):
            if not np.isfinite(matrix[axis]).all() or not matrix[axis].any():
                raise InputError(f"{path}: bad NRRD header: axis {axis} has no space direction")
        return matrix
    if "spacings" in header:
        spacings = np.asarray(header["spacings"], dtype=np.float64)
        if spacings.shape != (3,) or not np.isfinite(spacings).all() or not spacings.all():
            raise InputError(
                f"{path}: bad NRRD header: spacings must be 3 non-zero numbers, "
                f"got {header['spacings']!r}"
            )
        return np.diag(spacings)
    return None


def _axis_aligned(
    values: np.ndarray, matrix: np.ndarray, centre: np.ndarray | None, path: Path
) -> tuple[np.ndarray, float | None, np.ndarray | None, np.ndarray | None]:
    """Permute and flip `values` so that axis ``i`` runs along +space axis ``i``.

    Returns the reordered values, the pitch (None for anisotropic voxels), the centre of
    the new voxel ``(0, 0, 0)`` (None when the file has no origin) and, for anisotropic
    voxels only, the (3,) voxel size along x, y, z.
    """
    lengths = np.linalg.norm(matrix, axis=1)
    space_axis = np.argmax(np.abs(matrix), axis=1)
    off_axis = np.abs(matrix)
    off_axis[np.arange(3), space_axis] = 0.0
    if (
        sorted(space_axis.tolist()) != [0, 1, 2]
        or (off_axis.max(axis=1) > _AXIS_RTOL * lengths).any()
    ):
        rows = " ".join("(" + ",".join(f"{c:g}" for c in row) + ")" for row in matrix)
        raise InputError(
            f"{path}: oblique space directions {rows}: only volumes whose axes run along "
            "the space axes are supported; resample the volume onto them first"
        )
    order = np.argsort(space_axis)  # order[s] = the array axis that runs along space axis s
    values = values.transpose(order)
    if centre is not None:
        centre = centre.copy()
    for axis in range(3):
        step = matrix[order[axis], axis]
        if step < 0:
            values = np.flip(values, axis=axis)
            if centre is not None:
                centre[axis] += (values.shape[axis] - 1) * step
    spacing = lengths[order]
    if np.allclose(spacing, spacing[0], rtol=_ISOTROPY_RTOL, atol=0.0):
        return values, float(spacing.mean()), centre, None
    return values, None, centre, spacing


def _nrrd_units(header: dict[str, Any], path: Path) -> str | None:
    units = [str(unit).strip() for unit in header.get("space units", []) if str(unit).strip()]
    if not units:
        return None
    if len(set(units)) > 1:
        raise InputError(
            f"{path}: the space units differ between axes ({', '.join(units)}); "
            "resample the volume to one unit and equal spacing first"
        )
    return units[0]


def _nrrd_values(path: Path) -> _Stored:
    """Read an NRRD volume (``.nrrd``, or a detached ``.nhdr`` header) with pynrrd."""
    import nrrd

    _check_nrrd_lines(path)
    try:
        header = nrrd.read_header(str(path))
    except Exception as error:  # pynrrd raises several kinds on bad fields
        raise InputError(f"{path}: bad NRRD header ({error})") from error
    if header.get("dimension") != 3:
        raise InputError(
            f"{path}: expected a 3-dimensional NRRD volume, got dimension "
            f"{header.get('dimension')}"
        )
    if header.get("type") == "block":
        raise InputError(f"{path}: NRRD type 'block' is not supported; expected numbers")
    matrix = _nrrd_directions(header, path)
    centre = _nrrd_vector(header, "space origin", path) if "space origin" in header else None
    units = _nrrd_units(header, path)
    try:
        values, _ = nrrd.read(str(path), index_order="F")
    except KeyError as error:
        raise InputError(
            f"{path}: bad NRRD header: unknown type {header.get('type')!r}"
        ) from error
    except Exception as error:  # bad fields, truncated data, bad compression, no data file
        raise InputError(f"{path}: not a readable NRRD file ({error})") from error
    if values.ndim != 3:
        raise InputError(f"{path}: expected a 3-dimensional volume, got shape {values.shape}")
    if values.dtype != bool and values.dtype.kind not in "iuf":
        raise InputError(f"{path}: expected numeric voxels, got dtype {values.dtype}")
    if matrix is None:
        return _Stored(values, centre=centre, units=units)
    values, pitch, centre, spacing = _axis_aligned(values, matrix, centre, path)
    return _Stored(values, pitch=pitch, centre=centre, units=units, spacing=spacing)


# --------------------------------------------------------------------------- any volume


def _stored_values(
    path: Path,
    suffix: str,
    raw_shape: str | Sequence[int] | None,
    raw_dtype: str | np.dtype | None,
) -> _Stored:
    if suffix != ".raw":
        if raw_shape is not None or raw_dtype is not None:
            raise InputError(
                f"{path}: a shape and a dtype apply to headerless .raw volumes only; "
                f"a {suffix} file carries its own"
            )
        if suffix == ".npy":
            return _Stored(_npy_values(path))
        if suffix == ".vol":
            return _vol_values(path)
        return _nrrd_values(path)
    if raw_shape is None:
        raise InputError(
            f"{path}: a .raw volume has no header: give its size with --shape NX,NY,NZ "
            "(raw_shape= in Python) and its voxel type with --dtype (default uint8)"
        )
    try:
        shape = parse_raw_shape(raw_shape)
        dtype = parse_dtype("uint8" if raw_dtype is None else raw_dtype)
    except InputError as error:
        raise named(path, error) from error
    return _raw_values(path, shape, dtype)


def _check_finite(values: np.ndarray, path: Path) -> None:
    if values.dtype.kind == "f":
        bad = values.size - int(np.count_nonzero(np.isfinite(values)))
        if bad:
            what = "value is" if bad == 1 else "values are"
            raise InputError(f"{path}: {bad} voxel {what} NaN or infinite")


def _volume_pitch(stored: float | None, pitch: float | None, path: Path) -> tuple[float, str]:
    """Return the voxel size and where it came from: the file, the caller or 1."""
    asked = None if pitch is None else check_pitch(pitch)
    if stored is None:
        return (1.0, "default") if asked is None else (asked, "option")
    if asked is not None and not math.isclose(asked, stored, rel_tol=1e-9):
        raise InputError(
            f"{path}: the file gives a voxel size of {stored:g} but a pitch of {asked:g} "
            "was asked; leave out the pitch (the file's voxel size is used)"
        )
    return stored, "file"


def _touches_border(occupancy: np.ndarray) -> bool:
    return any(occupancy.take(index, axis=axis).any() for axis in range(3) for index in (0, -1))


def _grid(occupancy: np.ndarray, pitch: float, origin: np.ndarray, path: Path) -> VoxelGrid:
    """Wrap `occupancy` in a grid, padded by one empty layer if set voxels touch its border."""
    if _touches_border(occupancy):
        log.debug("%s: set voxels touch the border; padding by one layer", path)
        occupancy = np.pad(occupancy, 1, mode="constant", constant_values=False)
        origin = origin - pitch
    return VoxelGrid(origin, pitch, occupancy)


def _nothing_inside(path: Path, threshold: float, method: str, high: float) -> InputError:
    if method == "binary":
        return InputError(f"{path}: no voxel is set: every voxel is 0")
    return InputError(
        f"{path}: no voxel is set: no value is >= the threshold {threshold:g} "
        f"(the largest value is {high:g})"
    )


def open_volume(
    path: str | Path,
    *,
    threshold: float | None = None,
    pitch: float | None = None,
    raw_shape: str | Sequence[int] | None = None,
    raw_dtype: str | np.dtype | None = None,
) -> Volume:
    """Read a voxel volume file and say how its grid was made.

    Parameters
    ----------
    path : str or Path
        ``.npy`` (a 3D array), ``.vol`` (DGtal), ``.raw`` (headerless), ``.nrrd`` or
        ``.nhdr`` (NRRD, read with pynrrd). Array index ``(i, j, k)`` is voxel
        ``(x, y, z)``; ``.vol`` and ``.raw`` files store x fastest, then y, then z.
    threshold : float, optional
        A voxel is inside iff its value is ``>= threshold``. Default: 1 for binary
        volumes (bool, or integers all 0 or 1), Otsu's threshold for the others (see
        `threshold_volume`).
    pitch : float, optional
        Voxel size, in the volume's units, for files that do not carry one (``.npy``,
        ``.raw``, NRRD without spacing, ``.vol`` without ``Voxel-Size``); default 1. A
        pitch that disagrees with the file's own (cubic) voxel size is refused. For an
        NRRD file with anisotropic voxels (spacings that differ), the edge of the cubic
        voxels its grey values are resampled onto (default: the smallest spacing).
    raw_shape : str or sequence of int, optional
        ``.raw`` only, and required for it: ``(nx, ny, nz)`` or ``"NX,NY,NZ"``.
    raw_dtype : str or numpy dtype, optional
        ``.raw`` only: the voxel type (default ``uint8``); see `parse_dtype` for the
        byte order.

    Returns
    -------
    Volume
        ``.grid`` and how it was made: threshold and method, pitch and its source, origin.
        The origin is 0 unless an NRRD file gives a ``space origin`` (the centre of its
        first voxel); NRRD axes that run backwards or in another order are flipped and
        permuted so that the grid's axes run along +x, +y, +z. Anisotropic voxels are
        resampled before thresholding (`facetize.ct.resample_isotropic`: trilinear
        interpolation of the grey values; the threshold is chosen on the file's values and
        the interpolated values are cut half-way between its two classes, 0.5 for a
        binary volume); ``.resampling`` says how.

    Raises
    ------
    InputError
        For a bad header or byte count, a missing or wrong shape or dtype, an unknown
        type, oblique NRRD spacing, NaN values, a bad threshold or pitch,
        or no voxel inside; the message starts with the path.
    """
    path = check_input_path(path)
    suffix = _suffix_in(path, VOLUME_SUFFIXES, "volume")
    stored = _stored_values(path, suffix, raw_shape, raw_dtype)
    values = stored.values
    _check_finite(values, path)
    try:
        if stored.spacing is None:
            step, pitch_source = _volume_pitch(stored.pitch, pitch, path)
            spacing = np.full(3, step)
        else:  # anisotropic: resampled at the pitch asked, else at the smallest spacing
            spacing = np.asarray(stored.spacing, dtype=np.float64)
            if pitch is None:
                step, pitch_source = float(spacing.min()), "file"
            else:
                step, pitch_source = check_pitch(pitch), "option"
        occupancy, limit, method = threshold_volume(values, threshold)
    except InputError as error:
        raise named(path, error) from error
    low, high = _number(values.min()), _number(values.max())
    if not occupancy.any():
        raise _nothing_inside(path, limit, method, high)
    resampling = None
    if stored.spacing is not None:
        occupancy, resampling = _resampled(values, occupancy, spacing, step, path)
    if stored.centre is None:
        origin, origin_source = np.zeros(3), "default"
    else:
        origin, origin_source = stored.centre - spacing / 2.0, "file"
    grid = _grid(np.asarray(occupancy, dtype=bool), step, origin, path)
    nx, ny, nz = values.shape
    return Volume(
        grid=grid,
        shape=(int(nx), int(ny), int(nz)),
        dtype=_dtype_name(values.dtype),
        value_range=(low, high),
        threshold=limit,
        threshold_method=method,
        pitch_source=pitch_source,
        origin=origin,
        origin_source=origin_source,
        units=stored.units,
        spacing=(float(spacing[0]), float(spacing[1]), float(spacing[2])),
        resampling=resampling,
    )


def _resampled(
    values: np.ndarray,
    occupancy: np.ndarray,
    spacing: np.ndarray,
    pitch: float,
    path: Path,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Resample anisotropic grey values onto cubes of edge `pitch`, then threshold them.

    The interpolated values are cut half-way between the two classes the threshold made
    (the largest value outside and the smallest inside: 0.5 for a 0/1 mask), so every
    old voxel centre keeps its class and a boundary falls half-way between old centres.
    """
    from .ct import RESAMPLING, resample_isotropic

    try:
        resampled = resample_isotropic(values, spacing, pitch)
    except InputError as error:
        raise named(path, error) from error
    inside = float(values[occupancy].min())
    level = (float(values[~occupancy].max()) + inside) / 2.0 if not occupancy.all() else inside
    occupancy = resampled >= level
    log.debug("%s: resampled %s voxels onto %s", path, values.shape, resampled.shape)
    if not occupancy.any():
        raise InputError(
            f"{path}: no voxel is set after resampling the anisotropic voxels "
            f"({' x '.join(f'{s:g}' for s in spacing)}) to a pitch of {pitch:g}; "
            "give a finer pitch"
        )
    return occupancy, {
        "from_spacing": [float(s) for s in spacing],
        "from_shape": [int(n) for n in values.shape],
        "to_pitch": float(pitch),
        "to_shape": [int(n) for n in resampled.shape],
        "method": RESAMPLING,
        "level": level,
    }


def read_volume(
    path: str | Path,
    threshold: float | None = None,
    *,
    pitch: float | None = None,
    raw_shape: str | Sequence[int] | None = None,
    raw_dtype: str | np.dtype | None = None,
) -> VoxelGrid:
    """Read a voxel volume: ``.npy``, DGtal ``.vol``, headerless ``.raw`` or NRRD.

    Parameters
    ----------
    path : str or Path
        The volume file; index ``(i, j, k)`` is voxel ``(x, y, z)``.
    threshold : float, optional
        A voxel is inside iff its value is ``>= threshold``; default 1 for binary
        volumes, Otsu's threshold for the others.
    pitch : float, optional
        Voxel size when the file carries none (default 1).
    raw_shape, raw_dtype : optional
        For ``.raw`` files: see `open_volume`.

    Returns
    -------
    VoxelGrid
        Pitch from the file (NRRD spacing, ``.vol`` ``Voxel-Size``), else `pitch`, else
        1; origin from an NRRD ``space origin``, else 0. When set voxels touch the border
        the grid is padded by one empty layer on every side and its origin moves by
        ``-pitch`` on each axis.

    Raises
    ------
    InputError
        As `open_volume`.
    """
    return open_volume(
        path, threshold=threshold, pitch=pitch, raw_shape=raw_shape, raw_dtype=raw_dtype
    ).grid


# --------------------------------------------------------------------------- dispatch


def _read_brep_mesh(path: Path) -> Mesh:
    from .backends import ocp

    try:
        return ocp.mesh_of(ocp.read_shape(path))
    except FacetizeError as error:
        raise named(path, error) from error


def reject_volume_options(path: str | Path, **options: object) -> None:
    """Raise `InputError` if a volume-only option is given for a file that is no volume.

    Parameters
    ----------
    path : str or Path
        The input file (not a volume).
    **options : object
        The volume options by name (``threshold``, ``raw_shape``, ...); None when unset.
    """
    given = [name for name, value in options.items() if value is not None]
    if given:
        names = " and ".join(name.replace("raw_", "") for name in given)
        verb = "applies" if len(given) == 1 else "apply"
        raise InputError(
            f"{path}: {names} {verb} to volume files only (" + " ".join(VOLUME_SUFFIXES) + ")"
        )


def load(
    path: str | Path,
    *,
    threshold: float | None = None,
    pitch: float | None = None,
    raw_shape: str | Sequence[int] | None = None,
    raw_dtype: str | np.dtype | None = None,
) -> Mesh | VoxelGrid:
    """Read any input file into a `Mesh` or a `VoxelGrid`, by extension.

    Parameters
    ----------
    path : str or Path
        A mesh, B-rep (tessellated at the default deflection) or volume file.
    threshold, pitch, raw_shape, raw_dtype : optional
        For volumes only: see `open_volume`.

    Returns
    -------
    Mesh or VoxelGrid
        A grid for volume files (``.npy .vol .raw .nrrd .nhdr``), a mesh otherwise.

    Raises
    ------
    InputError
        When the file cannot be used, or a volume option is given for another file.
    """
    path = check_input_path(path)
    suffix = path.suffix.lower()
    if suffix in VOLUME_SUFFIXES:
        return read_volume(
            path, threshold=threshold, pitch=pitch, raw_shape=raw_shape, raw_dtype=raw_dtype
        )
    reject_volume_options(
        path, threshold=threshold, pitch=pitch, raw_shape=raw_shape, raw_dtype=raw_dtype
    )
    if suffix in BREP_SUFFIXES:
        return _read_brep_mesh(path)
    return read_mesh(path)


def _describe_brep(path: Path) -> dict[str, Any]:
    from .backends import ocp

    report = ocp.shape_report(ocp.read_shape(path))
    return {
        "kind": "brep",
        "bbox": report["bbox"],
        "solids": report["solids"],
        "shells": report["shells"],
        "faces": report["faces"],
        "volume": report["volume"],
        "area": report["area"],
        "closed": report["closed"],
        "valid": report["valid"],
        "fill": "parity" if report["closed"] else "winding",
    }


def _describe_mesh(path: Path) -> dict[str, Any]:
    mesh = read_mesh(path)
    closed = mesh.is_closed()
    return {
        "kind": "mesh",
        "bbox": mesh.bounds().tolist(),
        "vertices": len(mesh.vertices),
        "triangles": len(mesh.triangles),
        "volume": mesh.volume(),
        "area": mesh.area(),
        "closed": closed,
        # What `--fill auto` will use: parity needs a closed, consistently oriented mesh.
        "fill": "parity" if closed else "winding",
    }


def _describe_volume(path: Path, **options: Any) -> dict[str, Any]:
    volume = open_volume(path, **options)
    grid = volume.grid
    indices = np.argwhere(grid.occupancy)
    low = grid.origin + indices.min(axis=0) * grid.pitch
    high = grid.origin + (indices.max(axis=0) + 1) * grid.pitch
    return {
        "kind": "volume",
        "bbox": [low.tolist(), high.tolist()],
        "shape": list(volume.shape),
        "dtype": volume.dtype,
        "range": list(volume.value_range),
        "threshold": volume.threshold,
        "threshold_method": volume.threshold_method,
        "pitch": grid.pitch,
        "pitch_source": volume.pitch_source,
        "origin": volume.origin.tolist(),
        "origin_source": volume.origin_source,
        "units": volume.units or "mm (assumed)",
        "spacing": list(volume.spacing) if volume.spacing else [grid.pitch] * 3,
        "anisotropic": volume.anisotropic,
        **({} if volume.resampling is None else {"resampled": _resampled_text(volume)}),
        "grid_shape": list(grid.shape),
        "voxels": grid.count(),
        "volume": grid.volume(),
        "closed": True,
    }


def _resampled_text(volume: Volume) -> str:
    resampling = volume.resampling or {}
    sizes = " x ".join(map(str, resampling["to_shape"]))
    return f"{sizes} voxels of {resampling['to_pitch']:g}, {resampling['method']}"


def describe(
    path: str | Path,
    *,
    threshold: float | None = None,
    pitch: float | None = None,
    raw_shape: str | Sequence[int] | None = None,
    raw_dtype: str | np.dtype | None = None,
) -> dict[str, Any]:
    """Summarise an input file for ``facetize info``.

    Parameters
    ----------
    path : str or Path
        Any input file.
    threshold, pitch, raw_shape, raw_dtype : optional
        For volumes only: see `open_volume`.

    Returns
    -------
    dict
        ``kind`` ('brep', 'mesh' or 'volume'), ``bbox`` ((2, 3) nested list: of the shape,
        the used vertices or the set voxels), ``faces`` / ``triangles`` / ``voxels``,
        ``volume``, ``closed``, plus ``valid`` for B-rep files and a few kind-specific
        counts. Volumes also give the file's ``shape``, ``dtype`` and value ``range``,
        the ``threshold`` and ``threshold_method`` ('given', 'otsu' or 'binary'),
        ``pitch`` and ``pitch_source`` ('file', 'option' or 'default'), ``origin`` and
        ``origin_source``, ``units`` (None unless the file names them) and the padded
        ``grid_shape``.

    Raises
    ------
    InputError
        When the file cannot be used, or a volume option is given for another file.
    """
    path = check_input_path(path)
    suffix = path.suffix.lower()
    options = {
        "threshold": threshold,
        "pitch": pitch,
        "raw_shape": raw_shape,
        "raw_dtype": raw_dtype,
    }
    if suffix in VOLUME_SUFFIXES:
        return _describe_volume(path, **options)
    reject_volume_options(path, **options)
    if suffix in BREP_SUFFIXES:
        return _describe_brep(path)
    return _describe_mesh(path)
