//! Voxelisation: a closed, oriented triangle mesh -> `VoxelGrid` (centre-inside rule).
//!
//! Scanline along z: every column `(i, j)` of voxel centres is a vertical line; the
//! triangles whose xy-projection contains the column are found with exact `orient2d`,
//! and each crossing is placed among the column's centres with exact `orient3d`. All
//! predicates are evaluated at a symbolically perturbed copy of the query point, so a
//! centre that lies exactly on an edge, a vertex or a face is still decided exactly and
//! consistently (see [`voxelise`]).

use crate::error::{CoreError, CoreResult};
use crate::grid::{SharedWords, VoxelGrid};
use rayon::prelude::*;
use robust::{orient2d, orient3d, Coord, Coord3D};

/// Voxelise a closed, outward-oriented triangle mesh.
///
/// # Rule
/// Voxel `(i, j, k)` is set iff its centre
/// `c = origin + ([i, j, k] as f64 + 0.5) * pitch` (evaluated per axis in exactly this
/// f64 order, e.g. `origin[0] + (i as f64 + 0.5) * pitch`) is inside the mesh, "inside"
/// meaning that the winding number of the mesh around `c` is non-zero. The winding
/// number is measured along the ray from `c` towards `+z`: every triangle the ray
/// crosses adds `+1` if it faces up (counter-clockwise when projected on xy) and `-1` if
/// it faces down. For a closed, consistently oriented mesh this is the usual
/// inside/outside test; self-overlapping parts (winding 2) count as inside.
///
/// # Tie-break (symbolic perturbation)
/// Every predicate is evaluated exactly (Shewchuk's adaptive `orient2d` / `orient3d`,
/// from the `robust` crate) at the perturbed point
/// `c' = (cx + e, cy + e^2, cz + e^3)` for an infinitesimal `e > 0`. `c'` never lies on
/// the mesh, so every centre gets a definite answer that does not depend on triangle
/// order or on which vertex of a triangle is listed first:
/// * a column passing exactly through a projected edge or vertex is counted by exactly
///   one of the triangles sharing it (never twice, never zero times);
/// * vertical triangles (zero projected area) never count;
/// * a centre exactly on a face is decided as if nudged by `(+e, +e^2, +e^3)`. For an
///   axis-aligned box `[lo, hi]` this is the half-open rule: a centre on a min face
///   (`c == lo` on an axis) is inside, a centre on a max face (`c == hi`) is outside,
///   i.e. the set voxels are exactly the centres in `[lo, hi)` on every axis.
///
/// # Preconditions
/// The mesh should be closed and outward oriented (otherwise the result is the
/// non-zero-winding set along +z, which is still deterministic). The following are
/// rejected with [`CoreError::InvalidInput`]: no triangles, a vertex index out of range,
/// a non-finite vertex coordinate, a non-finite origin, `pitch <= 0` or non-finite, a
/// shape with a zero dimension, a shape whose voxel count overflows `usize`, and a
/// grid whose last centre is not finite. Coordinates are assumed to be small enough
/// (|x| below about 1e100) for the exact predicates not to overflow.
///
/// # Complexity
/// Triangles are binned into the rows `j` their xy bounding box covers and, within a
/// row, tested only against the column centres inside that box. The cost is
/// `O(T + I + X log X + V)` for `T` triangles, `I` column-triangle bounding-box
/// incidences, `X` actual crossings (sorted per row) and `V` set voxels; memory is
/// `O(T + row incidences + crossings of one row)` besides the grid. Rows (and columns)
/// are computed independently of each other.
pub fn voxelise(
    vertices: &[[f64; 3]],
    triangles: &[[u32; 3]],
    origin: [f64; 3],
    pitch: f64,
    shape: [usize; 3],
) -> CoreResult<VoxelGrid> {
    Ok(column_runs(vertices, triangles, origin, pitch, shape)?.grid())
}

/// The inside runs of every column of centres: what [`voxelise`] computes before it
/// fills a grid. The runs take memory in proportion to the surface (one run per column
/// and shell), so a consumer can ask for the grid slab by slab ([`ColumnRuns::slab`])
/// and never hold the whole volume.
///
/// Same rule, tie-break, preconditions and errors as [`voxelise`]. The rows of the grid
/// are computed in parallel (rayon); the result does not depend on the thread count.
pub fn column_runs(
    vertices: &[[f64; 3]],
    triangles: &[[u32; 3]],
    origin: [f64; 3],
    pitch: f64,
    shape: [usize; 3],
) -> CoreResult<ColumnRuns> {
    let frame = Frame::new(origin, pitch, shape)?;
    validate_mesh(vertices, triangles)?;
    if shape[0] > u32::MAX as usize || shape[2] > u32::MAX as usize {
        return Err(invalid(format!("shape {shape:?} is too large")));
    }
    let tris = prepare(vertices, triangles, &frame);
    let bins = RowBins::new(&tris, &frame);
    let per_row: Vec<Vec<Run>> = (0..shape[1])
        .into_par_iter()
        .map_init(Vec::new, |crossings, j| {
            row_crossings(&tris, bins.row(j), j, &frame, crossings);
            let mut runs = Vec::new();
            for_each_run(crossings, |i, k0, k1| {
                runs.push(Run {
                    i: i as u32,
                    k0: k0 as u32,
                    k1: k1 as u32,
                })
            });
            runs
        })
        .collect();
    let mut row_start = Vec::with_capacity(shape[1] + 1);
    row_start.push(0);
    for runs in &per_row {
        row_start.push(row_start.last().unwrap() + runs.len());
    }
    Ok(ColumnRuns {
        shape,
        row_start,
        runs: per_row.concat(),
    })
}

/// A maximal run `k0..k1` of inside centres in column `i` of some row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Run {
    i: u32,
    k0: u32,
    k1: u32,
}

/// The inside runs of every column (see [`column_runs`]), rows in CSR layout.
#[derive(Debug, Clone)]
pub struct ColumnRuns {
    shape: [usize; 3],
    row_start: Vec<usize>,
    /// Runs of row `j`: `runs[row_start[j]..row_start[j + 1]]`, by column then height.
    runs: Vec<Run>,
}

