"""The FreeCAD backend: FreeCAD's own ``Part`` and ``Mesh`` modules, nothing else.

It runs inside FreeCAD's process (the workbench, ``freecadcmd`` scripts and macros),
where FreeCAD has loaded its own OpenCascade: importing OCP or cadquery there would load
a second one. This module turns Part shapes, Mesh objects and Points into the pipeline's
neutral types, rebuilds a `FacetModel` as a planar ``Part.Solid`` with shared vertices
and edges, checks it and writes it.
"""

from __future__ import annotations

import itertools
import logging
from pathlib import Path
from typing import Any, Callable

import FreeCAD as App  # noqa: N813 (FreeCAD's own convention)
import Mesh as FreeCADMesh  # noqa: N813
import numpy as np
import Part

from ..errors import InputError, InternalError, OutputError
from ..io import merge_coincident
from ..types import FacetModel, Mesh, area_vector

log = logging.getLogger(__name__)

#: Default linear deflection as a fraction of the bounding-box diagonal (as the OCP backend).
DEFLECTION_FRACTION = 1.0 / 1280.0
#: OpenCascade's ``Precision::Confusion()``: the default vertex and edge tolerance.
CONFUSION = 1e-7


# --------------------------------------------------------------------------- inputs


def describe(thing: object) -> str:
    """Name a document object or shape for error messages, e.g. ``'Box (Part::Box)'``.

    Parameters
    ----------
    thing : App.DocumentObject or Part.Shape or Mesh.Mesh or object
        What the user handed in.
    """
    if isinstance(thing, App.DocumentObject):
        label = getattr(thing, "Label", "") or thing.Name
        return f"{label} ({thing.TypeId})"
    if isinstance(thing, Part.Shape):
        return "null Part shape" if thing.isNull() else f"Part {thing.ShapeType.lower()}"
    if isinstance(thing, FreeCADMesh.Mesh):
        return "Mesh.Mesh"
    return f"{type(thing).__module__}.{type(thing).__name__}"


def _points_object(thing: object) -> Any | None:
    """Return the ``Points.Points`` of a Points object or the value itself, else None."""
    try:
        import Points
    except ImportError:  # a FreeCAD built without the Points module
        return None
    if isinstance(thing, Points.Points):
        return thing
    value = getattr(thing, "Points", None)
    return value if isinstance(value, Points.Points) else None


def source_kind(thing: object) -> str:
    """Return what `thing` is as a pipeline input: ``"shape"``, ``"mesh"`` or ``"points"``.

    Parameters
    ----------
    thing : App.DocumentObject or Part.Shape or Mesh.Mesh or Points.Points
        A Part feature (or any object with a ``Shape``), a Mesh feature, a Points
        feature, or the bare shape, mesh or point cloud.

    Raises
    ------
    InputError
        For anything else (an App::Part group, a spreadsheet, ...), naming it.
    """
    if isinstance(thing, FreeCADMesh.Mesh) or isinstance(
        getattr(thing, "Mesh", None), FreeCADMesh.Mesh
    ):
        return "mesh"
    if _points_object(thing) is not None:
        return "points"
    if isinstance(thing, Part.Shape) or isinstance(getattr(thing, "Shape", None), Part.Shape):
        return "shape"
    raise InputError(
        f"{describe(thing)}: not a Part solid, a Mesh or a Points object; select Part solids, "
        "Mesh objects or Points"
    )


def solids_of(thing: object) -> Part.Shape:
    """Return the solids of a Part object or shape, as one shape (a compound if several).

    Parameters
    ----------
    thing : App.DocumentObject or Part.Shape
        A Part feature (its ``Shape``, placement included) or a shape.

    Raises
    ------
    InputError
        When it has no shape, a null shape, or no solid (a sketch, a face, an open shell).
    """
    shape = thing if isinstance(thing, Part.Shape) else getattr(thing, "Shape", None)
    if not isinstance(shape, Part.Shape):
        raise InputError(f"{describe(thing)}: has no Part shape")
    if shape.isNull():
        raise InputError(f"{describe(thing)}: its shape is empty (null)")
    solids = shape.Solids
    if not solids:
        what = shape.ShapeType.lower()
        raise InputError(
            f"{describe(thing)}: its shape is a {what} with no solid; facetize needs a closed "
            "solid (make one with Part > Convert to solid, or select a Mesh or Points object)"
        )
    return solids[0] if len(solids) == 1 else Part.makeCompound(solids)


