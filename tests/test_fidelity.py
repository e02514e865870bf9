"""The segmentation issue's fidelity targets at resolution 192, on planar parts at generic
orientations built here (not the benchmark's), measured against the original B-rep with
OpenCascade: face count, matched planar area, Hausdorff distance, volume, validity."""

from __future__ import annotations

import cadquery as cq
import numpy as np
import pytest

import facetize
from facetize import facet, metrics
from facetize.backends import ocp
from facetize.types import FacetModel


def tilted(part: cq.Workplane, angles: tuple[float, float, float]) -> cq.Workplane:
    for axis, angle in zip(((1, 0, 0), (0, 1, 0), (0, 0, 1)), angles):
        part = part.rotate((0, 0, 0), axis, angle)
    return part


def slotted_block() -> cq.Workplane:
    """A chamfered block with a through slot (genus 1)."""
    block = cq.Workplane("XY").box(60, 30, 20).edges("|Z").chamfer(4)
    return tilted(block.cut(cq.Workplane("XY").box(40, 8, 30)), (33, 8, 21))


def wedge_and_post() -> cq.Workplane:
    """A wedge (two slanted faces) joined to a box."""
    wedge = cq.Workplane("XY").wedge(40, 30, 30, 10, 10, 30, 20)
    post = cq.Workplane("XY").box(20, 20, 40).translate((20, 0, 10))
    return tilted(wedge.union(post), (5, 47, 29))


def cross() -> cq.Workplane:
    """Three orthogonal bars: concave edges and corners everywhere."""
    bars = [cq.Workplane("XY").box(*size) for size in ((60, 12, 12), (12, 60, 12), (12, 12, 60))]
    return tilted(bars[0].union(bars[1]).union(bars[2]), (17, 23, 37))


def hex_frame() -> cq.Workplane:
    """A hexagonal prism with a square hole through it."""
    prism = cq.Workplane("XY").polygon(6, 50).extrude(15)
    return tilted(prism.faces(">Z").workplane().rect(14, 14).cutThruAll(), (41, 13, 7))


def turned_boxes(boxes: list[tuple], angles: tuple[float, float, float]) -> cq.Workplane:
    """The union of boxes ``(size, angles, shift)``, each turned then moved, then turned."""
    union = None
    for size, turn, shift in boxes:
        box = tilted(cq.Workplane("XY").box(*size), turn).translate(shift)
        union = box if union is None else union.union(box)
    return tilted(union, angles)


def three_boxes() -> cq.Workplane:
    """Three turned boxes, one's side a ledge under 2 pitches off another's face.

    (A random draw of the kind that found the facet stage losing such ledges.)
    """
    boxes = [
        ((22.075, 33.191, 33.602), (34.485, 1.492, 36.325), (3.248, -6.526, 2.798)),
        ((26.461, 44.349, 44.599), (22.958, 22.577, 7.591), (6.82, 5.257, 1.701)),
        ((39.471, 32.586, 43.268), (4.11, 25.496, 16.762), (-4.978, -7.826, -3.06)),
    ]
    return turned_boxes(boxes, (26.047, 23.18, 88.529))


def ledged_boxes() -> cq.Workplane:
    """Three turned boxes, a wedge-shaped ledge up to 2 pitches thick ending in a face
    of a few surfels. (Another random draw.)
    """
    boxes = [
        ((46.605, 18.349, 22.763), (19.708, 38.029, 28.219), (-2.161, -2.508, -3.671)),
        ((19.799, 26.322, 17.869), (12.474, 39.632, 27.156), (-0.644, 3.295, -2.868)),
        ((36.992, 44.947, 25.463), (28.233, 10.648, 3.015), (-7.901, -3.187, -4.644)),
    ]
    return turned_boxes(boxes, (33.471, 19.862, 50.984))


def cornered_boxes() -> cq.Workplane:
    """Three turned boxes whose corners meet where four or more planes pass near one
    point: the exact arrangement leaves slivers there (43 faces for 34 before the sliver
    repair). (Another random draw.)
    """
    boxes = [
        ((18.497, 24.683, 35.698), (38.821, 29.388, 36.593), (7.088, 2.515, 6.612)),
        ((30.031, 35.355, 15.299), (4.936, 29.999, 6.019), (4.563, 1.244, -0.367)),
        ((28.708, 15.148, 29.212), (39.086, 36.444, 32.615), (1.656, 0.318, 7.149)),
    ]
    return turned_boxes(boxes, (83.061, 15.902, 13.506))