impl ColumnRuns {
    /// Shape `(nx, ny, nz)` of the full grid.
    pub fn shape(&self) -> [usize; 3] {
        self.shape
    }

    /// Number of set voxels of the full grid.
    pub fn count(&self) -> u64 {
        self.runs.iter().map(|r| (r.k1 - r.k0) as u64).sum()
    }

    /// Bytes held (the runs and their row index).
    pub fn memory_bytes(&self) -> usize {
        self.runs.capacity() * std::mem::size_of::<Run>()
            + self.row_start.capacity() * std::mem::size_of::<usize>()
    }

    /// The whole grid.
    pub fn grid(&self) -> VoxelGrid {
        self.slab(0, self.shape[2])
    }

    /// Layers `k0..k1` of the grid, as a grid of shape `(nx, ny, k1 - k0)` (layer `k0`
    /// first). Rows are filled in parallel: per row, the runs toggle bits of a small
    /// row-local buffer at their ends, a prefix XOR along z turns the toggles into the
    /// row's layers, and each layer's `nx` bits are ORed into the slab in whole words.
    /// `O(runs + (k1 - k0) ny nx / 64)`.
    pub fn slab(&self, k0: usize, k1: usize) -> VoxelGrid {
        let [nx, ny, nz] = self.shape;
        let (k0, k1) = (k0.min(nz), k1.min(nz).max(k0.min(nz)));
        let layers = k1 - k0;
        let out = SharedWords::new([nx, ny, layers.max(1)]);
        if layers == 0 {
            return VoxelGrid::new([nx, ny, 0]);
        }
        let width = nx.div_ceil(64);
        (0..ny)
            .into_par_iter()
            .for_each_init(Vec::new, |toggles: &mut Vec<u64>, j| {
                let runs = &self.runs[self.row_start[j]..self.row_start[j + 1]];
                if runs.is_empty() {
                    return;
                }
                // toggles[(k - k0) * width + i / 64]: parity flips at layer k; one spare
                // layer for the flips at k1.
                toggles.clear();
                toggles.resize((layers + 1) * width, 0);
                for r in runs {
                    let (a, b) = ((r.k0 as usize).max(k0), (r.k1 as usize).min(k1));
                    if a < b {
                        let (w, bit) = (r.i as usize / 64, 1u64 << (r.i % 64));
                        toggles[(a - k0) * width + w] ^= bit;
                        toggles[(b - k0) * width + w] ^= bit;
                    }
                }
                for layer in 0..layers {
                    let (done, rest) = toggles.split_at_mut((layer + 1) * width);
                    let row = &mut done[layer * width..];
                    out.or_run(nx * (j + ny * layer), row, nx);
                    for (next, &cur) in rest[..width].iter_mut().zip(row.iter()) {
                        *next ^= cur;
                    }
                }
            });
        out.into_grid()
    }
}

fn invalid(message: String) -> CoreError {
    CoreError::InvalidInput(message)
}

/// The grid geometry: where the voxel centres are (shared with the winding voxeliser,
/// so both check their arguments alike and see the same f64 centres).
pub(crate) struct Frame {
    origin: [f64; 3],
    pitch: f64,
    shape: [usize; 3],
}

impl Frame {
    pub(crate) fn new(origin: [f64; 3], pitch: f64, shape: [usize; 3]) -> CoreResult<Frame> {
        if !(pitch.is_finite() && pitch > 0.0) {
            return Err(invalid(format!(
                "pitch must be positive and finite (got {pitch})"
            )));
        }
        if origin.iter().any(|o| !o.is_finite()) {
            return Err(invalid("origin has a non-finite coordinate".into()));
        }
        if shape.contains(&0) {
            return Err(invalid(format!("shape {shape:?} has a zero dimension")));
        }
        if shape[0]
            .checked_mul(shape[1])
            .and_then(|n| n.checked_mul(shape[2]))
            .is_none()
        {
            return Err(invalid(format!("shape {shape:?} has too many voxels")));
        }
        let frame = Frame {
            origin,
            pitch,
            shape,
        };
        if (0..3).any(|a| !frame.centre(a, shape[a] - 1).is_finite()) {
            return Err(invalid("grid extent is not finite".into()));
        }
        Ok(frame)
    }

    /// Coordinate of the centre of voxel index `n` along `axis` (the one formula used
    /// everywhere, so every predicate sees the same f64 centre).
    #[inline]
    pub(crate) fn centre(&self, axis: usize, n: usize) -> f64 {
        self.origin[axis] + (n as f64 + 0.5) * self.pitch
    }

    /// The centre of voxel `idx`.
    #[inline]
    pub(crate) fn point(&self, idx: [usize; 3]) -> [f64; 3] {
        [0, 1, 2].map(|a| self.centre(a, idx[a]))
    }

    /// A conservative inclusive index range of the centres along `axis` lying in
    /// `[lo, hi]`, or `None` if there is certainly none. Slack covers f64 rounding
    /// (the exact tests filter the extra candidates).
    fn index_range(&self, axis: usize, lo: f64, hi: f64) -> Option<(usize, usize)> {
        let o = self.origin[axis];
        let p = self.pitch;
        let t_lo = (lo - o) / p - 0.5;
        let t_hi = (hi - o) / p - 0.5;
        let slack = 1.0
            + 8.0 * f64::EPSILON * ((lo.abs() + hi.abs() + o.abs()) / p + t_lo.abs() + t_hi.abs());
        let first = (t_lo - slack).ceil();
        let last = (t_hi + slack).floor();
        let max = (self.shape[axis] - 1) as f64;
        // `!(a <= b)` also rejects NaN.
        if !(last >= 0.0 && first <= max && first <= last) {
            return None;
        }
        Some((first.max(0.0) as usize, last.min(max) as usize))
    }
}