def _vectors_to_array(vectors: list[Any]) -> np.ndarray:
    """Return (n, 3) float64 coordinates from a list of ``FreeCAD.Vector``."""
    flat = np.fromiter(itertools.chain.from_iterable(vectors), dtype=np.float64)
    return flat.reshape(-1, 3)


def _bounding_box(shape: Part.Shape) -> np.ndarray:
    box = shape.BoundBox
    return np.array(
        [[box.XMin, box.YMin, box.ZMin], [box.XMax, box.YMax, box.ZMax]], dtype=np.float64
    )


def _outward(mesh: Mesh, what: str) -> Mesh:
    """Return `mesh` with its triangles flipped if it encloses a negative volume."""
    if mesh.volume() < 0:
        log.info("%s: the mesh is inside out; flipping its triangles", what)
        return Mesh(mesh.vertices, mesh.triangles[:, ::-1])
    return mesh


def mesh_of(thing: object, deflection: float | None = None) -> Mesh:
    """Return a closed, outward `Mesh` of a Part solid or of a FreeCAD mesh.

    Parameters
    ----------
    thing : App.DocumentObject or Part.Shape or Mesh.Mesh
        A Part feature or shape (its solids are tessellated, on a copy, so the source's
        own display triangulation is left alone) or a Mesh feature or mesh (its
        triangles are taken as they are).
    deflection : float, optional
        Shapes only: largest distance between the surface and its triangles, in model
        units (default: the bounding-box diagonal / 1280, a tenth of a voxel at
        resolution 128).

    Returns
    -------
    Mesh
        Exactly coincident vertices merged; flipped if it was inside out.

    Raises
    ------
    InputError
        For a non-solid shape, an empty mesh, or a bad deflection, naming the input.
    """
    what = describe(thing)
    if source_kind(thing) == "mesh":
        mesh = thing if isinstance(thing, FreeCADMesh.Mesh) else thing.Mesh
        points, facets = mesh.Topology
        if not facets:
            raise InputError(f"{what}: the mesh has no triangles")
        vertices = _vectors_to_array(points)
        triangles = np.array(facets, dtype=np.int64).reshape(-1, 3)
        return _outward(merge_coincident(vertices, triangles), what)
    solids = solids_of(thing)
    if deflection is None:
        bounds = _bounding_box(solids)
        deflection = float(np.linalg.norm(bounds[1] - bounds[0])) * DEFLECTION_FRACTION
    if not np.isfinite(deflection) or deflection <= 0:
        raise InputError(f"{what}: deflection must be a positive number, got {deflection}")
    points, facets = solids.copy().tessellate(float(deflection))
    if not facets:
        raise InputError(f"{what}: the shape did not tessellate into any triangle")
    vertices = _vectors_to_array(points)
    triangles = np.array(facets, dtype=np.int64).reshape(-1, 3)
    return _outward(merge_coincident(vertices, triangles), what)


def points_of(thing: object) -> np.ndarray:
    """Return the (n, 3) float64 coordinates of a Points object or ``Points.Points``.

    Raises
    ------
    InputError
        When it is not a point cloud, or holds no points or non-finite ones.
    """
    cloud = _points_object(thing)
    if cloud is None:
        raise InputError(f"{describe(thing)}: not a Points object")
    points = _vectors_to_array(cloud.Points)
    if len(points) == 0:
        raise InputError(f"{describe(thing)}: the point cloud is empty")
    if not np.isfinite(points).all():
        raise InputError(f"{describe(thing)}: a point has a NaN or infinite coordinate")
    return points


def to_freecad_mesh(mesh: Mesh) -> FreeCADMesh.Mesh:
    """Return a ``Mesh.Mesh`` with the vertices and triangles of a `Mesh`."""
    vectors = [App.Vector(*point) for point in mesh.vertices.tolist()]
    result = FreeCADMesh.Mesh()
    result.addFacets((vectors, [tuple(t) for t in mesh.triangles.tolist()]))
    return result


# --------------------------------------------------------------------------- facets to B-rep


def _tolerance(facets: FacetModel) -> float:
    """Tolerance for vertices and edges: covers the vertices' distance from their planes."""
    return max(CONFUSION, 1.5 * facets.max_plane_distance())


