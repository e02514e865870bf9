from __future__ import annotations

import struct
import zlib

import cadquery as cq
import nrrd
import numpy as np
import pytest
import trimesh
from conftest import DGTAL
from skimage.filters import threshold_otsu

from facetize import io
from facetize.backends import ocp
from facetize.errors import InputError
from facetize.types import Mesh, VoxelGrid

SAMPLES = DGTAL


def box_mesh() -> trimesh.Trimesh:
    return trimesh.creation.box(extents=(1.0, 2.0, 3.0))


def binary_stl(triangles: np.ndarray, count: int | None = None) -> bytes:
    """Return a binary STL of (t, 3, 3) triangles, optionally with a wrong count."""
    records = b"".join(
        struct.pack("<12fH", 0, 0, 0, *tri.ravel().tolist(), 0) for tri in triangles
    )
    header = b"facetize test".ljust(80, b" ")
    return header + struct.pack("<I", len(triangles) if count is None else count) + records


def vol_bytes(values: np.ndarray, version: int = 3, extra: str = "", **fields) -> bytes:
    x, y, z = values.shape
    header = f"Center-X: 0\nX: {x}\nY: {y}\nZ: {z}\nVersion: {version}\n{extra}"
    for key, value in fields.items():
        header += f"{key.replace('_', '-')}: {value}\n"
    body = values.astype(np.uint8).ravel(order="F").tobytes()
    if version == 3:
        body = zlib.compress(body)
    return (header + ".\n").encode() + body


def vol_file_values(path) -> np.ndarray:
    """Decode a version-3 DGtal .vol file here, independently of facetize's reader."""
    head, body = path.read_bytes().split(b"\n.\n", 1)
    fields = dict(line.split(": ", 1) for line in head.decode().splitlines())
    shape = tuple(int(fields[key]) for key in "XYZ")
    return np.frombuffer(zlib.decompress(body), dtype=np.uint8).reshape(shape, order="F")


# --------------------------------------------------------------------------- paths


def test_suffix_tuples():
    assert io.MESH_SUFFIXES == (".stl", ".obj", ".ply", ".off")
    assert io.BREP_SUFFIXES == (".step", ".stp", ".iges", ".igs", ".brep")
    assert io.VOLUME_SUFFIXES == (".npy", ".vol", ".raw", ".nrrd", ".nhdr")
    assert io.OUTPUT_SUFFIXES == (".step", ".stp", ".brep", ".stl", ".obj")


def test_check_input_path_accepts_a_file(tmp_path):
    path = tmp_path / "part.STL"
    path.write_bytes(binary_stl(box_mesh().triangles))
    assert io.check_input_path(str(path)) == path


def test_check_input_path_missing(tmp_path):
    with pytest.raises(InputError, match=r"absent\.stl: no such file"):
        io.check_input_path(tmp_path / "absent.stl")


def test_check_input_path_directory(tmp_path):
    folder = tmp_path / "folder.stl"
    folder.mkdir()
    with pytest.raises(InputError, match=r"folder\.stl: is a directory"):
        io.check_input_path(folder)


def test_check_input_path_empty(tmp_path):
    path = tmp_path / "empty.obj"
    path.write_bytes(b"")
    with pytest.raises(InputError, match=r"empty\.obj: empty file"):
        io.check_input_path(path)


def test_check_input_path_unknown_extension(tmp_path):
    path = tmp_path / "part.xyz"
    path.write_text("1 2 3\n")
    with pytest.raises(InputError, match=r"part\.xyz: unknown extension '\.xyz'; expected one of"):
        io.check_input_path(path)


# --------------------------------------------------------------------------- meshes


@pytest.mark.parametrize("suffix", [".stl", ".obj", ".ply", ".off"])
def test_read_mesh_closed_formats(tmp_path, suffix):
    path = tmp_path / f"box{suffix}"
    box_mesh().export(path)
    mesh = io.read_mesh(path)
    assert isinstance(mesh, Mesh)
    assert mesh.is_closed()
    assert len(mesh.vertices) == 8 and len(mesh.triangles) == 12
    assert mesh.volume() == pytest.approx(6.0, rel=1e-6)


def test_read_mesh_ascii_stl(tmp_path):
    path = tmp_path / "box.stl"
    path.write_bytes(trimesh.exchange.stl.export_stl_ascii(box_mesh()).encode())
    mesh = io.read_mesh(path)
    assert mesh.is_closed()
    assert mesh.volume() == pytest.approx(6.0, rel=1e-6)


def test_read_mesh_merges_stl_soup(tmp_path):
    path = tmp_path / "soup.stl"
    path.write_bytes(binary_stl(box_mesh().triangles))
    mesh = io.read_mesh(path)
    assert mesh.is_closed() and len(mesh.vertices) == 8


def test_read_mesh_truncated_binary_stl(tmp_path):
    path = tmp_path / "cut.stl"
    path.write_bytes(binary_stl(box_mesh().triangles)[:-20])
    with pytest.raises(InputError, match=r"cut\.stl: truncated or corrupt binary STL"):
        io.read_mesh(path)


