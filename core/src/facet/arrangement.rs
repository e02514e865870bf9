//! The arrangement of the planes inside the grid box: exact convex cells and their labels.

use rayon::prelude::*;

use crate::error::{CoreError, CoreResult};
use crate::grid::VoxelGrid;

use super::exact::{intersect, rounded, side, Vertices};
use super::overlay::{Piece, OUTSIDE};

/// A convex cell of the complex: `planes` are the planes carrying a facet (2-face) of the
/// cell, ascending, each with the cell's side of it (`+1` positive, `-1` negative);
/// `verts` are its vertices (indices into [`Vertices`]), each exactly once; `lo`, `hi`
/// its bounding box (rounded, only used to find cells near a region).
#[derive(Debug, Clone)]
pub(super) struct Cell {
    pub planes: Vec<(u32, i8)>,
    pub verts: Vec<u32>,
    pub lo: [f64; 3],
    pub hi: [f64; 3],
}

impl Cell {
    fn new(planes: Vec<(u32, i8)>, verts: Vec<u32>, vt: &Vertices) -> Cell {
        let (lo, hi) = vt.bounds(verts.iter().copied());
        Cell {
            planes,
            verts,
            lo,
            hi,
        }
    }

    /// The cell's side of plane `p`, one of its facet planes.
    #[inline]
    pub fn side_of(&self, p: usize) -> i8 {
        match self.planes.binary_search_by_key(&(p as u32), |&(q, _)| q) {
            Ok(n) => self.planes[n].1,
            Err(_) => panic!("plane {p} carries no facet of this cell"),
        }
    }

    /// The facet planes, ascending.
    pub fn plane_ids(&self) -> impl Iterator<Item = usize> + '_ {
        self.planes.iter().map(|&(q, _)| q as usize)
    }

    /// Whether the closed cell contains point `h` (exactly).
    pub fn contains(&self, h: &[i128; 4], planes: &[[i64; 4]]) -> CoreResult<bool> {
        let hf = rounded(h);
        for &(q, s) in &self.planes {
            if side(&planes[q as usize], h, &hf)? == -s {
                return Ok(false);
            }
        }
        Ok(true)
    }

    /// Whether the bounding boxes of the cell and of `region` (`[lo, hi]`) overlap.
    #[inline]
    pub fn meets(&self, region: &Region) -> bool {
        (0..3).all(|a| self.lo[a] <= region[3 + a] && region[a] <= self.hi[a])
    }
}

fn internal(msg: &str) -> CoreError {
    CoreError::Internal(format!("arrangement: {msg}"))
}

/// An axis-aligned box `[x0, y0, z0, x1, y1, z1]` (doubled grid coordinates).
pub(super) type Region = [f64; 6];

/// Which of a cell's vertices lie on which of its facet planes: bit `n` of vertex `i`'s
/// words is set iff `verts[i]` lies on `planes[n]`.
pub(super) struct Incidence {
    words: usize,
    bits: Vec<u64>,
}

impl Incidence {
    pub fn of(cell: &Cell, planes: &[[i64; 4]], vt: &Vertices) -> CoreResult<Incidence> {
        let words = cell.planes.len().div_ceil(64);
        let mut bits = vec![0u64; words * cell.verts.len()];
        for (i, &v) in cell.verts.iter().enumerate() {
            for (n, &(q, _)) in cell.planes.iter().enumerate() {
                if vt.side(v, &planes[q as usize])? == 0 {
                    bits[i * words + n / 64] |= 1 << (n % 64);
                }
            }
        }
        Ok(Incidence { words, bits })
    }

    #[inline]
    pub fn on(&self, i: usize, n: usize) -> bool {
        self.bits[i * self.words + n / 64] >> (n % 64) & 1 == 1
    }