def poked_boxes() -> cq.Workplane:
    """Two turned boxes, a corner of one poking two pitches out of the other's face: its
    three small faces (7-31 pitches squared) had no plane of their own and the face
    below ran across them (Hausdorff 2.05 pitch before the uncovered-surfel repair).
    (Another random draw.)
    """
    boxes = [
        ((38.327, 23.474, 20.282), (0.537, 14.397, 7.515), (-5.135, 6.536, 5.291)),
        ((45.208, 35.433, 42.351), (38.951, 23.393, 38.918), (-0.299, -3.564, -1.947)),
    ]
    return turned_boxes(boxes, (7.424, 86.786, 76.516))


def sharp_cornered_boxes() -> cq.Workplane:
    """Two turned boxes, a corner of three large faces standing 1.3 voxels beyond every
    surfel centre with an unset voxel centre between its faces: a chamfer cut it 1.78
    pitches deep before steep corners near the voxels were left alone. (Boxes 46 of
    `benchmarks/random_parts.py`.)
    """
    # Full precision: rounded to 3 decimals the grid falls so that no chamfer is proposed.
    boxes = [
        (
            (48.617050989059535, 34.343518962428696, 30.959678587729407),
            (37.80052920852847, 22.395780547516967, 35.66957014661581),
            (-6.7114607370338835, 4.433116444588821, 0.0875103018437855),
        ),
        (
            (33.65293743503252, 21.339032144613075, 36.38278182742753),
            (10.32472993763259, 29.40348593152685, 36.62321478235307),
            (-0.09885693934084827, -5.491373761927921, -1.2130629475283747),
        ),
    ]
    return turned_boxes(boxes, (58.24206152989477, 16.34729691314512, 85.67844980472788))


def narrow_topped_wall() -> cq.Workplane:
    """A plate with a hole and a wall whose two top edges are chamfered, leaving a top
    face under 3 pitches wide: its large neighbours take its edge surfels and cut the
    rest into pieces tilted up to 11 degrees apart (20 faces for 14 before the pieces
    were joined under one refitted plane). (A random draw.)
    """
    length, width, thick = 58.911, 33.506, 11.251
    plate = cq.Workplane("XY").box(length, width, thick)
    plate = plate.faces(">Z").workplane().center(-3.443, 0.964).rect(6.842, 6.225).cutThruAll()
    wall_thick, height = 7.183, 23.527
    wall = cq.Workplane("XY").box(wall_thick, width, height)
    wall = wall.translate((-length / 2 + wall_thick / 2, 0, height / 2 + thick / 2))
    part = plate.union(wall).edges("|Y").edges(">Z").chamfer(3.045)
    return tilted(part, (31.478, 36.085, 60.195))


PARTS = {
    "three boxes": three_boxes,
    "narrow-topped wall": narrow_topped_wall,
    "cornered boxes": cornered_boxes,
    "poked boxes": poked_boxes,
    "ledged boxes": ledged_boxes,
    "sharp-cornered boxes": sharp_cornered_boxes,
    "slotted block": slotted_block,
    "wedge and post": wedge_and_post,
    "cross": cross,
    "hex frame": hex_frame,
}


@pytest.mark.parametrize("name", list(PARTS))
def test_planar_part_meets_the_fidelity_targets(name: str) -> None:
    part = PARTS[name]()
    assert part.solids().size() == 1
    planar = len(metrics.planar_faces(part))
    assert planar == len(ocp.plane_normals(part)[0])  # every face of these parts is planar
    result = facetize.simplify(part, resolution=192, progress=False)
    pitch = result.report["pitch"]
    checked = ocp.shape_report(result.shape)
    assert checked["valid"] and checked["closed"]
    assert len(result.facets.solids()) == 1
    assert checked["faces"] <= 1.25 * planar
    share, worst_large = metrics.matched_area(part, result.facets, pitch)
    assert share >= 0.9 and worst_large >= 0.8
    assert metrics.hausdorff(part, result.shape, samples=2000) <= 1.5 * pitch
    volume = part.val().Volume()
    assert abs(checked["volume"] - volume) <= 0.015 * volume


def cuboid_facets(low: np.ndarray, high: np.ndarray) -> FacetModel:
    """The facets of the axis-aligned box from corner `low` to corner `high`."""
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    vertices = np.asarray(low, float) + corners * (np.asarray(high, float) - low)
    # Loops counter-clockwise seen from outside; planes n . x + d = 0.
    faces = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    normals = np.repeat(np.eye(3), 2, axis=0) * np.array([-1.0, 1.0] * 3)[:, None]
    offsets = [-(vertices[f[0]] @ n) for f, n in zip(faces, normals)]
    planes = np.hstack([normals, np.array(offsets)[:, None]])
    return FacetModel(vertices, [[np.array(f)] for f in faces], planes, np.arange(6))


