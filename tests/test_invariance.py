"""The result does not depend on the order of the input triangles or on the file format."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from facetize import Mesh, mesh_of, simplify
from facetize.demo import demo_part
from facetize.io import read_mesh


def test_triangle_order_and_vertex_rotation_change_nothing() -> None:
    mesh = mesh_of(demo_part())
    rng = np.random.default_rng(8)
    order = rng.permutation(len(mesh.triangles))
    shift = rng.integers(0, 3, size=len(order))
    rows = np.arange(len(order))[:, None]
    rotated = mesh.triangles[order][rows, (np.arange(3)[None, :] + shift[:, None]) % 3]
    relabel = rng.permutation(len(mesh.vertices))  # vertex indices renamed too
    vertices = np.empty_like(mesh.vertices)
    vertices[relabel] = mesh.vertices
    shuffled = Mesh(vertices, relabel[rotated])
    a = simplify(mesh, resolution=96, progress=False)
    b = simplify(shuffled, resolution=96, progress=False)
    assert a.report["faces"] == b.report["faces"] == 14
    assert np.array_equal(a.facets.vertices, b.facets.vertices)
    assert np.array_equal(a.facets.planes, b.facets.planes)
    assert a.report["volume_out"] == b.report["volume_out"]


def test_an_stl_export_gives_the_figures_of_the_brep(tmp_path: Path) -> None:
    import cadquery as cq

    part = demo_part()
    path = tmp_path / "bracket.stl"
    cq.exporters.export(part, str(path), tolerance=0.01, angularTolerance=0.1)
    from_brep = simplify(part, resolution=128, progress=False).report
    from_stl = simplify(read_mesh(path), resolution=128, progress=False).report
    assert from_stl["faces"] == from_brep["faces"] == 14
    assert from_stl["valid"] and from_stl["closed"]
    assert abs(from_stl["volume_out"] - from_brep["volume_out"]) < 1e-3 * from_brep["volume_out"]
