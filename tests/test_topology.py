"""Surface components, Euler characteristic and genus of voxelised real parts."""

from __future__ import annotations

from pathlib import Path

import cadquery as cq
import numpy as np
import pytest

from facetize import VoxelGrid, mesh_of, surface_components, surfels, voxelise


def components_of(part: cq.Workplane, resolution: int = 64):
    grid = voxelise(mesh_of(part), resolution=resolution)
    return grid, surface_components(surfels(grid))


def torus() -> cq.Workplane:
    return cq.Workplane("XY").add(cq.Solid.makeTorus(20, 6))


def hollow_sphere() -> cq.Workplane:
    return cq.Workplane("XY").sphere(20).cut(cq.Workplane("XY").sphere(12))


def bracket_with_two_holes() -> cq.Workplane:
    plate = cq.Workplane("XY").box(60, 30, 8)
    return plate.faces(">Z").workplane().pushPoints([(-15, 0), (15, 0)]).hole(10)


@pytest.mark.parametrize(
    ("build", "genera", "cavities"),
    [
        (torus, [1], 0),
        (hollow_sphere, [0, 0], 1),
        (bracket_with_two_holes, [2], 0),
        (lambda: cq.Workplane("XY").box(30, 20, 10), [0], 0),
    ],
    ids=["torus", "hollow_sphere", "bracket_two_holes", "box"],
)
def test_parts_are_told_apart_by_their_topology(build, genera, cavities) -> None:
    grid, (labels, components) = components_of(build())
    assert sorted(c.genus for c in components) == genera
    assert sum(c.cavity for c in components) == cavities
    for c in components:
        assert c.euler == 2 - 2 * c.genus
    # Each surfel belongs to one component and the counts add up.
    assert len(labels) == sum(c.surfels for c in components)
    assert np.bincount(labels).tolist() == [c.surfels for c in components]
    # The signed volumes of the shells add up to the set voxels (cavities negative).
    assert sum(c.volume for c in components) == grid.count()


def test_cavity_volume_matches_the_voxel_count_of_the_hole() -> None:
    # Independent oracle: the voxels of the cavity are the unset voxels not reachable
    # from the grid border (scipy's 6-connected labelling).
    from scipy import ndimage

    grid, (_, components) = components_of(hollow_sphere())
    empty, _ = ndimage.label(~grid.occupancy)
    border = set(np.unique(np.concatenate([empty[0].ravel(), empty[-1].ravel()])))
    hole = sum(int((empty == k).sum()) for k in np.unique(empty) if k and k not in border)
    (cavity,) = [c for c in components if c.cavity]
    assert -cavity.volume == hole > 0


def test_two_voxels_sharing_an_edge_form_one_surface() -> None:
    occupancy = np.zeros((4, 4, 3), bool)
    occupancy[1, 1, 1] = occupancy[2, 2, 1] = True
    _, components = surface_components(surfels(VoxelGrid(np.zeros(3), 1.0, occupancy.copy())))
    assert [(c.surfels, c.genus, c.volume) for c in components] == [(12, 0, 2)]
    occupancy[2, 2, 1] = False
    occupancy[2, 2, 2] = True  # now only a vertex is shared: two spheres
    _, components = surface_components(surfels(VoxelGrid(np.zeros(3), 1.0, occupancy)))
    assert [(c.surfels, c.genus) for c in components] == [(6, 0), (6, 0)]


def box_with_cavity() -> cq.Workplane:
    return cq.Workplane("XY").box(40, 30, 24).cut(cq.Workplane("XY").box(20, 12, 10))


@pytest.mark.parametrize(
    ("build", "shells", "genus"),
    [(bracket_with_two_holes, 1, 2), (box_with_cavity, 2, 0), (torus, 1, 1)],
)
def test_result_keeps_the_parts_topology(build, shells, genus) -> None:
    """The report's shells and genus of the result against the part's own (analytic)."""
    import warnings

    import facetize

    part = build().rotate((0, 0, 0), (1, 2, 3), 17)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a topology warning would fail the test
        report = facetize.simplify(part, resolution=64, progress=False).report
    assert (report["shells"], report["genus"]) == (shells, genus)
    assert (report["voxel_shells"], report["voxel_genus"]) == (shells, genus)
    assert report["topology_kept"] is True


