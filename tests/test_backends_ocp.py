from __future__ import annotations

import math
from pathlib import Path

import build123d as bd
import cadquery as cq
import numpy as np
import pytest
import trimesh
from conftest import DGTAL
from OCP.IGESControl import IGESControl_Writer
from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE, TopAbs_VERTEX
from OCP.TopExp import TopExp
from OCP.TopoDS import TopoDS_Shape
from OCP.TopTools import TopTools_IndexedMapOfShape

from facetize.backends import ocp
from facetize.errors import InputError
from facetize.types import FacetModel, area_vector

SAMPLES = DGTAL


def rotation(z: float, x: float, y: float) -> np.ndarray:
    """Rotation by z degrees about z, then x about x, then y about y (fixed axes)."""

    def about(axis: int, degrees: float) -> np.ndarray:
        c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
        i, j = [k for k in range(3) if k != axis]
        m = np.eye(3)
        m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
        return m

    return about(1, y) @ about(0, x) @ about(2, z)


def prism(loops2d, height=1.0, turn=None) -> FacetModel:
    """Extrude 2D loops (outer CCW, holes CW) into a watertight facet model."""
    points, loops = [], []
    for loop in loops2d:
        loops.append(list(range(len(points), len(points) + len(loop))))
        points.extend((x, y, 0.0) for x, y in loop)
    n = len(points)
    vertices = np.array(points + [(x, y, height) for x, y, _ in points])
    faces = [[loop[::-1] for loop in loops], [[i + n for i in loop] for loop in loops]]
    for loop in loops:
        for a, b in zip(loop, loop[1:] + loop[:1]):
            faces.append([[a, b, b + n, a + n]])
    if turn is not None:
        vertices = vertices @ turn.T
    planes = []
    for face in faces:
        p = vertices[face[0]]
        normal = np.cross(p, np.roll(p, -1, axis=0)).sum(axis=0)
        normal /= np.linalg.norm(normal)
        planes.append([*normal, -normal @ p.mean(axis=0)])
    return FacetModel(vertices, faces, np.array(planes), np.full(len(faces), -1))


SQUARE = [(0, 0), (1, 0), (1, 1), (0, 1)]
FRAME = [[(0, 0), (4, 0), (4, 4), (0, 4)], [(1, 1), (1, 3), (3, 3), (3, 1)]]
ELL = [(0, 0), (6, 0), (6, 1), (1, 1), (1, 5), (0, 5)]
TURN = rotation(25, 15, 10)

MODELS = {
    "cube": lambda: prism([SQUARE]),
    "frame": lambda: prism(FRAME, 2.0),
    "ell": lambda: prism([ELL], 3.0),
    "rotated-frame": lambda: prism(FRAME, 2.0, TURN),
    "rotated-ell": lambda: prism([ELL], 3.0, TURN),
}


def distinct(shape: TopoDS_Shape, kind) -> int:
    found = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, kind, found)
    return found.Extent()


def undirected_edges(facets: FacetModel) -> int:
    return len({tuple(sorted(edge)) for edge in facets.edge_uses()})


# --------------------------------------------------------------------------- mesh_of


def test_mesh_of_cadquery_box_is_closed_and_exact():
    mesh = ocp.mesh_of(cq.Workplane().box(10, 20, 30))
    assert mesh.is_closed()
    assert len(mesh.triangles) >= 12
    assert mesh.volume() == pytest.approx(6000.0, rel=1e-9)
    assert np.allclose(mesh.bounds(), [[-5, -10, -15], [5, 10, 15]])


def test_mesh_of_cadquery_shape_and_build123d_box():
    for shape in (cq.Workplane().box(1, 2, 3).val(), bd.Box(1, 2, 3)):
        mesh = ocp.mesh_of(shape)
        assert mesh.is_closed()
        assert mesh.volume() == pytest.approx(6.0, rel=1e-9)


def test_mesh_of_raw_topods_shape():
    raw = cq.Workplane().box(2, 2, 2).val().wrapped
    assert isinstance(raw, TopoDS_Shape)
    mesh = ocp.mesh_of(raw)
    assert mesh.is_closed()
    assert mesh.volume() == pytest.approx(8.0, rel=1e-9)


def test_mesh_of_workplane_takes_all_solids():
    two = cq.Workplane().box(1, 1, 1).union(cq.Workplane().box(1, 1, 1).translate((5, 0, 0)))
    mesh = ocp.mesh_of(two)
    assert mesh.is_closed()
    assert mesh.volume() == pytest.approx(2.0, rel=1e-9)


