//! Row hulls: exact extremes of a linear function over a growing voxel set without
//! scanning it.
//!
//! [`super::preimage::SurfelPlaneRecognizer`] needs, at every new polygon vertex, the
//! minimum and maximum of `f(p) = a p_i + b p_j + c p_k` (`c != 0` has the sign of the
//! orientation) over all stored voxels, and the *first* stored voxel attaining each (its
//! cuts, hence its polygons, depend on that choice). A plain scan is O(n) per vertex, so a
//! growing face costs O(n^2).
//!
//! Here the voxels are split into *rows* (equal `p_j`). In a row `f = a x + c z + const`
//! with `x = p_i`, `z = p_k`, and for `c > 0` its maximum is attained on the upper convex
//! hull of the row's points `(x, z)` (for `c < 0` on the lower one). A row of a digital
//! plane is a digital line, whose hull has a handful of vertices, so a query costs
//! O(#rows x #hull vertices) instead of O(n). Ties are kept exact: every hull edge records
//! the first voxel lying strictly inside it (collinear points), a vertex the first voxel at
//! its position; a point strictly below the hull can never attain the maximum again (the
//! hull only grows), so it is dropped for good.
//!
//! All arithmetic is `i64` under the bounds of the recogniser's fast path (coefficients
//! at most `2^40`, coordinates at most `2^20`: every product and sum stays below `2^63`);
//! the caller checks them. Cross products of coordinate differences stay below `2^43`.

/// No voxel (an edge with no point strictly inside it).
const NONE: usize = usize::MAX;

/// Rows are kept in a dense vector; a set whose rows span more than this is not indexed
/// (the recogniser falls back to its block scan).
pub(super) const MAX_ROW_SPAN: i64 = 1 << 14;

/// A hull vertex `(x, z)`, the first voxel `idx` there, and the first voxel strictly
/// inside the edge to the next vertex (`NONE` if none).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct HullVertex {
    x: i64,
    z: i64,
    idx: usize,
    inner: usize,
}

/// `(q - o) x (r - o)`: positive when `r` is above the line from `o` to `q` (`o.x < q.x`).
fn cross(o: &HullVertex, q: &HullVertex, r: &HullVertex) -> i64 {
    (q.x - o.x) * (r.z - o.z) - (q.z - o.z) * (r.x - o.x)
}

/// The upper convex hull of the points `(x, z)` of one row, vertices by increasing `x`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
struct Chain {
    v: Vec<HullVertex>,
}

impl Chain {
    /// Add the point `(x, z)` of voxel `idx`, later than every voxel already added.
    fn insert(&mut self, x: i64, z: i64, idx: usize) {
        let p = HullVertex {
            x,
            z,
            idx,
            inner: NONE,
        };
        let v = &mut self.v;
        let pos = v.partition_point(|h| h.x < x);
        if pos < v.len() && v[pos].x == x {
            if z <= v[pos].z {
                return; // below a vertex, or on it (whose first voxel is earlier)
            }
            // Above a vertex: it and its edges' inner points fall below the new hull.
            v.remove(pos);
        } else if pos > 0 && pos < v.len() {
            let c = cross(&v[pos - 1], &v[pos], &p);
            if c < 0 {
                return;
            }
            if c == 0 {
                v[pos - 1].inner = v[pos - 1].inner.min(idx);
                return;
            }
        }
        if pos > 0 {
            // The edge from the left neighbour now ends at `p`, strictly above the old one.
            v[pos - 1].inner = NONE;
        }
        v.insert(pos, p);
        let mut j = pos;
        // Restore convexity on the left: drop vertices not strictly above their new edge,
        // keeping the first voxel of a collinear one as an inner point of that edge.
        while j >= 2 {
            let (a, b) = (v[j - 2], v[j - 1]);
            let c = cross(&a, &v[j], &b);
            if c > 0 {
                break;
            }
            v[j - 2].inner = if c == 0 {
                a.inner.min(b.idx).min(b.inner)
            } else {
                NONE
            };
            v.remove(j - 1);
            j -= 1;
        }
        // And on the right.
        while j + 2 < v.len() {
            let (b, r) = (v[j + 1], v[j + 2]);
            let c = cross(&v[j], &r, &b);
            if c > 0 {
                break;
            }
            v[j].inner = if c == 0 {
                v[j].inner.min(b.idx).min(b.inner)
            } else {
                NONE
            };
            v.remove(j + 1);
        }
    }

