//! Segmentation: `Surfels` -> digital-plane segments and one fitted plane each.
//! STUB: being written.

use crate::error::CoreResult;
use crate::surface::Surfels;

/// One segment's plane.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SegmentPlane {
    /// Fitted real plane in doubled grid coordinates (voxel corner `i` at `X = 2 i`):
    /// `normal . X + offset = 0`, `normal` outward, integer, gcd-reduced.
    pub normal: [i64; 3],
    pub offset: i64,
    /// Digital plane on the inner voxels of the segment: `(a, b, c, mu)` with
    /// `0 <= a i + b j + c k + mu < bound` for every inner voxel `(i, j, k)`.
    pub digital: [i64; 4],
    pub bound: i64,
    /// Number of surfels in the segment.
    pub size: usize,
}

/// A label per surfel and one plane per label.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Segmentation {
    pub labels: Vec<u32>,
    pub planes: Vec<SegmentPlane>,
}

/// Segment `surfels` into digital planes of thickness `num/den` times the naive one.
pub fn segment_planes(_surfels: &Surfels, _num: u32, _den: u32) -> CoreResult<Segmentation> {
    todo!()
}
