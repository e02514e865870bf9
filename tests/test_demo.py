from __future__ import annotations

import struct

import cadquery as cq
import numpy as np
import pytest

from facetize import demo, picture
from facetize.backends import ocp
from facetize.types import FacetModel

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def part() -> cq.Workplane:
    return demo.demo_part()


@pytest.fixture(scope="module")
def facets(part) -> FacetModel:
    return ocp.facets_of(part)


def png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    return struct.unpack(">II", data[16:24])


def test_demo_part_is_one_valid_closed_solid(part):
    assert isinstance(part, cq.Workplane)
    report = ocp.shape_report(part)
    assert report["valid"] and report["closed"]
    assert (report["solids"], report["shells"]) == (1, 1)
    # base 60x40x8 + wall 8x40x32 above it - pocket 30x20x4 - chamfer 4x4/2 x 40
    assert report["volume"] == pytest.approx(19200 + 10240 - 2400 - 320, rel=1e-9)


def test_demo_part_faces_are_planar_and_tilted(part):
    normals, curved = ocp.plane_normals(part)
    assert curved == 0
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert np.abs(normals).max() < 0.99  # no normal along x, y or z


def test_demo_face_count(part):
    assert demo.demo_face_count() == 14
    assert ocp.shape_report(part)["faces"] == 14


def test_demo_part_has_a_chamfer_and_a_blind_pocket(facets):
    # the pocket opening makes the base's top face a face with one hole
    assert sorted(len(face) for face in facets.faces) == [1] * 13 + [2]
    normals = facets.planes[:, :3]
    untilted = normals @ np.linalg.inv(np.array(_rotation()).T)
    # the chamfer normal is at 45 degrees between -x and +z
    assert np.any(np.all(np.isclose(untilted, [-np.sqrt(0.5), 0, np.sqrt(0.5)], atol=1e-9), 1))
    # faces looking up (+z before the tilt): pocket floor, base top, wall top
    assert np.isclose(untilted[:, 2], 1.0).sum() == 3


def _rotation() -> np.ndarray:
    turn = np.eye(3)
    for axis, degrees in demo.ROTATIONS:
        turn = _about(np.array(axis), np.radians(degrees)) @ turn
    return turn


def _about(axis: np.ndarray, angle: float) -> np.ndarray:
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def test_demo_facets_rebuild_exactly(part, facets):
    assert facets.is_watertight()
    rebuilt = ocp.shape_report(ocp.to_shape(facets))
    original = ocp.shape_report(part)
    assert rebuilt["valid"] and rebuilt["closed"]
    assert rebuilt["faces"] == original["faces"]
    assert rebuilt["volume"] == pytest.approx(original["volume"], rel=1e-9)
    assert ocp.distances_to_shape(facets.vertices, part).max() < 1e-9


def test_demo_step_round_trip(tmp_path, part, facets):
    path = tmp_path / "demo-facets.step"
    ocp.write_shape(ocp.to_shape(facets), path)
    back = ocp.shape_report(ocp.read_shape(path))
    assert back["faces"] == len(facets)
    assert back["volume"] == pytest.approx(facets.volume(), rel=1e-9)


def test_render_comparison_writes_a_png(tmp_path, part, facets):
    path = tmp_path / "demo.png"
    picture.render_comparison(ocp.mesh_of(part), facets, path, title_right="facets")
    assert path.stat().st_size > 10_000
    assert png_size(path) == picture.WINDOW_SIZE


def test_facet_polydata_covers_every_face_exactly(part, facets):
    poly = picture.facet_polydata(facets)
    assert set(poly.cell_data["face"].tolist()) == set(range(len(facets)))
    assert poly.area == pytest.approx(ocp.shape_report(part)["area"], rel=1e-9)