def test_read_mesh_garbage_stl(tmp_path):
    path = tmp_path / "garbage.stl"
    path.write_bytes(bytes(range(256)) * 3)
    with pytest.raises(InputError, match=r"garbage\.stl"):
        io.read_mesh(path)


def test_read_mesh_tiny_stl(tmp_path):
    path = tmp_path / "tiny.stl"
    path.write_bytes(b"\x01\x02\x03")
    with pytest.raises(InputError, match=r"tiny\.stl: not a readable STL file"):
        io.read_mesh(path)


def test_read_mesh_nan_coordinates(tmp_path):
    triangles = box_mesh().triangles.copy()
    triangles[3, 1, 2] = np.nan
    path = tmp_path / "nan.stl"
    path.write_bytes(binary_stl(triangles))
    with pytest.raises(InputError, match=r"nan\.stl: .*NaN or infinite"):
        io.read_mesh(path)


@pytest.mark.parametrize(
    "name, content",
    [
        ("zero.stl", binary_stl(np.zeros((0, 3, 3)))),
        ("hollow.stl", b"solid hollow\nendsolid hollow\n"),
        ("words.obj", b"this is not an obj file\n"),
        ("points.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\n"),
    ],
)
def test_read_mesh_without_triangles(tmp_path, name, content):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(InputError, match=name.replace(".", r"\.")):
        io.read_mesh(path)


def test_read_mesh_rejects_volume_files(tmp_path):
    path = tmp_path / "grid.npy"
    np.save(path, np.ones((2, 2, 2), dtype=bool))
    with pytest.raises(InputError, match="not a mesh extension"):
        io.read_mesh(path)


# --------------------------------------------------------------------------- volumes


def test_read_volume_al():
    grid = io.read_volume(SAMPLES / "Al.100.vol")
    assert grid.count() == 70413
    # Al touches the z borders, so it is padded by one layer on every side.
    assert grid.shape == (102, 102, 102)
    assert np.array_equal(grid.origin, [-1.0, -1.0, -1.0])
    assert grid.pitch == 1.0


def test_read_volume_bunny():
    grid = io.read_volume(SAMPLES / "bunny-128.vol")
    assert grid.shape == (128, 128, 128)
    assert grid.count() == 400264
    assert np.array_equal(grid.origin, [0.0, 0.0, 0.0])
    assert not grid.occupancy[0].any() and not grid.occupancy[:, :, -1].any()


def test_read_volume_lobster_threshold():
    values = vol_file_values(SAMPLES / "lobster.vol")
    grid = io.read_volume(SAMPLES / "lobster.vol", threshold=40)
    assert grid.shape == (301, 324, 56)
    assert np.array_equal(grid.occupancy, values >= 40)  # inside iff value >= threshold
    assert grid.count() == 269432
    assert io.read_volume(SAMPLES / "lobster.vol", threshold=41).count() == 265282


def test_read_volume_x_fastest_and_pitch(tmp_path):
    values = np.zeros((4, 5, 6), dtype=np.uint8)
    values[1, 2, 3] = 200
    values[2, 3, 4] = 7
    for version in (2, 3):
        path = tmp_path / f"v{version}.vol"
        path.write_bytes(vol_bytes(values, version, Voxel_Size=0.5))
        grid = io.read_volume(path, threshold=10)
        assert grid.shape == (4, 5, 6) and grid.pitch == 0.5
        assert np.argwhere(grid.occupancy).tolist() == [[1, 2, 3]]
        assert io.read_volume(path, threshold=7).count() == 2
        # Otsu: 200 alone is the bright class (118 zeros and one 7 are the dark one).
        assert np.argwhere(io.read_volume(path).occupancy).tolist() == [[1, 2, 3]]


def test_read_volume_npy(tmp_path):
    occupancy = np.zeros((5, 6, 7), dtype=bool)
    occupancy[1:4, 2:4, 3] = True
    np.save(tmp_path / "mask.npy", occupancy)
    grid = io.read_volume(tmp_path / "mask.npy")
    assert np.array_equal(grid.occupancy, occupancy)
    assert np.array_equal(grid.origin, [0, 0, 0]) and grid.pitch == 1.0
    np.save(tmp_path / "field.npy", occupancy * 0.7 - 0.1)
    assert io.read_volume(tmp_path / "field.npy").count() == occupancy.sum()
    assert io.read_volume(tmp_path / "field.npy", threshold=0.5).count() == occupancy.sum()
    with pytest.raises(InputError, match="no voxel is set"):
        io.read_volume(tmp_path / "field.npy", threshold=0.9)


def test_read_volume_pads_when_touching_the_border(tmp_path):
    occupancy = np.zeros((3, 4, 5), dtype=bool)
    occupancy[0, 1, 2] = True
    np.save(tmp_path / "edge.npy", occupancy)
    grid = io.read_volume(tmp_path / "edge.npy")
    assert grid.shape == (5, 6, 7)
    assert np.array_equal(grid.origin, [-1, -1, -1])
    assert np.argwhere(grid.occupancy).tolist() == [[1, 2, 3]]
    for axis in range(3):
        assert not grid.occupancy.take(0, axis=axis).any()
        assert not grid.occupancy.take(-1, axis=axis).any()