    /// The first two facet planes (positions in `cell.planes`) through vertices `i` and `j`
    /// other than position `skip`, if there are two.
    pub fn common(&self, i: usize, j: usize, skip: usize) -> (Option<usize>, Option<usize>) {
        let (a, b) = (
            &self.bits[i * self.words..(i + 1) * self.words],
            &self.bits[j * self.words..(j + 1) * self.words],
        );
        let mut found = (None, None);
        for (w, (&x, &y)) in a.iter().zip(b).enumerate() {
            let mut both = x & y;
            while both != 0 {
                let n = w * 64 + both.trailing_zeros() as usize;
                both &= both - 1;
                if n == skip {
                    continue;
                }
                if found.0.is_none() {
                    found.0 = Some(n);
                } else {
                    found.1 = Some(n);
                    return found;
                }
            }
        }
        found
    }
}

/// Split `cell` by plane `p` if `p` crosses it (vertices strictly on both sides); the new
/// vertices are `p` intersected with two cell planes of every crossed edge.
fn split(
    cell: Cell,
    p: usize,
    planes: &[[i64; 4]],
    vt: &mut Vertices,
    out: &mut Vec<Cell>,
) -> CoreResult<()> {
    let mut sides = Vec::with_capacity(cell.verts.len());
    for &v in &cell.verts {
        sides.push(vt.side(v, &planes[p])?);
    }
    if !(sides.contains(&-1) && sides.contains(&1)) {
        out.push(cell);
        return Ok(());
    }
    let inc = Incidence::of(&cell, planes, vt)?;
    let mut fresh = Vec::new();
    for (i, _) in sides.iter().enumerate().filter(|&(_, &s)| s < 0) {
        for (j, _) in sides.iter().enumerate().filter(|&(_, &s)| s > 0) {
            // u v is an edge iff two cell planes pass through both (distinct planes through
            // two common points are never parallel).
            let (Some(a), Some(b)) = inc.common(i, j, usize::MAX) else {
                continue;
            };
            let (q, r) = (cell.planes[a].0 as usize, cell.planes[b].0 as usize);
            let h = intersect(&planes[p], &planes[q], &planes[r])?
                .ok_or_else(|| internal("a crossed edge is parallel to the cutting plane"))?;
            fresh.push(vt.get_or_insert(h)?);
        }
    }
    // Which old planes the new vertices lie on (they lie on p and on two of them at least).
    let mut fresh_on = vec![0u32; cell.planes.len()];
    for &v in &fresh {
        for (n, &(q, _)) in cell.planes.iter().enumerate() {
            if vt.side(v, &planes[q as usize])? == 0 {
                fresh_on[n] += 1;
            }
        }
    }
    for sign in [-1i8, 1] {
        let mut verts = Vec::with_capacity(cell.verts.len() + fresh.len());
        let mut on = fresh_on.clone();
        let mut on_p = fresh.len();
        for (i, (&v, &s)) in cell.verts.iter().zip(&sides).enumerate() {
            if s == -sign {
                continue;
            }
            verts.push(v);
            on_p += usize::from(s == 0);
            for (n, count) in on.iter_mut().enumerate() {
                *count += u32::from(inc.on(i, n));
            }
        }
        verts.extend_from_slice(&fresh);
        if verts.len() < 4 {
            return Err(internal("a split produced a flat cell"));
        }
        // A supporting plane holds 1 (vertex), 2 (edge) or at least 3 (facet) vertices.
        let mut kept: Vec<(u32, i8)> = cell
            .planes
            .iter()
            .zip(&on)
            .filter(|&(_, &count)| count >= 3)
            .map(|(&q, _)| q)
            .collect();
        if on_p < 3 {
            return Err(internal("a split cell has no facet on the cutting plane"));
        }
        let at = kept.partition_point(|&(q, _)| (q as usize) < p);
        kept.insert(at, (p as u32, sign));
        if kept.len() < 4 {
            return Err(internal("a split cell has too few facets"));
        }
        out.push(Cell::new(kept, verts, vt));
    }
    Ok(())
}

