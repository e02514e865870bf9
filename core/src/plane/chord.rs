//! Chord-based exact digital-plane recogniser ([`ChordRecognizer`]).
//!
//! **Principle** (Gérard, Debled-Rennesson, Zimmermann, "An elementary digital plane
//! recognition algorithm", DAM 2005; Charrier 2009 §3.3, Alg. 12): for a normal `N`, the
//! thickness of `S` is `ep(N) = max_{p,q in S} N.(p - q)`, the support function of the
//! *chord set* `S - S` in direction `N`, and the chord `p_max(N) - p_min(N)` attains it
//! (one pass over `S`). `S` is a piece of a digital plane of thickness `t * base` iff
//! `min ep(N) < t` over the normals normalised by `base(N) = 1`.
//!
//! **What is implemented (honest note).** GDRZ05 walk from triangle to triangle of chords
//! pierced by the vertical axis. This module keeps their chord oracle and their criterion,
//! but replaces the triangle walk by an exact *cutting-plane* loop on the same linear
//! programme: minimise `h` subject to `N.c <= h` for every chord `c` found so far, plus the
//! linear constraints that say which axis dominates (naive) or which orthant `N` is in
//! (standard), and `base(N) = 1`. The small LP (a handful of chords) is solved exactly by
//! enumerating its vertices in `i128`; its optimum `(N, h)` is a lower bound of the true
//! minimum thickness. One pass over `S` then gives `ep(N)` and the chord attaining it: if
//! `ep(N) = h`, `N` is optimal; otherwise the chord is added (it cuts off the current
//! vertex) and the loop repeats. The walk of GDRZ05 is the special case that keeps exactly
//! the three chords of the current triangle; keeping more chords, plus the domain
//! constraints, removes their degenerate cases (the axis through an edge, and the
//! `|N_x|, |N_y| <= |N_z|` box that the naive kind needs, cf. fixture P12). The method is
//! fully independent of COBA (no discretised search domain, no centroid cuts).
//!
//! **Domains.** Naive, dominant axis `k`: `N_k = 1`, `|N_j| <= N_k`. Standard: one domain
//! per orthant `s` (up to the global sign), `s.N = 1`, `s_i N_i >= 0`, plus `|N_j| <= |N_k|`
//! when the axis is given. Axis `None` tries every domain of the kind (3 for naive, 4 for
//! standard). A domain found infeasible is never tried again (adding points only raises the
//! minimum thickness).
//!
//! **Incremental use.** The recogniser stores every point. `extend` first tests the new
//! point against the current certificate in O(1); only when that fails does it re-run the
//! cutting-plane loop over all points (warm-started with the chords of the previous run), at
//! O(n) per LP iteration. On a rejection every piece of state is left untouched.
//!
//! **Exactness.** All arithmetic is checked integer arithmetic on coordinates relative to
//! the first point. Exact (never an `Overflow`) while the extent of the set is at most `2^20`
//! in every coordinate; beyond that an operation may report [`CoreError::Overflow`]; an
//! extent above `2^30` is refused with `Overflow`. Coordinates themselves may be anywhere in
//! `i64` as long as the differences fit.

use crate::error::{CoreError, CoreResult};
use crate::plane::{Axis, DigitalPlane, PlaneKind, PlaneRecognizer, StateMemory};

const OV: &str = "chord recogniser";
/// Largest extent (coordinate difference to the first point) accepted.
const MAX_EXTENT: i64 = 1 << 30;
/// Chords kept in the small LP before non-tight ones are pruned.
const MAX_WORK: usize = 12;
/// After this many LP iterations in one solve, stop pruning (guards against cycling).
const PRUNE_LIMIT: usize = 200;

crate::exact::checked_i128!(, OV);
use crate::exact::gcd;

/// One search domain of normals: `g . N = 1` (so `base(N) = g . N` on it) and `r . N >= 0`
/// for every row `r` of `cons`.
#[derive(Debug, Clone)]
struct Domain {
    g: [i64; 3],
    cons: Vec<[i64; 3]>,
    /// An interior normal (up to scale), to get the first chord.
    start: [i64; 3],
    /// Chords of the current small LP (warm start between solves).
    work: Vec<[i64; 3]>,
    dead: bool,
}

/// The current certificate: primitive integer normal `n` in domain `dom`, with
/// `lo <= n . (p - origin) <= hi` over the points and `base = g . n`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Cert {
    dom: usize,
    n: [i128; 3],
    lo: i128,
    hi: i128,
    base: i128,
}

/// Exact chord-based recogniser of naive, standard and thick digital planes; see the
/// module documentation for the method, complexity and exactness range.
#[derive(Debug, Clone)]
pub struct ChordRecognizer {
    kind: PlaneKind,
    axis: Option<Axis>,
    num: u32,
    den: u32,
    origin: [i64; 3],
    /// Points relative to `origin`.
    points: Vec<[i64; 3]>,
    domains: Vec<Domain>,
    cert: Option<Cert>,
}

fn unit(k: usize) -> [i64; 3] {
    let mut e = [0; 3];
    e[k] = 1;
    e
}