def test_mesh_of_rotated_cylinder_within_deflection():
    cylinder = cq.Workplane().cylinder(10, 3).rotate((0, 0, 0), (1, 1, 0), 33).translate((1, 2, 3))
    deflection = 0.01
    mesh = ocp.mesh_of(cylinder, deflection=deflection)
    assert mesh.is_closed()
    exact = math.pi * 3**2 * 10
    area = 2 * math.pi * 3 * 10 + 2 * math.pi * 3**2
    assert mesh.volume() > 0
    assert abs(mesh.volume() - exact) <= area * deflection


def test_mesh_of_is_outward_even_for_mirrored_and_curved_shapes():
    mirrored = bd.mirror(bd.Box(1, 2, 3).locate(bd.Location((5, 0, 0))), about=bd.Plane.YZ)
    for shape in (mirrored, bd.Sphere(2), bd.Torus(5, 1), bd.Cone(3, 1, 5)):
        mesh = ocp.mesh_of(shape)
        assert mesh.is_closed()
        assert mesh.volume() > 0


def test_mesh_of_does_not_depend_on_an_earlier_tessellation():
    # OpenCascade keeps a face's triangulation when it is finer than asked: meshing the
    # shape in place made a coarse call after a fine one return the fine mesh (and a
    # second `simplify` of one part at another resolution another segmentation).
    def sphere():
        return cq.Workplane().sphere(5)

    fresh = ocp.mesh_of(sphere(), deflection=0.5)
    used = sphere()
    fine = ocp.mesh_of(used, deflection=0.01)
    again = ocp.mesh_of(used, deflection=0.5)
    assert len(fine.triangles) > 2 * len(fresh.triangles)
    np.testing.assert_array_equal(again.triangles, fresh.triangles)
    np.testing.assert_array_equal(again.vertices, fresh.vertices)
    # The source's faces keep no triangulation of ours.
    from OCP.BRep import BRep_Tool
    from OCP.TopLoc import TopLoc_Location
    from OCP.TopoDS import TopoDS

    face = TopoDS.Face_s(ocp._explore(ocp.as_topods(used), TopAbs_FACE)[0])
    assert BRep_Tool.Triangulation_s(face, TopLoc_Location()) is None


def test_mesh_of_default_deflection_is_fine():
    sphere = cq.Workplane().sphere(5)
    mesh = ocp.mesh_of(sphere)
    assert mesh.volume() == pytest.approx(4 / 3 * math.pi * 125, rel=5e-3)


@pytest.mark.parametrize(
    "shape, kind",
    [
        (cq.Workplane().box(1, 1, 1).edges().val(), "Edge"),
        (cq.Edge.makeLine(cq.Vector(0, 0, 0), cq.Vector(1, 0, 0)).wrapped, "edge"),
        (cq.Workplane(), "Workplane"),
        (TopoDS_Shape(), "null"),
        ("box", "str"),
        (42, "int"),
    ],
)
def test_mesh_of_rejects_shapes_without_faces(shape, kind):
    with pytest.raises(InputError, match=kind):
        ocp.mesh_of(shape)


def test_mesh_of_rejects_bad_deflection():
    with pytest.raises(InputError, match="deflection"):
        ocp.mesh_of(cq.Workplane().box(1, 1, 1), deflection=-1.0)


# --------------------------------------------------------------------------- read_shape


def write_iges(shape: TopoDS_Shape, path: Path) -> None:
    writer = IGESControl_Writer("MM", 1)
    writer.AddShape(shape)
    writer.ComputeModel()
    assert writer.Write(str(path))


@pytest.mark.parametrize("suffix", [".step", ".stp", ".brep", ".iges", ".igs"])
def test_read_shape_round_trips(tmp_path, suffix):
    shape = cq.Workplane().box(3, 4, 5).faces(">Z").workplane().hole(1).val().wrapped
    path = tmp_path / f"part{suffix}"
    if suffix in (".iges", ".igs"):
        write_iges(shape, path)
    else:
        ocp.write_shape(shape, path)
    back = ocp.shape_report(ocp.read_shape(path))
    before = ocp.shape_report(shape)
    assert back["faces"] == before["faces"]
    assert back["valid"] and back["closed"]
    assert back["volume"] == pytest.approx(before["volume"], rel=1e-6)


def test_read_shape_upper_case_suffix(tmp_path):
    path = tmp_path / "PART.STEP"
    ocp.write_shape(cq.Workplane().box(1, 1, 1), path)
    assert ocp.shape_report(ocp.read_shape(path))["faces"] == 6


def test_read_shape_missing_file(tmp_path):
    path = tmp_path / "absent.step"
    with pytest.raises(InputError, match="absent.step"):
        ocp.read_shape(path)


