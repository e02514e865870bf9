//! COBA: exact digital-plane recognition by centre-of-gravity cutting planes
//! (Charrier 2009, Ch. 4; see `shared/notes/seed-charrier.md` §2.5-2.6).
//!
//! # Problem
//! A set `S` of integer points is a piece of a digital plane of kind `K` and thickness
//! `t = num / den >= 1` iff some integer normal `n` has `max n.p - min n.p < t * base(n)`
//! (`base = max |n_i|` for naive planes, `|n|_1` for standard ones). Writing the normal of a
//! `z`-major plane as `N_u = (u1, u2, 1)` with `u` in `[-1, 1]^2`, this is the 2-D
//! feasibility problem `ep_S(u) < t * b(u)` with the convex thickness function
//! `ep_S(u) = max N_u.p - min N_u.p` and `b(u) = 1` (naive) or `1 + |u1| + |u2|` (standard,
//! linear on each closed quadrant, so the standard problem is solved quadrant by quadrant).
//! With the dominant axis unknown the `z`-major problem is solved for the three cyclic axis
//! permutations; the 8 sign symmetries are covered because `u` ranges over `[-1, 1]^2`.
//!
//! # Algorithm
//! * **Discretisation.** `u = k / G` with `k` integer. With `D - 1` the largest side of the
//!   bounding box (over `x`, `y` and `z`), `G = 2 den D^3` (naive) or
//!   `G = 2 den D^2 (D + ceil t)` (standard). If the feasible set is non-empty it holds a
//!   grid point: the optimum of the LP is at `u* = (a/c, b/c)` with `c <= 2 (D-1)^2`
//!   (cross product of two chords), its margin is `>= 1 / (den c)` and the constraint is
//!   Lipschitz with constant `2 (D - 1)` (`+ 2t` for standard planes); per coordinate the
//!   open interval of half-width `1 / (den c L)` clipped to the (quadrant) box holds a grid
//!   value. For `den = 1` naive planes this is the thesis's `G = 2 D^3`.
//! * **Domain.** The remaining grid points are kept as their integer hull, a convex lattice
//!   polygon in grid units, rebuilt exactly after each half-plane cut (§2.5(b), the
//!   Charrier-Buzer stepping on both crossed edges).
//! * **Query.** The exact centroid `K / m` of the polygon (computed in `i128`; for very
//!   large domains on coordinates shifted right by a few bits), rounded to `q / M` with `M`
//!   a power of two chosen so that the oracle fits `i64` (`M ~ 2^18` at `D = 1000`). The
//!   rounded point is checked exactly to lie in the polygon; otherwise the vertex average
//!   is used. Any point of the hull removes at least one lattice point per cut, so the loop
//!   terminates, and the rounding error `<= 1/(2M)` grid units does not change the
//!   Grünbaum-type progress in practice (iterations stay far below Prop. 9's bound).
//! * **Oracle.** `V(p) = q1 x + q2 y + M G z`; YES iff `(max V - min V) den < num M G`
//!   (standard: `< num (M G + |q1| + |q2|)`). On NO the extreme pair `(pa, pb)` gives the
//!   double cut `|g.u + dz| < t b(u)` (`g = (pa - pb)_xy`, `dz = (pa - pb)_z`), i.e. two
//!   integer half-planes `(den g - num s).k <= G (num - den dz) - 1` and
//!   `(-den g - num s).k <= G (num + den dz) - 1` (`s` the quadrant signs, 0 for naive).
//!   MTO ([`CobaRecognizer::with_mto`]) stops the scan at the first 256-point chunk where
//!   a violating pair appears.
//! * **Batch** ([`is_digital_plane`]): the initial domain is reduced by the double cuts of
//!   the pairs of extreme points in `x` and in `y` (§2.6.3, as exact cuts).
//! * **Incremental** (§2.6.8): the points are stored; after a YES at `C`, new points are
//!   tested at the same `C` against the stored `max V` / `min V` (P14: same answer as a
//!   full evaluation), in `O(1)` per point. On NO the domain is cut and re-queried over
//!   all stored points. When the bounding box outgrows the grid, `D` is raised to the next
//!   power of two and every domain is rebuilt exactly from the stored cut chords (each cut
//!   is a valid real constraint whatever the grid); the current certificate stays valid
//!   meanwhile. A failed `extend` restores the previous domain state (cloned before the
//!   slow path; the fast path does not mutate before success).
//!
//! # Complexity
//! `O(n log D)` oracle work for batch recognition (`O(log D)` iterations, each one `O(n)`
//! pass plus `O(log^2 D)` for centroid and cuts); incremental: `O(1)` per point accepted
//! at the current centroid, plus one `O(n)` pass per cut, `O(log D)` cuts per domain and
//! per doubling of `D`. State: the points (`3 x i64` each) plus, per axis/quadrant domain,
//! a polygon of `O(log D)` vertices and its `O(log D)` cut chords.
//!
//! # Exact range
//! All arithmetic is exact, checked integer arithmetic: the oracle in `i64` when it fits,
//! else `i128`; the domain polygons in 256-bit integers (module `plane::polygon`), since their
//! cross products (`~ 32 G^2`, `G ~ 2 den D^3`) leave `i128` from `D ~ 2^20`. What matters
//! is the bounding-box side `D - 1`: every set whose coordinates fit `+-2^20` (`D` up to
//! `2^21 + 1`) is recognised exactly (tested against the chords recogniser and a fraction
//! oracle), and so are much larger boxes while the oracle weights `M G` fit `i128` (about
//! `D <= 2^30` for `den = 1`). Beyond, the recogniser returns [`CoreError::Overflow`],
//! never a wrong answer or a panic. `plane()` reports `i64` coefficients; a certificate
//! that cannot be reduced into `i64` gives `None` (and [`is_digital_plane`] `Overflow`).
//!
//! # Memory
//! [`PlaneRecognizer::memory`]: the domains (a few kB: per axis and quadrant a polygon of
//! `O(log D)` 64-byte vertices and its cut chords) do not grow with the points; the points
//! themselves take 24 bytes each (three `i64` columns), kept to re-check them after a cut.

#![allow(clippy::needless_range_loop)] // 3-vectors indexed by axis read best as loops

use super::polygon::{self as poly, narrow, w, Pt, W};
use super::{Axis, DigitalPlane, PlaneKind, PlaneRecognizer, StateMemory};
use crate::error::{CoreError, CoreResult};

const OV: &str = "COBA plane recognition";

fn ovf() -> CoreError {
    CoreError::Overflow(OV)
}

crate::exact::checked_i128!(, OV);
use crate::exact::gcd;

/// `floor(a / b)`, `b != 0`.
fn fdiv(a: i128, b: i128) -> CoreResult<i128> {
    let q = a.checked_div(b).ok_or_else(ovf)?;
    let r = a % b;
    Ok(if r != 0 && ((r < 0) != (b < 0)) {
        q - 1
    } else {
        q
    })
}
/// `ceil(a / b)`, `b != 0`.
fn cdiv(a: i128, b: i128) -> CoreResult<i128> {
    let q = a.checked_div(b).ok_or_else(ovf)?;
    let r = a % b;
    Ok(if r != 0 && ((r > 0) == (b > 0)) {
        q + 1
    } else {
        q
    })
}
/// Axis permutations: permuted coordinate `j` is original coordinate `perm[j]`; the last
/// one is the dominant axis.
fn perm_of(axis: Axis) -> [usize; 3] {
    match axis {
        Axis::Z => [0, 1, 2],
        Axis::X => [1, 2, 0],
        Axis::Y => [2, 0, 1],
    }
}

/// One search domain: an axis permutation and, for standard planes, a closed quadrant.
#[derive(Debug, Clone)]
struct Sub {
    perm: [usize; 3],
    quad: [i128; 2],
    poly: Vec<Pt>,
    /// The grid step `G` the polygon is expressed in (0: not built yet).
    grid: i128,
    /// Permuted chords `(dx, dy, dz)` of every double cut applied (re-applied on rebuild).
    chords: Vec<[i64; 3]>,
}

/// A YES certificate: `u = (q1, q2) / w_dom` in the permuted frame of `subs[sub]`.
#[derive(Debug, Clone, Copy)]
struct Query {
    sub: usize,
    /// Weights in original coordinate order: `V(p) = w . p`.
    w: [i128; 3],
    thresh: i128,
    vmax: i128,
    vmin: i128,
    /// New points with all `|coord| <= safe` are evaluated in `i64`.
    safe: i64,
}

