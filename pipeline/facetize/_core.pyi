"""Type stubs of the Rust core (facetize._core); see core/src/bindings.rs."""

import numpy as np
import numpy.typing as npt

__version__: str
MIN_SEGMENT_SIZE: int

def voxelise(
    vertices: npt.NDArray[np.float64],
    triangles: npt.NDArray[np.uint32],
    origin: tuple[float, float, float],
    pitch: float,
    shape: tuple[int, int, int],
) -> npt.NDArray[np.bool_]: ...
def surfels(
    occupancy: npt.NDArray[np.bool_], shape: tuple[int, int, int]
) -> tuple[npt.NDArray[np.int32], npt.NDArray[np.uint8], npt.NDArray[np.uint32]]: ...
def segment_planes(
    voxel: npt.NDArray[np.int32],
    dir: npt.NDArray[np.uint8],
    neighbours: npt.NDArray[np.uint32],
    num: int,
    den: int,
) -> tuple[
    npt.NDArray[np.uint32],
    npt.NDArray[np.int64],
    npt.NDArray[np.int64],
    npt.NDArray[np.int64],
    npt.NDArray[np.int64],
    npt.NDArray[np.uint64],
]: ...
def build_facets(
    words: npt.NDArray[np.uint64],
    shape: tuple[int, int, int],
    planes: npt.NDArray[np.int64],
    regions: npt.NDArray[np.int64] | None = None,
    max_cells: int | None = None,
    genus: int | None = None,
) -> tuple[
    npt.NDArray[np.float64],
    npt.NDArray[np.uint32],
    npt.NDArray[np.uint64],
    npt.NDArray[np.uint64],
    npt.NDArray[np.uint32],
]: ...

_Points = npt.NDArray[np.int64]

class PlaneRecognizer:
    def __init__(
        self, kind: str, axis: int | None, num: int, den: int, algorithm: str
    ) -> None: ...
    def extend(self, x: int, y: int, z: int) -> bool: ...
    def extend_many(self, points: _Points) -> bool: ...
    def is_extendable(self, x: int, y: int, z: int) -> bool: ...
    def plane(self) -> tuple[int, int, int, int, int] | None: ...
    def copy(self) -> PlaneRecognizer: ...
    def points(self) -> list[tuple[int, int, int]]: ...
    def preimage(self, axis: int) -> list[tuple[int, int, int]] | None: ...
    def simplest_normal(self) -> tuple[int, int, int] | None: ...
    def memory(self) -> tuple[int, int]: ...
    def __len__(self) -> int: ...

def is_digital_plane(points: _Points, kind: str, axis: int | None, num: int, den: int) -> bool: ...
def best_rational(num: int, den: int, max_den: int) -> tuple[int, int]: ...
def lattice_width(points: _Points) -> tuple[int, tuple[int, int, int]]: ...
def surface_components(
    voxel: npt.NDArray[np.int32],
    dir: npt.NDArray[np.uint8],
    neighbours: npt.NDArray[np.uint32],
) -> tuple[npt.NDArray[np.uint32], npt.NDArray[np.int64]]: ...
def pad_words(
    words: npt.NDArray[np.uint64],
    shape: tuple[int, int, int],
    before: list[int],
    after: list[int],
) -> npt.NDArray[np.uint64]: ...
def inside_loops(
    points: npt.NDArray[np.float64],
    xy: npt.NDArray[np.float64],
    starts: npt.NDArray[np.int64],
) -> npt.NDArray[np.bool_]: ...

class SurfelCentres:
    def __init__(self, voxel: npt.NDArray[np.int32], dir: npt.NDArray[np.uint8]) -> None: ...
    def nearest(
        self, points: npt.NDArray[np.float64]
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.uint32]]: ...
    def any_within(
        self, points: npt.NDArray[np.float64], radius: float
    ) -> npt.NDArray[np.bool_]: ...
    def within_each(
        self, points: npt.NDArray[np.float64], radius: float
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.uint32]]: ...
    def __len__(self) -> int: ...
