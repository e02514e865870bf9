//! Surfel-aware exact incremental plane recognition on the preimage polygon (segmentation's recogniser).
//!
//! A *point* is an integer voxel `p` given with a surfel direction `d` (the unit step
//! from the inner voxel to the empty outer voxel, an index into
//! [`crate::surface::DIRECTIONS`]). A set of points is a *digital plane of thickness
//! `t = num / den`* iff there is a real normal `n` with a dominant axis and sign — for the
//! dominant axis `z` and sign `s = ±1`, `n = (alpha, beta, s)` with `|alpha|, |beta| <= 1`,
//! and likewise for `x` and `y` (six *orientations*) — such that
//!
//! 1. thickness: `max f - min f < t` over the voxels, `f(p) = alpha x + beta y + s z`;
//! 2. orientation: `n . d > 0` for every surfel direction `d` (the normal points out).
//!
//! [`SurfelPlaneRecognizer`] keeps, for every orientation still feasible, the exact *preimage*:
//! the convex polygon of the feasible `(alpha, beta)`. It starts as the closed square
//! `[-1, 1]^2`; every constraint (1) is a strict strip `den |alpha dx + beta dy + s dz| <
//! num` for a pair of voxels, every constraint (2) a strict half-plane through the origin
//! or a constant. The polygon stored is the *closure* of the preimage, a cyclic list of
//! integer lines `u alpha + v beta <= w`; every vertex is the intersection of two of them
//! and is stored as exact rationals `(A / D, B / D)` obtained by Cramer's rule from the two
//! lines, so the integer sizes never grow with the number of points.
//!
//! Two facts make this exact and cheap:
//!
//! * With all data constraints strict and the square closed, the preimage is non-empty iff
//!   its closure has a non-empty interior — *except* for pairs of voxels in the same
//!   column of the dominant axis (`dx = dy = 0`), whose constraint is the constant
//!   `den |dz| < num`; those are checked apart (a column map per axis).
//! * `W(alpha, beta) = max f - min f` is convex and piecewise linear, so a new voxel cannot
//!   shrink the closed polygon if `W <= t` still holds at every polygon vertex. Every
//!   vertex caches the exact min and max of `f` (scaled by its `D`) and the voxels
//!   attaining them: adding a voxel updates the caches in O(#vertices); only when a vertex
//!   is violated is the polygon clipped by the strip of the offending pair, and only the new
//!   vertices need the extremes over all stored voxels. Those come from the *row hulls* of
//!   [`super::hull`] (per dominant axis, the upper and lower convex hulls of every row of
//!   voxels, with the first voxel attaining each extreme kept exactly) in
//!   O(#rows x #hull vertices) instead of a scan; a small set, or one outside the `i64`
//!   fast bounds, is scanned by blocks of 64 voxels with bounding-box pruning.
//!
//! The contract is the one of DGtal's plane recognisers: [`SurfelPlaneRecognizer::extend`] adds a
//! point iff the set stays a digital plane and otherwise leaves the recogniser *exactly*
//! unchanged; [`SurfelPlaneRecognizer::is_extendable`] answers the same question without
//! mutating. Recognition is exact: the answer does not depend on the insertion order.
//!
//! Complexity: `extend` is O(#vertices) amortised (the polygon has a handful of vertices in
//! practice) plus, per polygon clip, O(#rows) for a large set (O(n) for a small one); the
//! voxel list is stored for those recomputations. A call allocates nothing in the steady
//! state: the candidate preimages and the work lists are thread-local buffers, reused.
//!
//! Range: all arithmetic is checked `i128` (lines in `i64`). With `R` the largest absolute
//! voxel coordinate, no overflow can occur while `den * R + num <= 2^40`; beyond, the
//! operations return [`CoreError::Overflow`] instead of a wrong answer.

use std::cell::{Cell, RefCell};

use super::hull::RowHulls;
use crate::error::{CoreError, CoreResult};
use crate::hash::FastMap;
use crate::surface::DIRECTIONS as DIRS;

/// Largest denominator (dominant normal component) tried by
/// [`SurfelPlaneRecognizer::simplest_normal`] before it falls back to an interior rational point.
pub const SIMPLEST_NORMAL_MAX_DENOMINATOR: i64 = 1 << 20;

/// Largest dominant component tried by [`SurfelPlaneRecognizer::normal_near`].
pub const NEAR_NORMAL_MAX_DENOMINATOR: i64 = 1 << 14;

/// Multiples of the hint [`SurfelPlaneRecognizer::quick_witness`] tries (callgrind, one
/// thread, `segment_planes` on the STEP-to-STEP part: 2, 4, 8, 16 or 32 multiples cost 683,
/// 664, 640, 640 and 640 M instructions).
pub const QUICK_WITNESS_MULTIPLES: i64 = 8;

/// A direction value that adds no orientation constraint: with it the recogniser decides
/// plain point sets (both signs of every axis stay feasible).
pub const NO_DIRECTION: u8 = 6;

/// Stored voxels are scanned by runs of this many, skipping a run whose bounding box
/// cannot beat the current extremes.
const BLOCK: usize = 64;

/// Runs of this many blocks have a bounding box of their own (a second pruning level).
const SUPER: usize = 64;

/// Largest vertex coefficient and voxel coordinate for which `d f` is evaluated in `i64`
/// without overflow checks: `3 * 2^40 * 2^20 < 2^63`.
const FAST_COEF: i128 = 1 << 40;
const FAST_COORD: i64 = 1 << 20;

/// Largest coefficient for which a block's extremes of `d f` are computed in `f64`
/// (with `FAST_COORD`: every product below `2^51`, every sum below `2^53`, so exact).
const F64_COEF: i64 = 1 << 31;

const OV: &str = "digital plane recognition";

crate::exact::checked_i128!(, OV);
use crate::exact::gcd;

/// An orientation: dominant axis `k` with sign `s`; `(alpha, beta)` are the normal
/// components on the other axes `i < j`.
#[derive(Debug, Clone, Copy)]
struct Frame {
    i: usize,
    j: usize,
    k: usize,
    s: i64,
}

impl Frame {
    fn of(o: usize) -> Frame {
        let k = o / 2;
        let [i, j] = [[1, 2], [0, 2], [0, 1]][k];
        Frame {
            i,
            j,
            k,
            s: if o.is_multiple_of(2) { 1 } else { -1 },
        }
    }

    /// The integer normal with `alpha = m / q`, `beta = n / q`, gcd-reduced.
    fn normal(&self, m: i64, n: i64, q: i64) -> [i64; 3] {
        let g = gcd(gcd(m as i128, n as i128), q as i128).max(1) as i64;
        let mut out = [0; 3];
        out[self.i] = m / g;
        out[self.j] = n / g;
        out[self.k] = self.s * q / g;
        out
    }
}

/// The closed half-plane `u alpha + v beta <= w`. `strict` marks data constraints (the
/// preimage is open there); the four lines of the square are closed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Line {
    u: i64,
    v: i64,
    w: i64,
    strict: bool,
}

/// A polygon vertex `(a / d, b / d)`, `d > 0`, with, when `cached`, the min and max of
/// `d f` over the stored voxels and the indices of voxels attaining them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Vertex {
    a: i128,
    b: i128,
    d: i128,
    lo: i128,
    hi: i128,
    arg_lo: usize,
    arg_hi: usize,
    cached: bool,
}

impl Vertex {
    /// Intersection of two non-parallel lines, by Cramer's rule (cannot overflow: the
    /// lines are `i64`). `None` when they are parallel.
    fn meet(l1: &Line, l2: &Line) -> Option<Vertex> {
        let (u1, v1, w1) = (l1.u as i128, l1.v as i128, l1.w as i128);
        let (u2, v2, w2) = (l2.u as i128, l2.v as i128, l2.w as i128);
        let mut d = u1 * v2 - u2 * v1;
        let mut a = w1 * v2 - w2 * v1;
        let mut b = u1 * w2 - u2 * w1;
        if d == 0 {
            return None;
        }
        if d < 0 {
            (d, a, b) = (-d, -a, -b);
        }
        Some(Vertex {
            a,
            b,
            d,
            lo: 0,
            hi: 0,
            arg_lo: 0,
            arg_hi: 0,
            cached: false,
        })
    }

    /// `d * f(p)` for the orientation `fr`.
    #[inline]
    fn value(&self, fr: &Frame, p: &[i64; 3]) -> CoreResult<i128> {
        let x = mul(self.a, p[fr.i] as i128)?;
        let y = mul(self.b, p[fr.j] as i128)?;
        let z = mul(self.d * fr.s as i128, p[fr.k] as i128)?;
        add(add(x, y)?, z)
    }

    /// The coefficients of `d f` per axis in `i64` when `d f(p)` cannot overflow `i64`
    /// for voxels with coordinates of absolute value at most `rmax`.
    #[inline]
    fn fast(&self, fr: &Frame, rmax: i64) -> Option<[i64; 3]> {
        let big = self.a.abs().max(self.b.abs()).max(self.d);
        if big > FAST_COEF || rmax > FAST_COORD {
            return None;
        }
        let mut c = [0i64; 3];
        c[fr.i] = self.a as i64;
        c[fr.j] = self.b as i64;
        c[fr.k] = self.d as i64 * fr.s;
        Some(c)
    }

    /// Sign of `u alpha + v beta - w` at the vertex.
    fn side(&self, l: &Line) -> CoreResult<std::cmp::Ordering> {
        if let (Ok(a), Ok(b), Ok(d)) = (
            i64::try_from(self.a),
            i64::try_from(self.b),
            i64::try_from(self.d),
        ) {
            // Products of two `i64` are below `2^126`, their sums below `2^127`: the
            // common case needs no overflow checks.
            let wide = |x: i64, y: i64| x as i128 * y as i128;
            let s = wide(l.u, a) + wide(l.v, b);
            return Ok(s.cmp(&wide(l.w, d)));
        }
        let s = add(mul(l.u as i128, self.a)?, mul(l.v as i128, self.b)?)?;
        Ok(s.cmp(&mul(l.w as i128, self.d)?))
    }

    fn include(&mut self, value: i128, index: usize) {
        if !self.cached {
            (self.lo, self.hi, self.arg_lo, self.arg_hi) = (value, value, index, index);
            self.cached = true;
        } else if value < self.lo {
            (self.lo, self.arg_lo) = (value, index);
        } else if value > self.hi {
            (self.hi, self.arg_hi) = (value, index);
        }
    }
}

/// The closed preimage of one orientation: `verts[i] = lines[i] ∩ lines[i + 1]`, CCW.
#[derive(Debug, PartialEq, Eq)]
struct Preimage {
    lines: Vec<Line>,
    verts: Vec<Vertex>,
    /// Directions whose orientation constraint has been applied (bit mask).
    dirs: u8,
}

impl Clone for Preimage {
    fn clone(&self) -> Self {
        Preimage {
            lines: self.lines.clone(),
            verts: self.verts.clone(),
            dirs: self.dirs,
        }
    }

    /// Reuses the allocations of `self` (the candidate preimages of every attempt).
    fn clone_from(&mut self, source: &Self) {
        self.lines.clone_from(&source.lines);
        self.verts.clone_from(&source.verts);
        self.dirs = source.dirs;
    }
}

thread_local! {
    /// Buffers reused by every call on this thread, so that the steady state allocates
    /// nothing: the candidate preimages of `attempt`, the points of `extend_many`.
    static CANDIDATE: RefCell<[Option<Preimage>; 6]> = RefCell::new(Default::default());
    static EXTRA: Cell<Vec<[i64; 3]>> = const { Cell::new(Vec::new()) };
    static SCRATCH: Cell<AdvanceBuffers> = Cell::new(AdvanceBuffers::default());
    /// The updated vertices of `extend_in_place`.
    static UPDATED: Cell<Vec<Vertex>> = const { Cell::new(Vec::new()) };
    /// The column extents of a batch (`column_dead`).
    static COLUMNS: RefCell<ColumnMap> = RefCell::new(ColumnMap::default());
}

