"""Chamfer planes: a plane across each vertex where a model's planes meet beyond the voxels.

Where three or more planes of a curved surface meet (a fillet's corner, a torus's
crest), each is faithful along its own segment, yet their vertex can stand more than a
voxel from every surfel centre, beyond the 1.5 pitch the segmentation promises. A
chamfer plane is fitted to the surfels nearest such a vertex (their centres' principal
plane, facing out of the voxels) and given to the facet stage's arrangement with a small
region around the vertex: the cell beyond it holds the unset voxel centres that were
labelled inside with the vertex, so the cut-off corner is labelled outside, and the
model stays watertight with whatever topology the labels give (checked by the caller).

A sharp corner of the part itself also stands far from the surfel centres (a star
prism's tips are 1.6 voxels out), but it is inside the part, so the voxel centres
between its faces and beyond a chamfer are set or absent: a chamfer is proposed only
where one of them is unset, and more than `(t + 1) / 2` voxels beyond the chamfer (the
spread of a digital plane's surfel centres about it: on a noisy scan of a star prism
the eroded tips hold unset centres closer than that). Concave vertices (standing into
the voxels) are the mirror case: a chamfer fills the corner in where a voxel centre
beyond it, outside the faces, is set. A vertex whose faces all meet at steep angles (a
box's corner: `CORNER_ANGLE`) and stands out less than `CORNER_GAP` gets no chamfer
either way: the digitisation alone moves it out by up to 1.3 voxels, while the far
vertices of curved surfaces are where planes meet at shallow angles.
"""

from __future__ import annotations

import numpy as np

from .surface import nearest_surfels, surfels_near_each
from .types import DIRECTIONS, FacetModel, Segmentation, integer_plane, principal_plane

#: A convex or concave vertex farther than this (voxels, beyond the half-thickness) from
#: every surfel centre gets a chamfer. The input passes within half a voxel of every
#: surfel centre, so a vertex within 1.25 voxels of one (naive planes) is within 1.75 of
#: the input at worst and mostly much closer: the curved parts' vertices that stood
#: beyond 1.5 pitch were 1.44-2.1 voxels out; at 1 voxel a resampled CT volume's corners,
#: rounded by the interpolation, got chamfers across a box's sharp corners (1.02-1.06).
CHAMFER_GAP = 0.75

#: A vertex all of whose faces turn by more than `CORNER_ANGLE` (degrees) from one
#: another and that is within `CORNER_GAP` (voxels beyond t / 2) of a surfel centre is a
#: sharp corner of the part, which stands out of the voxels by the digitisation alone
#: (a box's corner by up to 1.3 voxels, 0.8 beyond t / 2), and gets no chamfer: its faces
#: meet so steeply that each face's half-voxel error moves it by less than a voxel. The
#: vertices of curved surfaces that need one are where planes meet at shallow angles
#: (5-33 degrees between the closest two in `benchmarks/curved.py`); on boxes 46 of
#: `benchmarks/random_parts.py` a chamfer across a box's corner (90 degrees) cut it 1.78
#: pitches deep. A steep vertex farther out (a cube around a sphere's voxels) is not the
#: digitisation's doing and is chamfered.
CORNER_ANGLE = 45.0
CORNER_GAP = 1.25

#: Radius (voxels) around the vertex's nearest surfel centre of the surfels a chamfer's
#: plane is fitted to.
CHAMFER_FIT_RADIUS = 2.5

#: Half-side (voxels) of the region around its vertex in which a chamfer's plane cuts.
CHAMFER_REACH = 3

#: A chamfer's integer normal is its unit normal times this, rounded (about 1 degree).
NORMAL_SCALE = 64