def test_read_volume_pad_shifts_by_pitch(tmp_path):
    values = np.ones((2, 2, 2), dtype=np.uint8)
    path = tmp_path / "full.vol"
    path.write_bytes(vol_bytes(values, Voxel_Size=0.25))
    grid = io.read_volume(path)
    assert grid.shape == (4, 4, 4)
    assert np.array_equal(grid.origin, [-0.25] * 3)
    centre = grid.origin + (np.argwhere(grid.occupancy)[0] + 0.5) * grid.pitch
    assert np.allclose(centre, [0.125] * 3)


@pytest.mark.parametrize(
    "name, content, problem",
    [
        ("noend.vol", b"X: 2\nY: 2\nZ: 2\nVersion: 2\n" + bytes(8), "no line holding"),
        ("badline.vol", b"X: 2\nY 2\nZ: 2\n.\n" + bytes(8), "bad .vol header"),
        ("nox.vol", b"Y: 2\nZ: 2\nVersion: 2\n.\n" + bytes(8), "'X'"),
        ("word.vol", b"X: two\nY: 2\nZ: 2\nVersion: 2\n.\n" + bytes(8), "X is 'two'"),
        ("zero.vol", b"X: 0\nY: 2\nZ: 2\nVersion: 2\n.\n", "X is 0"),
        ("short.vol", b"X: 2\nY: 2\nZ: 2\nVersion: 2\n.\n" + bytes(5), "expected 8 voxel bytes"),
        ("long.vol", b"X: 2\nY: 2\nZ: 2\nVersion: 2\n.\n" + bytes(9), "expected 8 voxel bytes"),
        ("nozlib.vol", b"X: 2\nY: 2\nZ: 2\nVersion: 3\n.\n" + bytes(8), "zlib"),
        ("v9.vol", b"X: 2\nY: 2\nZ: 2\nVersion: 9\n.\n" + bytes(8), "Version 9"),
        (
            "pitch.vol",
            b"X: 2\nY: 2\nZ: 2\nVoxel-Size: -1\nVersion: 2\n.\n" + bytes(8),
            "Voxel-Size",
        ),
        ("blank.vol", b"X: 2\nY: 2\nZ: 2\nVersion: 2\n.\n" + bytes(8), "no voxel is set"),
        ("binary.vol", bytes(range(256)) * 4, "bad .vol header"),
    ],
)
def test_read_volume_bad_vol(tmp_path, name, content, problem):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(InputError, match=name.replace(".", r"\.")) as caught:
        io.read_volume(path)
    assert problem in str(caught.value)


@pytest.mark.parametrize(
    "name, array, problem",
    [
        ("flat.npy", np.ones((3, 3)), "3-dimensional"),
        ("text.npy", np.array([[["a"]]]), "dtype"),
        ("blank.npy", np.zeros((2, 2, 2)), "no voxel is set"),
    ],
)
def test_read_volume_bad_npy(tmp_path, name, array, problem):
    path = tmp_path / name
    np.save(path, array)
    with pytest.raises(InputError, match=problem) as caught:
        io.read_volume(path)
    assert str(path) in str(caught.value)


def test_read_volume_garbage_npy(tmp_path):
    path = tmp_path / "garbage.npy"
    path.write_bytes(b"not numpy at all" * 4)
    with pytest.raises(InputError, match=r"garbage\.npy: not a readable \.npy file"):
        io.read_volume(path)


# --------------------------------------------------------------------------- load, describe


def test_load_dispatches(tmp_path):
    step = tmp_path / "box.step"
    ocp.write_shape(cq.Workplane().box(1, 2, 3), step)
    stl = tmp_path / "box.stl"
    box_mesh().export(stl)
    npy = tmp_path / "grid.npy"
    np.save(npy, np.pad(np.ones((2, 2, 2)), 1) * 5)
    from_step = io.load(step)
    assert isinstance(from_step, Mesh) and from_step.is_closed()
    assert from_step.volume() == pytest.approx(6.0, rel=1e-9)
    assert isinstance(io.load(stl), Mesh)
    grid = io.load(npy, threshold=1)
    assert isinstance(grid, VoxelGrid) and grid.count() == 8


def test_load_rejects_threshold_for_meshes(tmp_path):
    stl = tmp_path / "box.stl"
    box_mesh().export(stl)
    with pytest.raises(InputError, match="threshold"):
        io.load(stl, threshold=3)


def test_load_names_bad_brep_files(tmp_path):
    path = tmp_path / "bad.step"
    path.write_text("garbage\n")
    with pytest.raises(InputError, match=r"bad\.step"):
        io.load(path)


