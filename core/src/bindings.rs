//! PyO3 bindings: borrow numpy arrays, release the GIL, call one stage, wrap the result.
//! Shapes and dtypes are checked on the Python side (`facetize.types`); here they are
//! only re-checked where a wrong one would be undefined behaviour.

use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use std::borrow::Cow;

use crate::error::CoreError;
use crate::grid::VoxelGrid;
use crate::plane::chord::ChordRecognizer;
use crate::plane::coba::CobaRecognizer;
use crate::plane::{Axis, DigitalPlane, PlaneKind, PlaneRecognizer as _};
use crate::plane::{SurfelPlaneRecognizer, NO_DIRECTION};
use crate::surface::Surfels;

pyo3::import_exception!(facetize.errors, InputError);
pyo3::import_exception!(facetize.errors, ResourceError);
pyo3::import_exception!(facetize.errors, InternalError);

impl From<CoreError> for PyErr {
    fn from(err: CoreError) -> PyErr {
        let message = err.to_string();
        match err {
            CoreError::InvalidInput(_) => InputError::new_err(message),
            CoreError::TooManyPlanes { .. }
            | CoreError::TooManyCells { .. }
            | CoreError::Overflow(_) => ResourceError::new_err(message),
            CoreError::Internal(_) => InternalError::new_err(message),
        }
    }
}

/// The core's grid from `facetize.VoxelGrid.words` (bit-packed, x fastest).
fn grid_from(words: &PyReadonlyArray1<'_, u64>, shape: [usize; 3]) -> PyResult<VoxelGrid> {
    let words = words.as_slice()?.to_vec();
    let found = words.len();
    VoxelGrid::from_words(shape, words).ok_or_else(|| {
        CoreError::InvalidInput(format!(
            "{found} occupancy words do not hold a grid of shape {shape:?} (or bits are set \
             past its last voxel)"
        ))
        .into()
    })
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

/// The signature both voxelisers share (`voxel::voxelise`, `winding::voxelise_winding`).
type Voxeliser =
    fn(&[[f64; 3]], &[[u32; 3]], [f64; 3], f64, [usize; 3]) -> crate::error::CoreResult<VoxelGrid>;

/// Run `voxeliser` on numpy arrays without the GIL; its grid's words as a numpy array.
fn voxelise_with<'py>(
    py: Python<'py>,
    voxeliser: Voxeliser,
    vertices: PyReadonlyArray2<'py, f64>,
    triangles: PyReadonlyArray2<'py, u32>,
    origin: [f64; 3],
    pitch: f64,
    shape: [usize; 3],
) -> PyResult<Bound<'py, PyArray1<u64>>> {
    let vertices = rows::<3, f64>(&vertices)?;
    let triangles = rows::<3, u32>(&triangles)?;
    let grid = py.detach(|| voxeliser(&vertices, &triangles, origin, pitch, shape))?;
    Ok(Array1::from_vec(grid.into_words()).into_pyarray(py))
}

/// voxelise(vertices, triangles, origin, pitch, shape) -> occupancy words (bit-packed,
/// x fastest: voxel n is bit n % 64 of word n / 64).
#[pyfunction]
fn voxelise<'py>(
    py: Python<'py>,
    vertices: PyReadonlyArray2<'py, f64>,
    triangles: PyReadonlyArray2<'py, u32>,
    origin: [f64; 3],
    pitch: f64,
    shape: [usize; 3],
) -> PyResult<Bound<'py, PyArray1<u64>>> {
    let voxeliser: Voxeliser = crate::voxel::voxelise;
    voxelise_with(py, voxeliser, vertices, triangles, origin, pitch, shape)
}

/// voxelise_winding(vertices, triangles, origin, pitch, shape) -> occupancy words, by
/// generalised winding number >= 1/2 (meshes that are not closed).
#[pyfunction]
fn voxelise_winding<'py>(
    py: Python<'py>,
    vertices: PyReadonlyArray2<'py, f64>,
    triangles: PyReadonlyArray2<'py, u32>,
    origin: [f64; 3],
    pitch: f64,
    shape: [usize; 3],
) -> PyResult<Bound<'py, PyArray1<u64>>> {
    let voxeliser: Voxeliser = crate::winding::voxelise_winding;
    voxelise_with(py, voxeliser, vertices, triangles, origin, pitch, shape)
}