impl Preimage {
    fn square() -> Preimage {
        let sq = |u, v| Line {
            u,
            v,
            w: 1,
            strict: false,
        };
        let lines = vec![sq(1, 0), sq(0, 1), sq(-1, 0), sq(0, -1)];
        let verts = (0..4)
            .map(|n| Vertex::meet(&lines[n], &lines[(n + 1) % 4]).expect("square corners"))
            .collect();
        Preimage {
            lines,
            verts,
            dirs: 0,
        }
    }

    /// Intersect with the closed half-plane `line`. Returns `false` if the result has an
    /// empty interior (the polygon is then left unspecified and must be dropped).
    fn clip(&mut self, line: Line) -> CoreResult<bool> {
        use std::cmp::Ordering::*;
        let m = self.verts.len();
        // The sides on the stack for the usual small polygon (no allocation per clip).
        let mut stack = [Equal; 32];
        let mut heap = Vec::new();
        let sides: &mut [std::cmp::Ordering] = if m <= stack.len() {
            &mut stack[..m]
        } else {
            heap.resize(m, Equal);
            &mut heap
        };
        for (s, v) in sides.iter_mut().zip(&self.verts) {
            *s = v.side(&line)?;
        }
        if !sides.contains(&Greater) {
            return Ok(true);
        }
        if !sides.contains(&Less) {
            return Ok(false);
        }
        // The vertices with side >= 0 form one cyclic run a..=b (convexity).
        let a = (0..m)
            .find(|&n| sides[n] != Less && sides[(n + m - 1) % m] == Less)
            .expect("a run start exists");
        let mut b = a;
        while sides[(b + 1) % m] != Less {
            b = (b + 1) % m;
        }
        // Keep lines b+1 ..= a (cyclic) and the vertices between them, in place: rotate
        // b+1 to the front and truncate; then the new line and its two vertices.
        let start = (b + 1) % m;
        let keep = (a + m - start) % m + 1;
        self.lines.rotate_left(start);
        self.lines.truncate(keep);
        self.verts.rotate_left(start);
        self.verts.truncate(keep - 1);
        let first = self.lines[0];
        let last = self.lines[keep - 1];
        self.lines.push(line);
        let internal = || CoreError::Internal("degenerate preimage clip".into());
        self.verts
            .push(Vertex::meet(&last, &line).ok_or_else(internal)?);
        self.verts
            .push(Vertex::meet(&line, &first).ok_or_else(internal)?);
        Ok(true)
    }
}

/// Per dominant axis: (coordinate on the other two axes) -> (min, max) on the axis.
type ColumnMap = FastMap<(i64, i64), (i64, i64)>;

/// Stored voxels plus the candidates being tried, indexed as one list.
struct Points<'a> {
    base: &'a [[i64; 3]],
    extra: &'a [[i64; 3]],
    /// `base` and `extra` per axis in `i32` (see [`Columns`]); `None` for few extras.
    base_cols: &'a Columns,
    extra_cols: Option<&'a Columns>,
    /// Largest absolute coordinate of all of them.
    rmax: i64,
}

/// Voxel coordinates per axis, clamped to `i32` (exact for coordinates of at most
/// `FAST_COORD`, the only case they are read), for the vectorised [`include_many`].
type Columns = [Vec<i32>; 3];

/// Extra points from this many on get [`Columns`] of their own.
const MANY: usize = 16;

fn push_columns(cols: &mut Columns, p: &[i64; 3]) {
    for (a, col) in cols.iter_mut().enumerate() {
        col.push(p[a].clamp(i32::MIN.into(), i32::MAX.into()) as i32);
    }
}

fn columns_of(points: &[[i64; 3]]) -> Columns {
    let mut cols: Columns = std::array::from_fn(|_| Vec::with_capacity(points.len()));
    for p in points {
        push_columns(&mut cols, p);
    }
    cols
}

/// The column slices of `cols` for indices `range`.
fn cols_range(cols: &Columns, range: std::ops::Range<usize>) -> [&[i32]; 3] {
    [0, 1, 2].map(|a| &cols[a][range.clone()])
}

/// The points a new vertex is first evaluated on (see `advance`), in evaluation order: the
/// stored extremes of the cached vertices (`head`, sorted), all extra points (indices
/// `extra`, in order) and the extremes found by full scans since (`tail`).
struct Support<'a> {
    head: &'a [usize],
    extra: std::ops::Range<usize>,
    tail: &'a mut Vec<usize>,
}

/// The buffers of one `advance`, reused (see [`SCRATCH`]).
#[derive(Default)]
struct AdvanceBuffers {
    cuts: Vec<Line>,
    head: Vec<usize>,
    tail: Vec<usize>,
}

impl Support<'_> {
    fn iter(&self) -> impl Iterator<Item = usize> + '_ {
        self.head
            .iter()
            .copied()
            .chain(self.extra.clone())
            .chain(self.tail.iter().copied())
    }

    /// Include the support's values `c . p` in `v`, in order (as [`include_fast`] would).
    fn include(&self, v: &mut Vertex, c: &[i64; 3], pts: &Points) {
        for &n in self.head {
            v.include(fdot(c, pts.get(n)) as i128, n);
        }
        let cols = pts.extra_cols.map(|e| cols_range(e, 0..pts.extra.len()));
        include_many(v, c, pts.extra, cols, self.extra.start);
        for &n in self.tail.iter() {
            v.include(fdot(c, pts.get(n)) as i128, n);
        }
    }
}

#[inline]
fn fdot(c: &[i64; 3], p: &[i64; 3]) -> i64 {
    c[0] * p[0] + c[1] * p[1] + c[2] * p[2]
}

/// Include the values `c . p` of `points` (indices from `first`) in `v`.
#[inline]
fn include_fast(v: &mut Vertex, c: &[i64; 3], points: &[[i64; 3]], first: usize) {
    for (e, p) in points.iter().enumerate() {
        v.include(fdot(c, p) as i128, first + e);
    }
}

/// Include the values `c . p` of `points` (indices from `first`) in `v`, as
/// [`include_fast`] does (`c` from [`Vertex::fast`], so coordinates of at most
/// `FAST_COORD`). With `cols` (the same points per axis) and coefficients of at
/// most [`F64_COEF`], the extremes are found in exact vectorised `f64` first, and only one
/// that beats the cache is looked up, as the first index attaining it (the one sequential
/// inclusion keeps).
#[inline]
fn include_many(
    v: &mut Vertex,
    c: &[i64; 3],
    points: &[[i64; 3]],
    cols: Option<[&[i32]; 3]>,
    first: usize,
) {
    let small = c.iter().all(|x| x.abs() <= F64_COEF);
    let Some([xs, ys, zs]) = cols.filter(|_| small && !points.is_empty()) else {
        include_fast(v, c, points, first);
        return;
    };
    let (lo, hi) = extremes_f64(&c.map(|x| x as f64), xs, ys, zs);
    let (lo, hi) = (lo as i64 as i128, hi as i64 as i128);
    let at = |x: i128| {
        let n = points.iter().position(|p| fdot(c, p) as i128 == x);
        first + n.expect("an extreme is attained")
    };
    if !v.cached {
        (v.lo, v.hi, v.arg_lo, v.arg_hi) = (lo, hi, at(lo), at(hi));
        v.cached = true;
        return;
    }
    if lo < v.lo {
        (v.lo, v.arg_lo) = (lo, at(lo));
    }
    if hi > v.hi {
        (v.hi, v.arg_hi) = (hi, at(hi));
    }
}

/// Min and max of `c . (x, y, z)` over the points of one block, in lanes of four (so
/// that they vectorise). `(inf, -inf)` for no points.
#[inline]
fn extremes_f64(c: &[f64; 3], xs: &[i32], ys: &[i32], zs: &[i32]) -> (f64, f64) {
    const L: usize = 4;
    let mut lo = [f64::INFINITY; L];
    let mut hi = [f64::NEG_INFINITY; L];
    let (xc, yc, zc) = (xs.chunks_exact(L), ys.chunks_exact(L), zs.chunks_exact(L));
    let tail = (xc.remainder(), yc.remainder(), zc.remainder());
    for ((x, y), z) in xc.zip(yc).zip(zc) {
        for l in 0..L {
            let f = c[0] * x[l] as f64 + c[1] * y[l] as f64 + c[2] * z[l] as f64;
            lo[l] = if f < lo[l] { f } else { lo[l] };
            hi[l] = if f > hi[l] { f } else { hi[l] };
        }
    }
    for ((x, y), z) in tail.0.iter().zip(tail.1).zip(tail.2) {
        let f = c[0] * *x as f64 + c[1] * *y as f64 + c[2] * *z as f64;
        lo[0] = lo[0].min(f);
        hi[0] = hi[0].max(f);
    }
    let lo = lo.iter().fold(f64::INFINITY, |a, &b| a.min(b));
    let hi = hi.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b));
    (lo, hi)
}

fn max_abs(points: &[[i64; 3]]) -> i64 {
    points
        .iter()
        .flatten()
        .map(|c| c.unsigned_abs().min(i64::MAX as u64) as i64)
        .max()
        .unwrap_or(0)
}

impl Points<'_> {
    fn get(&self, n: usize) -> &[i64; 3] {
        if n < self.base.len() {
            &self.base[n]
        } else {
            &self.extra[n - self.base.len()]
        }
    }
}

/// Exact incremental recogniser of digital planes of thickness `num / den` on voxels with
/// surfel directions (see the module documentation for the definition and the contract).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SurfelPlaneRecognizer {
    num: u32,
    den: u32,
    voxels: Vec<[i64; 3]>,
    /// The stored voxels per axis (vectorised block scans).
    coords: Columns,
    /// Bounding box of each run of `BLOCK` consecutive stored voxels (scan pruning).
    blocks: Vec<[[i64; 3]; 2]>,
    /// Bounding box of each run of `SUPER` consecutive blocks.
    supers: Vec<[[i64; 3]; 2]>,
    /// Largest absolute coordinate of the stored voxels.
    rmax: i64,
    /// Union of the surfel directions seen (bit mask).
    dirs: u8,
    /// The closed preimage of each orientation, `None` once infeasible.
    pre: [Option<Preimage>; 6],
    /// Column extents per dominant axis, `None` once both orientations of the axis died.
    columns: [Option<ColumnMap>; 3],
    /// Row hulls of the stored voxels per dominant axis, for exact extremes without a
    /// scan (see [`Hulls`]).
    hulls: [Hulls; 3],
}

/// The row hulls of one dominant axis: built once the voxels are many (below that a
/// block scan is as cheap), then kept up to date; dropped for good once both orientations
/// of the axis died or the voxels leave the fast bounds (the block scan then serves).
#[derive(Debug, Clone, PartialEq, Eq)]
enum Hulls {
    Unbuilt,
    Built(RowHulls),
    Off,
}

/// The row hulls are built from this many stored voxels on.
const HULL_MIN: usize = 256;

impl SurfelPlaneRecognizer {
    /// An empty recogniser of thickness `num / den` (`1 / 1` is the naive plane).
    ///
    /// # Panics
    /// If `num` or `den` is zero.
    pub fn new(num: u32, den: u32) -> Self {
        assert!(
            num > 0 && den > 0,
            "plane thickness num/den must be positive"
        );
        SurfelPlaneRecognizer {
            num,
            den,
            voxels: Vec::new(),
            coords: Default::default(),
            blocks: Vec::new(),
            supers: Vec::new(),
            rmax: 0,
            dirs: 0,
            pre: std::array::from_fn(|_| Some(Preimage::square())),
            columns: std::array::from_fn(|_| Some(ColumnMap::default())),
            hulls: std::array::from_fn(|_| Hulls::Unbuilt),
        }
    }

    /// Number of voxels stored (duplicates included).
    pub fn len(&self) -> usize {
        self.voxels.len()
    }