impl ChordRecognizer {
    /// A recogniser of planes of `kind` with thickness `num / den` times the base thickness
    /// (`num / den >= 1`; `(1, 1)` is the plain naive or standard plane). `axis`: the
    /// dominant axis of the normal if known (`None`: any).
    ///
    /// `InvalidInput` if `den = 0` or `num < den`.
    pub fn new(kind: PlaneKind, axis: Option<Axis>, num: u32, den: u32) -> CoreResult<Self> {
        super::check_thickness("chords recogniser", num, den)?;
        let axes: Vec<usize> = match axis {
            Some(a) => vec![a as usize],
            None => vec![0, 1, 2],
        };
        let mut domains = Vec::new();
        match kind {
            PlaneKind::Naive => {
                for &k in &axes {
                    let mut cons = Vec::new();
                    for j in (0..3).filter(|&j| j != k) {
                        for s in [1, -1] {
                            let mut r = unit(k);
                            r[j] = s;
                            cons.push(r);
                        }
                    }
                    domains.push(Domain {
                        g: unit(k),
                        cons,
                        start: unit(k),
                        work: Vec::new(),
                        dead: false,
                    });
                }
            }
            PlaneKind::Standard => {
                for s1 in [1i64, -1] {
                    for s2 in [1i64, -1] {
                        let s = [1, s1, s2];
                        let mut cons: Vec<[i64; 3]> = (0..3)
                            .map(|i| {
                                let mut r = [0; 3];
                                r[i] = s[i];
                                r
                            })
                            .collect();
                        let mut start = s;
                        if let Some(a) = axis {
                            let k = a as usize;
                            for j in (0..3).filter(|&j| j != k) {
                                let mut r = [0; 3];
                                r[k] = s[k];
                                r[j] = -s[j];
                                cons.push(r);
                            }
                            start[k] *= 2;
                        }
                        domains.push(Domain {
                            g: s,
                            cons,
                            start,
                            work: Vec::new(),
                            dead: false,
                        });
                    }
                }
            }
        }
        Ok(ChordRecognizer {
            kind,
            axis,
            num,
            den,
            origin: [0; 3],
            points: Vec::new(),
            domains,
            cert: None,
        })
    }

    /// The kind of plane recognised.
    pub fn kind(&self) -> PlaneKind {
        self.kind
    }

    /// The dominant axis imposed on the normal, if any.
    pub fn axis(&self) -> Option<Axis> {
        self.axis
    }

    /// The thickness factor `(num, den)`.
    pub fn thickness(&self) -> (u32, u32) {
        (self.num, self.den)
    }

    /// The points added so far (in insertion order, repeated points included).
    pub fn points(&self) -> Vec<[i64; 3]> {
        self.points
            .iter()
            .map(|r| {
                [
                    r[0] + self.origin[0],
                    r[1] + self.origin[1],
                    r[2] + self.origin[2],
                ]
            })
            .collect()
    }

    fn relative(&self, p: [i64; 3], origin: [i64; 3]) -> CoreResult<[i64; 3]> {
        let mut r = [0i64; 3];
        for k in 0..3 {
            let d = p[k].checked_sub(origin[k]).ok_or(CoreError::Overflow(OV))?;
            if d.abs() > MAX_EXTENT {
                return Err(CoreError::Overflow(OV));
            }
            r[k] = d;
        }
        Ok(r)
    }

    /// Whether the thickness `ep` (in the units of the normal) is `< t * base`.
    fn thin_enough(&self, ep: i128, base: i128) -> CoreResult<bool> {
        Ok(mul(ep, self.den as i128)? < mul(base, self.num as i128)?)
    }

    /// Try the certificate on extra points: the new `(lo, hi)` if all fit.
    fn cert_accepts(&self, extra: &[[i64; 3]]) -> CoreResult<Option<(i128, i128)>> {
        let Some(c) = self.cert else { return Ok(None) };
        let (mut lo, mut hi) = (c.lo, c.hi);
        for r in extra {
            let v = dot(&c.n, r);
            lo = lo.min(v);
            hi = hi.max(v);
        }
        if self.thin_enough(hi - lo, c.base)? {
            Ok(Some((lo, hi)))
        } else {
            Ok(None)
        }
    }

    /// Full solve over the stored points plus `extra` (relative coordinates) on copies of
    /// the domains. Returns the new domains and certificate, or `None` if not a plane.
    fn solve(&self, extra: &[[i64; 3]]) -> CoreResult<Option<(Vec<Domain>, Cert)>> {
        let mut domains = self.domains.clone();
        let order: Vec<usize> = {
            // the domain of the current certificate first
            let mut o: Vec<usize> = (0..domains.len()).collect();
            if let Some(c) = self.cert {
                o.retain(|&i| i != c.dom);
                o.insert(0, c.dom);
            }
            o
        };
        for i in order {
            if domains[i].dead {
                continue;
            }
            match self.solve_domain(&mut domains[i], extra)? {
                Some((n, lo, hi)) => {
                    let g = domains[i].g;
                    let base = g[0] as i128 * n[0] + g[1] as i128 * n[1] + g[2] as i128 * n[2];
                    let cert = Cert {
                        dom: i,
                        n,
                        lo,
                        hi,
                        base,
                    };
                    return Ok(Some((domains, cert)));
                }
                None => domains[i].dead = true,
            }
        }
        Ok(None)
    }