/// mesh_is_closed(triangles) -> every edge used once in each direction.
#[pyfunction]
fn mesh_is_closed(py: Python<'_>, triangles: PyReadonlyArray2<'_, u32>) -> PyResult<bool> {
    let triangles = rows::<3, u32>(&triangles)?;
    Ok(py.detach(|| crate::winding::mesh_is_closed(&triangles)))
}

/// count_set(words) -> number of set bits (set voxels of a grid's words).
#[pyfunction]
fn count_set(words: PyReadonlyArray1<'_, u64>) -> PyResult<u64> {
    Ok(words
        .as_slice()?
        .iter()
        .map(|w| w.count_ones() as u64)
        .sum())
}

/// pad_words(words, shape, before, after) -> words of the grid with `before[a]` empty
/// layers before and `after[a]` after it on each axis.
#[pyfunction]
fn pad_words<'py>(
    py: Python<'py>,
    words: PyReadonlyArray1<'py, u64>,
    shape: [usize; 3],
    before: [usize; 3],
    after: [usize; 3],
) -> PyResult<Bound<'py, PyArray1<u64>>> {
    let grid = grid_from(&words, shape)?;
    let padded = py.detach(|| grid.padded(before, after));
    Ok(Array1::from_vec(padded.into_words()).into_pyarray(py))
}

type SurfelArrays<'py> = (
    Bound<'py, PyArray2<i32>>,
    Bound<'py, PyArray1<u8>>,
    Bound<'py, PyArray2<u32>>,
);

/// surfels(words, shape) -> (voxel (n, 3) int32, dir (n,) uint8, neighbours (n, 4) uint32).
#[pyfunction]
fn surfels<'py>(
    py: Python<'py>,
    words: PyReadonlyArray1<'py, u64>,
    shape: [usize; 3],
) -> PyResult<SurfelArrays<'py>> {
    let grid = grid_from(&words, shape)?;
    let s = py.detach(|| crate::surface::surfels(&grid));
    Ok((
        to_array2(py, &s.voxel),
        Array1::from_vec(s.dir).into_pyarray(py),
        to_array2(py, &s.neighbours),
    ))
}

/// The core's `Surfels` from the three arrays of `facetize.Surfels`.
fn surfels_from(
    voxel: &PyReadonlyArray2<'_, i32>,
    dir: &PyReadonlyArray1<'_, u8>,
    neighbours: &PyReadonlyArray2<'_, u32>,
) -> PyResult<Surfels> {
    let s = Surfels {
        voxel: rows::<3, i32>(voxel)?,
        dir: dir.as_slice()?.to_vec(),
        neighbours: rows::<4, u32>(neighbours)?,
    };
    let n = s.voxel.len();
    if s.dir.len() != n || s.neighbours.len() != n {
        return Err(CoreError::InvalidInput("surfel arrays differ in length".into()).into());
    }
    if s.neighbours.iter().flatten().any(|&k| k as usize >= n) {
        return Err(CoreError::InvalidInput("surfel neighbour index out of range".into()).into());
    }
    Ok(s)
}

type ComponentArrays<'py> = (Bound<'py, PyArray1<u32>>, Bound<'py, PyArray2<i64>>);

