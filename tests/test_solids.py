"""Several bodies and cavities: one B-rep solid per body, cavities as inner shells."""

from __future__ import annotations

import cadquery as cq
from OCP.BRepCheck import BRepCheck_Analyzer
from OCP.TopAbs import TopAbs_COMPOUND, TopAbs_SHELL, TopAbs_SOLID
from OCP.TopExp import TopExp_Explorer

from facetize import simplify


def count(shape, kind) -> int:
    explorer, n = TopExp_Explorer(shape, kind), 0
    while explorer.More():
        n += 1
        explorer.Next()
    return n


def test_two_bodies_give_a_compound_of_two_solids() -> None:
    bodies = (
        cq.Workplane().box(40, 30, 20).union(cq.Workplane().box(12, 12, 16).translate((60, 0, 0)))
    )
    result = simplify(bodies, resolution=48, progress=False)
    shape = result.shape
    assert shape.ShapeType() == TopAbs_COMPOUND and count(shape, TopAbs_SOLID) == 2
    assert BRepCheck_Analyzer(shape).IsValid() and result.report["closed"]
    assert result.report["faces"] == 12
    assert [
        sorted(len(s) for s in [outer, *holes]) for outer, holes in result.facets.solids()
    ] == [
        [6],
        [6],
    ]


def test_a_cavity_is_an_inner_shell_of_its_solid() -> None:
    hollow = cq.Workplane().box(30, 30, 30).cut(cq.Workplane().box(10, 10, 10))
    result = simplify(hollow, resolution=32, progress=False)
    shape = result.shape
    assert shape.ShapeType() == TopAbs_SOLID and count(shape, TopAbs_SHELL) == 2
    assert BRepCheck_Analyzer(shape).IsValid() and result.report["faces"] == 12
    assert abs(result.report["volume_error"]) < 0.02
    ((outer, cavities),) = result.facets.solids()
    assert len(outer) == 6 and [len(c) for c in cavities] == [6]