enum Eval {
    Yes { vmax: i128, vmin: i128 },
    No { ia: usize, ib: usize },
}

/// The stored points plus a tentative extra batch (all relative to the origin).
struct View<'a> {
    xs: &'a [i64],
    ys: &'a [i64],
    zs: &'a [i64],
    extra: &'a [[i64; 3]],
}

impl View<'_> {
    fn len(&self) -> usize {
        self.xs.len() + self.extra.len()
    }
    fn get(&self, i: usize) -> [i64; 3] {
        let n = self.xs.len();
        if i < n {
            [self.xs[i], self.ys[i], self.zs[i]]
        } else {
            self.extra[i - n]
        }
    }
}

#[inline]
fn minmax64(xs: &[i64], ys: &[i64], zs: &[i64], w: [i64; 3], acc: &mut (i64, i64)) {
    let (mut mx, mut mn) = *acc;
    for ((&x, &y), &z) in xs.iter().zip(ys).zip(zs) {
        let v = w[0] * x + w[1] * y + w[2] * z;
        mx = mx.max(v);
        mn = mn.min(v);
    }
    *acc = (mx, mn);
}

/// Exact oracle. `wide`: evaluate in `i128` (the caller checked `|V|` fits), else `i64`.
fn evaluate(view: &View, w: [i128; 3], thresh: i128, den: i128, wide: bool, mto: bool) -> Eval {
    let n = view.len();
    let ok = |mx: i128, mn: i128| (mx - mn) * den < thresh;
    if wide {
        let (mut mx, mut mn, mut ia, mut ib) = (i128::MIN, i128::MAX, 0, 0);
        for i in 0..n {
            let p = view.get(i);
            let v = w[0] * p[0] as i128 + w[1] * p[1] as i128 + w[2] * p[2] as i128;
            if v > mx {
                mx = v;
                ia = i;
            }
            if v < mn {
                mn = v;
                ib = i;
            }
            if mto && !ok(mx, mn) {
                return Eval::No { ia, ib };
            }
        }
        return if ok(mx, mn) {
            Eval::Yes { vmax: mx, vmin: mn }
        } else {
            Eval::No { ia, ib }
        };
    }
    let w64 = [w[0] as i64, w[1] as i64, w[2] as i64];
    let val = |p: [i64; 3]| w64[0] * p[0] + w64[1] * p[1] + w64[2] * p[2];
    // Chunked scan: a tight vectorisable min/max loop per chunk, the chunk extremes kept
    // so that a violating pair is located by rescanning one chunk only.
    const CHUNK: usize = 1024;
    let ns = view.xs.len();
    let nchunks = n.div_ceil(CHUNK);
    let mut cmax: Vec<i64> = Vec::with_capacity(nchunks);
    let mut cmin: Vec<i64> = Vec::with_capacity(nchunks);
    let (mut gmax, mut gmin) = (i64::MIN, i64::MAX);
    let mut violated = false;
    let mut start = 0;
    while start < n {
        let end = (start + CHUNK).min(n);
        let mut acc = (i64::MIN, i64::MAX);
        if end <= ns {
            minmax64(
                &view.xs[start..end],
                &view.ys[start..end],
                &view.zs[start..end],
                w64,
                &mut acc,
            );
        } else {
            for i in start..end {
                let v = val(view.get(i));
                acc = (acc.0.max(v), acc.1.min(v));
            }
        }
        cmax.push(acc.0);
        cmin.push(acc.1);
        gmax = gmax.max(acc.0);
        gmin = gmin.min(acc.1);
        start = end;
        if mto && !ok(gmax as i128, gmin as i128) {
            violated = true;
            break;
        }
    }
    if !violated && ok(gmax as i128, gmin as i128) {
        return Eval::Yes {
            vmax: gmax as i128,
            vmin: gmin as i128,
        };
    }
    let locate = |target: i64, chunks: &[i64]| {
        let c = chunks.iter().position(|&v| v == target).unwrap_or(0);
        let (s, e) = (c * CHUNK, ((c + 1) * CHUNK).min(n));
        (s..e).find(|&i| val(view.get(i)) == target).unwrap_or(s)
    };
    Eval::No {
        ia: locate(gmax, &cmax),
        ib: locate(gmin, &cmin),
    }
}

/// Exact, incremental digital-plane recogniser by centre-of-gravity cuts (COBA).
///
/// Contract: [`PlaneRecognizer`] (DGtal-style): `extend` adds a point iff the stored
/// points plus it are still a piece of a digital plane of the given kind, thickness
/// `num/den` (times the base thickness) and dominant axis (or any axis when `None`); on
/// `false` (and on `Err`) the state is exactly as before. See the module documentation for
/// the algorithm, the `O(n log D)` complexity, the state size and the exact range (every
/// set within `+-2^20`; beyond what fits, [`CoreError::Overflow`]).
#[derive(Debug, Clone)]
pub struct CobaRecognizer {
    kind: PlaneKind,
    num: i128,
    den: i128,
    mto: bool,
    origin: [i64; 3],
    xs: Vec<i64>,
    ys: Vec<i64>,
    zs: Vec<i64>,
    lo: [i64; 3],
    hi: [i64; 3],
    /// The `D` of the current grid (0 before the first point), and its `G`.
    grid_d: i128,
    grid: i128,
    extent_hint: i128,
    subs: Vec<Sub>,
    active: Option<Query>,
    iterations: usize,
}

/// What a tentative insertion found.
enum Outcome {
    Fast(Query),
    Slow {
        subs: Vec<Sub>,
        query: Query,
        grid_d: i128,
        grid: i128,
        iters: usize,
    },
    Fail(usize),
}

impl CobaRecognizer {
    /// A recogniser of `kind` planes of thickness `num/den >= 1` (times the base thickness),
    /// with dominant axis `axis` (`None`: any of the three).
    pub fn new(kind: PlaneKind, axis: Option<Axis>, num: u32, den: u32) -> CoreResult<Self> {
        super::check_thickness("COBA", num, den)?;
        let axes: Vec<Axis> = match axis {
            Some(a) => vec![a],
            None => vec![Axis::Z, Axis::X, Axis::Y],
        };
        let quads: &[[i128; 2]] = match kind {
            PlaneKind::Naive => &[[0, 0]],
            PlaneKind::Standard => &[[1, 1], [-1, 1], [-1, -1], [1, -1]],
        };
        let mut subs = Vec::new();
        for &a in &axes {
            for &quad in quads {
                subs.push(Sub {
                    perm: perm_of(a),
                    quad,
                    poly: Vec::new(),
                    grid: 0,
                    chords: Vec::new(),
                });
            }
        }
        Ok(CobaRecognizer {
            kind,
            num: num as i128,
            den: den as i128,
            mto: false,
            origin: [0; 3],
            xs: Vec::new(),
            ys: Vec::new(),
            zs: Vec::new(),
            lo: [0; 3],
            hi: [0; 3],
            grid_d: 0,
            grid: 0,
            extent_hint: 0,
            subs,
            active: None,
            iterations: 0,
        })
    }

    /// Use MTO (stop each oracle pass at the first chunk holding a violating pair): weaker
    /// cuts, fewer point tests.
    pub fn with_mto(mut self, on: bool) -> Self {
        self.mto = on;
        self
    }

    /// Size the grid for bounding boxes of side up to `extent - 1` from the start, so the
    /// domains are never rebuilt while the points stay within that extent.
    pub fn with_extent(mut self, extent: u64) -> Self {
        self.extent_hint = extent.min(1 << 40) as i128;
        self
    }

    /// Oracle calls so far (one per centroid evaluated over the stored points; the O(1)
    /// fast-path tests of new points at the current centroid are not counted).
    pub fn iterations(&self) -> usize {
        self.iterations
    }

    /// The stored points, in insertion order (original coordinates).
    pub fn points(&self) -> Vec<[i64; 3]> {
        let [ox, oy, oz] = self.origin;
        (0..self.xs.len())
            .map(|n| [self.xs[n] + ox, self.ys[n] + oy, self.zs[n] + oz])
            .collect()
    }

    /// The dominant axis of the current certificate.
    pub fn dominant_axis(&self) -> Option<Axis> {
        self.active.map(|q| match self.subs[q.sub].perm[2] {
            0 => Axis::X,
            1 => Axis::Y,
            _ => Axis::Z,
        })
    }

