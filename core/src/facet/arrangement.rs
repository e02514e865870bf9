//! The arrangement of the planes inside the grid box: exact convex cells and their labels.

use std::collections::HashMap;

use crate::error::{CoreError, CoreResult};
use crate::grid::VoxelGrid;

use super::exact::{intersect, Vertices};

/// A convex cell of the arrangement: bit `p` of `planes` is set iff plane `p` carries a
/// facet (2-face) of the cell, bit `p` of `side` iff the cell lies on the positive side of
/// plane `p`; `verts` are its vertices (indices into [`Vertices`]), each exactly once.
#[derive(Debug, Clone)]
pub(super) struct Cell {
    pub planes: u128,
    pub side: u128,
    pub verts: Vec<u32>,
}

impl Cell {
    /// `+1` if the cell lies on the positive side of plane `p`, else `-1`.
    #[inline]
    pub fn side_of(&self, p: usize) -> i8 {
        if self.side >> p & 1 == 1 {
            1
        } else {
            -1
        }
    }
}

fn internal(msg: &str) -> CoreError {
    CoreError::Internal(format!("arrangement: {msg}"))
}

/// The planes of `candidates` carrying a facet of the polytope with vertices `verts`: a
/// supporting plane holds 1 (vertex), 2 (edge) or at least 3 (facet) of its vertices.
fn facet_planes(candidates: u128, verts: &[u32], vt: &Vertices) -> u128 {
    bits(candidates)
        .filter(|&p| verts.iter().filter(|&&v| vt.on(v, p)).count() >= 3)
        .fold(0u128, |out, p| out | 1 << p)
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
    let bit = 1u128 << p;
    let (mut neg, mut pos, mut zero) = (Vec::new(), Vec::new(), Vec::new());
    for &v in &cell.verts {
        if vt.zero[v as usize] & bit != 0 {
            zero.push(v);
        } else if vt.pos[v as usize] & bit != 0 {
            pos.push(v);
        } else {
            neg.push(v);
        }
    }
    if neg.is_empty() || pos.is_empty() {
        out.push(cell);
        return Ok(());
    }
    let mut fresh = Vec::new();
    for &u in &neg {
        for &v in &pos {
            // u v is an edge iff the cell planes through both have rank 2; distinct planes
            // through two common points are never parallel, so two of them suffice.
            let common = vt.zero[u as usize] & vt.zero[v as usize] & cell.planes;
            if common.count_ones() < 2 {
                continue;
            }
            let q = common.trailing_zeros() as usize;
            let r = (common & (common - 1)).trailing_zeros() as usize;
            let h = intersect(&planes[p], &planes[q], &planes[r])?
                .ok_or_else(|| internal("a crossed edge is parallel to the cutting plane"))?;
            fresh.push(vt.get_or_insert(h, planes)?);
        }
    }
    let candidates = cell.planes | bit;
    for (strict, side) in [(neg, cell.side & !bit), (pos, cell.side | bit)] {
        let mut verts = strict;
        verts.extend_from_slice(&zero);
        verts.extend_from_slice(&fresh);
        if verts.len() < 4 {
            return Err(internal("a split produced a flat cell"));
        }
        let planes = facet_planes(candidates, &verts, vt);
        if planes.count_ones() < 4 || planes & bit == 0 {
            return Err(internal("a split cell has too few facets"));
        }
        out.push(Cell {
            planes,
            side,
            verts,
        });
    }
    Ok(())
}

/// Cut the grid box (planes `0..6`: `X = 0`, `X = 2 nx`, `Y = 0`, ...) by every other plane.
/// `O(cells * vertices^2)` per plane; the cells of `k` planes in general position number
/// `O(k^3)`.
pub(super) fn build_cells(planes: &[[i64; 4]], vt: &mut Vertices) -> CoreResult<Vec<Cell>> {
    let mut verts = Vec::with_capacity(8);
    for x in [0, 1] {
        for y in [2, 3] {
            for z in [4, 5] {
                let h = intersect(&planes[x], &planes[y], &planes[z])?
                    .ok_or_else(|| internal("degenerate grid box"))?;
                verts.push(vt.get_or_insert(h, planes)?);
            }
        }
    }
    // The box is on the positive side of X = 0 and the negative side of X - 2 nx = 0.
    let mut cells = vec![Cell {
        planes: 0b11_1111,
        side: 0b01_0101,
        verts,
    }];
    for p in 6..planes.len() {
        let mut next = Vec::with_capacity(cells.len() + cells.len() / 2);
        for cell in cells {
            split(cell, p, planes, vt, &mut next)?;
        }
        cells = next;
    }
    Ok(cells)
}