/// The most cells the complex may reach before the planes are refused.
pub const MAX_CELLS: usize = 4_000_000;

/// Side of the blocks that index the cells by position (doubled grid units).
const BLOCK: f64 = 16.0;

/// The cells by the blocks their bounding boxes meet. A split keeps one child in the
/// parent's slot (its box lies in the parent's, so the parent's blocks still cover it) and
/// appends the other, so no entry is ever removed; stale entries are filtered by
/// [`Cell::meets`].
struct BlockIndex {
    dims: [i64; 3],
    blocks: Vec<Vec<u32>>,
}

impl BlockIndex {
    fn new(extent: [f64; 3]) -> BlockIndex {
        let dims = extent.map(|e| (e / BLOCK).floor() as i64 + 1);
        BlockIndex {
            dims,
            blocks: vec![Vec::new(); (dims[0] * dims[1] * dims[2]) as usize],
        }
    }

    fn range(&self, lo: f64, hi: f64, axis: usize) -> std::ops::RangeInclusive<i64> {
        let clamp = |x: f64| ((x / BLOCK).floor() as i64).clamp(0, self.dims[axis] - 1);
        clamp(lo)..=clamp(hi)
    }

    fn for_each_block(&self, b: &[f64; 6], mut f: impl FnMut(usize)) {
        for z in self.range(b[2], b[5], 2) {
            for y in self.range(b[1], b[4], 1) {
                for x in self.range(b[0], b[3], 0) {
                    f((x + self.dims[0] * (y + self.dims[1] * z)) as usize);
                }
            }
        }
    }

    fn insert(&mut self, id: usize, cell: &Cell) {
        let b = [
            cell.lo[0], cell.lo[1], cell.lo[2], cell.hi[0], cell.hi[1], cell.hi[2],
        ];
        let mut slots = Vec::new();
        self.for_each_block(&b, |n| slots.push(n));
        for n in slots {
            self.blocks[n].push(id as u32);
        }
    }
}

/// Cut the grid box (planes `0..6`: `X = 0`, `X = 2 nx`, `Y = 0`, ...) by the other planes
/// in the order `order`; plane `p` cuts only the cells whose bounding box meets
/// `regions[p]` (every cell when it is `None`). Every cut splits a whole convex cell, so
/// the cells stay convex and tile the box; with every region `None` this is the full
/// arrangement, whose `k` planes in general position make `O(k^3)` cells. The cells near
/// a region are found through a block index, so a plane costs what it cuts.
pub(super) fn build_cells(
    planes: &[[i64; 4]],
    regions: &[Option<Region>],
    order: &[usize],
    max_cells: usize,
    vt: &mut Vertices,
) -> CoreResult<Vec<Cell>> {
    let mut verts = Vec::with_capacity(8);
    for x in [0, 1] {
        for y in [2, 3] {
            for z in [4, 5] {
                let h = intersect(&planes[x], &planes[y], &planes[z])?
                    .ok_or_else(|| internal("degenerate grid box"))?;
                verts.push(vt.get_or_insert(h)?);
            }
        }
    }
    // The box is on the positive side of X = 0 and the negative side of X - 2 nx = 0.
    let sides = [(0, 1), (1, -1), (2, 1), (3, -1), (4, 1), (5, -1)];
    let mut cells = vec![Cell::new(sides.to_vec(), verts, vt)];
    let mut index = BlockIndex::new(cells[0].hi);
    index.insert(0, &cells[0]);
    let mut seen: Vec<u32> = vec![u32::MAX];
    let mut near = Vec::new();
    let mut parts = Vec::with_capacity(2);
    for &p in order {
        near.clear();
        match regions[p] {
            None => near.extend(0..cells.len()),
            Some(r) => index.for_each_block(&r, |n| {
                for &c in &index.blocks[n] {
                    if seen[c as usize] != p as u32 {
                        seen[c as usize] = p as u32;
                        if cells[c as usize].meets(&r) {
                            near.push(c as usize);
                        }
                    }
                }
            }),
        }
        near.sort_unstable();
        for &c in &near {
            let cell = std::mem::replace(&mut cells[c], Cell::new(Vec::new(), Vec::new(), vt));
            parts.clear();
            split(cell, p, planes, vt, &mut parts)?;
            let mut children = parts.drain(..);
            cells[c] = children
                .next()
                .ok_or_else(|| internal("a split lost its cell"))?;
            for child in children {
                index.insert(cells.len(), &child);
                cells.push(child);
                seen.push(p as u32);
            }
        }
        if cells.len() > max_cells {
            return Err(CoreError::TooManyCells {
                planes: planes.len() - 6,
                limit: max_cells,
            });
        }
    }
    Ok(cells)
}