    fn grid_for(&self, d: i128) -> CoreResult<i128> {
        let d2 = mul(d, d)?;
        let f = match self.kind {
            PlaneKind::Naive => d,
            PlaneKind::Standard => add(d, cdiv(self.num, self.den)?)?,
        };
        mul(mul(mul(2, self.den)?, d2)?, f)
    }

    fn initial_box(&self, g: i128, quad: [i128; 2]) -> CoreResult<Vec<Pt>> {
        let g = w(g);
        if quad == [0, 0] {
            poly::hull(vec![[-g, -g], [g, -g], [g, g], [-g, g]])
        } else {
            let (a, b) = (poly::mul(w(quad[0]), g)?, poly::mul(w(quad[1]), g)?);
            poly::hull(vec![[W::ZERO, W::ZERO], [a, W::ZERO], [a, b], [W::ZERO, b]])
        }
    }

    /// The double cut `|g.u + dz| < t b(u)` of a chord, as two integer half-planes
    /// (module documentation), computed in 256 bits.
    fn double_cut(
        &self,
        polygon: &[Pt],
        chord: [i64; 3],
        quad: [i128; 2],
        g: i128,
    ) -> CoreResult<Vec<Pt>> {
        use poly::{add, mul, sub};
        let (num, den, g) = (w(self.num), w(self.den), w(g));
        let gv = [w(chord[0] as i128), w(chord[1] as i128)];
        let dz = w(chord[2] as i128);
        let s = [w(quad[0]), w(quad[1])];
        let one = W::ONE;
        let h1 = [
            sub(mul(den, gv[0])?, mul(num, s[0])?)?,
            sub(mul(den, gv[1])?, mul(num, s[1])?)?,
        ];
        let c1 = sub(mul(g, sub(num, mul(den, dz)?)?)?, one)?;
        let h2 = [
            sub(mul(-den, gv[0])?, mul(num, s[0])?)?,
            sub(mul(-den, gv[1])?, mul(num, s[1])?)?,
        ];
        let c2 = sub(mul(g, add(num, mul(den, dz)?)?)?, one)?;
        let p = poly::cut(polygon, h1, c1)?;
        poly::cut(&p, h2, c2)
    }

    fn rebuild(&self, s: &mut Sub, g: i128) -> CoreResult<()> {
        let mut polygon = self.initial_box(g, s.quad)?;
        for &ch in &s.chords {
            polygon = self.double_cut(&polygon, ch, s.quad, g)?;
        }
        s.poly = polygon;
        s.grid = g;
        Ok(())
    }

    /// Preferred `log2 M` for the rounded centroid: large enough for a precise centroid,
    /// small enough for an `i64` oracle when possible.
    fn choose_e(&self, g: i128, pmax: i128) -> u32 {
        let f = (|| mul(mul(3, g)?, (2 * pmax * self.den).max(self.num)))().unwrap_or(i128::MAX);
        let bits = 128 - f.leading_zeros() as i32;
        let e64 = 61 - bits;
        if e64 >= 4 {
            return e64.min(32) as u32;
        }
        (125 - bits).clamp(1, 32) as u32
    }

    /// Builds the query for `(q / m)` and decides the arithmetic width.
    fn make_query(
        &self,
        s: &Sub,
        si: usize,
        q: Pt,
        m: W,
        g: i128,
        pmax: i128,
    ) -> CoreResult<(Query, bool)> {
        // The oracle runs in i128 (or i64): the weights must fit.
        let (q, wd) = ([narrow(q[0])?, narrow(q[1])?], narrow(poly::mul(m, w(g))?)?);
        let mut w = [0i128; 3];
        w[s.perm[0]] = q[0];
        w[s.perm[1]] = q[1];
        w[s.perm[2]] = wd;
        let qs = add(q[0].abs(), q[1].abs())?;
        let smax = add(qs, wd)?;
        let thresh = match self.kind {
            PlaneKind::Naive => mul(self.num, wd)?,
            PlaneKind::Standard => mul(self.num, smax)?,
        };
        let span = mul(mul(mul(2, self.den)?, smax)?, pmax.max(1))?;
        let lim64: i128 = 1 << 62;
        let narrow = span < lim64 && thresh < lim64;
        if !narrow && span >= (1i128 << 126) {
            return Err(ovf());
        }
        let safe = if narrow {
            (lim64 / mul(mul(2, self.den)?, smax)?.max(1)).min(i64::MAX as i128) as i64
        } else {
            -1
        };
        Ok((
            Query {
                sub: si,
                w,
                thresh,
                vmax: 0,
                vmin: 0,
                safe,
            },
            !narrow,
        ))
    }

    /// COBA loop on one domain over `view`. Returns the YES certificate, or `None` once
    /// the domain is empty.
    fn solve(
        &self,
        s: &mut Sub,
        si: usize,
        view: &View,
        g: i128,
        pmax: i128,
        iters: &mut usize,
    ) -> CoreResult<Option<Query>> {
        if s.grid != g {
            self.rebuild(s, g)?;
        }
        let e = self.choose_e(g, pmax);
        loop {
            if s.poly.is_empty() {
                return Ok(None);
            }
            let (q, m) = poly::query_point(&s.poly, e)?;
            let (mut query, wide) = self.make_query(s, si, q, m, g, pmax)?;
            *iters += 1;
            match evaluate(view, query.w, query.thresh, self.den, wide, self.mto) {
                Eval::Yes { vmax, vmin } => {
                    query.vmax = vmax;
                    query.vmin = vmin;
                    return Ok(Some(query));
                }
                Eval::No { ia, ib } => {
                    let (pa, pb) = (view.get(ia), view.get(ib));
                    let d = [pa[0] - pb[0], pa[1] - pb[1], pa[2] - pb[2]];
                    let chord = [d[s.perm[0]], d[s.perm[1]], d[s.perm[2]]];
                    s.chords.push(chord);
                    s.poly = self.double_cut(&s.poly, chord, s.quad, g)?;
                }
            }
        }
    }

    fn rel(&self, origin: [i64; 3], p: [i64; 3]) -> CoreResult<[i64; 3]> {
        let mut r = [0i64; 3];
        for k in 0..3 {
            r[k] = p[k].checked_sub(origin[k]).ok_or_else(ovf)?;
            if r[k].unsigned_abs() > 1 << 61 {
                return Err(ovf());
            }
        }
        Ok(r)
    }

    /// Tentative insertion of `pts` (not mutating).
    fn check(&self, pts: &[[i64; 3]]) -> CoreResult<(Outcome, [i64; 3], Vec<[i64; 3]>)> {
        let origin = if self.xs.is_empty() {
            pts[0]
        } else {
            self.origin
        };
        let rel: Vec<[i64; 3]> = pts
            .iter()
            .map(|&p| self.rel(origin, p))
            .collect::<CoreResult<_>>()?;
        let (mut lo, mut hi) = if self.xs.is_empty() {
            (rel[0], rel[0])
        } else {
            (self.lo, self.hi)
        };
        for r in &rel {
            for k in 0..3 {
                lo[k] = lo[k].min(r[k]);
                hi[k] = hi[k].max(r[k]);
            }
        }
        // Fast path: the current certificate with the stored extremes (P14).
        if let Some(q) = self.active {
            if let Some(q2) = fast_test(&q, &rel, self.den) {
                return Ok((Outcome::Fast(q2), origin, rel));
            }
        }
        let view = View {
            xs: &self.xs,
            ys: &self.ys,
            zs: &self.zs,
            extra: &rel,
        };
        let out = self.slow(&view, lo, hi)?;
        Ok((out, origin, rel))
    }