    /// The cutting-plane loop on one domain. Returns the primitive optimal normal with its
    /// range, or `None` if the minimum thickness is `>= t`.
    fn solve_domain(
        &self,
        dom: &mut Domain,
        extra: &[[i64; 3]],
    ) -> CoreResult<Option<([i128; 3], i128, i128)>> {
        let pts = || self.points.iter().chain(extra.iter());
        if dom.work.is_empty() {
            let n = dom.start.map(|x| x as i128);
            let (lo, hi, pmin, pmax) = extremes(&n, pts())?;
            let _ = (lo, hi);
            dom.work
                .push([pmax[0] - pmin[0], pmax[1] - pmin[1], pmax[2] - pmin[2]]);
        }
        let mut iters = 0usize;
        loop {
            iters += 1;
            let Some((x, tight)) = small_lp(dom)? else {
                return Err(CoreError::Internal("chord LP without a vertex".into()));
            };
            let xn = [x[0], x[1], x[2]];
            let lambda = dot_i64(&dom.g, &xn)?; // > 0
                                                // lower bound h = x[3] / lambda >= t  ->  infeasible
            if mul(x[3], self.den as i128)? >= mul(lambda, self.num as i128)? {
                return Ok(None);
            }
            let (lo, hi, pmin, pmax) = extremes(&xn, pts())?;
            let ep = hi - lo;
            if ep <= x[3] {
                // optimal: ep(N) equals the LP lower bound
                if !self.thin_enough(ep, lambda)? {
                    return Ok(None);
                }
                // keep only the tight chords for the next warm start
                let mut keep: Vec<[i64; 3]> = dom
                    .work
                    .iter()
                    .zip(&tight)
                    .filter(|(_, &t)| t)
                    .map(|(c, _)| *c)
                    .collect();
                if keep.is_empty() {
                    keep = dom.work.clone();
                }
                dom.work = keep;
                let g = gcd(gcd(xn[0], xn[1]), xn[2]).max(1);
                let n = [xn[0] / g, xn[1] / g, xn[2] / g];
                return Ok(Some((n, lo / g, hi / g)));
            }
            let chord = [pmax[0] - pmin[0], pmax[1] - pmin[1], pmax[2] - pmin[2]];
            if dom.work.len() >= MAX_WORK && iters < PRUNE_LIMIT {
                // drop chords that are not tight at the current vertex, keeping the newest
                let newest = dom.work.len() - 1;
                let mut kept = Vec::with_capacity(MAX_WORK);
                for (i, c) in dom.work.iter().enumerate() {
                    if tight[i] || i + 4 > newest {
                        kept.push(*c);
                    }
                }
                dom.work = kept;
            }
            dom.work.push(chord);
        }
    }
}

#[inline]
fn dot(n: &[i128; 3], r: &[i64; 3]) -> i128 {
    // |n| < 2^66 and |r| <= 2^30: no overflow possible
    n[0] * r[0] as i128 + n[1] * r[1] as i128 + n[2] * r[2] as i128
}

fn dot_i64(g: &[i64; 3], x: &[i128; 3]) -> CoreResult<i128> {
    add(
        add(mul(g[0] as i128, x[0])?, mul(g[1] as i128, x[1])?)?,
        mul(g[2] as i128, x[2])?,
    )
}

/// `(min, max, argmin point, argmax point)` of `n . r` over the points.
fn extremes<'a>(
    n: &[i128; 3],
    pts: impl Iterator<Item = &'a [i64; 3]>,
) -> CoreResult<(i128, i128, [i64; 3], [i64; 3])> {
    if n.iter().any(|x| x.unsigned_abs() >= 1u128 << 66) {
        return Err(CoreError::Overflow(OV));
    }
    let mut lo = i128::MAX;
    let mut hi = i128::MIN;
    let mut pmin = [0; 3];
    let mut pmax = [0; 3];
    for r in pts {
        let v = dot(n, r);
        if v < lo {
            lo = v;
            pmin = *r;
        }
        if v > hi {
            hi = v;
            pmax = *r;
        }
    }
    if lo > hi {
        return Err(CoreError::Internal("chord recogniser: no points".into()));
    }
    Ok((lo, hi, pmin, pmax))
}

fn det3(a: [i128; 3], b: [i128; 3], c: [i128; 3]) -> CoreResult<i128> {
    let m0 = sub(mul(b[1], c[2])?, mul(b[2], c[1])?)?;
    let m1 = sub(mul(b[0], c[2])?, mul(b[2], c[0])?)?;
    let m2 = sub(mul(b[0], c[1])?, mul(b[1], c[0])?)?;
    add(sub(mul(a[0], m0)?, mul(a[1], m1)?)?, mul(a[2], m2)?)
}

