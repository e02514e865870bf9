from __future__ import annotations

import struct
import zlib

import cadquery as cq
import numpy as np
import pytest
import trimesh
from conftest import DGTAL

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


# --------------------------------------------------------------------------- paths


def test_suffix_tuples():
    assert io.MESH_SUFFIXES == (".stl", ".obj", ".ply", ".off")
    assert io.BREP_SUFFIXES == (".step", ".stp", ".iges", ".igs", ".brep")
    assert io.VOLUME_SUFFIXES == (".npy", ".vol")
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
    grid = io.read_volume(SAMPLES / "lobster.vol", threshold=40)
    assert grid.shape == (301, 324, 56)
    assert grid.count() == 265282
    assert grid.count() < io.read_volume(SAMPLES / "lobster.vol").count()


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
        assert io.read_volume(path).count() == 2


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
    info = io.describe(SAMPLES / "lobster.vol", threshold=40)
    assert info["voxels"] == 265282


def test_describe_open_mesh(tmp_path):
    path = tmp_path / "open.stl"
    path.write_bytes(binary_stl(box_mesh().triangles[:-1]))
    assert io.describe(path)["closed"] is False


def test_merge_coincident_drops_collapsed_triangles():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0]], dtype=float)
    mesh = io.merge_coincident(vertices, np.array([[0, 1, 2], [0, 1, 3]]))
    assert len(mesh.vertices) == 3 and len(mesh.triangles) == 1