def test_a_one_voxel_cavity_is_a_speck_on_both_sides() -> None:
    """Noise can seal one voxel off as a cavity; the facet stage drops it, not a loss."""
    import warnings

    import facetize
    from facetize.shells import SPECK_VOXELS, topology

    occupancy = np.zeros((14, 12, 10), bool)
    occupancy[2:12, 2:10, 2:8] = True
    occupancy[6, 5, 4] = False  # a cavity of one voxel
    grid = VoxelGrid(np.zeros(3), 1.0, occupancy)
    _, components = surface_components(surfels(grid))
    assert len(components) == 2 and abs(components[1].volume) < SPECK_VOXELS
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = facetize.simplify(grid, progress=False)
    assert (result.report["voxel_shells"], result.report["shells"]) == (1, 1)
    # A cavity of 4 x 4 x 4 voxels counts, and the result keeps it.
    occupancy[5:9, 4:8, 3:7] = False
    big = facetize.simplify(VoxelGrid(np.zeros(3), 1.0, occupancy), progress=False)
    assert topology(big.segmentation, big.facets)["voxel_shells"] == 2
    assert big.report["shells"] == 2 and big.report["topology_kept"]


def _shell_scaled(
    model, shell: list[int], factor: float, offset: tuple, copy: bool
) -> tuple[np.ndarray, list, np.ndarray, np.ndarray]:
    """`model`'s arrays with `shell` scaled about its centre and moved (or a copy added)."""
    corners = model.face_vertices(shell)
    centre = model.vertices[corners].mean(axis=0)
    placed = centre + factor * (model.vertices[corners] - centre) + np.asarray(offset)
    vertices, faces = model.vertices.copy(), list(model.faces)
    planes, segments = model.planes.copy(), model.segments.copy()
    if copy:
        remap = np.full(len(vertices), -1)
        remap[corners] = len(vertices) + np.arange(len(corners))
        vertices = np.vstack([vertices, placed])
        faces += [[remap[loop] for loop in model.faces[f]] for f in shell]
        planes = np.vstack([planes, model.planes[shell]])
        segments = np.concatenate([segments, model.segments[shell]])
        moved = range(len(model.faces), len(faces))
    else:
        vertices[corners] = placed
        moved = shell
    for f in moved:  # each moved face's plane through its new vertices
        planes[f, 3] = -vertices[faces[f][0][0]] @ planes[f, :3]
    return vertices, faces, planes, segments


def test_a_cavity_the_planes_made_smaller_is_still_counted() -> None:
    """The lobster's result kept 6 cavities whose planes enclose under 8 voxels' volume
    where the voxels' cavities hold 8 or more: the same cavities, once counted as lost."""
    import facetize
    from facetize.shells import SPECK_VOXELS, topology
    from facetize.types import FacetModel

    occupancy = np.zeros((14, 12, 12), bool)
    occupancy[2:12, 2:10, 2:10] = True
    occupancy[5:9, 4:8, 4:8] = False  # a cavity of 4 x 4 x 4 voxels
    result = facetize.simplify(VoxelGrid(np.zeros(3), 1.0, occupancy), progress=False)
    model = result.facets
    shells = model.shells()
    assert len(shells) == 2 and topology(result.segmentation, model)["topology_kept"]
    cavity = shells[int(np.argmin(np.abs(model.shell_volumes(shells))))]
    # Shrunk to 0.45 across, it encloses under 8 voxels' volume: still the cavity.
    small = FacetModel(*_shell_scaled(model, cavity, 0.45, (0, 0, 0), copy=False))
    assert min(abs(v) for v in small.shell_volumes(small.shells())) < SPECK_VOXELS
    found = topology(result.segmentation, small)
    assert (found["shells"], found["voxel_shells"], found["topology_kept"]) == (2, 2, True)
    # A second small shell beside it (a bubble the voxels do not have) is not counted
    # for the same cavity: only the largest shell along a component is.
    both = FacetModel(*_shell_scaled(small, cavity, 0.4, (0, 0, 1.2), copy=True))
    assert len(both.shells()) == 3
    found = topology(result.segmentation, both)
    assert (found["shells"], found["topology_kept"]) == (2, True)