    /// The slow path: cut and re-query the domains over `view` (bounding box `lo..hi`).
    fn slow(&self, view: &View, lo: [i64; 3], hi: [i64; 3]) -> CoreResult<Outcome> {
        let mut d = 1i128;
        let mut pmax = 1i128;
        for k in 0..3 {
            d = d.max(hi[k] as i128 - lo[k] as i128 + 1);
            pmax = pmax.max((lo[k] as i128).abs()).max((hi[k] as i128).abs());
        }
        let grid_d = if d > self.grid_d {
            (d as u128).next_power_of_two().min(i128::MAX as u128) as i128
        } else {
            self.grid_d
        }
        .max(self.extent_hint);
        let grid = if grid_d == self.grid_d && self.grid != 0 {
            self.grid
        } else {
            self.grid_for(grid_d)?
        };
        let mut subs = self.subs.clone();
        let mut order: Vec<usize> = Vec::with_capacity(subs.len());
        if let Some(q) = self.active {
            order.push(q.sub);
        }
        order.extend((0..subs.len()).filter(|&i| Some(i) != self.active.map(|q| q.sub)));
        let mut iters = 0;
        for si in order {
            if subs[si].grid == grid && subs[si].poly.is_empty() {
                continue;
            }
            if let Some(query) = self.solve(&mut subs[si], si, view, grid, pmax, &mut iters)? {
                return Ok(Outcome::Slow {
                    subs,
                    query,
                    grid_d,
                    grid,
                    iters,
                });
            }
        }
        Ok(Outcome::Fail(iters))
    }

    fn commit(&mut self, origin: [i64; 3], rel: Vec<[i64; 3]>) {
        if self.xs.is_empty() {
            self.origin = origin;
            self.lo = rel[0];
            self.hi = rel[0];
        }
        for r in rel {
            for k in 0..3 {
                self.lo[k] = self.lo[k].min(r[k]);
                self.hi[k] = self.hi[k].max(r[k]);
            }
            self.xs.push(r[0]);
            self.ys.push(r[1]);
            self.zs.push(r[2]);
        }
    }

    fn try_add(&mut self, pts: &[[i64; 3]]) -> CoreResult<bool> {
        if pts.is_empty() {
            return Ok(true);
        }
        if self.xs.is_empty() && pts.len() > 256 {
            // A first large batch is a batch recognition: reduced initial domain.
            return self.load(pts);
        }
        let outcome = if pts.len() > 256 {
            // Large batch: store the points first so that the oracle runs on the packed
            // arrays, and roll back on failure.
            let origin = if self.xs.is_empty() {
                pts[0]
            } else {
                self.origin
            };
            let rel: Vec<[i64; 3]> = pts
                .iter()
                .map(|&p| self.rel(origin, p))
                .collect::<CoreResult<_>>()?;
            let (n0, lo, hi, o0) = (self.xs.len(), self.lo, self.hi, self.origin);
            let fast = self.active.and_then(|q| fast_test(&q, &rel, self.den));
            self.commit(origin, rel);
            let res = match fast {
                Some(q) => Ok(Outcome::Fast(q)),
                None => {
                    let view = View {
                        xs: &self.xs,
                        ys: &self.ys,
                        zs: &self.zs,
                        extra: &[],
                    };
                    self.slow(&view, self.lo, self.hi)
                }
            };
            if !matches!(res, Ok(Outcome::Fast(_)) | Ok(Outcome::Slow { .. })) {
                self.xs.truncate(n0);
                self.ys.truncate(n0);
                self.zs.truncate(n0);
                self.lo = lo;
                self.hi = hi;
                self.origin = o0;
            }
            res?
        } else {
            let (outcome, origin, rel) = self.check(pts)?;
            if matches!(outcome, Outcome::Fast(_) | Outcome::Slow { .. }) {
                self.commit(origin, rel);
            }
            outcome
        };
        match outcome {
            Outcome::Fast(q) => {
                self.active = Some(q);
            }
            Outcome::Slow {
                subs,
                query,
                grid_d,
                grid,
                iters,
            } => {
                self.subs = subs;
                self.active = Some(query);
                self.grid_d = grid_d;
                self.grid = grid;
                self.iterations += iters;
            }
            Outcome::Fail(iters) => {
                self.iterations += iters;
                return Ok(false);
            }
        }
        Ok(true)
    }

    /// Batch construction: all points at once, reduced initial domain (§2.6.3). `None`
    /// when the points are not a piece of such a plane.
    pub fn from_points(
        points: &[[i64; 3]],
        kind: PlaneKind,
        axis: Option<Axis>,
        num: u32,
        den: u32,
    ) -> CoreResult<Option<Self>> {
        let mut r = Self::new(kind, axis, num, den)?;
        Ok(r.load(points)?.then_some(r))
    }