    /// Max of `a x + c z + k` (`c > 0`) over the row's points and the first voxel
    /// attaining it; `None` for an empty row.
    #[inline]
    fn max(&self, a: i64, c: i64, k: i64) -> Option<(i64, usize)> {
        let first = self.v.first()?;
        let mut best = a * first.x + c * first.z + k;
        let mut idx = first.idx;
        let mut prev = best;
        for (e, h) in self.v.iter().enumerate().skip(1) {
            let val = a * h.x + c * h.z + k;
            if val > best {
                (best, idx) = (val, h.idx);
            } else if val == best {
                idx = idx.min(h.idx);
                if prev == val {
                    // The whole edge attains the max: its inner points too.
                    idx = idx.min(self.v[e - 1].inner);
                }
            }
            prev = val;
        }
        Some((best, idx))
    }
}

/// Rows are grouped by this many, each group with the bounding box of its points, so
/// that a query skips the groups that cannot beat a given value.
const GROUP: usize = 16;

/// Bounding box `[x_min, x_max, z_min, z_max]` of no point.
const EMPTY_BOX: [i64; 4] = [i64::MAX, i64::MIN, i64::MAX, i64::MIN];

/// The upper and lower hulls of every row of one dominant axis `k`: rows by `p_j`,
/// points `(p_i, p_k)` (the lower hull as the upper hull of `(p_i, -p_k)`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) struct RowHulls {
    i: usize,
    j: usize,
    k: usize,
    /// Row `base + r` is `rows[r]`; `base` is a multiple of `GROUP` rows away from the
    /// first row ever added, so that groups never shift.
    base: i64,
    rows: Vec<[Chain; 2]>,
    /// Bounding box of the points of rows `GROUP g ..< GROUP (g + 1)`.
    groups: Vec<[i64; 4]>,
    /// Bounding box of all the points (a first test that often skips every group).
    all: [i64; 4],
}

impl RowHulls {
    pub(super) fn new(i: usize, j: usize, k: usize) -> RowHulls {
        RowHulls {
            i,
            j,
            k,
            base: 0,
            rows: Vec::new(),
            groups: Vec::new(),
            all: EMPTY_BOX,
        }
    }

    /// Add voxel `idx` at `p` (later than every voxel already added). `false`, adding
    /// nothing, when the rows would span more than [`MAX_ROW_SPAN`].
    pub(super) fn insert(&mut self, p: &[i64; 3], idx: usize) -> bool {
        let r = p[self.j];
        if self.rows.is_empty() {
            self.base = r;
        }
        let end = self.base + self.rows.len() as i64;
        if end.max(r + 1) - self.base.min(r) > MAX_ROW_SPAN {
            return false;
        }
        if r < self.base {
            // Prepend whole groups, with slack (amortised O(1) per row).
            let need = (self.base - r) as usize + self.rows.len();
            let add = need.div_ceil(GROUP) * GROUP;
            self.rows
                .splice(0..0, std::iter::repeat_with(Default::default).take(add));
            self.groups
                .splice(0..0, std::iter::repeat_n(EMPTY_BOX, add / GROUP));
            self.base -= add as i64;
        } else if r >= end {
            let len = (r - self.base + 1) as usize;
            self.rows.resize_with(len, Default::default);
            self.groups.resize(len.div_ceil(GROUP), EMPTY_BOX);
        }
        let at = (r - self.base) as usize;
        let (x, z) = (p[self.i], p[self.k]);
        for g in [&mut self.groups[at / GROUP], &mut self.all] {
            *g = [g[0].min(x), g[1].max(x), g[2].min(z), g[3].max(z)];
        }
        let row = &mut self.rows[at];
        row[0].insert(x, z, idx);
        row[1].insert(x, -z, idx);
        true
    }

    /// The largest value of `c . p` strictly above `above` and the first voxel attaining
    /// it (`c[k] != 0`); `None` when no voxel exceeds `above`. `c` and the coordinates
    /// must be within the fast bounds.
    pub(super) fn max_above(&self, c: &[i64; 3], above: i64) -> Option<(i64, usize)> {
        let (a, b, ck) = (c[self.i], c[self.j], c[self.k]);
        // c_k z = |c_k| (sign z): the upper hull for c_k > 0, the lower one else.
        let (side, cz) = if ck > 0 { (0, ck) } else { (1, -ck) };
        // Max of `c . p` over the box `bx` times the rows `first..=last`.
        let bound = |bx: &[i64; 4], first: i64, last: i64| {
            (a * bx[0]).max(a * bx[1]) + (b * first).max(b * last) + (ck * bx[2]).max(ck * bx[3])
        };
        let end = self.base + self.rows.len() as i64 - 1;
        if self.rows.is_empty() || bound(&self.all, self.base, end) <= above {
            return None;
        }
        let mut best: Option<(i64, usize)> = None;
        for (g, bx) in self.groups.iter().enumerate() {
            if bx[0] > bx[1] {
                continue;
            }
            let first = self.base + (g * GROUP) as i64;
            let bound = bound(bx, first, first + GROUP as i64 - 1);
            // A group that can only tie with the best so far may still hold an earlier
            // voxel attaining it.
            if bound <= above || best.is_some_and(|(bv, _)| bound < bv) {
                continue;
            }
            let rows = &self.rows[g * GROUP..((g + 1) * GROUP).min(self.rows.len())];
            for (r, row) in rows.iter().enumerate() {
                let k = b * (first + r as i64);
                let Some((val, idx)) = row[side].max(a, cz, k) else {
                    continue;
                };
                if val <= above {
                    continue;
                }
                best = match best {
                    Some((bv, bi)) if bv > val || (bv == val && bi < idx) => Some((bv, bi)),
                    _ => Some((val, idx)),
                };
            }
        }
        best
    }