def box_facets(size: float, shift: np.ndarray) -> FacetModel:
    """The facets of an axis-aligned cube `[0, size]^3` moved by `shift`."""
    return cuboid_facets(shift, shift + size)


@pytest.mark.parametrize("shift", [0.0, 0.5, 3.0])
def test_matched_area_of_a_shifted_cube_is_the_overlap(shift: float) -> None:
    # The output cube moved along x by `shift` (pitch 1, so a plane tolerance of 1.5): its
    # two x faces keep the original's planes up to 1.5 and then match nothing; the four
    # others keep their planes and cover (10 - shift) / 10 of the original's faces.
    original = cq.Workplane("XY").box(10, 10, 10, centered=False)
    facets = box_facets(10.0, np.array([shift, 0.0, 0.0]))
    share, worst = metrics.matched_area(original, facets, pitch=1.0, samples=6000)
    sides = (10 - shift) / 10
    x_faces = 1.0 if shift <= 1.5 else 0.0
    assert share == pytest.approx((4 * sides + 2 * x_faces) / 6, abs=0.02)
    assert worst == pytest.approx(min(sides, x_faces), abs=0.04)


def test_inside_loops_counts_holes_out() -> None:
    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 11, (4000, 2))
    outer = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], float)
    hole = np.array([[3, 3], [3, 7], [7, 7], [7, 3]], float)  # the other orientation
    inside = metrics.inside_loops(points, [outer, hole])
    in_outer = (points >= 0).all(axis=1) & (points <= 10).all(axis=1)
    in_hole = (points >= 3).all(axis=1) & (points <= 7).all(axis=1)
    assert (inside == (in_outer & ~in_hole)).all()


def test_hausdorff_of_a_moved_box_is_the_move() -> None:
    box = cq.Workplane("XY").box(10, 10, 10)
    moved = box.translate((0.3, 0.0, 0.4))
    # The farthest points are on the faces normal to the move: 0.4 on z, 0.3 on x, and
    # no point of either surface is farther than |(0.3, 0, 0.4)| = 0.5 from the other.
    distance = metrics.hausdorff(box, moved, samples=3000)
    assert 0.38 <= distance <= 0.5 + 1e-9


def test_hausdorff_finds_a_thin_spike_at_its_tip() -> None:
    # A needle 3 long on a box: its area is far too small for random samples to find
    # its tip, which the result's mesh vertices include.
    box = cq.Workplane("XY").box(10, 10, 10)
    needle = cq.Workplane("XY").add(cq.Solid.makeCone(0.05, 0.0, 8.0)).translate((0, 0, 0))
    spiked = box.union(needle)
    assert metrics.hausdorff(box, spiked, samples=500) == pytest.approx(3.0, abs=1e-6)


# A face of a simplified random bracket (an outer loop with a notch, one hole) and a
# point on it that OpenCascade's face classifier puts outside the face: the plain
# distance comes out as the distance to an edge, 2.8 (7 voxels) for a point 3e-4 off the
# face's plane.
MISCLASSIFIED_FACE = [
    [
        [-21.105018565, -19.53015924, 16.475525499],
        [3.575569704, -19.118397734, -32.593650405],
        [29.348629865, 14.331330396, -19.384615105],
        [4.654044162, 13.919335363, 29.712390061],
        [-8.176290941, -2.741528013, 23.119238367],
        [-4.651563979, -2.682722815, 16.111486143],
        [-9.150004385, -8.521051972, 13.805975747],
        [-12.67228823, -8.57981641, 20.808870641],
    ],
    [
        [2.493825916, -5.147169306, -3.137717836],
        [-2.002177095, -10.982335074, -5.441979034],
        [-5.492263884, -11.040562348, 1.496902677],
        [-0.996260873, -5.20539658, 3.801163875],
    ],
]
MISCLASSIFIED_POINT = [-7.626197823, -8.165112979, 11.420573377]


def test_largest_distance_is_not_fooled_by_a_misclassified_point() -> None:
    outer, hole = (
        cq.Wire.makePolygon([cq.Vector(*p) for p in loop], close=True)
        for loop in MISCLASSIFIED_FACE
    )
    face = cq.Face.makeFromWires(outer, [hole])
    point = np.array([MISCLASSIFIED_POINT])
    normal = np.array(face.normalAt().toTuple())
    off_plane = abs((point[0] - np.array(MISCLASSIFIED_FACE[0][0])) @ normal)
    # The fixture's premise: the plain distance is the edge's (if OpenCascade's
    # classifier is mended, this fixture no longer tests anything and must be replaced).
    assert ocp.distances_to_shape(point, face.wrapped)[0] > 2.0
    confirmed = metrics.largest_distance(point, face, 1e-4, np.random.default_rng(0))
    assert off_plane <= confirmed <= off_plane + 2e-4


