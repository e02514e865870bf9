"""Type stubs of the Rust core (facetize._core); see core/src/bindings.rs."""

import numpy as np
import numpy.typing as npt

__version__: str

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
    occupancy: npt.NDArray[np.bool_],
    shape: tuple[int, int, int],
    planes: npt.NDArray[np.int64],
) -> tuple[
    npt.NDArray[np.float64],
    npt.NDArray[np.uint32],
    npt.NDArray[np.uint64],
    npt.NDArray[np.uint64],
    npt.NDArray[np.uint32],
]: ...