pub(crate) fn validate_mesh(vertices: &[[f64; 3]], triangles: &[[u32; 3]]) -> CoreResult<()> {
    if let Some(v) = vertices
        .iter()
        .position(|v| v.iter().any(|x| !x.is_finite()))
    {
        return Err(invalid(format!("vertex {v} has a non-finite coordinate")));
    }
    if triangles.is_empty() {
        return Err(invalid("no triangles".into()));
    }
    for (t, tri) in triangles.iter().enumerate() {
        if let Some(&idx) = tri.iter().find(|&&idx| idx as usize >= vertices.len()) {
            return Err(invalid(format!(
                "triangle {t} has a vertex index out of range ({idx} >= {} vertices)",
                vertices.len()
            )));
        }
    }
    Ok(())
}

/// A non-vertical triangle, reordered so that its xy-projection is counter-clockwise.
struct Tri {
    a: [f64; 3],
    b: [f64; 3],
    c: [f64; 3],
    /// +1 if the input triangle faces up (its projection was counter-clockwise), else -1.
    sign: i32,
    /// Plane z = a.z + gx (x - a.x) + gy (y - a.y), in f64: only a first guess.
    gx: f64,
    gy: f64,
    zmin: f64,
    zmax: f64,
    /// Inclusive column and row index ranges of the centres in the xy bounding box.
    cols: (usize, usize),
    rows: (usize, usize),
}

#[inline]
fn c2(p: &[f64; 3], x: usize, y: usize) -> Coord<f64> {
    Coord { x: p[x], y: p[y] }
}

#[inline]
fn c3(p: &[f64; 3]) -> Coord3D<f64> {
    Coord3D {
        x: p[0],
        y: p[1],
        z: p[2],
    }
}

/// The triangles that can cross a column of the grid (non-vertical, bounding box
/// meeting the grid's column centres), in input order.
fn prepare(vertices: &[[f64; 3]], triangles: &[[u32; 3]], frame: &Frame) -> Vec<Tri> {
    let mut tris = Vec::with_capacity(triangles.len());
    for t in triangles {
        let [a, b, c] = t.map(|v| vertices[v as usize]);
        let area = orient2d(c2(&a, 0, 1), c2(&b, 0, 1), c2(&c, 0, 1));
        if area == 0.0 {
            continue; // vertical (or degenerate): never crosses a perturbed column
        }
        let (b, c, sign) = if area > 0.0 { (b, c, 1) } else { (c, b, -1) };
        let (lo, hi) = (
            [a[0].min(b[0]).min(c[0]), a[1].min(b[1]).min(c[1])],
            [a[0].max(b[0]).max(c[0]), a[1].max(b[1]).max(c[1])],
        );
        let (Some(cols), Some(rows)) = (
            frame.index_range(0, lo[0], hi[0]),
            frame.index_range(1, lo[1], hi[1]),
        ) else {
            continue;
        };
        let (u, v) = (sub(&b, &a), sub(&c, &a));
        let n = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        let (gx, gy) = if n[2] != 0.0 {
            (-n[0] / n[2], -n[1] / n[2])
        } else {
            (0.0, 0.0) // tiny projected area underflowed: the exact walk fixes it
        };
        tris.push(Tri {
            a,
            b,
            c,
            sign,
            gx,
            gy,
            zmin: a[2].min(b[2]).min(c[2]),
            zmax: a[2].max(b[2]).max(c[2]),
            cols,
            rows,
        });
    }
    tris
}

#[inline]
fn sub(p: &[f64; 3], q: &[f64; 3]) -> [f64; 3] {
    [p[0] - q[0], p[1] - q[1], p[2] - q[2]]
}

/// Triangles binned by the rows their bounding box covers (CSR layout).
struct RowBins {
    start: Vec<usize>,
    items: Vec<u32>,
}

impl RowBins {
    fn new(tris: &[Tri], frame: &Frame) -> RowBins {
        let ny = frame.shape[1];
        // Counts per row (shifted by one), then prefix sums.
        let mut start = vec![0usize; ny + 1];
        for t in tris {
            for r in t.rows.0..=t.rows.1 {
                start[r + 1] += 1;
            }
        }
        for r in 0..ny {
            start[r + 1] += start[r];
        }
        let mut fill = start.clone();
        let mut items = vec![0u32; start[ny]];
        for (n, t) in tris.iter().enumerate() {
            for r in t.rows.0..=t.rows.1 {
                items[fill[r]] = n as u32;
                fill[r] += 1;
            }
        }
        RowBins { start, items }
    }

    fn row(&self, j: usize) -> &[u32] {
        &self.items[self.start[j]..self.start[j + 1]]
    }
}

/// Exact sign of `orient2d(p, q, query')` with `query' = query + (e, e^2)`: true iff
/// positive. Never zero when `p != q`.
#[inline]
fn left_of(p: &[f64; 3], q: &[f64; 3], x: f64, y: f64) -> bool {
    let d = orient2d(c2(p, 0, 1), c2(q, 0, 1), Coord { x, y });
    if d != 0.0 {
        return d > 0.0;
    }
    // d/dx = -(q.y - p.y), d/dy = q.x - p.x
    if q[1] != p[1] {
        p[1] > q[1]
    } else {
        q[0] > p[0]
    }
}

/// Whether the perturbed column `(x + e, y + e^2)` is inside the (CCW) projection.
#[inline]
fn covers(t: &Tri, x: f64, y: f64) -> bool {
    left_of(&t.a, &t.b, x, y) && left_of(&t.b, &t.c, x, y) && left_of(&t.c, &t.a, x, y)
}

/// Whether the perturbed point `p + (e, e^2, e^3)` lies strictly below the plane of `t`
/// (vertices in CCW projected order, so `orient3d > 0` means below).
#[inline]
fn below(t: &Tri, p: [f64; 3]) -> bool {
    let d = orient3d(c3(&t.a), c3(&t.b), c3(&t.c), c3(&p));
    if d != 0.0 {
        return d > 0.0;
    }
    // orient3d(a, b, c, p') = -n.(p' - a), n = (b - a) x (c - a): the perturbation adds
    // -e n.x - e^2 n.y - e^3 n.z; n.z > 0 for a CCW projection.
    let nx = orient2d(c2(&t.a, 1, 2), c2(&t.b, 1, 2), c2(&t.c, 1, 2));
    if nx != 0.0 {
        return nx < 0.0;
    }
    let ny = orient2d(c2(&t.a, 2, 0), c2(&t.b, 2, 0), c2(&t.c, 2, 0));
    if ny != 0.0 {
        return ny < 0.0;
    }
    false
}

