"""The OpenCASCADE backend: the only module that imports OCP and cadquery.

It turns B-rep shapes into `Mesh` objects, reads and writes CAD files, and rebuilds a
`FacetModel` as a planar B-rep solid with shared topology.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import _opencascade  # noqa: F401  (loads OCP, the collector paused)

# isort: split
from OCP.Bnd import Bnd_Box
from OCP.BRep import BRep_Builder, BRep_Tool
from OCP.BRepAdaptor import BRepAdaptor_Curve, BRepAdaptor_Surface
from OCP.BRepBndLib import BRepBndLib
from OCP.BRepBuilderAPI import (
    BRepBuilderAPI_Copy,
    BRepBuilderAPI_MakeEdge,
    BRepBuilderAPI_MakeVertex,
)
from OCP.BRepCheck import BRepCheck_Analyzer, BRepCheck_NoError, BRepCheck_Shell
from OCP.BRepExtrema import BRepExtrema_DistShapeShape
from OCP.BRepGProp import BRepGProp
from OCP.BRepLib import BRepLib
from OCP.BRepMesh import BRepMesh_IncrementalMesh
from OCP.BRepTools import BRepTools, BRepTools_WireExplorer
from OCP.Geom import Geom_Plane
from OCP.GeomAbs import GeomAbs_Line, GeomAbs_Plane
from OCP.gp import gp_Ax3, gp_Dir, gp_Pln, gp_Pnt
from OCP.GProp import GProp_GProps
from OCP.IFSelect import IFSelect_RetDone
from OCP.IGESControl import IGESControl_Reader
from OCP.Message import Message, Message_Gravity
from OCP.Precision import Precision
from OCP.STEPControl import STEPControl_AsIs, STEPControl_Reader, STEPControl_Writer
from OCP.TopAbs import (
    TopAbs_COMPOUND,
    TopAbs_EDGE,
    TopAbs_FACE,
    TopAbs_REVERSED,
    TopAbs_ShapeEnum,
    TopAbs_SHELL,
    TopAbs_SOLID,
    TopAbs_VERTEX,
    TopAbs_WIRE,
)
from OCP.TopExp import TopExp, TopExp_Explorer
from OCP.TopLoc import TopLoc_Location
from OCP.TopoDS import (
    TopoDS,
    TopoDS_Compound,
    TopoDS_Edge,
    TopoDS_Face,
    TopoDS_Shape,
    TopoDS_Shell,
    TopoDS_Solid,
    TopoDS_Vertex,
    TopoDS_Wire,
)
from OCP.TopTools import TopTools_IndexedMapOfShape

from ..errors import InputError, InternalError, OutputError
from ..io import merge_coincident
from ..types import FacetModel, Mesh, area_vector

log = logging.getLogger(__name__)

# OpenCascade prints transfer statistics on stdout by default; only failures matter here
# (cadquery does the same when it is imported, which this backend no longer needs).
for _printer in Message.DefaultMessenger_s().Printers():
    _printer.SetTraceLevel(Message_Gravity.Message_Fail)

#: Default linear deflection as a fraction of the bounding-box diagonal.
DEFLECTION_FRACTION = 1.0 / 1280.0


# --------------------------------------------------------------------------- shapes


def _kind(shape: object) -> str:
    """Name what the user handed in, for error messages (e.g. ``'cadquery Edge'``)."""
    if isinstance(shape, TopoDS_Shape):
        if shape.IsNull():
            return "null TopoDS_Shape"
        return f"TopoDS_Shape of type {_type_name(shape.ShapeType())}"
    module = type(shape).__module__.split(".")[0]
    return f"{module} {type(shape).__name__}"


def _type_name(kind: TopAbs_ShapeEnum) -> str:
    return kind.name.replace("TopAbs_", "").lower()


def _explore(shape: TopoDS_Shape, kind: TopAbs_ShapeEnum) -> list[TopoDS_Shape]:
    """Return the sub-shapes of `shape` of type `kind`, in exploration order."""
    found = []
    explorer = TopExp_Explorer(shape, kind)
    while explorer.More():
        found.append(explorer.Current())
        explorer.Next()
    return found


def _compound(shapes: list[TopoDS_Shape]) -> TopoDS_Compound:
    builder = BRep_Builder()
    compound = TopoDS_Compound()
    builder.MakeCompound(compound)
    for shape in shapes:
        builder.Add(compound, shape)
    return compound


def _is_workplane(shape: object) -> bool:
    """Whether `shape` is a cadquery Workplane, without importing cadquery (2 s) for it."""
    cadquery = sys.modules.get("cadquery")
    return cadquery is not None and isinstance(shape, cadquery.Workplane)


def _workplane_solids(workplane: Any) -> TopoDS_Shape:
    """Return a compound of every solid a cadquery Workplane holds."""
    solids = []
    for value in workplane.vals():
        wrapped = getattr(value, "wrapped", None)
        if isinstance(wrapped, TopoDS_Shape) and not wrapped.IsNull():
            solids.extend(_explore(wrapped, TopAbs_SOLID))
    if not solids:
        raise InputError("the cadquery Workplane holds no solid")
    return solids[0] if len(solids) == 1 else _compound(solids)


def as_topods(shape: object) -> TopoDS_Shape:
    """Return the OCP shape behind a cadquery, build123d or raw OCP shape.

    Parameters
    ----------
    shape : cadquery.Workplane, cadquery.Shape, build123d.Shape or TopoDS_Shape
        A Workplane stands for all its solids; the other kinds for their ``wrapped`` shape.

    Raises
    ------
    InputError
        For an unsupported type or a null shape.
    """
    if _is_workplane(shape):
        return _workplane_solids(shape)
    wrapped = shape if isinstance(shape, TopoDS_Shape) else getattr(shape, "wrapped", None)
    if not isinstance(wrapped, TopoDS_Shape):
        raise InputError(
            f"unsupported shape type {type(shape).__module__}.{type(shape).__name__}; expected "
            "a cadquery Workplane or Shape, a build123d Shape or an OCP TopoDS_Shape"
        )
    if wrapped.IsNull():
        raise InputError(f"the {_kind(shape)} is a null shape")
    return wrapped


def _bounding_box(shape: TopoDS_Shape) -> np.ndarray:
    """Return the (2, 3) float64 tight bounding box of `shape`."""
    box = Bnd_Box()
    BRepBndLib.AddOptimal_s(shape, box, False, False)
    if box.IsVoid():
        raise InputError("the shape has an empty bounding box")
    xmin, ymin, zmin, xmax, ymax, zmax = box.Get()
    return np.array([[xmin, ymin, zmin], [xmax, ymax, zmax]], dtype=np.float64)


# --------------------------------------------------------------------------- tessellation


def _face_triangles(face: TopoDS_Face) -> tuple[np.ndarray, np.ndarray] | None:
    """Return the nodes (k, 3) and outward triangles (t, 3, 0-based) of a meshed face."""
    location = TopLoc_Location()
    triangulation = BRep_Tool.Triangulation_s(face, location)
    if triangulation is None or triangulation.NbTriangles() == 0:
        return None
    transform = location.Transformation()
    nodes = np.array(
        [
            triangulation.Node(i).Transformed(transform).Coord()
            for i in range(1, triangulation.NbNodes() + 1)
        ],
        dtype=np.float64,
    )
    triangles = (
        np.array(
            [triangulation.Triangle(i).Get() for i in range(1, triangulation.NbTriangles() + 1)],
            dtype=np.int64,
        )
        - 1
    )
    if (face.Orientation() == TopAbs_REVERSED) != transform.IsNegative():
        triangles = triangles[:, ::-1]
    return nodes, triangles


def mesh_of(shape: object, deflection: float | None = None, angular: float = 0.2) -> Mesh:
    """Tessellate a B-rep shape into an outward-oriented triangle mesh.

    The shape is tessellated afresh on a copy: a triangulation it already holds (from a
    viewer, or an earlier call at another deflection, which OpenCascade would keep when
    finer) neither changes the result nor is changed.

    Parameters
    ----------
    shape : cadquery.Workplane, cadquery.Shape, build123d.Shape or TopoDS_Shape
        The shape; a Workplane stands for all its solids.
    deflection : float, optional
        Linear deflection in model units; default the bounding-box diagonal / 1280.
    angular : float
        Angular deflection in radians.

    Returns
    -------
    Mesh
        Nodes that coincide exactly are merged, so a closed solid gives a closed mesh.

    Raises
    ------
    InputError
        For an unsupported type, a shape without faces or one that does not mesh.
    """
    copy = triangulated(shape, deflection, angular)
    return _collect([TopoDS.Face_s(face) for face in _explore(copy, TopAbs_FACE)], shape)


def triangulated(
    shape: object, deflection: float | None = None, angular: float = 0.2
) -> TopoDS_Shape:
    """Return a copy of a shape whose faces are triangulated at `deflection`.

    The copy carries the geometry and not the source's triangulation, so the result
    depends on `deflection` only (see `mesh_of` for the parameters and errors).
    """
    topods = as_topods(shape)
    if not _explore(topods, TopAbs_FACE):
        raise InputError(f"the {_kind(shape)} has no faces to tessellate")
    if deflection is None:
        bounds = _bounding_box(topods)
        deflection = float(np.linalg.norm(bounds[1] - bounds[0])) * DEFLECTION_FRACTION
    if not np.isfinite(deflection) or deflection <= 0:
        raise InputError(f"deflection must be a positive number, got {deflection}")
    copy = BRepBuilderAPI_Copy(topods, True, False).Shape()
    BRepMesh_IncrementalMesh(copy, deflection, False, angular, True)
    return copy


def _collect(faces: list[TopoDS_Face], source: object) -> Mesh:
    """Gather the triangulations of `faces` into one merged mesh."""
    all_nodes, all_triangles, offset, missing = [], [], 0, 0
    for face in faces:
        meshed = _face_triangles(face)
        if meshed is None:
            missing += 1
            continue
        all_nodes.append(meshed[0])
        all_triangles.append(meshed[1] + offset)
        offset += len(meshed[0])
    if missing:
        log.warning(
            "%d of %d faces of the %s have no triangulation", missing, len(faces), _kind(source)
        )
    if not all_nodes:
        raise InputError(f"the {_kind(source)} did not tessellate into any triangle")
    return merge_coincident(np.concatenate(all_nodes), np.concatenate(all_triangles))


# --------------------------------------------------------------------------- reading


def _check_readable(path: Path, what: str) -> None:
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if not path.is_file():
        raise InputError(f"{path}: not a file")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: empty file, not a readable {what} file")


def _read_xde(reader: Any, path: Path, what: str) -> TopoDS_Shape:
    """Read a STEP or IGES file with a ``XSControl_Reader``-like reader."""
    _check_readable(path, what)
    # The status must be checked before anything else: OCP crashes on a failed reader.
    if reader.ReadFile(str(path)) != IFSelect_RetDone:
        raise InputError(f"{path}: not a readable {what} file")
    if reader.TransferRoots() == 0:
        raise InputError(f"{path}: not a readable {what} file (it holds no transferable shape)")
    return _nonempty(reader.OneShape(), path, what)


def _nonempty(shape: TopoDS_Shape, path: Path, what: str) -> TopoDS_Shape:
    if shape is None or shape.IsNull() or not _explore(shape, TopAbs_FACE):
        raise InputError(f"{path}: not a readable {what} file (it holds no faces)")
    return shape


def _read_brep(path: Path) -> TopoDS_Shape:
    _check_readable(path, "BREP")
    shape = TopoDS_Shape()
    try:
        ok = BRepTools.Read_s(shape, str(path), BRep_Builder())
    except Exception as error:  # OCP raises Standard_Failure subclasses for bad content.
        raise InputError(f"{path}: not a readable BREP file ({error})") from error
    if not ok:
        raise InputError(f"{path}: not a readable BREP file")
    return _nonempty(shape, path, "BREP")


_READERS: dict[str, Callable[[Path], TopoDS_Shape]] = {
    ".step": lambda path: _read_xde(STEPControl_Reader(), path, "STEP"),
    ".stp": lambda path: _read_xde(STEPControl_Reader(), path, "STEP"),
    ".iges": lambda path: _read_xde(IGESControl_Reader(), path, "IGES"),
    ".igs": lambda path: _read_xde(IGESControl_Reader(), path, "IGES"),
    ".brep": _read_brep,
}


def read_shape(path: str | Path) -> TopoDS_Shape:
    """Read a STEP, IGES or BREP file.

    Parameters
    ----------
    path : str or Path
        A ``.step``/``.stp``, ``.iges``/``.igs`` or ``.brep`` file.

    Returns
    -------
    TopoDS_Shape
        The file's shape (a compound when it holds several roots).

    Raises
    ------
    InputError
        When the file is missing, empty, of an unknown kind or unreadable; the message
        starts with the path.
    """
    path = Path(path)
    reader = _READERS.get(path.suffix.lower())
    if reader is None:
        raise InputError(
            f"{path}: unknown B-rep extension {path.suffix!r}; expected one of "
            + ", ".join(_READERS)
        )
    return reader(path)


# --------------------------------------------------------------------------- facets to B-rep


def _tolerance(facets: FacetModel) -> float:
    """Tolerance for vertices and edges: covers the vertices' distance from their planes."""
    return max(Precision.Confusion_s(), 1.5 * facets.max_plane_distance())