    /// The smallest value of `c . p` strictly below `below` and the first voxel attaining
    /// it (`-max_above` of `-c`).
    pub(super) fn min_below(&self, c: &[i64; 3], below: i64) -> Option<(i64, usize)> {
        self.max_above(&c.map(|x| -x), -below)
            .map(|(v, idx)| (-v, idx))
    }

    /// Max of `c . p` over the voxels and the first voxel attaining it.
    #[cfg(test)]
    fn max(&self, c: &[i64; 3]) -> Option<(i64, usize)> {
        self.max_above(c, i64::MIN)
    }

    /// Min of `c . p` over the voxels and the first voxel attaining it.
    #[cfg(test)]
    fn min(&self, c: &[i64; 3]) -> Option<(i64, usize)> {
        self.min_below(c, i64::MAX)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// splitmix64, as in the recogniser's tests.
    struct Rng(u64);

    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        }
        fn range(&mut self, lo: i64, hi: i64) -> i64 {
            lo + (self.next() % (hi - lo + 1) as u64) as i64
        }
    }

    /// Max of `c . p` and its first index by brute force.
    fn brute(points: &[[i64; 3]], c: &[i64; 3]) -> Option<(i64, usize)> {
        let mut best: Option<(i64, usize)> = None;
        for (n, p) in points.iter().enumerate() {
            let v = c[0] * p[0] + c[1] * p[1] + c[2] * p[2];
            if best.is_none_or(|(b, _)| v > b) {
                best = Some((v, n));
            }
        }
        best
    }

    #[test]
    fn extremes_and_first_indices_match_brute_force() {
        let mut rng = Rng(7);
        for trial in 0..3000 {
            let k = trial % 3;
            let [i, j] = [[1, 2], [0, 2], [0, 1]][k];
            let mut hulls = RowHulls::new(i, j, k);
            let mut points = Vec::new();
            // Small ranges: many duplicates, collinear points and ties.
            let r = rng.range(1, 4);
            let n = rng.range(1, 40) as usize;
            for idx in 0..n {
                let mut p = [0; 3];
                for x in p.iter_mut() {
                    *x = rng.range(-r, r);
                }
                // Often near a plane, as a digital plane's voxels are.
                if rng.next().is_multiple_of(2) {
                    p[k] = (p[i] + 2 * p[j]).div_euclid(3);
                }
                assert!(hulls.insert(&p, idx));
                points.push(p);
                for _ in 0..4 {
                    let mut c = [0; 3];
                    for x in c.iter_mut() {
                        *x = rng.range(-3, 3);
                    }
                    if c[k] == 0 {
                        c[k] = if rng.next().is_multiple_of(2) { 1 } else { -1 };
                    }
                    assert_eq!(hulls.max(&c), brute(&points, &c), "{points:?} {c:?}");
                    let neg = c.map(|x| -x);
                    let lo = brute(&points, &neg).map(|(v, n)| (-v, n));
                    assert_eq!(hulls.min(&c), lo, "{points:?} {c:?}");
                    let t = rng.range(-8, 8);
                    let hi = brute(&points, &c).filter(|&(v, _)| v > t);
                    assert_eq!(hulls.max_above(&c, t), hi, "{points:?} {c:?} {t}");
                }
            }
        }
    }

    #[test]
    fn rows_too_far_apart_are_refused() {
        let mut hulls = RowHulls::new(0, 1, 2);
        assert!(hulls.insert(&[0, 0, 0], 0));
        assert!(!hulls.insert(&[0, MAX_ROW_SPAN, 0], 1));
        assert!(hulls.insert(&[0, 1 - MAX_ROW_SPAN, 0], 1));
        assert_eq!(hulls.max(&[0, 1, 1]), Some((0, 0)));
        assert_eq!(hulls.min(&[0, 1, 1]), Some((1 - MAX_ROW_SPAN, 1)));
    }
}