class _Topology:
    """Shared vertices and edges of a facet model, created once on first use."""

    def __init__(self, facets: FacetModel, tolerance: float) -> None:
        self.facets = facets
        self.tolerance = tolerance
        self.vertices: dict[int, Part.Vertex] = {}
        self.edges: dict[tuple[int, int], Part.Edge] = {}

    def vertex(self, index: int) -> Part.Vertex:
        if index not in self.vertices:
            vertex = Part.Vertex(App.Vector(*self.facets.vertices[index].tolist()))
            if self.tolerance > CONFUSION:
                vertex.Tolerance = self.tolerance
            self.vertices[index] = vertex
        return self.vertices[index]

    def edge(self, a: int, b: int) -> Part.Edge:
        """Return the edge from vertex `a` to vertex `b`, oriented along the loop."""
        key = (min(a, b), max(a, b))
        if key not in self.edges:
            try:
                self.edges[key] = Part.Edge(self.vertex(key[0]), self.vertex(key[1]))
            except Part.OCCError as error:
                raise InputError(
                    f"the facet model's edge {key} joins coincident vertices ({error})"
                ) from error
        edge = self.edges[key]
        return edge if a < b else edge.reversed()

    def wire(self, loop: np.ndarray) -> Part.Wire:
        """Return the closed wire through the loop's vertices, built from shared edges."""
        indices = loop.tolist()
        return Part.Wire([self.edge(a, b) for a, b in zip(indices, indices[1:] + indices[:1])])


def _plane(facets: FacetModel, index: int) -> Part.Plane:
    """Return the face's plane, through the projected outer-loop centroid, normal outward."""
    length = np.linalg.norm(facets.planes[index, :3])
    normal, offset = facets.planes[index, :3] / length, facets.planes[index, 3] / length
    outer = facets.vertices[facets.faces[index][0]]
    if area_vector(outer) @ normal < 0:
        log.warning("face %d: plane normal opposes its outer loop; following the loop", index)
        normal, offset = -normal, -offset
    centre = outer.mean(axis=0)
    origin = centre - (normal @ centre + offset) * normal
    return Part.Plane(App.Vector(*origin.tolist()), App.Vector(*normal.tolist()))


def _face(facets: FacetModel, index: int, topology: _Topology) -> Part.Face:
    """Build face `index` on its plane from its outer wire and hole wires."""
    for loop in facets.faces[index]:
        if len(loop) < 3:
            raise InputError(f"face {index} has a loop of {len(loop)} vertices")
    wires = [topology.wire(loop) for loop in facets.faces[index]]
    try:
        return Part.Face(_plane(facets, index), wires)
    except Part.OCCError as error:
        raise InternalError(f"face {index} could not be built on its plane ({error})") from error


def to_shape(facets: FacetModel) -> Part.Shape:
    """Rebuild a facet model as planar ``Part`` solids with shared topology.

    Parameters
    ----------
    facets : FacetModel
        A watertight model; each face becomes exactly one planar ``Part.Face``.

    Returns
    -------
    Part.Solid or Part.Compound
        One vertex per used model vertex, one edge per undirected model edge (used by
        both its faces), one face per model face; one closed shell per connected part of
        the surface, one solid per outer shell with its cavities (a compound of solids
        for several bodies).

    Raises
    ------
    InputError
        When the model is empty or not watertight.
    InternalError
        When the result fails ``isValid()`` (a bug upstream).
    """
    if len(facets) == 0:
        raise InputError("the facet model has no faces")
    if not facets.is_watertight():
        raise InputError("the facet model is not watertight")
    topology = _Topology(facets, _tolerance(facets))
    faces = [_face(facets, index, topology) for index in range(len(facets))]
    groups = facets.solids()
    if not groups:
        log.warning("the facet model is inside out; reversing its shell")
        solid = Part.Solid(Part.Shell(faces).reversed())
    else:
        # One solid per outer shell, its cavities as inner shells (as the OCP backend).
        solids = [
            Part.makeSolid(
                Part.Compound([Part.Shell([faces[f] for f in shell]) for shell in [outer, *holes]])
            )
            for outer, holes in groups
        ]
        solid = solids[0] if len(solids) == 1 else Part.Compound(solids)
    if topology.tolerance > CONFUSION:
        solid.fixTolerance(topology.tolerance)
    if not solid.isValid():
        raise InternalError(
            f"the B-rep solid built from the facet model is not valid ({check_message(solid)})"
        )
    return solid