/// Set bits of `words` in bit range `lo..hi`.
fn count_range(words: &[u64], lo: usize, hi: usize) -> u64 {
    if lo >= hi {
        return 0;
    }
    let (wl, bl, wh, bh) = (lo / 64, lo % 64, hi / 64, hi % 64);
    if wl == wh {
        return ((words[wl] >> bl) & ((1u64 << (bh - bl)) - 1)).count_ones() as u64;
    }
    let mut c = (words[wl] >> bl).count_ones() as u64;
    c += words[wl + 1..wh]
        .iter()
        .map(|w| w.count_ones() as u64)
        .sum::<u64>();
    if bh > 0 {
        c += (words[wh] & ((1u64 << bh) - 1)).count_ones() as u64;
    }
    c
}

/// Integer arithmetic the centre count runs in: `i64` where a cell's planes provably fit,
/// `i128` otherwise (software division, several times slower).
trait RowInt:
    Copy
    + Ord
    + From<i64>
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::Rem<Output = Self>
    + std::ops::Neg<Output = Self>
{
    fn to_i64(self) -> i64;
}

impl RowInt for i64 {
    fn to_i64(self) -> i64 {
        self
    }
}

impl RowInt for i128 {
    fn to_i64(self) -> i64 {
        // The runs are clamped to the grid's index range before this is called.
        self as i64
    }
}

fn floor_div<T: RowInt>(n: T, d: T) -> T {
    let zero = T::from(0);
    let q = n / d;
    if (n % d != zero) && ((n < zero) != (d < zero)) {
        q - T::from(1)
    } else {
        q
    }
}

fn ceil_div<T: RowInt>(n: T, d: T) -> T {
    -floor_div(-n, d)
}

/// Whether `plane`'s value and its constraint arithmetic at any doubled point with
/// coordinates in `-limit..=limit` stay within `i64` (with room for the sign flip and the
/// tie offset).
fn fits_i64(plane: &[i64; 4], limit: i64) -> bool {
    let bound: i128 = plane[..3]
        .iter()
        .map(|&c| (c as i128).abs() * limit as i128)
        .sum::<i128>()
        + (plane[3] as i128).abs()
        + 2;
    bound < (1i128 << 62)
}

