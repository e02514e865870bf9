"""build123d integration: ``facetize.build123d.facetize``, an operation like ``offset``.

Nothing of build123d is patched::

    from build123d import Box, BuildPart, Cylinder, Mode
    from facetize.build123d import facetize

    proxy = facetize(Box(10, 8, 6), resolution=64)  # a Solid

    with BuildPart() as part:
        Box(40, 30, 20)
        Cylinder(8, 20, mode=Mode.SUBTRACT)
        facetize(resolution=96)  # the part so far is replaced by its proxy

Every solid is simplified on its own, in its own frame; labels, colours, materials and
locations are kept, and an assembly (a Compound with children) keeps its tree.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Union

from build123d import BuildPart, Compound, Mode, Shape, Solid
from build123d.build_common import Builder, flatten_sequence
from OCP.TopAbs import TopAbs_SOLID
from OCP.TopoDS import TopoDS

from facetize._solids import Options, check_options, kind, no_solid, proxy_of, solids_of
from facetize.errors import InputError
from facetize.segment import ThicknessLike

Proxy = Union[Solid, Compound]


def _name(shape: object) -> str:
    label = getattr(shape, "label", "")
    return f"{kind(shape)} {label!r}" if label else kind(shape)


def _attributes(shape: Shape) -> dict[str, object]:
    """Return what a proxy takes over from its source: label, colour, material."""
    return {
        "label": shape.label,
        "color": shape.color,
        "material": getattr(shape, "material", None),
    }


def _proxy(shape: Shape, options: Options, label: str) -> Proxy | None:
    """Return the proxy of one build123d shape, or None when it holds no solid."""
    if not isinstance(shape, Shape):
        raise InputError(
            f"{label}: unsupported type; expected a build123d Shape (Solid, Part, Compound)"
        )
    if isinstance(shape, Compound) and shape.children:
        children = [
            _proxy(child, options, f"{label}/{child.label or index}")
            for index, child in enumerate(shape.children)
        ]
        kept = [child for child in children if child is not None]
        if not kept:
            return None
        tree = Compound(children=kept, **_attributes(shape))
        tree.location = shape.location  # attaching the children reset it
        return tree
    if shape.wrapped is None or not solids_of(shape.wrapped):
        return None
    proxy = proxy_of([shape.wrapped], options, label)
    if proxy.ShapeType() == TopAbs_SOLID:
        return Solid(TopoDS.Solid_s(proxy), **_attributes(shape))
    return Compound(TopoDS.Compound_s(proxy), **_attributes(shape))


def _check_context(context: Builder | None) -> None:
    if context is not None and not isinstance(context, BuildPart):
        raise InputError(
            f"facetize works in a BuildPart or outside any builder, not in a "
            f"{type(context).__name__}"
        )


def facetize(
    objects: Shape | Iterable[Shape] | None = None,
    *,
    resolution: int | None = None,
    pitch: float | None = None,
    thickness: ThicknessLike = (1, 1),
    mode: Mode = Mode.REPLACE,
) -> Proxy:
    """Return the planar facetize proxy of build123d shapes, and add it to the builder.

    A build123d operation like ``offset``: inside a `BuildPart`, the proxy is combined
    with the builder's part by `mode` (the default ``Mode.REPLACE`` puts it in the part's
    place; ``ADD``, ``SUBTRACT``, ``INTERSECT`` fuse, cut, intersect; ``PRIVATE`` leaves
    the part alone), and without `objects` the builder's part itself is simplified.

    Parameters
    ----------
    objects : build123d.Shape or iterable of build123d.Shape, optional
        Solids, parts, compounds or assemblies (Compounds with children). Default: the
        active BuildPart's part.
    resolution : int, optional
        Voxels along each solid's largest extent (default 128). Exclusive with `pitch`.
    pitch : float, optional
        Voxel edge length, in model units, the same for every solid.
    thickness : (int, int) or int or str, default (1, 1)
        Plane thickness as a multiple of the naive one.
    mode : build123d.Mode, default Mode.REPLACE
        How the proxy joins the active BuildPart (ignored outside a builder).

    Returns
    -------
    build123d.Solid or build123d.Compound
        A Solid when the input holds one solid, with the input's label, colour, material
        and location. Otherwise a Compound: an assembly's tree (labels, colours,
        locations kept), the proxies of a compound's solids, or one child per object.

    Raises
    ------
    InputError
        For a bad option, an input without any solid, no input outside a BuildPart, or a
        BuildSketch/BuildLine context; the message reads ``<input>: <what is wrong>``.
    FacetizeError
        When a solid cannot be simplified (``ResourceError`` for too many planes...).
    """
    context: Builder | None = Builder._get_context("facetize")
    _check_context(context)
    if objects is None:
        if context is None or context._obj is None:
            raise InputError("facetize: no shape given, and no BuildPart with a part is active")
        items: list[object] = [context._obj]
    else:
        items = list(flatten_sequence(objects))
        if not items:
            raise InputError("facetize: no shape given (objects is empty)")
    label = _name(items[0]) if len(items) == 1 else f"{len(items)} build123d objects"
    options = check_options(label, resolution, pitch, thickness)
    if len(items) == 1:
        names = [label]
    else:
        names = [f"{_name(item)} ({n} of {len(items)})" for n, item in enumerate(items, 1)]
    proxies = [_proxy(item, options, name) for item, name in zip(items, names)]  # type: ignore[arg-type]
    kept = [proxy for proxy in proxies if proxy is not None]
    if not kept:
        shapes = [item.wrapped for item in items if isinstance(item, Shape)]
        raise no_solid(label, [shape for shape in shapes if shape is not None])
    result = kept[0] if len(kept) == 1 else Compound(children=kept)
    if context is not None:
        context._add_to_context(result, mode=mode)
    return result