    pub fn is_empty(&self) -> bool {
        self.voxels.is_empty()
    }

    /// The stored voxels, in insertion order.
    pub fn voxels(&self) -> &[[i64; 3]] {
        &self.voxels
    }

    /// Add `(voxel, dir)` if the set stays a digital plane; returns whether it was added.
    /// On `false` (and on error) the recogniser is left exactly unchanged.
    ///
    /// O(#vertices) amortised, plus O(n) per preimage clip.
    pub fn extend(&mut self, voxel: [i64; 3], dir: u8) -> CoreResult<bool> {
        self.extend_many(&[(voxel, dir)])
    }

    /// Whether `extend(voxel, dir)` would succeed; never mutates.
    pub fn is_extendable(&self, voxel: [i64; 3], dir: u8) -> CoreResult<bool> {
        self.accepts(&[(voxel, dir)])
    }

    /// Whether `extend_many(points)` would succeed; never mutates.
    pub fn accepts(&self, points: &[([i64; 3], u8)]) -> CoreResult<bool> {
        with_voxels(points, |extra, mask| {
            let col_dead = self.column_dead(extra)?;
            let cols = (extra.len() >= MANY).then(|| columns_of(extra));
            let alive = CANDIDATE
                .with_borrow_mut(|out| self.attempt(extra, cols.as_ref(), mask, col_dead, out))?;
            Ok(alive != 0)
        })
    }

    /// Add all `points` if the union stays a digital plane, else nothing (all or nothing).
    pub fn extend_many(&mut self, points: &[([i64; 3], u8)]) -> CoreResult<bool> {
        with_voxels(points, |extra, mask| self.extend_voxels(extra, mask))
    }

    /// [`Self::extend_many`] on the voxels `extra` with the direction mask `mask`.
    fn extend_voxels(&mut self, extra: &[[i64; 3]], mask: u8) -> CoreResult<bool> {
        let col_dead = self.column_dead(extra)?;
        let cols = (extra.len() >= MANY).then(|| columns_of(extra));
        if self.extend_in_place(extra, cols.as_ref(), mask, col_dead) {
            return Ok(true);
        }
        let feasible = CANDIDATE.with_borrow_mut(|out| -> CoreResult<bool> {
            let alive = self.attempt(extra, cols.as_ref(), mask, col_dead, out)?;
            if alive == 0 {
                return Ok(false);
            }
            for (o, slot) in out.iter_mut().enumerate() {
                if alive >> o & 1 == 0 {
                    *slot = None;
                }
            }
            // The candidate becomes the state; the old state's buffers the next candidate.
            std::mem::swap(&mut self.pre, out);
            Ok(true)
        })?;
        if feasible {
            self.commit(extra, mask);
        }
        Ok(feasible)
    }