def test_describe_brep(tmp_path):
    path = tmp_path / "box.step"
    ocp.write_shape(cq.Workplane().box(1, 2, 3), path)
    info = io.describe(path)
    assert info["kind"] == "brep"
    assert info["faces"] == 6 and info["valid"] and info["closed"]
    assert info["volume"] == pytest.approx(6.0)
    assert np.allclose(info["bbox"], [[-0.5, -1, -1.5], [0.5, 1, 1.5]])


def test_describe_mesh(tmp_path):
    path = tmp_path / "box.obj"
    box_mesh().export(path)
    info = io.describe(path)
    assert info["kind"] == "mesh"
    assert info["triangles"] == 12 and info["closed"]
    assert info["volume"] == pytest.approx(6.0)
    assert np.allclose(info["bbox"], [[-0.5, -1, -1.5], [0.5, 1, 1.5]])


def test_describe_volume():
    info = io.describe(SAMPLES / "Al.100.vol")
    assert info["kind"] == "volume"
    assert info["voxels"] == 70413 and info["closed"]
    assert info["volume"] == pytest.approx(70413.0)
    assert np.array(info["bbox"]).shape == (2, 3)


def test_describe_volume_threshold():
    info = io.describe(SAMPLES / "lobster.vol", threshold=41)
    assert info["voxels"] == 265282
    assert info["threshold"] == 41.0 and info["threshold_method"] == "given"


def test_describe_open_mesh(tmp_path):
    path = tmp_path / "open.stl"
    path.write_bytes(binary_stl(box_mesh().triangles[:-1]))
    assert io.describe(path)["closed"] is False


def test_merge_coincident_drops_collapsed_triangles():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0]], dtype=float)
    mesh = io.merge_coincident(vertices, np.array([[0, 1, 2], [0, 1, 3]]))
    assert len(mesh.vertices) == 3 and len(mesh.triangles) == 1


# --------------------------------------------------------------------------- test volumes


def l_mask(shape=(20, 16, 12)) -> np.ndarray:
    """An L-shaped prism, off the border (so no padding), not symmetric under any flip."""
    mask = np.zeros(shape, dtype=bool)
    mask[2:17, 2:6, 3:9] = True
    mask[2:7, 6:13, 3:9] = True
    return mask


def noisy(mask: np.ndarray, low: float = 40, high: float = 200, spread: float = 8, seed=0):
    """Bimodal grey values: `low` outside `mask`, `high` inside, plus Gaussian noise."""
    rng = np.random.default_rng(seed)
    return np.where(mask, high, low) + rng.normal(0, spread, mask.shape)


def write_raw(path, values: np.ndarray, dtype: str):
    path.write_bytes(values.astype(dtype).ravel(order="F").tobytes())
    return path


def centres(grid: VoxelGrid) -> np.ndarray:
    """World centres of the set voxels, sorted, for comparing grids by geometry."""
    points = grid.origin + (np.argwhere(grid.occupancy) + 0.5) * grid.pitch
    return points[np.lexsort(points.T[::-1])]


# --------------------------------------------------------------------------- .raw


@pytest.mark.parametrize(
    "dtype, values",
    [
        ("uint8", lambda m: np.clip(noisy(m), 0, 255).round()),
        ("<u2", lambda m: noisy(m, 1000, 3000, 100).round()),
        (">u2", lambda m: noisy(m, 1000, 3000, 100).round()),
        ("int16", lambda m: noisy(m, -800, 1200, 60).round()),
        ("float32", lambda m: noisy(m, 0.1, 0.9, 0.03)),
        (">f8", lambda m: noisy(m, -5.0, 5.0, 0.5)),
    ],
)
def test_raw_round_trip_with_otsu(tmp_path, dtype, values):
    mask = l_mask()
    data = values(mask)
    path = write_raw(tmp_path / "scan.raw", data, dtype)
    volume = io.open_volume(path, raw_shape="20,16,12", raw_dtype=dtype)
    assert np.array_equal(volume.grid.occupancy, mask)
    assert volume.threshold_method == "otsu"
    stored = data.astype(dtype)
    assert stored[~mask].max() < volume.threshold <= stored[mask].min()
    assert volume.threshold in stored  # the smallest value above Otsu's threshold
    assert volume.shape == (20, 16, 12) and volume.grid.shape == (20, 16, 12)
    assert volume.grid.pitch == 1.0 and volume.pitch_source == "default"
    assert np.array_equal(volume.grid.origin, [0, 0, 0]) and volume.origin_source == "default"


def test_raw_is_x_fastest(tmp_path):
    data = bytearray(4 * 5 * 6)
    data[1 + 4 * 2 + 4 * 5 * 3] = 1  # voxel (1, 2, 3), x fastest, then y, then z
    path = tmp_path / "one.raw"
    path.write_bytes(bytes(data))
    grid = io.read_volume(path, raw_shape=(4, 5, 6))
    assert np.argwhere(grid.occupancy).tolist() == [[1, 2, 3]]