/// Solve the small LP of a domain exactly: minimise `h` subject to `c . N - h <= 0`
/// (chords), `r . N >= 0` (domain rows) and `g . N = 1`, by enumerating the vertices (three
/// active rows). Returns the optimal vertex as an integer vector `(X_N, X_h)` with
/// `g . X_N > 0` (so `N = X_N / (g . X_N)`, `h = X_h / (g . X_N)`) and the chords tight at it.
/// Ties keep the first vertex found.
fn small_lp(dom: &Domain) -> CoreResult<Option<([i128; 4], Vec<bool>)>> {
    // rows as 4-vectors (N0, N1, N2, h)
    let mut rows: Vec<[i128; 4]> = Vec::with_capacity(dom.work.len() + dom.cons.len());
    for c in &dom.work {
        rows.push([c[0] as i128, c[1] as i128, c[2] as i128, -1]);
    }
    let nw = dom.work.len();
    for r in &dom.cons {
        rows.push([r[0] as i128, r[1] as i128, r[2] as i128, 0]);
    }
    let m = rows.len();
    let g = dom.g;
    let mut best: Option<([i128; 4], i128)> = None; // (X, lambda)
    for i in 0..m {
        for j in i + 1..m {
            for k in j + 1..m {
                let (a, b, c) = (rows[i], rows[j], rows[k]);
                // generalised cross product: X_q = (-1)^q det(rows without column q)
                let col = |v: [i128; 4], q: usize| -> [i128; 3] {
                    let mut o = [0i128; 3];
                    let mut t = 0;
                    for (s, &x) in v.iter().enumerate() {
                        if s != q {
                            o[t] = x;
                            t += 1;
                        }
                    }
                    o
                };
                let mut x = [0i128; 4];
                for (q, xq) in x.iter_mut().enumerate() {
                    let d = det3(col(a, q), col(b, q), col(c, q))?;
                    *xq = if q % 2 == 0 { d } else { -d };
                }
                let mut lambda = dot_i64(&g, &[x[0], x[1], x[2]])?;
                if lambda == 0 {
                    continue;
                }
                if lambda < 0 {
                    for v in x.iter_mut() {
                        *v = -*v;
                    }
                    lambda = -lambda;
                }
                // feasibility
                let mut ok = true;
                for (t, r) in rows.iter().enumerate() {
                    let s = add(
                        add(mul(r[0], x[0])?, mul(r[1], x[1])?)?,
                        add(mul(r[2], x[2])?, mul(r[3], x[3])?)?,
                    )?;
                    if (t < nw && s > 0) || (t >= nw && s < 0) {
                        ok = false;
                        break;
                    }
                }
                if !ok {
                    continue;
                }
                let better = match best {
                    None => true,
                    Some((bx, bl)) => mul(x[3], bl)? < mul(bx[3], lambda)?,
                };
                if better {
                    // reduce by the gcd to keep the numbers small
                    let gg = x.iter().fold(0i128, |acc, &v| gcd(acc, v)).max(1);
                    let xr = x.map(|v| v / gg);
                    best = Some((xr, lambda / gg));
                }
            }
        }
    }
    let Some((x, _)) = best else { return Ok(None) };
    let mut tight = Vec::with_capacity(nw);
    for r in rows.iter().take(nw) {
        let s = add(
            add(mul(r[0], x[0])?, mul(r[1], x[1])?)?,
            add(mul(r[2], x[2])?, mul(r[3], x[3])?)?,
        )?;
        tight.push(s == 0);
    }
    Ok(Some((x, tight)))
}

impl PlaneRecognizer for ChordRecognizer {
    /// O(1) when the current certificate already holds `p`; otherwise O(n) per iteration of
    /// the cutting-plane loop (a few to a few tens of iterations).
    fn extend(&mut self, p: [i64; 3]) -> CoreResult<bool> {
        self.extend_many(&[p])
    }

    /// All or nothing; one solve for the whole batch when the certificate does not hold it.
    fn extend_many(&mut self, points: &[[i64; 3]]) -> CoreResult<bool> {
        if points.is_empty() {
            return Ok(true);
        }
        let origin = if self.points.is_empty() {
            points[0]
        } else {
            self.origin
        };
        let rel: Vec<[i64; 3]> = points
            .iter()
            .map(|&p| self.relative(p, origin))
            .collect::<CoreResult<_>>()?;
        if !self.points.is_empty() {
            if let Some((lo, hi)) = self.cert_accepts(&rel)? {
                let c = self.cert.as_mut().expect("certificate");
                c.lo = lo;
                c.hi = hi;
                self.points.extend_from_slice(&rel);
                return Ok(true);
            }
        }
        let saved_origin = self.origin;
        self.origin = origin;
        match self.solve(&rel) {
            Ok(Some((domains, cert))) => {
                self.domains = domains;
                self.cert = Some(cert);
                self.points.extend_from_slice(&rel);
                Ok(true)
            }
            Ok(None) => {
                self.origin = saved_origin;
                Ok(false)
            }
            Err(e) => {
                self.origin = saved_origin;
                Err(e)
            }
        }
    }