    /// The common case of [`Self::attempt`] without copying the preimages: when every
    /// feasible orientation already has the directions of `mask`, no column dies, every
    /// vertex is cached (and evaluated in `i64`, see [`Vertex::fast`]) and stays thin
    /// enough with the new points, `attempt` would only update the vertex caches (its
    /// strip clips keep every vertex, see `advance`), so do that and commit. Returns
    /// `false`, changing nothing, when that case does not apply.
    fn extend_in_place(
        &mut self,
        extra: &[[i64; 3]],
        cols: Option<&Columns>,
        mask: u8,
        col_dead: [bool; 3],
    ) -> bool {
        if self.voxels.is_empty() {
            return false;
        }
        let rmax = self.rmax.max(max_abs(extra));
        let (num, den) = (self.num as i128, self.den as i128);
        let nb = self.voxels.len();
        // The updated vertices, in order, written back only when all of them stay thin.
        let mut updated = UPDATED.take();
        updated.clear();
        let mut fits = true;
        'check: for (o, pre) in self.pre.iter().enumerate() {
            let Some(pre) = pre else { continue };
            let fr = Frame::of(o);
            if col_dead[fr.k] || mask & !pre.dirs != 0 {
                fits = false;
                break;
            }
            for v in &pre.verts {
                let Some(c) = v.fast(&fr, rmax).filter(|_| v.cached) else {
                    fits = false;
                    break 'check;
                };
                let mut w = *v;
                include_many(
                    &mut w,
                    &c,
                    extra,
                    cols.map(|e| cols_range(e, 0..extra.len())),
                    nb,
                );
                if den * (w.hi - w.lo) > num * v.d {
                    fits = false;
                    break 'check;
                }
                updated.push(w);
            }
        }
        if fits {
            let mut next = updated.iter();
            for pre in self.pre.iter_mut().flatten() {
                for v in pre.verts.iter_mut() {
                    *v = *next.next().expect("one update per vertex");
                }
            }
        }
        UPDATED.set(updated);
        if !fits {
            return false;
        }
        self.commit(extra, mask);
        true
    }

    /// Write into `out` the preimages after adding `extra` and return the mask of the
    /// orientations that survive (`out[o]` is unspecified for the others: their buffers
    /// are kept for the next attempt, see [`Self::extend_voxels`]).
    fn attempt(
        &self,
        extra: &[[i64; 3]],
        extra_cols: Option<&Columns>,
        mask: u8,
        col_dead: [bool; 3],
        out: &mut [Option<Preimage>; 6],
    ) -> CoreResult<u8> {
        let pts = Points {
            base: &self.voxels,
            extra,
            base_cols: &self.coords,
            extra_cols,
            rmax: self.rmax.max(max_abs(extra)),
        };
        for (slot, pre) in out.iter_mut().zip(&self.pre) {
            slot.clone_from(pre);
        }
        let mut alive = 0u8;
        for (o, slot) in out.iter_mut().enumerate() {
            let Some(pre) = slot.as_mut() else { continue };
            let fr = Frame::of(o);
            if !col_dead[fr.k] && self.advance(pre, &fr, &pts, mask)? {
                alive |= 1 << o;
            }
        }
        Ok(alive)
    }

    /// Whether adding `extra` puts two voxels of one column of axis `k` at distance
    /// `>= t` (the constant constraints, not seen by the polygons).
    fn column_dead(&self, extra: &[[i64; 3]]) -> CoreResult<[bool; 3]> {
        let mut dead = [false; 3];
        for (k, slot) in self.columns.iter().enumerate() {
            let Some(map) = slot else { continue };
            let fr = Frame::of(2 * k);
            if let [p] = extra {
                let (lo, hi) = map
                    .get(&(p[fr.i], p[fr.j]))
                    .copied()
                    .unwrap_or((p[k], p[k]));
                let spread = hi.max(p[k]) as i128 - lo.min(p[k]) as i128;
                dead[k] = mul(spread, self.den as i128)? >= self.num as i128;
                continue;
            }
            dead[k] = COLUMNS.with_borrow_mut(|local| -> CoreResult<bool> {
                local.clear();
                for p in extra {
                    let key = (p[fr.i], p[fr.j]);
                    let e = local
                        .entry(key)
                        .or_insert_with(|| map.get(&key).copied().unwrap_or((p[k], p[k])));
                    e.0 = e.0.min(p[k]);
                    e.1 = e.1.max(p[k]);
                    let spread = mul(e.1 as i128 - e.0 as i128, self.den as i128)?;
                    if spread >= self.num as i128 {
                        return Ok(true);
                    }
                }
                Ok(false)
            })?;
        }
        Ok(dead)
    }

    /// Update one orientation's preimage with the points `pts.extra`; `false` if it dies.
    fn advance(&self, pre: &mut Preimage, fr: &Frame, pts: &Points, mask: u8) -> CoreResult<bool> {
        let mut bufs = SCRATCH.take();
        let alive = self.advance_with(pre, fr, pts, mask, &mut bufs);
        SCRATCH.set(bufs);
        alive
    }

    /// [`Self::advance`] with reused buffers.
    fn advance_with(
        &self,
        pre: &mut Preimage,
        fr: &Frame,
        pts: &Points,
        mask: u8,
        bufs: &mut AdvanceBuffers,
    ) -> CoreResult<bool> {
        let AdvanceBuffers { cuts, head, tail } = bufs;
        // Orientation constraints of new directions: n . d > 0.
        let new = mask & !pre.dirs;
        for d in (0..6usize).filter(|d| new >> d & 1 == 1) {
            let (axis, sd) = (d / 2, if d.is_multiple_of(2) { 1 } else { -1 });
            if axis == fr.k {
                if sd != fr.s {
                    return Ok(false);
                }
                continue;
            }
            let (u, v) = if axis == fr.i { (-sd, 0) } else { (0, -sd) };
            let line = Line {
                u,
                v,
                w: 0,
                strict: true,
            };
            if !pre.clip(line)? {
                return Ok(false);
            }
        }
        pre.dirs |= mask;
        // Cached vertices see the new voxels.
        let nb = pts.base.len();
        for v in pre.verts.iter_mut().filter(|v| v.cached) {
            if let Some(c) = v.fast(fr, pts.rmax) {
                let cols = pts.extra_cols.map(|e| cols_range(e, 0..pts.extra.len()));
                include_many(v, &c, pts.extra, cols, nb);
                continue;
            }
            for (e, p) in pts.extra.iter().enumerate() {
                let val = v.value(fr, p)?;
                v.include(val, nb + e);
            }
        }
        // Few new points: clip first by their strips against every cached extreme voxel
        // (valid constraints, O(#vertices) each) so that most rejections need no scan.
        // Such a cut `f(p) - f(q) <= t` can only be violated at a vertex that is not
        // `thin`: at a cached vertex `f(p) - f(q) <= hi - lo` (the caches hold `p`). So
        // when every vertex is thin none of them cuts, and else only the vertices that are
        // not need testing: skipping a clip that would change nothing keeps the polygons
        // exactly as they would be.
        if pts.extra.len() <= 4 && !pre.verts.iter().all(|v| self.thin(v)) {
            cuts.clear();
            for v in pre.verts.iter().filter(|v| v.cached) {
                for e in nb..nb + pts.extra.len() {
                    let p = pts.get(e);
                    cuts.push(self.pair_line(fr, p, pts.get(v.arg_lo))?);
                    cuts.push(self.pair_line(fr, pts.get(v.arg_hi), p)?);
                }
            }
            cuts.sort_unstable_by_key(|l| (l.u, l.v, l.w));
            cuts.dedup();
            for &c in cuts.iter() {
                if !self.may_cut(pre, &c)? {
                    continue;
                }
                if !pre.clip(c)? {
                    return Ok(false);
                }
            }
        }
        // Voxels extreme at some vertex so far, plus the new ones: new vertices are first
        // evaluated on this small support; a violation there is already a valid cut, and
        // only a vertex that passes is scanned against all voxels.
        head.clear();
        head.extend(
            pre.verts
                .iter()
                .filter(|v| v.cached)
                .flat_map(|v| [v.arg_lo, v.arg_hi])
                .filter(|&n| n < nb),
        );
        head.sort_unstable();
        head.dedup();
        tail.clear();
        let support = Support {
            head,
            extra: nb..nb + pts.extra.len(),
            tail,
        };
        loop {
            cuts.clear();
            for v in &pre.verts {
                let (lo, hi, arg_lo, arg_hi) = if v.cached {
                    (v.lo, v.hi, v.arg_lo, v.arg_hi)
                } else {
                    let mut w = *v;
                    if let Some(c) = w.fast(fr, pts.rmax) {
                        support.include(&mut w, &c, pts);
                    } else {
                        for n in support.iter() {
                            w.include(w.value(fr, pts.get(n))?, n);
                        }
                    }
                    (w.lo, w.hi, w.arg_lo, w.arg_hi)
                };
                if self.too_thick(lo, hi, v.d)? {
                    cuts.push(self.pair_line(fr, pts.get(arg_hi), pts.get(arg_lo))?);
                }
            }
            if cuts.is_empty() {
                if pre.verts.iter().all(|v| v.cached) {
                    return Ok(true);
                }
                for v in pre.verts.iter_mut().filter(|v| !v.cached) {
                    self.full_scan(v, fr, pts, &support)?;
                    support.tail.push(v.arg_lo);
                    support.tail.push(v.arg_hi);
                }
                continue;
            }
            for &c in cuts.iter() {
                if !pre.clip(c)? {
                    return Ok(false);
                }
            }
        }
    }

    /// Whether `v` is cached and not too thick (`false` on overflow, the safe answer).
    fn thin(&self, v: &Vertex) -> bool {
        v.cached && self.too_thick(v.lo, v.hi, v.d) == Ok(false)
    }

    /// Whether the values `lo..=hi` at a vertex of denominator `d` are too far apart:
    /// `den (hi - lo) > num d`.
    #[inline]
    fn too_thick(&self, lo: i128, hi: i128, d: i128) -> CoreResult<bool> {
        let (num, den) = (self.num as i128, self.den as i128);
        if let (Ok(lo), Ok(hi), Ok(d)) = (i64::try_from(lo), i64::try_from(hi), i64::try_from(d)) {
            // `|hi - lo| < 2^64` and `d < 2^63`, times `u32`: below `2^96`, no overflow.
            return Ok((hi as i128 - lo as i128) * den > d as i128 * num);
        }
        Ok(mul(den, sub(hi, lo)?)? > mul(num, d)?)
    }

    /// Whether a pair cut `line` of the new points can put a vertex of `pre` strictly
    /// outside: only a vertex that is not [`Self::thin`] can be.
    fn may_cut(&self, pre: &Preimage, line: &Line) -> CoreResult<bool> {
        for v in &pre.verts {
            if !self.thin(v) && v.side(line)? == std::cmp::Ordering::Greater {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// Exact min / max of `d f` at `v` over all points: seeded with the support (which
    /// holds every extra point), then the stored voxels by blocks (a block is skipped when
    /// its bounding box shows it cannot hold a new extreme).
    fn full_scan(
        &self,
        v: &mut Vertex,
        fr: &Frame,
        pts: &Points,
        support: &Support,
    ) -> CoreResult<()> {
        if let Some(c) = v.fast(fr, pts.rmax) {
            self.full_scan_fast(v, fr.k, &c, pts, support);
            return Ok(());
        }
        for n in support.iter() {
            v.include(v.value(fr, pts.get(n))?, n);
        }
        let coef = [(v.a, fr.i), (v.b, fr.j), (v.d * fr.s as i128, fr.k)];
        for (bi, b) in self.blocks.iter().enumerate() {
            if v.cached {
                let (mut ub, mut lb) = (0i128, 0i128);
                for &(c, a) in &coef {
                    let (x, y) = (mul(c, b[0][a] as i128)?, mul(c, b[1][a] as i128)?);
                    ub = add(ub, x.max(y))?;
                    lb = add(lb, x.min(y))?;
                }
                if ub <= v.hi && lb >= v.lo {
                    continue;
                }
            }
            let start = bi * BLOCK;
            let end = (start + BLOCK).min(pts.base.len());
            for n in start..end {
                v.include(v.value(fr, &pts.base[n])?, n);
            }
        }
        Ok(())
    }

    /// [`Self::full_scan`] in `i64` (no overflow possible, see [`Vertex::fast`]), with the
    /// blocks pruned by runs first. Same result: a run or block is skipped only when it
    /// cannot hold a value strictly beyond the current extremes.
    fn full_scan_fast(
        &self,
        v: &mut Vertex,
        k: usize,
        c: &[i64; 3],
        pts: &Points,
        support: &Support,
    ) {
        support.include(v, c, pts);
        if let (Hulls::Built(h), true) = (&self.hulls[k], v.cached) {
            // Exact extremes of the stored voxels from the row hulls; as the block scan,
            // only a value strictly beyond the support's replaces it.
            // The support's extremes are values of `c . p` (within `i64`).
            if let Some((hi, at)) = h.max_above(c, v.hi as i64) {
                (v.hi, v.arg_hi) = (hi as i128, at);
            }
            if let Some((lo, at)) = h.min_below(c, v.lo as i64) {
                (v.lo, v.arg_lo) = (lo as i128, at);
            }
            return;
        }
        // `v` is cached here unless there are no points at all.
        let prune = |v: &Vertex, b: &[[i64; 3]; 2]| -> bool {
            let (mut ub, mut lb) = (0i64, 0i64);
            for a in 0..3 {
                let (x, y) = (c[a] * b[0][a], c[a] * b[1][a]);
                ub += x.max(y);
                lb += x.min(y);
            }
            v.cached && ub as i128 <= v.hi && lb as i128 >= v.lo
        };
        let base = pts.base;
        let vector = v.cached && c.iter().all(|x| x.abs() <= F64_COEF);
        let cf = c.map(|x| x as f64);
        // Vectorised: the first block that sets the final min (max), whose first index
        // attaining it is looked up at the end (later blocks only tie or lose).
        let (mut lo_at, mut hi_at) = (None, None);
        for (si, sb) in self.supers.iter().enumerate() {
            if prune(v, sb) {
                continue;
            }
            let b0 = si * SUPER;
            let b1 = (b0 + SUPER).min(self.blocks.len());
            for bi in b0..b1 {
                if prune(v, &self.blocks[bi]) {
                    continue;
                }
                let start = bi * BLOCK;
                let end = (start + BLOCK).min(base.len());
                if !vector {
                    include_fast(v, c, &base[start..end], start);
                    continue;
                }
                let [xs, ys, zs] = cols_range(pts.base_cols, start..end);
                let (lo, hi) = extremes_f64(&cf, xs, ys, zs);
                let (lo, hi) = (lo as i64 as i128, hi as i64 as i128);
                if lo < v.lo {
                    (v.lo, lo_at) = (lo, Some(start..end));
                }
                if hi > v.hi {
                    (v.hi, hi_at) = (hi, Some(start..end));
                }
            }
        }
        let first = |r: std::ops::Range<usize>, x: i128| {
            let n = base[r.clone()].iter().position(|p| fdot(c, p) as i128 == x);
            r.start + n.expect("an extreme is attained")
        };
        if let Some(r) = lo_at {
            v.arg_lo = first(r, v.lo);
        }
        if let Some(r) = hi_at {
            v.arg_hi = first(r, v.hi);
        }
    }

    /// The closed constraint `f(p) - f(q) <= t`:
    /// `den dx alpha + den dy beta <= num - den s dz`, `d = p - q`.
    fn pair_line(&self, fr: &Frame, p: &[i64; 3], q: &[i64; 3]) -> CoreResult<Line> {
        const SMALL: i64 = 1 << 29;
        if p.iter().chain(q).all(|c| c.abs() < SMALL) {
            // Differences below `2^30`, times `den < 2^32`, plus `num`: below `2^63`.
            let (den, d) = (self.den as i64, |a: usize| p[a] - q[a]);
            return Ok(Line {
                u: den * d(fr.i),
                v: den * d(fr.j),
                w: self.num as i64 - den * fr.s * d(fr.k),
                strict: true,
            });
        }
        let den = self.den as i128;
        let d = |a: usize| p[a] as i128 - q[a] as i128;
        let u = to_i64(mul(den, d(fr.i))?)?;
        let v = to_i64(mul(den, d(fr.j))?)?;
        let w = to_i64(sub(self.num as i128, mul(den * fr.s as i128, d(fr.k))?)?)?;
        Ok(Line {
            u,
            v,
            w,
            strict: true,
        })
    }

    /// Store the points `extra` (the preimages are already updated).
    fn commit(&mut self, extra: &[[i64; 3]], mask: u8) {
        self.dirs |= mask;
        self.rmax = self.rmax.max(max_abs(extra));
        self.voxels.reserve(extra.len());
        for col in self.coords.iter_mut() {
            col.reserve(extra.len());
        }
        for p in extra {
            let n = self.voxels.len();
            if n.is_multiple_of(BLOCK * SUPER) {
                self.supers.push([*p, *p]);
            } else {
                grow_box(self.supers.last_mut().expect("a run"), p);
            }
            if n.is_multiple_of(BLOCK) {
                self.blocks.push([*p, *p]);
            } else {
                grow_box(self.blocks.last_mut().expect("a block"), p);
            }
            self.voxels.push(*p);
            push_columns(&mut self.coords, p);
        }
        for k in 0..3 {
            self.update_hulls(k, extra.len());
        }
        for k in 0..3 {
            if self.pre[2 * k].is_none() && self.pre[2 * k + 1].is_none() {
                self.columns[k] = None;
                continue;
            }
            let Some(map) = self.columns[k].as_mut() else {
                continue;
            };
            let fr = Frame::of(2 * k);
            // One growth for a large batch instead of a rehash per doubling.
            if extra.len() > map.capacity() - map.len() {
                map.reserve(extra.len());
            }
            for p in extra {
                let e = map.entry((p[fr.i], p[fr.j])).or_insert((p[k], p[k]));
                e.0 = e.0.min(p[k]);
                e.1 = e.1.max(p[k]);
            }
        }
    }

    /// Bring the row hulls of axis `k` up to date with the last `added` stored voxels
    /// (building them from all voxels when they become many enough).
    fn update_hulls(&mut self, k: usize, added: usize) {
        let dead = self.pre[2 * k].is_none() && self.pre[2 * k + 1].is_none();
        if dead || self.rmax > FAST_COORD {
            self.hulls[k] = Hulls::Off;
        }
        let n = self.voxels.len();
        let from = match &self.hulls[k] {
            Hulls::Off => return,
            Hulls::Unbuilt if n < HULL_MIN => return,
            Hulls::Unbuilt => {
                let fr = Frame::of(2 * k);
                self.hulls[k] = Hulls::Built(RowHulls::new(fr.i, fr.j, fr.k));
                0
            }
            Hulls::Built(_) => n - added,
        };
        let Hulls::Built(h) = &mut self.hulls[k] else {
            unreachable!("built above")
        };
        for (idx, p) in self.voxels.iter().enumerate().skip(from) {
            if !h.insert(p, idx) {
                self.hulls[k] = Hulls::Off;
                return;
            }
        }
    }

    /// The closed preimage for dominant `axis` (0, 1, 2) with a positive dominant
    /// component: the CCW vertices `[a, b, d]` of the polygon of the feasible
    /// `(alpha, beta) = (a / d, b / d)`, `alpha` and `beta` the coefficients of the two
    /// other axes in increasing order, `d > 0`; `None` when that orientation is infeasible
    /// or `axis > 2`. The open preimage is this polygon less its data edges.
    pub fn preimage(&self, axis: usize) -> Option<Vec<[i128; 3]>> {
        let pre = self.pre.get(2 * axis)?.as_ref()?;
        Some(pre.verts.iter().map(|v| [v.a, v.b, v.d]).collect())
    }

    /// The surfel directions seen, as a bit mask over [`DIRS`] (bit `d` for direction `d`;
    /// [`NO_DIRECTION`] sets none).
    pub fn directions(&self) -> u8 {
        self.dirs
    }

    /// Number of orientations (dominant axis and sign) still feasible.
    pub fn orientations(&self) -> usize {
        self.pre.iter().flatten().count()
    }

    /// An integer outward normal `(a, b, c)`, gcd-reduced, strictly inside the (open)
    /// preimage of some feasible orientation, with the smallest possible dominant component
    /// (common denominator of `alpha, beta`): for `q = 1, 2, ...` the lattice points
    /// `(m / q, n / q)` of every preimage are enumerated exactly and tested against all the
    /// stored points; among those of the first `q` that has one, the nearest to its
    /// polygon's vertex centroid wins. If none exists up to
    /// [`SIMPLEST_NORMAL_MAX_DENOMINATOR`], the centroid of three vertices of a preimage
    /// (an interior point) is returned when it fits `i64`. `None` for an empty recogniser
    /// (or on arithmetic overflow).
    ///
    /// Cost: O(q* (#vertices + candidates) + n) per candidate verified, q* the answer.
    pub fn simplest_normal(&self) -> Option<[i64; 3]> {
        self.simplest().ok().flatten()
    }

    fn simplest(&self) -> CoreResult<Option<[i64; 3]>> {
        if self.voxels.is_empty() {
            return Ok(None);
        }
        struct Live<'a> {
            o: usize,
            pre: &'a Preimage,
            centre: [f64; 2],
            swap: bool,
            /// The vertices' range along the narrower axis, then the other.
            range: [f64; 2],
            other: [f64; 2],
        }
        let live: Vec<Live> = self
            .pre
            .iter()
            .enumerate()
            .filter_map(|(o, p)| p.as_ref().map(|p| (o, p)))
            .map(|(o, pre)| {
                let coords: Vec<[f64; 2]> = pre
                    .verts
                    .iter()
                    .map(|v| [v.a as f64 / v.d as f64, v.b as f64 / v.d as f64])
                    .collect();
                let n = coords.len() as f64;
                let centre = [
                    coords.iter().map(|c| c[0]).sum::<f64>() / n,
                    coords.iter().map(|c| c[1]).sum::<f64>() / n,
                ];
                let ext = |a: usize| {
                    let lo = coords.iter().map(|c| c[a]).fold(f64::INFINITY, f64::min);
                    let hi = coords
                        .iter()
                        .map(|c| c[a])
                        .fold(f64::NEG_INFINITY, f64::max);
                    [lo, hi]
                };
                let (ea, eb) = (ext(0), ext(1));
                let swap = eb[1] - eb[0] < ea[1] - ea[0];
                Live {
                    o,
                    pre,
                    centre,
                    swap,
                    range: if swap { eb } else { ea },
                    other: if swap { ea } else { eb },
                }
            })
            .collect();
        for q in 1..=SIMPLEST_NORMAL_MAX_DENOMINATOR {
            let mut best: Option<(f64, usize, i64, i64)> = None;
            for l in &live {
                // Cheap float pre-filter: no multiple of 1/q in one of the ranges of the
                // vertices' box.
                let qf = q as f64;
                let none_in = |r: &[f64; 2]| (qf * r[1] + 1e-6).floor() < (qf * r[0] - 1e-6).ceil();
                if none_in(&l.range) || none_in(&l.other) {
                    continue;
                }
                let mut cands = lattice_points(l.pre, q, l.swap)?;
                let dist = |&(m, n): &(i64, i64)| {
                    let (x, y) = (m as f64 / qf - l.centre[0], n as f64 / qf - l.centre[1]);
                    x * x + y * y
                };
                cands.sort_by(|a, b| dist(a).total_cmp(&dist(b)).then(a.cmp(b)));
                for c in cands {
                    // Strictly inside the exact closed preimage: feasible without a scan
                    // (the interior of the closure of a convex set lies in the set).
                    if strictly_inside(l.pre, c.0, c.1, q)? || self.verify(l.o, c.0, c.1, q)? {
                        let dc = dist(&c);
                        if best.is_none_or(|b| dc < b.0) {
                            best = Some((dc, l.o, c.0, c.1));
                        }
                        break;
                    }
                }
            }
            if let Some((_, o, m, n)) = best {
                return Ok(Some(Frame::of(o).normal(m, n, q)));
            }
        }
        // Fallback: the centroid of three vertices is interior, hence strictly feasible.
        for l in &live {
            let v = &l.pre.verts;
            let (v0, v1, v2) = (&v[0], &v[1], &v[2]);
            let d12 = mul(v1.d, v2.d)?;
            let d02 = mul(v0.d, v2.d)?;
            let d01 = mul(v0.d, v1.d)?;
            let a = add(add(mul(v0.a, d12)?, mul(v1.a, d02)?)?, mul(v2.a, d01)?)?;
            let b = add(add(mul(v0.b, d12)?, mul(v1.b, d02)?)?, mul(v2.b, d01)?)?;
            let d = mul(3, mul(v0.d, d12)?)?;
            let g = gcd(gcd(a, b), d);
            let (m, n, q) = (to_i64(a / g)?, to_i64(b / g)?, to_i64(d / g)?);
            if self.verify(l.o, m, n, q)? {
                return Ok(Some(Frame::of(l.o).normal(m, n, q)));
            }
        }
        Ok(None)
    }

    /// A normal strictly inside the preimage, found without a search: the centre of a
    /// feasible orientation's polygon rounded to multiples of `1 / q` (and its eight
    /// neighbours) for `q = k hint`, `k = 1..=`[`QUICK_WITNESS_MULTIPLES`]. `None` when
    /// none of those is inside.
    pub fn quick_witness(&self, hint: i64) -> Option<[i64; 3]> {
        for (o, pre) in self.pre.iter().enumerate() {
            let Some(pre) = pre.as_ref() else { continue };
            let count = pre.verts.len() as f64;
            let centre = pre.verts.iter().fold([0.0; 2], |c, v| {
                let d = v.d as f64;
                [c[0] + v.a as f64 / d / count, c[1] + v.b as f64 / d / count]
            });
            for q in (1..=QUICK_WITNESS_MULTIPLES).map(|k| k * hint) {
                if !(1..=NEAR_NORMAL_MAX_DENOMINATOR).contains(&q) {
                    continue;
                }
                let qf = q as f64;
                let (m0, n0) = (
                    (centre[0] * qf).round() as i64,
                    (centre[1] * qf).round() as i64,
                );
                for (dm, dn) in [
                    (0, 0),
                    (-1, 0),
                    (1, 0),
                    (0, -1),
                    (0, 1),
                    (-1, -1),
                    (-1, 1),
                    (1, -1),
                    (1, 1),
                ] {
                    if strictly_inside(pre, m0 + dm, n0 + dn, q).ok()? {
                        return Some(Frame::of(o).normal(m0 + dm, n0 + dn, q));
                    }
                }
            }
        }
        None
    }

    /// An integer outward normal, gcd-reduced, strictly inside the preimage and within
    /// `tolerance` radians of the real direction `target` (for example a least-squares
    /// fit of noisy data, which the simplest normal of a thick preimage can miss by
    /// degrees): the one with the smallest dominant component `q`, found by rounding
    /// `target` to multiples of `1 / q` for `q = 1, 2, ...` up to
    /// [`NEAR_NORMAL_MAX_DENOMINATOR`]. When `target` lies outside the preimage of its
    /// orientation, the preimage point nearest to it (pulled slightly inside) is aimed at
    /// instead. `None` when the orientation of `target` is infeasible, no such normal
    /// exists, or on overflow.
    ///
    /// Cost: O(q* #vertices) (a candidate strictly inside the exact preimage is feasible).
    pub fn normal_near(&self, target: [f64; 3], tolerance: f64) -> Option<[i64; 3]> {
        self.near(target, tolerance).ok().flatten()
    }

    fn near(&self, target: [f64; 3], tolerance: f64) -> CoreResult<Option<[i64; 3]>> {
        let Some((o, coords)) = dominant_frame(target) else {
            return Ok(None);
        };
        if self.voxels.is_empty() || !tolerance.is_finite() {
            return Ok(None);
        }
        let Some(pre) = self.pre[o].as_ref() else {
            return Ok(None);
        };
        let fr = Frame::of(o);
        let lift = |x: f64, y: f64| {
            let mut v = [0.0; 3];
            v[fr.i] = x;
            v[fr.j] = y;
            v[fr.k] = fr.s as f64;
            v
        };
        let aim = nearest_inside(pre, coords);
        let goal = lift(aim[0], aim[1]);
        let cos_tol = tolerance.min(std::f64::consts::FRAC_PI_2).cos();
        for q in 1..=NEAR_NORMAL_MAX_DENOMINATOR {
            let qf = q as f64;
            let (m0, n0) = ((aim[0] * qf).round() as i64, (aim[1] * qf).round() as i64);
            let mut cands: Vec<(f64, i64, i64)> = Vec::with_capacity(9);
            for dm in -1..=1 {
                for dn in -1..=1 {
                    let (m, n) = (m0 + dm, n0 + dn);
                    let c = lift(m as f64 / qf, n as f64 / qf);
                    let cos = cosine(&c, &goal);
                    if cos >= cos_tol {
                        cands.push((-cos, m, n));
                    }
                }
            }
            cands.sort_by(|a, b| a.0.total_cmp(&b.0).then((a.1, a.2).cmp(&(b.1, b.2))));
            for (_, m, n) in cands {
                // Strictly inside the exact closed preimage is feasible (see `simplest`).
                if strictly_inside(pre, m, n, q)? {
                    return Ok(Some(fr.normal(m, n, q)));
                }
            }
        }
        Ok(None)
    }

    /// Whether `(alpha, beta) = (m / q, n / q)` in orientation `o` satisfies every
    /// constraint exactly (thickness over all stored voxels, orientation of all directions).
    fn verify(&self, o: usize, m: i64, n: i64, q: i64) -> CoreResult<bool> {
        let fr = Frame::of(o);
        let mut nrm = [0i128; 3];
        nrm[fr.i] = m as i128;
        nrm[fr.j] = n as i128;
        nrm[fr.k] = (fr.s * q) as i128;
        let dot = |p: &[i64; 3]| -> CoreResult<i128> {
            let mut s = 0i128;
            for a in 0..3 {
                s = add(s, mul(nrm[a], p[a] as i128)?)?;
            }
            Ok(s)
        };
        for d in (0..6).filter(|d| self.dirs >> d & 1 == 1) {
            if dot(&DIRS[d])? <= 0 {
                return Ok(false);
            }
        }
        let thin = |lo: i128, hi: i128| -> CoreResult<bool> {
            Ok(mul(self.den as i128, hi - lo)? < mul(self.num as i128, q as i128)?)
        };
        let fast = [m, n, q]
            .iter()
            .all(|c| c.unsigned_abs() as i128 <= FAST_COEF)
            && self.rmax <= FAST_COORD;
        if fast && !self.voxels.is_empty() {
            // Within the fast bounds `c . p` fits `i64` (see `Vertex::fast`): the row
            // hulls give the exact extremes, else an unchecked scan.
            let c = nrm.map(|x| x as i64);
            if let Hulls::Built(h) = &self.hulls[fr.k] {
                if let (Some((hi, _)), Some((lo, _))) =
                    (h.max_above(&c, i64::MIN), h.min_below(&c, i64::MAX))
                {
                    return thin(lo as i128, hi as i128);
                }
            }
            let (mut lo, mut hi) = (i64::MAX, i64::MIN);
            for p in &self.voxels {
                let g = fdot(&c, p);
                lo = lo.min(g);
                hi = hi.max(g);
            }
            return thin(lo as i128, hi as i128);
        }
        let (mut lo, mut hi) = (i128::MAX, i128::MIN);
        for p in &self.voxels {
            let g = dot(p)?;
            lo = lo.min(g);
            hi = hi.max(g);
        }
        thin(lo, hi)
    }

    /// For the simplest normal `(a, b, c)`: `([a, b, c, mu], bound)` with
    /// `0 <= a x + b y + c z + mu < bound` for every stored voxel, `mu = -min`, and
    /// `bound = ceil(t max(|a|, |b|, |c|))`. `None` when `simplest_normal` is `None`.
    pub fn digital_plane(&self) -> Option<([i64; 4], i64)> {
        self.digital_plane_of(self.simplest_normal()?)
    }

    /// `([a, b, c, mu], bound)` for any normal `n`: the thinnest digital plane of normal
    /// `n` holding every stored voxel, `bound = max(ceil(t max |n_i|), hi - lo + 1)` (the
    /// bound of [`Self::digital_plane_of`] when `n` is in the preimage, more when it is
    /// not). `None` for an empty recogniser, a zero normal or on overflow.
    pub fn digital_plane_spanning(&self, n: [i64; 3]) -> Option<([i64; 4], i64)> {
        spanning_plane(self.voxels.iter(), n, self.num, self.den)
    }

    /// `([a, b, c, mu], bound)` as [`Self::digital_plane`] for the normal `n`, which must
    /// be in the preimage (from [`Self::simplest_normal`] or [`Self::normal_near`]);
    /// `None` when it is not (or on overflow).
    pub fn digital_plane_of(&self, n: [i64; 3]) -> Option<([i64; 4], i64)> {
        let dot = |p: &[i64; 3]| -> Option<i128> {
            let mut s = 0i128;
            for a in 0..3 {
                s = s.checked_add((n[a] as i128).checked_mul(p[a] as i128)?)?;
            }
            Some(s)
        };
        let mut lo = i128::MAX;
        let mut hi = i128::MIN;
        for p in &self.voxels {
            let g = dot(p)?;
            lo = lo.min(g);
            hi = hi.max(g);
        }
        let big = n.iter().map(|c| c.unsigned_abs()).max()? as i128;
        let (num, den) = (self.num as i128, self.den as i128);
        let bound = (num.checked_mul(big)? + den - 1) / den;
        if hi - lo >= bound {
            return None; // not in the preimage
        }
        let mu = i64::try_from(-lo).ok()?;
        Some(([n[0], n[1], n[2], mu], i64::try_from(bound).ok()?))
    }

    /// Check the internal invariants (used in tests): every polygon is convex, CCW, with
    /// positive area, its vertices are the intersections of consecutive lines, and every
    /// vertex cache holds the exact min / max over the stored voxels.
    pub fn check_invariants(&self) -> CoreResult<()> {
        use std::cmp::Ordering::*;
        let bad = |what: String| Err(CoreError::Internal(what));
        for (o, pre) in self.pre.iter().enumerate() {
            let Some(pre) = pre else { continue };
            let fr = Frame::of(o);
            let m = pre.lines.len();
            if m < 3 || pre.verts.len() != m {
                return bad(format!("orientation {o}: {m} lines"));
            }
            for n in 0..m {
                let (l1, l2) = (&pre.lines[n], &pre.lines[(n + 1) % m]);
                let det = l1.u as i128 * l2.v as i128 - l2.u as i128 * l1.v as i128;
                if det <= 0 {
                    return bad(format!("orientation {o}: lines {n} not turning CCW"));
                }
                let v = &pre.verts[n];
                let w = Vertex::meet(l1, l2).expect("det > 0");
                if (v.a, v.b, v.d) != (w.a, w.b, w.d) {
                    return bad(format!(
                        "orientation {o}: vertex {n} is not its lines' meet"
                    ));
                }
                for (e, l) in pre.lines.iter().enumerate() {
                    let s = v.side(l)?;
                    let incident = e == n || e == (n + 1) % m;
                    if s == Greater || (!incident && s != Less) {
                        return bad(format!("orientation {o}: vertex {n} vs line {e}: {s:?}"));
                    }
                }
                if self.voxels.is_empty() {
                    continue;
                }
                if !v.cached {
                    return bad(format!("orientation {o}: vertex {n} uncached"));
                }
                let vals = self
                    .voxels
                    .iter()
                    .map(|p| v.value(&fr, p))
                    .collect::<CoreResult<Vec<_>>>()?;
                let lo = *vals.iter().min().expect("non-empty");
                let hi = *vals.iter().max().expect("non-empty");
                if lo != v.lo || hi != v.hi || vals[v.arg_lo] != lo || vals[v.arg_hi] != hi {
                    return bad(format!("orientation {o}: vertex {n} cache is wrong"));
                }
                if (self.den as i128) * (hi - lo) > (self.num as i128) * v.d {
                    return bad(format!("orientation {o}: vertex {n} is too thick"));
                }
            }
        }
        Ok(())
    }
}

fn grow_box(b: &mut [[i64; 3]; 2], p: &[i64; 3]) {
    for a in 0..3 {
        b[0][a] = b[0][a].min(p[a]);
        b[1][a] = b[1][a].max(p[a]);
    }
}

/// `answer(voxels, mask)` on the voxels of `points` (in a reused thread-local buffer) and
/// their direction mask; `true` for no points (the empty set changes nothing).
fn with_voxels(
    points: &[([i64; 3], u8)],
    answer: impl FnOnce(&[[i64; 3]], u8) -> CoreResult<bool>,
) -> CoreResult<bool> {
    if points.is_empty() {
        return Ok(true);
    }
    let mask = dir_mask(points)?;
    let mut extra = EXTRA.take();
    extra.clear();
    extra.extend(points.iter().map(|p| p.0));
    let out = answer(&extra, mask);
    EXTRA.set(extra);
    out
}

fn dir_mask(points: &[([i64; 3], u8)]) -> CoreResult<u8> {
    let mut mask = 0u8;
    for &(_, d) in points {
        if d == NO_DIRECTION {
            continue;
        }
        if d >= 6 {
            return Err(CoreError::InvalidInput(format!(
                "surfel direction {d} is not in 0..6"
            )));
        }
        mask |= 1 << d;
    }
    Ok(mask)
}

/// [`SurfelPlaneRecognizer::digital_plane_spanning`] of the voxels `voxels` for a
/// recogniser of thickness `num / den`.
pub(crate) fn spanning_plane<'a>(
    voxels: impl Iterator<Item = &'a [i64; 3]>,
    n: [i64; 3],
    num: u32,
    den: u32,
) -> Option<([i64; 4], i64)> {
    let mut lo = i128::MAX;
    let mut hi = i128::MIN;
    for p in voxels {
        let mut g = 0i128;
        for a in 0..3 {
            g = g.checked_add((n[a] as i128).checked_mul(p[a] as i128)?)?;
        }
        lo = lo.min(g);
        hi = hi.max(g);
    }
    let big = n.iter().map(|c| c.unsigned_abs()).max()? as i128;
    if big == 0 || lo > hi {
        return None;
    }
    let (num, den) = (num as i128, den as i128);
    let bound = ((num.checked_mul(big)? + den - 1) / den).max(hi - lo + 1);
    let mu = i64::try_from(-lo).ok()?;
    Some(([n[0], n[1], n[2], mu], i64::try_from(bound).ok()?))
}

