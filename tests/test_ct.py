"""CT volumes: anisotropic resampling, --largest, --min-volume and the L1 voxel distance."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import nrrd
import numpy as np
import pytest
from conftest import DGTAL
from skimage.measure import label

import facetize
from facetize import cavity_walls, ct, facet, io
from facetize.backends import ocp
from facetize.errors import FacetizeWarning, InputError, ResourceError
from facetize.shells import match_shells, unmatched_components
from facetize.surface import SPECK_VOXELS
from facetize.types import VoxelGrid


def inside_l(points: np.ndarray) -> np.ndarray:
    """An L-shaped solid: [1, 9] x [1, 7] x [1.5, 6] minus [5, 9] x [4, 7] x [1.5, 6]."""
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    box = (x > 1) & (x < 9) & (y > 1) & (y < 7) & (z > 1.5) & (z < 6)
    notch = (x > 5) & (y > 4)
    return box & ~notch


def sampled(spacing: tuple[float, float, float], extent: float = 10.0) -> np.ndarray:
    """Sample the L at voxel centres of the given spacing, as a uint8 grey volume."""
    axes = [(np.arange(int(round(extent / s))) + 0.5) * s for s in spacing]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    return np.where(inside_l(points), 180, 20).astype(np.uint8)


def write_nrrd(path: Path, values: np.ndarray, spacing) -> Path:
    nrrd.write(str(path), values, {"spacings": list(spacing)})
    return path


def run_cli(*args: object) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "facetize.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=600,
    )


# --------------------------------------------------------------------------- resampling


def test_resample_isotropic_keeps_the_box_and_the_centres():
    values = np.arange(2 * 3 * 4, dtype=np.uint16).reshape(2, 3, 4)
    out = ct.resample_isotropic(values, (1.0, 1.0, 3.0), 1.0)
    assert out.shape == (2, 3, 12) and out.dtype == np.float32
    # New voxel 3k + 1 has its centre on old voxel k's centre.
    assert np.array_equal(out[:, :, 1::3], values)
    # Between two old centres the values are linear.
    assert np.allclose(out[:, :, 2], values[:, :, 0] + (values[:, :, 1] - values[:, :, 0]) / 3)


def test_anisotropic_nrrd_gives_the_isotropic_solid(tmp_path):
    iso = write_nrrd(tmp_path / "iso.nrrd", sampled((0.5, 0.5, 0.5)), (0.5, 0.5, 0.5))
    aniso = write_nrrd(tmp_path / "aniso.nrrd", sampled((0.5, 0.5, 1.5)), (0.5, 0.5, 1.5))
    volume = io.open_volume(aniso)
    assert volume.spacing == (0.5, 0.5, 1.5) and volume.anisotropic
    assert volume.grid.pitch == 0.5 and volume.pitch_source == "file"
    assert volume.resampling["to_shape"] == [20, 20, 21]
    assert volume.resampling["level"] == 100.0  # half-way between 20 and 180
    occupancy = volume.grid.occupancy  # 7 x 1.5 = 21 x 0.5 along z, the iso file has 20
    assert np.array_equal(occupancy[:, :, :20], io.open_volume(iso).grid.occupancy)
    assert not occupancy[:, :, 20:].any()
    one = facetize.simplify(iso, progress=False).report
    other = facetize.simplify(aniso, progress=False).report
    assert one["faces"] == other["faces"] == 8
    assert other["volume_out"] == pytest.approx(one["volume_out"])
    assert other["valid"] and other["closed"] and other["anisotropic"]
    assert other["spacing"] == [0.5, 0.5, 1.5] and other["resampling"]["to_pitch"] == 0.5
    assert not one["anisotropic"] and one["resampling"] is None


@pytest.mark.parametrize("spacing", [(0.5, 0.7, 1.3), (1.1, 0.5, 0.9)])
def test_anisotropic_volume_within_a_voxel_layer(tmp_path, spacing):
    path = write_nrrd(tmp_path / "aniso.nrrd", sampled(spacing), spacing)
    report = facetize.simplify(path, pitch=0.5, progress=False).report
    assert report["pitch"] == 0.5 and report["pitch_source"] == "option"
    assert report["faces"] == 8 and report["valid"] and report["closed"]
    true_volume = 8 * 6 * 4.5 - 4 * 3 * 4.5
    area = 2 * (8 * 6 - 4 * 3) + 2 * (8 + 6) * 4.5
    # Each face moves by less than one original voxel: volume within one layer of it.
    assert abs(report["volume_out"] - true_volume) <= area * max(spacing) / 2


def test_binary_anisotropic_volume_is_cut_half_way(tmp_path):
    mask = (sampled((1.0, 1.0, 2.0)) > 100).astype(np.uint8)
    volume = io.open_volume(write_nrrd(tmp_path / "mask.nrrd", mask, (1.0, 1.0, 2.0)))
    assert volume.threshold_method == "binary" and volume.resampling["level"] == 0.5
    iso = (sampled((1.0, 1.0, 1.0)) > 100)[:, :, :10]
    assert np.array_equal(volume.grid.occupancy, iso)


def test_info_shows_spacing_and_anisotropy(tmp_path):
    path = write_nrrd(tmp_path / "aniso.nrrd", sampled((0.5, 0.5, 1.5)), (0.5, 0.5, 1.5))
    info = io.describe(path)
    assert info["spacing"] == [0.5, 0.5, 1.5] and info["anisotropic"] is True
    assert "20 x 20 x 21 voxels of 0.5" in info["resampled"]
    run = run_cli("info", path)
    assert run.returncode == 0, run.stderr
    assert "anisotropic      True" in run.stdout and "[0.5, 0.5, 1.5]" in run.stdout
    iso = io.describe(write_nrrd(tmp_path / "iso.nrrd", sampled((1, 1, 1)), (1, 1, 1)))
    assert iso["spacing"] == [1.0, 1.0, 1.0] and iso["anisotropic"] is False


# --------------------------------------------------------------------------- cleaning


def speckled() -> np.ndarray:
    grid = np.zeros((30, 24, 20), dtype=bool)
    grid[2:20, 2:20, 2:18] = True  # the part: 18 x 18 x 16
    grid[5, 5, 5] = False  # cavity of 1 voxel
    grid[8:10, 8:10, 8:10] = False  # cavity of 8 voxels
    grid[12:15, 12:15, 12:15] = False  # cavity of 27 voxels
    grid[25, 5, 5] = True  # speckle of 1
    grid[25, 10, 10:12] = True  # speckle of 2
    grid[24:26, 15:17, 5:7] = True  # speckle of 8
    grid[20, 20, 18] = True  # touches the part at a corner only: 26-connected to it
    return grid


def test_clean_counts_speckles_and_cavities():
    # pitch 0.5: a voxel is 0.125; min_volume 1.0 = 8 voxels, so sizes 1 and 2 go.
    cleaned, report = ct.clean_occupancy(speckled(), 0.5, min_volume=1.0)
    assert report["components"] == 4  # the corner voxel belongs to the part
    assert report["min_voxels"] == 8
    assert report["speckles_removed"] == 2 and report["speckle_voxels"] == 3
    assert report["cavities_filled"] == 1 and report["cavity_voxels"] == 1
    assert report["voxels_after"] == report["voxels_before"] - 3 + 1
    assert report["connectivity"] == {"set": 26, "cavities": 6}
    assert cleaned[5, 5, 5] and not cleaned[8, 8, 8] and cleaned[20, 20, 18]
    # Just above 8 voxels the 8-voxel speckle and cavity go too.
    _, report = ct.clean_occupancy(speckled(), 0.5, min_volume=1.01)
    assert report["speckles_removed"] == 3 and report["cavities_filled"] == 2


def test_clean_counts_match_skimage_labels():
    grid = speckled()
    _, report = ct.clean_occupancy(grid, 1.0, min_volume=0)
    assert report["components"] == label(grid, connectivity=3).max()  # 26-connectivity
    assert report["speckles_removed"] == report["cavities_filled"] == 0


def test_cavity_open_to_the_border_is_not_filled():
    grid = np.zeros((10, 10, 10), dtype=bool)
    grid[1:9, 1:9, 1:9] = True
    grid[4, 4, 4:] = False  # a tunnel from the inside to the border
    cleaned, report = ct.clean_occupancy(grid, 1.0, min_volume=100)
    assert report["cavities_filled"] == 0 and np.array_equal(cleaned, grid)


def test_largest_keeps_the_big_part():
    cleaned, report = ct.clean_occupancy(speckled(), 1.0, largest=True)
    assert report["components_removed"] == 3
    assert report["speckles_removed"] == report["cavities_filled"] == 0
    assert cleaned.sum() == label(speckled(), connectivity=3).__eq__(1).sum()
    assert not cleaned[25].any()


@pytest.mark.parametrize(
    ("options", "problem"),
    [
        ({"min_volume": -1}, "min-volume must be a finite number >= 0"),
        ({"min_volume": float("nan")}, "min-volume must be a finite number >= 0"),
        ({"min_volume": "big"}, "min-volume must be a number"),
        ({"min_volume": 1e6}, "removes every component"),
    ],
)
def test_clean_bad_options(options, problem):
    with pytest.raises(InputError, match=problem):
        ct.clean_occupancy(speckled(), 1.0, **options)


def test_simplify_largest_and_min_volume_on_a_volume(tmp_path):
    grid = np.zeros((30, 24, 20), dtype=np.uint8)
    grid[2:20, 2:20, 2:18] = 200
    grid[25, 5, 5] = 200
    grid[24:26, 15:17, 5:7] = 200
    grid[8:10, 8:10, 8:10] = 0
    path = tmp_path / "part.npy"
    np.save(path, grid)
    report = facetize.simplify(path, largest=True, min_volume=10, progress=False).report
    assert report["components_removed"] == 2 and report["cavities_filled"] == 1
    assert report["faces"] == 6 and report["valid"] and report["closed"]
    assert report["volume_out"] == pytest.approx(18 * 18 * 16)
    # The L1 distance is to the thresholded scan: the 9 speckle and 8 cavity voxels.
    assert report["l1_voxels"] == 17 and report["l1_missing"] == 9 and report["l1_extra"] == 8
    assert report["l1_fraction"] == pytest.approx(17 / (18 * 18 * 16 - 8 + 9))


def test_cleaning_refused_for_meshes(tmp_path):
    from parts import box

    solid = box()
    with pytest.raises(InputError, match="largest applies to voxel volumes only"):
        facetize.simplify(solid, largest=True, progress=False)
    with pytest.raises(InputError, match="min-volume applies to voxel volumes only"):
        facetize.simplify(solid, min_volume=1, progress=False)


# --------------------------------------------------------------------------- L1 distance


def wedge() -> np.ndarray:
    """A box cut by a slanted plane, as grey values on a 24 x 20 x 16 grid."""
    index = np.indices((24, 20, 16)).transpose(1, 2, 3, 0) + 0.5
    x, y, z = index[..., 0], index[..., 1], index[..., 2]
    inside = (x > 2) & (x < 21) & (y > 2) & (y < 17) & (z > 2) & (2 * z + x < 34)
    return np.where(inside, 200, 10).astype(np.uint8)


def classified(shape, grid: VoxelGrid) -> np.ndarray:
    """Voxel centres inside `shape`, by OpenCascade's solid classifier (independent)."""
    from OCP.BRepClass3d import BRepClass3d_SolidClassifier
    from OCP.gp import gp_Pnt
    from OCP.TopAbs import TopAbs_IN

    classifier = BRepClass3d_SolidClassifier(ocp.as_topods(shape))
    inside = np.zeros(grid.shape, dtype=bool)
    for index in np.ndindex(*grid.shape):
        centre = grid.origin + (np.asarray(index) + 0.5) * grid.pitch
        classifier.Perform(gp_Pnt(*map(float, centre)), 1e-9)
        inside[index] = classifier.State() == TopAbs_IN
    return inside


