"""What the cadquery and build123d plugins share: every solid simplified on its own.

It works on OCP shapes only; each plugin wraps the results in its host's classes and
carries the host's names and colours over. A solid is simplified in its own frame (its
location taken off, then put back on the proxy), so a placed copy of a part gets the
same proxy, placed the same way, and a compound keeps its structure and locations.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from itertools import count

from OCP.BRep import BRep_Builder
from OCP.TopAbs import (
    TopAbs_COMPOUND,
    TopAbs_COMPSOLID,
    TopAbs_EDGE,
    TopAbs_FACE,
    TopAbs_ShapeEnum,
    TopAbs_SOLID,
    TopAbs_VERTEX,
)
from OCP.TopExp import TopExp_Explorer
from OCP.TopLoc import TopLoc_Location
from OCP.TopoDS import TopoDS_Compound, TopoDS_Iterator, TopoDS_Shape

from .errors import FacetizeError, InputError, named
from .segment import ThicknessLike, parse_thickness
from .simplify import simplify
from .types import Thickness
from .voxel import check_pitch, check_resolution


@dataclass(frozen=True)
class Options:
    """The simplification options, checked once for all the solids of an input."""

    resolution: int | None = None
    pitch: float | None = None
    thickness: Thickness = (1, 1)


def kind(obj: object) -> str:
    """Name what the user handed in, for messages: ``'cadquery Workplane'``."""
    return f"{type(obj).__module__.split('.')[0]} {type(obj).__name__}"


def check_options(
    label: str, resolution: object, pitch: object, thickness: ThicknessLike
) -> Options:
    """Return the checked options, raising what `simplify` (and so the CLI) would.

    Parameters
    ----------
    label : str
        Names the input in messages (``'<label>: <what is wrong>'``).
    resolution, pitch, thickness
        As for `facetize.simplify`.

    Raises
    ------
    InputError
        For a bad or contradictory option, with the CLI's message.
    """
    try:
        parsed = parse_thickness(thickness)
        if pitch is not None and resolution is not None:
            raise InputError("give either pitch or resolution, not both")
        return Options(
            None if resolution is None else check_resolution(resolution),
            None if pitch is None else check_pitch(pitch),
            parsed,
        )
    except FacetizeError as err:
        raise named(label, err) from None


def _explore(shape: TopoDS_Shape, shape_type: TopAbs_ShapeEnum) -> Iterator[TopoDS_Shape]:
    explorer = TopExp_Explorer(shape, shape_type)
    while explorer.More():
        yield explorer.Current()
        explorer.Next()


def solids_of(shape: TopoDS_Shape) -> list[TopoDS_Shape]:
    """Return the solids of `shape`, each with its location composed from the root."""
    return list(_explore(shape, TopAbs_SOLID))


#: What a shape without solids may hold, named in messages, highest dimension first.
_LOWER = (("face", TopAbs_FACE), ("edge", TopAbs_EDGE), ("vertex", TopAbs_VERTEX))


def no_solid(label: str, shapes: Sequence[TopoDS_Shape]) -> InputError:
    """Return the error for an input without any solid, saying what it holds instead."""
    for what, shape_type in _LOWER:
        found = sum(len(list(_explore(shape, shape_type))) for shape in shapes)
        if found:
            noun = what if found == 1 else ("vertices" if what == "vertex" else what + "s")
            return InputError(f"{label}: holds no solid to facetize, only {found} {noun}")
    return InputError(f"{label}: holds no solid to facetize (it is empty)")


def _is_rigid(location: TopLoc_Location) -> bool:
    transform = location.Transformation()
    return abs(transform.ScaleFactor() - 1.0) < 1e-12 and not transform.IsNegative()


def _renamed(err: FacetizeError, source: object, label: str) -> FacetizeError:
    """Return `err` of the same class, its message naming `label` instead of `source`."""
    message = str(err)
    prefix = f"{type(source).__name__}: "
    if message.startswith(prefix):
        message = message[len(prefix) :]
    return type(err)(f"{label}: {message}")


def proxy_solid(solid: TopoDS_Shape, options: Options, label: str) -> TopoDS_Shape:
    """Return the planar proxy of one solid, simplified in its own frame, with its location.

    Raises
    ------
    FacetizeError
        As `facetize.simplify`, the message naming `label`.
    """
    location = solid.Location()
    rigid = _is_rigid(location)
    local = solid.Located(TopLoc_Location()) if rigid else solid
    try:
        result = simplify(
            local,
            resolution=options.resolution,
            pitch=options.pitch,
            thickness=options.thickness,
            progress=False,
        )
    except FacetizeError as err:
        raise _renamed(err, local, label) from None
    return result.shape.Located(location) if rigid else result.shape


def _compound(shapes: Sequence[TopoDS_Shape]) -> TopoDS_Compound:
    builder = BRep_Builder()
    compound = TopoDS_Compound()
    builder.MakeCompound(compound)
    for shape in shapes:
        builder.Add(compound, shape)
    return compound


def proxy_trees(
    shapes: Sequence[TopoDS_Shape], options: Options, label: str
) -> list[TopoDS_Shape | None]:
    """Return each shape with every solid replaced by its proxy, structure kept.

    A compound becomes a compound of its members' proxies, at the same location; what is
    not a solid (faces, shells, edges) is left out, and a shape left with nothing is None.

    Parameters
    ----------
    shapes : sequence of TopoDS_Shape
        The shapes; their solids are numbered together in messages.
    options : Options
        From `check_options`.
    label : str
        Names the input in messages; ``' (solid i of n)'`` is added when it has several.

    Raises
    ------
    InputError
        When no shape holds a solid.
    FacetizeError
        When a solid cannot be simplified (as `facetize.simplify`).
    """
    total = sum(len(solids_of(shape)) for shape in shapes)
    if total == 0:
        raise no_solid(label, shapes)
    numbers = count(1)

    def visit(node: TopoDS_Shape) -> TopoDS_Shape | None:
        shape_type = node.ShapeType()
        if shape_type == TopAbs_SOLID:
            number = next(numbers)
            name = label if total == 1 else f"{label} (solid {number} of {total})"
            return proxy_solid(node, options, name)
        if shape_type not in (TopAbs_COMPOUND, TopAbs_COMPSOLID):
            return None
        members = TopoDS_Iterator(node, True, False)  # own locations, below the node's
        proxies = []
        while members.More():
            proxy = visit(members.Value())
            if proxy is not None:
                proxies.append(proxy)
            members.Next()
        return _compound(proxies).Located(node.Location()) if proxies else None

    return [visit(shape) for shape in shapes]


def _unwrap(shape: TopoDS_Shape) -> TopoDS_Shape:
    """Return the only solid of `shape` (located from the root) if it has one, else `shape`."""
    solids = solids_of(shape)
    return solids[0] if len(solids) == 1 else shape


def proxy_of(shapes: Sequence[TopoDS_Shape], options: Options, label: str) -> TopoDS_Shape:
    """Return the proxy of `shapes` as one shape: a solid if they hold one, else a compound.

    The compound is the one shape's proxy tree (`proxy_trees`), or a compound of the
    shapes' trees.

    Raises
    ------
    InputError
        When no shape holds a solid.
    FacetizeError
        When a solid cannot be simplified (as `facetize.simplify`).
    """
    trees = [tree for tree in proxy_trees(shapes, options, label) if tree is not None]
    return _unwrap(trees[0] if len(trees) == 1 else _compound(trees))