def test_raw_byte_order(tmp_path):
    path = tmp_path / "big.raw"
    values = np.zeros((3, 3, 3))
    values[1, 1, 1] = 300  # 0x012c: read little-endian it is 0x2c01 = 11265
    write_raw(path, values, ">u2")
    assert io.open_volume(path, raw_shape="3,3,3", raw_dtype=">u2").value_range == (0, 300)
    assert io.open_volume(path, raw_shape="3,3,3", raw_dtype="uint16").value_range == (0, 11265)
    assert io.parse_dtype("uint16") == np.dtype("<u2")
    assert io.parse_dtype("<u2") == np.dtype("<u2")
    assert io.parse_dtype(">u2") == np.dtype(">u2")
    assert io.parse_dtype("float32") == np.dtype("<f4")


def test_raw_bool_and_pitch_option(tmp_path):
    mask = l_mask()
    path = write_raw(tmp_path / "mask.raw", mask, "uint8")
    volume = io.open_volume(path, raw_shape=mask.shape, pitch=0.25)
    assert np.array_equal(volume.grid.occupancy, mask)
    assert volume.threshold_method == "binary" and volume.threshold == 1
    assert volume.grid.pitch == 0.25 and volume.pitch_source == "option"
    as_bool = io.open_volume(path, raw_shape=mask.shape, raw_dtype="bool")
    assert as_bool.dtype == "bool" and np.array_equal(as_bool.grid.occupancy, mask)


def test_raw_default_dtype_is_uint8(tmp_path):
    mask = l_mask()
    path = write_raw(tmp_path / "mask.raw", mask * 255, "uint8")
    volume = io.open_volume(path, raw_shape=mask.shape)
    assert volume.dtype == "uint8" and np.array_equal(volume.grid.occupancy, mask)


@pytest.mark.parametrize(
    "options, problem",
    [
        ({}, "give its size with --shape NX,NY,NZ"),
        ({"raw_dtype": "uint8"}, "--shape"),
        ({"raw_shape": "4,5,6", "raw_dtype": "uint16"}, "needs 240 (120 voxels x 2)"),
        ({"raw_shape": "4,5,6", "raw_dtype": "uint16"}, "1 bytes per voxel would fit"),
        ({"raw_shape": "4,5,7"}, "that is 120 voxels of uint8: check the shape"),
        ({"raw_shape": "4,5"}, "shape must be three positive integers"),
        ({"raw_shape": "4,5,0"}, "shape must be three positive integers"),
        ({"raw_shape": "4,5,x"}, "shape must be three positive integers"),
        ({"raw_shape": (4, 5, 6.0)}, "shape must be three positive integers"),
        ({"raw_shape": "4,5,6", "raw_dtype": "uint9"}, "unknown dtype 'uint9'"),
        ({"raw_shape": "4,5,6", "raw_dtype": ""}, "unknown dtype"),
        ({"raw_shape": "4,5,6", "raw_dtype": "complex64"}, "unsupported dtype"),
        ({"raw_shape": "4,5,6", "raw_dtype": "U1"}, "unsupported dtype"),
    ],
)
def test_raw_bad_options(tmp_path, options, problem):
    path = tmp_path / "scan.raw"
    path.write_bytes(bytes(range(120)))
    with pytest.raises(InputError, match=r"scan\.raw: ") as caught:
        io.read_volume(path, **options)
    assert problem in str(caught.value)


def test_raw_options_only_for_raw(tmp_path):
    np.save(tmp_path / "grid.npy", l_mask())
    with pytest.raises(InputError, match=r"grid\.npy: a shape and a dtype apply to .*\.raw"):
        io.read_volume(tmp_path / "grid.npy", raw_shape=(20, 16, 12))
    stl = tmp_path / "box.stl"
    box_mesh().export(stl)
    with pytest.raises(InputError, match=r"box\.stl: shape applies to volume files only"):
        io.load(stl, raw_shape=(2, 2, 2))
    with pytest.raises(InputError, match=r"box\.stl: threshold and dtype apply to volume"):
        io.describe(stl, threshold=1, raw_dtype="uint8")


def test_raw_nan_values(tmp_path):
    values = noisy(l_mask())
    values[3, 4, 5] = np.nan
    path = write_raw(tmp_path / "nan.raw", values, "float32")
    with pytest.raises(InputError, match=r"nan\.raw: 1 voxel value is NaN or infinite"):
        io.read_volume(path, raw_shape=values.shape, raw_dtype="float32")


# --------------------------------------------------------------------------- NRRD


def test_nrrd_round_trip_pitch_and_origin(tmp_path):
    mask = l_mask()
    data = np.clip(noisy(mask), 0, 255).astype(np.uint8)
    path = tmp_path / "scan.nrrd"
    header = {
        "space": "left-posterior-superior",
        "space directions": np.diag([0.5, 0.5, 0.5]),
        "space origin": [10.0, -20.0, 30.0],
        "space units": ["mm", "mm", "mm"],
    }
    nrrd.write(str(path), data, header)
    volume = io.open_volume(path)
    assert np.array_equal(volume.grid.occupancy, mask)
    assert volume.grid.pitch == 0.5 and volume.pitch_source == "file"
    # The space origin is the centre of voxel (0, 0, 0); the grid origin is its corner.
    assert np.allclose(volume.grid.origin, [9.75, -20.25, 29.75])
    assert volume.origin_source == "file" and volume.units == "mm"
    assert volume.threshold_method == "otsu" and volume.dtype == "uint8"


