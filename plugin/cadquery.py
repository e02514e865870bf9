"""cadquery integration: ``import facetize.cadquery`` adds ``Workplane.facetize``.

Exactly one method is attached, and nothing else of cadquery is changed::

    import cadquery as cq
    import facetize.cadquery  # noqa: F401

    proxy = cq.Workplane().box(10, 8, 6).facetize(resolution=64).faces(">Z").workplane()

`facetize` does the same for a Workplane, a Shape or an Assembly, and returns the same
kind. Every solid is simplified on its own, in its own frame (``resolution`` counts the
voxels along each solid's own largest extent); assembly names, colours, materials,
metadata and locations are kept.
"""

from __future__ import annotations

from typing import Union, overload

import cadquery as cq
from OCP.TopoDS import TopoDS_Shape

from facetize._solids import Options, check_options, kind, no_solid, proxy_of, solids_of
from facetize.errors import InputError
from facetize.segment import ThicknessLike

Facetizable = Union[cq.Workplane, cq.Shape, cq.Assembly]


def _proxy_workplane(workplane: cq.Workplane, options: Options) -> cq.Workplane:
    """Return ``workplane.newObject([proxy])`` for the solid the chain works on."""
    label = kind(workplane)
    try:
        # What cadquery's own unary operations act on: the stack's solids, else a parent's.
        solid = workplane.findSolid()
    except ValueError:
        shapes = [value.wrapped for value in workplane.vals() if isinstance(value, cq.Shape)]
        raise no_solid(label, shapes) from None
    proxy = proxy_of([solid.wrapped], options, label)
    return workplane.newObject([cq.Shape.cast(proxy)])


def _shapes_of(obj: object) -> list[TopoDS_Shape]:
    """Return the OCP shapes an assembly node's object stands for."""
    if isinstance(obj, cq.Workplane):
        return [value.wrapped for value in obj.vals() if isinstance(value, cq.Shape)]
    if isinstance(obj, cq.Shape):
        return [obj.wrapped]
    return []


def _proxy_node(node: cq.Assembly, options: Options, path: str) -> cq.Assembly:
    """Return a copy of the assembly tree under `node` with every object replaced."""
    shapes = _shapes_of(node.obj)
    obj = None
    if any(solids_of(shape) for shape in shapes):
        obj = cq.Shape.cast(proxy_of(shapes, options, f"cadquery Assembly {path!r}"))
    attributes = {"loc": node.loc, "name": node.name, "color": node.color}
    attributes["metadata"] = dict(node.metadata)
    if hasattr(node, "material"):  # cadquery >= 2.5
        attributes["material"] = node.material
    copy = cq.Assembly(obj, **attributes)
    if isinstance(obj, cq.Compound) and node.color is not None and hasattr(copy, "addSubshape"):
        # STEP keeps no colour on a compound: give it to each solid as well.
        for solid in obj.Solids():
            copy.addSubshape(solid, color=node.color)
    for child in node.children:
        copy.add(_proxy_node(child, options, f"{path}/{child.name}"))
    return copy


def facetize_assembly(
    assembly: cq.Assembly,
    *,
    resolution: int | None = None,
    pitch: float | None = None,
    thickness: ThicknessLike = (1, 1),
) -> cq.Assembly:
    """Return a copy of `assembly` whose every solid is replaced by its planar proxy.

    Each node keeps its name, location, colour, material and metadata; its object
    becomes a `cadquery.Solid` (or a `cadquery.Compound` for several solids, whose
    solids also get the node's colour, as STEP keeps none on compounds), and a node
    whose object holds no solid (a face, a sketch) is kept without an object. Constraints
    and subshape names, colours and layers (which name faces that no longer exist) are
    not copied; the locations are the current ones, so solve first. The copy exports to
    one STEP file with the names and colours: ``proxy.export("proxy.step")``.

    Parameters
    ----------
    assembly : cadquery.Assembly
        The assembly; it is not changed.
    resolution : int, optional
        Voxels along each solid's largest extent (default 128). Exclusive with `pitch`.
    pitch : float, optional
        Voxel edge length, in model units, the same for every solid.
    thickness : (int, int) or int or str, default (1, 1)
        Plane thickness as a multiple of the naive one.

    Returns
    -------
    cadquery.Assembly
        The proxy assembly, with the same tree.

    Raises
    ------
    InputError
        For a bad option, or an assembly without any solid.
    FacetizeError
        When a solid cannot be simplified; the message names its node
        (``cadquery Assembly 'top/bracket': ...``).
    """
    label = f"cadquery Assembly {assembly.name!r}"
    options = check_options(label, resolution, pitch, thickness)
    shapes = [shape for node in assembly.traverse() for shape in _shapes_of(node[1].obj)]
    if not any(solids_of(shape) for shape in shapes):
        raise no_solid(label, shapes)
    return _proxy_node(assembly, options, assembly.name)