def vertex_gaps(
    model: FacetModel, segmentation: Segmentation, nearest: tuple | None = None
) -> np.ndarray:
    """Return each vertex's distance to the nearest surfel centre, in voxels beyond t / 2.

    `nearest` is `nearest_surfels` of the model's vertices when the caller has it.
    """
    if len(model.vertices) == 0:
        return np.zeros(0)
    p, q = segmentation.thickness
    if nearest is None:
        nearest = nearest_surfels(segmentation.surfels, model.vertices)
    return nearest[0] / segmentation.surfels.grid.pitch - p / q / 2.0


def far_vertices(
    model: FacetModel, segmentation: Segmentation, gap: float, nearest: tuple | None = None
) -> np.ndarray:
    """Return the vertices farther than `gap` + t / 2 voxels from every surfel centre.

    Ordered farthest first (ties by index); `nearest` as `vertex_gaps` takes it.
    """
    return _farthest_first(vertex_gaps(model, segmentation, nearest), gap)


def _farthest_first(gaps: np.ndarray, gap: float) -> np.ndarray:
    """Return the indices of `gaps` above `gap`, largest first (ties by index)."""
    far = np.flatnonzero(gaps > gap)
    return far[np.argsort(-gaps[far], kind="stable")]


def chamfer_planes(
    model: FacetModel,
    segmentation: Segmentation,
    shift: np.ndarray,
    nearest: tuple | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Return the chamfer planes of `model`'s far convex and concave vertices, and regions.

    Parameters
    ----------
    model : FacetModel
        A watertight model of `segmentation`'s planes.
    segmentation : Segmentation
        Its surfels, their grid and the planes' thickness.
    shift : (3,) int64
        The padded grid's shift (`facet.padded_grid`): the regions are in its doubled
        coordinates.
    nearest : tuple, optional
        `nearest_surfels` of the model's vertices, when the caller has it.

    Returns
    -------
    rows : (k, 4) int64
        Per chamfer ``(a, b, c, d)``, ``a X + b Y + c Z + d = 0`` in the segmentation's
        doubled grid coordinates (voxel corner ``i`` at ``2 i``), normal facing out of
        the voxels.
    regions : (k, 6) int64
        Per chamfer the box ``[lo, hi]`` (padded doubled coordinates) it cuts within.
    """
    surfels = segmentation.surfels
    grid = surfels.grid
    if nearest is None and len(model.vertices):
        nearest = nearest_surfels(surfels, model.vertices)
    gaps = vertex_gaps(model, segmentation, nearest)
    far = _farthest_first(gaps, CHAMFER_GAP)
    rows, regions = [], []
    if len(far) == 0:
        return _rows(rows, regions)
    nearest = nearest[1][far]
    centres = surfels.centres()
    p, q = segmentation.thickness
    depth = (p / q + 1.0) / 2.0 * grid.pitch  # evidence beyond the plane's own spread
    # The patch of surfels each chamfer would be fitted to, for all far vertices at once.
    starts, found = surfels_near_each(surfels, centres[nearest], CHAMFER_FIT_RADIUS * grid.pitch)
    fans = VertexFans(model)
    fitted: set[int] = set()
    for n, (v, s) in enumerate(zip(far.tolist(), nearest.tolist())):
        if s in fitted:
            continue  # one chamfer per patch of surfels
        planes = model.planes[fans.faces(v)]
        kind = _vertex_kind(model.vertices[fans.neighbours(v)], planes, grid.pitch)
        if kind == 0 or (gaps[v] <= CORNER_GAP and _is_steep(planes[:, :3])):
            continue
        around = found[starts[n] : starts[n + 1]]
        normal, point = principal_plane(centres[around], DIRECTIONS[surfels.direction[around]])
        apex = model.vertices[v]
        if kind * (normal @ (apex - point)) <= 0.0 or not _mislabelled_beyond(
            grid, apex, kind * planes, kind * normal, point + kind * depth * normal, kind > 0
        ):
            continue
        fitted.update(around.tolist())
        rows.append(integer_plane(normal, grid.to_doubled(point[None])[0], NORMAL_SCALE))
        corner = np.floor(grid.to_doubled(apex[None])[0]).astype(np.int64) + 2 * shift
        regions.append(np.concatenate([corner - 2 * CHAMFER_REACH, corner + 2 * CHAMFER_REACH]))
    return _rows(rows, regions)


def _rows(rows: list, regions: list) -> tuple[np.ndarray, np.ndarray]:
    """Return the chamfers' planes and regions as (k, 4) and (k, 6) int64 arrays."""
    return (
        np.array(rows, dtype=np.int64).reshape(-1, 4),
        np.array(regions, dtype=np.int64).reshape(-1, 6),
    )


class VertexFans:
    """Per vertex of a facet model the faces around it and its neighbours along edges."""

    def __init__(self, model: FacetModel) -> None:
        edges = model.edges
        order = np.argsort(edges.start, kind="stable")
        self._starts = edges.start[order]
        self._face = edges.face[order]
        self._end = edges.end[order]

    def _span(self, v: int) -> slice:
        return slice(
            int(np.searchsorted(self._starts, v)), int(np.searchsorted(self._starts, v, "right"))
        )

    def faces(self, v: int) -> np.ndarray:
        """Return the faces with a loop through `v` (each once, increasing)."""
        return np.unique(self._face[self._span(v)])

    def neighbours(self, v: int) -> np.ndarray:
        """Return the vertices joined to `v` by an edge (each once, increasing).

        In a watertight model every edge is used in both directions, so the edges leaving
        `v` reach them all.
        """
        return np.unique(self._end[self._span(v)])


def _vertex_kind(neighbours: np.ndarray, planes: np.ndarray, pitch: float) -> int:
    """Return 1 for a convex vertex, -1 for a concave one, 0 for another.

    Convex: its `neighbours` are all on the inner side of its faces' `planes`, so the
    solid near it is the intersection of their half-spaces; concave: all on the outer
    side, so the outside near it is the intersection of the other half-spaces.
    """
    heights = neighbours @ planes[:, :3].T + planes[:, 3]
    slack = 1e-9 * pitch
    if np.all(heights <= slack):
        return 1
    if np.all(heights >= -slack):
        return -1
    return 0


def _is_steep(normals: np.ndarray) -> bool:
    """Whether every two of a vertex's face `normals` turn by more than `CORNER_ANGLE`."""
    unit = normals / np.linalg.norm(normals, axis=1)[:, None]
    cosines = (unit @ unit.T)[np.triu_indices(len(unit), 1)]
    return bool(np.all(cosines < np.cos(np.radians(CORNER_ANGLE))))


def _mislabelled_beyond(
    grid,
    apex: np.ndarray,
    planes: np.ndarray,
    normal: np.ndarray,
    point: np.ndarray,
    convex: bool,
) -> bool:
    """Whether a voxel centre between a vertex's faces, beyond a plane, contradicts them.

    The centres looked at are those of the voxels within the vertex's distance from
    `point` (plus one voxel) of it; between the faces means on the negative side of every
    one of `planes` (the inner side of a convex vertex's faces, the outer side of a
    concave one's), beyond the plane ``normal . (x - point) = 0`` means on the side of
    `apex`. Such a centre contradicts the faces when it is unset at a `convex` vertex
    (the faces hold it inside) and set at a concave one.
    """
    reach = int(np.ceil(np.linalg.norm(apex - point) / grid.pitch)) + 1
    middle = np.floor((apex - grid.origin) / grid.pitch).astype(np.int64)
    steps = np.arange(-reach, reach + 1)
    offsets = np.stack(np.meshgrid(steps, steps, steps, indexing="ij"), axis=-1).reshape(-1, 3)
    index = middle + offsets
    centres = grid.origin + (index + 0.5) * grid.pitch
    between = np.all(centres @ planes[:, :3].T + planes[:, 3] < 0.0, axis=1)
    beyond = (centres - point) @ normal > 0.0
    candidates = between & beyond
    contradicts = grid.is_set(index[candidates]) != convex
    return bool(contradicts.any())