/// surface_components(voxel, dir, neighbours) -> (component per surfel (n,) uint32,
/// table (c, 7) int64 of [surfels, vertices, edges, euler, genus, volume, inner]).
#[pyfunction]
fn surface_components<'py>(
    py: Python<'py>,
    voxel: PyReadonlyArray2<'py, i32>,
    dir: PyReadonlyArray1<'py, u8>,
    neighbours: PyReadonlyArray2<'py, u32>,
) -> PyResult<ComponentArrays<'py>> {
    let s = surfels_from(&voxel, &dir, &neighbours)?;
    let (labels, comps) = py.detach(|| crate::topology::components(&s));
    let table: Vec<[i64; 7]> = comps
        .iter()
        .map(|c| {
            [
                c.surfels as i64,
                c.vertices as i64,
                c.edges as i64,
                c.euler,
                c.genus,
                c.volume,
                c.inner as i64,
            ]
        })
        .collect();
    Ok((
        Array1::from_vec(labels).into_pyarray(py),
        to_array2(py, &table),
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
    let s = surfels_from(&voxel, &dir, &neighbours)?;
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

/// build_facets(words, shape, planes (p, 4) int64, regions (p, 6) int64 or None) ->
/// (vertices (v, 3), loop_vertices, loop_starts, face_loop_starts, face_plane).
/// Loop `l` is `loop_vertices[loop_starts[l]:loop_starts[l + 1]]`; face `f` owns loops
/// `face_loop_starts[f]:face_loop_starts[f + 1]`. With `regions`, plane `n` only cuts the
/// cells meeting box `regions[n]` (doubled grid coordinates): the local complex. With
/// `genus` (the voxel surface's, summed over its components), cells are flipped while that
/// brings the result's genus closer to it, and solids cut off from their body are joined
/// back (`facet::build_facets_keeping`).
#[pyfunction]
#[pyo3(signature = (words, shape, planes, regions=None, max_cells=None, genus=None))]
fn build_facets<'py>(
    py: Python<'py>,
    words: PyReadonlyArray1<'py, u64>,
    shape: [usize; 3],
    planes: PyReadonlyArray2<'py, i64>,
    regions: Option<PyReadonlyArray2<'py, i64>>,
    max_cells: Option<usize>,
    genus: Option<i64>,
) -> PyResult<FacetArrays<'py>> {
    let grid = grid_from(&words, shape)?;
    let planes = rows::<4, i64>(&planes)?;
    let regions = regions.as_ref().map(rows::<6, i64>).transpose()?;
    let limit = max_cells.unwrap_or(crate::facet::MAX_CELLS);
    let facets = py.detach(|| match (&regions, genus) {
        (None, None) => crate::facet::build_facets(&grid, &planes),
        (Some(r), None) => crate::facet::build_facets_limited(&grid, &planes, r, limit),
        (r, Some(g)) => crate::facet::build_facets_keeping(&grid, &planes, r.as_deref(), limit, g),
    })?;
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

/// The surfel-centre index of `voxel` and `dir` (checked to have one direction each).
fn centre_index(
    voxel: &PyReadonlyArray2<'_, i32>,
    dir: &PyReadonlyArray1<'_, u8>,
) -> PyResult<crate::nearest::PointIndex> {
    let voxel = rows::<3, i32>(voxel)?;
    let dir = dir.as_slice()?;
    if dir.len() != voxel.len() {
        return Err(CoreError::InvalidInput("surfel arrays differ in length".into()).into());
    }
    if let Some(d) = dir.iter().find(|&&d| d >= 6) {
        return Err(CoreError::InvalidInput(format!("surfel direction {d} is not in 0..6")).into());
    }
    Ok(crate::nearest::PointIndex::new(
        crate::nearest::surfel_centres(&voxel, dir),
    ))
}

type NearestArrays<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<u32>>);
type WithinArrays<'py> = (Bound<'py, PyArray1<i64>>, Bound<'py, PyArray1<u32>>);

/// SurfelCentres(voxel, dir): the bucket index of the surfel centres (doubled grid
/// coordinates), built once per surface: the facet stage queries it a dozen times per
/// model, and building it costs as much as a query of the surface's own size.
#[pyclass(name = "SurfelCentres", module = "facetize._core", frozen)]
struct PySurfelCentres {
    index: crate::nearest::PointIndex,
}

#[pymethods]
impl PySurfelCentres {
    #[new]
    fn new(voxel: PyReadonlyArray2<'_, i32>, dir: PyReadonlyArray1<'_, u8>) -> PyResult<Self> {
        Ok(PySurfelCentres {
            index: centre_index(&voxel, &dir)?,
        })
    }