def test_summary_tells_the_topology() -> None:
    from facetize.cli import summary_table

    report = {"shells": 13, "genus": 0, "voxel_shells": 1, "voxel_genus": 2}
    rows = {
        line.split("  ")[0]: line.split("  ", 1)[1].strip()
        for line in summary_table(_minimal_report(report, kept=False)).splitlines()
    }
    assert rows["topology"] == "13 shells, genus 0 (voxels: 1 shell, genus 2)"
    same = {"shells": 1, "genus": 2, "voxel_shells": 1, "voxel_genus": 2}
    assert "1 shell, genus 2 (as the voxels)" in summary_table(_minimal_report(same, kept=True))
    # As many shells as the voxels, one of their components without one.
    lost = {"shells": 2, "genus": 0, "voxel_shells": 2, "voxel_genus": 0, "components_lost": 1}
    assert (
        "2 shells, genus 0 (voxels: 2 shells, genus 0; 1 of their components without a shell)"
        in summary_table(_minimal_report(lost, kept=False))
    )


def _minimal_report(topology: dict, kept: bool) -> dict:
    return {
        "input": "part.step",
        "faces": 10,
        "segments": 10,
        "grid_shape": [4, 4, 4],
        "pitch": 1.0,
        "volume_error": 0.0,
        "distance_bound": 1.0,
        "valid": True,
        "closed": True,
        "total_seconds": 0.1,
        **topology,
        "topology_kept": kept,
    }


def test_genus_splits_pinched_vertices() -> None:
    """A hexagonal prism with two pairs of far-apart vertices glued: still a sphere."""
    from facetize.types import FacetModel

    angles = np.arange(6) * np.pi / 3
    ring = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(6)])
    vertices = np.vstack([ring + [0, 0, 1], ring])  # top 0-5, bottom 6-11
    top, bottom = list(range(6)), list(range(6, 12))
    faces = [[top], [bottom[::-1]]]
    faces += [[[bottom[i], bottom[(i + 1) % 6], top[(i + 1) % 6], top[i]]] for i in range(6)]
    planes = np.zeros((len(faces), 4))
    segments = np.zeros(len(faces), dtype=np.int64)
    prism = FacetModel(vertices, faces, planes, segments)
    assert prism.shell_genera() == [0]
    # Glue bottom 3 onto top 0 and bottom 5 onto top 2 (no common neighbours: no edge is
    # doubled): two pinches. Merged vertices alone would count V = 10, chi = 0, genus 1.
    glue = {9: 0, 11: 2}
    glued = [[[glue.get(v, v) for v in loop] for loop in face] for face in faces]
    pinched = FacetModel(vertices, glued, planes, segments)
    assert len(pinched.shells()) == 1
    assert pinched.shell_genera() == [0]


DGTAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "dgtal-samples"


@pytest.mark.parametrize(
    ("name", "options"),
    [
        # The bust: after the spike repair, sliver cells bridged a two-voxel slot (voxels
        # near (38, 56, 92)) and a group of cells whose centroid voxels are set, labelled
        # outside by their neighbours' area, opened a hole beside it: a tunnel (genus 1).
        ("Al.100.vol", {}),
        # The bunny (its first build mended, see below; the spike repair's rebuild too).
        ("bunny-128.vol", {"threshold": 1, "largest": True, "min_volume": 8}),
    ],
    ids=["bust", "bunny"],
)
def test_scans_keep_the_genus_of_their_voxels(name: str, options: dict) -> None:
    """The facet stage flips the cells that made a tunnel the voxels do not have."""
    import warnings

    import facetize

    source = DGTAL / name
    assert source.exists(), f"missing data set {source}"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = facetize.simplify(source, progress=False, **options)
    report = result.report
    assert report["valid"] and report["closed"]
    assert (report["voxel_shells"], report["voxel_genus"]) == (1, 0)
    assert (report["shells"], report["genus"]) == (1, 0)
    assert report["topology_kept"] is True
    assert len(result.facets.solids()) == 1
    assert abs(report["volume_error"]) < 0.01


def test_voxel_genus_sums_the_components() -> None:
    from facetize.facet import voxel_genus

    grid, _ = components_of(bracket_with_two_holes())
    assert voxel_genus(surfels(grid)) == 2


def test_the_bunnys_first_build_keeps_the_genus_of_its_voxels() -> None:
    """Before the spike repair, a thin bridge of cells with close in/out counts made a
    tunnel on the bunny (genus 1); flipping one of three cells (1 set / 1 unset centre,
    outside; 4 / 3 or 2 / 0, inside) mends it."""
    import warnings

    import facetize
    from facetize.facet import build_facets

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = facetize.simplify(
            DGTAL / "bunny-128.vol", threshold=1, largest=True, min_volume=8, progress=False
        )
    segmentation = result.segmentation
    plain = build_facets(segmentation, keep_topology=False, spike_repair=False)
    assert sum(plain.shell_genera()) == 1, "the case no longer has the tunnel"
    kept = build_facets(segmentation, spike_repair=False)
    assert kept.is_watertight()
    assert len(kept.shells()) == 1 and kept.shell_genera() == [0]