def _make_vertex(point: np.ndarray, tolerance: float) -> TopoDS_Vertex:
    vertex = TopoDS_Vertex()
    BRep_Builder().MakeVertex(vertex, gp_Pnt(*point.tolist()), tolerance)
    return vertex


class _Topology:
    """Shared vertices and edges of a facet model, created once on first use."""

    def __init__(self, facets: FacetModel, tolerance: float) -> None:
        self.facets = facets
        self.tolerance = tolerance
        self.vertices: dict[int, TopoDS_Vertex] = {}
        self.edges: dict[tuple[int, int], TopoDS_Edge] = {}

    def vertex(self, index: int) -> TopoDS_Vertex:
        if index not in self.vertices:
            self.vertices[index] = _make_vertex(self.facets.vertices[index], self.tolerance)
        return self.vertices[index]

    def edge(self, a: int, b: int) -> TopoDS_Shape:
        """Return the edge from vertex `a` to vertex `b`, oriented along the loop."""
        key = (min(a, b), max(a, b))
        if key not in self.edges:
            self.edges[key] = self._make_edge(*key)
        edge = self.edges[key]
        return edge if a < b else edge.Reversed()

    def _make_edge(self, a: int, b: int) -> TopoDS_Edge:
        maker = BRepBuilderAPI_MakeEdge(self.vertex(a), self.vertex(b))
        if not maker.IsDone():
            raise InputError(f"the facet model's edge ({a}, {b}) joins coincident vertices")
        edge = maker.Edge()
        BRep_Builder().UpdateEdge(edge, self.tolerance)
        return edge

    def wire(self, loop: np.ndarray) -> TopoDS_Wire:
        """Return the closed wire through the loop's vertices, built from shared edges."""
        builder = BRep_Builder()
        wire = TopoDS_Wire()
        builder.MakeWire(wire)
        indices = loop.tolist()
        for a, b in zip(indices, indices[1:] + indices[:1]):
            builder.Add(wire, self.edge(a, b))
        wire.Closed(True)
        return wire