    /// nearest(points (q, 3) float64 in doubled grid coordinates) -> (distance (q,)
    /// float64 in doubled units, surfel (q,) uint32) of the nearest surfel centre to each
    /// point (ties: the smallest surfel index).
    fn nearest<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<NearestArrays<'py>> {
        let points = rows::<3, f64>(&points)?;
        let index = &self.index;
        let (distance, nearest) = py.detach(|| index.nearest_all(&points));
        Ok((
            Array1::from_vec(distance).into_pyarray(py),
            Array1::from_vec(nearest).into_pyarray(py),
        ))
    }

    /// any_within(points (q, 3) float64 doubled, radius doubled) -> (q,) bool: whether
    /// some surfel centre lies within `radius` of each point (inclusive).
    fn any_within<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        radius: f64,
    ) -> PyResult<Bound<'py, PyArray1<bool>>> {
        let points = rows::<3, f64>(&points)?;
        let index = &self.index;
        let near = py.detach(|| index.any_within_all(&points, radius));
        Ok(Array1::from_vec(near).into_pyarray(py))
    }

    /// within_each(points (q, 3) float64 doubled, radius doubled) -> (starts (q + 1,)
    /// int64, found (k,) uint32): the surfels whose centre is within `radius` of point
    /// `i` are `found[starts[i]:starts[i + 1]]`, increasing.
    fn within_each<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        radius: f64,
    ) -> PyResult<WithinArrays<'py>> {
        let points = rows::<3, f64>(&points)?;
        let index = &self.index;
        let (starts, found) = py.detach(|| index.within_each(&points, radius));
        let starts: Vec<i64> = starts.into_iter().map(|s| s as i64).collect();
        Ok((
            Array1::from_vec(starts).into_pyarray(py),
            Array1::from_vec(found).into_pyarray(py),
        ))
    }

    fn __len__(&self) -> usize {
        self.index.len()
    }
}

/// inside_loops(points (n, 2) float64, xy (m, 2) float64, starts (k + 1,) int64) ->
/// (n,) bool: whether each point is inside the polygon with holes whose loops are
/// `xy[starts[i]:starts[i + 1]]` (even-odd rule; `crate::polygon2d`).
#[pyfunction]
fn inside_loops<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    xy: PyReadonlyArray2<'py, f64>,
    starts: PyReadonlyArray1<'py, i64>,
) -> PyResult<Bound<'py, PyArray1<bool>>> {
    let points = rows::<2, f64>(&points)?;
    let xy = rows::<2, f64>(&xy)?;
    let starts = starts.as_slice()?;
    let monotone = starts.windows(2).all(|w| w[0] <= w[1]);
    if starts.first() != Some(&0) || !monotone || *starts.last().unwrap() as usize != xy.len() {
        return Err(CoreError::InvalidInput(
            "loop starts must rise from 0 to the number of loop vertices".into(),
        )
        .into());
    }
    let starts: Vec<usize> = starts.iter().map(|&s| s as usize).collect();
    let inside = py.detach(|| crate::polygon2d::inside_loops(&points, &xy, &starts));
    Ok(Array1::from_vec(inside).into_pyarray(py))
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("MIN_SEGMENT_SIZE", crate::segment::MIN_SEGMENT_SIZE)?;
    m.add_function(wrap_pyfunction!(voxelise, m)?)?;
    m.add_function(wrap_pyfunction!(count_set, m)?)?;
    m.add_function(wrap_pyfunction!(pad_words, m)?)?;
    m.add_function(wrap_pyfunction!(voxelise_winding, m)?)?;
    m.add_function(wrap_pyfunction!(mesh_is_closed, m)?)?;
    m.add_function(wrap_pyfunction!(surfels, m)?)?;
    m.add_function(wrap_pyfunction!(surface_components, m)?)?;
    m.add_function(wrap_pyfunction!(segment_planes, m)?)?;
    m.add_function(wrap_pyfunction!(build_facets, m)?)?;
    m.add_class::<PySurfelCentres>()?;
    m.add_function(wrap_pyfunction!(inside_loops, m)?)?;
    m.add_class::<PyPlaneRecognizer>()?;
    m.add_function(wrap_pyfunction!(is_digital_plane, m)?)?;
    m.add_function(wrap_pyfunction!(best_rational, m)?)?;
    m.add_function(wrap_pyfunction!(lattice_width, m)?)?;
    Ok(())
}

// ------------------------------------------------------------------ plane recognition

fn kind_of(kind: &str) -> PyResult<PlaneKind> {
    match kind {
        "naive" => Ok(PlaneKind::Naive),
        "standard" => Ok(PlaneKind::Standard),
        other => Err(PyValueError::new_err(format!(
            "kind must be 'naive' or 'standard', got {other:?}"
        ))),
    }
}