/// All `(m, n)` with `(m / q, n / q)` in the closed square and strictly inside the data
/// lines of `pre` (exact). `swap`: enumerate `n` in the outer loop (narrower axis).
/// The integer normal with the smallest largest component within `tolerance` radians of
/// the direction `target` (rounding `target` to multiples of `1 / q` along its dominant
/// axis for `q = 1, 2, ...` up to [`NEAR_NORMAL_MAX_DENOMINATOR`]), gcd-reduced; `None`
/// for a zero or non-finite target or when no `q` is close enough.
pub fn rational_normal(target: [f64; 3], tolerance: f64) -> Option<[i64; 3]> {
    let (o, [alpha, beta]) = dominant_frame(target)?;
    let fr = Frame::of(o);
    let cos_tol = tolerance.min(std::f64::consts::FRAC_PI_2).cos();
    for q in 1..=NEAR_NORMAL_MAX_DENOMINATOR {
        let (m, n) = (
            (alpha * q as f64).round() as i64,
            (beta * q as f64).round() as i64,
        );
        let c = fr.normal(m, n, q).map(|c| c as f64);
        if cosine(&c, &target) >= cos_tol {
            return Some(fr.normal(m, n, q));
        }
    }
    None
}

/// The orientation of the direction `target` (dominant axis and sign, as in
/// [`Frame::of`]) and its coordinates `(alpha, beta)` there (the minor components over the
/// dominant one's magnitude); `None` for a zero or non-finite target.
fn dominant_frame(target: [f64; 3]) -> Option<(usize, [f64; 2])> {
    let k = (0..3).max_by(|&a, &b| target[a].abs().total_cmp(&target[b].abs()))?;
    if target[k] == 0.0 || target.iter().any(|c| !c.is_finite()) {
        return None;
    }
    let o = 2 * k + usize::from(target[k] < 0.0);
    let fr = Frame::of(o);
    Some((o, [target[fr.i], target[fr.j]].map(|c| c / target[k].abs())))
}