@pytest.mark.parametrize("encoding", ["raw", "gzip"])
def test_nrrd_spacings(tmp_path, encoding):
    mask = l_mask()
    path = tmp_path / "scan.nrrd"
    nrrd.write(
        str(path), mask.astype(np.int16) * 900 - 100, {"spacings": [0.2] * 3, "encoding": encoding}
    )
    volume = io.open_volume(path)
    assert np.array_equal(volume.grid.occupancy, mask)
    assert volume.grid.pitch == pytest.approx(0.2) and volume.pitch_source == "file"
    assert np.array_equal(volume.grid.origin, [0, 0, 0]) and volume.origin_source == "default"
    assert volume.threshold == 800 and volume.value_range == (-100, 800)


def test_nrrd_without_spacing_takes_the_pitch(tmp_path):
    mask = l_mask()
    path = tmp_path / "plain.nrrd"
    nrrd.write(str(path), mask.astype(np.uint8))
    assert io.open_volume(path).pitch_source == "default"
    volume = io.open_volume(path, pitch=2.5)
    assert volume.grid.pitch == 2.5 and volume.pitch_source == "option"
    assert volume.grid.volume() == pytest.approx(mask.sum() * 2.5**3)


def test_nrrd_flipped_and_permuted_axes_keep_the_geometry(tmp_path):
    mask = l_mask()
    plain = tmp_path / "plain.nrrd"
    origin = np.array([1.0, 2.0, 3.0])
    nrrd.write(
        str(plain),
        mask.astype(np.uint8),
        {
            "space": "RAS",
            "space directions": np.eye(3) * 0.5,
            "space origin": origin,
        },
    )
    # Store z, x, y with x running backwards: array axis 0 -> +z, 1 -> -x, 2 -> +y.
    stored = np.flip(mask, axis=0).transpose(2, 0, 1)
    directions = np.array([[0, 0, 0.5], [-0.5, 0, 0], [0, 0.5, 0]])
    first = origin + np.array([(mask.shape[0] - 1) * 0.5, 0, 0])  # centre of stored[0, 0, 0]
    other = tmp_path / "other.nrrd"
    nrrd.write(
        str(other),
        stored.astype(np.uint8),
        {
            "space": "RAS",
            "space directions": directions,
            "space origin": first,
        },
    )
    a, b = io.read_volume(plain), io.read_volume(other)
    assert np.array_equal(b.occupancy, mask)
    assert np.allclose(a.origin, b.origin) and a.pitch == b.pitch
    # An independent oracle: the world centres of the stored voxels, from the header.
    index = np.argwhere(stored)
    expected = first + index @ directions
    assert np.allclose(centres(b), expected[np.lexsort(expected.T[::-1])])


def test_nhdr_detached_header(tmp_path):
    mask = l_mask()
    path = tmp_path / "scan.nhdr"
    nrrd.write(
        str(path), mask.astype(np.float32) * 3.0, {"spacings": [1.5] * 3}, detached_header=True
    )
    assert (tmp_path / "scan.raw.gz").exists()
    volume = io.open_volume(path)
    assert np.array_equal(volume.grid.occupancy, mask) and volume.grid.pitch == 1.5
    assert volume.threshold_method == "otsu" and volume.threshold == 3.0


def test_nrrd_pitch_conflict(tmp_path):
    path = tmp_path / "scan.nrrd"
    nrrd.write(str(path), l_mask().astype(np.uint8), {"spacings": [0.5] * 3})
    assert io.read_volume(path, pitch=0.5).pitch == 0.5
    with pytest.raises(InputError, match=r"scan\.nrrd: the file gives a voxel size of 0\.5"):
        io.read_volume(path, pitch=2)


NRRD_HEAD = b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n"


