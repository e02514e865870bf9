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


def test_a_face_pinched_at_a_vertex_is_split_into_its_parts() -> None:
    import numpy as np

    from facetize.facet import split_pinched_faces

    # Two unit squares in z = 0 meeting at vertex 2 (a figure eight), both turning CCW.
    square_pair = np.array(
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 1, 0], [2, 2, 0], [1, 2, 0]], float
    )
    eight = np.array([0, 1, 2, 4, 5, 6, 2, 3])
    faces, planes = split_pinched_faces(square_pair, [[eight]], np.array([3]))
    assert sorted(sorted(f[0].tolist()) for f in faces) == [[0, 1, 2, 3], [2, 4, 5, 6]]
    assert planes.tolist() == [3, 3]
    # A lobe turning the other way outside the rest bounds no region: left alone.
    notch = np.array([0, 1, 2, 6, 5, 4, 2, 3])
    faces, _ = split_pinched_faces(square_pair, [[notch]], np.array([3]))
    assert len(faces) == 1 and faces[0][0].tolist() == notch.tolist()
    # A hole touching the outer boundary at vertex 0 becomes a hole loop of the face.
    square_with_hole = np.array(
        [[0, 0, 0], [3, 0, 0], [3, 3, 0], [0, 3, 0], [2, 1, 0], [1, 2, 0]], float
    )
    touching = np.array([0, 1, 2, 3, 0, 5, 4])
    faces, planes = split_pinched_faces(square_with_hole, [[touching]], np.array([7]))
    assert [[lp.tolist() for lp in f] for f in faces] == [[[0, 1, 2, 3], [0, 5, 4]]]
    assert planes.tolist() == [7]
