//! Voxelisation: a closed, oriented triangle mesh -> `VoxelGrid` (centre-inside rule).
//! STUB: being written (see the helper prompt in the issue-2 work).

use crate::error::CoreResult;
use crate::grid::VoxelGrid;

/// Voxel `(i, j, k)` is set iff its centre `origin + (index + 0.5) * pitch` is inside
/// the closed mesh (scanline parity along z, exact predicates, half-open tie-break).
pub fn voxelise(
    _vertices: &[[f64; 3]],
    _triangles: &[[u32; 3]],
    _origin: [f64; 3],
    _pitch: f64,
    _shape: [usize; 3],
) -> CoreResult<VoxelGrid> {
    todo!()
}