def _plane(facets: FacetModel, index: int) -> gp_Pln:
    """Return the face's plane, through the projected outer-loop centroid, normal outward."""
    normal = facets.planes[index, :3] / np.linalg.norm(facets.planes[index, :3])
    offset = facets.planes[index, 3] / np.linalg.norm(facets.planes[index, :3])
    outer = facets.vertices[facets.faces[index][0]]
    if area_vector(outer) @ normal < 0:
        log.warning("face %d: plane normal opposes its outer loop; following the loop", index)
        normal, offset = -normal, -offset
    centre = outer.mean(axis=0)
    origin = centre - (normal @ centre + offset) * normal
    return gp_Pln(gp_Ax3(gp_Pnt(*origin.tolist()), gp_Dir(*normal.tolist())))


def _face(facets: FacetModel, index: int, topology: _Topology) -> TopoDS_Face:
    """Build face `index` on its plane from its outer wire and hole wires."""
    builder = BRep_Builder()
    face = TopoDS_Face()
    builder.MakeFace(face, Geom_Plane(_plane(facets, index)), topology.tolerance)
    for loop in facets.faces[index]:
        if len(loop) < 3:
            raise InputError(f"face {index} has a loop of {len(loop)} vertices")
        builder.Add(face, topology.wire(loop))
    for edge in _explore(face, TopAbs_EDGE):
        BRepLib.BuildPCurveForEdgeOnPlane_s(TopoDS.Edge_s(edge), face)
    return face


