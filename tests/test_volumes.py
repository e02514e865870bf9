"""Real voxel data made elsewhere (DGtal's samples) and a curved part: the local facet
complex takes their thousands of planes and gives one valid, closed solid."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cadquery as cq
import numpy as np
import pytest

import facetize
from facetize.types import FacetModel

SAMPLES = Path(__file__).resolve().parents[2] / "shared" / "data" / "dgtal-samples"


def test_dgtal_bust_is_one_valid_closed_solid(tmp_path: Path) -> None:
    source = SAMPLES / "Al.100.vol"
    assert source.exists(), f"missing data set {source}"
    out, report_path = tmp_path / "al.step", tmp_path / "al.json"
    run = subprocess.run(
        [sys.executable, "-m", "facetize", "simplify", str(source), "-o", str(out)]
        + ["--report", str(report_path), "--quiet"],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    report = json.loads(report_path.read_text())
    assert report["valid"] and report["closed"]
    assert report["segments"] > 1000  # far beyond the full arrangement's 64 planes
    assert abs(report["volume_error"]) < 0.01
    # Plane sharing and leaving specks to the cell labels trade a little L1 (2.4 % with a
    # plane per segment) for far fewer faces (4 300 with a plane per segment).
    assert report["l1_fraction"] < 0.04
    assert report["faces"] < 1.5 * report["segments"]
    # Spikes where shared planes met (5 pitches from the surface) are repaired by giving
    # the segments around them their planes back.
    assert report["distance_checked"] <= 3.0 * report["pitch"]
    # The topology is reported against the voxels' and kept (the bust's voxels have genus
    # 0; the labels opened a tunnel by its ear before the facet stage's topology repair),
    # so stderr has no topology warning.
    assert (report["voxel_shells"], report["voxel_genus"]) == (1, 0)
    assert (report["shells"], report["genus"]) == (1, 0)
    assert report["topology_kept"] is True
    assert "shells of total genus" not in run.stderr, run.stderr
    # The STEP file read back by OpenCascade: one valid solid.
    solids = cq.importers.importStep(str(out)).solids().vals()
    assert len(solids) == 1 and solids[0].isValid()


def test_cylinder_with_a_dome_is_valid_within_the_bound() -> None:
    part = cq.Workplane().cylinder(40, 15).union(cq.Workplane().sphere(15).translate((0, 0, 20)))
    result = facetize.simplify(part, resolution=96, progress=False)
    report = result.report
    assert report["valid"] and report["closed"]
    assert len(result.facets.solids()) == 1
    # Far fewer faces than surfels (23 000) or a tessellation would give.
    assert report["faces"] < 0.02 * report["surfels"]
    assert abs(report["volume_error"]) < 0.01
    assert report["distance_checked"] <= report["distance_bound"] + 1e-9
    # The measured bound (nearest surfel centre plus half a voxel, at every vertex).
    assert report["distance_bound"] <= 2.5 * report["pitch"]


@pytest.mark.parametrize("margin", [1, 4])
def test_faces_lie_on_their_segments_planes_whatever_the_margin(margin: int) -> None:
    part = cq.Workplane().sphere(10)
    result = facetize.simplify(part, resolution=40, progress=False)
    model = facetize.build_facets(result.segmentation, margin=margin)
    assert model.is_watertight()
    assert model.max_plane_distance() < 1e-6 * result.report["pitch"] * 40


def _with_moved_copy(
    model: FacetModel, faces: list[int], scale: float, shift: np.ndarray
) -> FacetModel:
    """`model`'s faces `faces` with a copy of them scaled about the origin and shifted."""
    count = len(model.vertices)
    planes = model.planes[faces].copy()
    planes[:, 3] = scale * planes[:, 3] - planes[:, :3] @ shift
    return type(model)(
        np.vstack([model.vertices, model.vertices * scale + shift]),
        [model.faces[f] for f in faces]
        + [[loop + count for loop in model.faces[f]] for f in faces],
        np.vstack([model.planes[faces], planes]),
        np.concatenate([model.segments[faces], model.segments[faces]]),
    )


def test_a_sphere_is_one_solid_without_stray_pieces() -> None:
    # At 48 the planes around the sphere once left a 30-voxel piece as a second body:
    # shells the voxel surface does not have, under 1 % of the volume, are dropped.
    from facetize.facet import drop_strays
    from facetize.surface import surface_components

    result = facetize.simplify(cq.Workplane().sphere(10), resolution=48, progress=False)
    assert result.report["valid"] and result.report["closed"]
    _, components = surface_components(result.segmentation.surfels)
    assert len(result.facets.shells()) == len(components) == 1
    assert abs(result.report["volume_error"]) < 0.01
    # A copy moved aside is a shell the surface does not have: dropped when small (scaled
    # to a tenth, a thousandth of the volume), kept when as large as the first.
    model = result.facets
    every = list(range(len(model.faces)))
    for scale, shells in ((0.1, 1), (1.0, 2)):
        both = _with_moved_copy(model, every, scale, np.array([50.0, 0.0, 0.0]))
        assert len(both.shells()) == 2
        assert len(drop_strays(both, result.segmentation.surfels).shells()) == shells


def test_two_shells_along_one_body_do_not_keep_the_topology_of_two_bodies() -> None:
    # Two spheres' voxels, and a model with the first sphere's shell and a half-size copy
    # of it beside the first (its vertices nearest the first sphere's surfels): as many
    # shells as bodies and the same genus, but the second body has none. The report's
    # topology counts that component as lost.
    from facetize.shells import topology

    part = cq.Workplane().sphere(10).union(cq.Workplane().sphere(10).translate((40, 0, 0)))
    result = facetize.simplify(part, resolution=48, progress=False)
    assert result.report["topology_kept"] and result.report["components_lost"] == 0
    model = result.facets
    first = next(
        s for s in model.shells() if model.vertices[model.face_vertices(s)][:, 0].max() < 20
    )
    moved = _with_moved_copy(model, first, 0.5, np.array([16.0, 0.0, 0.0]))
    found = topology(result.segmentation, moved)
    assert (found["shells"], found["voxel_shells"], found["genus"]) == (2, 2, 0)
    assert found["components_lost"] == 1
    assert found["topology_kept"] is False


def test_a_small_fragment_beside_a_body_is_dropped_even_when_the_count_matches() -> None:
    # Two spheres' voxels: the result's shell of the first, and a copy of it scaled by
    # 0.05 (1/8000 of its volume) just outside it. Two outer shells for two bodies, so
    # counting keeps both; but the copy lies along the first sphere, which has a larger
    # shell: a fragment, dropped. Next to the second sphere, which has no other shell,
    # it stays.
    from facetize.facet import drop_strays

    part = cq.Workplane().sphere(10).union(cq.Workplane().sphere(10).translate((40, 0, 0)))
    result = facetize.simplify(part, resolution=48, progress=False)
    surfels = result.segmentation.surfels
    model = result.facets
    first = next(
        s for s in model.shells() if model.vertices[model.face_vertices(s)][:, 0].max() < 20
    )
    for centre, shells in ((11.5, 1), (28.5, 2)):
        moved = _with_moved_copy(model, first, 0.05, np.array([centre, 0.0, 0.0]))
        assert len(moved.shells()) == 2
        assert len(drop_strays(moved, surfels).shells()) == shells