@pytest.mark.parametrize(
    "name, content, problem",
    [
        ("magic.nrrd", b"NRRX0004\n" + NRRD_HEAD[9:] + b"\n" + bytes(8), "first line"),
        ("line.nrrd", NRRD_HEAD + b"bogus line\n\n" + bytes(8), "line 6 'bogus line'"),
        ("type.nrrd", NRRD_HEAD.replace(b"uint8", b"uint9") + b"\n" + bytes(8), "unknown type"),
        ("block.nrrd", NRRD_HEAD.replace(b"uint8", b"block") + b"\n" + bytes(8), "block"),
        (
            "dim.nrrd",
            NRRD_HEAD.replace(b"2 2 2", b"2 2") + b"\n" + bytes(8),
            "sizes does not match",
        ),
        (
            "flat.nrrd",
            b"NRRD0004\ntype: uint8\ndimension: 2\nsizes: 2 4\nencoding: raw\n\n" + bytes(8),
            "3-dimensional",
        ),
        (
            "nosizes.nrrd",
            b"NRRD0004\ntype: uint8\ndimension: 3\nencoding: raw\n\n" + bytes(8),
            "sizes",
        ),
        ("short.nrrd", NRRD_HEAD + b"\n" + bytes(5), "not a readable NRRD file"),
        ("gzip.nrrd", NRRD_HEAD.replace(b"raw", b"gzip") + b"\n" + bytes(8), "decompressing"),
        ("nodata.nrrd", NRRD_HEAD + b"data file: absent.raw\n\n", "absent.raw"),
        ("spacing.nrrd", NRRD_HEAD + b"spacings: 1 1 abc\n\n" + bytes(8), "bad NRRD header"),
        ("zerospacing.nrrd", NRRD_HEAD + b"spacings: 1 0 1\n\n" + bytes(8), "spacings"),
        (
            "none.nrrd",
            NRRD_HEAD + b"space: RAS\nspace directions: (1,0,0) none (0,0,1)\n\n" + bytes(8),
            "axis 1 has no space direction",
        ),
        (
            "twodirs.nrrd",
            NRRD_HEAD + b"space: RAS\nspace directions: (1,0,0) (0,1,0)\n\n" + bytes(8),
            "3 vectors",
        ),
        # Anisotropic spacing is resampled now, so a blank one is blank (tests/test_ct.py).
        ("aniso.nrrd", NRRD_HEAD + b"spacings: 0.5 0.5 1.2\n\n" + bytes(8), "no voxel is set"),
        (
            "oblique.nrrd",
            NRRD_HEAD + b"space: RAS\nspace directions: (0.6,0.8,0) (-0.8,0.6,0) "
            b"(0,0,1)\n\n" + bytes(8),
            "oblique space directions",
        ),
        (
            "units.nrrd",
            NRRD_HEAD + b'spacings: 1 1 1\nspace units: "mm" "mm" "um"\n\n' + bytes(8),
            "space units differ",
        ),
        ("blank.nrrd", NRRD_HEAD + b"\n" + bytes(8), "no voxel is set"),
    ],
)
def test_read_volume_bad_nrrd(tmp_path, name, content, problem):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(InputError, match=name.replace(".", r"\.") + ": ") as caught:
        io.read_volume(path)
    assert problem in str(caught.value)


# --------------------------------------------------------------------------- thresholds


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int32, np.float32, np.float64])
def test_otsu_separates_the_modes(dtype):
    mask = l_mask()
    values = noisy(mask, 30, 220, 12, seed=3)
    if np.dtype(dtype).kind in "iu":
        values = np.clip(values, 0, 255).round()
    values = values.astype(dtype)
    occupancy, threshold, method = io.threshold_volume(values)
    assert method == "otsu"
    assert np.array_equal(occupancy, mask)
    assert threshold == values[mask].min()
    otsu = threshold_otsu(values.ravel())
    if values.dtype.kind in "iu":  # one bin per value: scikit-image's own rule, value > t
        assert np.array_equal(occupancy, values > otsu)
    else:  # t is a bin centre; the rest of its bin stays in the lower class
        assert threshold > otsu


def test_otsu_does_not_split_a_float_bin():
    # 256 bins from 0 to 256: bin 100 is [100, 101) with centre 100.5; Otsu's lower class
    # ends with it, so 100.9 is outside although it is above the centre.
    values = np.array([0.0] * 50 + [100.2, 100.9] + [201.0, 202.0, 256.0] * 20)
    occupancy, threshold, method = io.threshold_volume(values.reshape(1, 1, -1))
    assert threshold_otsu(values) == 100.5
    assert (values > 100.5).sum() == 61  # scikit-image's rule would take 100.9 in
    assert method == "otsu" and threshold == 201.0
    assert occupancy.sum() == 60


def test_otsu_on_a_wide_integer_range():
    mask = l_mask()
    values = np.where(mask, 2_000_000_000, -2_000_000_000).astype(np.int64)
    values += np.random.default_rng(1).integers(-1000, 1000, mask.shape)
    occupancy, threshold, method = io.threshold_volume(values)
    assert method == "otsu" and np.array_equal(occupancy, mask)
    assert isinstance(threshold, int)


def test_threshold_overrides_otsu():
    mask = l_mask()
    values = np.clip(noisy(mask), 0, 255).round().astype(np.uint8)
    limit = int(values[mask].max())  # only the brightest voxels are kept
    occupancy, threshold, method = io.threshold_volume(values, limit)
    assert method == "given" and threshold == limit
    assert np.array_equal(occupancy, values >= limit)  # >=: the voxel at the limit is in
    assert occupancy.sum() >= 1 and occupancy.sum() < mask.sum()
    low_limit = int(values[~mask].min())
    assert io.threshold_volume(values, low_limit)[0].sum() == values.size