def test_l1_equals_an_independent_count(tmp_path):
    path = tmp_path / "wedge.npy"
    np.save(path, wedge())
    result = facetize.simplify(path, progress=False)
    report = result.report
    assert report["valid"] and report["closed"]
    scan = io.read_volume(path)
    inside = classified(result.shape, scan)
    expected = int(np.count_nonzero(inside != scan.occupancy))
    assert report["l1_voxels"] == expected
    assert report["l1_fraction"] == pytest.approx(expected / scan.count())
    assert report["l1_missing"] == int(np.count_nonzero(scan.occupancy & ~inside))
    assert report["l1_fraction"] < 0.05


def test_cli_largest_min_volume_and_report(tmp_path):
    grid = np.zeros((16, 16, 16), dtype=np.uint8)
    grid[2:10, 2:10, 2:10] = 1
    grid[13, 13, 13] = 1
    path = tmp_path / "two.npy"
    np.save(path, grid)
    out = tmp_path / "out"
    out.mkdir()
    run = run_cli("simplify", path, "-o", out / "a.step", "--report", out / "a.json", "--largest")
    assert run.returncode == 0, run.stderr
    report = json.loads((out / "a.json").read_text())
    assert report["components_removed"] == 1 and report["l1_voxels"] == 1
    assert "L1 distance" in run.stdout and "1 components" in run.stdout