/// One triangle crossing one column.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
struct Crossing {
    /// Column index along x.
    i: usize,
    /// Number of centres of the column strictly below the crossing: centres `k < above`
    /// are below it.
    above: usize,
    /// +1 for an up-facing triangle, -1 for a down-facing one.
    sign: i32,
}

/// All crossings of row `j`, sorted by column then height. `row` lists candidate
/// triangles (indices into `tris`).
fn row_crossings(tris: &[Tri], row: &[u32], j: usize, frame: &Frame, out: &mut Vec<Crossing>) {
    out.clear();
    let nz = frame.shape[2];
    let y = frame.centre(1, j);
    for &n in row {
        let t = &tris[n as usize];
        for i in t.cols.0..=t.cols.1 {
            let x = frame.centre(0, i);
            if !covers(t, x, y) {
                continue;
            }
            // First guess from the f64 plane height, clamped to the triangle's z-range.
            let z = (t.a[2] + t.gx * (x - t.a[0]) + t.gy * (y - t.a[1])).clamp(t.zmin, t.zmax);
            let guess = ((z - frame.origin[2]) / frame.pitch - 0.5).ceil();
            let k = if guess >= nz as f64 {
                nz
            } else if guess > 0.0 {
                guess as usize
            } else {
                0
            };
            let k = first_not_below(t, x, y, frame, k);
            out.push(Crossing {
                i,
                above: k,
                sign: t.sign,
            });
        }
    }
    out.sort_unstable();
}

/// The number of centres of column `(x, y)` strictly below the (perturbed) crossing
/// with `t`, found by an exact walk from the estimate `k` (`below` is monotone along
/// the column, so any estimate in `0..=nz` gives the same answer).
fn first_not_below(t: &Tri, x: f64, y: f64, frame: &Frame, mut k: usize) -> usize {
    let nz = frame.shape[2];
    let centre = |k: usize| [x, y, frame.centre(2, k)];
    while k > 0 && !below(t, centre(k - 1)) {
        k -= 1;
    }
    while k < nz && below(t, centre(k)) {
        k += 1;
    }
    k
}