@pytest.mark.parametrize("suffix, what", [(".step", "STEP"), (".iges", "IGES"), (".brep", "BREP")])
def test_read_shape_empty_file(tmp_path, suffix, what):
    path = tmp_path / f"empty{suffix}"
    path.write_bytes(b"")
    with pytest.raises(InputError, match=f"empty.*{what}"):
        ocp.read_shape(path)


@pytest.mark.parametrize("suffix, what", [(".step", "STEP"), (".igs", "IGES"), (".brep", "BREP")])
def test_read_shape_garbage(tmp_path, suffix, what):
    path = tmp_path / f"garbage{suffix}"
    path.write_text("this is not a CAD file\n" * 10)
    with pytest.raises(InputError, match=f"not a readable {what} file") as caught:
        ocp.read_shape(path)
    assert str(path) in str(caught.value)


def test_read_shape_step_without_shapes(tmp_path):
    path = tmp_path / "hollow.step"
    path.write_text(
        "ISO-10303-21;\nHEADER;\nFILE_DESCRIPTION((''),'2;1');\n"
        "FILE_NAME('','',(''),(''),'','','');\nFILE_SCHEMA(('AUTOMOTIVE_DESIGN'));\n"
        "ENDSEC;\nDATA;\nENDSEC;\nEND-ISO-10303-21;\n"
    )
    with pytest.raises(InputError, match="hollow.step: not a readable STEP file"):
        ocp.read_shape(path)


def test_read_shape_unknown_suffix(tmp_path):
    path = tmp_path / "part.sat"
    path.write_text("x")
    with pytest.raises(InputError, match="part.sat"):
        ocp.read_shape(path)


# --------------------------------------------------------------------------- to_shape


@pytest.mark.parametrize("name", sorted(MODELS))
def test_to_shape_is_valid_closed_and_exact(name):
    facets = MODELS[name]()
    assert facets.is_watertight()
    solid = ocp.to_shape(facets)
    report = ocp.shape_report(solid)
    assert report["valid"]
    assert report["closed"]
    assert (report["solids"], report["shells"]) == (1, 1)
    assert report["faces"] == len(facets)
    assert report["volume"] > 0
    assert report["volume"] == pytest.approx(facets.volume(), rel=1e-9)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_to_shape_shares_topology(name):
    facets = MODELS[name]()
    solid = ocp.to_shape(facets)
    assert distinct(solid, TopAbs_VERTEX) == len(facets.vertices)
    assert distinct(solid, TopAbs_EDGE) == undirected_edges(facets)


def test_to_shape_frame_keeps_its_hole_face():
    facets = MODELS["rotated-frame"]()
    back = ocp.facets_of(ocp.to_shape(facets))
    assert sorted(len(face) for face in back.faces) == sorted(len(face) for face in facets.faces)
    assert back.volume() == pytest.approx(facets.volume(), rel=1e-9)


def test_to_shape_vertices_lie_on_the_solid():
    facets = MODELS["rotated-ell"]()
    solid = ocp.to_shape(facets)
    assert ocp.distances_to_shape(facets.vertices, solid).max() < 1e-9


def test_to_shape_reverses_an_inside_out_model():
    facets = MODELS["cube"]()
    inverted = FacetModel(
        facets.vertices,
        [[loop[::-1] for loop in face] for face in facets.faces],
        facets.planes * np.array([-1, -1, -1, -1]),
        facets.segments,
    )
    report = ocp.shape_report(ocp.to_shape(inverted))
    assert report["valid"] and report["faces"] == 6
    assert report["volume"] == pytest.approx(1.0, rel=1e-9)


def test_to_shape_rejects_open_and_empty_models():
    facets = MODELS["cube"]()
    open_box = FacetModel(
        facets.vertices, facets.faces[1:], facets.planes[1:], facets.segments[1:]
    )
    with pytest.raises(InputError, match="watertight"):
        ocp.to_shape(open_box)
    with pytest.raises(InputError, match="no faces"):
        ocp.to_shape(FacetModel(np.zeros((0, 3))))


# --------------------------------------------------------------------------- reports, writing


def test_shape_report_of_a_box():
    report = ocp.shape_report(cq.Workplane().box(1, 2, 3))
    assert np.allclose(report.pop("bbox"), [[-0.5, -1, -1.5], [0.5, 1, 1.5]])
    assert report == {
        "valid": True,
        "closed": True,
        "solids": 1,
        "shells": 1,
        "faces": 6,
        "volume": pytest.approx(6.0),
        "area": pytest.approx(22.0),
    }