@pytest.mark.parametrize(
    ("options", "fragment"),
    [
        (["--min-volume", "-2"], "min-volume must be a finite number >= 0"),
        (["--min-volume", "abc"], "min-volume must be a number"),
        (["--min-volume", "1e6"], "removes every component"),
    ],
)
def test_cli_bad_min_volume(tmp_path, options, fragment):
    grid = np.zeros((8, 8, 8), dtype=np.uint8)
    grid[2:5, 2:5, 2:5] = 1
    path = tmp_path / "cube.npy"
    np.save(path, grid)
    out = tmp_path / "out"
    out.mkdir()
    run = run_cli("simplify", path, "-o", out / "x.step", "--report", out / "x.json", *options)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("facetize: error: ")
    assert "cube.npy" in lines[0] and fragment in lines[0], lines[0]
    assert list(out.iterdir()) == []


def test_cli_largest_on_a_mesh(tmp_path):
    import cadquery as cq
    from parts import box

    path = tmp_path / "box.stl"
    cq.exporters.export(box(), str(path))
    out = tmp_path / "out"
    out.mkdir()
    run = run_cli("simplify", path, "-o", out / "x.step", "--largest")
    assert run.returncode == 2
    assert "box.stl" in run.stderr and "largest applies to voxel volumes only" in run.stderr
    assert list(out.iterdir()) == []


