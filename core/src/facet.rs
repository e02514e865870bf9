//! Facets: planes + occupancy -> a watertight planar `Facets` model (arrangement route).
//! STUB: being written.

use crate::error::CoreResult;
use crate::grid::VoxelGrid;

/// A watertight polygonal model in doubled grid coordinates.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Facets {
    /// Vertex coordinates in doubled grid coordinates (voxel corner `i` at `X = 2 i`).
    pub vertices: Vec<[f64; 3]>,
    /// Per face, its loops of vertex indices: outer loop first, counter-clockwise seen
    /// from outside, then holes (clockwise).
    pub faces: Vec<Vec<Vec<u32>>>,
    /// Per face, the index of its plane in the `planes` argument of `build_facets`.
    pub face_plane: Vec<u32>,
}

/// Build the solid bounded by `planes` (rows `[a, b, c, d]`: `a X + b Y + c Z + d = 0`
/// in doubled grid coordinates, normal outward) whose cells agree with `grid`.
pub fn build_facets(_grid: &VoxelGrid, _planes: &[[i64; 4]]) -> CoreResult<Facets> {
    todo!()
}