@pytest.mark.parametrize(
    "values, method, inside",
    [
        (np.array([[[0, 1, 1]]], dtype=np.uint8), "binary", [False, True, True]),
        (np.array([[[0, 1, 0]]], dtype=np.int64), "binary", [False, True, False]),
        (np.array([[[False, True, True]]]), "binary", [False, True, True]),
        (np.array([[[1, 1, 1]]], dtype=np.int16), "binary", [True, True, True]),
        (np.array([[[0, 255, 255]]], dtype=np.uint8), "otsu", [False, True, True]),
        (np.array([[[0.0, 1.0, 0.0]]]), "otsu", [False, True, False]),
        (np.array([[[-5, -4, 6]]], dtype=np.int8), "otsu", [False, False, True]),
    ],
)
def test_binary_volumes(values, method, inside):
    occupancy, threshold, found = io.threshold_volume(values)
    assert found == method and occupancy.ravel().tolist() == inside
    if method == "binary":
        assert threshold == 1
    assert io.is_binary(values) == (method == "binary")


def test_threshold_errors():
    with pytest.raises(InputError, match="every voxel has the value 7 .* give a threshold"):
        io.threshold_volume(np.full((2, 2, 2), 7, dtype=np.uint8))
    for bad in ("abc", float("nan"), float("inf"), None):
        if bad is not None:
            with pytest.raises(InputError, match="threshold must be a"):
                io.threshold_volume(np.ones((2, 2, 2)), bad)


def test_threshold_leaving_nothing_inside(tmp_path):
    values = np.clip(noisy(l_mask()), 0, 255).round().astype(np.uint8)
    path = tmp_path / "dark.npy"
    np.save(path, values)
    with pytest.raises(
        InputError,
        match=r"dark\.npy: no voxel is set: no value is >= the "
        r"threshold 256 \(the largest value is \d+\)",
    ):
        io.read_volume(path, threshold=256)


def test_vol_pitch_from_header_else_option(tmp_path):
    mask = l_mask()
    with_size = tmp_path / "sized.vol"
    with_size.write_bytes(vol_bytes(mask, Voxel_Size=0.5))
    without = tmp_path / "plain.vol"
    without.write_bytes(vol_bytes(mask))
    assert io.open_volume(with_size).pitch_source == "file"
    assert io.open_volume(without).pitch_source == "default"
    volume = io.open_volume(without, pitch=0.125)
    assert volume.grid.pitch == 0.125 and volume.pitch_source == "option"
    with pytest.raises(InputError, match=r"sized\.vol: the file gives a voxel size of 0\.5"):
        io.open_volume(with_size, pitch=0.125)
    with pytest.raises(InputError, match=r"plain\.vol: pitch must be a positive"):
        io.open_volume(without, pitch=-1)


# --------------------------------------------------------------------------- real samples


def test_real_samples_thresholds():
    al = io.open_volume(SAMPLES / "Al.100.vol")
    assert al.threshold_method == "binary" and al.threshold == 1
    assert al.grid.count() == 70413 and al.pitch_source == "file"
    bunny = io.open_volume(SAMPLES / "bunny-128.vol")  # values 0 and 255
    assert bunny.threshold_method == "otsu" and bunny.threshold == 255
    assert bunny.grid.count() == 400264
    values = vol_file_values(SAMPLES / "lobster.vol")
    lobster = io.open_volume(SAMPLES / "lobster.vol")
    assert lobster.threshold_method == "otsu" and lobster.value_range == (0, 255)
    expected = values > threshold_otsu(values.ravel())
    assert np.array_equal(lobster.grid.occupancy, expected)
    assert lobster.threshold == values[expected].min() == 61


def test_real_sample_as_raw_and_nrrd(tmp_path):
    values = vol_file_values(SAMPLES / "bunny-128.vol")
    reference = io.read_volume(SAMPLES / "bunny-128.vol")
    raw = write_raw(tmp_path / "bunny.raw", values, "uint8")
    assert np.array_equal(
        io.read_volume(raw, raw_shape="128,128,128").occupancy, reference.occupancy
    )
    path = tmp_path / "bunny.nrrd"
    nrrd.write(str(path), values, {"spacings": [1.0] * 3})
    assert np.array_equal(io.read_volume(path).occupancy, reference.occupancy)


def test_describe_raw_volume(tmp_path):
    mask = l_mask()
    path = write_raw(tmp_path / "scan.raw", mask * 1000, "<u2")
    info = io.describe(path, raw_shape=(20, 16, 12), raw_dtype="<u2", pitch=0.5)
    assert info["shape"] == [20, 16, 12] and info["dtype"] == "uint16"
    assert info["pitch"] == 0.5 and info["pitch_source"] == "option"
    assert info["threshold"] == 1000 and info["threshold_method"] == "otsu"
    assert info["range"] == [0, 1000] and info["voxels"] == mask.sum()
    assert info["units"] == "mm (assumed)"
    assert np.allclose(info["bbox"], [[1, 1, 1.5], [8.5, 6.5, 4.5]])