@overload
def facetize(
    obj: cq.Workplane,
    *,
    resolution: int | None = ...,
    pitch: float | None = ...,
    thickness: ThicknessLike = ...,
) -> cq.Workplane: ...
@overload
def facetize(
    obj: cq.Assembly,
    *,
    resolution: int | None = ...,
    pitch: float | None = ...,
    thickness: ThicknessLike = ...,
) -> cq.Assembly: ...
@overload
def facetize(
    obj: cq.Shape,
    *,
    resolution: int | None = ...,
    pitch: float | None = ...,
    thickness: ThicknessLike = ...,
) -> cq.Shape: ...
def facetize(
    obj: Facetizable,
    *,
    resolution: int | None = None,
    pitch: float | None = None,
    thickness: ThicknessLike = (1, 1),
) -> Facetizable:
    """Return the planar facetize proxy of a cadquery object, of the same kind.

    Parameters
    ----------
    obj : cadquery.Workplane or cadquery.Shape or cadquery.Assembly
        A Workplane gives ``obj.facetize(...)``: the solid the chain works on (the
        stack's solids, else the first parent's) replaced by its proxy, chained from
        `obj`. A Shape gives a `cadquery.Solid` when it holds one solid, else a
        `cadquery.Compound` of the proxies with the same structure and locations (what
        is not a solid is left out). An Assembly gives `facetize_assembly`.
    resolution : int, optional
        Voxels along each solid's largest extent (default 128). Exclusive with `pitch`.
    pitch : float, optional
        Voxel edge length, in model units, the same for every solid.
    thickness : (int, int) or int or str, default (1, 1)
        Plane thickness as a multiple of the naive one.

    Returns
    -------
    cadquery.Workplane or cadquery.Shape or cadquery.Assembly
        The proxy; `obj` is not changed.

    Raises
    ------
    InputError
        For a bad option, an unsupported type or an input without any solid; the
        message reads ``<input>: <what is wrong>`` as on the command line.
    FacetizeError
        When a solid cannot be simplified (``ResourceError`` for too many planes...).
    """
    if isinstance(obj, cq.Assembly):
        return facetize_assembly(obj, resolution=resolution, pitch=pitch, thickness=thickness)
    label = kind(obj)
    if not isinstance(obj, (cq.Workplane, cq.Shape)):
        raise InputError(
            f"{label}: unsupported type; expected a cadquery Workplane, Shape or Assembly"
        )
    options = check_options(label, resolution, pitch, thickness)
    if isinstance(obj, cq.Workplane):
        return _proxy_workplane(obj, options)
    return cq.Shape.cast(proxy_of([obj.wrapped], options, label))


def _workplane_facetize(
    self: cq.Workplane,
    *,
    resolution: int | None = None,
    pitch: float | None = None,
    thickness: ThicknessLike = (1, 1),
) -> cq.Workplane:
    """Replace the solid the chain works on by its planar facetize proxy.

    The solids on the stack (else the first solid up the parent chain, as for cadquery's
    own operations) are simplified, each on its own and in its own frame.

    Parameters
    ----------
    self : cadquery.Workplane
        The chain.
    resolution : int, optional
        Voxels along each solid's largest extent (default 128). Exclusive with `pitch`.
    pitch : float, optional
        Voxel edge length, in model units.
    thickness : (int, int) or int or str, default (1, 1)
        Plane thickness as a multiple of the naive one.

    Returns
    -------
    cadquery.Workplane
        A new workplane whose stack holds the proxy (a Solid, or a Compound for several
        solids), chained from `self`.

    Raises
    ------
    FacetizeError
        As `facetize.cadquery.facetize`.
    """
    return facetize(self, resolution=resolution, pitch=pitch, thickness=thickness)


cq.Workplane.facetize = _workplane_facetize  # type: ignore[attr-defined]