    /// Batch recognition into an empty recogniser: store `points` relative to their box
    /// centre, cut every domain by the double cuts of the extreme pairs in its two free
    /// coordinates, and run COBA on it. On `false` or `Err` the recogniser is left empty.
    fn load(&mut self, points: &[[i64; 3]]) -> CoreResult<bool> {
        debug_assert!(self.xs.is_empty());
        if points.is_empty() {
            return Ok(true);
        }
        let (mut lo, mut hi) = (points[0], points[0]);
        for p in points {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        // Coordinates relative to the box centre: |p_i| <= D/2, so the checks below are
        // only needed when the box itself is beyond the exact range.
        let mut origin = [0i64; 3];
        for k in 0..3 {
            if (hi[k] as i128 - lo[k] as i128) > 1 << 61 {
                return Err(ovf());
            }
            origin[k] = ((lo[k] as i128 + hi[k] as i128).div_euclid(2)) as i64;
        }
        let empty = self.clone();
        self.origin = origin;
        self.xs = points.iter().map(|p| p[0] - origin[0]).collect();
        self.ys = points.iter().map(|p| p[1] - origin[1]).collect();
        self.zs = points.iter().map(|p| p[2] - origin[2]).collect();
        let mut d = 1i128;
        let mut pmax = 1i128;
        for k in 0..3 {
            self.lo[k] = lo[k] - origin[k];
            self.hi[k] = hi[k] - origin[k];
            d = d.max(self.hi[k] as i128 - self.lo[k] as i128 + 1);
            pmax = pmax
                .max((self.lo[k] as i128).abs())
                .max((self.hi[k] as i128).abs());
        }
        let found = self.solve_reduced(d.max(self.extent_hint), pmax);
        match found {
            Ok(true) => Ok(true),
            other => {
                let iterations = self.iterations;
                *self = empty;
                self.iterations = iterations;
                other
            }
        }
    }

    /// COBA over the stored points on a grid for side `d`, each domain first reduced by
    /// the double cuts of its extreme pairs (§2.6.3); sets the certificate on success.
    fn solve_reduced(&mut self, d: i128, pmax: i128) -> CoreResult<bool> {
        self.grid_d = d;
        self.grid = self.grid_for(d)?;
        let g = self.grid;
        let view = View {
            xs: &self.xs,
            ys: &self.ys,
            zs: &self.zs,
            extra: &[],
        };
        let mut subs = self.subs.clone();
        let mut found = None;
        let mut iters = 0;
        for (si, s) in subs.iter_mut().enumerate() {
            for axis in 0..2 {
                let c = s.perm[axis];
                let (mut imin, mut imax) = (0, 0);
                let col = [&self.xs, &self.ys, &self.zs][c];
                for (i, &v) in col.iter().enumerate() {
                    if v < col[imin] {
                        imin = i;
                    }
                    if v > col[imax] {
                        imax = i;
                    }
                }
                let (pa, pb) = (view.get(imax), view.get(imin));
                let dd = [pa[0] - pb[0], pa[1] - pb[1], pa[2] - pb[2]];
                s.chords.push([dd[s.perm[0]], dd[s.perm[1]], dd[s.perm[2]]]);
            }
            if let Some(q) = self.solve(s, si, &view, g, pmax, &mut iters)? {
                found = Some(q);
                break;
            }
        }
        self.subs = subs;
        self.active = found;
        self.iterations += iters;
        Ok(found.is_some())
    }

    /// Full check of an integer normal (original coordinates) over the stored points:
    /// `Ok((min n.p_rel, max))` if it is a valid plane, `Err((ia, ib))` the extreme pair.
    fn check_normal(&self, n: [i128; 3]) -> Result<(i128, i128), (usize, usize)> {
        let (mut mx, mut mn, mut ia, mut ib) = (i128::MIN, i128::MAX, 0, 0);
        for i in 0..self.xs.len() {
            let v =
                n[0] * self.xs[i] as i128 + n[1] * self.ys[i] as i128 + n[2] * self.zs[i] as i128;
            if v > mx {
                mx = v;
                ia = i;
            }
            if v < mn {
                mn = v;
                ib = i;
            }
        }
        let base = self.base(n);
        if (mx - mn) * self.den < self.num * base {
            Ok((mn, mx))
        } else {
            Err((ia, ib))
        }
    }

    /// Indices of a point of maximal and one of minimal `n . p` (checked; `None` on overflow).
    fn extreme_pair(&self, n: [i128; 3]) -> Option<(usize, usize)> {
        let (mut mx, mut mn, mut ia, mut ib) = (i128::MIN, i128::MAX, 0, 0);
        for i in 0..self.xs.len() {
            let v = n[0]
                .checked_mul(self.xs[i] as i128)?
                .checked_add(n[1].checked_mul(self.ys[i] as i128)?)?
                .checked_add(n[2].checked_mul(self.zs[i] as i128)?)?;
            if v > mx {
                mx = v;
                ia = i;
            }
            if v < mn {
                mn = v;
                ib = i;
            }
        }
        Some((ia, ib))
    }

    fn base(&self, n: [i128; 3]) -> i128 {
        match self.kind {
            PlaneKind::Naive => n[0].abs().max(n[1].abs()).max(n[2].abs()),
            PlaneKind::Standard => n[0].abs() + n[1].abs() + n[2].abs(),
        }
    }

    fn finish_plane(&self, n: [i128; 3], vmin: i128) -> Option<DigitalPlane> {
        let g = gcd(gcd(n[0], n[1]), n[2]);
        if g == 0 {
            return None;
        }
        let n = [n[0] / g, n[1] / g, n[2] / g];
        let vmin = vmin / g;
        let mut at_origin = 0i128;
        for k in 0..3 {
            at_origin = at_origin.checked_add(n[k].checked_mul(self.origin[k] as i128)?)?;
        }
        let mu = vmin.checked_add(at_origin)?.checked_neg()?;
        let bound = cdiv(self.num.checked_mul(self.base(n))?, self.den).ok()?;
        Some(DigitalPlane {
            normal: [
                i64::try_from(n[0]).ok()?,
                i64::try_from(n[1]).ok()?,
                i64::try_from(n[2]).ok()?,
            ],
            mu: i64::try_from(mu).ok()?,
            bound: i64::try_from(bound).ok()?,
        })
    }
}

/// Tests `rel` at the certificate `q` against its stored extremes; the updated
/// certificate if all fit.
fn fast_test(q: &Query, rel: &[[i64; 3]], den: i128) -> Option<Query> {
    let (mut mx, mut mn) = (q.vmax, q.vmin);
    let mut safe = q.safe;
    if rel.iter().all(|r| r.iter().all(|&c| c.abs() <= q.safe)) {
        let w = [q.w[0] as i64, q.w[1] as i64, q.w[2] as i64];
        let (mut mx64, mut mn64) = (mx as i64, mn as i64);
        for r in rel {
            let v = w[0] * r[0] + w[1] * r[1] + w[2] * r[2];
            mx64 = mx64.max(v);
            mn64 = mn64.min(v);
        }
        mx = mx64 as i128;
        mn = mn64 as i128;
    } else {
        safe = -1;
        for r in rel {
            let mut v = 0i128;
            for k in 0..3 {
                v = v.checked_add(q.w[k].checked_mul(r[k] as i128)?)?;
            }
            mx = mx.max(v);
            mn = mn.min(v);
        }
    }
    if mx.checked_sub(mn)?.checked_mul(den)? < q.thresh {
        Some(Query {
            vmax: mx,
            vmin: mn,
            safe,
            ..*q
        })
    } else {
        None
    }
}

impl PlaneRecognizer for CobaRecognizer {
    fn extend(&mut self, p: [i64; 3]) -> CoreResult<bool> {
        // Inline fast path: one point at the current certificate, no allocation.
        if let Some(q) = self.active {
            let o = self.origin;
            if let (Some(x), Some(y), Some(z)) = (
                p[0].checked_sub(o[0]),
                p[1].checked_sub(o[1]),
                p[2].checked_sub(o[2]),
            ) {
                let r = [x, y, z];
                if x.abs() <= q.safe && y.abs() <= q.safe && z.abs() <= q.safe {
                    let v = q.w[0] as i64 * x + q.w[1] as i64 * y + q.w[2] as i64 * z;
                    let (mx, mn) = ((q.vmax as i64).max(v), (q.vmin as i64).min(v));
                    if ((mx - mn) as i128) * self.den < q.thresh {
                        self.active = Some(Query {
                            vmax: mx as i128,
                            vmin: mn as i128,
                            ..q
                        });
                        for k in 0..3 {
                            self.lo[k] = self.lo[k].min(r[k]);
                            self.hi[k] = self.hi[k].max(r[k]);
                        }
                        self.xs.push(x);
                        self.ys.push(y);
                        self.zs.push(z);
                        return Ok(true);
                    }
                }
            }
        }
        self.try_add(&[p])
    }

    fn extend_many(&mut self, points: &[[i64; 3]]) -> CoreResult<bool> {
        self.try_add(points)
    }

    fn is_extendable(&self, p: [i64; 3]) -> CoreResult<bool> {
        Ok(!matches!(self.check(&[p])?.0, Outcome::Fail(_)))
    }

    /// The plane of the last YES certificate, with the smallest dominant coefficient found
    /// among `c <= 4096` and the rationals next to the certificate (a few `O(n)` checks,
    /// pre-filtered by the stored cut chords); at worst the certificate itself.
    fn plane(&self) -> Option<DigitalPlane> {
        let q = self.active?;
        if self.xs.is_empty() {
            return None;
        }
        let s = &self.subs[q.sub];
        let perm = s.perm;
        let wp = [q.w[perm[0]], q.w[perm[1]], q.w[perm[2]]];
        // Filter chords: stored cuts plus the extreme pair at the certificate.
        let mut chords: Vec<[i128; 3]> = s
            .chords
            .iter()
            .map(|c| [c[0] as i128, c[1] as i128, c[2] as i128])
            .collect();
        let to_perm = |i: usize, j: usize| -> [i128; 3] {
            let a = [self.xs[i], self.ys[i], self.zs[i]];
            let b = [self.xs[j], self.ys[j], self.zs[j]];
            [
                (a[perm[0]] - b[perm[0]]) as i128,
                (a[perm[1]] - b[perm[1]]) as i128,
                (a[perm[2]] - b[perm[2]]) as i128,
            ]
        };
        // The extreme pair at the certificate: a tight filter chord.
        if let Some((ia, ib)) = self.extreme_pair([q.w[0], q.w[1], q.w[2]]) {
            chords.push(to_perm(ia, ib));
        }
        let unperm = |a: i128, b: i128, c: i128| {
            let mut n = [0i128; 3];
            n[perm[0]] = a;
            n[perm[1]] = b;
            n[perm[2]] = c;
            n
        };
        let cmax = 4096i128.min(wp[2]);
        let mut full_checks = 0;
        'outer: for c in 1..=cmax {
            let fa = fdiv(wp[0] * c, wp[2]).ok()?;
            let fb = fdiv(wp[1] * c, wp[2]).ok()?;
            for a in (fa - 1)..=(fa + 2) {
                if a.abs() > c {
                    continue;
                }
                for b in (fb - 1)..=(fb + 2) {
                    if b.abs() > c {
                        continue;
                    }
                    let n = [a, b, c];
                    let base = self.base(n);
                    let lim = self.num * base;
                    if chords
                        .iter()
                        .any(|k| (a * k[0] + b * k[1] + c * k[2]).abs() * self.den >= lim)
                    {
                        continue;
                    }
                    full_checks += 1;
                    match self.check_normal(unperm(a, b, c)) {
                        Ok((mn, _)) => return self.finish_plane(unperm(a, b, c), mn),
                        Err((ia, ib)) => chords.push(to_perm(ia, ib)),
                    }
                    if full_checks >= 48 {
                        break 'outer;
                    }
                }
            }
        }
        // The certificate itself, then coarser roundings of it if it does not fit i64.
        let mut w = wp;
        for _ in 0..128 {
            let n = unperm(w[0], w[1], w[2]);
            if let Ok((mn, _)) = self.check_normal(n) {
                if let Some(pl) = self.finish_plane(n, mn) {
                    return Some(pl);
                }
            }
            if w[2] < 2 {
                break;
            }
            w = [w[0] >> 1, w[1] >> 1, w[2] >> 1];
        }
        None
    }

    fn len(&self) -> usize {
        self.xs.len()
    }

    fn memory(&self) -> StateMemory {
        use std::mem::size_of;
        let subs: usize = self
            .subs
            .iter()
            .map(|s| {
                size_of::<Sub>()
                    + s.poly.capacity() * size_of::<Pt>()
                    + s.chords.capacity() * size_of::<[i64; 3]>()
            })
            .sum();
        StateMemory {
            domain: size_of::<Self>() + subs,
            points: (self.xs.capacity() + self.ys.capacity() + self.zs.capacity())
                * size_of::<i64>(),
        }
    }
}

