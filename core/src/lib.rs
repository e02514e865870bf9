//! facetize core: exact voxelisation, digital surfaces, digital-plane segmentation and
//! planar facets. Each stage lives in its own module and is pure Rust; this file only
//! declares the modules and, behind the `python` feature, the PyO3 bindings.

/// mimalloc keeps freed pages for reuse: the segmentation and facet stages allocate and
/// drop many large vectors, which with the system allocator cost fresh zeroed pages
/// (page faults were a sixth of the segmentation's time).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

pub mod error;
pub mod exact;
pub mod facet;
pub mod grid;
mod hash;
pub mod plane;
pub mod polygon2d;
mod queue;
pub mod segment;
pub mod surface;
pub mod topology;
pub mod voxel;
pub mod winding;

#[cfg(test)]
mod testing;

#[cfg(feature = "python")]
mod bindings;

pub mod lattice;
pub mod nearest;