def _block_with_hollow(low: tuple, size: tuple) -> np.ndarray:
    occupancy = np.zeros((20, 18, 16), bool)
    occupancy[2:18, 2:16, 2:14] = True
    x, y, z = low
    a, b, c = size
    occupancy[x : x + a, y : y + b, z : z + c] = False
    return occupancy


STAIR = [(6, 5, 4), (7, 5, 4), (7, 6, 4), (8, 6, 4), (8, 7, 4), (9, 7, 4), (9, 8, 4), (10, 8, 4)]


@pytest.mark.parametrize("size", [(2, 2, 2), (3, 3, 3), (3, 3, 1), (2, 5, 1), "stair"])
def test_a_cavity_a_few_voxels_across_is_kept(size) -> None:
    """Cavities of 8 to 27 voxels, whose walls the segments mix (a digital plane takes
    surfels of two walls), were lost: their boxes' planes give them back, and the
    planes between their voxel layers a staircase of 8 voxels filling 2 / 5 of its box."""
    import warnings

    import facetize

    if size == "stair":
        occupancy = _block_with_hollow((0, 0, 0), (0, 0, 0))
        for voxel in STAIR:
            occupancy[voxel] = False
        size = (len(STAIR), 1, 1)
    else:
        occupancy = _block_with_hollow((6, 5, 4), size)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a topology warning would fail the test
        result = facetize.simplify(VoxelGrid(np.zeros(3), 1.0, occupancy), progress=False)
    report = result.report
    assert (report["voxel_shells"], report["shells"], report["genus"]) == (2, 2, 0)
    assert report["valid"] and report["closed"]
    cavity = min(result.facets.shell_volumes(result.facets.shells()), key=abs)
    assert -cavity == pytest.approx(np.prod(size), rel=0.4)  # the staircase: 5.2 of 8
    assert report["volume_out"] == pytest.approx(occupancy.sum(), abs=0.4 * np.prod(size))


def test_cavity_planes_are_the_box_and_layers_of_the_unset_voxels() -> None:
    from scipy import ndimage

    from facetize import facet
    from facetize.surface import surface_components

    occupancy = _block_with_hollow((6, 5, 4), (3, 4, 2))
    occupancy[7, 9, 4] = False  # an irregular cavity: one more voxel beyond the block
    segmentation = facetize_segmentation(occupancy)
    labels, components = surface_components(segmentation.surfels)
    (cavity,) = [i for i, c in enumerate(components) if c.cavity]
    shift = np.array([1, 2, 3])
    rows, regions = facet.cavity_planes(segmentation, labels, [cavity], shift)
    # Oracle: the unset voxels scipy finds enclosed, and their box's six planes ...
    empty, _ = ndimage.label(~occupancy)
    hollow = np.argwhere(empty == empty[6, 5, 4])
    low, high = hollow.min(axis=0), hollow.max(axis=0) + 1
    corners = 2 * np.array(
        [
            [x, y, z]
            for x in (low[0], high[0])
            for y in (low[1], high[1])
            for z in (low[2], high[2])
        ]
    )
    heights = corners @ rows[:6, :3].T + rows[:6, 3]
    assert (heights <= 0).all()  # every corner on the inner side of every plane ...
    assert ((heights == 0).sum(axis=0) == 4).all()  # ... and each plane through four
    reach = facet.CAVITY_REACH
    widened = np.concatenate([2 * (low - reach + shift), 2 * (high + reach + shift)])
    assert (regions[:6] == widened).all()
    # ... then one plane between each two of its voxel layers, cutting within the box.
    layers = {(axis, layer) for axis in range(3) for layer in range(low[axis] + 1, high[axis])}
    inner = rows[6:]
    assert len(inner) == len(layers) == (high - low - 1).sum()
    found = set()
    for row in inner:
        (axis,) = np.flatnonzero(row[:3])
        assert row[axis] == 1 and row[3] % 2 == 0
        found.add((int(axis), int(-row[3] // 2)))
    assert found == layers
    box = np.concatenate([2 * (low + shift), 2 * (high + shift)])
    assert (regions[6:] == box).all()


def facetize_segmentation(occupancy: np.ndarray):
    import facetize

    return facetize.segment_planes(facetize.surfels(VoxelGrid(np.zeros(3), 1.0, occupancy)))
