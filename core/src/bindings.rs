//! PyO3 bindings: borrow numpy arrays, release the GIL, call one stage, wrap the result.
//! Shapes and dtypes are checked on the Python side (`facetize.types`); here they are
//! only re-checked where a wrong one would be undefined behaviour.

use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;

use crate::error::CoreError;
use crate::grid::VoxelGrid;
use crate::surface::Surfels;

pyo3::import_exception!(facetize.errors, InputError);
pyo3::import_exception!(facetize.errors, ResourceError);
pyo3::import_exception!(facetize.errors, InternalError);

impl From<CoreError> for PyErr {
    fn from(err: CoreError) -> PyErr {
        let message = err.to_string();
        match err {
            CoreError::InvalidInput(_) => InputError::new_err(message),
            CoreError::TooManyPlanes { .. } | CoreError::Overflow(_) => {
                ResourceError::new_err(message)
            }
            CoreError::Internal(_) => InternalError::new_err(message),
        }
    }
}

fn grid_from(occupancy: &PyReadonlyArray1<'_, bool>, shape: [usize; 3]) -> PyResult<VoxelGrid> {
    let values = occupancy.as_slice()?;
    if values.len() != shape[0] * shape[1] * shape[2] {
        return Err(CoreError::InvalidInput(format!(
            "occupancy has {} values, shape {:?} needs {}",
            values.len(),
            shape,
            shape[0] * shape[1] * shape[2]
        ))
        .into());
    }
    Ok(VoxelGrid::from_bools(shape, values))
}

fn rows<const N: usize, T: Copy + numpy::Element>(
    a: &PyReadonlyArray2<'_, T>,
) -> PyResult<Vec<[T; N]>> {
    let view = a.as_array();
    if view.ncols() != N {
        return Err(
            CoreError::InvalidInput(format!("expected {N} columns, got {}", view.ncols())).into(),
        );
    }
    Ok(view
        .rows()
        .into_iter()
        .map(|r| std::array::from_fn(|c| r[c]))
        .collect())
}

fn to_array2<'py, const N: usize, T: Copy + numpy::Element>(
    py: Python<'py>,
    data: &[[T; N]],
) -> Bound<'py, PyArray2<T>> {
    let flat: Vec<T> = data.iter().flat_map(|r| r.iter().copied()).collect();
    Array2::from_shape_vec((data.len(), N), flat)
        .expect("rows of N values")
        .into_pyarray(py)
}

/// voxelise(vertices, triangles, origin, pitch, shape) -> flat bool occupancy, x fastest.
#[pyfunction]
fn voxelise<'py>(
    py: Python<'py>,
    vertices: PyReadonlyArray2<'py, f64>,
    triangles: PyReadonlyArray2<'py, u32>,
    origin: [f64; 3],
    pitch: f64,
    shape: [usize; 3],
) -> PyResult<Bound<'py, PyArray1<bool>>> {
    let vertices = rows::<3, f64>(&vertices)?;
    let triangles = rows::<3, u32>(&triangles)?;
    let grid = py.detach(|| crate::voxel::voxelise(&vertices, &triangles, origin, pitch, shape))?;
    Ok(Array1::from_vec(grid.to_bools()).into_pyarray(py))
}

type SurfelArrays<'py> = (
    Bound<'py, PyArray2<i32>>,
    Bound<'py, PyArray1<u8>>,
    Bound<'py, PyArray2<u32>>,
);

/// surfels(occupancy, shape) -> (voxel (n, 3) int32, dir (n,) uint8, neighbours (n, 4) uint32).
#[pyfunction]
fn surfels<'py>(
    py: Python<'py>,
    occupancy: PyReadonlyArray1<'py, bool>,
    shape: [usize; 3],
) -> PyResult<SurfelArrays<'py>> {
    let grid = grid_from(&occupancy, shape)?;
    let s = py.detach(|| crate::surface::surfels(&grid));
    Ok((
        to_array2(py, &s.voxel),
        Array1::from_vec(s.dir).into_pyarray(py),
        to_array2(py, &s.neighbours),
    ))
}