fn axis_of(axis: Option<usize>) -> PyResult<Option<Axis>> {
    match axis {
        None => Ok(None),
        Some(0) => Ok(Some(Axis::X)),
        Some(1) => Ok(Some(Axis::Y)),
        Some(2) => Ok(Some(Axis::Z)),
        Some(other) => Err(PyValueError::new_err(format!(
            "axis must be 0, 1, 2 or None, got {other}"
        ))),
    }
}

/// An (n, 3) int64 array as points: borrowed without a copy when C-contiguous, else
/// copied row by row (still without a Python loop).
fn points_of<'a>(points: &'a PyReadonlyArray2<'_, i64>) -> PyResult<Cow<'a, [[i64; 3]]>> {
    let view = points.as_array();
    if view.ncols() != 3 {
        return Err(PyValueError::new_err(format!(
            "points must be an (n, 3) array, got {} columns",
            view.ncols()
        )));
    }
    let rows: Cow<'a, [[i64; 3]]> = match points.as_slice().map(|flat| flat.as_chunks::<3>()) {
        Ok((rows, [])) => Cow::Borrowed(rows),
        _ => Cow::Owned(
            view.rows()
                .into_iter()
                .map(|r| [r[0], r[1], r[2]])
                .collect(),
        ),
    };
    let largest = rows.as_flattened().iter().map(|v| v.unsigned_abs()).max();
    check_range(largest.unwrap_or(0))?;
    Ok(rows)
}

/// Largest absolute coordinate the recognisers take from Python (exact answers there).
const COORDINATE_LIMIT: u64 = 1 << 20;

fn check_range(largest_abs: u64) -> PyResult<()> {
    if largest_abs > COORDINATE_LIMIT {
        return Err(PyValueError::new_err(format!(
            "point coordinates must be within +-{COORDINATE_LIMIT} (2^20), got {largest_abs}"
        )));
    }
    Ok(())
}

fn check_point(p: [i64; 3]) -> PyResult<[i64; 3]> {
    check_range(p.iter().map(|v| v.unsigned_abs()).max().unwrap_or(0))?;
    Ok(p)
}

type PlaneTuple = (i64, i64, i64, i64, i64);

fn plane_tuple(plane: DigitalPlane) -> PlaneTuple {
    let [a, b, c] = plane.normal;
    (a, b, c, plane.mu, plane.bound)
}

#[derive(Clone)]
enum AnyRecognizer {
    Coba(CobaRecognizer),
    Chord(ChordRecognizer),
}

macro_rules! dispatch {
    ($self:expr, $r:ident => $body:expr) => {
        match $self {
            AnyRecognizer::Coba($r) => $body,
            AnyRecognizer::Chord($r) => $body,
        }
    };
}

/// PlaneRecognizer(kind, axis, num, den, algorithm): an exact incremental recogniser.
#[pyclass(name = "PlaneRecognizer", module = "facetize._core")]
#[derive(Clone)]
struct PyPlaneRecognizer {
    inner: AnyRecognizer,
    kind: PlaneKind,
    num: u32,
    den: u32,
}

#[pymethods]
impl PyPlaneRecognizer {
    #[new]
    fn new(kind: &str, axis: Option<usize>, num: u32, den: u32, algorithm: &str) -> PyResult<Self> {
        let (kind, axis) = (kind_of(kind)?, axis_of(axis)?);
        let inner = match algorithm {
            "coba" => AnyRecognizer::Coba(CobaRecognizer::new(kind, axis, num, den)?),
            "chord" => AnyRecognizer::Chord(ChordRecognizer::new(kind, axis, num, den)?),
            other => {
                return Err(PyValueError::new_err(format!(
                    "algorithm must be 'coba' or 'chord', got {other:?}"
                )))
            }
        };
        Ok(PyPlaneRecognizer {
            inner,
            kind,
            num,
            den,
        })
    }

    fn extend(&mut self, x: i64, y: i64, z: i64) -> PyResult<bool> {
        let p = check_point([x, y, z])?;
        Ok(dispatch!(&mut self.inner, r => r.extend(p))?)
    }