def _shell(faces: list[TopoDS_Face]) -> TopoDS_Shell:
    builder = BRep_Builder()
    shell = TopoDS_Shell()
    builder.MakeShell(shell)
    for face in faces:
        builder.Add(shell, face)
    shell.Closed(BRep_Tool.IsClosed_s(shell))
    return shell


def _solid(shell: TopoDS_Shape) -> TopoDS_Solid:
    builder = BRep_Builder()
    solid = TopoDS_Solid()
    builder.MakeSolid(solid)
    builder.Add(solid, shell)
    return solid


def _volume(shape: TopoDS_Shape) -> float:
    props = GProp_GProps()
    BRepGProp.VolumeProperties_s(shape, props)
    return float(props.Mass())


def to_shape(facets: FacetModel) -> TopoDS_Shape:
    """Rebuild a facet model as planar B-rep solids with shared topology.

    Parameters
    ----------
    facets : FacetModel
        A watertight model; each face becomes exactly one planar ``TopoDS_Face``.

    Returns
    -------
    TopoDS_Solid or TopoDS_Compound
        One vertex per used model vertex, one edge per undirected model edge (used by
        both its faces), one face per model face; one closed shell per connected part of
        the surface, grouped into one solid per outer shell with its cavities. A single
        solid is returned as such, several as a compound of solids.

    Raises
    ------
    InputError
        When the model is empty or not watertight.
    InternalError
        When the result fails ``BRepCheck_Analyzer`` (a bug upstream).
    """
    if len(facets) == 0:
        raise InputError("the facet model has no faces")
    if not facets.is_watertight():
        raise InputError("the facet model is not watertight")
    topology = _Topology(facets, _tolerance(facets))
    faces = [_face(facets, index, topology) for index in range(len(facets))]
    groups = facets.solids()
    if not groups:
        log.warning("the facet model is inside out; reversing it")
        return _solid(_shell(faces).Reversed())
    solids = []
    for outer, cavities in groups:
        builder = BRep_Builder()
        solid = TopoDS_Solid()
        builder.MakeSolid(solid)
        for shell_faces in [outer, *cavities]:
            builder.Add(solid, _shell([faces[f] for f in shell_faces]))
        solids.append(solid)
    shape = solids[0] if len(solids) == 1 else _compound(solids)
    if not BRepCheck_Analyzer(shape).IsValid():
        raise InternalError("the B-rep solid built from the facet model is not valid")
    return shape