def domed_cylinder() -> cq.Workplane:
    body = cq.Workplane().cylinder(40, 15).union(cq.Workplane().sphere(15).translate((0, 0, 20)))
    return tilted(body, (23, 31, 11))


def sphere() -> cq.Workplane:
    return cq.Workplane().sphere(15)


def filleted_box() -> cq.Workplane:
    return tilted(cq.Workplane().box(40, 30, 20).edges().fillet(5), (23, 31, 11))


def torus() -> cq.Workplane:
    return tilted(cq.Workplane().add(cq.Solid.makeTorus(20, 6)), (23, 31, 11))


@pytest.mark.parametrize(
    "make, resolution, face_share",
    [
        (domed_cylinder, 192, 0.01),
        (domed_cylinder, 189, 0.01),
        (sphere, 96, 0.01),
        (filleted_box, 160, 0.01),
        (torus, 192, 0.02),  # curved both ways everywhere, half of it a saddle
    ],
    ids=[
        "domed cylinder at 192",
        "domed cylinder at 189",
        "sphere at 96",
        "filleted box at 160",
        "torus at 192",
    ],
)
def test_curved_part_is_within_one_and_a_half_pitch(
    make, resolution: int, face_share: float
) -> None:
    # The curved target at pitches (the B-rep box's longest side over the
    # resolution) where it once failed: 1.55, 1.67 and 1.55 pitch before the sag check
    # dropped the planes cut far beyond their regions (at 192, a 15-surfel segment's
    # plane ran 29 pitches over the dome's top, 2 voxels inside it); the filleted box's
    # and the torus's vertices stood 1.83 and 1.57 pitch out (where planes of the curved
    # faces met beyond the surface) before the chamfers.
    part = make()
    box = part.val().BoundingBox()
    pitch = max(box.xlen, box.ylen, box.zlen) / resolution
    result = facetize.simplify(part, pitch=pitch, progress=False)
    checked = ocp.shape_report(result.shape)
    assert checked["valid"] and checked["closed"]
    assert len(result.facets.solids()) == 1
    # Far fewer faces than DGtal's greedy segmentation's planes (2.2 % of the surfels
    # on the 22-face part, and no B-rep).
    assert checked["faces"] < face_share * result.report["surfels"]
    assert metrics.hausdorff(part, result.shape, samples=4000) <= 1.5 * pitch
    # Chamfer faces are the facet stage's own planes, not the voxels' box's.
    extra = int((result.facets.segments == facet.EXTRA_PLANE).sum())
    assert (result.report["extra_faces"], result.report["box_faces"]) == (extra, 0)
    if make is filleted_box:
        assert extra > 0
    volume = part.val().Volume()
    assert abs(checked["volume"] - volume) <= 0.015 * volume


def test_a_face_inside_the_voxels_sags_and_one_beyond_them_does_not() -> None:
    from facetize.facet import _sagging_points

    def _sagging_faces(model: FacetModel, segmentation) -> np.ndarray:
        return _sagging_points(model, segmentation)[1]

    cube = cq.Workplane("XY").box(10, 10, 10, centered=False)
    segmentation = facetize.simplify(cube, pitch=0.5, progress=False).segmentation
    assert len(_sagging_faces(cuboid_facets([0, 0, 0], [10, 10, 10]), segmentation)) == 0
    # The top 3 units (6 voxels) below the voxels' top: every lattice point of the top
    # face more than a voxel from the side walls' surfel centres cuts through set voxels.
    lowered = cuboid_facets([0, 0, 0], [10, 10, 7])
    sagging = _sagging_faces(lowered, segmentation)
    points, face = lowered.lattice_points(0.5)
    top = points[face == 5]
    away = (np.minimum(top[:, :2], 10 - top[:, :2]) > 0.5 + 1e-9).all(axis=1)
    assert set(sagging.tolist()) == {5}
    assert len(sagging) == away.sum() > 200
    # Above the voxels instead: unset voxels around it, a face reaching past the voxels
    # (a sharp edge the voxels round off), which is not a sag.
    assert len(_sagging_faces(cuboid_facets([0, 0, 0], [10, 10, 13]), segmentation)) == 0


