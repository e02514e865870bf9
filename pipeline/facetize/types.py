"""The neutral types between stages: plain, read-only numpy arrays.

`Mesh` -> `VoxelGrid` -> `Surfels` -> `Segmentation` -> `FacetModel`. Every type checks
its arrays once, when it is made, so a stage can trust what it is given. All but
`VoxelGrid` (bit-packed, see there) are frozen dataclasses.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike

from . import _core
from .errors import InputError

#: Unit step from a surfel's inner voxel to its outer voxel, by direction index.
DIRECTIONS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.int64
)

Thickness = tuple[int, int]


def _euler_characteristics(faces: list, edges: LoopEdges, shells: list[list[int]]) -> list[int]:
    """Return ``V - E + F`` of each shell's surface, a face with h holes counting 1 - h.

    Corners (a loop passing through a vertex) are joined into fans by the edges they
    share at that vertex; each fan is one vertex of the surface, so a pinch (sheets that
    only touch at a vertex) counts once per sheet. `edges` are the faces' loop edges.
    """
    shell_of = np.full(len(faces), -1, dtype=np.int64)
    for n, shell in enumerate(shells):
        shell_of[shell] = n
    faces_term = np.zeros(len(shells), dtype=np.int64)  # sum of 1 - holes
    loops = np.fromiter(map(len, faces), dtype=np.int64, count=len(faces))
    np.add.at(faces_term, shell_of[shell_of >= 0], 2 - loops[shell_of >= 0])
    mine = np.flatnonzero(shell_of[edges.face] >= 0)
    if len(mine) == 0:
        return faces_term.tolist()
    start, end = edges.start[mine], edges.end[mine]
    shell = shell_of[edges.face[mine]]
    # Corner i (edge i's start) meets the corner of the edge after it at edge i's end:
    # both touch the undirected edge {start, end} at one of its ends. Keyed by (shell,
    # vertex, other end), the two corners of a manifold edge's end share a key.
    size = int(max(edges.start.max(), edges.end.max())) + 1  # past every vertex index
    local = np.full(len(edges.start), -1, dtype=np.int64)
    local[mine] = np.arange(len(mine))
    corner = np.concatenate([np.arange(len(mine)), local[edges.following[mine]]])
    vertex = np.concatenate([start, end])
    other = np.concatenate([end, start])
    key = (np.concatenate([shell, shell]) * size + vertex) * size + other
    order = np.argsort(key, kind="stable")
    same = np.flatnonzero(key[order][1:] == key[order][:-1])
    roots = component_roots(len(mine), corner[order][same], corner[order][same + 1])
    fans = np.bincount(shell[roots == np.arange(len(mine))], minlength=len(shells))
    undirected = (shell * size + np.minimum(start, end)) * size + np.maximum(start, end)
    unique = np.unique(undirected)
    edge_count = np.bincount(unique // (size * size), minlength=len(shells))
    return (faces_term + fans - edge_count).tolist()


def component_roots(count: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return the smallest item of each item's component, items joined by ``(a[i], b[i])``.

    Union-find over the `count` items in whole-array rounds: each pair hooks the larger
    of its two roots under the smaller, then pointer jumping flattens the trees
    (``parent <= item`` throughout, so a component's root is its smallest item); a few
    rounds where a Python loop over the pairs takes seconds on a scan's many faces.
    """
    parent = np.arange(count)
    while True:
        ra, rb = parent[a], parent[b]
        apart = ra != rb
        if not apart.any():
            return parent
        np.minimum.at(parent, np.maximum(ra, rb)[apart], np.minimum(ra, rb)[apart])
        while True:
            jumped = parent[parent]
            if (jumped == parent).all():
                break
            parent = jumped