/// Batch recognition: whether `points` are a piece of a digital plane of `kind`,
/// thickness `num/den` and dominant axis `axis` (any when `None`), with a witness plane.
/// Uses the reduced initial domain (double cuts of the extreme pairs, §2.6.3).
/// `O(n log D)`; exact range as in the module documentation.
pub fn is_digital_plane(
    points: &[[i64; 3]],
    kind: PlaneKind,
    axis: Option<Axis>,
    num: u32,
    den: u32,
) -> CoreResult<Option<DigitalPlane>> {
    if points.is_empty() {
        return Ok(None);
    }
    match CobaRecognizer::from_points(points, kind, axis, num, den)? {
        Some(r) => match r.plane() {
            Some(p) => Ok(Some(p)),
            None => Err(ovf()),
        },
        None => Ok(None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::testing::Rng;

    const AXES: [Axis; 3] = [Axis::X, Axis::Y, Axis::Z];

    fn gcd64(a: i64, b: i64) -> i64 {
        gcd(a as i128, b as i128) as i64
    }

    /// A random primitive `z'`-major normal `(a, b, c)`, `c > 0`, `|a|, |b| <= c`.
    fn random_normal(rng: &mut Rng, cmax: i64) -> [i64; 3] {
        loop {
            let c = rng.range(1, cmax);
            let a = rng.range(-c, c);
            let b = rng.range(-c, c);
            if gcd64(gcd64(a, b), c) == 1 {
                return [a, b, c];
            }
        }
    }

    /// Maps a point of the permuted frame (`z'` = dominant) back to original coordinates.
    fn unperm(axis: Axis, p: [i64; 3]) -> [i64; 3] {
        let perm = perm_of(axis);
        let mut q = [0; 3];
        for j in 0..3 {
            q[perm[j]] = p[j];
        }
        q
    }

    /// Naive-plane points `mu <= a x + b y + c z < mu + c` over the `(x, y)` in `cols`.
    fn naive_points(n: [i64; 3], mu: i64, cols: &[(i64, i64)], axis: Axis) -> Vec<[i64; 3]> {
        cols.iter()
            .map(|&(x, y)| {
                let z = cdiv((mu - n[0] * x - n[1] * y) as i128, n[2] as i128).unwrap() as i64;
                unperm(axis, [x, y, z])
            })
            .collect()
    }

    fn shape(rng: &mut Rng, kind: usize, d: i64) -> Vec<(i64, i64)> {
        let mut cols = Vec::new();
        for x in 0..d {
            for y in 0..d {
                let keep = match kind {
                    0 => true,
                    1 => rng.next().is_multiple_of(3),
                    2 => {
                        let r = (d - 1) as f64 / 2.0;
                        let (dx, dy) = (x as f64 - r, y as f64 - r);
                        dx * dx + dy * dy <= r * r
                    }
                    _ => y < 3,
                };
                if keep {
                    cols.push((x, y));
                }
            }
        }
        if cols.is_empty() {
            cols.push((0, 0));
        }
        cols
    }

    fn plane_holds(pl: &DigitalPlane, pts: &[[i64; 3]]) -> bool {
        pts.iter().all(|&p| pl.contains(p) == Some(true))
    }

    fn incremental(
        pts: &[[i64; 3]],
        kind: PlaneKind,
        axis: Option<Axis>,
        num: u32,
        den: u32,
    ) -> (bool, CobaRecognizer) {
        let mut r = CobaRecognizer::new(kind, axis, num, den).unwrap();
        let mut all = true;
        for &p in pts {
            if !r.extend(p).unwrap() {
                all = false;
            }
        }
        (all, r)
    }

    /// Independent brute force: some integer normal with max |n_i| <= k works.
    fn brute(
        pts: &[[i64; 3]],
        kind: PlaneKind,
        axis: Option<Axis>,
        num: i64,
        den: i64,
        k: i64,
    ) -> bool {
        for a in -k..=k {
            for b in -k..=k {
                for c in 0..=k {
                    // One normal of each +- pair.
                    if c == 0 && (b < 0 || (b == 0 && a <= 0)) {
                        continue;
                    }
                    let n = [a, b, c];
                    let m = a.abs().max(b.abs()).max(c);
                    if let Some(ax) = axis {
                        if n[ax as usize].abs() != m {
                            continue;
                        }
                    }
                    let base = match kind {
                        PlaneKind::Naive => m,
                        PlaneKind::Standard => a.abs() + b.abs() + c,
                    };
                    let lim = num * base;
                    let (mut mx, mut mn) = (i64::MIN, i64::MAX);
                    let mut ok = true;
                    for p in pts {
                        let v = a * p[0] + b * p[1] + c * p[2];
                        mx = mx.max(v);
                        mn = mn.min(v);
                        if (mx - mn) * den >= lim {
                            ok = false;
                            break;
                        }
                    }
                    if ok {
                        return true;
                    }
                }
            }
        }
        false
    }

    #[test]
    fn p7_p8_random_naive_planes_all_axes_octants_shapes() {
        let mut rng = Rng(7);
        for trial in 0..120 {
            let axis = AXES[trial % 3];
            let d = rng.range(2, 24);
            let n = random_normal(&mut rng, 3 * d);
            let mu = rng.range(-n[2] * d, n[2] * d);
            let cols = shape(&mut rng, trial % 4, d);
            let mut pts = naive_points(n, mu, &cols, axis);
            for ax in [Some(axis), None] {
                let pl = is_digital_plane(&pts, PlaneKind::Naive, ax, 1, 1)
                    .unwrap()
                    .expect("naive plane accepted");
                assert!(plane_holds(&pl, &pts), "batch plane {pl:?} for {n:?}");
                assert!(pl.normal.iter().map(|c| c.abs()).max().unwrap() <= pl.bound);
                rng.shuffle(&mut pts);
                let (all, r) = incremental(&pts, PlaneKind::Naive, ax, 1, 1);
                assert!(all, "incremental rejected a naive plane {n:?} {ax:?}");
                let pl = r.plane().unwrap();
                assert!(plane_holds(&pl, &pts));
                assert_eq!(pl.bound, pl.normal.iter().map(|c| c.abs()).max().unwrap());
                let mut r2 = CobaRecognizer::new(PlaneKind::Naive, ax, 1, 1).unwrap();
                assert!(r2.extend_many(&pts).unwrap());
                assert!(plane_holds(&r2.plane().unwrap(), &pts));
            }
        }
    }

    #[test]
    fn standard_and_thick_planes_accepted() {
        let mut rng = Rng(8);
        for trial in 0..60 {
            let axis = AXES[trial % 3];
            let d = rng.range(2, 16);
            let n = random_normal(&mut rng, 2 * d);
            let (num, den) = [(1u32, 1u32), (3, 2), (2, 1)][trial % 3];
            for kind in [PlaneKind::Naive, PlaneKind::Standard] {
                let base = match kind {
                    PlaneKind::Naive => n[2],
                    PlaneKind::Standard => n[0].abs() + n[1].abs() + n[2],
                };
                let bound = (num as i64 * base + den as i64 - 1) / den as i64;
                let mu = rng.range(-50, 50);
                let mut pts = Vec::new();
                for x in 0..d {
                    for y in 0..d {
                        for z in -3 * d - 60..3 * d + 60 {
                            let v = n[0] * x + n[1] * y + n[2] * z + mu;
                            if (0..bound).contains(&v) {
                                pts.push(unperm(axis, [x, y, z]));
                            }
                        }
                    }
                }
                let pl = is_digital_plane(&pts, kind, Some(axis), num, den)
                    .unwrap()
                    .expect("accepted");
                assert!(plane_holds(&pl, &pts));
                rng.shuffle(&mut pts);
                let (all, r) = incremental(&pts, kind, None, num, den);
                assert!(all);
                assert!(plane_holds(&r.plane().unwrap(), &pts));
            }
        }
    }

    #[test]
    fn moved_point_rejected_and_state_unchanged() {
        let mut rng = Rng(9);
        for trial in 0..30 {
            let axis = AXES[trial % 3];
            let d = rng.range(5, 30);
            let n = random_normal(&mut rng, 3 * d);
            let mu = rng.range(-n[2] * d, n[2] * d);
            let cols = shape(&mut rng, 0, d);
            let mut pts = naive_points(n, mu, &cols, axis);
            // An interior column.
            let k = cols
                .iter()
                .position(|&(x, y)| x == d / 2 && y == d / 2)
                .unwrap();
            let orig = pts[k];
            let mut moved = orig;
            moved[axis as usize] += if trial % 2 == 0 { 2 } else { -2 };
            pts[k] = moved;
            for ax in [Some(axis), None] {
                assert!(is_digital_plane(&pts, PlaneKind::Naive, ax, 1, 1)
                    .unwrap()
                    .is_none());
            }
            pts.swap_remove(k);
            rng.shuffle(&mut pts);
            let (all, mut r) = incremental(&pts, PlaneKind::Naive, Some(axis), 1, 1);
            assert!(all);
            let before = (
                r.len(),
                r.plane(),
                r.subs.iter().map(|s| s.poly.clone()).collect::<Vec<_>>(),
            );
            assert!(!r.is_extendable(moved).unwrap());
            assert!(!r.extend(moved).unwrap());
            assert!(!r.extend_many(&[orig, moved]).unwrap());
            let after = (
                r.len(),
                r.plane(),
                r.subs.iter().map(|s| s.poly.clone()).collect::<Vec<_>>(),
            );
            assert_eq!(before, after);
            assert!(r.is_extendable(orig).unwrap());
            // A large batch (packed-array path) with the bad point: all or nothing.
            let half = pts.len() / 2;
            let mut r2 = CobaRecognizer::new(PlaneKind::Naive, None, 1, 1).unwrap();
            assert!(r2.extend_many(&pts[..half]).unwrap());
            let mut rest: Vec<_> = pts[half..].to_vec();
            rest.push(moved);
            let before2 = (r2.len(), r2.plane());
            if rest.len() > 256 {
                assert!(!r2.extend_many(&rest).unwrap());
                assert_eq!(before2, (r2.len(), r2.plane()));
            }
            rest.pop();
            rest.push(orig);
            assert!(r2.extend_many(&rest).unwrap());
            assert_eq!(r2.len(), pts.len() + 1);
            assert!(plane_holds(&r2.plane().unwrap(), &rest));
            assert!(r.extend(orig).unwrap());
            assert!(plane_holds(&r.plane().unwrap(), &[orig]));
        }
    }

    fn compare_with_brute(rng: &mut Rng, pts: &[[i64; 3]], cases: &mut usize, yes: &mut usize) {
        let mut lo = pts[0];
        let mut hi = pts[0];
        for p in pts {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let side = (0..3).map(|k| hi[k] - lo[k]).max().unwrap();
        let kmax = (2 * side * side).max(1);
        let kind = if rng.next().is_multiple_of(2) {
            PlaneKind::Naive
        } else {
            PlaneKind::Standard
        };
        let (num, den) = [(1u32, 1u32), (3, 2), (2, 1)][(rng.next() % 3) as usize];
        let axis = if rng.next().is_multiple_of(2) {
            Some(Axis::Z)
        } else {
            None
        };
        let want = brute(pts, kind, axis, num as i64, den as i64, kmax);
        let got = is_digital_plane(pts, kind, axis, num, den).unwrap();
        assert_eq!(got.is_some(), want, "{pts:?} {kind:?} {axis:?} {num}/{den}");
        if let Some(pl) = got {
            assert!(plane_holds(&pl, pts));
            let m = pl.normal.iter().map(|c| c.abs()).max().unwrap();
            let base = match kind {
                PlaneKind::Naive => m,
                PlaneKind::Standard => pl.normal.iter().map(|c| c.abs()).sum(),
            };
            assert_eq!(pl.bound, (num as i64 * base + den as i64 - 1) / den as i64);
            if let Some(ax) = axis {
                assert_eq!(pl.normal[ax as usize].abs(), m);
            }
            *yes += 1;
        }
        if (*cases).is_multiple_of(4) {
            let (all, _) = incremental(pts, kind, axis, num, den);
            assert_eq!(
                all, want,
                "incremental {pts:?} {kind:?} {axis:?} {num}/{den}"
            );
        }
        *cases += 1;
    }

    #[test]
    fn brute_force_oracle_small_sets() {
        let mut rng = Rng(11);
        let (mut cases, mut yes) = (0, 0);
        // Random subsets of a 3x3x3 box.
        for _ in 0..7500 {
            let k = rng.range(1, 9) as usize;
            let pts: Vec<[i64; 3]> = (0..k)
                .map(|_| [rng.range(0, 2), rng.range(0, 2), rng.range(0, 2)])
                .collect();
            compare_with_brute(&mut rng, &pts, &mut cases, &mut yes);
        }
        // Perturbed naive planes over boxes of side <= 3.
        for _ in 0..3500 {
            let d = rng.range(2, 4);
            let n = random_normal(&mut rng, 4);
            let mu = rng.range(-8, 8);
            let sk = (rng.next() % 2) as usize;
            let cols = shape(&mut rng, sk, d);
            let mut pts = naive_points(n, mu, &cols, AXES[(rng.next() % 3) as usize]);
            for _ in 0..rng.range(0, 2) {
                let i = (rng.next() as usize) % pts.len();
                let c = (rng.next() % 3) as usize;
                pts[i][c] += rng.range(-1, 1);
            }
            let (lo, hi) = (
                (0..3)
                    .map(|k| pts.iter().map(|p| p[k]).min().unwrap())
                    .collect::<Vec<_>>(),
                (0..3)
                    .map(|k| pts.iter().map(|p| p[k]).max().unwrap())
                    .collect::<Vec<_>>(),
            );
            if (0..3).any(|k| hi[k] - lo[k] > 3) {
                continue;
            }
            compare_with_brute(&mut rng, &pts, &mut cases, &mut yes);
        }
        assert!(cases >= 10_000, "{cases}");
        assert!(yes > cases / 10 && yes < cases * 9 / 10, "{yes} of {cases}");
    }

    #[test]
    fn p9_p12_axis_handling() {
        let col = [[0, 0, 0], [0, 0, 1]];
        assert!(
            is_digital_plane(&col, PlaneKind::Naive, Some(Axis::Z), 1, 1)
                .unwrap()
                .is_none()
        );
        assert!(is_digital_plane(&col, PlaneKind::Naive, None, 1, 1)
            .unwrap()
            .is_some());
        let (all, _) = incremental(&col, PlaneKind::Naive, Some(Axis::Z), 1, 1);
        assert!(!all);
        let f = [[0, 0, -2], [0, 1, -2], [1, 0, -1], [1, 1, 0]];
        assert!(is_digital_plane(&f, PlaneKind::Naive, Some(Axis::Z), 1, 1)
            .unwrap()
            .is_none());
        let pl = is_digital_plane(&f, PlaneKind::Naive, None, 1, 1)
            .unwrap()
            .unwrap();
        assert!(plane_holds(&pl, &f));
        assert_eq!(
            pl.normal[0].abs(),
            pl.normal.iter().map(|c| c.abs()).max().unwrap()
        );
        let (all, r) = incremental(&f, PlaneKind::Naive, None, 1, 1);
        assert!(all);
        assert_eq!(r.dominant_axis(), Some(Axis::X));
        let (all, _) = incremental(&f, PlaneKind::Naive, Some(Axis::Z), 1, 1);
        assert!(!all);
    }

    #[test]
    fn p11_invariances() {
        let mut rng = Rng(13);
        for trial in 0..300 {
            let d = rng.range(2, 7);
            let n = random_normal(&mut rng, 6);
            let mu = rng.range(-10, 10);
            let cols = shape(&mut rng, trial % 3, d);
            let mut pts = naive_points(n, mu, &cols, Axis::Z);
            if trial % 2 == 1 {
                let i = (rng.next() as usize) % pts.len();
                pts[i][2] += rng.range(-1, 1);
            }
            let kind = if trial % 4 < 2 {
                PlaneKind::Naive
            } else {
                PlaneKind::Standard
            };
            let base = is_digital_plane(&pts, kind, Some(Axis::Z), 1, 1)
                .unwrap()
                .is_some();
            let t = [
                rng.range(-1000, 1000),
                rng.range(-1000, 1000),
                rng.range(-1000, 1000),
            ];
            let moved: Vec<_> = pts
                .iter()
                .map(|p| [p[0] + t[0], p[1] + t[1], p[2] + t[2]])
                .collect();
            assert_eq!(
                is_digital_plane(&moved, kind, Some(Axis::Z), 1, 1)
                    .unwrap()
                    .is_some(),
                base
            );
            for sym in 0..8 {
                let tr: Vec<_> = pts
                    .iter()
                    .map(|p| {
                        let (mut x, mut y) = (p[0], p[1]);
                        if sym & 1 != 0 {
                            x = -x;
                        }
                        if sym & 2 != 0 {
                            y = -y;
                        }
                        if sym & 4 != 0 {
                            std::mem::swap(&mut x, &mut y);
                        }
                        [x, y, p[2]]
                    })
                    .collect();
                assert_eq!(
                    is_digital_plane(&tr, kind, Some(Axis::Z), 1, 1)
                        .unwrap()
                        .is_some(),
                    base
                );
            }
            let flip: Vec<_> = pts.iter().map(|p| [p[0], p[1], -p[2]]).collect();
            assert_eq!(
                is_digital_plane(&flip, kind, Some(Axis::Z), 1, 1)
                    .unwrap()
                    .is_some(),
                base
            );
        }
    }

    #[test]
    fn far_coordinates_exact() {
        let mut rng = Rng(17);
        for trial in 0..20 {
            let axis = AXES[trial % 3];
            let d = rng.range(5, 40);
            let n = random_normal(&mut rng, 3 * d);
            let mu = rng.range(-n[2] * d, n[2] * d);
            let cols = shape(&mut rng, 0, d);
            let off = if trial % 2 == 0 {
                (1 << 20) - 50
            } else {
                -(1 << 20)
            };
            let pts: Vec<_> = naive_points(n, mu, &cols, axis)
                .iter()
                .map(|p| [p[0] + off, p[1] - off, p[2] + off])
                .collect();
            let pl = is_digital_plane(&pts, PlaneKind::Naive, Some(axis), 1, 1)
                .unwrap()
                .unwrap();
            assert!(plane_holds(&pl, &pts));
            let (all, r) = incremental(&pts, PlaneKind::Naive, None, 1, 1);
            assert!(all);
            assert!(plane_holds(&r.plane().unwrap(), &pts));
            let mut bad = pts.clone();
            let k = cols
                .iter()
                .position(|&(x, y)| x == d / 2 && y == d / 2)
                .unwrap();
            bad[k][axis as usize] += 2;
            assert!(is_digital_plane(&bad, PlaneKind::Naive, Some(axis), 1, 1)
                .unwrap()
                .is_none());
        }
        // Sparse sets spanning up to 2^21 (coordinates +-2^20): exact answers (checked
        // by the witness); from 2^20 on, the domain needs the 256-bit polygons.
        for span in [1i64 << 18, 1 << 19, (1 << 20) - 1, 1 << 21] {
            for _ in 0..5 {
                let n = random_normal(&mut rng, 1000);
                let cols: Vec<_> = (0..6)
                    .map(|_| {
                        (
                            rng.range(-span / 2, span / 2),
                            rng.range(-span / 2, span / 2),
                        )
                    })
                    .collect();
                let pts = naive_points(n, 7, &cols, Axis::Z);
                let pl = is_digital_plane(&pts, PlaneKind::Naive, Some(Axis::Z), 1, 1)
                    .unwrap()
                    .unwrap();
                assert!(plane_holds(&pl, &pts));
                // A thick plane (3/2) has a finer grid (G grows with den).
                let thick = CobaRecognizer::from_points(&pts, PlaneKind::Naive, None, 3, 2);
                assert!(thick.unwrap().is_some());
                let (all, r) = incremental(&pts, PlaneKind::Naive, Some(Axis::Z), 1, 1);
                assert!(all);
                assert!(plane_holds(&r.plane().unwrap(), &pts));
                let mut bad = pts.clone();
                bad.push([pts[0][0], pts[0][1], pts[0][2] + 1]);
                assert!(
                    is_digital_plane(&bad, PlaneKind::Naive, Some(Axis::Z), 1, 1)
                        .unwrap()
                        .is_none()
                );
            }
        }
        // Beyond the exact range: an error or a correct answer, never a wrong one.
        for span in [1i64 << 24, 1 << 32, 1 << 40] {
            let n = random_normal(&mut rng, 1000);
            let cols: Vec<_> = (0..6)
                .map(|_| {
                    (
                        rng.range(-span / 2, span / 2),
                        rng.range(-span / 2, span / 2),
                    )
                })
                .collect();
            let pts = naive_points(n, 7, &cols, Axis::Z);
            match is_digital_plane(&pts, PlaneKind::Naive, Some(Axis::Z), 1, 1) {
                Ok(Some(pl)) => assert!(plane_holds(&pl, &pts)),
                Ok(None) => panic!("wrong answer at span {span}"),
                Err(e) => assert!(matches!(e, CoreError::Overflow(_))),
            }
        }
    }

    #[test]
    fn degenerate_sets() {
        for kind in [PlaneKind::Naive, PlaneKind::Standard] {
            for axis in [None, Some(Axis::Z), Some(Axis::X)] {
                let one = [[5, -7, 1 << 30]];
                let pl = is_digital_plane(&one, kind, axis, 1, 1).unwrap().unwrap();
                assert!(plane_holds(&pl, &one));
                let rep = [[1, 2, 3], [1, 2, 3], [1, 2, 3]];
                let pl = is_digital_plane(&rep, kind, axis, 1, 1).unwrap().unwrap();
                assert!(plane_holds(&pl, &rep));
                let (all, r) = incremental(&rep, kind, axis, 1, 1);
                assert!(all);
                assert_eq!(r.len(), 3);
                let line: Vec<_> = (0..50).map(|i| [3 * i, -2 * i, i]).collect();
                let pl = is_digital_plane(&line, kind, axis, 1, 1).unwrap().unwrap();
                assert!(plane_holds(&pl, &line));
                let (all, r) = incremental(&line, kind, axis, 1, 1);
                assert!(all);
                assert!(plane_holds(&r.plane().unwrap(), &line));
            }
        }
        let e = CobaRecognizer::new(PlaneKind::Naive, None, 1, 2);
        assert!(matches!(e, Err(CoreError::InvalidInput(_))));
        let r = CobaRecognizer::new(PlaneKind::Naive, None, 1, 1).unwrap();
        assert!(r.is_empty() && r.plane().is_none());
    }

    fn prop9(a1: f64) -> usize {
        let l = (9.0f64 / 5.0).ln();
        ((a1.ln() / l + 2f64.ln() / l).floor() as usize) + 3
    }

    #[test]
    fn f7_iteration_bounds() {
        let full: Vec<usize> = [200f64, 300., 500., 1000.]
            .iter()
            .map(|d| prop9(16.0 * d.powi(6)))
            .collect();
        let red: Vec<usize> = [200f64, 300., 500., 1000.]
            .iter()
            .map(|d| prop9(16.0 * d.powi(4)))
            .collect();
        assert_eq!(full, vec![62, 67, 72, 79]);
        assert_eq!(red, vec![44, 47, 51, 55]);
        let mut rng = Rng(19);
        for (i, &d) in [200i64, 300, 500, 1000].iter().enumerate() {
            for _ in 0..2 {
                // |a| + |b| <= c keeps the z extent below D.
                let n = loop {
                    let n = random_normal(&mut rng, 3 * d);
                    if n[0].abs() + n[1].abs() <= n[2] {
                        break n;
                    }
                };
                let mu = rng.range(0, n[2]);
                let cols = shape(&mut rng, 0, d);
                let mut pts = naive_points(n, mu, &cols, Axis::Z);
                let r = CobaRecognizer::from_points(&pts, PlaneKind::Naive, Some(Axis::Z), 1, 1)
                    .unwrap()
                    .unwrap();
                assert!(
                    r.iterations() <= red[i],
                    "batch {} > {}",
                    r.iterations(),
                    red[i]
                );
                rng.shuffle(&mut pts);
                let (all, r) = incremental(&pts, PlaneKind::Naive, Some(Axis::Z), 1, 1);
                assert!(all);
                // The incremental grid uses D rounded up to a power of two.
                let dd = (d as u64).next_power_of_two() as f64;
                assert!(
                    r.iterations() <= prop9(16.0 * dd.powi(6)),
                    "incremental {}",
                    r.iterations()
                );
            }
        }
    }
}