@pytest.mark.parametrize("part", ["sphere", "cube"])
def test_only_faces_leaving_their_regions_have_points_beyond_them(part: str) -> None:
    # The sag check looks only at the faces `_leaving_regions` returns: every face with a
    # lattice point outside its plane's region must be one of them.
    import facetize.facet as facet
    from facetize.regularise import share_planes

    if part == "sphere":
        shape = sphere()
    else:
        shape = tilted(cq.Workplane().box(9, 7, 5), (20.0, 30.0, 40.0))
    box = shape.val().BoundingBox()
    pitch = max(box.xlen, box.ylen, box.zlen) / 96
    result = facetize.simplify(shape, pitch=pitch, progress=False)
    segmentation, model = result.segmentation, result.facets
    _, shift = facet.padded_grid(segmentation)
    # The regions the planes were cut with, as build_facets has them.
    regions = facet._face_regions(
        model, share_planes(segmentation), facet.padded_regions(segmentation, shift)
    )
    points, face = model.lattice_points(segmentation.surfels.grid.pitch / 2)
    beyond = facet._beyond_regions(points, face, segmentation, regions, shift)
    leaving = facet._leaving_regions(model, segmentation, regions, shift)
    assert set(beyond.tolist()) <= set(leaving.tolist())
    if part == "sphere":
        assert len(beyond) > 0  # faces reaching beyond their regions exist there
    else:
        assert len(leaving) == 0  # a planar part's faces stay in their segments' boxes


def test_lattice_points_cover_each_face_at_the_spacing() -> None:
    model = cuboid_facets([0, 0, 0], [4, 6, 10])
    points, face = model.lattice_points(0.5)
    areas = [4 * 6, 4 * 6, 4 * 10, 4 * 10, 6 * 10, 6 * 10]  # z faces, y faces, x faces
    for index in range(6):
        on = points[face == index]
        assert len(on) == areas[[4, 5, 2, 3, 0, 1][index]] / 0.25
        plane = model.planes[index]
        assert np.abs(on @ plane[:3] + plane[3]).max() < 1e-9
        assert (on >= -1e-9).all() and (on <= [4 + 1e-9, 6 + 1e-9, 10 + 1e-9]).all()


def test_a_sag_rebuild_is_kept_only_with_the_same_topology(monkeypatch) -> None:
    import facetize.facet as facet

    cube = cq.Workplane("XY").box(10, 10, 10, centered=False)
    segmentation = facetize.simplify(cube, pitch=0.5, progress=False).segmentation
    # Every sagging point counts, wherever its plane's region is (that filter aside).
    monkeypatch.setattr(facet, "_leaving_regions", lambda model, *_: np.arange(len(model)))
    monkeypatch.setattr(facet, "_beyond_regions", lambda points, face, *_: face)
    lowered = cuboid_facets([0, 0, 0], [10, 10, 7])  # its top face sags
    exact = cuboid_facets([0, 0, 0], [10, 10, 10])
    inner = cuboid_facets([0.2, 0.2, 0.2], [0.5, 0.5, 0.5])  # by a wall: nothing far
    cavity = FacetModel(
        np.vstack([exact.vertices, inner.vertices]),
        list(exact.faces) + [[loop[::-1] + 8 for loop in face] for face in inner.faces],
        np.vstack([exact.planes, -inner.planes]),
        np.concatenate([exact.segments, exact.segments]),
    )
    assert len(cavity.shells()) == 2
    roots = np.arange(6)
    group = np.arange(len(segmentation))

    def rebuilt(again: FacetModel):
        regions = (facet.segment_regions(segmentation), np.zeros(3, dtype=np.int64))
        model, _ = facet._without_sags(
            segmentation, group, roots, regions, lowered, lambda _: again
        )
        return model

    # Fewer sagging points and no far vertex either way; a second shell is refused.
    assert rebuilt(exact) is exact
    assert rebuilt(cavity) is lowered


@pytest.mark.parametrize("name", ["three boxes", "ledged boxes"])
def test_the_speck_at_a_ledges_end_gets_its_plane(name: str, monkeypatch) -> None:
    from facetize.brep import to_shape

    part = PARTS[name]()
    result = facetize.simplify(part, resolution=192, progress=False)
    segmentation, pitch = result.segmentation, result.report["pitch"]
    # Some segment under `MIN_SEGMENT_SIZE` surfels has a face of its own.
    small = segmentation.sizes[result.facets.segments[result.facets.segments >= 0]]
    assert (small < facet.MIN_SEGMENT_SIZE).any()
    # Without the speck repair the ledge is cut off.
    monkeypatch.setattr(facet, "SPECK_REPAIR_PLANES", 0)
    cut = facet.build_facets(segmentation)
    assert len(facet._sagging_points(cut, segmentation)[0]) > 0
    assert metrics.hausdorff(part, to_shape(cut), samples=2000) > 1.5 * pitch