/// Set and total voxel centres of `cell` (see `count_centres`), in `T` arithmetic.
fn count_cell<T: RowInt>(
    cell: &Cell,
    planes: &[[i64; 4]],
    words: &[u64],
    shape: [usize; 3],
) -> (u64, u64) {
    let [nx, ny, nz] = shape;
    let span = |lo: f64, hi: f64, n: usize| -> (i64, i64) {
        // Centres 2i+1 in [lo, hi], widened by one voxel against rounding.
        let a = ((lo - 1.0) / 2.0).floor() as i64 - 1;
        let b = ((hi - 1.0) / 2.0).ceil() as i64 + 1;
        (a.max(0), b.min(n as i64 - 1))
    };
    let (lo, hi) = (cell.lo, cell.hi);
    let (i0, i1) = span(lo[0], hi[0], nx);
    let (j0, j1) = span(lo[1], hi[1], ny);
    let (k0, k1) = span(lo[2], hi[2], nz);
    let (zero, one, two) = (T::from(0), T::from(1), T::from(2));
    // Constraint per plane: A X + B Y + C Z + D >= delta.
    let cons: Vec<([T; 4], T)> = cell
        .planes
        .iter()
        .map(|&(p, s)| {
            let s = s as i64;
            let q = planes[p as usize].map(|x| T::from(x * s));
            (q, if s > 0 { zero } else { one })
        })
        .collect();
    let (mut set, mut total) = (0u64, 0u64);
    for k in k0..=k1 {
        let z = T::from(2 * k + 1);
        for j in j0..=j1 {
            let y = T::from(2 * j + 1);
            let (mut a, mut b) = (T::from(i0), T::from(i1));
            for &(q, delta) in &cons {
                // q0 X >= need, X = 2 i + 1.
                let need = delta - q[1] * y - q[2] * z - q[3];
                if q[0] > zero {
                    a = a.max(ceil_div(ceil_div(need, q[0]) - one, two));
                } else if q[0] < zero {
                    b = b.min(floor_div(floor_div(need, q[0]) - one, two));
                } else if need > zero {
                    b = a - one;
                }
                if a > b {
                    break;
                }
            }
            if a > b {
                continue;
            }
            let (a, b) = (a.to_i64(), b.to_i64());
            let base = nx * (j as usize + ny * k as usize);
            set += count_range(words, base + a as usize, base + b as usize + 1);
            total += (b - a + 1) as u64;
        }
    }
    (set, total - set)
}

/// Per cell, `(set, unset)`: the voxel centres `(2i+1, 2j+1, 2k+1)` in the cell.
///
/// A centre on a plane counts for the cell on the positive side of the plane's canonical
/// form (first non-zero of `a, b, c` positive): that is the centre moved by
/// `(e, e^2, e^3)` for an infinitesimal `e`, a point on no plane, so every centre is
/// counted in exactly one cell. Per cell, every row `(j, k)` of its bounding box gets its
/// exact run of `i` from the cell's planes, then a popcount: `O(rows * planes)`, in `i64`
/// where the cell's planes fit (`fits_i64`), the cells in parallel.
pub(super) fn count_centres(
    cells: &[Cell],
    planes: &[[i64; 4]],
    grid: &VoxelGrid,
) -> CoreResult<Vec<(u64, u64)>> {
    let words = grid.words();
    let limit = 2 * *grid.shape.iter().max().unwrap_or(&0) as i64 + 1;
    let small: Vec<bool> = planes.iter().map(|p| fits_i64(p, limit)).collect();
    Ok(cells
        .par_iter()
        .map(|cell| {
            if cell.planes.iter().all(|&(p, _)| small[p as usize]) {
                count_cell::<i64>(cell, planes, words, grid.shape)
            } else {
                count_cell::<i128>(cell, planes, words, grid.shape)
            }
        })
        .collect())
}

/// `count_centres` with every cell in `i128` (the reference the tests compare with).
#[cfg(test)]
pub(super) fn count_centres_wide(
    cells: &[Cell],
    planes: &[[i64; 4]],
    grid: &VoxelGrid,
) -> Vec<(u64, u64)> {
    let words = grid.words();
    cells
        .iter()
        .map(|cell| count_cell::<i128>(cell, planes, words, grid.shape))
        .collect()
}