    fn is_extendable(&self, p: [i64; 3]) -> CoreResult<bool> {
        if self.points.is_empty() {
            // one point is always a plane piece (t >= 1)
            return Ok(true);
        }
        let r = self.relative(p, self.origin)?;
        if self.cert_accepts(&[r])?.is_some() {
            return Ok(true);
        }
        Ok(self.solve(&[r])?.is_some())
    }

    /// The certificate: primitive normal `n`, `mu = -min n.p`, `bound = ceil(t * base(n))`.
    /// `None` while empty, or if `mu` does not fit `i64`.
    fn plane(&self) -> Option<DigitalPlane> {
        let c = self.cert?;
        if self.points.is_empty() {
            return None;
        }
        let mut shift = 0i128;
        for k in 0..3 {
            shift = shift.checked_add(c.n[k].checked_mul(self.origin[k] as i128)?)?;
        }
        let mu = c.lo.checked_add(shift)?.checked_neg()?;
        let bound =
            (c.base.checked_mul(self.num as i128)? + self.den as i128 - 1) / self.den as i128;
        Some(DigitalPlane {
            normal: [
                i64::try_from(c.n[0]).ok()?,
                i64::try_from(c.n[1]).ok()?,
                i64::try_from(c.n[2]).ok()?,
            ],
            mu: i64::try_from(mu).ok()?,
            bound: i64::try_from(bound).ok()?,
        })
    }

    fn len(&self) -> usize {
        self.points.len()
    }