/// Calls `fill(i, k0, k1)` for every maximal run `k0..k1` of inside centres of each
/// column in `crossings` (sorted by column, then height).
fn for_each_run(crossings: &[Crossing], mut fill: impl FnMut(usize, usize, usize)) {
    for column in crossings.chunk_by(|p, q| p.i == q.i) {
        // Winding above centre k = sum of the signs of the crossings with above > k.
        let mut winding: i32 = column.iter().map(|c| c.sign).sum();
        let mut prev = 0;
        let mut run_start = None;
        for c in column {
            if c.above > prev {
                match (winding != 0, run_start) {
                    (true, None) => run_start = Some(prev),
                    (false, Some(s)) => {
                        fill(c.i, s, prev);
                        run_start = None;
                    }
                    _ => {}
                }
                prev = c.above;
            }
            winding -= c.sign;
        }
        if let Some(s) = run_start {
            fill(column[0].i, s, prev);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    use crate::testing::meshes::{
        cross, dot, flipped, merge, rotation, surface_distance, transformed, uv_sphere,
        winding_number, Mesh,
    };

    // ---------- mesh builders ----------

    /// Flip triangles of a convex mesh so that they face away from its vertex centroid.
    fn orient_convex(vertices: &[[f64; 3]], tris: &mut [[u32; 3]]) {
        let n = vertices.len() as f64;
        let g = (0..3).map(|a| vertices.iter().map(|v| v[a]).sum::<f64>() / n);
        let g: Vec<f64> = g.collect();
        for t in tris.iter_mut() {
            let [a, b, c] = t.map(|v| vertices[v as usize]);
            let nrm = cross(sub(&b, &a), sub(&c, &a));
            let d = [a[0] - g[0], a[1] - g[1], a[2] - g[2]];
            if dot(nrm, d) < 0.0 {
                t.swap(1, 2);
            }
        }
    }

    fn boxed(lo: [f64; 3], hi: [f64; 3]) -> Mesh {
        let vertices: Vec<[f64; 3]> = (0..8)
            .map(|m| [0, 1, 2].map(|a| if m >> a & 1 == 1 { hi[a] } else { lo[a] }))
            .collect();
        let mut tris = Vec::new();
        for d in 0..3 {
            let (e, f) = ((d + 1) % 3, (d + 2) % 3);
            for s in 0..2u32 {
                let q = [(0, 0), (1, 0), (1, 1), (0, 1)]
                    .map(|(be, bf)| (s << d) | (be << e) | (bf << f));
                tris.push([q[0], q[1], q[2]]);
                tris.push([q[0], q[2], q[3]]);
            }
        }
        orient_convex(&vertices, &mut tris);
        (vertices, tris)
    }

    fn tetrahedron(p: [[f64; 3]; 4]) -> Mesh {
        let mut tris = vec![[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]];
        orient_convex(&p, &mut tris);
        (p.to_vec(), tris)
    }

    /// Octahedron with centre `c` and half-diagonals `r`.
    fn octahedron(c: [f64; 3], r: [f64; 3]) -> Mesh {
        let mut vertices = Vec::new();
        for a in 0..3 {
            for s in [-1.0, 1.0] {
                let mut v = c;
                v[a] += s * r[a];
                vertices.push(v);
            }
        }
        let mut tris = Vec::new();
        for sx in 0..2u32 {
            for sy in 0..2u32 {
                for sz in 0..2u32 {
                    tris.push([sx, 2 + sy, 4 + sz]);
                }
            }
        }
        orient_convex(&vertices, &mut tris);
        (vertices, tris)
    }

    /// Bipyramid over a convex polygon (listed counter-clockwise) with apexes `top`
    /// and `bottom`.
    fn bipyramid(polygon: &[[f64; 2]], z: f64, top: [f64; 3], bottom: [f64; 3]) -> Mesh {
        let m = polygon.len() as u32;
        let mut vertices: Vec<[f64; 3]> = polygon.iter().map(|p| [p[0], p[1], z]).collect();
        vertices.push(top);
        vertices.push(bottom);
        let mut tris = Vec::new();
        for s in 0..m {
            tris.push([m, s, (s + 1) % m]);
            tris.push([m + 1, (s + 1) % m, s]);
        }
        orient_convex(&vertices, &mut tris);
        (vertices, tris)
    }

    // ---------- independent oracle ----------

    fn centre(origin: [f64; 3], pitch: f64, idx: [usize; 3]) -> [f64; 3] {
        [0, 1, 2].map(|a| origin[a] + (idx[a] as f64 + 0.5) * pitch)
    }

    fn indices(shape: [usize; 3]) -> impl Iterator<Item = [usize; 3]> {
        (0..shape[2]).flat_map(move |k| {
            (0..shape[1]).flat_map(move |j| (0..shape[0]).map(move |i| [i, j, k]))
        })
    }

    /// Compares `voxelise` with the winding-number oracle on every centre farther than
    /// 1e-9 from the surface; returns (compared, skipped, set).
    fn check_against_oracle(
        mesh: &Mesh,
        origin: [f64; 3],
        pitch: f64,
        shape: [usize; 3],
    ) -> (usize, usize, u64) {
        let grid = voxelise(&mesh.0, &mesh.1, origin, pitch, shape).unwrap();
        let (mut compared, mut skipped) = (0, 0);
        for idx in indices(shape) {
            let p = centre(origin, pitch, idx);
            if surface_distance(mesh, p) <= 1e-9 {
                skipped += 1;
                continue;
            }
            let w = winding_number(mesh, p);
            let expect = w.round() != 0.0;
            assert!(
                (w - w.round()).abs() < 1e-6,
                "oracle not integral at {idx:?}: {w}"
            );
            let got = grid.get(idx[0] as i64, idx[1] as i64, idx[2] as i64);
            assert_eq!(got, expect, "voxel {idx:?} centre {p:?} winding {w}");
            compared += 1;
        }
        (compared, skipped, grid.count())
    }

    /// For a closed mesh every column's crossings have signed sum 0 (each enters once
    /// for each exit): a double-counted or missed tie breaks this.
    fn assert_columns_balanced(
        mesh: &Mesh,
        origin: [f64; 3],
        pitch: f64,
        shape: [usize; 3],
    ) -> usize {
        let frame = Frame::new(origin, pitch, shape).unwrap();
        let tris = prepare(&mesh.0, &mesh.1, &frame);
        let rows = RowBins::new(&tris, &frame);
        let mut out = Vec::new();
        let mut total = 0;
        for j in 0..shape[1] {
            row_crossings(&tris, rows.row(j), j, &frame, &mut out);
            for column in out.chunk_by(|p, q| p.i == q.i) {
                let sum: i32 = column.iter().map(|c| c.sign).sum();
                assert_eq!(
                    sum, 0,
                    "column ({}, {j}) unbalanced: {column:?}",
                    column[0].i
                );
                total += column.len();
            }
        }
        total
    }

    /// Asserts every column of the grid holds at most one contiguous run.
    fn assert_single_runs(grid: &VoxelGrid) {
        let [nx, ny, nz] = grid.shape;
        for j in 0..ny {
            for i in 0..nx {
                let col: Vec<bool> = (0..nz)
                    .map(|k| grid.get(i as i64, j as i64, k as i64))
                    .collect();
                let starts = (0..nz)
                    .filter(|&k| col[k] && (k == 0 || !col[k - 1]))
                    .count();
                assert!(starts <= 1, "column ({i}, {j}) has {starts} runs: {col:?}");
            }
        }
    }

    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> u64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            self.0 >> 33
        }
    }

    /// Shuffled triangle order and a random cyclic rotation of each triangle.
    fn scrambled((v, t): &Mesh, seed: u64) -> Mesh {
        let mut rng = Lcg(seed);
        let mut t = t.clone();
        for n in (1..t.len()).rev() {
            let m = (rng.next() % (n as u64 + 1)) as usize;
            t.swap(n, m);
        }
        for tri in t.iter_mut() {
            tri.rotate_left((rng.next() % 3) as usize);
        }
        (v.clone(), t)
    }

    // ---------- tests ----------

    #[test]
    fn box_between_centres_is_the_index_box() {
        // Centres at 0.5, 1.5, ...: x in [1.2, 5.7] -> i 1..=5, y in [0.1, 3.9] -> j 0..=3,
        // z in [2.2, 9.3] -> k 2..=8.
        let (v, t) = boxed([1.2, 0.1, 2.2], [5.7, 3.9, 9.3]);
        let shape = [8, 6, 11];
        let grid = voxelise(&v, &t, [0.0; 3], 1.0, shape).unwrap();
        let expect: Vec<bool> = indices(shape)
            .map(|[i, j, k]| (1..=5).contains(&i) && j <= 3 && (2..=8).contains(&k))
            .collect();
        assert_eq!(grid.count(), 5 * 4 * 7);
        assert_eq!(grid.to_bools(), expect);
    }

    #[test]
    fn box_through_centres_is_half_open() {
        // Box [0, 4]^3, centres at the integers -2..=6: the perturbation (+e, +e^2, +e^3)
        // puts a centre on a min face inside and one on a max face outside.
        for lo in [[0.0, 0.0, 0.0], [-2.0, 1.0, 0.0], [1.0, -1.0, -2.0]] {
            let hi = lo.map(|x| x + 4.0);
            let mesh = boxed(lo, hi);
            let shape = [9, 9, 9];
            let origin = [-2.5; 3];
            for seed in 0..4 {
                let (v, t) = if seed == 0 {
                    mesh.clone()
                } else {
                    scrambled(&mesh, seed)
                };
                let grid = voxelise(&v, &t, origin, 1.0, shape).unwrap();
                assert_eq!(grid.count(), 64);
                assert_single_runs(&grid);
                for idx in indices(shape) {
                    let p = centre(origin, 1.0, idx);
                    let expect = (0..3).all(|a| lo[a] <= p[a] && p[a] < hi[a]);
                    let got = grid.get(idx[0] as i64, idx[1] as i64, idx[2] as i64);
                    assert_eq!(got, expect, "{idx:?} at {p:?}");
                }
                assert_columns_balanced(&(v, t), origin, 1.0, shape);
            }
        }
    }

    #[test]
    fn rotated_box_matches_oracle() {
        let mesh = transformed(
            boxed([-3.1, -2.0, -1.3], [3.1, 2.0, 1.3]),
            rotation([0.3, -0.5, 0.8], 0.7),
            [0.1, 0.05, -0.2],
        );
        let (compared, _, set) = check_against_oracle(&mesh, [-5.0; 3], 0.4, [25, 25, 25]);
        assert!(compared > 15_000 && set > 1000, "{compared} {set}");
    }

    #[test]
    fn tetrahedron_matches_oracle() {
        let mesh = tetrahedron([
            [0.1, 0.2, 0.3],
            [5.3, 0.7, 0.1],
            [1.1, 4.9, 0.9],
            [2.0, 1.7, 5.2],
        ]);
        let (compared, _, set) = check_against_oracle(&mesh, [-0.5; 3], 0.25, [24, 24, 24]);
        assert!(compared > 10_000 && set > 500, "{compared} {set}");
    }

    #[test]
    fn octahedron_matches_oracle() {
        let mesh = octahedron([0.13, -0.07, 0.21], [2.3, 1.9, 2.7]);
        let (compared, _, set) = check_against_oracle(&mesh, [-3.0; 3], 0.25, [24, 24, 24]);
        assert!(compared > 10_000 && set > 500, "{compared} {set}");
    }

    #[test]
    fn sphere_matches_oracle_and_volume() {
        let mesh = uv_sphere([0.02, -0.03, 0.01], 1.0, 10, 16);
        let (_, _, set) = check_against_oracle(&mesh, [-1.2; 3], 0.1, [24, 24, 24]);
        // The polyhedron is a bit smaller than the unit ball (4.19).
        let vol = set as f64 * 1e-3;
        assert!(vol > 3.6 && vol < 4.2, "{vol}");
    }

    #[test]
    fn winding_not_parity_and_hollow_shell() {
        // Two overlapping outward boxes: winding 2 in the overlap counts as inside.
        let two = merge(&[
            boxed([0.3, 0.3, 0.3], [3.7, 2.7, 2.7]),
            boxed([1.3, 1.3, 1.3], [4.7, 3.7, 3.7]),
        ]);
        check_against_oracle(&two, [0.0; 3], 0.5, [10, 8, 8]);
        let grid = voxelise(&two.0, &two.1, [0.0; 3], 0.5, [10, 8, 8]).unwrap();
        assert!(grid.get(5, 4, 4), "overlap (winding 2) must be inside");
        // A hollow shell: outer box outward, inner box inward.
        let shell = merge(&[
            boxed([0.3; 3], [4.7; 3]),
            flipped(boxed([1.3; 3], [3.7; 3])),
        ]);
        let (_, _, set) = check_against_oracle(&shell, [0.0; 3], 0.5, [10, 10, 10]);
        assert_eq!(set, 8 * 8 * 8 - 4 * 4 * 4);
    }

    #[test]
    fn independent_of_triangle_order_and_vertex_rotation() {
        let meshes = [
            uv_sphere([0.0; 3], 1.0, 12, 20),
            octahedron([0.0; 3], [3.0, 3.0, 3.0]),
            boxed([0.0; 3], [4.0; 3]),
            transformed(
                boxed([-2.0; 3], [2.0; 3]),
                rotation([1.0, 1.0, 0.0], PI / 4.0),
                [0.0; 3],
            ),
        ];
        let cases = [
            ([-1.25; 3], 0.125, [20, 20, 20]),
            ([-4.5; 3], 1.0, [9, 9, 9]),
            ([-1.5; 3], 0.5, [12, 12, 12]),
            ([-3.5; 3], 0.5, [14, 14, 14]),
        ];
        for (mesh, (origin, pitch, shape)) in meshes.iter().zip(cases) {
            let base = voxelise(&mesh.0, &mesh.1, origin, pitch, shape).unwrap();
            assert!(base.count() > 0);
            for seed in 1..6 {
                let (v, t) = scrambled(mesh, seed);
                assert_eq!(
                    voxelise(&v, &t, origin, pitch, shape).unwrap(),
                    base,
                    "seed {seed}"
                );
            }
        }
    }

    /// Exact oracle of the documented perturbation rule for a convex mesh with integer
    /// vertices at an integer point `p`: `p + (e, e^2, e^3)` is strictly inside every
    /// face half-space `n.x < n.a` (`n` the outward normal, exact in i64).
    fn lattice_convex_inside((v, t): &Mesh, p: [i64; 3]) -> bool {
        let int = |q: [f64; 3]| {
            q.map(|x| {
                assert_eq!(x, x.round());
                x as i64
            })
        };
        t.iter().all(|tri| {
            let [a, b, c] = tri.map(|x| int(v[x as usize]));
            let (u, w) = (
                [0, 1, 2].map(|i| b[i] - a[i]),
                [0, 1, 2].map(|i| c[i] - a[i]),
            );
            let n = [
                u[1] * w[2] - u[2] * w[1],
                u[2] * w[0] - u[0] * w[2],
                u[0] * w[1] - u[1] * w[0],
            ];
            let s: i64 = (0..3).map(|i| n[i] * (p[i] - a[i])).sum();
            s < 0 || (s == 0 && n.iter().find(|&&x| x != 0).is_some_and(|&x| x < 0))
        })
    }

    #[test]
    fn lattice_polytopes_follow_the_perturbation_rule_exactly() {
        // Integer vertices and integer centres: many centres lie exactly on (tilted)
        // faces, edges and vertices; every one of them must follow the documented rule.
        let origin = [-7.5; 3];
        let shape = [15, 15, 15];
        let hexagon = [
            [3.0, 0.0],
            [2.0, 2.0],
            [-1.0, 3.0],
            [-3.0, 1.0],
            [-2.0, -2.0],
            [1.0, -3.0],
        ];
        let meshes = [
            octahedron([0.0; 3], [3.0, 3.0, 3.0]),
            octahedron([1.0, -1.0, 0.0], [6.0, 3.0, 4.0]),
            tetrahedron([
                [-5.0, -4.0, -3.0],
                [6.0, -2.0, -1.0],
                [-2.0, 5.0, 0.0],
                [0.0, 1.0, 7.0],
            ]),
            tetrahedron([
                [0.0, 0.0, 0.0],
                [6.0, 0.0, 2.0],
                [0.0, 6.0, 2.0],
                [0.0, 0.0, -6.0],
            ]),
            // A face with normal (0, -60, 80) (n.x == 0) through lattice points.
            tetrahedron([
                [-4.0, -3.0, -3.0],
                [6.0, -3.0, -3.0],
                [-4.0, 5.0, 3.0],
                [1.0, 2.0, -6.0],
            ]),
            bipyramid(&hexagon, 0.0, [0.0, 0.0, 4.0], [0.0, 0.0, -4.0]),
            bipyramid(&hexagon, 1.0, [2.0, 1.0, 6.0], [-1.0, 0.0, -5.0]),
            boxed([-3.0, -2.0, -1.0], [4.0, 5.0, 6.0]),
        ];
        for mesh in &meshes {
            let grid = voxelise(&mesh.0, &mesh.1, origin, 1.0, shape).unwrap();
            let mut on_surface = 0;
            for idx in indices(shape) {
                let p = idx.map(|x| x as i64 - 7);
                let expect = lattice_convex_inside(mesh, p);
                let got = grid.get(idx[0] as i64, idx[1] as i64, idx[2] as i64);
                assert_eq!(got, expect, "centre {p:?}");
                if surface_distance(mesh, p.map(|x| x as f64)) == 0.0 {
                    on_surface += 1;
                }
            }
            assert!(on_surface >= 8 && grid.count() > 0, "{on_surface}");
            assert_single_runs(&grid);
            assert_columns_balanced(mesh, origin, 1.0, shape);
        }
    }

    #[test]
    fn crossing_height_does_not_depend_on_the_estimate() {
        // Tilted faces through lattice centres: the exact walk must land on the same
        // index from any first guess (too low, too high, clamped).
        let origin = [-7.5; 3];
        let shape = [15, 15, 15];
        let frame = Frame::new(origin, 1.0, shape).unwrap();
        let mesh = tetrahedron([
            [-5.0, -4.0, -3.0],
            [6.0, -2.0, -1.0],
            [-2.0, 5.0, 0.0],
            [0.0, 1.0, 7.0],
        ]);
        let tris = prepare(&mesh.0, &mesh.1, &frame);
        let mut checked = 0;
        for t in &tris {
            for j in t.rows.0..=t.rows.1 {
                for i in t.cols.0..=t.cols.1 {
                    let (x, y) = (frame.centre(0, i), frame.centre(1, j));
                    if !covers(t, x, y) {
                        continue;
                    }
                    let k = first_not_below(t, x, y, &frame, 0);
                    for guess in [k.saturating_sub(3), k, (k + 2).min(15), 15] {
                        assert_eq!(first_not_below(t, x, y, &frame, guess), k);
                    }
                    assert!(k == 0 || below(t, [x, y, frame.centre(2, k - 1)]));
                    assert!(k == 15 || !below(t, [x, y, frame.centre(2, k)]));
                    checked += 1;
                }
            }
        }
        assert!(checked > 50, "{checked}");
    }

    #[test]
    fn vertices_on_column_centres_are_counted_once() {
        // Centres are the integers -4..=4; every vertex and many edges of these meshes
        // project exactly onto column centres.
        let origin = [-4.5; 3];
        let shape = [9, 9, 9];
        let octa = octahedron([0.0; 3], [3.0, 3.0, 3.0]);
        let crossings = assert_columns_balanced(&octa, origin, 1.0, shape);
        let (compared, skipped, set) = check_against_oracle(&octa, origin, 1.0, shape);
        // 18 perturbed columns inside the projected diamond |x| + |y| < 3 (13 with
        // |x| + |y| <= 2, plus 5 boundary ones nudged inside), 38 centres on the surface.
        assert_eq!((crossings, skipped), (36, 38));
        assert!(compared == 729 - 38 && set > 25, "{set}");
        // Column through the apexes: exactly one entry and one exit.
        let frame = Frame::new(origin, 1.0, shape).unwrap();
        let tris = prepare(&octa.0, &octa.1, &frame);
        let rows = RowBins::new(&tris, &frame);
        let mut out = Vec::new();
        row_crossings(&tris, rows.row(4), 4, &frame, &mut out);
        assert_eq!(out.iter().filter(|c| c.i == 4).count(), 2);
        // A bipyramid over a lattice hexagon (apexes on a centre, edges through centres),
        // also with the apexes on voxel centres and the base on a centre plane.
        let hexagon = [
            [3.0, 0.0],
            [2.0, 2.0],
            [-1.0, 3.0],
            [-3.0, 1.0],
            [-2.0, -2.0],
            [1.0, -3.0],
        ];
        for (z, top, bottom) in [(0.0, 4.0, -4.0), (0.5, 3.0, -2.5), (1.0, 3.5, -3.0)] {
            let bi = bipyramid(&hexagon, z, [0.0, 0.0, top], [0.0, 0.0, bottom]);
            assert_columns_balanced(&bi, origin, 1.0, shape);
            check_against_oracle(&bi, origin, 1.0, shape);
            let base = voxelise(&bi.0, &bi.1, origin, 1.0, shape).unwrap();
            assert_single_runs(&base);
            for seed in 1..4 {
                let (v, t) = scrambled(&bi, seed);
                assert_eq!(voxelise(&v, &t, origin, 1.0, shape).unwrap(), base);
            }
        }
    }

    #[test]
    fn parts_outside_the_grid_and_vertical_faces() {
        // A box sticking out of the grid on every side fills it completely.
        let (v, t) = boxed([-10.0; 3], [10.0; 3]);
        let grid = voxelise(&v, &t, [0.0; 3], 1.0, [3, 4, 5]).unwrap();
        assert_eq!(grid.count(), 60);
        // A box entirely beside the grid leaves it empty.
        let (v, t) = boxed([10.0; 3], [11.0; 3]);
        assert_eq!(
            voxelise(&v, &t, [0.0; 3], 1.0, [3, 4, 5]).unwrap().count(),
            0
        );
        // Vertical faces exactly on a column row are ignored (box [0,2]^3, centres integers).
        let (v, t) = boxed([0.0; 3], [2.0; 3]);
        let grid = voxelise(&v, &t, [-0.5; 3], 1.0, [4, 4, 4]).unwrap();
        assert_eq!(grid.count(), 8);
    }

    #[test]
    fn validation_errors() {
        let (v, t) = boxed([0.0; 3], [1.0; 3]);
        let err = |r: CoreResult<VoxelGrid>| match r {
            Err(CoreError::InvalidInput(m)) => m,
            other => panic!("expected InvalidInput, got {other:?}"),
        };
        let ok = voxelise(&v, &t, [0.0; 3], 0.5, [2, 2, 2]);
        assert!(ok.is_ok());

        let mut bad = v.clone();
        bad[5][1] = f64::NAN;
        assert_eq!(
            err(voxelise(&bad, &t, [0.0; 3], 0.5, [2, 2, 2])),
            "vertex 5 has a non-finite coordinate"
        );
        bad[5][1] = f64::INFINITY;
        assert!(err(voxelise(&bad, &t, [0.0; 3], 0.5, [2, 2, 2])).contains("vertex 5"));

        let mut bad_t = t.clone();
        bad_t[7][2] = 8;
        let m = err(voxelise(&v, &bad_t, [0.0; 3], 0.5, [2, 2, 2]));
        assert!(
            m.starts_with("triangle 7 has a vertex index out of range"),
            "{m}"
        );

        assert_eq!(
            err(voxelise(&v, &[], [0.0; 3], 0.5, [2, 2, 2])),
            "no triangles"
        );
        for p in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(
                err(voxelise(&v, &t, [0.0; 3], p, [2, 2, 2])).starts_with("pitch must be positive")
            );
        }
        for o in [[f64::NAN, 0.0, 0.0], [0.0, 0.0, f64::NEG_INFINITY]] {
            assert_eq!(
                err(voxelise(&v, &t, o, 0.5, [2, 2, 2])),
                "origin has a non-finite coordinate"
            );
        }
        for s in [[0, 2, 2], [2, 0, 2], [2, 2, 0]] {
            assert!(err(voxelise(&v, &t, [0.0; 3], 0.5, s)).contains("zero dimension"));
        }
        assert!(
            err(voxelise(&v, &t, [0.0; 3], 0.5, [usize::MAX, 2, 2])).contains("too many voxels")
        );
        assert_eq!(
            err(voxelise(&v, &t, [1e308; 3], 1e308, [2, 2, 2])),
            "grid extent is not finite"
        );
    }

    /// `cargo test --release -- --ignored --nocapture voxelise_timing`
    #[test]
    fn slabs_are_the_layers_of_the_grid() {
        let sphere = uv_sphere([0.1, -0.2, 0.05], 1.0, 20, 40);
        let cavity = flipped(uv_sphere([0.1, -0.2, 0.05], 0.5, 10, 20));
        let (v, t) = merge(&[sphere, cavity]);
        // nx = 70 is not a multiple of 64: rows share words.
        let (origin, pitch, shape) = ([-1.2, -1.3, -1.1], 0.035, [70, 75, 66]);
        let runs = column_runs(&v, &t, origin, pitch, shape).unwrap();
        let full = runs.grid();
        assert_eq!(runs.count(), full.count());
        assert!(runs.memory_bytes() < full.words().len() * 8);
        for (k0, k1) in [
            (0, 66),
            (0, 1),
            (5, 17),
            (30, 31),
            (40, 66),
            (65, 66),
            (10, 10),
        ] {
            let slab = runs.slab(k0, k1);
            assert_eq!(slab.shape, [70, 75, k1 - k0]);
            for k in k0..k1 {
                for j in 0..75 {
                    for i in 0..70 {
                        assert_eq!(
                            slab.get(i, j, (k - k0) as i64),
                            full.get(i, j, k as i64),
                            "slab {k0}..{k1} voxel ({i}, {j}, {k})"
                        );
                    }
                }
            }
        }
        // A consumer that never holds the grid: surfels slab by slab are the surfels.
        let whole = crate::surface::surfels(&full);
        for layers in [1, 3, 7, 66, 100] {
            assert_eq!(crate::surface::surfels_by_slabs(&runs, layers), whole);
        }
        // The same grid with one thread: no dependence on the scheduling.
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let serial = pool.install(|| voxelise(&v, &t, origin, pitch, shape).unwrap());
        assert_eq!(serial, full);
    }

    #[test]
    #[ignore]
    fn voxelise_timing() {
        for (stacks, slices) in [(50, 100), (100, 250)] {
            let (v, t) = uv_sphere([0.0; 3], 1.0, stacks, slices);
            let n = 256;
            let pitch = 2.2 / n as f64;
            let start = std::time::Instant::now();
            let grid = voxelise(&v, &t, [-1.1; 3], pitch, [n, n, n]).unwrap();
            let dt = start.elapsed();
            let vol = grid.count() as f64 * pitch.powi(3);
            println!(
                "{n}^3 sphere, {} triangles: {dt:?}, volume {vol:.4}",
                t.len()
            );
            assert!((vol - 4.0 / 3.0 * PI).abs() < 0.05);
        }
        let (v, t) = boxed([-1.0; 3], [1.0; 3]);
        let start = std::time::Instant::now();
        let grid = voxelise(&v, &t, [-1.0; 3], 2.0 / 256.0, [256, 256, 256]).unwrap();
        println!(
            "256^3 full box: {:?}, {} set",
            start.elapsed(),
            grid.count()
        );
    }
}