pub(super) fn facet_area(lp: &[(u32, u32)], vt: &Vertices) -> f64 {
    let p0 = vt.approx[lp[0].0 as usize];
    let mut n = [0f64; 3];
    for w in lp[1..].windows(2) {
        let (a, b) = (vt.approx[w[0].0 as usize], vt.approx[w[1].0 as usize]);
        let u = [a[0] - p0[0], a[1] - p0[1], a[2] - p0[2]];
        let v = [b[0] - p0[0], b[1] - p0[1], b[2] - p0[2]];
        n[0] += u[1] * v[2] - u[2] * v[1];
        n[1] += u[2] * v[0] - u[0] * v[2];
        n[2] += u[0] * v[1] - u[1] * v[0];
    }
    (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt() / 2.0
}

/// Approximate volume of a cell (f64, from its facets' areas and heights): only used to
/// choose between cells, never to decide geometry.
pub(super) fn cell_volume(cell: &Cell, planes: &[[i64; 4]], vt: &Vertices) -> CoreResult<f64> {
    let c = vt.centroid(&cell.verts);
    let mut volume = 0.0;
    let inc = Incidence::of(cell, planes, vt)?;
    for q in cell.plane_ids() {
        let lp = super::boundary::facet_loop(cell, &inc, q, planes, vt)?;
        let [a, b, cz, _] = planes[q].map(|x| x as f64);
        let len = (a * a + b * b + cz * cz).sqrt();
        let p = vt.approx[lp[0].0 as usize];
        let height = ((p[0] - c[0]) * a + (p[1] - c[1]) * b + (p[2] - c[2]) * cz).abs() / len;
        volume += facet_area(&lp, vt) * height / 3.0;
    }
    Ok(volume)
}

/// Thin cells holding at most this many voxel centres are labelled by their neighbours.
const WEAK_CENTRES: u64 = 2;
/// A cell is thin when `3 V / A` (its inradius for a regular cell; 1.5 times the thickness
/// of a wide slab) is below this, in doubled grid units: a slab thinner than half a voxel.
/// A voxel-sized cube gives 1, so single-voxel features keep their own label.
const THIN: f64 = 0.75;

/// Whether a cell with `centres` voxel centres is weak: without centres, or thin (see
/// [`THIN`]) with at most [`WEAK_CENTRES`]; its label is then decided by its neighbours.
pub(super) fn is_weak(centres: u64, thin: bool) -> bool {
    centres == 0 || (centres <= WEAK_CENTRES && thin)
}

/// Per cell, whether it is thin (see [`THIN`]), from its pieces' areas and their
/// distances to the cell's vertex centroid (rounded: it only chooses a labelling rule).
pub(super) fn thin_cells(
    cells: &[Cell],
    pieces: &[Piece],
    planes: &[[i64; 4]],
    vt: &Vertices,
) -> Vec<bool> {
    let centres: Vec<[f64; 3]> = cells.iter().map(|c| vt.centroid(&c.verts)).collect();
    let (mut area, mut volume) = (vec![0f64; cells.len()], vec![0f64; cells.len()]);
    for piece in pieces {
        let p = planes[piece.plane].map(|x| x as f64);
        let norm = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        for &c in piece.cells.iter().filter(|&&c| c != OUTSIDE) {
            let x = centres[c as usize];
            let height = (p[0] * x[0] + p[1] * x[1] + p[2] * x[2] + p[3]).abs() / norm;
            area[c as usize] += piece.area;
            volume[c as usize] += piece.area * height / 3.0;
        }
    }
    (0..cells.len())
        .map(|c| 3.0 * volume[c] < THIN * area[c])
        .collect()
}

/// Inside iff more set than unset centres (ties outside).
///
/// A weak cell, without centres or thin (see [`THIN`]) with at most [`WEAK_CENTRES`] (a sliver
/// under half a voxel thick), first takes its majority (or, without centres, the voxel holding its vertex
/// centroid), then the label that minimises the area of the inside/outside boundary
/// around it: inside iff its facet pieces shared with inside cells outweigh (in area)
/// those shared with outside cells or the box's outside, counting first only neighbours
/// that are not weak, then, sweep after sweep until nothing changes, all neighbours. Two
/// centres are weak evidence next to the area of a sliver's sides: with the majority rule
/// alone, slivers along a curved surface became faces of their own (a sphere at 48: 523
/// faces for 398 segments, 356 with this rule) and could open tunnels through thin places. A single
/// voxel is coarse evidence at that scale (the centroid rule alone makes spurious slivers
/// and non-manifold edges next to smooth convex solids); by the area rule, a sliver whose
/// only inside neighbour is across one facet stays outside (a convex facet is smaller than
/// the others together), and symmetrically for inside.
pub(super) fn labels(
    cells: &[Cell],
    counts: &[(u64, u64)],
    pieces: &[Piece],
    planes: &[[i64; 4]],
    vt: &Vertices,
    grid: &VoxelGrid,
) -> Vec<bool> {
    let mut inside: Vec<bool> = cells
        .iter()
        .zip(counts)
        .map(|(cell, &(set, unset))| {
            if set + unset > 0 {
                return set > unset;
            }
            let idx = vt.centroid(&cell.verts).map(|ca| (ca / 2.0).floor() as i64);
            grid.get(idx[0], idx[1], idx[2])
        })
        .collect();
    let thin = thin_cells(cells, pieces, planes, vt);
    let weak = |c: usize| is_weak(counts[c].0 + counts[c].1, thin[c]);
    let empty: Vec<usize> = (0..cells.len()).filter(|&c| weak(c)).collect();
    if empty.is_empty() {
        return inside;
    }
    // The neighbours of the empty cells across their facet pieces (u32::MAX: the box's
    // outside), with the pieces' areas.
    let mut slot = vec![usize::MAX; cells.len()];
    for (n, &ci) in empty.iter().enumerate() {
        slot[ci] = n;
    }
    let mut around: Vec<Vec<(u32, f64)>> = vec![Vec::new(); empty.len()];
    for piece in pieces {
        let [a, b] = piece.cells;
        for (me, other) in [(a, b), (b, a)] {
            if me != OUTSIDE && slot[me as usize] != usize::MAX {
                around[slot[me as usize]].push((other, piece.area));
            }
        }
    }
    let strong = |c: u32| c == OUTSIDE || !weak(c as usize);
    for sweep in 0..100 {
        let mut changed = false;
        for (&ci, list) in empty.iter().zip(&around) {
            let (mut yes, mut no) = (0f64, 0f64);
            for &(nb, area) in list {
                if sweep == 0 && !strong(nb) {
                    continue;
                }
                if nb != OUTSIDE && inside[nb as usize] {
                    yes += area;
                } else {
                    no += area;
                }
            }
            let label = if yes > no {
                true
            } else if no > yes {
                false
            } else {
                inside[ci]
            };
            changed |= label != inside[ci];
            inside[ci] = label;
        }
        if sweep > 0 && !changed {
            break;
        }
    }
    inside
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn division_helpers_and_popcount_range() {
        for n in -20i128..=20 {
            for d in [-7i128, -3, -1, 1, 2, 5] {
                let f = (n as f64 / d as f64).floor() as i128;
                let c = (n as f64 / d as f64).ceil() as i128;
                assert_eq!(floor_div(n, d), f, "{n}/{d}");
                assert_eq!(ceil_div(n, d), c, "{n}/{d}");
                assert_eq!(floor_div(n as i64, d as i64) as i128, f, "{n}/{d}");
                assert_eq!(ceil_div(n as i64, d as i64) as i128, c, "{n}/{d}");
            }
        }
        // The i64 path is taken only where the arithmetic provably fits.
        assert!(fits_i64(&[1 << 20, 1 << 20, 1 << 20, 1 << 40], 1 << 14));
        assert!(!fits_i64(&[1 << 50, 0, 0, 0], 1 << 12));
        assert!(!fits_i64(&[0, 0, 1, i64::MAX], 1));
        let words = [u64::MAX, 0b1011, 1 << 63];
        for lo in 0..192 {
            for hi in lo..=192 {
                let slow = (lo..hi)
                    .filter(|&b| words[b / 64] >> (b % 64) & 1 == 1)
                    .count() as u64;
                assert_eq!(count_range(&words, lo, hi), slow);
            }
        }
    }
}