type SegmentArrays<'py> = (
    Bound<'py, PyArray1<u32>>,
    Bound<'py, PyArray2<i64>>,
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray2<i64>>,
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray1<u64>>,
);

/// segment_planes(voxel, dir, neighbours, num, den) ->
/// (labels, normals (s, 3), offsets (s,), digital (s, 4), bounds (s,), sizes (s,)).
#[pyfunction]
fn segment_planes<'py>(
    py: Python<'py>,
    voxel: PyReadonlyArray2<'py, i32>,
    dir: PyReadonlyArray1<'py, u8>,
    neighbours: PyReadonlyArray2<'py, u32>,
    num: u32,
    den: u32,
) -> PyResult<SegmentArrays<'py>> {
    let s = Surfels {
        voxel: rows::<3, i32>(&voxel)?,
        dir: dir.as_slice()?.to_vec(),
        neighbours: rows::<4, u32>(&neighbours)?,
    };
    if s.dir.len() != s.voxel.len() || s.neighbours.len() != s.voxel.len() {
        return Err(CoreError::InvalidInput("surfel arrays differ in length".into()).into());
    }
    let seg = py.detach(|| crate::segment::segment_planes(&s, num, den))?;
    let normals: Vec<[i64; 3]> = seg.planes.iter().map(|p| p.normal).collect();
    let digital: Vec<[i64; 4]> = seg.planes.iter().map(|p| p.digital).collect();
    Ok((
        Array1::from_vec(seg.labels).into_pyarray(py),
        to_array2(py, &normals),
        Array1::from_iter(seg.planes.iter().map(|p| p.offset)).into_pyarray(py),
        to_array2(py, &digital),
        Array1::from_iter(seg.planes.iter().map(|p| p.bound)).into_pyarray(py),
        Array1::from_iter(seg.planes.iter().map(|p| p.size as u64)).into_pyarray(py),
    ))
}

type FacetArrays<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<u32>>,
    Bound<'py, PyArray1<u64>>,
    Bound<'py, PyArray1<u64>>,
    Bound<'py, PyArray1<u32>>,
);

/// build_facets(occupancy, shape, planes (p, 4) int64) ->
/// (vertices (v, 3), loop_vertices, loop_starts, face_loop_starts, face_plane).
/// Loop `l` is `loop_vertices[loop_starts[l]:loop_starts[l + 1]]`; face `f` owns loops
/// `face_loop_starts[f]:face_loop_starts[f + 1]`.
#[pyfunction]
fn build_facets<'py>(
    py: Python<'py>,
    occupancy: PyReadonlyArray1<'py, bool>,
    shape: [usize; 3],
    planes: PyReadonlyArray2<'py, i64>,
) -> PyResult<FacetArrays<'py>> {
    let grid = grid_from(&occupancy, shape)?;
    let planes = rows::<4, i64>(&planes)?;
    let facets = py.detach(|| crate::facet::build_facets(&grid, &planes))?;
    let mut loop_vertices = Vec::new();
    let mut loop_starts = vec![0u64];
    let mut face_loop_starts = vec![0u64];
    for face in &facets.faces {
        for lp in face {
            loop_vertices.extend_from_slice(lp);
            loop_starts.push(loop_vertices.len() as u64);
        }
        face_loop_starts.push((loop_starts.len() - 1) as u64);
    }
    Ok((
        to_array2(py, &facets.vertices),
        Array1::from_vec(loop_vertices).into_pyarray(py),
        Array1::from_vec(loop_starts).into_pyarray(py),
        Array1::from_vec(face_loop_starts).into_pyarray(py),
        Array1::from_vec(facets.face_plane).into_pyarray(py),
    ))
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(voxelise, m)?)?;
    m.add_function(wrap_pyfunction!(surfels, m)?)?;
    m.add_function(wrap_pyfunction!(segment_planes, m)?)?;
    m.add_function(wrap_pyfunction!(build_facets, m)?)?;
    Ok(())
}