# --------------------------------------------------------------------------- samples


def sample_counts(grid: VoxelGrid, min_voxels: int) -> tuple[int, int]:
    """Speckles and cavities below `min_voxels`, counted with scikit-image (independent)."""
    parts = label(grid.occupancy, connectivity=3)
    sizes = np.bincount(parts.ravel())[1:]
    holes = label(~grid.occupancy, connectivity=1)
    hole_sizes = np.bincount(holes.ravel())
    border = np.unique(
        np.concatenate([holes.take(i, axis=a).ravel() for a in range(3) for i in (0, -1)])
    )
    closed = np.setdiff1d(np.arange(1, len(hole_sizes)), border)
    return int((sizes < min_voxels).sum()), int((hole_sizes[closed] < min_voxels).sum())


@pytest.mark.parametrize(("name", "threshold"), [("lobster.vol", 40), ("bunny-128.vol", 1)])
def test_samples_clean_counts(name, threshold):
    grid = io.read_volume(DGTAL / name, threshold=threshold)
    cleaned, report = ct.clean_grid(grid, min_volume=8)
    speckles, cavities = sample_counts(grid, 8)
    assert (report["speckles_removed"], report["cavities_filled"]) == (speckles, cavities)
    assert report["components"] == label(grid.occupancy, connectivity=3).max()
    largest, report = ct.clean_grid(grid, largest=True)
    assert report["components_removed"] == report["components"] - 1
    if name == "lobster.vol":
        assert speckles > 0 and cavities > 0 and report["components_removed"] > 0
    assert largest.count() <= grid.count() <= cleaned.count() + report["components"] * 8