# --------------------------------------------------------------------------- reports


def _closed(shape: TopoDS_Shape) -> bool:
    """Whether `shape` has shells and every one of them is closed."""
    shells = _explore(shape, TopAbs_SHELL)
    return bool(shells) and all(
        BRepCheck_Shell(TopoDS.Shell_s(shell)).Closed(False) == BRepCheck_NoError
        for shell in shells
    )


def _count(shape: TopoDS_Shape, kind: TopAbs_ShapeEnum) -> int:
    """Count the distinct sub-shapes of `shape` of type `kind`."""
    found = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, kind, found)
    return found.Extent()


def shape_report(shape: object, *, checked: bool = False) -> dict[str, Any]:
    """Summarise a B-rep shape's validity and size.

    Parameters
    ----------
    shape : cadquery.Workplane, cadquery.Shape, build123d.Shape or TopoDS_Shape
        The shape to describe.
    checked : bool
        The shape comes from `to_shape`, which raises unless ``BRepCheck_Analyzer``
        finds it valid: ``valid`` is then True without analysing it a second time (half
        a minute on a scan of 33 000 faces).

    Returns
    -------
    dict
        ``valid`` (bool, ``BRepCheck_Analyzer``), ``closed`` (bool, every shell closed),
        ``solids``, ``shells``, ``faces`` (int, distinct sub-shapes), ``volume``, ``area``
        (float) and ``bbox`` ((2, 3) nested list of float).
    """
    topods = as_topods(shape)
    area = GProp_GProps()
    BRepGProp.SurfaceProperties_s(topods, area)
    return {
        "valid": checked or bool(BRepCheck_Analyzer(topods).IsValid()),
        "closed": _closed(topods),
        "solids": _count(topods, TopAbs_SOLID),
        "shells": _count(topods, TopAbs_SHELL),
        "faces": _count(topods, TopAbs_FACE),
        "volume": _volume(topods),
        "area": float(area.Mass()),
        "bbox": _bounding_box(topods).tolist(),
    }


