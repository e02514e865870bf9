"""Facet stage: `Segmentation` -> a watertight planar `FacetModel` (arrangement route)."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import _core
from .cavity_walls import cavity_wall, hollow_voxels, joined
from .chamfer import CHAMFER_GAP, chamfer_planes, far_vertices, vertex_gaps
from .errors import FacetizeWarning, InputError
from .regularise import (
    MIN_SEGMENT_SIZE,
    grouped,
    join_small_groups,
    regularise_planes,
    share_planes,
)
from .shells import match_shells, shell_components, unmatched_components
from .surface import (
    near_surfels,
    nearest_surfels,
    solid_components,
    surface_components,
    surfels_near,
)
from .types import (
    DIRECTIONS,
    FacetModel,
    Segmentation,
    Surfels,
    VoxelGrid,
    area_vector,
    inside_loops,
    model_planes,
    outer_area_vectors,
    plane_basis,
)

#: How far (in voxels) beyond its segment's box a segment's plane cuts the cells.
REGION_MARGIN = 4

#: Empty voxel layers the facet stage keeps around the set voxels (see `padded_grid`).
FACET_MARGIN = 3


def segment_regions(segmentation: Segmentation, margin: int = REGION_MARGIN) -> np.ndarray:
    """Return each segment's box, widened by `margin` voxels, in doubled grid coordinates.

    Parameters
    ----------
    segmentation : Segmentation
        The segments.
    margin : int
        Voxels added on every side.

    Returns
    -------
    (s, 6) int64
        ``[x0, y0, z0, x1, y1, z1]`` per segment: the voxels on both sides of its surfels.
    """
    surfels = segmentation.surfels
    # Every segment has surfels: reduce each segment's run of the label-sorted voxels.
    order, starts = grouped(segmentation.labels.astype(np.int64), len(segmentation))
    inner = surfels.voxel[order].astype(np.int64)
    outer = inner + DIRECTIONS[surfels.direction[order]]
    lo = np.minimum(
        np.minimum.reduceat(inner, starts[:-1]), np.minimum.reduceat(outer, starts[:-1])
    )
    hi = np.maximum(
        np.maximum.reduceat(inner, starts[:-1]), np.maximum.reduceat(outer, starts[:-1])
    )
    return np.hstack([2 * (lo - margin), 2 * (hi + 1 + margin)])


def padded_regions(
    segmentation: Segmentation, shift: np.ndarray, margin: int = REGION_MARGIN
) -> np.ndarray:
    """Return `segment_regions` in the padded grid's doubled coordinates.

    `shift` is `padded_grid`'s: the boxes each plane cuts the padded grid's cells within.
    """
    return segment_regions(segmentation, margin) + 2 * np.tile(shift, 2)


def supported_groups(
    segmentation: Segmentation, group: np.ndarray, keep: np.ndarray | None = None
) -> np.ndarray:
    """Return the first segments of the groups whose planes the facet stage uses.

    A group of fewer than `MIN_SEGMENT_SIZE` surfels in all is a speck that no plane
    near it explains (on a scan: noise); its plane would cut cells far beyond it at an
    arbitrary angle, so it is left out and the cells around it are labelled by their
    voxel centres like any other. When every group is a speck (a part of a few voxels)
    all are used.

    Parameters
    ----------
    segmentation : Segmentation
        The segments.
    group : (s,) int64
        First segment of each segment's group (:func:`~facetize.regularise.share_planes`).
    keep : (k,) int64, optional
        Groups used whatever their size.

    Returns
    -------
    (r,) int64
        The first segments of the groups used, increasing.
    """
    roots = np.flatnonzero(group == np.arange(len(group)))
    sizes = np.bincount(group, weights=segmentation.sizes, minlength=len(group))[roots]
    wanted = sizes >= MIN_SEGMENT_SIZE
    if keep is not None:
        wanted |= np.isin(roots, keep)
    kept = roots[wanted]
    return kept if len(kept) else roots


def padded_grid(segmentation: Segmentation) -> tuple[VoxelGrid, np.ndarray]:
    """Return the segmentation's grid with `FACET_MARGIN` empty layers around its voxels.

    A shared plane passes up to the sharing tolerance outside a segment's surfels; where
    the voxels come within a layer of the grid's box (a volume file cut close to the
    part) it could leave the box, and the cells beyond it would have no side there.

    Parameters
    ----------
    segmentation : Segmentation
        The segments and their grid.

    Returns
    -------
    grid : VoxelGrid
        The grid itself when it has the layers, else a padded copy.
    shift : (3,) int64
        Voxels added before index 0 on each axis (a grid index ``i`` becomes
        ``i + shift``).
    """
    grid = segmentation.surfels.grid
    voxels = segmentation.surfels.voxel
    shape = np.asarray(grid.shape, dtype=np.int64)
    before = np.maximum(0, FACET_MARGIN - voxels.min(axis=0).astype(np.int64))
    after = np.maximum(0, FACET_MARGIN - (shape - 1 - voxels.max(axis=0).astype(np.int64)))
    if not (before.any() or after.any()):
        return grid, np.zeros(3, dtype=np.int64)
    return grid.padded(before, after), before


def voxel_box_rows(voxels: np.ndarray) -> np.ndarray:
    """Return the six planes of the box of `voxels` (doubled grid coordinates, outward).

    Parameters
    ----------
    voxels : (n, 3) int64
        Voxel indices (the surfels' inner voxels reach every side of the set's box).

    Returns
    -------
    (6, 4) int64
        ``normal . X + offset == 0`` on the box's sides, normals outward.
    """
    lo, hi = voxels.min(axis=0), voxels.max(axis=0) + 1
    rows = []
    for axis in range(3):
        normal = np.zeros(3, dtype=np.int64)
        normal[axis] = 1
        rows.append([*(-normal), 2 * lo[axis]])
        rows.append([*normal, -2 * hi[axis]])
    return np.array(rows, dtype=np.int64)


def group_regions(regions: np.ndarray, group: np.ndarray, roots: np.ndarray) -> np.ndarray:
    """Return the box of each group of segments sharing a plane (the union of theirs).

    Parameters
    ----------
    regions : (s, 6) int64
        Box of each segment, as :func:`segment_regions`.
    group : (s,) int64
        First segment of each segment's group (:func:`~facetize.regularise.share_planes`).
    roots : (r,) int64
        The first segments of the groups wanted, increasing (others are left out).

    Returns
    -------
    (r, 6) int64
        One box per group, in the order of `roots`.
    """
    member = np.isin(group, roots)
    index = np.searchsorted(roots, group[member])
    lo = np.full((len(roots), 3), np.iinfo(np.int64).max, dtype=np.int64)
    hi = np.full((len(roots), 3), np.iinfo(np.int64).min, dtype=np.int64)
    np.minimum.at(lo, index, regions[member, :3])
    np.maximum.at(hi, index, regions[member, 3:])
    return np.ascontiguousarray(np.hstack([lo, hi]))


def build_facets(
    segmentation: Segmentation,
    *,
    margin: int | None = REGION_MARGIN,
    max_cells: int | None = None,
    keep_topology: bool = True,
    spike_repair: bool = True,
) -> FacetModel:
    """Build the watertight planar solid bounded by the segments' planes.

    The grid box is cut by the segment planes into convex cells (exactly, in integer
    arithmetic), each plane cutting only the cells within `margin` voxels of its segment's
    box; each cell is labelled inside or outside by the voxel centres it holds, and the
    faces between inside and outside cells, merged per plane, are the facets.

    Parameters
    ----------
    segmentation : Segmentation
        The segments and their fitted planes.
    margin : int or None
        How far beyond its segment's box each plane cuts, in voxels; ``None`` cuts the
        whole box by every plane (the full arrangement, at most 64 planes).
    max_cells : int, optional
        Largest number of cells of the local complex (default 4 000 000, about 7 GB at
        most on a detailed scan); beyond it a `ResourceError`.
    keep_topology : bool
        Where the labels give the solid another genus than the voxel surface's (a sliver
        bridging a slot thinner than the planes can follow, a hole through a thin wall),
        flip the cells that change it, least clearly labelled first, while that brings
        the genus closer without adding shells, non-manifold edges or pinches. Then join
        back the solids the labels cut off (a limb a voxel or two thick whose cells hold
        its voxels as a minority) by paths of cells holding set voxel centres, while the
        solids outnumber the voxels' bodies. Last, flip small cells beside sliver faces
        (under four voxel faces, where several planes meet near one point) when no voxel
        centre in them objects, the faces get fewer and the topology stays.
    spike_repair : bool
        Where a vertex lies far from every surfel centre, give the segments around it their
        own planes back and build again (kept when it has fewer such vertices); then drop
        the planes of faces sagging into the voxels beyond their regions, give the specks
        near faces sagging deeper anywhere their planes (`_with_specks_near_sags`), the
        segments near surfels far from every face theirs (`_covering_surfels`) and the
        pieces of a narrow face one refitted plane (`_with_joined_pieces`, all three on
        models of at most `SPECK_REPAIR_PLANES` planes), and cut the vertices still standing
        out off with chamfer planes while giving the cavities no shell stands for the
        planes of their voxels (`_with_extra_planes`), each kept when it does better;
        last, give each cavity still lost its voxel wall as a shell where that fits
        (`_with_cavity_walls`).

    Returns
    -------
    FacetModel
        One polygon (with holes) per connected planar region, in model units.

    Raises
    ------
    ResourceError
        When the cells would be too many (more than `max_cells`, or more than 64 planes
        without `margin`).
    """
    grid, shift = padded_grid(segmentation)
    boxes = None if margin is None else padded_regions(segmentation, shift, margin)
    group = share_planes(segmentation)
    roots = supported_groups(segmentation, group)
    genus = voxel_genus(segmentation.surfels) if keep_topology else None

    model = _facets_of(segmentation, group, roots, grid, shift, boxes, max_cells, genus)
    if not spike_repair:
        return model
    # A repair is refused where its planes need the voxels' box to enclose the solid and
    # the first build's did not (`build_closed`): the box's faces are the fallback for
    # thick planes swallowing a thin side, not for a repair's changed regions (on the
    # lobster, a repair's regions left an inside cell open and its box faces joined the
    # limbs into one solid).
    closed_by_box = bool((model.segments == BOX_PLANE).any())

    def build_with(
        planes: Segmentation, grouping: np.ndarray, kept: np.ndarray, extra: tuple | None = None
    ) -> FacetModel | None:
        return _facets_of(
            planes, grouping, kept, grid, shift, boxes, max_cells, genus, extra, closed_by_box
        )

    # Where shared planes or left-out specks meet at a spike far from the surface, give
    # the segments around it their own planes back and build again.
    far = _far_vertices(model, segmentation)
    if len(far):
        group_again, keep = _ungrouped_near(segmentation, group, model, far)
        roots_again = supported_groups(segmentation, group_again, keep)
        again = build_with(segmentation, group_again, roots_again)
        if again is not None and len(_far_vertices(again, segmentation)) < len(far):
            model, group, roots = again, group_again, roots_again

    def build_grouped(grouping: np.ndarray, kept: np.ndarray) -> FacetModel | None:
        return build_with(segmentation, grouping, kept)

    def build(kept: np.ndarray, extra: tuple | None = None) -> FacetModel | None:
        return build_with(segmentation, group, kept, extra)

    model, roots = _without_sags(segmentation, group, roots, (boxes, shift), model, build)
    if len(roots) <= SPECK_REPAIR_PLANES:
        model, roots = _with_specks_near_sags(segmentation, group, roots, model, build)
        model, group, roots = _covering_surfels(segmentation, group, roots, model, build_grouped)
        model, group, roots, segmentation = _with_joined_pieces(
            segmentation, group, roots, model, build_with
        )
    if boxes is None:
        return model
    model, standing = _with_extra_planes(
        segmentation, shift, model, lambda extra: build(roots, extra)
    )
    return _with_cavity_walls(segmentation, model, standing)


#: A model of at most this many planes gets the speck repair (`_with_specks_near_sags`:
#: it checks a lattice on every face: 0.04 s on the 20-face part at 256, 276 000 surfels).
SPECK_REPAIR_PLANES = 128

#: Specks within this many voxels of a point sagging into the voxels get their planes in
#: the speck repair.
SAG_SPECK_RADIUS = 3.0

#: The speck repair looks at the points sagging this many voxels deeper than the sag
#: check's `SAG_GAP` (a lost ledge's face runs 1.7-1.8 voxels from every surfel centre; a
#: single point at the threshold on a bracket was not worth two more faces).
SPECK_SAG_DEPTH = 0.25


def _with_specks_near_sags(
    segmentation: Segmentation,
    group: np.ndarray,
    roots: np.ndarray,
    model: FacetModel,
    build: Callable[[np.ndarray], FacetModel | None],
) -> tuple[FacetModel, np.ndarray]:
    """Give the specks near faces that sag into the voxels their planes; build again.

    A ledge a voxel or two thick whose end is a face of a few surfels loses that
    speck's plane (`supported_groups` leaves groups under `MIN_SEGMENT_SIZE` out): the
    cell along the ledge then reaches past its end, where it is outside, and the ledge
    is cut off by the plane it stands on, whose face runs through set voxels up to 2
    voxels from every surfel (`_sagging_points`, over every face). Specks with a surfel
    within `SAG_SPECK_RADIUS` voxels of such a point (at least `SPECK_SAG_DEPTH` deeper
    than the sag check's threshold) are used too; the build is kept when it has fewer
    such points, no more far vertices and the same shells and genus. Returns the model
    kept and its groups' roots.
    """
    points, _ = _sagging_points(model, segmentation, depth=SPECK_SAG_DEPTH)
    if len(points) == 0:
        return model, roots
    specks = np.setdiff1d(group[_segments_near(segmentation, points, SAG_SPECK_RADIUS)], roots)
    if len(specks) == 0:
        return model, roots
    kept = np.union1d(roots, specks)
    again = build(kept)
    if again is None:
        return model, roots
    sags_again = len(_sagging_points(again, segmentation, depth=SPECK_SAG_DEPTH)[0])
    if not _repair_kept(again, sags_again, model, len(points), segmentation):
        return model, roots
    return again, kept


#: A surfel centre farther than this (voxels, beyond the half-thickness) from every face is
#: uncovered: the model misses a feature there. The input passes within half a voxel of
#: every surfel centre, so with naive planes an uncovered surfel may stand for a point of
#: the input 1.75 voxels out; a box's corner poking two voxels out of another box's face
#: left 16 (its three small faces' segments were specks or shared wrong planes).
UNCOVERED_GAP = 0.75


def _uncovered_surfels(
    model: FacetModel, segmentation: Segmentation, group: np.ndarray
) -> np.ndarray:
    """Return the surfels farther than `UNCOVERED_GAP` + t / 2 voxels from every face.

    Exact distances to the faces' polygons. Most surfels lie over a face of their own
    group's plane (`group`) near enough, which settles them at one polygon test; the
    rest are measured to every face whose box, grown by the gap, holds them.
    """
    surfels = segmentation.surfels
    if len(model) == 0 or len(surfels) == 0:
        return np.zeros(0, dtype=np.int64)
    p, q = segmentation.thickness
    limit = (UNCOVERED_GAP + p / q / 2.0) * surfels.grid.pitch
    centres = surfels.centres()
    order, starts = grouped(group[segmentation.labels], len(group))
    covered = np.zeros(len(surfels), dtype=bool)
    for f, root in enumerate(model.segments):
        if root < 0:
            continue
        own = order[starts[root] : starts[root + 1]]
        own = own[~covered[own]]
        gaps, inside = _plane_gaps(model, f, centres[own])
        covered[own[inside & (np.abs(gaps) <= limit)]] = True
    rest = np.flatnonzero(~covered)
    nearest = np.full(len(rest), np.inf)
    low, high = model.face_boxes
    for f in range(len(model)):
        boxed = np.flatnonzero(
            ((centres[rest] >= low[f] - limit) & (centres[rest] <= high[f] + limit)).all(axis=1)
        )
        # In chunks: a point costs a row of the face's edges in `_face_distances`.
        for start in range(0, len(boxed), DISTANCE_CHUNK):
            chunk = boxed[start : start + DISTANCE_CHUNK]
            distances = _face_distances(model, f, centres[rest[chunk]])
            nearest[chunk] = np.minimum(nearest[chunk], distances)
    return rest[nearest > limit]


#: Points measured to a face at once by `_uncovered_surfels`.
DISTANCE_CHUNK = 4096


def _plane_gaps(model: FacetModel, f: int, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the signed distances of `points` to face `f`'s plane and which lie over it."""
    gaps, flat, loops = _in_plane(model, f, points)
    return gaps, inside_loops(flat, loops)


def _in_plane(
    model: FacetModel, f: int, points: np.ndarray
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Return `points`' signed distances to face `f`'s plane, and them and its loops in 2D.

    The 2D coordinates are those of the plane's `plane_basis`.
    """
    plane = model.planes[f]
    frame = plane_basis(plane[:3])
    loops = [model.vertices[loop] @ frame.T for loop in model.faces[f]]
    return points @ plane[:3] + plane[3], points @ frame.T, loops


def _face_distances(model: FacetModel, f: int, points: np.ndarray) -> np.ndarray:
    """Return the exact distance of each of `points` to face `f` (its polygon with holes)."""
    gaps, flat, loops = _in_plane(model, f, points)
    across = np.full(len(points), np.inf)
    for a in loops:
        b = np.roll(a, -1, axis=0)
        edge = b - a
        t = ((flat[:, None, :] - a) * edge).sum(axis=2) / (edge * edge).sum(axis=1)
        foot = a + np.clip(t, 0.0, 1.0)[:, :, None] * edge
        across = np.minimum(across, np.linalg.norm(flat[:, None, :] - foot, axis=2).min(axis=1))
    across[inside_loops(flat, loops)] = 0.0
    return np.hypot(gaps, across)


def _covering_surfels(
    segmentation: Segmentation,
    group: np.ndarray,
    roots: np.ndarray,
    model: FacetModel,
    build: Callable[[np.ndarray, np.ndarray], FacetModel | None],
) -> tuple[FacetModel, np.ndarray, np.ndarray]:
    """Give the segments near uncovered surfels their own planes; build again.

    A small feature (a box's corner poking a voxel or two out of another's face) whose
    faces' segments are specks, or share the plane of a larger segment they only nearly
    fit, has no cell of its own: the face below runs across it and its surfels are left
    uncovered (`_uncovered_surfels`). Every segment with a surfel within
    `REPAIR_RADIUS` voxels of one takes its own plane, specks included with naive
    planes (`build` takes the grouping and the roots); the build is kept when it leaves
    fewer uncovered surfels, no more far vertices and the same shells and genus. Thick
    planes are for noisy input, whose specks are the noise's: their planes took a
    noisy union of boxes from 26 faces to 62 for 23 planar ones. Returns the model, the
    grouping and the roots kept.
    """
    uncovered = _uncovered_surfels(model, segmentation, group)
    if len(uncovered) == 0:
        return model, group, roots
    p, q = segmentation.thickness
    # Thick planes are for noisy input, whose specks are the noise's.
    split, near = _own_planes_near(
        segmentation, group, segmentation.surfels.centres()[uncovered], specks=p <= q
    )
    kept = supported_groups(segmentation, split, near)
    again = build(split, kept)
    if again is None:
        return model, group, roots
    left = len(_uncovered_surfels(again, segmentation, split))
    if not _repair_kept(again, left, model, len(uncovered), segmentation):
        return model, group, roots
    return again, split, kept


def _with_joined_pieces(
    segmentation: Segmentation,
    group: np.ndarray,
    roots: np.ndarray,
    model: FacetModel,
    build: Callable[[Segmentation, np.ndarray, np.ndarray], FacetModel | None],
) -> tuple[FacetModel, np.ndarray, np.ndarray, Segmentation]:
    """Join the small pieces of a narrow face under one refitted plane; build again.

    `join_small_groups` gives the groups and their planes (`build` takes both and the
    roots); the build is kept when it has fewer faces and no more sagging points, far
    vertices or uncovered surfels, with the same shells and genus: a refitted plane cuts
    every cell of its group's region, and on a fillet such a plane left a slit 3
    pitches deep. Returns the model, the groups, the roots and the segmentation (with
    the refitted planes) kept.
    """
    joined, refitted = join_small_groups(segmentation, group)
    if np.array_equal(joined, group):
        return model, group, roots, segmentation
    kept = np.unique(joined[roots])
    again = build(refitted, joined, kept)
    if (
        again is None
        or len(again) >= len(model)
        or _shells_and_genus(again) != _shells_and_genus(model)
    ):
        return model, group, roots, segmentation
    worse = (
        len(_sagging_points(again, refitted)[0]) > len(_sagging_points(model, segmentation)[0])
        or len(_far_vertices(again, refitted)) > len(_far_vertices(model, segmentation))
        or len(_uncovered_surfels(again, refitted, joined))
        > len(_uncovered_surfels(model, segmentation, group))
    )
    if worse:
        return model, group, roots, segmentation
    return again, joined, kept, refitted


def voxel_genus(surface: Surfels) -> int:
    """Return the genus of the voxel surface, summed over its components.

    Components enclosing fewer than `~facetize.surface.SPECK_VOXELS` voxels are left
    out, as the topology report leaves them out (`~facetize.surface.solid_components`).

    Parameters
    ----------
    surface : Surfels
        The digital surface.

    Returns
    -------
    int
        The total genus the facet stage keeps.
    """
    return sum(c.genus for c in solid_components(surface))


#: A vertex farther than this (voxels, beyond the half-thickness) from every surfel centre
#: is a spike the facet stage tries to repair.
FAR_VERTEX = 1.0

#: Specks within this many voxels of a spike get their planes back in the repair.
REPAIR_RADIUS = 3.0


def _far_vertices(model: FacetModel, segmentation: Segmentation) -> np.ndarray:
    """Return the vertices farther than `FAR_VERTEX` + t / 2 voxels from every surfel."""
    return far_vertices(model, segmentation, FAR_VERTEX)


#: Spacing, in voxels, of the lattice of points on every face that the sag check tests.
SAG_SPACING = 1.0

#: A lattice point farther than this (voxels, beyond the half-thickness) from every
#: surfel centre may sag. The input surface passes within half a voxel of every surfel
#: centre, so with naive planes a point within 1 voxel of one is within the segmentation
#: issue's 1.5 voxels of the input. Tighter than `FAR_VERTEX`, since only points beyond
#: their plane's region count (`_beyond_regions`): DGtal's bust and bunny have 18 and 49
#: (their rebuilds, with more, are refused).
SAG_GAP = 0.5

#: Most rounds of the sag repair (each drops planes and builds again).
SAG_ROUNDS = 3


def _sagging_points(
    model: FacetModel,
    segmentation: Segmentation,
    faces: np.ndarray | None = None,
    depth: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Return the lattice points of `model`'s faces that sag into the voxels, and their faces.

    A point of a face farther than `SAG_GAP` + t / 2 (+ `depth`) voxels from every
    surfel centre has no voxel boundary near it: the voxels around it are all set or all
    unset. All set, the face cuts through the part's voxels, which none of the part's
    surfaces explains. All unset is not a sag: a face reaching past the voxels to a
    sharp edge thinner than a voxel, as the part has it. Only the faces `faces` (default all) are
    looked at.
    """
    if len(model) == 0:
        return np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
    p, q = segmentation.thickness
    grid = segmentation.surfels.grid
    points, face = model.lattice_points(SAG_SPACING * grid.pitch, faces)
    # The voxel test first: it is a bit lookup, and halves the surfel-centre queries.
    sets = grid.is_set(np.floor((points - grid.origin) / grid.pitch).astype(np.int64))
    points, face = points[sets], face[sets]
    far = ~near_surfels(segmentation.surfels, points, (SAG_GAP + depth + p / q / 2.0) * grid.pitch)
    return points[far], face[far]


def _face_regions(
    model: FacetModel, group: np.ndarray, boxes: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Return the row of each face's region (-1 off the segments' planes) and the regions.

    A face's region is the union of its plane's group's `boxes` (the padded grid's
    doubled coordinates), one row of the returned (r, 6) array per plane.
    """
    segment = model.segments
    on_plane = segment >= 0
    roots = np.unique(segment[on_plane])
    row = np.full(len(model), -1, dtype=np.int64)
    row[on_plane] = np.searchsorted(roots, segment[on_plane])
    return row, group_regions(boxes, group, roots)


def _outside(
    points: np.ndarray,
    of: np.ndarray,
    regions: tuple[np.ndarray, np.ndarray],
    segmentation: Segmentation,
    shift: np.ndarray,
    border: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Return which `points` (on faces `of`) lie outside their face's region.

    `regions` is `_face_regions`; points of faces off the segments' planes are left out
    (the first array returned: the points' indices kept), the rest tested against their
    region shrunk by `border` (doubled grid units; points in a border count as outside).
    """
    row, boxes = regions
    kept = np.flatnonzero(row[of] >= 0)
    doubled = segmentation.surfels.grid.to_doubled(points[kept]) + 2 * shift
    box = boxes[row[of[kept]]]
    out = (doubled < box[:, :3] + border) | (doubled > box[:, 3:] - border)
    return kept, out.any(axis=1)


#: A face within this (doubled grid units) of its region's border counts as leaving it.
REGION_BORDER = 1e-6


def _leaving_regions(
    model: FacetModel,
    segmentation: Segmentation,
    regions: tuple[np.ndarray, np.ndarray],
    shift: np.ndarray,
) -> np.ndarray:
    """Return the faces with a vertex outside (or on the border of) their plane's region.

    A region is a box, so a face whose vertices are all inside it lies inside it: only
    the faces returned can have a point `_beyond_regions` (on a planar part, none).
    `regions` is `_face_regions`.
    """
    edges = model.edges
    corners = model.vertices[edges.start]
    kept, out = _outside(corners, edges.face, regions, segmentation, shift, REGION_BORDER)
    return np.unique(edges.face[kept][out])


def _beyond_regions(
    points: np.ndarray,
    face: np.ndarray,
    segmentation: Segmentation,
    regions: tuple[np.ndarray, np.ndarray],
    shift: np.ndarray,
) -> np.ndarray:
    """Return the faces of the `points` (on faces `face`) outside their plane's region.

    A plane cuts every cell its region (`regions`: `_face_regions`, in the padded grid's
    doubled coordinates: voxel ``i`` there is ``i - shift`` in the segmentation's grid)
    meets, however far the cell reaches: a face beyond the region lies on a plane cut
    through a large cell far from its segments, where nothing holds it to the surface.
    """
    kept, out = _outside(points, face, regions, segmentation, shift)
    return face[kept][out]


def _without_sags(
    segmentation: Segmentation,
    group: np.ndarray,
    roots: np.ndarray,
    regions: tuple[np.ndarray | None, np.ndarray],
    model: FacetModel,
    build: Callable[[np.ndarray], FacetModel | None],
) -> tuple[FacetModel, np.ndarray]:
    """Drop the planes of faces that sag into the voxels beyond their regions; build again.

    Such a face (`_sagging_points` on the faces `_leaving_regions`, then
    `_beyond_regions`, with `regions`: the segments' boxes and the padding shift the
    planes were cut with) lies on the plane of a group that is the boundary somewhere
    else, cutting through a cell that the voxel centres on its other side outvoted;
    without that plane the cells there are labelled among the planes of the surfels
    around them. A round is kept when it leaves fewer sagging points, no more far
    vertices and the same shells and genus (a dropped plane must not open a tunnel or
    seal a cavity off); at most `SAG_ROUNDS` rounds.
    """
    boxes, shift = regions

    def sagging_faces(model: FacetModel) -> np.ndarray:
        if boxes is None:  # the full arrangement: every plane's region is the whole box
            return np.zeros(0, dtype=np.int64)
        faces_regions = _face_regions(model, group, boxes)
        faces = _leaving_regions(model, segmentation, faces_regions, shift)
        points, face = _sagging_points(model, segmentation, faces)
        return _beyond_regions(points, face, segmentation, faces_regions, shift)

    sagging = sagging_faces(model)
    for _ in range(SAG_ROUNDS):
        if len(sagging) == 0:
            break
        dropped = np.unique(model.segments[sagging])
        kept = roots[~np.isin(roots, dropped)]
        if len(kept) in (0, len(roots)):
            break
        again = build(kept)
        if again is None:
            break
        sagging_again = sagging_faces(again)
        if not _repair_kept(again, len(sagging_again), model, len(sagging), segmentation):
            break
        model, roots, sagging = again, kept, sagging_again
    return model, roots


def _repair_kept(
    again: FacetModel, sags_again: int, model: FacetModel, sags: int, segmentation: Segmentation
) -> bool:
    """Whether a repair keeps the rebuilt model `again` over `model`.

    It must have fewer of the points the repair mends (sagging points, uncovered
    surfels: `sags_again` against `sags`), no more far vertices and the same shells and
    genus (a changed plane must not open a tunnel or seal a cavity off).
    """
    return (
        sags_again < sags
        and len(_far_vertices(again, segmentation)) <= len(_far_vertices(model, segmentation))
        and _shells_and_genus(again) == _shells_and_genus(model)
    )


#: The segment of the faces on a chamfer's or a lost cavity's plane (off the segments).
EXTRA_PLANE = -2

#: The segment of the faces on a plane of the voxels' box (`build_closed`).
BOX_PLANE = -1

#: Voxels beyond a lost cavity's box within which the box's planes cut.
CAVITY_REACH = 2


def cavity_planes(
    segmentation: Segmentation, labels: np.ndarray, cavities: list[int], shift: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Return the voxel-boundary planes across the box of each of `cavities`, and regions.

    The six planes of the box of the cavity's (unset) voxels cut within `CAVITY_REACH`
    voxels of it; the planes between its voxel layers cut within the box, so that the
    cells there are the voxels' own wherever no other plane crosses them and an irregular
    cavity (a staircase of voxels filling a third of its box) is labelled voxel by voxel.

    Parameters
    ----------
    segmentation : Segmentation
        The segments and their surfels.
    labels : (n,) int
        Per surfel its component of the voxel surface (`surface_components`).
    cavities : list of int
        Components that are cavity walls.
    shift : (3,) int64
        The padded grid's shift.

    Returns
    -------
    rows : (k, 4) int64
        The planes, in the segmentation's doubled grid coordinates, the box's first
        (`voxel_box_rows`).
    regions : (k, 6) int64
        Per plane the box it cuts within, in the padded grid's doubled coordinates.
    """
    surfels = segmentation.surfels
    rows, regions = [np.zeros((0, 4), dtype=np.int64)], [np.zeros((0, 6), dtype=np.int64)]
    for cavity in cavities:
        hollow = hollow_voxels(surfels, labels == cavity)
        low, high = hollow.min(axis=0), hollow.max(axis=0) + 1
        reach = np.concatenate(
            [2 * (low - CAVITY_REACH + shift), 2 * (high + CAVITY_REACH + shift)]
        )
        rows.append(voxel_box_rows(hollow))
        regions.append(np.repeat(reach[None], 6, axis=0))
        within = np.concatenate([2 * (low + shift), 2 * (high + shift)])
        for axis in range(3):
            for layer in range(low[axis] + 1, high[axis]):
                row = np.zeros(4, dtype=np.int64)
                row[axis], row[3] = 1, -2 * layer
                rows.append(row[None])
                regions.append(within[None])
    return np.vstack(rows), np.vstack(regions)


@dataclass(frozen=True)
class _Standing:
    """How a model stands against its voxels: far vertices, lost components, topology."""

    far: int
    worst: float
    lost: list[int]
    shells: int
    genus: int
    solids: int
    labels: np.ndarray
    components: list
    nearest: tuple

    @classmethod
    def of(cls, model: FacetModel, segmentation: Segmentation) -> _Standing:
        nearest = nearest_surfels(segmentation.surfels, model.vertices)
        gaps = vertex_gaps(model, segmentation, nearest)
        match = match_shells(segmentation, model, nearest[1])
        kept = [match.shells[n] for n in match.kept]
        return cls(
            int(np.count_nonzero(gaps > CHAMFER_GAP)),
            float(gaps.max(initial=0.0)),
            unmatched_components(match),
            len(match.shells),
            sum(model.shell_genera(kept)),
            sum(volume > 0 for volume in match.volumes),
            match.labels,
            match.components,
            nearest,
        )

    @property
    def lost_cavities(self) -> list[int]:
        """The lost components (`lost`) that are cavity walls."""
        return [c for c in self.lost if self.components[c].cavity]

    def improved_by(self, again: _Standing) -> bool:
        """Whether `again` has fewer far vertices or lost components and nothing worse.

        `lost` are the counted components of the voxel surface (bodies and cavities)
        that no counted shell stands for; `solids` counts the shells enclosing a
        positive volume. Better: more components found than newly lost, or as many and
        fewer far vertices. Nothing worse: no more far vertices, none farther than the
        farthest here, no body lost that a shell stood for here, no fewer solids (a
        limb merged into the body), the same genus, and no more new shells than the
        components gained (a chamfer must not seal a sliver off; a small shell of no
        component may go). A cavity may be lost for more found: a rebuild moves the
        flips of the cell labels' topology repair everywhere: on the lobster two
        9-voxel cavities went as three of 11-20 voxels came back, and one of the two
        goes with the cavities' planes alone too, none of which comes near it.
        """
        found = set(self.lost) - set(again.lost)
        newly = set(again.lost) - set(self.lost)
        gain = len(found) - len(newly)
        return (
            again.far <= self.far
            and again.worst <= self.worst
            and all(self.components[c].cavity for c in newly)
            and again.solids >= self.solids
            and gain >= 0
            and (again.far < self.far or gain > 0)
            and again.genus == self.genus
            and again.shells - self.shells <= gain
        )


def _with_extra_planes(
    segmentation: Segmentation,
    shift: np.ndarray,
    model: FacetModel,
    build: Callable[[tuple[np.ndarray, np.ndarray]], FacetModel | None],
) -> tuple[FacetModel, _Standing]:
    """Cut far vertices off by chamfers and give lost cavities their boxes' planes.

    `chamfer_planes` proposes a plane across each far convex vertex with an unset voxel
    centre between its faces (or concave one with a set centre); `cavity_planes` the
    voxel-boundary planes across the box of each cavity of the voxel surface that no
    shell stands for (a cavity a few voxels across whose walls the segments mix: the
    cells inside its box hold its unset voxel centres). The model is built again with
    them (`build` takes the extra planes and regions) and kept when
    `_Standing.improved_by` says so (a chamfer cuts every cell of its region and can
    make a vertex elsewhere). One round: a second, with the planes of the vertices
    still far, brought the curved parts' worst distance down further (the torus at
    192: 1.42 -> 1.32 pitch) for one more build (7.9 -> 13.3 s there; on scans it
    removes a few far vertices). Returns the model kept and its `_Standing`.
    """
    standing = _Standing.of(model, segmentation)
    chamfers = chamfer_planes(model, segmentation, shift, standing.nearest)
    boxes = cavity_planes(segmentation, standing.labels, standing.lost_cavities, shift)
    if len(chamfers[0]) + len(boxes[0]) == 0:
        return model, standing
    again = build((np.vstack([chamfers[0], boxes[0]]), np.vstack([chamfers[1], boxes[1]])))
    if again is None:
        return model, standing
    standing_again = _Standing.of(again, segmentation)
    if standing.improved_by(standing_again):
        return again, standing_again
    return model, standing


def _with_cavity_walls(
    segmentation: Segmentation, model: FacetModel, standing: _Standing
) -> FacetModel:
    """Give each cavity still lost its voxel wall as a shell, where the wall fits.

    `standing` is `model`'s. The wall fits inside the material, clear of every face and
    of the walls added before it (`cavity_walls.cavity_wall`): on DGtal's lobster, flat
    cavities of 8-9 voxels a voxel thick, which the planes of their boxes did not give
    back, get their shells this way; a wall that would pinch where two voxels meet
    across an edge or at a vertex is that of the cavity opened up by a voxel of
    material there. Its faces are on `EXTRA_PLANE`.
    """
    for c in standing.lost_cavities:
        wall = standing.labels == c
        genus = standing.components[c].genus
        shell = cavity_wall(model, segmentation.surfels, wall, genus, EXTRA_PLANE)
        if shell is not None:
            model = joined(model, shell)
    return model


def _shells_and_genus(model: FacetModel) -> tuple[int, int]:
    """Return the number of shells of `model` and their total genus."""
    shells = model.shells()
    return len(shells), sum(model.shell_genera(shells))


def _ungrouped_near(
    segmentation: Segmentation,
    group: np.ndarray,
    model: FacetModel,
    far: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Return `group` with the groups of the faces at `far` split, and specks to keep.

    Every segment of a group with a face at a far vertex takes its own plane again, and
    every segment with a surfel within `REPAIR_RADIUS` voxels of a far vertex is kept
    even when it is a speck.
    """
    at_far = np.zeros(len(model.vertices), dtype=bool)
    at_far[far] = True
    roots = {
        int(model.segments[f])
        for f, face in enumerate(model.faces)
        if model.segments[f] >= 0 and any(at_far[loop].any() for loop in face)
    }
    group = group.copy()
    split = np.isin(group, sorted(roots))
    group[split] = np.flatnonzero(split)
    return _own_planes_near(segmentation, group, model.vertices[far])


def _own_planes_near(
    segmentation: Segmentation, group: np.ndarray, points: np.ndarray, specks: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Give the segments near `points` their own planes: return the groups and them.

    The segments are those with a surfel within `REPAIR_RADIUS` voxels of any of
    `points` (specks among them unless not `specks`), to keep whatever their size.
    """
    near = _segments_near(segmentation, points, REPAIR_RADIUS)
    if not specks:
        near = near[segmentation.sizes[near] >= MIN_SEGMENT_SIZE]
    group = group.copy()
    group[near] = near
    return group, near


def _segments_near(segmentation: Segmentation, points: np.ndarray, radius: float) -> np.ndarray:
    """Return the segments with a surfel within `radius` voxels of any of `points`, increasing."""
    near = surfels_near(segmentation.surfels, points, radius * segmentation.surfels.grid.pitch)
    return np.unique(segmentation.labels[near].astype(np.int64))


def _facets_of(
    segmentation: Segmentation,
    group: np.ndarray,
    roots: np.ndarray,
    grid: VoxelGrid,
    shift: np.ndarray,
    boxes: np.ndarray | None,
    max_cells: int | None,
    genus: int | None = None,
    extra: tuple[np.ndarray, np.ndarray] | None = None,
    close_with_box: bool = True,
) -> FacetModel | None:
    """Build the model of the planes of the groups `roots` in the padded `grid`.

    With `genus`, the core flips cells while that brings the result's genus closer to it.
    `extra` adds planes off the segments (rows in the segmentation's doubled coordinates
    and their regions in the padded grid's, as `chamfer_planes` gives them; their faces on
    segment `EXTRA_PLANE`); it needs `boxes`. Where the planes do not enclose the solid,
    ``None`` unless `close_with_box` (`build_closed`).
    """
    rows = regularise_planes(segmentation, group, roots)
    regions = None if boxes is None else group_regions(boxes, group, roots)
    if extra is not None:
        rows = np.vstack([rows, extra[0]])
        regions = np.vstack([regions, extra[1]])
    rows[:, 3] -= 2 * rows[:, :3] @ shift  # X = X' - 2 shift in the padded grid
    box = segmentation.surfels.voxel.astype(np.int64) + shift
    closed = build_closed(grid, rows, box, regions, max_cells, genus, close_with_box)
    if closed is None:
        return None
    built, rows, boxed = closed
    if boxed:
        # Thick planes can swallow the sides of a part thinner than they are: it is
        # closed with the planes of the voxels' box (each a face only where a side is
        # missing).
        p, q = segmentation.thickness
        warnings.warn(
            f"planes {p}/{q} times as thick as naive ones swallowed a side of the part "
            "(a feature thinner than them): it is closed by the planes of the voxels' box; "
            "a smaller thickness keeps its sides",
            FacetizeWarning,
            stacklevel=4,
        )
    xyz, faces, face_plane, planes = core_faces(built, rows, grid)
    # The segment of each face: the first of its plane's group, `EXTRA_PLANE` on an extra
    # plane (a chamfer or a cavity's), `BOX_PLANE` on a plane of the voxels' box.
    extras = 0 if extra is None else len(extra[0])
    segment_of_row = np.concatenate(
        [
            roots,
            np.full(extras, EXTRA_PLANE),
            np.full(len(rows) - len(roots) - extras, BOX_PLANE),
        ]
    )
    model = FacetModel(xyz, faces, planes, segment_of_row[face_plane])
    return drop_strays(drop_crumbs(model, grid.pitch**3), segmentation.surfels)


def build_closed(
    grid: VoxelGrid,
    rows: np.ndarray,
    voxels: np.ndarray,
    regions: np.ndarray | None = None,
    max_cells: int | None = None,
    genus: int | None = None,
    close_with_box: bool = True,
) -> tuple[tuple, np.ndarray, bool] | None:
    """Run the core's facet stage; where the planes leave an inside cell open, close it.

    Parameters
    ----------
    grid : VoxelGrid
        The cells' labels (its border layers empty).
    rows : (k, 4) int64
        The planes, in `grid`'s doubled coordinates.
    voxels : (n, 3) int64
        Voxel indices reaching every side of the set voxels' box (the set voxels, or the
        inner voxels of their surfels).
    regions, max_cells, genus
        As `_core.build_facets` takes them.
    close_with_box : bool
        Whether to close with the voxels' box what the planes leave open; if not, such
        planes give ``None``.

    Returns
    -------
    built : tuple
        `_core.build_facets`'s result (see `core_faces`).
    rows : (k', 4) int64
        The planes it was built with: `rows`, then the voxels' box's six when the planes
        did not enclose the solid (each box plane a face only where a side is missing;
        its region the whole grid).
    boxed : bool
        Whether the box's planes were added.
        ``None`` instead of the three where the planes leave an inside cell open and not
        `close_with_box`.
    """
    try:
        built = _core.build_facets(
            grid.words, grid.shape, np.ascontiguousarray(rows), regions, max_cells, genus
        )
        return built, rows, False
    except InputError as err:
        if "do not enclose" not in str(err):
            raise
        if not close_with_box:
            return None
    box_rows = voxel_box_rows(voxels)
    rows = np.vstack([rows, box_rows])
    if regions is not None:
        whole = np.array([[0, 0, 0, *(2 * np.asarray(grid.shape))]], dtype=np.int64)
        regions = np.vstack([regions, np.repeat(whole, len(box_rows), axis=0)])
    built = _core.build_facets(
        grid.words, grid.shape, np.ascontiguousarray(rows), regions, max_cells, genus
    )
    return built, rows, True


def core_faces(
    built: tuple, rows: np.ndarray, grid: VoxelGrid
) -> tuple[np.ndarray, list, np.ndarray, np.ndarray]:
    """Unpack what the core's `build_facets` returns into model-space faces.

    Parameters
    ----------
    built : tuple
        `_core.build_facets`'s result for the integer `rows` in `grid`.
    rows : (k, 4) int64
        The planes it was given, in `grid`'s doubled coordinates.
    grid : VoxelGrid
        The grid it was given.

    Returns
    -------
    vertices : (n, 3) float64
        In model space.
    faces : list of list of (m,) int64
        Per face its loops (outer first), faces pinched at a vertex split in two.
    face_row : (f,) int64
        The row of `rows` each face lies on.
    planes : (f, 4) float64
        Each face's plane in model space, oriented by its loops (outward).
    """
    vertices, loop_vertices, loop_starts, face_loop_starts, face_row = built
    face_row = face_row.astype(np.int64)
    xyz = grid.to_model(vertices)
    loops = [
        loop_vertices[loop_starts[n] : loop_starts[n + 1]].astype(np.int64)
        for n in range(len(loop_starts) - 1)
    ]
    faces = [loops[face_loop_starts[f] : face_loop_starts[f + 1]] for f in range(len(face_row))]
    faces, face_row = split_pinched_faces(xyz, faces, face_row)
    planes = model_planes(rows[:, :3], rows[:, 3], grid)[face_row]
    # The core orients loops counter-clockwise from outside; the plane follows them.
    turned = (outer_area_vectors(xyz, faces) * planes[:, :3]).sum(axis=1) < 0
    planes[turned] = -planes[turned]
    return xyz, faces, face_row, planes


def drop_crumbs(model: FacetModel, voxel_volume: float) -> FacetModel:
    """Drop the shells that enclose less than one voxel, unless every shell does.

    Where the voxel set is only edge- or vertex-connected, the cell labels can cut off a
    sliver holding a voxel centre as a body of its own (or leave such a cavity): a crumb
    smaller than a voxel, which no input feature explains and which a user would not want
    as a separate solid.

    Parameters
    ----------
    model : FacetModel
        A watertight model.
    voxel_volume : float
        The volume of one voxel (pitch cubed).

    Returns
    -------
    FacetModel
        The model without those shells (the same object when nothing is dropped).
    """
    shells = model.shells()
    if len(shells) < 2:
        return model
    volumes = [abs(volume) for volume in model.shell_volumes(shells)]
    kept = [shell for shell, volume in zip(shells, volumes) if volume >= voxel_volume]
    if not kept or len(kept) == len(shells):
        return model
    return _keep_shells(model, kept)


#: An extra shell (beyond the voxel surface's components) is dropped when it encloses less
#: than this share of the model's volume.
STRAY_SHARE = 0.01


def drop_strays(model: FacetModel, surface: Surfels) -> FacetModel:
    """Drop small shells the voxel surface does not have: the solid keeps its components.

    Where planes meet at a curved or thin place, the cell labels can leave a piece of a
    few dozen voxels as a body (or a cavity) of its own. The voxel surface says how many
    bodies and cavities there are (`surface_components`); beyond that count, the
    smallest shells of each kind are dropped while each encloses less than
    `STRAY_SHARE` of the volume (a larger one is kept: it is more likely a part the
    planes cut off than noise). So is an outer shell under that share along a body
    (`shell_components`) that a larger outer shell lies along: a fragment of that body,
    even where the count matches because another body has no shell of its own (on the
    lobster two limb pieces join the body at a corner contact, and two fragments beside
    the body made up the count).

    Parameters
    ----------
    model : FacetModel
        A watertight model.
    surface : Surfels
        The digital surface it was built from.

    Returns
    -------
    FacetModel
        The model without those shells (the same object when nothing is dropped).
    """
    shells = model.shells()
    if len(shells) < 2:
        return model
    labels, components = surface_components(surface)
    volumes = np.array(model.shell_volumes(shells))
    total = float(volumes.sum())
    dropped: set[int] = set()
    for cavity in (False, True):
        want = sum(1 for c in components if c.cavity == cavity)
        mine = [i for i in range(len(shells)) if (volumes[i] < 0) == cavity]
        mine.sort(key=lambda i: abs(volumes[i]))
        while len(mine) > want and abs(volumes[mine[0]]) < STRAY_SHARE * total:
            dropped.add(mine.pop(0))
    dropped |= _body_fragments(model, shells, volumes, surface, labels, components)
    if not dropped:
        return model
    return _keep_shells(model, [s for i, s in enumerate(shells) if i not in dropped])


def _body_fragments(
    model: FacetModel,
    shells: list[list[int]],
    volumes: np.ndarray,
    surface: Surfels,
    labels: np.ndarray,
    components: list,
) -> set[int]:
    """Return the small outer shells along a body that a larger one lies along.

    Small: under `STRAY_SHARE` of the volume (see `drop_strays`).
    """
    outer = [i for i in range(len(shells)) if volumes[i] > 0]
    if len(outer) < 2:
        return set()
    along = shell_components(model, [shells[i] for i in outer], surface, labels)
    small = STRAY_SHARE * float(volumes.sum())
    seen: set[int] = set()
    fragments: set[int] = set()
    for n in sorted(range(len(outer)), key=lambda n: -volumes[outer[n]]):
        body = along[n]
        if body < 0 or components[body].cavity:
            continue
        if body in seen and volumes[outer[n]] < small:
            fragments.add(outer[n])
        seen.add(body)
    return fragments


def _keep_shells(model: FacetModel, kept: list) -> FacetModel:
    """Return the model of the faces of the shells `kept` (vertices renumbered)."""
    faces = sorted(f for shell in kept for f in shell)
    used = model.face_vertices(faces)
    remap = np.full(len(model.vertices), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return FacetModel(
        model.vertices[used],
        [[remap[loop] for loop in model.faces[f]] for f in faces],
        model.planes[faces],
        model.segments[faces],
    )


def _split_at_repeats(loop: np.ndarray) -> list[np.ndarray]:
    """Split a closed loop that visits a vertex twice into loops that visit each once."""
    seen: dict[int, int] = {}
    for position, vertex in enumerate(loop.tolist()):
        if vertex in seen:
            start = seen[vertex]
            inner = loop[start:position]
            outer = np.concatenate([loop[:start], loop[position:]])
            return _split_at_repeats(inner) + _split_at_repeats(outer)
        seen[vertex] = position
    return [loop]


def _inside_polygon(point: np.ndarray, polygon: np.ndarray, normal: np.ndarray) -> bool:
    """Whether `point` lies inside the planar `polygon` (even-odd rule, seen along `normal`)."""
    drop = int(np.argmax(np.abs(normal)))
    u, v = [axis for axis in range(3) if axis != drop]
    x, y = point[u], point[v]
    xs, ys = polygon[:, u], polygon[:, v]
    xn, yn = np.roll(xs, -1), np.roll(ys, -1)
    crosses = (ys > y) != (yn > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        at = xs + (y - ys) * (xn - xs) / (yn - ys)
    return bool(np.count_nonzero(crosses & (x < at)) % 2)


def split_pinched_faces(
    vertices: np.ndarray, faces: list[list[np.ndarray]], face_plane: np.ndarray
) -> tuple[list[list[np.ndarray]], np.ndarray]:
    """Split every face whose loops touch themselves at a vertex into simple loops.

    A planar region of the complex can pinch at a vertex: two parts of a face meeting at
    one point, or a hole touching the outer boundary. A B-rep wire may not visit a vertex
    twice, so each loop is cut at its repeated vertices into simple loops; those turning
    like the face are outer boundaries, the others holes, each given to the outer loop
    around it: one face per outer loop, on the same plane.

    Parameters
    ----------
    vertices : (v, 3) float64
        The model's vertices.
    faces : list of list of (k,) int64
        Loops per face (outer first).
    face_plane : (f,) int64
        Plane index of each face.

    Returns
    -------
    faces, face_plane
        The faces with pinched ones split, and their plane indices.
    """
    out_faces, out_planes = [], []
    for face, plane in zip(faces, face_plane.tolist()):
        parts = [part for loop in face for part in _split_at_repeats(loop)]
        if len(parts) == len(face):
            out_faces.append(face)
            out_planes.append(plane)
            continue
        normal = area_vector(vertices[face[0]])
        turning = [area_vector(vertices[part]) @ normal for part in parts]
        outers = [part for part, turn in zip(parts, turning) if turn > 0]
        holes = [part for part, turn in zip(parts, turning) if turn <= 0]
        grouped: list[list[np.ndarray]] = [[outer] for outer in outers]
        for hole in holes:
            centre = vertices[hole].mean(axis=0)
            owner = next(
                (
                    n
                    for n, outer in enumerate(outers)
                    if _inside_polygon(centre, vertices[outer], normal)
                ),
                None,
            )
            if owner is None:
                break
            grouped[owner].append(hole)
        else:
            out_faces.extend(grouped)
            out_planes.extend([plane] * len(grouped))
            continue
        # A lobe outside every outer loop: not a region's boundary; left as it is.
        out_faces.append(face)
        out_planes.append(plane)
    return out_faces, np.asarray(out_planes, dtype=np.int64)