def test_bunny_scan_gives_one_valid_closed_solid() -> None:
    # 2 000 planes and more: the local facet complex takes them.
    result = facetize.simplify(
        DGTAL / "bunny-128.vol", threshold=1, largest=True, min_volume=8, progress=False
    )
    report = result.report
    assert report["valid"] and report["closed"]
    assert report["segments"] > 1000
    assert len(result.facets.solids()) == 1
    assert abs(report["volume_error"]) < 0.01
    assert report["l1_fraction"] < 0.02


def test_lobster_scan_comes_out_valid_and_closed(tmp_path: Path) -> None:
    # The lobster (8 765 segments after --largest) exceeded the 4 M cells of the facet
    # stage before coplanar segments shared their planes; now it fits. Its thin legs came
    # apart into 13 solids until the facet stage joined back what its labels cut off: no
    # more solids than bodies of the voxels as the surface sees them, 18-connected
    # (--largest keeps a 26-connected component: limb pieces touching at a corner only
    # are bodies too), one of them holding nearly all the volume. Two of the three limb
    # pieces come out joined to the body at their corner contact (README, Limits): bodies
    # of the voxels without a shell of their own, which the report's topology counts
    # and warns of. No faces on the voxels' box: a repair whose planes would need them is
    # refused (with session 21's terraces, the far-vertex repair's left a cell open).
    out = tmp_path / "lobster.step"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FacetizeWarning)
        result = facetize.simplify(
            DGTAL / "lobster.vol", threshold=40, largest=True, min_volume=8, progress=False
        )
    report = result.report
    told = [w for w in caught if "components have no shell" in str(w.message)]
    assert bool(told) == (report["components_lost"] > 0)
    assert report["valid"] and report["closed"] and report["box_faces"] == 0
    bodies, count = label(
        result.segmentation.surfels.grid.occupancy, connectivity=2, return_num=True
    )
    sizes = np.bincount(bodies.ravel(), minlength=count + 1)[1:]
    solids = result.facets.solids()
    assert 1 < len(solids) <= int((sizes >= SPECK_VOXELS).sum())
    volumes = result.facets.shell_volumes([faces for faces, _ in solids])
    assert max(volumes) > 0.99 * sum(volumes)
    assert abs(report["volume_error"]) < 0.02 and report["l1_fraction"] < 0.1
    # Every cavity the planes lost whose voxel wall would fit has that wall as its shell
    # (on the lobster, flat cavities of 8-9 voxels): what is left is a wall that meets
    # itself at an edge or lies near a face.
    match = match_shells(result.segmentation, result.facets)
    assert report["components_lost"] == len(unmatched_components(match))
    for lost in unmatched_components(match):
        component = match.components[lost]
        if component.cavity:
            wall = cavity_walls.cavity_wall(
                result.facets,
                result.segmentation.surfels,
                match.labels == lost,
                component.genus,
                facet.EXTRA_PLANE,
            )
            assert wall is None
    result.export(out)
    assert ocp.shape_report(ocp.read_shape(out))["valid"]


def test_more_cells_than_allowed_is_a_clear_error() -> None:
    # The cell limit (4 M by default) refuses a job before it runs out of memory: a
    # ResourceError that says how many planes and which limit.
    result = facetize.simplify(
        DGTAL / "bunny-128.vol", threshold=1, largest=True, min_volume=8, progress=False
    )
    with pytest.raises(ResourceError, match=r"\d+ planes would cut more than 20000"):
        facetize.build_facets(result.segmentation, max_cells=20_000)
    assert len(facetize.build_facets(result.segmentation).faces) == result.report["faces"]