def _outward_normal(face: TopoDS_Face) -> np.ndarray | None:
    """Return the (3,) float64 outward unit normal of a planar face, or None if not planar."""
    surface = BRepAdaptor_Surface(face)
    if surface.GetType() != GeomAbs_Plane:
        return None
    plane = surface.Plane()
    direction = plane.Axis().Direction()
    normal = np.array([direction.X(), direction.Y(), direction.Z()], dtype=np.float64)
    # The surface's normal (dU x dV) is the axis only for a right-handed frame: chamfers,
    # for one, come on left-handed ones.
    if not plane.Position().Direct():
        normal = -normal
    return -normal if face.Orientation() == TopAbs_REVERSED else normal


def plane_normals(shape: object) -> tuple[np.ndarray, int]:
    """Return the outward normals of the planar faces of a shape and the non-planar count.

    Parameters
    ----------
    shape : cadquery.Workplane, cadquery.Shape, build123d.Shape or TopoDS_Shape
        The shape to inspect.

    Returns
    -------
    normals : (k, 3) float64
        Outward unit normal of each planar face, in exploration order.
    curved : int
        How many faces are not planar.
    """
    normals = [
        _outward_normal(TopoDS.Face_s(face)) for face in _explore(as_topods(shape), TopAbs_FACE)
    ]
    planar = [normal for normal in normals if normal is not None]
    return np.array(planar, dtype=np.float64).reshape(-1, 3), len(normals) - len(planar)


def _loop(wire: TopoDS_Wire, face: TopoDS_Face, vertices: TopTools_IndexedMapOfShape) -> list[int]:
    """Return the vertex indices of a wire of straight edges, in the wire's order."""
    loop = []
    explorer = BRepTools_WireExplorer(wire, face)
    while explorer.More():
        if BRepAdaptor_Curve(explorer.Current()).GetType() != GeomAbs_Line:
            raise InputError("the shape has a curved edge; only straight edges make facets")
        loop.append(vertices.FindIndex(explorer.CurrentVertex()) - 1)
        explorer.Next()
    return loop


def _facet_face(
    face: TopoDS_Face, vertices: TopTools_IndexedMapOfShape, points: np.ndarray
) -> tuple[list[list[int]], np.ndarray]:
    """Return a planar face's loops (outer first, CCW from outside) and its plane (4,)."""
    normal = _outward_normal(face)
    if normal is None:
        raise InputError("the shape has a non-planar face; only planar faces make facets")
    outer = BRepTools.OuterWire_s(face)
    wires = [outer] + [
        TopoDS.Wire_s(wire) for wire in _explore(face, TopAbs_WIRE) if not wire.IsSame(outer)
    ]
    loops = [_loop(wire, face, vertices) for wire in wires]
    if area_vector(points[loops[0]]) @ normal < 0:
        loops = [loop[::-1] for loop in loops]
    anchor = points[loops[0]].mean(axis=0)
    return loops, np.append(normal, -normal @ anchor)


def facets_of(shape: object) -> FacetModel:
    """Return the facet model of a B-rep whose faces are planar and edges straight.

    Parameters
    ----------
    shape : cadquery.Workplane, cadquery.Shape, build123d.Shape or TopoDS_Shape
        A polyhedral solid, e.g. `facetize.demo.demo_part()` or a `to_shape` result.

    Returns
    -------
    FacetModel
        One face per B-rep face (segments all -1), shared vertices from the B-rep's.

    Raises
    ------
    InputError
        For a curved face or edge, or a shape without faces.
    """
    topods = as_topods(shape)
    vertices = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(topods, TopAbs_VERTEX, vertices)
    points = np.array(
        [
            BRep_Tool.Pnt_s(TopoDS.Vertex_s(vertices.FindKey(i))).Coord()
            for i in range(1, vertices.Extent() + 1)
        ],
        dtype=np.float64,
    ).reshape(-1, 3)
    faces = [TopoDS.Face_s(face) for face in _explore(topods, TopAbs_FACE)]
    if not faces:
        raise InputError(f"the {_kind(shape)} has no faces")
    loops, planes = zip(*(_facet_face(face, vertices, points) for face in faces))
    return FacetModel(points, list(loops), np.array(planes), np.full(len(faces), -1))