def _array(value: object, dtype: type, ndim: int, columns: int | None, what: str) -> np.ndarray:
    array = np.ascontiguousarray(value, dtype=dtype)
    if array.ndim != ndim or (columns is not None and array.shape[-1] != columns):
        expected = f"(n, {columns})" if columns is not None else f"{ndim}-dimensional"
        raise InputError(f"{what} must be {expected}, got shape {array.shape}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh, outward oriented when it bounds a solid.

    Attributes
    ----------
    vertices : (n, 3) float64
        Vertex coordinates, in model units.
    triangles : (m, 3) int64
        Vertex indices of each triangle, counter-clockwise seen from outside.
    """

    vertices: np.ndarray
    triangles: np.ndarray

    def __post_init__(self) -> None:
        vertices = _array(self.vertices, np.float64, 2, 3, "mesh vertices")
        triangles = _array(self.triangles, np.int64, 2, 3, "mesh triangles")
        if len(triangles) == 0:
            raise InputError("the mesh has no triangles")
        if not np.isfinite(vertices).all():
            bad = int(np.flatnonzero(~np.isfinite(vertices).all(axis=1))[0])
            raise InputError(f"vertex {bad} has a NaN or infinite coordinate")
        if triangles.min() < 0 or triangles.max() >= len(vertices):
            wrong = (triangles < 0).any(axis=1) | (triangles >= len(vertices)).any(axis=1)
            bad = int(np.flatnonzero(wrong)[0])
            raise InputError(f"triangle {bad} names a vertex that does not exist")
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "triangles", triangles)

    def bounds(self) -> np.ndarray:
        """Return the (2, 3) array of the lowest and highest corner of the used vertices."""
        used = self.vertices[np.unique(self.triangles)]
        return np.array([used.min(axis=0), used.max(axis=0)])

    def volume(self) -> float:
        """Return the signed enclosed volume (divergence theorem), in model units cubed."""
        a, b, c = (self.vertices[self.triangles[:, n]] for n in range(3))
        return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)

    def area(self) -> float:
        """Return the total triangle area, in model units squared."""
        a, b, c = (self.vertices[self.triangles[:, n]] for n in range(3))
        return float(np.linalg.norm(np.cross(b - a, c - a), axis=1).sum() / 2.0)

    def is_closed(self) -> bool:
        """Whether every edge is used once in each direction.

        That is, closed and consistently oriented, judged on the vertex indices: what
        parity filling needs.
        """
        return bool(_core.mesh_is_closed(self.triangles.astype(np.uint32)))


class VoxelGrid:
    """A voxel model: voxel ``(i, j, k)`` is set iff its centre is inside the solid.

    The occupancy is stored bit-packed, as the core makes and reads it (one bit per voxel,
    x fastest), so a 1024³ grid takes 128 MiB; `occupancy` unpacks it to booleans on
    first use.

    Parameters
    ----------
    origin : (3,) float64
        Corner of voxel ``(0, 0, 0)``; voxel centres are ``origin + (index + 0.5) * pitch``.
    pitch : float
        Edge length of a voxel, in model units.
    occupancy : (nx, ny, nz) bool
        Which voxels are set.

    Examples
    --------
    >>> import numpy as np
    >>> cube = np.zeros((4, 4, 4), bool); cube[1:3, 1:3, 1:3] = True
    >>> grid = VoxelGrid(np.zeros(3), 0.5, cube)
    >>> grid.shape, grid.count(), grid.words.dtype.name
    ((4, 4, 4), 8, 'uint64')
    """

    __slots__ = ("_occupancy", "_words", "origin", "pitch", "shape")

    origin: np.ndarray
    pitch: float
    shape: tuple[int, int, int]

    def __init__(self, origin: ArrayLike, pitch: float, occupancy: ArrayLike) -> None:
        array = np.asarray(occupancy)
        if array.ndim != 3:
            raise InputError(f"occupancy must be 3-dimensional, got shape {array.shape}")
        array = array.astype(bool, copy=True)
        array.setflags(write=False)
        shape = tuple(int(n) for n in array.shape)
        self._init(origin, pitch, shape, _pack_bits(array))
        self._occupancy = array

    @classmethod
    def from_words(
        cls, words: np.ndarray, shape: tuple[int, int, int], origin: ArrayLike, pitch: float
    ) -> VoxelGrid:
        """Build a grid from the core's bit-packed words.

        Voxel ``n = i + nx (j + ny k)`` is bit ``n % 64`` of word ``n // 64``.
        """
        grid = cls.__new__(cls)
        shape = tuple(int(n) for n in shape)
        if len(shape) != 3 or min(shape) < 0:
            raise InputError(f"grid shape must be three sizes, got {shape}")
        words = np.ascontiguousarray(words, dtype=np.uint64)
        needed = -(-(shape[0] * shape[1] * shape[2]) // 64)
        if words.shape != (needed,):
            raise InputError(f"a grid of shape {shape} needs {needed} words, got {words.shape}")
        grid._init(origin, pitch, shape, words)  # type: ignore[arg-type]
        grid._occupancy = None
        return grid

    def _init(
        self, origin: ArrayLike, pitch: float, shape: tuple[int, int, int], words: np.ndarray
    ) -> None:
        origin = _array(origin, np.float64, 1, 3, "grid origin")
        pitch = float(pitch)
        if not np.isfinite(pitch) or pitch <= 0:
            raise InputError(f"pitch must be a positive finite number, got {pitch}")
        if not np.isfinite(origin).all():
            raise InputError("grid origin has a NaN or infinite coordinate")
        origin.setflags(write=False)
        words.setflags(write=False)
        self.origin, self.pitch, self.shape, self._words = origin, pitch, shape, words

    def __setattr__(self, name: str, value: object) -> None:
        if hasattr(self, "_words") and name != "_occupancy":
            raise AttributeError(f"VoxelGrid is immutable: cannot set {name}")
        object.__setattr__(self, name, value)

    def __repr__(self) -> str:
        return (
            f"VoxelGrid(shape={self.shape}, pitch={self.pitch:g}, "
            f"origin={self.origin.tolist()}, count={self.count()})"
        )

    @property
    def words(self) -> np.ndarray:
        """The bit-packed occupancy (uint64, read-only), the core's layout."""
        return self._words

    @property
    def occupancy(self) -> np.ndarray:
        """The occupancy as a read-only (nx, ny, nz) bool array (unpacked on first use)."""
        if self._occupancy is None:
            self._occupancy = _unpack_bits(self._words, self.shape)
        return self._occupancy

    def padded(self, before: ArrayLike, after: ArrayLike) -> VoxelGrid:
        """Return this grid with empty layers added around it, the voxels where they were.

        Parameters
        ----------
        before, after : (3,) int
            Empty layers added before index 0 and after the last index on each axis
            (voxel ``i`` becomes ``i + before``; the origin moves by ``-before`` pitches).

        Returns
        -------
        VoxelGrid
            The padded grid (bit-packed by the core, never unpacked).
        """
        before = np.asarray(before, dtype=np.int64).reshape(3)
        after = np.asarray(after, dtype=np.int64).reshape(3)
        if (before < 0).any() or (after < 0).any():
            raise InputError(f"padding must be non-negative, got {before} and {after}")
        shape = tuple(int(n) for n in np.asarray(self.shape) + before + after)
        words = _core.pad_words(self._words, self.shape, before.tolist(), after.tolist())
        return VoxelGrid.from_words(words, shape, self.origin - before * self.pitch, self.pitch)

    def is_set(self, index: np.ndarray) -> np.ndarray:
        """Return whether each voxel ``index`` (an (n, 3) integer array) is set.

        Read from the packed words (the occupancy is not unpacked); indices outside the
        grid are unset.
        """
        index = np.asarray(index, dtype=np.int64).reshape(-1, 3)
        shape = np.asarray(self.shape, dtype=np.int64)
        within = np.all((index >= 0) & (index < shape), axis=1)
        i, j, k = np.where(within[:, None], index, 0).T
        bit = (i + shape[0] * (j + shape[1] * k)).astype(np.uint64)
        words = self._words[(bit >> np.uint64(6)).astype(np.int64)]
        return within & ((words >> (bit & np.uint64(63))) & np.uint64(1)).astype(bool)

    def count(self) -> int:
        """Return the number of set voxels."""
        return int(_core.count_set(self._words))

    def volume(self) -> float:
        """Return the volume of the set voxels, in model units cubed."""
        return self.count() * self.pitch**3

    def memory_bytes(self) -> int:
        """Return the bytes the packed occupancy takes (1 bit per voxel)."""
        return int(self._words.nbytes)

    def to_model(self, doubled: np.ndarray) -> np.ndarray:
        """Map doubled grid coordinates (voxel corner ``i`` at ``2 i``) to model space."""
        return self.origin + np.asarray(doubled, dtype=np.float64) * (self.pitch / 2.0)

    def to_doubled(self, points: np.ndarray) -> np.ndarray:
        """Map model-space points to doubled grid coordinates (the inverse of `to_model`)."""
        return (np.asarray(points, dtype=np.float64) - self.origin) * (2.0 / self.pitch)


def _pack_bits(occupancy: np.ndarray) -> np.ndarray:
    """Bit-pack a bool (nx, ny, nz) array into the core's uint64 words, x fastest."""
    flat = np.packbits(occupancy.ravel(order="F"), bitorder="little")
    padded = np.zeros(-(-flat.size // 8) * 8, dtype=np.uint8)
    padded[: flat.size] = flat
    return padded.view("<u8").astype(np.uint64, copy=False)


def _unpack_bits(words: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """Unpack the words of `_pack_bits` into a read-only bool array of `shape`."""
    count = shape[0] * shape[1] * shape[2]
    raw = np.ascontiguousarray(words, dtype="<u8").view(np.uint8)
    bits = np.unpackbits(raw, count=count, bitorder="little").view(bool)
    array = bits.reshape(shape, order="F")
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class Surfels:
    """Oriented boundary faces of a `VoxelGrid` and their bel adjacency.

    Attributes
    ----------
    grid : VoxelGrid
        The grid the surfels bound.
    voxel : (n, 3) int32
        Inner (set) voxel of each surfel.
    direction : (n,) uint8
        Index into `DIRECTIONS` of the step from the inner to the outer voxel.
    neighbours : (n, 4) uint32
        The four surfels sharing an edge with each surfel on the surface.
    """

    grid: VoxelGrid
    voxel: np.ndarray
    direction: np.ndarray
    neighbours: np.ndarray

    def __len__(self) -> int:
        return len(self.voxel)

    def doubled_centres(self) -> np.ndarray:
        """Return the (n, 3) int64 surfel centres in doubled grid coordinates.

        Voxel corner ``i`` is at ``2 i``, so a surfel centre ``2 voxel + 1 + direction``
        is an integer point (the coordinates the segments' planes are written in).
        Read-only, computed once.
        """
        return self._doubled_centres

    @cached_property
    def _doubled_centres(self) -> np.ndarray:
        centres = 2 * self.voxel.astype(np.int64) + 1 + DIRECTIONS[self.direction]
        centres.setflags(write=False)
        return centres

    def centres(self) -> np.ndarray:
        """Return the (n, 3) float64 surfel centres in model space (read-only, computed once)."""
        return self._centres

    @cached_property
    def _centres(self) -> np.ndarray:
        centres = self.grid.to_model(self.doubled_centres())
        centres.setflags(write=False)
        return centres

    @cached_property
    def centre_index(self) -> _core.SurfelCentres:
        """The core's bucket index of the surfel centres, for nearest and radius queries.

        Built once: the facet stage and the report query it a dozen times per model.
        """
        return _core.SurfelCentres(self.voxel, self.direction)

    def normals(self) -> np.ndarray:
        """Return the (n, 3) float64 outward unit normals of the surfels."""
        return DIRECTIONS[self.direction].astype(np.float64)

    @cached_property
    def component_table(self) -> tuple[np.ndarray, np.ndarray]:
        """The core's components of the surface: labels and one row per component.

        Computed once: the facet stage and the report both ask.
        """
        return _core.surface_components(self.voxel, self.direction, self.neighbours)


@dataclass(frozen=True)
class Segmentation:
    """A digital-plane segmentation of a digital surface.

    Attributes
    ----------
    surfels : Surfels
        The segmented surface.
    labels : (n,) uint32
        Segment of each surfel, ``0 .. s - 1`` by decreasing size.
    normals : (s, 3) int64
        Integer outward normal of each segment's plane (gcd reduced).
    offsets : (s,) int64
        Offset of each plane in doubled grid coordinates: ``normal . X + offset = 0``
        with voxel corner ``i`` at ``X = 2 i``.
    digital : (s, 4) int64
        ``(a, b, c, mu)`` of each segment's digital plane on its inner voxels:
        ``0 <= a i + b j + c k + mu < bound``.
    bounds : (s,) int64
        Upper bound of each digital plane (``max(|a|, |b|, |c|)`` for a naive plane).
    sizes : (s,) int64
        Surfels per segment.
    thickness : tuple[int, int]
        ``(p, q)``: planes are ``p / q`` times as thick as a naive plane.
    """

    surfels: Surfels
    labels: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    digital: np.ndarray
    bounds: np.ndarray
    sizes: np.ndarray
    thickness: Thickness = (1, 1)

    def __len__(self) -> int:
        return len(self.normals)

    def planes(self) -> np.ndarray:
        """Return the (s, 4) float64 real planes in model space (unit normal, offset).

        A point ``x`` is on plane ``s`` iff ``planes[s, :3] . x + planes[s, 3] == 0``.
        """
        return model_planes(self.normals, self.offsets, self.surfels.grid)


def model_planes(normals: np.ndarray, offsets: np.ndarray, grid: VoxelGrid) -> np.ndarray:
    """Return the (s, 4) unit planes in model space of planes in doubled grid coordinates.

    Plane ``s`` is ``normals[s] . X + offsets[s] == 0`` with voxel corner ``i`` at
    ``X = 2 i``; in model space ``planes[s, :3] . x + planes[s, 3] == 0``.
    """
    n = np.asarray(normals, dtype=np.float64)
    # normal . (2 (x - origin) / pitch) + offset = 0, rescaled to a unit normal.
    d = np.asarray(offsets) - (2.0 / grid.pitch) * (n @ grid.origin)
    scale = (2.0 / grid.pitch) * np.linalg.norm(n, axis=1)
    return np.column_stack([n * (2.0 / grid.pitch), d]) / scale[:, None]


def area_vector(points: np.ndarray) -> np.ndarray:
    """Return the (3,) float64 area vector of a closed planar polygon (Newell's method).

    It points to where the loop turns counter-clockwise, and its length is the area.
    """
    p = np.asarray(points, dtype=np.float64)
    return _cross_sum(p, np.concatenate([p[1:], p[:1]])) / 2.0


def _cross_sum(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Return the sum of the cross products of the rows of `p` and `q`.

    Written out: `np.cross` costs tens of microseconds a call on a face's few vertices.
    """
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    u, v, w = q[:, 0], q[:, 1], q[:, 2]
    return np.array([(y * w - z * v).sum(), (z * u - x * w).sum(), (x * v - y * u).sum()])


def plane_basis(normal: np.ndarray) -> np.ndarray:
    """Return a (2, 3) float64 orthonormal basis of the plane with unit `normal`.

    The rows and `normal` are a right-handed frame (for projecting a face to 2D).
    """
    return plane_bases(np.asarray(normal, dtype=np.float64)[None])[0]


def principal_plane(points: np.ndarray, outward: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the unit normal and a point of the least-squares plane of `points`.

    The normal is the direction of least spread of the points, turned along the sum of
    the `outward` vectors (the surfels' directions); the point is their mean.
    """
    mean = points.mean(axis=0)
    _, vectors = np.linalg.eigh(np.cov((points - mean).T))
    normal = vectors[:, 0]
    return (normal if normal @ outward.sum(axis=0) >= 0 else -normal), mean


def integer_plane(normal: np.ndarray, point: np.ndarray, scale: int) -> np.ndarray:
    """Return the integer row ``(a, b, c, d)`` of the plane through `point`.

    The normal is `normal` (a unit vector) times `scale`, rounded and gcd-reduced; ``d``
    is rounded too, so the plane passes within half a unit of `point`.
    """
    rounded = np.round(normal * scale).astype(np.int64)
    rounded //= max(int(np.gcd.reduce(np.abs(rounded))), 1)
    return np.append(rounded, -int(np.round(rounded @ point)))


def plane_bases(normals: np.ndarray) -> np.ndarray:
    """Return the (n, 2, 3) float64 `plane_basis` of each of the (n, 3) unit `normals`."""
    helper = np.eye(3)[np.argmin(np.abs(normals), axis=1)]
    u = np.cross(normals, helper)
    u /= np.sqrt((u * u).sum(axis=1))[:, None]
    return np.stack([u, np.cross(normals, u)], axis=1)


def outer_area_vectors(vertices: np.ndarray, faces: list) -> np.ndarray:
    """Return the (f, 3) `area_vector` of each face's outer loop, all in one pass."""
    edges = LoopEdges.of([face[:1] for face in faces])
    cross = np.cross(vertices[edges.start], vertices[edges.end])
    sums = [np.bincount(edges.face, weights=cross[:, k], minlength=len(faces)) for k in range(3)]
    return np.stack(sums, axis=1).reshape(len(faces), 3) / 2.0


@dataclass(frozen=True)
class LoopEdges:
    """The directed edges of a facet model's loops, as flat arrays (one row per edge).

    Attributes
    ----------
    start, end : (e,) int64
        Vertex indices: the edge runs from `start` to `end` along its loop.
    face : (e,) int64
        The face whose loop the edge is on.
    first : (e,) int64
        The first vertex of that loop (the apex of its fan of triangles).
    fan : (e,) bool
        Whether the edge is the far side of one of the loop's fan triangles (neither
        end at `first`).
    following : (e,) int64
        The row of the next edge along the same loop (it starts where this one ends).
    """

    start: np.ndarray
    end: np.ndarray
    face: np.ndarray
    first: np.ndarray
    fan: np.ndarray
    following: np.ndarray

    @classmethod
    def of(cls, faces: list) -> LoopEdges:
        """Return the edges of the loops of `faces` (per face its loops of vertices)."""
        loops = [loop for face in faces for loop in face]
        if not loops:
            empty = np.zeros(0, dtype=np.int64)
            return cls(empty, empty, empty, empty, np.zeros(0, dtype=bool), empty)
        lengths = np.fromiter(map(len, loops), dtype=np.int64, count=len(loops))
        loop_face = np.repeat(np.arange(len(faces)), [len(face) for face in faces])
        start = np.concatenate(loops)
        begins = np.cumsum(lengths) - lengths
        following = np.arange(len(start)) + 1
        following[begins + lengths - 1] = begins
        loop = np.repeat(np.arange(len(loops)), lengths)
        first = start[begins][loop]
        end = start[following]
        fan = (start != first) & (end != first)
        return cls(start, end, loop_face[loop], first, fan, following)


@dataclass(frozen=True)
class FacetModel:
    """A watertight polyhedral model: one planar polygon (with holes) per face.

    Attributes
    ----------
    vertices : (v, 3) float64
        Shared vertices, in model units.
    faces : list of list of (k,) int64
        Per face its loops of vertex indices: the outer loop first, counter-clockwise
        seen from outside, then its holes.
    planes : (f, 4) float64
        Per face its plane: unit outward normal and offset, ``n . x + d = 0``.
    segments : (f,) int64
        Per face the segment (label of the `Segmentation`) it comes from; -1 off the
        segments (a plane of the voxels' box, a B-rep's own face), -2 on a plane the
        facet stage added (a chamfer or a lost cavity's).
    """

    vertices: np.ndarray
    faces: list = field(default_factory=list)
    planes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    segments: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def __post_init__(self) -> None:
        object.__setattr__(self, "vertices", _array(self.vertices, np.float64, 2, 3, "vertices"))
        faces = [[np.asarray(loop, dtype=np.int64) for loop in face] for face in self.faces]
        object.__setattr__(self, "faces", faces)
        object.__setattr__(self, "planes", _array(self.planes, np.float64, 2, 4, "planes"))
        object.__setattr__(self, "segments", np.asarray(self.segments, dtype=np.int64))
        if len(self.planes) != len(faces) or len(self.segments) != len(faces):
            raise InputError("a facet model needs one plane and one segment per face")

    def __len__(self) -> int:
        return len(self.faces)

    @cached_property
    def edges(self) -> LoopEdges:
        """The directed edges of every loop (computed once: the model is frozen)."""
        return LoopEdges.of(self.faces)

    @cached_property
    def face_boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """The (f, 3) lowest and highest corners of each face's bounding box (once)."""
        points = self.vertices[self.edges.start]
        low = np.full((len(self.faces), 3), np.inf)
        high = np.full((len(self.faces), 3), -np.inf)
        np.minimum.at(low, self.edges.face, points)
        np.maximum.at(high, self.edges.face, points)
        return low, high

    def edge_uses(self) -> dict[tuple[int, int], int]:
        """Return how often each directed edge ``(a, b)`` is used by a loop."""
        return dict(Counter(zip(self.edges.start.tolist(), self.edges.end.tolist())))

    def is_watertight(self) -> bool:
        """Whether every edge is used once in each direction (a closed 2-manifold)."""
        size = len(self.vertices)
        forward = self.edges.start * size + self.edges.end
        keys, uses = np.unique(forward, return_counts=True)
        backward = self.edges.end * size + self.edges.start
        return bool((uses == 1).all() and np.isin(backward, keys).all())

    def volume(self) -> float:
        """Return the enclosed volume (divergence theorem over fan triangles)."""
        return float(self.face_volumes().sum())

    def face_volumes(self) -> np.ndarray:
        """Return the (f,) signed volume of each face's cone from the origin.

        Summed over a closed shell it is the volume the shell encloses (divergence
        theorem over each loop's fan of triangles from its first vertex).
        """
        e = self.edges
        p, q, apex = (self.vertices[v[e.fan]] for v in (e.start, e.end, e.first))
        cones = (np.cross(p, q) * apex).sum(axis=1)
        return np.bincount(e.face[e.fan], weights=cones, minlength=len(self.faces)) / 6.0

    def face_vertices(self, faces: list[int]) -> np.ndarray:
        """Return the distinct vertex indices the faces `faces` use, increasing."""
        loops = [loop for f in faces for loop in self.faces[f]]
        return np.unique(np.concatenate(loops)) if loops else np.zeros(0, dtype=np.int64)

    def shell_volumes(self, shells: list[list[int]]) -> list[float]:
        """Return the signed volume each shell (a list of faces) encloses.

        Positive for an outer shell, negative for the wall of a cavity (faces are
        oriented outward from the material).
        """
        cones = self.face_volumes()
        return [float(cones[shell].sum()) for shell in shells]

    def shells(self) -> list[list[int]]:
        """Return the faces of each shell: the classes of faces joined through shared edges.

        Returns
        -------
        list of list of int
            Face indices per shell, shells ordered by their first face.
        """
        e = self.edges
        undirected = np.minimum(e.start, e.end) * len(self.vertices) + np.maximum(e.start, e.end)
        order = np.argsort(undirected, kind="stable")
        key, face = undirected[order], e.face[order]
        same = key[1:] == key[:-1]
        root = component_roots(len(self.faces), face[:-1][same], face[1:][same])
        # Each component's root is its smallest face: shells by first face, faces rising.
        by_root = np.argsort(root, kind="stable")
        cuts = np.flatnonzero(np.diff(root[by_root])) + 1
        return [part.tolist() for part in np.split(by_root, cuts)] if len(root) else []

    def shell_genera(self, shells: list[list[int]] | None = None) -> list[int]:
        """Return the genus of each shell from its Euler characteristic.

        A face with ``h`` holes has Euler characteristic ``1 - h``, so a shell's is
        ``V - E + sum(1 - h)`` and its genus ``(2 - chi) / 2`` (0 for a sphere, 1 for a
        torus). A vertex where sheets of a shell only touch (a pinch) is counted once per
        sheet, as the surface it bounds has it: the genus is that of the surface with the
        pinches pulled apart.

        Parameters
        ----------
        shells : list of list of int, optional
            Faces per shell; default `shells`.

        Returns
        -------
        list of int
            One genus per shell.
        """
        shells = self.shells() if shells is None else shells
        chis = _euler_characteristics(self.faces, self.edges, shells)
        return [(2 - chi) // 2 for chi in chis]

    def solids(self) -> list[tuple[list[int], list[list[int]]]]:
        """Group the shells into solids: each outer shell with the cavities it encloses.

        An outer shell encloses a positive volume, a cavity's wall a negative one (faces
        are oriented outward from the material). A cavity goes to the smallest outer shell
        whose bounding box holds it (a solid is not nested in another's bounding box
        without being inside it, for the voxel-built models here).

        Returns
        -------
        list of (faces, cavities)
            The faces of each outer shell and the faces of each of its cavity shells,
            largest solid first; empty when no shell encloses a positive volume (an
            inside-out model).
        """
        shells = self.shells()
        volumes = self.shell_volumes(shells)
        boxes = []
        for shell in shells:
            points = self.vertices[self.face_vertices(shell)]
            boxes.append((points.min(axis=0), points.max(axis=0)))
        outer = sorted((n for n, v in enumerate(volumes) if v > 0), key=lambda n: -volumes[n])
        if not outer:
            return []
        cavities: dict[int, list[list[int]]] = {n: [] for n in outer}
        for n, volume in enumerate(volumes):
            if volume > 0:
                continue
            (lo, hi), holders = boxes[n], []
            for m in outer:
                if (boxes[m][0] <= lo).all() and (hi <= boxes[m][1]).all():
                    holders.append(m)
            if not holders:
                raise InputError("a cavity of the facet model lies in no solid")
            cavities[min(holders, key=lambda m: volumes[m])].append(shells[n])
        return [(shells[n], cavities[n]) for n in outer]

    def lattice_points(
        self, spacing: float, faces: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Return points spread over the faces: a square lattice in each face's plane.

        Parameters
        ----------
        spacing : float
            Distance between neighbouring points of a face's lattice, in model units.
        faces : (k,) int, optional
            The faces to cover (default all).

        Returns
        -------
        points : (p, 3) float64
            The lattice points inside each face (outer loop less its holes); a face
            narrower than `spacing` may hold none.
        face : (p,) int64
            The face each point lies on.
        """
        points, owners = [np.zeros((0, 3))], [np.zeros(0, dtype=np.int64)]
        lengths = np.linalg.norm(self.planes[:, :3], axis=1)
        normals = self.planes[:, :3] / lengths[:, None]
        frames = plane_bases(normals)
        origins = -(self.planes[:, 3] / lengths)[:, None] * normals
        chosen = range(len(self.faces)) if faces is None else np.asarray(faces).tolist()
        for index in chosen:
            loops, frame = self.faces[index], frames[index]
            polygon = [self.vertices[loop] @ frame.T for loop in loops]
            low, high = polygon[0].min(axis=0), polygon[0].max(axis=0)
            # Lattice offset by half a step from the box corner (off the box's own edges).
            u = np.arange(low[0] + spacing / 2, high[0], spacing)
            v = np.arange(low[1] + spacing / 2, high[1], spacing)
            grid = np.column_stack([np.repeat(u, len(v)), np.tile(v, len(u))])
            grid = grid[inside_loops(grid, polygon)]
            points.append(origins[index] + grid @ frame)
            owners.append(np.full(len(grid), index, dtype=np.int64))
        return np.concatenate(points), np.concatenate(owners)

    def max_plane_distance(self) -> float:
        """Return the largest distance of a face vertex from its face's plane."""
        worst = 0.0
        for face, plane in zip(self.faces, self.planes):
            for loop in face:
                gaps = np.abs(self.vertices[loop] @ plane[:3] + plane[3])
                worst = max(worst, float(gaps.max()))
        return worst


def inside_loops(points: np.ndarray, loops: list[np.ndarray]) -> np.ndarray:
    """Return whether each 2D point is inside a polygon with holes (even-odd rule).

    Parameters
    ----------
    points : (n, 2) float64
        The points, in the polygon's plane coordinates.
    loops : list of (k, 2) float64
        The outer loop and the holes, in any orientation.

    Returns
    -------
    (n,) bool
        Inside the outer loop and outside every hole (points on an edge go either way).
    """
    points = np.ascontiguousarray(np.reshape(points, (-1, 2)), dtype=np.float64)
    if len(loops) == 0:
        return np.zeros(len(points), dtype=bool)
    xy = np.ascontiguousarray(np.concatenate(loops), dtype=np.float64)
    starts = np.concatenate([[0], np.cumsum([len(loop) for loop in loops])]).astype(np.int64)
    return _core.inside_loops(points, xy, starts)
