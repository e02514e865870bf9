"""End to end: cadquery parts and their STL exports through `simplify` at resolution 128."""

from __future__ import annotations

import cadquery as cq
import numpy as np
import pytest
from OCP.TopAbs import TopAbs_SHELL
from OCP.TopExp import TopExp_Explorer
from parts import PARTS, Part

import facetize
from facetize.backends import ocp


def shells(shape) -> int:
    explorer = TopExp_Explorer(shape, TopAbs_SHELL)
    count = 0
    while explorer.More():
        count += 1
        explorer.Next()
    return count


def run(part: Part, source_kind: str, tmp_path) -> tuple[facetize.Result, cq.Workplane]:
    workplane = part.build()
    if source_kind == "cadquery":
        source = workplane
    else:
        source = tmp_path / f"{part.name}.stl"
        cq.exporters.export(workplane, str(source), tolerance=1e-3, angularTolerance=0.05)
    return facetize.simplify(source, resolution=128, progress=False), workplane


@pytest.mark.parametrize("source_kind", ["cadquery", "stl"])
@pytest.mark.parametrize("part", PARTS, ids=[p.name for p in PARTS])
def test_round_trip(part: Part, source_kind: str, tmp_path) -> None:
    result, workplane = run(part, source_kind, tmp_path)
    report = result.report
    original = workplane.val()

    assert len(result.facets) == part.faces
    assert report["faces"] == part.faces
    assert result.facets.is_watertight()
    # OpenCascade's own checks, not ours.
    checked = ocp.shape_report(result.shape)
    assert checked["valid"] and checked["closed"]
    assert checked["faces"] == part.faces
    assert shells(result.shape) == 1
    assert report["valid"] and report["closed"]

    assert abs(checked["volume"] - original.Volume()) <= 0.015 * original.Volume()
    assert report["volume_in"] == pytest.approx(original.Volume(), rel=1e-6)

    gaps = ocp.distances_to_shape(result.facets.vertices, original.wrapped)
    assert gaps.max() <= report["distance_bound"]
    # No vertex strays beyond the a-priori bound of a naive plane: (1 + 1) voxels.
    assert report["distance_checked"] <= 2 * report["pitch"]
    assert report["distance_bound"] == pytest.approx(2 * report["pitch"])
    # Each face lies on its plane.
    assert result.facets.max_plane_distance() < 1e-6 * report["pitch"]


def test_axis_aligned_box_is_exact(tmp_path) -> None:
    # The box's faces fall on voxel boundaries at resolution 128: the proxy is the box.
    result, workplane = run(PARTS[0], "cadquery", tmp_path)
    assert result.report["volume_out"] == pytest.approx(workplane.val().Volume(), rel=1e-9)
    lo, hi = result.facets.vertices.min(axis=0), result.facets.vertices.max(axis=0)
    np.testing.assert_allclose(hi - lo, [40, 30, 20], atol=1e-9)
    normals = np.abs(result.facets.planes[:, :3])
    assert np.all(np.isclose(normals, 0) | np.isclose(normals, 1))


def test_report_has_documented_keys(tmp_path) -> None:
    result, _ = run(PARTS[1], "cadquery", tmp_path)
    for key in (
        "input",
        "pitch",
        "grid_shape",
        "voxels",
        "surfels",
        "segments",
        "faces",
        "volume_in",
        "volume_out",
        "volume_error",
        "distance_bound",
        "valid",
        "closed",
        "timings",
        "version",
    ):
        assert key in result.report
    assert result.report["version"] == facetize.__version__
    assert set(result.report["timings"]) >= {"voxelise", "surfels", "segment", "facets"}
    assert result.report["voxels"] == result.segmentation.surfels.grid.count()


def test_export_round_trip(tmp_path) -> None:
    result, _ = run(PARTS[1], "cadquery", tmp_path)
    path = result.export(tmp_path / "l.step")
    back = ocp.shape_report(ocp.read_shape(path))
    assert back["faces"] == 8 and back["valid"]
    assert back["volume"] == pytest.approx(result.report["volume_out"], rel=1e-6)


def test_stage_functions_chain_like_simplify() -> None:
    mesh = facetize.mesh_of(PARTS[0].build())
    grid = facetize.voxelise(mesh, resolution=64)
    surface = facetize.surfels(grid)
    segmentation = facetize.segment_planes(surface)
    facets = facetize.build_facets(segmentation)
    shape = facetize.to_shape(facets)
    assert len(segmentation) == 6 and len(facets) == 6
    assert ocp.shape_report(shape)["valid"]
    assert facets.volume() == pytest.approx(40 * 30 * 20, rel=1e-9)