def test_shape_report_of_an_open_shell():
    shell = cq.Shell.makeShell(cq.Workplane().box(1, 1, 1).faces().vals()[:5])
    report = ocp.shape_report(shell)
    assert not report["closed"]
    assert report["faces"] == 5


def test_simplify_analyses_its_output_once(monkeypatch) -> None:
    # to_shape raises unless the analyzer finds its solid valid; the report that follows
    # takes that answer instead of analysing the solid again.
    analysed = []
    analyzer = ocp.BRepCheck_Analyzer

    def counting(shape):
        analysed.append(shape)
        return analyzer(shape)

    monkeypatch.setattr(ocp, "BRepCheck_Analyzer", counting)
    facets = MODELS["rotated-frame"]()
    report = ocp.shape_report(ocp.to_shape(facets), checked=True)
    assert report["valid"] and len(analysed) == 1
    # Unchecked, the report analyses the shape itself.
    assert ocp.shape_report(cq.Workplane().box(1, 1, 1))["valid"] and len(analysed) == 2


@pytest.mark.parametrize("suffix", [".step", ".stp", ".brep"])
def test_write_shape_brep_formats_read_back(tmp_path, suffix):
    facets = MODELS["rotated-frame"]()
    path = tmp_path / f"out{suffix}"
    ocp.write_shape(ocp.to_shape(facets), path)
    report = ocp.shape_report(ocp.read_shape(path))
    assert report["valid"] and report["closed"]
    assert report["faces"] == len(facets)
    assert report["volume"] == pytest.approx(facets.volume(), rel=1e-9)


@pytest.mark.parametrize("suffix", [".stl", ".obj"])
def test_write_shape_mesh_formats_read_back(tmp_path, suffix):
    facets = MODELS["rotated-ell"]()
    path = tmp_path / f"out{suffix}"
    ocp.write_shape(ocp.to_shape(facets), path)
    back = trimesh.load(path, force="mesh")
    assert back.is_watertight
    assert back.volume == pytest.approx(facets.volume(), rel=1e-6)


def test_write_shape_writes_exactly_the_path(tmp_path):
    path = tmp_path / "a.tmp.step"
    ocp.write_shape(cq.Workplane().box(1, 1, 1), path)
    assert [p.name for p in tmp_path.iterdir()] == ["a.tmp.step"]


def test_write_shape_unknown_extension(tmp_path):
    with pytest.raises(InputError, match="out.xyz"):
        ocp.write_shape(cq.Workplane().box(1, 1, 1), tmp_path / "out.xyz")


# --------------------------------------------------------------------------- distances


def test_distances_to_shape_are_exact():
    box = cq.Workplane().box(2, 2, 2)
    points = np.array([[0, 0, 0], [3, 0, 0], [1, 1, 1], [0, 0, 1], [2, 2, 1]], dtype=float)
    distances = ocp.distances_to_shape(points, box)
    assert distances.dtype == np.float64 and distances.shape == (5,)
    assert np.allclose(distances, [1, 2, 0, 0, math.sqrt(2)], atol=1e-12)


def test_distances_from_a_mesh_to_a_cylinder():
    cylinder = cq.Workplane().cylinder(4, 1)
    mesh = ocp.mesh_of(cylinder, deflection=0.005)
    distances = ocp.distances_to_shape(mesh.vertices[:200], cylinder)
    assert distances.max() < 1e-6


def test_facets_of_rejects_curved_shapes():
    with pytest.raises(InputError, match="non-planar"):
        ocp.facets_of(cq.Workplane().cylinder(1, 1))


def test_plane_normals_point_out_of_chamfers_too():
    # OpenCascade makes chamfer faces on left-handed plane frames, where the surface's
    # normal is the opposite of the frame's axis. A convex part: every outward normal
    # points away from the centre.
    part = cq.Workplane().box(60, 30, 20).edges("|Z").chamfer(4).edges(">Z").chamfer(2)
    normals, curved = ocp.plane_normals(part)
    assert curved == 0 and len(normals) == 4 + 4 + 6 + 4
    faces = ocp._explore(ocp.as_topods(part), TopAbs_FACE)
    for face, normal in zip(faces, normals):
        centre = np.asarray(cq.Face(face).Center().toTuple())
        assert centre @ normal > 0


def test_facets_of_a_chamfered_box_is_outward():
    part = cq.Workplane().box(60, 30, 20).edges("|Z").chamfer(4)
    model = ocp.facets_of(part)
    assert model.volume() == pytest.approx(part.val().Volume(), rel=1e-9)
    for loops, plane in zip(model.faces, model.planes):
        assert area_vector(model.vertices[loops[0]]) @ plane[:3] > 0
        assert (model.vertices[loops[0]].mean(axis=0) @ plane[:3]) > 0
