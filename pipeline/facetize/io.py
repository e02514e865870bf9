"""Reading input files into the neutral types: meshes, B-rep files and voxel volumes.

No CAD kernel is imported here at module level; B-rep formats load `backends.ocp` lazily.
"""

from __future__ import annotations

import logging
import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from .errors import FacetizeError, InputError, named
from .types import Mesh, VoxelGrid

log = logging.getLogger(__name__)

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off")
BREP_SUFFIXES = (".step", ".stp", ".iges", ".igs", ".brep")
VOLUME_SUFFIXES = (".npy", ".vol")
OUTPUT_SUFFIXES = (".step", ".stp", ".brep", ".stl", ".obj")
INPUT_SUFFIXES = MESH_SUFFIXES + BREP_SUFFIXES + VOLUME_SUFFIXES

#: Size of a binary STL header plus its triangle count, and of one triangle record.
_STL_HEADER, _STL_RECORD = 84, 50
#: A DGtal .vol header longer than this is not a header.
_VOL_HEADER_MAX = 1 << 16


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


def _vol_pitch(fields: dict[str, str], path: Path) -> float:
    if "Voxel-Size" not in fields:
        return 1.0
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


def _vol_values(path: Path) -> tuple[np.ndarray, float]:
    """Return the (X, Y, Z) uint8 values and the pitch of a DGtal .vol file."""
    fields, body = _vol_header(path.read_bytes(), path)
    shape = tuple(_vol_int(fields, key, path) for key in ("X", "Y", "Z"))
    version = _vol_int(fields, "Version", path) if "Version" in fields else 2
    flat = _vol_body(body, version, shape[0] * shape[1] * shape[2], path)
    return flat.reshape(shape, order="F"), _vol_pitch(fields, path)


def _touches_border(occupancy: np.ndarray) -> bool:
    return any(occupancy.take(index, axis=axis).any() for axis in range(3) for index in (0, -1))


def _grid(occupancy: np.ndarray, pitch: float, path: Path) -> VoxelGrid:
    """Wrap `occupancy` in a grid, padded by one empty layer if set voxels touch its border."""
    if not occupancy.any():
        raise InputError(f"{path}: no voxel is set")
    origin = np.zeros(3)
    if _touches_border(occupancy):
        log.debug("%s: set voxels touch the border; padding by one layer", path)
        occupancy = np.pad(occupancy, 1, mode="constant", constant_values=False)
        origin = origin - pitch
    return VoxelGrid(origin, pitch, occupancy)


def read_volume(path: str | Path, threshold: float | None = None) -> VoxelGrid:
    """Read a voxel volume: a 3D ``.npy`` array or a DGtal ``.vol`` file.

    Parameters
    ----------
    path : str or Path
        The volume file; index ``(i, j, k)`` is voxel ``(x, y, z)``.
    threshold : float, optional
        Numeric voxels are set where ``value > threshold`` (default 0); bool arrays are
        taken as they are.

    Returns
    -------
    VoxelGrid
        Pitch from the ``.vol`` ``Voxel-Size`` (else 1), origin 0; when set voxels touch
        the border the grid is padded by one empty layer on every side and its origin is
        ``-pitch`` on each axis.

    Raises
    ------
    InputError
        For a bad header, a wrong byte count, an unreadable array or no set voxel.
    """
    path = check_input_path(path)
    suffix = _suffix_in(path, VOLUME_SUFFIXES, "volume")
    limit = 0.0 if threshold is None else float(threshold)
    if suffix == ".npy":
        values, pitch = _npy_values(path), 1.0
    else:
        values, pitch = _vol_values(path)
    occupancy = values if values.dtype == bool else values > limit
    return _grid(np.asarray(occupancy, dtype=bool), pitch, path)


# --------------------------------------------------------------------------- dispatch


def _read_brep_mesh(path: Path) -> Mesh:
    from .backends import ocp

    try:
        return ocp.mesh_of(ocp.read_shape(path))
    except FacetizeError as error:
        raise named(path, error) from error


def load(path: str | Path, *, threshold: float | None = None) -> Mesh | VoxelGrid:
    """Read any input file into a `Mesh` or a `VoxelGrid`, by extension.

    Parameters
    ----------
    path : str or Path
        A mesh, B-rep (tessellated at the default deflection) or volume file.
    threshold : float, optional
        For volumes only: see `read_volume`.

    Returns
    -------
    Mesh or VoxelGrid
        A grid for ``.npy``/``.vol`` files, a mesh otherwise.

    Raises
    ------
    InputError
        When the file cannot be used, or a threshold is given for a non-volume file.
    """
    path = check_input_path(path)
    suffix = path.suffix.lower()
    if suffix in VOLUME_SUFFIXES:
        return read_volume(path, threshold=threshold)
    if threshold is not None:
        raise InputError(f"{path}: a threshold applies to volume files only")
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
    }


def _describe_mesh(path: Path) -> dict[str, Any]:
    mesh = read_mesh(path)
    return {
        "kind": "mesh",
        "bbox": mesh.bounds().tolist(),
        "vertices": len(mesh.vertices),
        "triangles": len(mesh.triangles),
        "volume": mesh.volume(),
        "area": mesh.area(),
        "closed": mesh.is_closed(),
    }


def _describe_volume(path: Path, threshold: float | None) -> dict[str, Any]:
    grid = read_volume(path, threshold=threshold)
    indices = np.argwhere(grid.occupancy)
    low = grid.origin + indices.min(axis=0) * grid.pitch
    high = grid.origin + (indices.max(axis=0) + 1) * grid.pitch
    return {
        "kind": "volume",
        "bbox": [low.tolist(), high.tolist()],
        "shape": list(grid.shape),
        "pitch": grid.pitch,
        "voxels": grid.count(),
        "volume": grid.volume(),
        "closed": True,
    }


def describe(path: str | Path, *, threshold: float | None = None) -> dict[str, Any]:
    """Summarise an input file for ``facetize info``.

    Parameters
    ----------
    path : str or Path
        Any input file.
    threshold : float, optional
        For volumes only: see `read_volume`.

    Returns
    -------
    dict
        ``kind`` ('brep', 'mesh' or 'volume'), ``bbox`` ((2, 3) nested list: of the shape,
        the used vertices or the set voxels), ``faces`` / ``triangles`` / ``voxels``,
        ``volume``, ``closed``, plus ``valid`` for B-rep files and a few kind-specific
        counts.
    """
    path = check_input_path(path)
    suffix = path.suffix.lower()
    if suffix in BREP_SUFFIXES:
        return _describe_brep(path)
    if suffix in VOLUME_SUFFIXES:
        return _describe_volume(path, threshold)
    return _describe_mesh(path)