fn cosine(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let na = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    let nb = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
    dot / (na * nb)
}

/// Whether `(m / q, n / q)` is in the open preimage polygon (exactly).
fn strictly_inside(pre: &Preimage, m: i64, n: i64, q: i64) -> CoreResult<bool> {
    for l in &pre.lines {
        let lhs = add(mul(l.u as i128, m as i128)?, mul(l.v as i128, n as i128)?)?;
        if lhs >= mul(l.w as i128, q as i128)? {
            return Ok(false);
        }
    }
    Ok(true)
}

/// `point` when it is inside the polygon (floating point), else the nearest point of the
/// polygon's boundary moved a hundredth of the way towards the vertex centroid (so that
/// lattice points around it can be strictly inside).
fn nearest_inside(pre: &Preimage, point: [f64; 2]) -> [f64; 2] {
    let verts: Vec<[f64; 2]> = pre
        .verts
        .iter()
        .map(|v| [v.a as f64 / v.d as f64, v.b as f64 / v.d as f64])
        .collect();
    let m = verts.len();
    let inside = (0..m).all(|e| {
        let (p, r) = (verts[e], verts[(e + 1) % m]);
        (r[0] - p[0]) * (point[1] - p[1]) - (r[1] - p[1]) * (point[0] - p[0]) >= 0.0
    });
    if inside {
        return point;
    }
    let mut best = (f64::INFINITY, point);
    for e in 0..m {
        let (p, r) = (verts[e], verts[(e + 1) % m]);
        let d = [r[0] - p[0], r[1] - p[1]];
        let len2 = d[0] * d[0] + d[1] * d[1];
        let t = if len2 > 0.0 {
            (((point[0] - p[0]) * d[0] + (point[1] - p[1]) * d[1]) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let c = [p[0] + t * d[0], p[1] + t * d[1]];
        let dist = (c[0] - point[0]).powi(2) + (c[1] - point[1]).powi(2);
        if dist < best.0 {
            best = (dist, c);
        }
    }
    let centre = [
        verts.iter().map(|v| v[0]).sum::<f64>() / m as f64,
        verts.iter().map(|v| v[1]).sum::<f64>() / m as f64,
    ];
    let c = best.1;
    [
        c[0] + 0.01 * (centre[0] - c[0]),
        c[1] + 0.01 * (centre[1] - c[1]),
    ]
}

fn lattice_points(pre: &Preimage, q: i64, swap: bool) -> CoreResult<Vec<(i64, i64)>> {
    lattice_points_i64(pre, q, swap)
        .or_else(|| lattice_points_i128(pre, q, swap))
        .ok_or(CoreError::Overflow(OV))
}

/// [`lattice_points`] in one integer type with checked operations (`None` on an
/// overflow): `i64` first, without the `i128` divisions, which cost most of the
/// simplest-normal search on small segments; `i128` when that overflows.
macro_rules! lattice_points_in {
    ($name:ident, $int:ty) => {
        fn $name(pre: &Preimage, q: i64, swap: bool) -> Option<Vec<(i64, i64)>> {
            let q = <$int>::from(q);
            let (mut lo, mut hi) = (<$int>::MAX, <$int>::MIN);
            for v in &pre.verts {
                let c = <$int>::try_from(if swap { v.b } else { v.a }).ok()?;
                let d = <$int>::try_from(v.d).ok()?;
                let x = c.checked_mul(q)?;
                lo = lo.min(-(x.checked_neg()?).div_euclid(d));
                hi = hi.max(x.div_euclid(d));
            }
            let mut out = Vec::new();
            for m in lo..=hi {
                let (mut nlo, mut nhi) = (-q, q);
                for l in &pre.lines {
                    let (co, ci) = if swap { (l.v, l.u) } else { (l.u, l.v) };
                    let (co, ci) = (<$int>::from(co), <$int>::from(ci));
                    let mut r = <$int>::from(l.w)
                        .checked_mul(q)?
                        .checked_sub(co.checked_mul(m)?)?;
                    if l.strict {
                        r = r.checked_sub(1)?;
                    }
                    match ci.cmp(&0) {
                        std::cmp::Ordering::Greater => nhi = nhi.min(r.div_euclid(ci)),
                        std::cmp::Ordering::Less => {
                            nlo = nlo.max(-(r.div_euclid(ci.checked_neg()?)))
                        }
                        std::cmp::Ordering::Equal => {
                            if r < 0 {
                                nhi = nlo - 1;
                            }
                        }
                    }
                    if nlo > nhi {
                        break;
                    }
                }
                for n in nlo..=nhi {
                    let (m, n) = (i64::try_from(m).ok()?, i64::try_from(n).ok()?);
                    out.push(if swap { (n, m) } else { (m, n) });
                }
            }
            Some(out)
        }
    };
}
lattice_points_in!(lattice_points_i64, i64);
lattice_points_in!(lattice_points_i128, i128);

#[cfg(test)]
mod tests {
    use super::*;

    /// splitmix64: a small deterministic generator for the tests.
    struct Rng(u64);

    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        }
        /// Uniform in `lo..=hi`.
        fn range(&mut self, lo: i64, hi: i64) -> i64 {
            lo + (self.next() % (hi - lo + 1) as u64) as i64
        }
        fn shuffle<T>(&mut self, v: &mut [T]) {
            for n in (1..v.len()).rev() {
                let m = self.range(0, n as i64) as usize;
                v.swap(n, m);
            }
        }
    }

    fn dot(n: &[i64; 3], p: &[i64; 3]) -> i64 {
        n[0] * p[0] + n[1] * p[1] + n[2] * p[2]
    }

    /// Directions `d` with `n . d > 0`.
    fn outward_dirs(n: &[i64; 3]) -> Vec<u8> {
        (0..6u8)
            .filter(|&d| dot(n, &DIRS[d as usize]) > 0)
            .collect()
    }

    /// Map a point given with the dominant axis last to the dominant axis `k`.
    fn to_axis(p: [i64; 3], k: usize) -> [i64; 3] {
        match k {
            0 => [p[2], p[0], p[1]],
            1 => [p[0], p[2], p[1]],
            _ => p,
        }
    }

    /// A random naive plane `0 <= n.p + mu < |n|_inf` (dominant component strictly
    /// largest) and its voxels over a `size x size` patch, each with an outward direction.
    fn random_plane(rng: &mut Rng, size: i64) -> ([i64; 3], Vec<([i64; 3], u8)>) {
        let c = rng.range(2, 9);
        let (a, b) = (rng.range(1 - c, c - 1), rng.range(1 - c, c - 1));
        let c = if rng.next().is_multiple_of(2) { c } else { -c };
        let mu = rng.range(-50, 50);
        let (x0, y0) = (rng.range(-20, 20), rng.range(-20, 20));
        let k = rng.range(0, 2) as usize;
        let n = to_axis([a, b, c], k);
        let dirs = outward_dirs(&n);
        let mut pts = Vec::new();
        for x in x0..x0 + size {
            for y in y0..y0 + size {
                // z with 0 <= a x + b y + c z + mu < |c|.
                let r = a * x + b * y + mu;
                let z = if c > 0 {
                    (-r).div_euclid(c) + ((-r).rem_euclid(c) != 0) as i64
                } else {
                    r.div_euclid(-c)
                };
                let p = to_axis([x, y, z], k);
                let v = dot(&n, &p) + mu;
                assert!(0 <= v && v < c.abs(), "bad test plane");
                let d = dirs[rng.range(0, dirs.len() as i64 - 1) as usize];
                pts.push((p, d));
            }
        }
        (n, pts)
    }

    fn check_digital(rec: &SurfelPlaneRecognizer, pts: &[([i64; 3], u8)]) {
        let ([a, b, c, mu], bound) = rec.digital_plane().expect("a digital plane");
        let big = a.abs().max(b.abs()).max(c.abs());
        let t = (rec.num as i64 * big + rec.den as i64 - 1) / rec.den as i64;
        assert_eq!(bound, t);
        let mut lo = i64::MAX;
        for (p, d) in pts {
            let v = dot(&[a, b, c], p) + mu;
            assert!(
                0 <= v && v < bound,
                "voxel {p:?} gives {v} outside [0, {bound})"
            );
            assert!(
                dot(&[a, b, c], &DIRS[*d as usize]) > 0,
                "normal not outward"
            );
            lo = lo.min(v);
        }
        assert_eq!(lo, 0, "mu is not -min");
    }

    #[test]
    fn row_hulls_give_the_same_states_as_block_scans() {
        // Large patches (the hulls are built from `HULL_MIN` voxels on), shuffled or in
        // growth order, with a few voxels moved off the plane: every state, arg indices
        // included, must be the one the block scans give.
        let mut rng = Rng(11);
        for trial in 0..12 {
            let (_, mut pts) = random_plane(&mut rng, 40);
            if trial % 2 == 0 {
                rng.shuffle(&mut pts);
            }
            let (num, den) = [(1, 1), (2, 1), (3, 2)][trial % 3];
            let mut hulls = SurfelPlaneRecognizer::new(num, den);
            let mut blocks = SurfelPlaneRecognizer::new(num, den);
            let mut e = 0;
            while e < pts.len() {
                let n = [1, 1, 3, 17, 64][rng.range(0, 4) as usize].min(pts.len() - e);
                let mut batch = pts[e..e + n].to_vec();
                if e >= 400 && rng.range(0, 9) == 0 {
                    batch[0].0[rng.range(0, 2) as usize] += rng.range(-2, 2);
                }
                let a = hulls.extend_many(&batch).unwrap();
                blocks.hulls = std::array::from_fn(|_| Hulls::Off);
                let b = blocks.extend_many(&batch).unwrap();
                assert_eq!(a, b);
                assert_eq!(hulls.pre, blocks.pre, "trial {trial}, voxel {e}");
                e += n;
            }
            assert!(hulls.hulls.iter().any(|h| matches!(h, Hulls::Built(_))));
            hulls.check_invariants().unwrap();
            assert_eq!(hulls.simplest_normal(), blocks.simplest_normal());
        }
    }

    /// `accepts` answers as `extend_many` on a copy would, on offers of a plane's own
    /// points, moved ones and small batches, and leaves the recogniser as it was.
    #[test]
    fn accepts_answers_as_extend_many_and_changes_nothing() {
        let mut rng = Rng(31);
        let (mut yes, mut no) = (0, 0);
        for _ in 0..60 {
            let (_, pts) = random_plane(&mut rng, 6);
            let split = pts.len() / 2;
            let mut rec = SurfelPlaneRecognizer::new(1, 1);
            assert!(rec.extend_many(&pts[..split]).unwrap());
            for _ in 0..10 {
                let k = rng.range(1, 4) as usize;
                let mut offer: Vec<([i64; 3], u8)> = (0..k)
                    .map(|_| pts[rng.range(split as i64, pts.len() as i64 - 1) as usize])
                    .collect();
                if rng.range(0, 1) == 0 {
                    offer[0].0[rng.range(0, 2) as usize] += rng.range(-2, 2);
                }
                let before = (rec.len(), rec.voxels().to_vec(), rec.simplest_normal());
                let want = rec.clone().extend_many(&offer).unwrap();
                assert_eq!(rec.accepts(&offer).unwrap(), want, "{offer:?}");
                assert_eq!(
                    (rec.len(), rec.voxels().to_vec(), rec.simplest_normal()),
                    before
                );
                if want {
                    yes += 1
                } else {
                    no += 1
                }
            }
        }
        assert!(yes > 50 && no > 50, "{yes} accepted, {no} refused");
    }

    #[test]
    fn random_naive_planes_are_accepted() {
        let mut rng = Rng(1);
        for _ in 0..150 {
            let (n, mut pts) = random_plane(&mut rng, 10);
            rng.shuffle(&mut pts);
            let mut rec = SurfelPlaneRecognizer::new(1, 1);
            for (e, &(p, d)) in pts.iter().enumerate() {
                assert!(
                    rec.extend(p, d).unwrap(),
                    "voxel {e} of plane {n:?} rejected"
                );
                if e % 17 == 0 {
                    rec.check_invariants().unwrap();
                }
            }
            rec.check_invariants().unwrap();
            assert_eq!(rec.len(), pts.len());
            check_digital(&rec, &pts);
            // The generating normal is in the preimage, so the simplest one is no bigger.
            let s = rec.simplest_normal().unwrap();
            let big = |v: &[i64; 3]| v.iter().map(|c| c.abs()).max().unwrap();
            assert!(big(&s) <= big(&n), "{s:?} is not simpler than {n:?}");
            // All at once gives the same answer.
            let mut many = SurfelPlaneRecognizer::new(1, 1);
            assert!(many.extend_many(&pts).unwrap());
            many.check_invariants().unwrap();
            assert_eq!(many.simplest_normal(), Some(s));
        }
    }

    #[test]
    fn moving_a_voxel_by_two_is_rejected_and_changes_nothing() {
        let mut rng = Rng(2);
        for _ in 0..60 {
            let (n, pts) = random_plane(&mut rng, 12);
            let k = (0..3).max_by_key(|&a| n[a].abs()).unwrap();
            // An interior voxel of the patch.
            let pick = 12 * rng.range(2, 9) as usize + rng.range(2, 9) as usize;
            let mut rec = SurfelPlaneRecognizer::new(1, 1);
            let rest: Vec<_> = (0..pts.len())
                .filter(|&e| e != pick)
                .map(|e| pts[e])
                .collect();
            assert!(rec.extend_many(&rest).unwrap());
            let before = rec.clone();
            let (p, d) = pts[pick];
            for delta in [-2, 2] {
                let mut q = p;
                q[k] += delta;
                assert!(!rec.is_extendable(q, d).unwrap());
                assert!(!rec.extend(q, d).unwrap(), "moved voxel accepted for {n:?}");
                assert_eq!(rec, before, "a rejected extend changed the state");
                assert_eq!(rec.simplest_normal(), before.simplest_normal());
                let mut batch = rest[..5].to_vec();
                batch.push((q, d));
                assert!(!rec.extend_many(&batch).unwrap());
                assert_eq!(rec, before, "a rejected extend_many changed the state");
            }
            assert!(rec.is_extendable(p, d).unwrap());
            assert!(rec.extend(p, d).unwrap());
            rec.check_invariants().unwrap();
        }
    }

    // ---- brute-force oracle --------------------------------------------------------

    /// `u x + v y <= w` (or `<` when strict) on rationals.
    type OLine = (i128, i128, i128, bool);

    /// Exact feasibility of orientation `o` by vertex enumeration of the arrangement: the
    /// closed region's vertices are intersections of constraint lines; the open preimage
    /// is non-empty iff three non-collinear such vertices exist and their centroid
    /// satisfies every strict constraint.
    fn oracle_orientation(pts: &[([i64; 3], u8)], o: usize, num: i128, den: i128) -> bool {
        let fr = Frame::of(o);
        let s = fr.s as i128;
        let mut lines: Vec<OLine> = vec![
            (1, 0, 1, false),
            (-1, 0, 1, false),
            (0, 1, 1, false),
            (0, -1, 1, false),
        ];
        for &(_, d) in pts {
            let e = DIRS[d as usize];
            let (ei, ej, ek) = (e[fr.i] as i128, e[fr.j] as i128, e[fr.k] as i128);
            if ei == 0 && ej == 0 {
                if ek * s <= 0 {
                    return false;
                }
            } else {
                lines.push((-ei, -ej, 0, true));
            }
        }
        for (p, _) in pts {
            for (q, _) in pts {
                let dx = (p[fr.i] - q[fr.i]) as i128;
                let dy = (p[fr.j] - q[fr.j]) as i128;
                let dz = (p[fr.k] - q[fr.k]) as i128;
                if dx == 0 && dy == 0 {
                    if den * dz.abs() >= num {
                        return false;
                    }
                    continue;
                }
                lines.push((den * dx, den * dy, num - den * s * dz, true));
            }
        }
        lines.sort();
        lines.dedup();
        let holds = |l: &OLine, x: i128, y: i128, d: i128, strict: bool| {
            let v = l.0 * x + l.1 * y;
            if strict && l.3 {
                v < l.2 * d
            } else {
                v <= l.2 * d
            }
        };
        let mut verts: Vec<(i128, i128, i128)> = Vec::new();
        for (n, l1) in lines.iter().enumerate() {
            for l2 in &lines[n + 1..] {
                let mut d = l1.0 * l2.1 - l2.0 * l1.1;
                if d == 0 {
                    continue;
                }
                let mut x = l1.2 * l2.1 - l2.2 * l1.1;
                let mut y = l1.0 * l2.2 - l2.0 * l1.2;
                if d < 0 {
                    (d, x, y) = (-d, -x, -y);
                }
                let g = gcd(gcd(x, y), d);
                let v = (x / g, y / g, d / g);
                if lines.iter().all(|l| holds(l, v.0, v.1, v.2, false)) {
                    verts.push(v);
                }
            }
        }
        verts.sort();
        verts.dedup();
        let m = verts.len();
        for a in 0..m {
            for b in a + 1..m {
                for c in b + 1..m {
                    let (p, q, r) = (verts[a], verts[b], verts[c]);
                    let cross = (q.0 * p.2 - p.0 * q.2) * (r.1 * p.2 - p.1 * r.2)
                        - (q.1 * p.2 - p.1 * q.2) * (r.0 * p.2 - p.0 * r.2);
                    if cross == 0 {
                        continue;
                    }
                    let d = 3 * p.2 * q.2 * r.2;
                    let x = p.0 * q.2 * r.2 + q.0 * p.2 * r.2 + r.0 * p.2 * q.2;
                    let y = p.1 * q.2 * r.2 + q.1 * p.2 * r.2 + r.1 * p.2 * q.2;
                    assert!(
                        lines.iter().all(|l| holds(l, x, y, d, true)),
                        "positive area but the centroid is not strictly feasible"
                    );
                    return true;
                }
            }
        }
        false
    }

    /// Whether the integer normal `n` satisfies both constraints exactly.
    fn normal_ok(pts: &[([i64; 3], u8)], n: &[i64; 3], num: i64, den: i64) -> bool {
        let big = n.iter().map(|c| c.abs()).max().unwrap();
        if big == 0 || pts.iter().any(|(_, d)| dot(n, &DIRS[*d as usize]) <= 0) {
            return false;
        }
        let vals: Vec<i64> = pts.iter().map(|(p, _)| dot(n, p)).collect();
        let spread = vals.iter().max().unwrap() - vals.iter().min().unwrap();
        den * spread < num * big
    }

    #[test]
    fn agrees_with_a_brute_force_oracle() {
        let mut rng = Rng(3);
        let mut accepted_total = 0;
        let mut rejected_total = 0;
        for trial in 0..400 {
            let (num, den) = [(1, 1), (1, 1), (2, 1), (3, 2)][trial % 4];
            // Points near a random plane, perturbed, with mostly outward directions.
            let n = [rng.range(-3, 3), rng.range(-3, 3), rng.range(-3, 3)];
            let n = if n == [0, 0, 0] { [0, 0, 1] } else { n };
            let out = outward_dirs(&n);
            let mut rec = SurfelPlaneRecognizer::new(num, den);
            let mut set: Vec<([i64; 3], u8)> = Vec::new();
            for _ in 0..7 {
                let p = [rng.range(0, 3), rng.range(0, 3), rng.range(0, 3)];
                let d = if rng.next().is_multiple_of(5) {
                    rng.range(0, 5) as u8
                } else {
                    out[rng.range(0, out.len() as i64 - 1) as usize]
                };
                let mut with = set.clone();
                with.push((p, d));
                let feas: Vec<bool> = (0..6)
                    .map(|o| oracle_orientation(&with, o, num as i128, den as i128))
                    .collect();
                let expect = feas.iter().any(|&f| f);
                assert_eq!(
                    rec.is_extendable(p, d).unwrap(),
                    expect,
                    "{with:?} t={num}/{den}"
                );
                let before = rec.clone();
                assert_eq!(rec.extend(p, d).unwrap(), expect, "{with:?}");
                if expect {
                    accepted_total += 1;
                    set = with;
                    for (o, f) in feas.iter().enumerate() {
                        assert_eq!(rec.pre[o].is_some(), *f, "orientation {o} of {set:?}");
                    }
                    rec.check_invariants().unwrap();
                } else {
                    rejected_total += 1;
                    assert_eq!(rec, before);
                }
            }
            // The simplest normal is valid and no normal with a smaller dominant
            // component is (brute force over all small integer vectors).
            let s = rec.simplest_normal().unwrap();
            assert!(
                normal_ok(&set, &s, num as i64, den as i64),
                "{s:?} for {set:?}"
            );
            let big = s.iter().map(|c| c.abs()).max().unwrap();
            assert!(
                big <= 30,
                "unexpectedly complex normal {s:?} for {set:?}, t={num}/{den}"
            );
            let r = big - 1;
            for a in -r..=r {
                for b in -r..=r {
                    for c in -r..=r {
                        assert!(
                            !normal_ok(&set, &[a, b, c], num as i64, den as i64),
                            "{:?} is simpler than {s:?} for {set:?}",
                            [a, b, c]
                        );
                    }
                }
            }
            check_digital(&rec, &set);
        }
        assert!(
            accepted_total > 300 && rejected_total > 300,
            "{accepted_total} {rejected_total}"
        );
    }

    fn patch(f: impl Fn(i64, i64) -> [i64; 3], dirs: &[u8]) -> Vec<([i64; 3], u8)> {
        let mut pts = Vec::new();
        for u in 0..9 {
            for v in 0..9 {
                for &d in dirs {
                    pts.push((f(u, v), d));
                }
            }
        }
        pts
    }

    fn normal_of(pts: &[([i64; 3], u8)], num: u32, den: u32) -> Option<[i64; 3]> {
        let mut rec = SurfelPlaneRecognizer::new(num, den);
        for &(p, d) in pts {
            if !rec.extend(p, d).unwrap() {
                return None;
            }
        }
        rec.check_invariants().unwrap();
        check_digital(&rec, pts);
        rec.simplest_normal()
    }

    #[test]
    fn axis_planes_give_unit_normals() {
        let z = patch(|u, v| [u + 3, v - 2, 7], &[4]);
        assert_eq!(normal_of(&z, 1, 1), Some([0, 0, 1]));
        let mz = patch(|u, v| [u, v, -4], &[5]);
        assert_eq!(normal_of(&mz, 1, 1), Some([0, 0, -1]));
        let x = patch(|u, v| [5, u, v], &[0]);
        assert_eq!(normal_of(&x, 1, 1), Some([1, 0, 0]));
        let my = patch(|u, v| [u, 1, v], &[3]);
        assert_eq!(normal_of(&my, 1, 1), Some([0, -1, 0]));
        // Also with the thicker plane.
        assert_eq!(normal_of(&x, 2, 1), Some([1, 0, 0]));
    }

    #[test]
    fn chamfers_give_45_degree_normals() {
        // x + z = 4, surfels +x and +z (a staircase).
        let xz = patch(|u, v| [u, v, 4 - u], &[0, 4]);
        assert_eq!(normal_of(&xz, 1, 1), Some([1, 0, 1]));
        // -y + z = 0 with surfels -y and +z.
        let yz = patch(|u, v| [v, u, u], &[3, 4]);
        assert_eq!(normal_of(&yz, 1, 1), Some([0, -1, 1]));
        // x - y = 2 with surfels +x and -y.
        let xy = patch(|u, v| [u, u - 2, v], &[0, 3]);
        assert_eq!(normal_of(&xy, 1, 1), Some([1, -1, 0]));
        // x + y + z = 0: the corner of the square.
        let mut diag = Vec::new();
        for x in -4..5 {
            for y in -4..5 {
                for d in [0, 2, 4] {
                    diag.push(([x, y, -x - y], d));
                }
            }
        }
        assert_eq!(normal_of(&diag, 1, 1), Some([1, 1, 1]));
    }

    #[test]
    fn thickness_two_accepts_what_naive_rejects() {
        // A flat patch with a second layer on some columns (|dz| = 1).
        let mut pts = patch(|u, v| [u, v, 0], &[4]);
        pts.extend(patch(|u, v| [u, v, 1], &[4]).into_iter().step_by(3));
        assert_eq!(normal_of(&pts, 1, 1), None);
        assert_eq!(normal_of(&pts, 2, 1), Some([0, 0, 1]));
        assert_eq!(normal_of(&pts, 3, 2), Some([0, 0, 1]));
        // |dz| = 2 is exactly t = 2: rejected (the thickness is strict).
        let mut three = pts.clone();
        three.push(([4, 4, 2], 4));
        three.push(([4, 4, 1], 4));
        assert_eq!(normal_of(&three, 2, 1), None);
        assert_eq!(normal_of(&three, 5, 2), Some([0, 0, 1]));
        // Naive, two voxels in one column: the equality case W == 1 everywhere for the
        // z orientations (the x and y ones die on the 3 x 3 base).
        let mut two: Vec<_> = (0..9).map(|e| ([e % 3, e / 3, 0], 4)).collect();
        assert_eq!(normal_of(&two, 1, 1), Some([0, 0, 1]));
        two.push(([1, 1, 1], 4));
        assert_eq!(normal_of(&two, 1, 1), None);
        // Without the base, x-dominant planes such as 2x + z do contain the column.
        let column = [([0, 0, 0], 4), ([0, 0, 1], 4)];
        let n = normal_of(&column, 1, 1).unwrap();
        assert!(n[2] > 0 && n[2].abs() < n[0].abs().max(n[1].abs()), "{n:?}");
    }

    #[test]
    fn contradicting_directions_are_rejected() {
        let mut rec = SurfelPlaneRecognizer::new(1, 1);
        assert!(rec.extend([0, 0, 0], 4).unwrap());
        let before = rec.clone();
        assert!(!rec.extend([3, 0, 0], 5).unwrap());
        assert_eq!(rec, before);
        assert!(!rec.extend([0, 0, 0], 5).unwrap());
        // +x then -x on a flat +z patch: the second one contradicts the first.
        let mut rec = SurfelPlaneRecognizer::new(1, 1);
        assert!(rec.extend_many(&patch(|u, v| [u, v, 0], &[4])).unwrap());
        assert!(rec.extend([8, 3, 0], 0).unwrap());
        assert_eq!(rec.simplest_normal().map(|n| n[0] > 0), Some(true));
        assert!(!rec.extend([0, 3, 0], 1).unwrap());
        assert!(rec.extend([0, 3, 0], 4).unwrap());
        rec.check_invariants().unwrap();
        assert!(matches!(
            rec.extend([0, 0, 0], 9),
            Err(CoreError::InvalidInput(_))
        ));
    }

    #[test]
    fn huge_coordinates_report_overflow_instead_of_wrapping() {
        let mut rec = SurfelPlaneRecognizer::new(1, 1);
        assert!(rec.extend([i64::MAX - 5, 0, 0], 4).unwrap());
        let before = rec.clone();
        let r = rec.extend([i64::MIN + 5, 1, 0], 4);
        assert_eq!(r, Err(CoreError::Overflow("digital plane recognition")));
        assert_eq!(rec, before);
        // Large but safe coordinates work exactly.
        let big = 1i64 << 38;
        let pts = patch(|u, v| [big + u, -big + v, big - u], &[0, 4]);
        assert_eq!(normal_of(&pts, 1, 1), Some([1, 0, 1]));
    }
}