    fn memory(&self) -> StateMemory {
        use std::mem::size_of;
        let domains: usize = self
            .domains
            .iter()
            .map(|d| {
                size_of::<Domain>()
                    + (d.cons.capacity() + d.work.capacity()) * size_of::<[i64; 3]>()
            })
            .sum();
        StateMemory {
            domain: size_of::<Self>() + domains,
            points: self.points.capacity() * size_of::<[i64; 3]>(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::testing::Rng;

    const AXES: [Axis; 3] = [Axis::X, Axis::Y, Axis::Z];

    fn base(kind: PlaneKind, n: [i64; 3]) -> i64 {
        match kind {
            PlaneKind::Naive => n.iter().map(|x| x.abs()).max().unwrap(),
            PlaneKind::Standard => n.iter().map(|x| x.abs()).sum(),
        }
    }

    fn bound(kind: PlaneKind, n: [i64; 3], num: u32, den: u32) -> i64 {
        (base(kind, n) * num as i64 + den as i64 - 1) / den as i64
    }

    /// All points of the plane `0 <= n.p + mu < bound` over a `d x d` grid of the two
    /// non-dominant coordinates (`n[k]` dominant).
    fn plane_points(
        n: [i64; 3],
        mu: i64,
        bnd: i64,
        k: usize,
        d: i64,
        off: [i64; 3],
    ) -> Vec<[i64; 3]> {
        let (i, j) = ((k + 1) % 3, (k + 2) % 3);
        let nk = n[k];
        let mut out = Vec::new();
        for u in 0..d {
            for v in 0..d {
                let mut p = [0i64; 3];
                p[i] = u + off[i];
                p[j] = v + off[j];
                // smallest value >= 0 : n_k w + s in [0, bnd)
                let s = n[i] * p[i] + n[j] * p[j] + mu;
                // w with n_k w + s >= 0 minimal value
                let w0 = if nk > 0 {
                    (-s).div_euclid(nk) + if (-s).rem_euclid(nk) != 0 { 1 } else { 0 }
                } else {
                    let a = -nk;
                    // -a w + s >= 0 <=> w <= s / a ; the smallest value is at the largest w
                    s.div_euclid(a)
                };
                let step = if nk > 0 { 1 } else { -1 };
                let mut w = w0;
                loop {
                    let val = nk * w + s;
                    if !(0..bnd).contains(&val) {
                        break;
                    }
                    p[k] = w;
                    out.push(p);
                    w += step;
                }
            }
        }
        out
    }

    fn random_normal(rng: &mut Rng, k: usize, m: i64) -> [i64; 3] {
        loop {
            let mut n = [0i64; 3];
            n[k] = rng.range(1, m) * if rng.range(0, 1) == 0 { 1 } else { -1 };
            for j in (0..3).filter(|&j| j != k) {
                n[j] = rng.range(-n[k].abs(), n[k].abs());
            }
            let g = gcd(gcd(n[0] as i128, n[1] as i128), n[2] as i128);
            if g == 1 {
                return n;
            }
        }
    }

    fn check_cert(r: &ChordRecognizer, pts: &[[i64; 3]]) {
        let pl = r.plane().expect("plane");
        let g = gcd(
            gcd(pl.normal[0] as i128, pl.normal[1] as i128),
            pl.normal[2] as i128,
        );
        assert_eq!(g, 1, "{pl:?}");
        let (num, den) = r.thickness();
        assert_eq!(pl.bound, bound(r.kind(), pl.normal, num, den), "{pl:?}");
        if let Some(a) = r.axis() {
            let k = a as usize;
            assert!(
                pl.normal.iter().all(|x| x.abs() <= pl.normal[k].abs()),
                "{pl:?} axis {a:?}"
            );
        }
        for &p in pts {
            assert_eq!(pl.contains(p), Some(true), "{pl:?} {p:?}");
        }
    }

    #[test]
    fn random_planes_accepted_and_outliers_rejected() {
        let mut rng = Rng(42);
        for trial in 0..600 {
            let kind = if trial % 2 == 0 {
                PlaneKind::Naive
            } else {
                PlaneKind::Standard
            };
            let k = rng.range(0, 2) as usize;
            let (num, den) = [(1, 1), (3, 2), (2, 1)][rng.range(0, 2) as usize];
            let n = random_normal(&mut rng, k, 25);
            let bnd = bound(kind, n, num, den);
            let mu = rng.range(-100, 100);
            let off = [rng.range(-50, 50), rng.range(-50, 50), rng.range(-50, 50)];
            let d = rng.range(4, 12);
            let mut pts = plane_points(n, mu, bnd, k, d, off);
            rng.shuffle(&mut pts);
            for axis in [Some(AXES[k]), None] {
                // batch
                let mut r = ChordRecognizer::new(kind, axis, num, den).unwrap();
                assert!(
                    r.extend_many(&pts).unwrap(),
                    "batch {kind:?} {n:?} {mu} {num}/{den}"
                );
                check_cert(&r, &pts);
                // incremental
                let mut r = ChordRecognizer::new(kind, axis, num, den).unwrap();
                for &p in &pts {
                    assert!(r.is_extendable(p).unwrap());
                    assert!(
                        r.extend(p).unwrap(),
                        "incr {kind:?} {n:?} {mu} {num}/{den} at {p:?}"
                    );
                }
                check_cert(&r, &pts);
                assert_eq!(r.len(), pts.len());
            }
            // move one interior point by +-2 along the dominant axis, out of the plane
            if d >= 6 && (num, den) == (1, 1) {
                let (i, j) = ((k + 1) % 3, (k + 2) % 3);
                let idx = pts
                    .iter()
                    .position(|p| {
                        (p[i] - off[i] - d / 2).abs() <= 1 && (p[j] - off[j] - d / 2).abs() <= 1
                    })
                    .unwrap();
                let p = pts[idx];
                let val = n[0] * p[0] + n[1] * p[1] + n[2] * p[2] + mu;
                let up = val + 2 * n[k].abs() >= bnd; // moving away from the plane upwards leaves it
                let mut q = p;
                q[k] += if up == (n[k] > 0) { 2 } else { -2 };
                let qv = n[0] * q[0] + n[1] * q[1] + n[2] * q[2] + mu;
                assert!(!(0..bnd).contains(&qv));
                let rest: Vec<[i64; 3]> = pts
                    .iter()
                    .enumerate()
                    .filter(|&(t, _)| t != idx)
                    .map(|(_, p)| *p)
                    .collect();
                for axis in [Some(AXES[k]), None] {
                    let mut r = ChordRecognizer::new(kind, axis, num, den).unwrap();
                    assert!(r.extend_many(&rest).unwrap());
                    let before = (
                        r.plane(),
                        r.len(),
                        r.cert,
                        r.domains
                            .iter()
                            .map(|d| (d.dead, d.work.clone()))
                            .collect::<Vec<_>>(),
                    );
                    assert!(
                        !r.is_extendable(q).unwrap(),
                        "{kind:?} {n:?} moved {p:?} -> {q:?}"
                    );
                    assert!(!r.extend(q).unwrap(), "{kind:?} {n:?} moved {p:?} -> {q:?}");
                    let mut batch = vec![q, p];
                    rng.shuffle(&mut batch);
                    assert!(!r.extend_many(&batch).unwrap());
                    let after = (
                        r.plane(),
                        r.len(),
                        r.cert,
                        r.domains
                            .iter()
                            .map(|d| (d.dead, d.work.clone()))
                            .collect::<Vec<_>>(),
                    );
                    assert_eq!(before, after, "state changed on failure");
                    assert!(r.extend(p).unwrap());
                    check_cert(&r, &pts);
                }
            }
        }
    }

    /// Brute force: some integer normal with max component <= m of the right kind/axis and a
    /// `mu` such that all points fit.
    fn oracle(
        kind: PlaneKind,
        axis: Option<Axis>,
        num: u32,
        den: u32,
        pts: &[[i64; 3]],
        normals: &[[i64; 3]],
    ) -> bool {
        let _ = axis;
        for &n in normals {
            let bnd = bound(kind, n, num, den);
            let mut lo = i64::MAX;
            let mut hi = i64::MIN;
            for p in pts {
                let v = n[0] * p[0] + n[1] * p[1] + n[2] * p[2];
                lo = lo.min(v);
                hi = hi.max(v);
            }
            if hi - lo < bnd {
                return true;
            }
        }
        false
    }

    fn normals(axis: Option<Axis>, m: i64) -> Vec<[i64; 3]> {
        let mut out = Vec::new();
        for a in -m..=m {
            for b in -m..=m {
                for c in -m..=m {
                    let n = [a, b, c];
                    let first = n.iter().find(|&&x| x != 0);
                    if first.is_none_or(|&f| f < 0) {
                        continue;
                    }
                    if gcd(gcd(a as i128, b as i128), c as i128) != 1 {
                        continue;
                    }
                    if let Some(ax) = axis {
                        let k = ax as usize;
                        if n.iter().any(|x| x.abs() > n[k].abs()) {
                            continue;
                        }
                    }
                    out.push(n);
                }
            }
        }
        // small normals first (faster positive answers)
        out.sort_by_key(|n| n.iter().map(|x| x.abs()).sum::<i64>());
        out
    }

    #[test]
    fn brute_force_oracle_small_sets() {
        let d = 3i64;
        let m = 2 * d * d;
        let lists: Vec<(Option<Axis>, Vec<[i64; 3]>)> = [None, Some(Axis::Z), Some(Axis::X)]
            .into_iter()
            .map(|a| (a, normals(a, m)))
            .collect();
        let mut rng = Rng(9);
        let mut counts = [0usize; 2];
        for trial in 0..12000 {
            let kind = if trial % 2 == 0 {
                PlaneKind::Naive
            } else {
                PlaneKind::Standard
            };
            let (num, den) = [(1, 1), (3, 2), (2, 1)][trial / 2 % 3];
            let (axis, list) = &lists[trial / 6 % 3];
            let npts = rng.range(2, 8) as usize;
            let pts: Vec<[i64; 3]> = if rng.range(0, 2) == 0 {
                (0..npts)
                    .map(|_| {
                        [
                            rng.range(0, d - 1),
                            rng.range(0, d - 1),
                            rng.range(0, d - 1),
                        ]
                    })
                    .collect()
            } else {
                // near a random plane, one coordinate perturbed
                let k = rng.range(0, 2) as usize;
                let n = random_normal(&mut rng, k, 3);
                let all = plane_points(n, rng.range(-3, 3), bound(kind, n, num, den), k, d, [0; 3]);
                let mut v: Vec<[i64; 3]> = (0..npts)
                    .map(|_| all[rng.range(0, all.len() as i64 - 1) as usize])
                    .collect();
                if rng.range(0, 1) == 0 {
                    let t = rng.range(0, npts as i64 - 1) as usize;
                    v[t][rng.range(0, 2) as usize] += rng.range(-1, 1);
                }
                v
            };
            let expect = oracle(kind, *axis, num, den, &pts, list);
            let mut r = ChordRecognizer::new(kind, *axis, num, den).unwrap();
            let got = r.extend_many(&pts).unwrap();
            assert_eq!(got, expect, "{kind:?} {axis:?} {num}/{den} {pts:?}");
            let mut r2 = ChordRecognizer::new(kind, *axis, num, den).unwrap();
            let mut inc = true;
            for &p in &pts {
                if !r2.extend(p).unwrap() {
                    inc = false;
                    break;
                }
            }
            assert_eq!(
                inc, expect,
                "incremental {kind:?} {axis:?} {num}/{den} {pts:?}"
            );
            if got {
                check_cert(&r, &pts);
            }
            counts[got as usize] += 1;
        }
        assert!(counts[0] > 1000 && counts[1] > 1000, "{counts:?}");
    }

    #[test]
    fn p12_fixture() {
        let s = [[0, 0, -2], [0, 1, -2], [1, 0, -1], [1, 1, 0]];
        let mut r = ChordRecognizer::new(PlaneKind::Naive, Some(Axis::Z), 1, 1).unwrap();
        assert!(!r.extend_many(&s).unwrap());
        let mut r = ChordRecognizer::new(PlaneKind::Naive, None, 1, 1).unwrap();
        assert!(r.extend_many(&s).unwrap());
        check_cert(&r, &s);
        let pl = r.plane().unwrap();
        let k = (0..3).max_by_key(|&k| pl.normal[k].abs()).unwrap();
        assert_eq!(k, 0, "x-major: {pl:?}");
        let mut r = ChordRecognizer::new(PlaneKind::Naive, Some(Axis::X), 1, 1).unwrap();
        assert!(r.extend_many(&s).unwrap());
        // incrementally, z-major: the first three are fine, the fourth is refused
        let mut r = ChordRecognizer::new(PlaneKind::Naive, Some(Axis::Z), 1, 1).unwrap();
        for p in &s[..3] {
            assert!(r.extend(*p).unwrap());
        }
        assert!(!r.extend(s[3]).unwrap());
        assert_eq!(r.len(), 3);
    }

    #[test]
    fn degenerate_sets() {
        for kind in [PlaneKind::Naive, PlaneKind::Standard] {
            for axis in [None, Some(Axis::X), Some(Axis::Y), Some(Axis::Z)] {
                let mut r = ChordRecognizer::new(kind, axis, 1, 1).unwrap();
                assert!(r.is_empty() && r.plane().is_none());
                assert!(r.is_extendable([5, -7, 9]).unwrap());
                assert!(r.extend([5, -7, 9]).unwrap());
                check_cert(&r, &[[5, -7, 9]]);
                assert!(r.extend([5, -7, 9]).unwrap());
                assert_eq!(r.len(), 2);
                // a collinear run
                let line: Vec<[i64; 3]> = (0..20).map(|i| [5 + i, -7 + 2 * i, 9 + 3 * i]).collect();
                assert!(r.extend_many(&line).unwrap());
                check_cert(&r, &line);
                assert!(r.extend_many(&[]).unwrap());
            }
        }
        // two points in one z-column at distance 1: naive z refuses, thickness 2 accepts
        let mut r = ChordRecognizer::new(PlaneKind::Naive, Some(Axis::Z), 1, 1).unwrap();
        assert!(r.extend([0, 0, 0]).unwrap());
        assert!(!r.extend([0, 0, 1]).unwrap());
        let mut r = ChordRecognizer::new(PlaneKind::Naive, Some(Axis::Z), 2, 1).unwrap();
        assert!(r.extend_many(&[[0, 0, 0], [0, 0, 1]]).unwrap());
        check_cert(&r, &[[0, 0, 0], [0, 0, 1]]);
        assert!(ChordRecognizer::new(PlaneKind::Naive, None, 1, 2).is_err());
        assert!(ChordRecognizer::new(PlaneKind::Naive, None, 1, 0).is_err());
    }

    #[test]
    fn large_coordinates() {
        let big = 1i64 << 20;
        let mut rng = Rng(77);
        for trial in 0..40 {
            let kind = if trial % 2 == 0 {
                PlaneKind::Naive
            } else {
                PlaneKind::Standard
            };
            let k = rng.range(0, 2) as usize;
            let n = random_normal(&mut rng, k, 60);
            let off = [big - 30 * rng.range(0, 1), -big, big - 7];
            let s = n[0] * off[0] + n[1] * off[1] + n[2] * off[2];
            let pts0 = plane_points(n, -s + 3, bound(kind, n, 1, 1), k, 16, off);
            let mut pts = pts0.clone();
            rng.shuffle(&mut pts);
            let mut r = ChordRecognizer::new(kind, None, 1, 1).unwrap();
            for &p in &pts {
                assert!(r.extend(p).unwrap());
            }
            check_cert(&r, &pts);
            // a wide set spanning the whole range
            let mut r = ChordRecognizer::new(PlaneKind::Naive, Some(Axis::Z), 1, 1).unwrap();
            let wide = [
                [-big, -big, 0],
                [big, -big, 0],
                [-big, big, 0],
                [big, big, 1],
                [0, 0, 0],
            ];
            assert!(r.extend_many(&wide).unwrap());
            check_cert(&r, &wide);
            assert!(!r.extend([0, 0, 2]).unwrap());
        }
    }

    /// `cargo test --release -- --ignored --nocapture bench_chord`
    #[test]
    #[ignore]
    fn bench_chord() {
        use std::time::Instant;
        let mut rng = Rng(1234);
        for d in [200i64, 500, 1000] {
            let n = [
                rng.range(-d / 3, d / 3),
                rng.range(-d / 3, d / 3),
                d / 2 + 1,
            ];
            let mut pts = plane_points(n, 17, n[2].abs(), 2, d, [0; 3]);
            rng.shuffle(&mut pts);
            let t0 = Instant::now();
            let mut r = ChordRecognizer::new(PlaneKind::Naive, Some(Axis::Z), 1, 1).unwrap();
            assert!(r.extend_many(&pts).unwrap());
            let tb = t0.elapsed().as_secs_f64();
            let t0 = Instant::now();
            let mut r2 = ChordRecognizer::new(PlaneKind::Naive, Some(Axis::Z), 1, 1).unwrap();
            for &p in &pts {
                assert!(r2.extend(p).unwrap());
            }
            let ti = t0.elapsed().as_secs_f64();
            let t0 = Instant::now();
            let mut r3 = ChordRecognizer::new(PlaneKind::Naive, None, 1, 1).unwrap();
            for &p in &pts {
                assert!(r3.extend(p).unwrap());
            }
            let tn = t0.elapsed().as_secs_f64();
            // rejection: an interior point moved by 2
            let mut q = pts[pts.len() / 2];
            q[2] += 2;
            let t0 = Instant::now();
            let rej = r2.extend(q).unwrap();
            let tr = t0.elapsed().as_secs_f64();
            assert!(!rej);
            let np = pts.len() as f64;
            println!(
                "D={d} n={} normal={n:?}: batch {:.2} Mpts/s, incremental {:.2} Mpts/s (axis None {:.2}), rejection {:.2} ms; plane {:?}",
                pts.len(),
                np / tb / 1e6,
                np / ti / 1e6,
                np / tn / 1e6,
                tr * 1e3,
                r2.plane()
            );
        }
    }
}