fn floor_div(n: i128, d: i128) -> i128 {
    let q = n / d;
    if (n % d != 0) && ((n < 0) != (d < 0)) {
        q - 1
    } else {
        q
    }
}

fn ceil_div(n: i128, d: i128) -> i128 {
    -floor_div(-n, d)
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

/// Per cell, `(set, unset)`: the voxel centres `(2i+1, 2j+1, 2k+1)` in the cell.
///
/// A centre on a plane counts for the cell on the positive side of the plane's canonical
/// form (first non-zero of `a, b, c` positive): that is the centre moved by
/// `(e, e^2, e^3)` for an infinitesimal `e`, a point on no plane, so every centre is
/// counted in exactly one cell. Per cell, every row `(j, k)` of its bounding box gets its
/// exact run of `i` from the cell's planes, then a popcount: `O(rows * planes)`.
pub(super) fn count_centres(
    cells: &[Cell],
    planes: &[[i64; 4]],
    vt: &Vertices,
    grid: &VoxelGrid,
) -> CoreResult<Vec<(u64, u64)>> {
    let [nx, ny, nz] = grid.shape;
    let words = grid.words();
    let span = |lo: f64, hi: f64, n: usize| -> (i64, i64) {
        // Centres 2i+1 in [lo, hi], widened by one voxel against rounding.
        let a = ((lo - 1.0) / 2.0).floor() as i64 - 1;
        let b = ((hi - 1.0) / 2.0).ceil() as i64 + 1;
        (a.max(0), b.min(n as i64 - 1))
    };
    let mut out = Vec::with_capacity(cells.len());
    for cell in cells {
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for &v in &cell.verts {
            let x = vt.approx[v as usize];
            for a in 0..3 {
                lo[a] = lo[a].min(x[a]);
                hi[a] = hi[a].max(x[a]);
            }
        }
        let (i0, i1) = span(lo[0], hi[0], nx);
        let (j0, j1) = span(lo[1], hi[1], ny);
        let (k0, k1) = span(lo[2], hi[2], nz);
        // Constraint per plane: A X + B Y + C Z + D >= delta.
        let mut cons = Vec::with_capacity(cell.planes.count_ones() as usize);
        for p in bits(cell.planes) {
            let s = cell.side_of(p) as i128;
            let q = planes[p].map(|x| x as i128 * s);
            cons.push((q, if s > 0 { 0i128 } else { 1 }));
        }
        let (mut set, mut total) = (0u64, 0u64);
        for k in k0..=k1 {
            let z = 2 * k as i128 + 1;
            for j in j0..=j1 {
                let y = 2 * j as i128 + 1;
                let (mut a, mut b) = (i0 as i128, i1 as i128);
                for (q, delta) in &cons {
                    // q0 X >= need, X = 2 i + 1.
                    let need = delta - q[1] * y - q[2] * z - q[3];
                    if q[0] > 0 {
                        a = a.max(ceil_div(ceil_div(need, q[0]) - 1, 2));
                    } else if q[0] < 0 {
                        b = b.min(floor_div(floor_div(need, q[0]) - 1, 2));
                    } else if need > 0 {
                        b = a - 1;
                    }
                    if a > b {
                        break;
                    }
                }
                if a > b {
                    continue;
                }
                let base = nx * (j as usize + ny * k as usize);
                set += count_range(words, base + a as usize, base + b as usize + 1);
                total += (b - a + 1) as u64;
            }
        }
        out.push((set, total - set));
    }
    Ok(out)
}

/// The vertices of `cell` on plane `q`, sorted: the key of that 2-face, shared by the two
/// cells beside it (every plane cuts every cell it crosses, so no vertex is missing).
pub(super) fn facet_key(cell: &Cell, q: usize, vt: &Vertices) -> Vec<u32> {
    let mut vs: Vec<u32> = cell
        .verts
        .iter()
        .copied()
        .filter(|&v| vt.on(v, q))
        .collect();
    vs.sort_unstable();
    vs
}

/// The planes of `mask`, lowest first.
pub(super) fn bits(mask: u128) -> impl Iterator<Item = usize> {
    let mut rest = mask;
    std::iter::from_fn(move || {
        (rest != 0).then(|| {
            let p = rest.trailing_zeros() as usize;
            rest &= rest - 1;
            p
        })
    })
}

pub(super) fn facet_area(lp: &[u32], vt: &Vertices) -> f64 {
    let p0 = vt.approx[lp[0] as usize];
    let mut n = [0f64; 3];
    for w in lp[1..].windows(2) {
        let (a, b) = (vt.approx[w[0] as usize], vt.approx[w[1] as usize]);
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
    let n = cell.verts.len().max(1) as f64;
    let mut c = [0f64; 3];
    for &v in &cell.verts {
        for (ca, xa) in c.iter_mut().zip(vt.approx[v as usize]) {
            *ca += xa / n;
        }
    }
    let mut volume = 0.0;
    for q in bits(cell.planes) {
        let lp = super::boundary::facet_loop(cell, q, planes, vt)?;
        let [a, b, cz, _] = planes[q].map(|x| x as f64);
        let len = (a * a + b * b + cz * cz).sqrt();
        let p = vt.approx[lp[0] as usize];
        let height = ((p[0] - c[0]) * a + (p[1] - c[1]) * b + (p[2] - c[2]) * cz).abs() / len;
        volume += facet_area(&lp, vt) * height / 3.0;
    }
    Ok(volume)
}

/// Inside iff more set than unset centres (ties outside).
///
/// A cell without centres (a sliver thinner than a voxel) first takes the voxel holding its
/// vertex centroid, then the label that minimises the area of the inside/outside boundary
/// around it: inside iff its facets shared with inside cells outweigh (in area) those shared
/// with outside cells or the box's outside, counting first only neighbours with centres,
/// then, sweep after sweep until nothing changes, all neighbours. A single voxel is coarse
/// evidence at that scale (the centroid rule alone makes spurious slivers and non-manifold
/// edges next to smooth convex solids); by the area rule, a sliver whose only inside
/// neighbour is across one facet stays outside (a convex facet is smaller than the others
/// together), and symmetrically for inside.
pub(super) fn labels(
    cells: &[Cell],
    counts: &[(u64, u64)],
    planes: &[[i64; 4]],
    vt: &Vertices,
    grid: &VoxelGrid,
) -> CoreResult<Vec<bool>> {
    let mut inside: Vec<bool> = cells
        .iter()
        .zip(counts)
        .map(|(cell, &(set, unset))| {
            if set + unset > 0 {
                return set > unset;
            }
            let mut c = [0f64; 3];
            for &v in &cell.verts {
                for (ca, xa) in c.iter_mut().zip(vt.approx[v as usize]) {
                    *ca += xa;
                }
            }
            let n = cell.verts.len() as f64;
            let idx = c.map(|ca| (ca / n / 2.0).floor() as i64);
            grid.get(idx[0], idx[1], idx[2])
        })
        .collect();
    let empty: Vec<usize> = (0..cells.len())
        .filter(|&c| counts[c].0 + counts[c].1 == 0)
        .collect();
    if empty.is_empty() {
        return Ok(inside);
    }
    // The 2-faces of the empty cells, then their other cells (u32::MAX: the box outside).
    let mut other: HashMap<(usize, Vec<u32>), (usize, u32)> = HashMap::new();
    for &ci in &empty {
        for q in bits(cells[ci].planes) {
            other.insert((q, facet_key(&cells[ci], q, vt)), (ci, u32::MAX));
        }
    }
    for (ci, cell) in cells.iter().enumerate() {
        for q in bits(cell.planes) {
            if let Some(e) = other.get_mut(&(q, facet_key(cell, q, vt))) {
                if e.0 != ci {
                    e.1 = ci as u32;
                }
            }
        }
    }
    let mut around: Vec<Vec<(u32, f64)>> = Vec::with_capacity(empty.len());
    for &ci in &empty {
        let mut list = Vec::new();
        for q in bits(cells[ci].planes) {
            let nb = other[&(q, facet_key(&cells[ci], q, vt))].1;
            let lp = super::boundary::facet_loop(&cells[ci], q, planes, vt)?;
            list.push((nb, facet_area(&lp, vt)));
        }
        around.push(list);
    }
    let has_centres = |c: u32| c == u32::MAX || counts[c as usize].0 + counts[c as usize].1 > 0;
    for sweep in 0..100 {
        let mut changed = false;
        for (&ci, list) in empty.iter().zip(&around) {
            let (mut yes, mut no) = (0f64, 0f64);
            for &(nb, area) in list {
                if sweep == 0 && !has_centres(nb) {
                    continue;
                }
                if nb != u32::MAX && inside[nb as usize] {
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
    Ok(inside)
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
            }
        }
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
