"""`simplify` from Python: every bad input of the CLI raises a FacetizeError subclass."""

from __future__ import annotations

from pathlib import Path

import cadquery as cq
import numpy as np
import pytest
from parts import box
from test_cli import BAD_FILE_CASES, bad_inputs

import facetize
from facetize import FacetizeError, InputError, Mesh, OutputError, ResourceError, VoxelGrid


@pytest.mark.parametrize("case", BAD_FILE_CASES)
def test_bad_files_raise_input_errors_naming_the_file(case: str, tmp_path: Path) -> None:
    path, fragment = bad_inputs(tmp_path)[case]
    with pytest.raises(InputError) as caught:
        facetize.simplify(path, progress=False)
    assert isinstance(caught.value, FacetizeError) and isinstance(caught.value, ValueError)
    message = str(caught.value)
    assert path.name in message and fragment in message
    assert message.count(path.name) == 1, "the input is named once"


@pytest.mark.parametrize(
    ("options", "error", "fragment"),
    [
        ({"pitch": 0}, InputError, "pitch"),
        ({"pitch": float("nan")}, InputError, "pitch"),
        ({"resolution": 3}, InputError, "resolution"),
        ({"resolution": 7.5}, InputError, "resolution"),
        ({"pitch": 1.0, "resolution": 16}, InputError, "not both"),
        ({"thickness": "1/3"}, InputError, "thickness"),
        ({"max_memory": 2**16}, ResourceError, "use a pitch of at least"),
    ],
)
def test_bad_options(options: dict, error: type, fragment: str) -> None:
    with pytest.raises(error, match=fragment) as caught:
        facetize.simplify(box(), progress=False, **options)
    assert str(caught.value).startswith("Workplane: ")


def test_curved_part_gives_a_valid_solid_and_the_full_arrangement_refuses_it() -> None:
    result = facetize.simplify(cq.Workplane().sphere(10), resolution=48, progress=False)
    report = result.report
    assert report["valid"] and report["closed"]
    assert report["segments"] > 64  # beyond what the full arrangement takes
    assert report["faces"] < 0.1 * report["surfels"]
    assert abs(report["volume_error"]) < 0.02
    with pytest.raises(ResourceError, match="planes"):
        facetize.build_facets(result.segmentation, margin=None)


def test_mesh_and_grid_sources() -> None:
    mesh = facetize.mesh_of(box())
    from_mesh = facetize.simplify(mesh, resolution=32, progress=False)
    assert from_mesh.report["faces"] == 6 and from_mesh.report["faces_in"] is None
    grid = from_mesh.segmentation.surfels.grid
    from_grid = facetize.simplify(grid, progress=False)
    assert from_grid.report["faces"] == 6
    assert from_grid.report["volume_in"] == pytest.approx(grid.volume())
    with pytest.raises(InputError, match="resolution does not apply"):
        facetize.simplify(grid, resolution=32, progress=False)


def test_empty_grid_is_refused() -> None:
    grid = VoxelGrid(np.zeros(3), 1.0, np.zeros((4, 4, 4), dtype=bool))
    with pytest.raises(InputError, match="no voxel is set"):
        facetize.simplify(grid, progress=False)


def test_export_refuses_a_missing_directory(tmp_path: Path) -> None:
    result = facetize.simplify(Mesh(*_tetra()), resolution=8, progress=False)
    with pytest.raises(OutputError, match="does not exist"):
        result.export(tmp_path / "no" / "t.step")
    with pytest.raises(InputError, match="unknown output extension"):
        result.export(tmp_path / "t.dxf")
    assert list(tmp_path.iterdir()) == []


def _tetra() -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[0, 0, 0], [4, 0, 0], [0, 4, 0], [0, 0, 4]], dtype=float)
    return v, np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def test_report_says_how_the_voxels_were_made(tmp_path: Path) -> None:
    mask = np.zeros((12, 10, 8), dtype=bool)
    mask[2:10, 2:8, 2:6] = True
    np.save(tmp_path / "grey.npy", np.where(mask, 180.0, 20.0))
    report = facetize.simplify(tmp_path / "grey.npy", pitch=0.5, progress=False).report
    assert report["threshold"] == 180.0 and report["threshold_method"] == "otsu"
    assert report["pitch"] == 0.5 and report["pitch_source"] == "option"
    assert report["voxels"] == mask.sum() and report["faces"] == 6
    given = facetize.simplify(tmp_path / "grey.npy", threshold=20, progress=False).report
    assert given["threshold_method"] == "given" and given["voxels"] == mask.size
    assert given["pitch_source"] == "default"
    grid = VoxelGrid(np.zeros(3), 1.0, mask)
    from_grid = facetize.simplify(grid, progress=False).report
    assert from_grid["threshold"] is None and from_grid["threshold_method"] is None
    assert from_grid["pitch_source"] == "grid"
    from_mesh = facetize.simplify(box(), resolution=16, progress=False).report
    assert from_mesh["threshold_method"] is None and from_mesh["pitch_source"] == "resolution"


def test_volume_options_are_refused_for_other_sources() -> None:
    with pytest.raises(InputError, match="^Workplane: threshold applies to volume files only"):
        facetize.simplify(box(), threshold=3, progress=False)
    with pytest.raises(InputError, match="^Mesh: shape and dtype apply to volume files only"):
        facetize.simplify(Mesh(*_tetra()), raw_shape=(2, 2, 2), raw_dtype="u1", progress=False)