# --------------------------------------------------------------------------- writing


def _write_step(shape: TopoDS_Shape, path: Path) -> None:
    writer = STEPControl_Writer()
    if writer.Transfer(shape, STEPControl_AsIs) != IFSelect_RetDone:
        raise OutputError(f"{path}: the shape could not be transferred to STEP")
    if writer.Write(str(path)) != IFSelect_RetDone:
        raise OutputError(f"{path}: could not write the STEP file")


def _write_brep(shape: TopoDS_Shape, path: Path) -> None:
    if not BRepTools.Write_s(shape, str(path)):
        raise OutputError(f"{path}: could not write the BREP file")


def _write_stl(shape: TopoDS_Shape, path: Path) -> None:
    import trimesh  # only here: it takes half a second to import

    mesh = mesh_of(shape)
    try:
        trimesh.Trimesh(mesh.vertices, mesh.triangles, process=False).export(
            str(path), file_type="stl"
        )
    except OSError as error:
        raise OutputError(f"{path}: could not write the STL file ({error})") from error


def _obj_text(mesh: Mesh) -> str:
    vertices = "".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in mesh.vertices.tolist())
    faces = "".join(f"f {a} {b} {c}\n" for a, b, c in (mesh.triangles + 1).tolist())
    return "# facetize\n" + vertices + faces


def _write_obj(shape: TopoDS_Shape, path: Path) -> None:
    try:
        path.write_text(_obj_text(mesh_of(shape)), encoding="ascii")
    except OSError as error:
        raise OutputError(f"{path}: could not write the OBJ file ({error})") from error


_WRITERS: dict[str, Callable[[TopoDS_Shape, Path], None]] = {
    ".step": _write_step,
    ".stp": _write_step,
    ".brep": _write_brep,
    ".stl": _write_stl,
    ".obj": _write_obj,
}


def write_shape(shape: object, path: str | Path) -> None:
    """Write a shape to exactly `path`, in the format its extension names.

    Parameters
    ----------
    shape : cadquery.Workplane, cadquery.Shape, build123d.Shape or TopoDS_Shape
        The shape to write.
    path : str or Path
        ``.step``/``.stp`` (AP214, as is), ``.brep``, ``.stl`` (binary) or ``.obj``.

    Raises
    ------
    InputError
        For an unknown extension.
    OutputError
        When the file cannot be written.
    """
    path = Path(path)
    writer = _WRITERS.get(path.suffix.lower())
    if writer is None:
        raise InputError(
            f"{path}: unknown output extension {path.suffix!r}; expected one of "
            + ", ".join(_WRITERS)
        )
    writer(as_topods(shape), path)


# --------------------------------------------------------------------------- distances


def _surface_of(shape: TopoDS_Shape) -> TopoDS_Shape:
    """Return the faces of `shape` as a compound (so inside points do not read as 0)."""
    if shape.ShapeType() in (TopAbs_SOLID, TopAbs_COMPOUND) or _explore(shape, TopAbs_SOLID):
        faces = _explore(shape, TopAbs_FACE)
        if faces:
            return _compound(faces)
    return shape


def distances_to_shape(points: np.ndarray, shape: object) -> np.ndarray:
    """Return the exact distance of each point to the surface of a shape.

    Parameters
    ----------
    points : (n, 3) float64
        Query points, in model units.
    shape : cadquery.Workplane, cadquery.Shape, build123d.Shape or TopoDS_Shape
        The target; a solid is measured by its boundary faces, so a point inside it has a
        positive distance too.

    Returns
    -------
    (n,) float64
        Distances from ``BRepExtrema_DistShapeShape``.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    extrema = BRepExtrema_DistShapeShape()
    extrema.LoadS2(_surface_of(as_topods(shape)))
    distances = np.empty(len(points), dtype=np.float64)
    for row, point in enumerate(points.tolist()):
        extrema.LoadS1(BRepBuilderAPI_MakeVertex(gp_Pnt(*point)).Vertex())
        if not extrema.Perform() or not extrema.IsDone():
            raise InternalError(f"no distance from point {point} to the shape")
        distances[row] = extrema.Value()
    return distances
