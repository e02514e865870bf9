"""The neutral types between stages: plain numpy arrays in frozen dataclasses.

`Mesh` -> `VoxelGrid` -> `Surfels` -> `Segmentation` -> `FacetModel`. Every type checks
its arrays once, in ``__post_init__``, so a stage can trust what it is given.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import InputError

#: Unit step from a surfel's inner voxel to its outer voxel, by direction index.
DIRECTIONS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.int64
)

Thickness = tuple[int, int]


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

    def boundary_edge_count(self) -> int:
        """Return how many directed edges have no opposite twin (0 for a closed mesh)."""
        t = self.triangles
        edges = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
        forward = {tuple(e) for e in edges.tolist()}
        return sum((b, a) not in forward for a, b in forward)

    def is_closed(self) -> bool:
        """Whether every edge is shared by two triangles of opposite orientation."""
        return self.boundary_edge_count() == 0


@dataclass(frozen=True)
class VoxelGrid:
    """A voxel model: voxel ``(i, j, k)`` is set iff its centre is inside the solid.

    Attributes
    ----------
    origin : (3,) float64
        Corner of voxel ``(0, 0, 0)``; voxel centres are ``origin + (index + 0.5) * pitch``.
    pitch : float
        Edge length of a voxel, in model units.
    occupancy : (nx, ny, nz) bool
        Which voxels are set.
    """

    origin: np.ndarray
    pitch: float
    occupancy: np.ndarray

    def __post_init__(self) -> None:
        origin = _array(self.origin, np.float64, 1, 3, "grid origin")
        occupancy = np.asarray(self.occupancy)
        if occupancy.ndim != 3:
            raise InputError(f"occupancy must be 3-dimensional, got shape {occupancy.shape}")
        occupancy = occupancy.astype(bool, copy=False)
        occupancy.setflags(write=False)
        pitch = float(self.pitch)
        if not np.isfinite(pitch) or pitch <= 0:
            raise InputError(f"pitch must be a positive finite number, got {self.pitch}")
        if not np.isfinite(origin).all():
            raise InputError("grid origin has a NaN or infinite coordinate")
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "pitch", pitch)
        object.__setattr__(self, "occupancy", occupancy)

    @property
    def shape(self) -> tuple[int, int, int]:
        """Grid size ``(nx, ny, nz)`` in voxels."""
        nx, ny, nz = self.occupancy.shape
        return (int(nx), int(ny), int(nz))

    def count(self) -> int:
        """Return the number of set voxels."""
        return int(np.count_nonzero(self.occupancy))

    def volume(self) -> float:
        """Return the volume of the set voxels, in model units cubed."""
        return self.count() * self.pitch**3

    def flat_x_fastest(self) -> np.ndarray:
        """Return the occupancy as a flat bool array, x fastest (the core's layout)."""
        return np.ascontiguousarray(self.occupancy.ravel(order="F"))

    @classmethod
    def from_flat_x_fastest(
        cls, flat: np.ndarray, shape: tuple[int, int, int], origin: np.ndarray, pitch: float
    ) -> VoxelGrid:
        """Build a grid from the core's flat x-fastest layout."""
        return cls(origin, pitch, np.asarray(flat, dtype=bool).reshape(shape, order="F"))

    def to_model(self, doubled: np.ndarray) -> np.ndarray:
        """Map doubled grid coordinates (voxel corner ``i`` at ``2 i``) to model space."""
        return self.origin + np.asarray(doubled, dtype=np.float64) * (self.pitch / 2.0)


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

    def centres(self) -> np.ndarray:
        """Return the (n, 3) float64 surfel centres in model space."""
        doubled = 2 * self.voxel.astype(np.int64) + 1 + DIRECTIONS[self.direction]
        return self.grid.to_model(doubled)

    def normals(self) -> np.ndarray:
        """Return the (n, 3) float64 outward unit normals of the surfels."""
        return DIRECTIONS[self.direction].astype(np.float64)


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
        grid = self.surfels.grid
        n = self.normals.astype(np.float64)
        # normal . (2 (x - origin) / pitch) + offset = 0, rescaled to a unit normal.
        d = self.offsets - (2.0 / grid.pitch) * (n @ grid.origin)
        scale = (2.0 / grid.pitch) * np.linalg.norm(n, axis=1)
        return np.column_stack([n * (2.0 / grid.pitch), d]) / scale[:, None]


def area_vector(points: np.ndarray) -> np.ndarray:
    """Return the (3,) float64 area vector of a closed planar polygon (Newell's method).

    It points to where the loop turns counter-clockwise, and its length is the area.
    """
    return np.cross(points, np.roll(points, -1, axis=0)).sum(axis=0) / 2.0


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
        Per face the segment (label of the `Segmentation`) it comes from, or -1.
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

    def edge_uses(self) -> dict[tuple[int, int], int]:
        """Return how often each directed edge ``(a, b)`` is used by a loop."""
        uses: dict[tuple[int, int], int] = {}
        for face in self.faces:
            for loop in face:
                for a, b in zip(loop.tolist(), np.roll(loop, -1).tolist()):
                    uses[(a, b)] = uses.get((a, b), 0) + 1
        return uses

    def is_watertight(self) -> bool:
        """Whether every edge is used once in each direction (a closed 2-manifold)."""
        uses = self.edge_uses()
        return all(n == 1 and uses.get((b, a)) == 1 for (a, b), n in uses.items())

    def volume(self) -> float:
        """Return the enclosed volume (divergence theorem over fan triangles)."""
        total = 0.0
        for face in self.faces:
            for loop in face:
                p = self.vertices[loop]
                total += float((np.cross(p[1:-1], p[2:]) @ p[0]).sum())
        return total / 6.0

    def max_plane_distance(self) -> float:
        """Return the largest distance of a face vertex from its face's plane."""
        worst = 0.0
        for face, plane in zip(self.faces, self.planes):
            for loop in face:
                gaps = np.abs(self.vertices[loop] @ plane[:3] + plane[3])
                worst = max(worst, float(gaps.max()))
        return worst