def face_order(solid: Part.Shape, facets: FacetModel) -> list[int]:
    """Return, per face of `solid`, the index of the facet it was built from.

    The faces of a `to_shape` result follow the model's order; this checks it by
    matching each face's centre of mass and normal, so colours per segment stay right.
    """
    if len(solid.Faces) != len(facets):
        raise InternalError(
            f"the solid has {len(solid.Faces)} faces, the facet model {len(facets)}"
        )
    order = list(range(len(facets)))
    for index, face in enumerate(solid.Faces):
        centre = np.array(tuple(face.CenterOfMass))
        plane = facets.planes[index]
        if abs(centre @ plane[:3] + plane[3]) > 1e-6 * max(1.0, float(np.abs(centre).max())):
            return _match_faces(solid, facets)
    return order


def _match_faces(solid: Part.Shape, facets: FacetModel) -> list[int]:
    """Match faces to facets by plane distance of the face's centre (slow path)."""
    order = []
    for face in solid.Faces:
        centre = np.array(tuple(face.CenterOfMass))
        gaps = np.abs(facets.planes[:, :3] @ centre + facets.planes[:, 3])
        order.append(int(np.argmin(gaps)))
    return order


# --------------------------------------------------------------------------- reports


def check_message(shape: Part.Shape) -> str:
    """Return OpenCascade's check of `shape` as text: ``'valid'`` or the problems found."""
    try:
        shape.check(True)
    except (ValueError, Part.OCCError) as error:
        return " ".join(str(error).split()) or "invalid"
    return "valid"


def shape_report(shape: object) -> dict[str, Any]:
    """Summarise a Part shape's validity and size, like the OCP backend's report.

    Parameters
    ----------
    shape : Part.Shape or App.DocumentObject
        The shape, or an object with a ``Shape``.

    Returns
    -------
    dict
        ``valid`` (bool, ``isValid()``: ``BRepCheck_Analyzer``), ``closed`` (bool, every
        shell closed), ``planar`` (bool, every face on a plane), ``solids``, ``shells``,
        ``faces`` (int), ``volume``, ``area`` (float) and ``bbox`` ((2, 3) nested list of
        float).

    Raises
    ------
    InputError
        When it has no shape or a null one.
    """
    if not isinstance(shape, Part.Shape):
        shape = getattr(shape, "Shape", None)
        if not isinstance(shape, Part.Shape):
            raise InputError(f"{describe(shape)}: has no Part shape")
    if shape.isNull():
        raise InputError("the shape is empty (null)")
    shells = shape.Shells
    return {
        "valid": bool(shape.isValid()),
        "closed": bool(shells) and all(shell.isClosed() for shell in shells),
        "planar": all(isinstance(face.Surface, Part.Plane) for face in shape.Faces),
        "solids": len(shape.Solids),
        "shells": len(shells),
        "faces": len(shape.Faces),
        "volume": float(shape.Volume),
        "area": float(shape.Area),
        "bbox": _bounding_box(shape).tolist(),
    }


# --------------------------------------------------------------------------- writing


def _write_step(shape: Part.Shape, path: Path) -> None:
    shape.exportStep(str(path))


def _write_iges(shape: Part.Shape, path: Path) -> None:
    shape.exportIges(str(path))


def _write_brep(shape: Part.Shape, path: Path) -> None:
    shape.exportBrep(str(path))


def _write_stl(shape: Part.Shape, path: Path) -> None:
    shape.exportStl(str(path))


_WRITERS: dict[str, Callable[[Part.Shape, Path], None]] = {
    ".step": _write_step,
    ".stp": _write_step,
    ".iges": _write_iges,
    ".igs": _write_iges,
    ".brep": _write_brep,
    ".stl": _write_stl,
}


def write_shape(shape: object, path: str | Path) -> None:
    """Write a Part shape to exactly `path`, in the format its extension names.

    Parameters
    ----------
    shape : Part.Shape or App.DocumentObject
        The shape, or an object with a ``Shape``.
    path : str or Path
        ``.step``/``.stp``, ``.iges``/``.igs``, ``.brep`` or ``.stl``.

    Raises
    ------
    InputError
        For an unknown extension or something without a shape.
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
    if not isinstance(shape, Part.Shape):
        shape = getattr(shape, "Shape", None)
        if not isinstance(shape, Part.Shape):
            raise InputError(f"{path}: {describe(shape)} has no Part shape to write")
    try:
        writer(shape, path)
    except (OSError, Part.OCCError) as error:
        raise OutputError(f"{path}: could not write the file ({error})") from error
    if not path.exists() or path.stat().st_size == 0:
        raise OutputError(f"{path}: nothing was written")