    fn extend_many(&mut self, py: Python<'_>, points: PyReadonlyArray2<'_, i64>) -> PyResult<bool> {
        let points = points_of(&points)?;
        let inner = &mut self.inner;
        Ok(py.detach(|| dispatch!(inner, r => r.extend_many(&points)))?)
    }

    fn is_extendable(&self, x: i64, y: i64, z: i64) -> PyResult<bool> {
        let p = check_point([x, y, z])?;
        Ok(dispatch!(&self.inner, r => r.is_extendable(p))?)
    }

    fn plane(&self) -> Option<PlaneTuple> {
        dispatch!(&self.inner, r => r.plane()).map(plane_tuple)
    }

    fn copy(&self) -> Self {
        self.clone()
    }

    /// The stored points, in insertion order.
    fn points(&self) -> Vec<[i64; 3]> {
        match &self.inner {
            AnyRecognizer::Coba(r) => r.points(),
            AnyRecognizer::Chord(r) => r.points(),
        }
    }

    /// The exact closed preimage for dominant `axis` (naive planes): CCW vertices
    /// `[a, b, d]` of the feasible `(alpha, beta) = (a / d, b / d)`, or None.
    fn preimage(&self, py: Python<'_>, axis: usize) -> PyResult<Option<Vec<[i128; 3]>>> {
        let preimage = py.detach(|| self.point_preimage())?;
        Ok(preimage.preimage(axis))
    }

    /// The normal of the preimage with the smallest dominant component (naive planes).
    fn simplest_normal(&self, py: Python<'_>) -> PyResult<Option<[i64; 3]>> {
        let preimage = py.detach(|| self.point_preimage())?;
        Ok(preimage.simplest_normal())
    }

    fn __len__(&self) -> usize {
        dispatch!(&self.inner, r => r.len())
    }

    /// (domain bytes, point bytes) held by the state; see `PlaneRecognizer::memory`.
    fn memory(&self) -> (usize, usize) {
        let m = dispatch!(&self.inner, r => r.memory());
        (m.domain, m.points)
    }
}

impl PyPlaneRecognizer {
    /// The exact preimage of the stored points, rebuilt on demand (O(n) extends).
    fn point_preimage(&self) -> PyResult<SurfelPlaneRecognizer> {
        if self.kind != PlaneKind::Naive {
            return Err(PyValueError::new_err(
                "the preimage and the simplest normal are computed for naive planes only",
            ));
        }
        let mut preimage = SurfelPlaneRecognizer::new(self.num, self.den);
        let points: Vec<([i64; 3], u8)> = self
            .points()
            .into_iter()
            .map(|p| (p, NO_DIRECTION))
            .collect();
        if !preimage.extend_many(&points)? {
            return Err(CoreError::Internal("the preimage rejects accepted points".into()).into());
        }
        Ok(preimage)
    }
}

/// is_digital_plane(points (n, 3) int64, kind, axis, num, den) -> bool (COBA, batch;
/// the witness plane is not reduced, which would cost as much again).
#[pyfunction]
fn is_digital_plane(
    py: Python<'_>,
    points: PyReadonlyArray2<'_, i64>,
    kind: &str,
    axis: Option<usize>,
    num: u32,
    den: u32,
) -> PyResult<bool> {
    let points = points_of(&points)?;
    let (kind, axis) = (kind_of(kind)?, axis_of(axis)?);
    let found = py.detach(|| CobaRecognizer::from_points(&points, kind, axis, num, den))?;
    Ok(found.is_some())
}

/// best_rational(num, den, max_den) -> (num, den) of the closest fraction, exact.
#[pyfunction]
fn best_rational(num: i64, den: i64, max_den: i64) -> PyResult<(i64, i64)> {
    let (_, _, best) = crate::lattice::best_rational(num, den, max_den)?;
    Ok((best.num, best.den))
}

/// lattice_width(points (n, 3) int64) -> (width, direction).
#[pyfunction]
fn lattice_width(points: PyReadonlyArray2<'_, i64>) -> PyResult<(i64, [i64; 3])> {
    let points = points_of(&points)?;
    Ok(crate::lattice::lattice_width_3d(&points)?)
}
