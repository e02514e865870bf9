"""Winding-number filling of meshes that are not closed, from Python and the CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from parts import l_prism
from test_cli import assert_bad, facetize, info_fields

from facetize import InputError, Mesh, mesh_of, simplify, voxelise
from facetize.voxel import choose_fill


def sphere_and_holed_sphere(radius_of_hole: float = 1.0) -> tuple[Mesh, Mesh]:
    """A fine icosphere (triangles under a voxel at resolution 40) and the same with a
    patch of 50 to 120 triangles removed at its top, where vertical columns cross it."""
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=10.0)
    keep = np.linalg.norm(sphere.triangles_center - [0.3, 0.2, 10.0], axis=1) > radius_of_hole
    closed = Mesh(np.asarray(sphere.vertices), np.asarray(sphere.faces))
    holed = Mesh(np.asarray(sphere.vertices), np.asarray(sphere.faces)[keep])
    assert 20 < (~keep).sum() < 150
    return closed, holed


def test_closed_meshes_fill_alike_in_both_modes() -> None:
    for mesh in (mesh_of(l_prism()), sphere_and_holed_sphere()[0]):
        assert mesh.is_closed() and choose_fill(mesh) == "parity"
        parity = voxelise(mesh, resolution=48, fill="parity")
        winding = voxelise(mesh, resolution=48, fill="winding")
        assert np.array_equal(parity.occupancy, winding.occupancy)


@pytest.mark.parametrize("resolution", [24, 40])
def test_a_hole_of_a_few_triangles_gives_the_grid_of_the_closed_mesh(resolution: int) -> None:
    closed, holed = sphere_and_holed_sphere()
    assert not holed.is_closed() and choose_fill(holed) == "winding"
    want = voxelise(closed, resolution=resolution, fill="parity").occupancy
    assert np.array_equal(voxelise(holed, resolution=resolution).occupancy, want)  # auto
    # Parity on the open mesh streaks the columns through the hole: the mode matters.
    assert (voxelise(holed, resolution=resolution, fill="parity").occupancy != want).sum() > 50


def test_a_triangle_soup_fills_like_the_indexed_mesh() -> None:
    closed, _ = sphere_and_holed_sphere()
    corners = closed.vertices[closed.triangles].reshape(-1, 3)
    soup = Mesh(corners, np.arange(len(corners)).reshape(-1, 3))
    assert not soup.is_closed()
    want = voxelise(closed, resolution=32, fill="parity").occupancy
    assert np.array_equal(voxelise(soup, resolution=32).occupancy, want)


def test_simplify_reports_the_fill_and_refuses_it_for_voxels() -> None:
    _, holed = sphere_and_holed_sphere()
    # A box of small triangles (edges under 1 mm, voxels of 0.63 mm) with a few missing
    # from the middle of its top face.
    cube = trimesh.creation.box((20, 20, 20))
    vertices, faces = trimesh.remesh.subdivide_to_size(cube.vertices, cube.faces, max_edge=1.0)
    centres = vertices[faces].mean(axis=1)
    keep = np.linalg.norm(centres - [0.2, 0.1, 10.0], axis=1) > 0.8
    assert 2 <= (~keep).sum() <= 16
    open_box = Mesh(vertices, faces[keep])
    result = simplify(open_box, resolution=32, progress=False)
    assert result.report["fill"] == "winding" and result.report["faces"] == 6
    assert result.report["valid"] and result.report["closed"]
    assert simplify(mesh_of(l_prism()), progress=False).report["fill"] == "parity"
    grid = voxelise(holed, resolution=16)
    with pytest.raises(InputError, match="fill applies to meshes"):
        simplify(grid, fill="winding", progress=False)
    with pytest.raises(InputError, match="fill must be one of"):
        voxelise(holed, resolution=16, fill="even-odd")


def test_cli_fills_an_open_stl_and_info_says_which_mode(tmp_path: Path) -> None:
    _, holed = sphere_and_holed_sphere(radius_of_hole=1.5)
    (tmp_path / "in").mkdir()
    path = tmp_path / "in" / "holed.stl"
    trimesh.Trimesh(holed.vertices, holed.triangles).export(path)
    described = info_fields(path)
    assert described["closed"] == "False" and described["fill"] == "winding"
    out = tmp_path / "out"
    out.mkdir()
    bad = facetize("simplify", path, "-o", out / "x.step", "--fill", "even-odd")
    assert_bad(bad, "even-odd", "invalid choice", out)
