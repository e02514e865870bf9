//! Exact lattice tools (Charrier 2009, Ch. 1, 2 and 5; see `notes/seed-charrier.md`
//! §2.1-2.5 and §2.7).
//!
//! Everything here is exact integer arithmetic: inputs are `i64`, intermediate values are
//! checked `i128`, and any overflow is reported as [`CoreError::Overflow`], never as a wrong
//! answer. No floating point is used anywhere except to *read* an `f64` exactly in
//! [`best_rational_f64`].
//!
//! Contents:
//! * number theory: [`ext_gcd`], [`continued_fraction`], [`convergents`];
//! * best rational approximation with bounded denominator: [`best_rational`],
//!   [`best_rational_f64`], and over an interval of denominators [`best_rational_in_range`];
//! * the simultaneous lattice hulls on both sides of a line in a vertical strip (Alg. 9,
//!   output-sensitive): [`lattice_hulls_in_strip`], and its application to coefficient
//!   reduction of a line over a strip: [`reduce_line`];
//! * lattice width in 2-D and 3-D ([`lattice_width_2d`], [`lattice_width_3d`]) by the
//!   chord-basis method of Charrier–Buzer–Feschet (greedy maximal simplex, then a bounded set
//!   of candidate directions), plus [`width_along`].

// Small dense integer linear algebra reads best with explicit indices.
#![allow(clippy::needless_range_loop)]

use crate::error::{CoreError, CoreResult};

/// An x-sorted chain of lattice points (hull vertices).
pub type Chain = Vec<[i64; 2]>;
type Chain128 = Vec<[i128; 2]>;

/// A rational number `num / den` with `den > 0` and `gcd(|num|, den) = 1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Fraction {
    pub num: i64,
    pub den: i64,
}

// ---------------------------------------------------------------------------------------
// checked i128 helpers
// ---------------------------------------------------------------------------------------

const OV: &str = "lattice";

crate::exact::checked_i128!(, OV);

/// `floor(a / b)` for `b != 0`.
#[inline]
pub(crate) fn floor_div(a: i128, b: i128) -> i128 {
    let q = a / b;
    if a % b != 0 && ((a < 0) != (b < 0)) {
        q - 1
    } else {
        q
    }
}

/// `ceil(a / b)` for `b != 0`.
#[inline]
pub(crate) fn ceil_div(a: i128, b: i128) -> i128 {
    let q = a / b;
    if a % b != 0 && ((a < 0) == (b < 0)) {
        q + 1
    } else {
        q
    }
}

/// Non-negative gcd of two `i128` (0 for `(0, 0)`).
pub(crate) fn gcd128(a: i128, b: i128) -> i128 {
    let (mut a, mut b) = (a.unsigned_abs(), b.unsigned_abs());
    while b != 0 {
        let r = a % b;
        a = b;
        b = r;
    }
    a as i128
}

// ---------------------------------------------------------------------------------------
// number theory
// ---------------------------------------------------------------------------------------

/// Extended Euclid: returns `(g, x, y)` with `a x + b y = g = gcd(|a|, |b|) >= 0`.
///
/// `ext_gcd(0, 0) = (0, 1, 0)`. The Bezout coefficients are the standard ones of the
/// Euclidean algorithm (`|x| <= |b| / g`, `|y| <= |a| / g` when both are non-zero), e.g.
/// `ext_gcd(11, 4) = (1, -1, 3)`. O(log min(|a|, |b|)). Overflow only for a gcd of `2^63`
/// (`a = i64::MIN`, `b` in `{0, i64::MIN}`).
pub fn ext_gcd(a: i64, b: i64) -> CoreResult<(i64, i64, i64)> {
    let (mut r0, mut r1) = (a as i128, b as i128);
    let (mut x0, mut x1) = (1i128, 0i128);
    let (mut y0, mut y1) = (0i128, 1i128);
    while r1 != 0 {
        let q = r0.div_euclid(r1);
        (r0, r1) = (r1, r0 - q * r1);
        (x0, x1) = (x1, x0 - q * x1);
        (y0, y1) = (y1, y0 - q * y1);
    }
    if r0 < 0 {
        r0 = -r0;
        x0 = -x0;
        y0 = -y0;
    }
    Ok((to_i64(r0)?, to_i64(x0)?, to_i64(y0)?))
}

/// The regular continued fraction `[a0; a1, ..., ak]` of `p / q` (`q != 0`): the quotients
/// of Euclid's algorithm with floor division, so `a0 = floor(p / q)` may be negative and
/// every later quotient is `>= 1`; the last one is `>= 2` unless the expansion has one term.
///
/// O(log min(|p|, |q|)). `InvalidInput` for `q = 0`.
pub fn continued_fraction(p: i64, q: i64) -> CoreResult<Vec<i64>> {
    if q == 0 {
        return Err(CoreError::InvalidInput(
            "continued_fraction: zero denominator".into(),
        ));
    }
    let (mut p, mut q) = (p as i128, q as i128);
    if q < 0 {
        p = -p;
        q = -q;
    }
    let mut out = Vec::new();
    while q != 0 {
        let a = floor_div(p, q);
        out.push(to_i64(a)?);
        (p, q) = (q, p - a * q);
    }
    Ok(out)
}

/// The convergents `h_k / k_k` of a continued fraction `[a0; a1, ...]`
/// (`h_k = a_k h_{k-1} + h_{k-2}`, `k_k = a_k k_{k-1} + k_{k-2}`), each reduced with a
/// positive denominator. O(len). `Overflow` if a term leaves `i64`; `InvalidInput` if a
/// partial quotient after the first is `< 1`.
pub fn convergents(cf: &[i64]) -> CoreResult<Vec<Fraction>> {
    let (mut h2, mut h1) = (0i128, 1i128);
    let (mut k2, mut k1) = (1i128, 0i128);
    let mut out = Vec::with_capacity(cf.len());
    for (i, &a) in cf.iter().enumerate() {
        if i > 0 && a < 1 {
            return Err(CoreError::InvalidInput(
                "convergents: partial quotients after the first must be >= 1".into(),
            ));
        }
        let h = add(mul(a as i128, h1)?, h2)?;
        let k = add(mul(a as i128, k1)?, k2)?;
        out.push(Fraction {
            num: to_i64(h)?,
            den: to_i64(k)?,
        });
        (h2, h1) = (h1, h);
        (k2, k1) = (k1, k);
    }
    Ok(out)
}

/// `num / den` reduced, denominator positive (`den != 0`).
fn reduce(num: i128, den: i128) -> (i128, i128) {
    let g = gcd128(num, den);
    let (mut n, mut d) = (num / g, den / g);
    if d < 0 {
        n = -n;
        d = -d;
    }
    (n, d)
}

/// Best rational approximations of the rational `x = num / den` with denominator
/// `1 <= q <= max_den`: returns `(below, above, best)` where
/// * `below` is the largest fraction `<= x`, `above` the smallest fraction `>= x` (the two
///   neighbours of `x` in the Farey sequence of order `max_den`);
/// * `best` minimises `|x - p/q|`; on equal distance the **smaller denominator** wins, then
///   the **lower value**;
/// * an exact hit (the reduced denominator of `x` is `<= max_den`) returns `x` three times.
///
/// Batched Stern–Brocot descent (the semiconvergents of §2.1), O(log max_den) steps.
/// `InvalidInput` for `den = 0` or `max_den < 1`. Exact for all `i64` inputs (the
/// intermediate products fit `i128`).
///
/// Example (F2): `best_rational(779, 207, 80) = (143/38, 207/55, 143/38)`.
pub fn best_rational(
    num: i64,
    den: i64,
    max_den: i64,
) -> CoreResult<(Fraction, Fraction, Fraction)> {
    if den == 0 || max_den < 1 {
        return Err(CoreError::InvalidInput(
            "best_rational: need den != 0 and max_den >= 1".into(),
        ));
    }
    let (n, d) = reduce(num as i128, den as i128);
    best_rational_reduced(n, d, max_den as i128)
}

fn frac(n: i128, d: i128) -> CoreResult<Fraction> {
    Ok(Fraction {
        num: to_i64(n)?,
        den: to_i64(d)?,
    })
}

/// Core of [`best_rational`] for a reduced `n / d`, `d > 0`, `|n|, d < 2^64`.
fn best_rational_reduced(
    n: i128,
    d: i128,
    max_den: i128,
) -> CoreResult<(Fraction, Fraction, Fraction)> {
    if d <= max_den {
        let f = frac(n, d)?;
        return Ok((f, f, f));
    }
    // lo = a/b < x < hi = c/e, b c - a e = 1; x is not representable with q <= max_den.
    let (mut a, mut b) = (floor_div(n, d), 1i128);
    let (mut c, mut e) = (a + 1, 1i128);
    while b + e <= max_den {
        // P = d (x - lo) b, Q = d (hi - x) e, both > 0
        let p = sub(mul(n, b)?, mul(a, d)?)?;
        let q = sub(mul(c, d)?, mul(n, e)?)?;
        if p > q {
            // mediant below x: move lo towards x
            let k = ((p - 1) / q).min((max_den - b) / e);
            a = add(a, mul(k, c)?)?;
            b = add(b, mul(k, e)?)?;
        } else {
            let k = ((q - 1) / p).min((max_den - e) / b);
            c = add(c, mul(k, a)?)?;
            e = add(e, mul(k, b)?)?;
        }
    }
    let p = sub(mul(n, b)?, mul(a, d)?)?; // x - lo = p / (d b)
    let q = sub(mul(c, d)?, mul(n, e)?)?; // hi - x = q / (d e)
    let lo = frac(a, b)?;
    let hi = frac(c, e)?;
    // compare p / b with q / e
    let lhs = mul(p, e)?;
    let rhs = mul(q, b)?;
    let best = if lhs < rhs || (lhs == rhs && b <= e) {
        lo
    } else {
        hi
    };
    Ok((lo, hi, best))
}

/// [`best_rational`] for a finite `f64`, read **exactly** as the dyadic rational it is.
///
/// Exact whenever that dyadic rational has a denominator `<= 2^62` and magnitude `< 2^63`
/// (every `f64` with `2^-10 <= |x| < 2^63`, and every `f64` with at most 62 fractional
/// bits); otherwise `Overflow`. `InvalidInput` for NaN, infinities or `max_den < 1`.
pub fn best_rational_f64(x: f64, max_den: i64) -> CoreResult<(Fraction, Fraction, Fraction)> {
    if !x.is_finite() || max_den < 1 {
        return Err(CoreError::InvalidInput(
            "best_rational_f64: need a finite x and max_den >= 1".into(),
        ));
    }
    if x == 0.0 {
        let z = Fraction { num: 0, den: 1 };
        return Ok((z, z, z));
    }
    let bits = x.to_bits();
    let neg = bits >> 63 == 1;
    let exp = ((bits >> 52) & 0x7ff) as i32;
    let frac_bits = (bits & ((1u64 << 52) - 1)) as i128;
    let (mut m, e) = if exp == 0 {
        (frac_bits, -1074)
    } else {
        (frac_bits | (1i128 << 52), exp - 1075)
    };
    // x = +- m * 2^e
    let mut e = e;
    while m & 1 == 0 {
        m >>= 1;
        e += 1;
    }
    if neg {
        m = -m;
    }
    let (n, d) = if e >= 0 {
        if e > 62 {
            return Err(CoreError::Overflow(OV));
        }
        (mul(m, 1i128 << e)?, 1i128)
    } else {
        if -e > 62 {
            return Err(CoreError::Overflow(OV));
        }
        (m, 1i128 << (-e))
    };
    if n.unsigned_abs() >= 1u128 << 63 {
        return Err(CoreError::Overflow(OV));
    }
    best_rational_reduced(n, d, max_den as i128)
}

/// Best approximations of `x = num / den` by fractions `p / q` with `min_den <= q <= max_den`
/// (§2.2: the Harvey-style variant), returned as lattice points `[q, p]` (not reduced: the
/// point's abscissa is the denominator that was used): `(below, above, best)` where `below`
/// maximises `p/q <= x`, `above` minimises `p/q >= x`, and `best` minimises `|x - p/q|`.
/// Ties: equal value -> smaller `q`; equal distance -> smaller `q`, then lower value.
///
/// Uses [`lattice_hulls_in_strip`] twice, so O(log(max_den - min_den + 2)) time.
/// `InvalidInput` for `den = 0` or not `1 <= min_den <= max_den`.
///
/// Example (F4): `x = 11/14`, `q` in `[10, 13]`: below `[13, 10]`, above `[10, 8]`,
/// best `[10, 8]`.
pub fn best_rational_in_range(
    num: i64,
    den: i64,
    min_den: i64,
    max_den: i64,
) -> CoreResult<([i64; 2], [i64; 2], [i64; 2])> {
    if den == 0 || min_den < 1 || min_den > max_den {
        return Err(CoreError::InvalidInput(
            "best_rational_in_range: need den != 0 and 1 <= min_den <= max_den".into(),
        ));
    }
    let (n, d) = reduce(num as i128, den as i128);
    let (n, d) = (to_i64(n)?, to_i64(d)?);
    // points (q, p) with -n q + d p <= 0  <=>  p/q <= x
    let (_, below_chain) = lattice_hulls_in_strip((-n, d, 0), min_den, max_den)?;
    // points with -n q + d p >= 0  <=>  strictly above the line -n q + d p <= -1
    let (above_chain, _) = lattice_hulls_in_strip((-n, d, -1), min_den, max_den)?;
    // compare p1/q1 with p2/q2 (q > 0)
    let cmp = |a: [i64; 2], b: [i64; 2]| {
        (a[1] as i128 * b[0] as i128).cmp(&(b[1] as i128 * a[0] as i128))
    };
    let mut below = below_chain[0];
    for &p in &below_chain[1..] {
        match cmp(p, below) {
            std::cmp::Ordering::Greater => below = p,
            std::cmp::Ordering::Equal if p[0] < below[0] => below = p,
            _ => {}
        }
    }
    let mut above = above_chain[0];
    for &p in &above_chain[1..] {
        match cmp(p, above) {
            std::cmp::Ordering::Less => above = p,
            std::cmp::Ordering::Equal if p[0] < above[0] => above = p,
            _ => {}
        }
    }
    // distances: x - pb/qb = (n qb - d pb) / (d qb), pa/qa - x = (d pa - n qa) / (d qa)
    let (nn, dd) = (n as i128, d as i128);
    let db = sub(mul(nn, below[0] as i128)?, mul(dd, below[1] as i128)?)?;
    let da = sub(mul(dd, above[1] as i128)?, mul(nn, above[0] as i128)?)?;
    let lhs = mul(db, above[0] as i128)?;
    let rhs = mul(da, below[0] as i128)?;
    let best = if lhs < rhs || (lhs == rhs && below[0] <= above[0]) {
        below
    } else {
        above
    };
    Ok((below, above, best))
}

// ---------------------------------------------------------------------------------------
// lattice hulls in a strip (Alg. 9)
// ---------------------------------------------------------------------------------------

/// One phase of Alg. 9 for the line `a x + b y <= c` (`b > 0`), walking right from
/// `x = lo` to `x = hi`: the left parts of both chains (possibly with extra points that the
/// final convexity pass removes).
fn hull_phase(a: i128, b: i128, c: i128, lo: i128, hi: i128) -> CoreResult<(Chain128, Chain128)> {
    let f = |p: [i128; 2]| -> CoreResult<i128> { sub(add(mul(a, p[0])?, mul(b, p[1])?)?, c) };
    let fl = |w: [i128; 2]| -> CoreResult<i128> { add(mul(a, w[0])?, mul(b, w[1])?) };
    let yb = floor_div(sub(c, mul(a, lo)?)?, b);
    let mut pa = [lo, add(yb, 1)?];
    let mut pb = [lo, yb];
    let mut up = vec![pa];
    let mut low = vec![pb];
    if lo == hi {
        return Ok((up, low));
    }
    let y1 = floor_div(sub(c, mul(a, add(lo, 1)?)?)?, b);
    let mut v = [1i128, sub(y1, yb)?];
    loop {
        if v[0] <= 0 {
            return Err(CoreError::Internal(
                "lattice_hulls_in_strip: Bezout vector with v.x <= 0".into(),
            ));
        }
        let d = fl(v)?;
        if d < 0 {
            let kl = ceil_div(f(pa)?, -d) - 1;
            let kx = floor_div(hi - pa[0], v[0]);
            let k = kl.min(kx);
            if k < 1 {
                break;
            }
            pa = [add(pa[0], mul(k, v[0])?)?, add(pa[1], mul(k, v[1])?)?];
            up.push(pa);
        } else if d > 0 {
            let kl = floor_div(-f(pb)?, d);
            let kx = floor_div(hi - pb[0], v[0]);
            let k = kl.min(kx);
            if k < 1 {
                break;
            }
            pb = [add(pb[0], mul(k, v[0])?)?, add(pb[1], mul(k, v[1])?)?];
            low.push(pb);
        } else {
            break;
        }
        let u = [sub(pb[0], pa[0])?, sub(pb[1], pa[1])?];
        let fu = fl(u)?; // < 0
        let av = [add(pa[0], v[0])?, add(pa[1], v[1])?];
        let kk = ceil_div(f(av)?, -fu) - 1;
        v = [add(v[0], mul(kk, u[0])?)?, add(v[1], mul(kk, u[1])?)?];
    }
    Ok((up, low))
}

fn cross3(o: [i128; 2], p: [i128; 2], q: [i128; 2]) -> CoreResult<i128> {
    sub(
        mul(p[0] - o[0], q[1] - o[1])?,
        mul(p[1] - o[1], q[0] - o[0])?,
    )
}

/// Keep only strict turns of an x-sorted chain: left turns (`lower = true`, a lower hull)
/// or right turns (an upper hull).
fn convex_chain(mut pts: Vec<[i128; 2]>, lower: bool) -> CoreResult<Vec<[i128; 2]>> {
    pts.sort();
    pts.dedup();
    let mut h: Vec<[i128; 2]> = Vec::with_capacity(pts.len());
    for p in pts {
        while h.len() >= 2 {
            let cr = cross3(h[h.len() - 2], h[h.len() - 1], p)?;
            if (lower && cr <= 0) || (!lower && cr >= 0) {
                h.pop();
            } else {
                break;
            }
        }
        h.push(p);
    }
    Ok(h)
}

fn chain_to_i64(h: Vec<[i128; 2]>) -> CoreResult<Vec<[i64; 2]>> {
    h.into_iter()
        .map(|p| Ok([to_i64(p[0])?, to_i64(p[1])?]))
        .collect()
}

/// The two lattice hull chains facing the line `a x + b y = c` inside the vertical strip
/// `b0 <= x <= b1` (Alg. 9 of Charrier's §2.6, with exact tie-breaking).
///
/// `line = (a, b, c)` with `b != 0`; "below" means `a x + b y <= c` (points *on* the line are
/// below), "above" means `a x + b y > c`. Returns `(upper_chain, lower_chain)`:
/// * `upper_chain`: the vertices of the convex hull of the lattice points of the strip that
///   are **above**, on the side facing the line, sorted by `x` from `x = b0` to `x = b1`;
/// * `lower_chain`: the same for the points that are **below**.
///
/// When `b > 0` these are the lower hull of `{(x, floor((c - a x)/b) + 1)}` and the upper hull
/// of `{(x, floor((c - a x)/b))}`; when `b < 0` the roles of the geometric sides swap (the
/// "above" set is then geometrically below). Only strict vertices are returned (no point in
/// the middle of an edge).
///
/// Output-sensitive: O(1) per vertex plus O(1) per phase, O(log(b1 - b0 + 2)) in total.
/// `InvalidInput` for `b = 0` or `b0 > b1`; `Overflow` if a value leaves `i128`/`i64`.
pub fn lattice_hulls_in_strip(
    line: (i64, i64, i64),
    b0: i64,
    b1: i64,
) -> CoreResult<(Chain, Chain)> {
    let (a, b, c) = line;
    if b == 0 || b0 > b1 {
        return Err(CoreError::InvalidInput(
            "lattice_hulls_in_strip: need b != 0 (non-vertical line) and b0 <= b1".into(),
        ));
    }
    if b < 0 {
        // {a x + b y > c} = {-a x - b y <= -c - 1}: the sides swap.
        let (up, low) = hulls_positive(
            -(a as i128),
            -(b as i128),
            -(c as i128) - 1,
            b0 as i128,
            b1 as i128,
        )?;
        return Ok((chain_to_i64(low)?, chain_to_i64(up)?));
    }
    let (up, low) = hulls_positive(a as i128, b as i128, c as i128, b0 as i128, b1 as i128)?;
    Ok((chain_to_i64(up)?, chain_to_i64(low)?))
}

/// Chains for `b > 0`: (lower hull of the points above, upper hull of the points below).
fn hulls_positive(
    a: i128,
    b: i128,
    c: i128,
    b0: i128,
    b1: i128,
) -> CoreResult<(Chain128, Chain128)> {
    let (mut up, mut low) = hull_phase(a, b, c, b0, b1)?;
    // phase 2: mirror x -> -x
    let (up2, low2) = hull_phase(-a, b, c, -b1, -b0)?;
    up.extend(up2.into_iter().map(|p| [-p[0], p[1]]));
    low.extend(low2.into_iter().map(|p| [-p[0], p[1]]));
    Ok((convex_chain(up, true)?, convex_chain(low, false)?))
}

/// Reduction of a line over a vertical strip (§2.5(a)): an integer line
/// `alpha x + beta y <= gamma` (returned as `(alpha, beta, gamma)`, `beta > 0` when the input
/// `b > 0`) such that for **every** lattice point with `b0 <= x <= b1`,
/// `alpha x + beta y <= gamma  <=>  a x + b y <= c`, with coefficients as small as this
/// method finds.
///
/// Candidates: the edge lines of both hull chains of [`lattice_hulls_in_strip`] (shifted so
/// that the points on them stay on their own side; an edge line is kept only if it leaves
/// every vertex of the other chain strictly on the other side), the horizontal line for a
/// one-column strip, and the gcd-reduced input line itself (always equivalent). Returns the
/// candidate with the smallest `max(|alpha|, |beta|)` (first found on ties: lower chain
/// edges, then upper chain edges, then the input). Unlike the thesis's critical support
/// line, the result is strictly equivalent (no lattice point of the strip is ambiguous).
///
/// O(h^2) after the hull computation, `h = O(log(b1 - b0 + 2))` chain vertices.
/// `InvalidInput` as for [`lattice_hulls_in_strip`].
pub fn reduce_line(line: (i64, i64, i64), b0: i64, b1: i64) -> CoreResult<(i64, i64, i64)> {
    let (a, b, c) = line;
    if b == 0 || b0 > b1 {
        return Err(CoreError::InvalidInput(
            "reduce_line: need b != 0 and b0 <= b1".into(),
        ));
    }
    if b < 0 {
        let (al, be, ga) = reduce_positive(
            -(a as i128),
            -(b as i128),
            -(c as i128) - 1,
            b0 as i128,
            b1 as i128,
        )?;
        // below(original) = complement of {al x + be y <= ga} = {-al x - be y <= -ga - 1}
        return Ok((to_i64(-al)?, to_i64(-be)?, to_i64(sub(-ga, 1)?)?));
    }
    let (al, be, ga) = reduce_positive(a as i128, b as i128, c as i128, b0 as i128, b1 as i128)?;
    Ok((to_i64(al)?, to_i64(be)?, to_i64(ga)?))
}

fn reduce_positive(
    a: i128,
    b: i128,
    c: i128,
    b0: i128,
    b1: i128,
) -> CoreResult<(i128, i128, i128)> {
    let (up, low) = hulls_positive(a, b, c, b0, b1)?;
    let val = |l: (i128, i128, i128), p: [i128; 2]| -> CoreResult<i128> {
        add(mul(l.0, p[0])?, mul(l.1, p[1])?)
    };
    let mut cands: Vec<(i128, i128, i128)> = Vec::new();
    if b0 == b1 {
        cands.push((0, 1, low[0][1]));
    }
    let edge_line = |p: [i128; 2], q: [i128; 2]| -> CoreResult<(i128, i128, i128)> {
        let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
        let g = gcd128(dx, dy);
        let (al, be) = (-dy / g, dx / g);
        Ok((al, be, add(mul(al, p[0])?, mul(be, p[1])?)?))
    };
    for w in low.windows(2) {
        let l = edge_line(w[0], w[1])?;
        // below chain lies on/below l; every above vertex must be strictly above
        let mut ok = true;
        for &p in &up {
            if val(l, p)? <= l.2 {
                ok = false;
                break;
            }
        }
        if ok {
            cands.push(l);
        }
    }
    for w in up.windows(2) {
        let (al, be, ga) = edge_line(w[0], w[1])?;
        let l = (al, be, sub(ga, 1)?); // the above chain is on/above the edge line
        let mut ok = true;
        for &p in &low {
            if val(l, p)? > l.2 {
                ok = false;
                break;
            }
        }
        if ok {
            cands.push(l);
        }
    }
    let g = gcd128(a, b);
    cands.push((a / g, b / g, floor_div(c, g)));
    let best = cands
        .into_iter()
        .min_by_key(|l| l.0.unsigned_abs().max(l.1.unsigned_abs()))
        .expect("at least the input line");
    Ok(best)
}

// ---------------------------------------------------------------------------------------
// lattice width
// ---------------------------------------------------------------------------------------

/// `max c.p - min c.p` over `points` (0 for an empty set). O(n d). `Overflow` if the width
/// leaves `i64`.
pub fn width_along<const D: usize>(points: &[[i64; D]], c: [i64; D]) -> CoreResult<i64> {
    let c128 = c.map(|x| x as i128);
    to_i64(width128(points, &c128)?)
}

fn width128<const D: usize>(points: &[[i64; D]], c: &[i128; D]) -> CoreResult<i128> {
    let mut lo = i128::MAX;
    let mut hi = i128::MIN;
    for p in points {
        let mut v = 0i128;
        for k in 0..D {
            v = add(v, mul(c[k], p[k] as i128)?)?;
        }
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if points.is_empty() {
        return Ok(0);
    }
    sub(hi, lo)
}

fn det_n(m: &[Vec<i128>]) -> CoreResult<i128> {
    match m.len() {
        0 => Ok(1),
        1 => Ok(m[0][0]),
        2 => sub(mul(m[0][0], m[1][1])?, mul(m[0][1], m[1][0])?),
        3 => {
            let c0 = sub(mul(m[1][1], m[2][2])?, mul(m[1][2], m[2][1])?)?;
            let c1 = sub(mul(m[1][0], m[2][2])?, mul(m[1][2], m[2][0])?)?;
            let c2 = sub(mul(m[1][0], m[2][1])?, mul(m[1][1], m[2][0])?)?;
            add(
                sub(mul(m[0][0], c0)?, mul(m[0][1], c1)?)?,
                mul(m[0][2], c2)?,
            )
        }
        _ => Err(CoreError::Internal("det_n: dimension > 3".into())),
    }
}

/// Adjugate of a d x d matrix (d <= 3): `adj * m = det * I`.
fn adjugate(m: &[Vec<i128>]) -> CoreResult<Vec<Vec<i128>>> {
    let d = m.len();
    let mut adj = vec![vec![0i128; d]; d];
    if d == 1 {
        adj[0][0] = 1;
        return Ok(adj);
    }
    for i in 0..d {
        for j in 0..d {
            // cofactor C_ij, adj[j][i] = C_ij
            let minor: Vec<Vec<i128>> = (0..d)
                .filter(|&r| r != i)
                .map(|r| (0..d).filter(|&c| c != j).map(|c| m[r][c]).collect())
                .collect();
            let v = det_n(&minor)?;
            adj[j][i] = if (i + j) % 2 == 0 { v } else { -v };
        }
    }
    Ok(adj)
}

fn primitive<const D: usize>(mut v: [i128; D]) -> [i128; D] {
    let g = v.iter().fold(0i128, |g, &x| gcd128(g, x));
    if g > 1 {
        for x in v.iter_mut() {
            *x /= g;
        }
    }
    // canonical sign: first non-zero component positive
    if let Some(&f) = v.iter().find(|&&x| x != 0) {
        if f < 0 {
            for x in v.iter_mut() {
                *x = -*x;
            }
        }
    }
    v
}

fn dot<const D: usize>(a: &[i128; D], b: &[i128; D]) -> CoreResult<i128> {
    let mut s = 0i128;
    for k in 0..D {
        s = add(s, mul(a[k], b[k])?)?;
    }
    Ok(s)
}

/// Lattice width of a finite planar point set: `min over c in Z^2 \ {0}` of
/// `max c.p - min c.p`, with a primitive direction attaining it (first non-zero component
/// positive). Flat sets (one point, or collinear) give width 0 with the primitive normal of
/// their line (`[1, 0]` for a single point).
///
/// Method (Charrier–Buzer–Feschet, §2.7): greedy maximal-area triangle on the points (every
/// point then has barycentric coordinates in `[-1, 1]`), chord basis `M`, pairwise reduction
/// of the lattice `M Z^2`, an upper bound `R` from the unit and reduced directions, then an
/// exhaustive test of the directions `u` with `||M u||_inf <= R` (valid since
/// `|a_j . u| <= w_u` for every chord `a_j`). Exact. O(n) per greedy pass and per candidate;
/// the number of passes and candidates is small in practice (bounded by constants in the
/// thesis's analysis). `InvalidInput` for an empty set.
pub fn lattice_width_2d(points: &[[i64; 2]]) -> CoreResult<(i64, [i64; 2])> {
    lattice_width(points)
}

/// Lattice width of a finite point set of `Z^3` (see [`lattice_width_2d`]); the greedy
/// maximal-volume simplex gives the chord basis. Flat sets give 0 with the primitive normal
/// of their plane (coplanar), a primitive vector orthogonal to their line (collinear), or
/// `[1, 0, 0]` (one point).
pub fn lattice_width_3d(points: &[[i64; 3]]) -> CoreResult<(i64, [i64; 3])> {
    lattice_width(points)
}

fn chord_matrix<const D: usize>(pts: &[[i128; D]], idx: &[usize]) -> Vec<Vec<i128>> {
    (1..idx.len())
        .map(|j| (0..D).map(|k| pts[idx[j]][k] - pts[idx[0]][k]).collect())
        .collect()
}

fn out_dir<const D: usize>(w: i128, c: [i128; D]) -> CoreResult<(i64, [i64; D])> {
    let c = primitive(c);
    let mut o = [0i64; D];
    for k in 0..D {
        o[k] = to_i64(c[k])?;
    }
    Ok((to_i64(w)?, o))
}

fn lattice_width<const D: usize>(points: &[[i64; D]]) -> CoreResult<(i64, [i64; D])> {
    if points.is_empty() {
        return Err(CoreError::InvalidInput(
            "lattice_width: empty point set".into(),
        ));
    }
    // translate to the first point
    let p0 = points[0];
    let mut pts: Vec<[i128; D]> = Vec::with_capacity(points.len());
    for p in points {
        let mut q = [0i128; D];
        for k in 0..D {
            q[k] = sub(p[k] as i128, p0[k] as i128)?;
        }
        pts.push(q);
    }
    // affinely independent points, greedily
    let mut idx = vec![0usize];
    for (i, q) in pts.iter().enumerate() {
        if idx.len() == D + 1 {
            break;
        }
        let mut rows = chord_matrix(&pts, &idx);
        rows.push(q.to_vec());
        if rank_full(&rows, D)? {
            idx.push(i);
        }
    }
    if idx.len() < D + 1 {
        return flat_width(&pts, &idx);
    }
    // greedy maximal simplex (absolute determinant)
    let vol = |idx: &[usize]| -> CoreResult<i128> { Ok(det_n(&chord_matrix(&pts, idx))?.abs()) };
    let mut cur = vol(&idx)?;
    loop {
        let mut improved = false;
        for l in 0..=D {
            let mut best = None;
            let mut bv = cur;
            for i in 0..pts.len() {
                let mut t = idx.clone();
                t[l] = i;
                let w = vol(&t)?;
                if w > bv {
                    bv = w;
                    best = Some(i);
                }
            }
            if let Some(i) = best {
                idx[l] = i;
                cur = bv;
                improved = true;
            }
        }
        if !improved {
            break;
        }
    }
    let m = chord_matrix(&pts, &idx); // rows a_j
                                      // basis u_i (columns of U, start = identity) and images w_i = M u_i
    let mut us: Vec<[i128; D]> = (0..D)
        .map(|i| {
            let mut e = [0i128; D];
            e[i] = 1;
            e
        })
        .collect();
    let image = |u: &[i128; D]| -> CoreResult<[i128; D]> {
        let mut w = [0i128; D];
        for j in 0..D {
            let mut s = 0i128;
            for k in 0..D {
                s = add(s, mul(m[j][k], u[k])?)?;
            }
            w[j] = s;
        }
        Ok(w)
    };
    let mut ws: Vec<[i128; D]> = us.iter().map(&image).collect::<CoreResult<_>>()?;
    reduce_basis(&mut us, &mut ws)?;
    // upper bound R
    let mut best_w = i128::MAX;
    let mut best_c = [0i128; D];
    let try_dir = |c: [i128; D], best_w: &mut i128, best_c: &mut [i128; D]| -> CoreResult<()> {
        let w = width128(points, &c)?;
        if w < *best_w {
            *best_w = w;
            *best_c = c;
        }
        Ok(())
    };
    for i in 0..D {
        let mut e = [0i128; D];
        e[i] = 1;
        try_dir(e, &mut best_w, &mut best_c)?;
    }
    for u in &us {
        try_dir(*u, &mut best_w, &mut best_c)?;
    }
    let r = best_w;
    // box for coordinates in the reduced basis: u = U u', M U = W (columns w_i)
    let wmat: Vec<Vec<i128>> = (0..D).map(|j| (0..D).map(|i| ws[i][j]).collect()).collect();
    let det = det_n(&wmat)?.abs();
    let adj = adjugate(&wmat)?;
    let mut bounds = [0i128; D];
    for i in 0..D {
        let s = adj[i].iter().try_fold(0i128, |s, &x| add(s, x.abs()))?;
        bounds[i] = floor_div(mul(r, s)?, det);
    }
    // odometer over the box, half-space by symmetry (first non-zero coordinate > 0)
    let mut coef = [0i128; D];
    for k in 0..D {
        coef[k] = -bounds[k];
    }
    loop {
        let first_nz = coef.iter().find(|&&x| x != 0).copied();
        if let Some(f) = first_nz {
            if f > 0 {
                // image W u' and prune by ||W u'||_inf <= R
                let mut inside = true;
                for j in 0..D {
                    let mut s = 0i128;
                    for i in 0..D {
                        s = add(s, mul(ws[i][j], coef[i])?)?;
                    }
                    if s.abs() > r {
                        inside = false;
                        break;
                    }
                }
                if inside {
                    let mut u = [0i128; D];
                    for i in 0..D {
                        for k in 0..D {
                            u[k] = add(u[k], mul(us[i][k], coef[i])?)?;
                        }
                    }
                    try_dir(u, &mut best_w, &mut best_c)?;
                }
            }
        }
        // increment
        let mut k = 0;
        loop {
            if k == D {
                return out_dir(best_w, best_c);
            }
            if coef[k] < bounds[k] {
                coef[k] += 1;
                break;
            }
            coef[k] = -bounds[k];
            k += 1;
        }
    }
}

/// Pairwise (and, in 3-D, triple) reduction of the lattice basis `w_i = M u_i` in the
/// Euclidean norm; keeps `us` in step. Only improves the size of the enumeration box, never
/// the correctness.
fn reduce_basis<const D: usize>(us: &mut [[i128; D]], ws: &mut [[i128; D]]) -> CoreResult<()> {
    let n = us.len();
    for _round in 0..200 {
        let mut changed = false;
        for i in 0..n {
            for j in 0..n {
                if i == j {
                    continue;
                }
                let nj = dot(&ws[j], &ws[j])?;
                if nj == 0 {
                    continue;
                }
                let ip = dot(&ws[i], &ws[j])?;
                // mu = round(ip / nj)
                let mu = floor_div(add(mul(2, ip)?, nj)?, mul(2, nj)?);
                if mu == 0 {
                    continue;
                }
                let mut w = ws[i];
                let mut u = us[i];
                for k in 0..D {
                    w[k] = sub(w[k], mul(mu, ws[j][k])?)?;
                    u[k] = sub(u[k], mul(mu, us[j][k])?)?;
                }
                if dot(&w, &w)? < dot(&ws[i], &ws[i])? {
                    ws[i] = w;
                    us[i] = u;
                    changed = true;
                }
            }
        }
        if n == 3 {
            for i in 0..3 {
                let (j, k) = ((i + 1) % 3, (i + 2) % 3);
                for s in [-1i128, 1] {
                    for t in [-1i128, 1] {
                        let mut w = ws[i];
                        let mut u = us[i];
                        for q in 0..D {
                            w[q] = add(w[q], add(mul(s, ws[j][q])?, mul(t, ws[k][q])?)?)?;
                            u[q] = add(u[q], add(mul(s, us[j][q])?, mul(t, us[k][q])?)?)?;
                        }
                        if dot(&w, &w)? < dot(&ws[i], &ws[i])? {
                            ws[i] = w;
                            us[i] = u;
                            changed = true;
                        }
                    }
                }
            }
        }
        if !changed {
            break;
        }
    }
    Ok(())
}

/// Whether the rows (d-1 chords plus one candidate, each of length `dim`) are linearly
/// independent (rows.len() <= dim <= 3).
fn rank_full(rows: &[Vec<i128>], dim: usize) -> CoreResult<bool> {
    match (rows.len(), dim) {
        (1, _) => Ok(rows[0].iter().any(|&x| x != 0)),
        (2, 2) => Ok(det_n(rows)? != 0),
        (2, 3) => {
            let c = cross(&rows[0], &rows[1])?;
            Ok(c.iter().any(|&x| x != 0))
        }
        (3, 3) => Ok(det_n(rows)? != 0),
        _ => Err(CoreError::Internal("rank_full: bad shape".into())),
    }
}

fn cross(a: &[i128], b: &[i128]) -> CoreResult<[i128; 3]> {
    Ok([
        sub(mul(a[1], b[2])?, mul(a[2], b[1])?)?,
        sub(mul(a[2], b[0])?, mul(a[0], b[2])?)?,
        sub(mul(a[0], b[1])?, mul(a[1], b[0])?)?,
    ])
}

/// Width 0 and a direction orthogonal to the affine hull of a flat set.
fn flat_width<const D: usize>(pts: &[[i128; D]], idx: &[usize]) -> CoreResult<(i64, [i64; D])> {
    let chords = chord_matrix(pts, idx);
    let mut c = [0i128; D];
    match (D, chords.len()) {
        (_, 0) => c[0] = 1,
        (2, 1) => {
            c[0] = -chords[0][1];
            c[1] = chords[0][0];
        }
        (3, 2) => {
            let n = cross(&chords[0], &chords[1])?;
            c.copy_from_slice(&n);
        }
        (3, 1) => {
            // a coordinate vector not parallel to the line, crossed with it
            let a = &chords[0];
            let k = (0..3).min_by_key(|&k| a[k].abs()).unwrap_or(0);
            let mut e = [0i128; 3];
            e[k] = 1;
            let n = cross(a, &e)?;
            c.copy_from_slice(&n);
        }
        _ => return Err(CoreError::Internal("flat_width: bad shape".into())),
    }
    out_dir(0, c)
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::testing::Rng;

    fn fr(num: i64, den: i64) -> Fraction {
        Fraction { num, den }
    }

    #[test]
    fn f1_ext_gcd() {
        assert_eq!(ext_gcd(11, 4).unwrap(), (1, -1, 3));
        let mut rng = Rng(7);
        for _ in 0..2000 {
            let a = rng.range(-1_000_000, 1_000_000);
            let b = rng.range(-1_000_000, 1_000_000);
            let (g, x, y) = ext_gcd(a, b).unwrap();
            assert_eq!(a as i128 * x as i128 + b as i128 * y as i128, g as i128);
            assert_eq!(g as i128, gcd128(a as i128, b as i128));
        }
        assert_eq!(ext_gcd(0, 0).unwrap(), (0, 1, 0));
        assert!(matches!(ext_gcd(i64::MIN, 0), Err(CoreError::Overflow(_))));
        let (g, _, _) = ext_gcd(i64::MAX, i64::MIN).unwrap();
        assert_eq!(g, 1);
    }

    #[test]
    fn f2_continued_fraction_and_best() {
        assert_eq!(
            continued_fraction(779, 207).unwrap(),
            vec![3, 1, 3, 4, 2, 5]
        );
        let conv = convergents(&[3, 1, 3, 4, 2, 5]).unwrap();
        assert_eq!(conv.last().copied(), Some(fr(779, 207)));
        assert_eq!(conv[4], fr(143, 38)); // 143/38 is a convergent
        let (lo, hi, best) = best_rational(779, 207, 80).unwrap();
        assert_eq!((lo, hi, best), (fr(143, 38), fr(207, 55), fr(143, 38)));
        // exact hit
        assert_eq!(best_rational(1558, 414, 207).unwrap().2, fr(779, 207));
        // F3: 4/11 with q <= 6
        let (lo, hi, _) = best_rational(4, 11, 6).unwrap();
        assert_eq!((lo, hi), (fr(1, 3), fr(2, 5)));
        // negative numbers
        assert_eq!(continued_fraction(-7, 3).unwrap(), vec![-3, 1, 2]);
        let c = convergents(&continued_fraction(-7, 3).unwrap()).unwrap();
        assert_eq!(*c.last().unwrap(), fr(-7, 3));
    }

    #[test]
    fn p4_best_rational_brute() {
        let mut rng = Rng(11);
        for _ in 0..3000 {
            let den = rng.range(1, 300);
            let num = rng.range(-900, 900);
            let n = rng.range(1, 40);
            let (lo, hi, best) = best_rational(num, den, n).unwrap();
            // brute force
            let x = (num as i128, den as i128);
            let mut blo: Option<(i128, i128)> = None;
            let mut bhi: Option<(i128, i128)> = None;
            let mut bbest: Option<(i128, i128)> = None;
            let less = |a: (i128, i128), b: (i128, i128)| a.0 * b.1 < b.0 * a.1;
            let dist = |a: (i128, i128)| {
                // |x - a| as fraction
                let nn = (x.0 * a.1 - a.0 * x.1).abs();
                (nn, x.1 * a.1)
            };
            for q in 1..=n as i128 {
                for p in [floor_div(x.0 * q, x.1), ceil_div(x.0 * q, x.1)] {
                    let g = gcd128(p, q);
                    let f = (p / g, q / g);
                    if !less(x, f) && blo.is_none_or(|b| less(b, f)) {
                        blo = Some(f);
                    }
                    if !less(f, x) && bhi.is_none_or(|b| less(f, b)) {
                        bhi = Some(f);
                    }
                    let better = match bbest {
                        None => true,
                        Some(b) => {
                            let (d1, d2) = (dist(f), dist(b));
                            let c1 = d1.0 * d2.1;
                            let c2 = d2.0 * d1.1;
                            c1 < c2 || (c1 == c2 && (f.1 < b.1 || (f.1 == b.1 && less(f, b))))
                        }
                    };
                    if better {
                        bbest = Some(f);
                    }
                }
            }
            let cv = |f: Fraction| (f.num as i128, f.den as i128);
            assert_eq!(cv(lo), blo.unwrap(), "below {num}/{den} n={n}");
            assert_eq!(cv(hi), bhi.unwrap(), "above {num}/{den} n={n}");
            assert_eq!(cv(best), bbest.unwrap(), "best {num}/{den} n={n}");
        }
    }

    #[test]
    fn best_rational_f64_exact() {
        let (_, _, b) = best_rational_f64(std::f64::consts::PI, 1000).unwrap();
        assert_eq!(b, fr(355, 113));
        let (lo, hi, b) = best_rational_f64(0.5, 10).unwrap();
        assert_eq!((lo, hi, b), (fr(1, 2), fr(1, 2), fr(1, 2)));
        let (_, _, b) = best_rational_f64(-0.1, 100).unwrap();
        assert_eq!(b, fr(-1, 10));
        // 0.1 as f64 is slightly above 1/10: the best below with q <= 10 is 1/10's lower neighbour
        let (lo, hi, _) = best_rational_f64(0.1, 10).unwrap();
        assert_eq!((lo, hi), (fr(1, 10), fr(1, 9)));
        assert!(best_rational_f64(f64::NAN, 10).is_err());
        assert_eq!(best_rational_f64(3.0, 7).unwrap().2, fr(3, 1));
    }

    #[test]
    fn f4_best_in_range() {
        let (lo, hi, best) = best_rational_in_range(11, 14, 10, 13).unwrap();
        assert_eq!(lo, [13, 10]);
        assert_eq!(hi, [10, 8]);
        assert_eq!(best, [10, 8]);
        // brute-force check
        let mut rng = Rng(5);
        for _ in 0..2000 {
            let den = rng.range(1, 60);
            let num = rng.range(-150, 150);
            let b = rng.range(1, 40);
            let bp = b + rng.range(0, 30);
            let (lo, hi, best) = best_rational_in_range(num, den, b, bp).unwrap();
            let (x0, x1) = (num as i128, den as i128);
            let mut blo: Option<[i64; 2]> = None;
            let mut bhi: Option<[i64; 2]> = None;
            for q in b..=bp {
                let pl = floor_div(x0 * q as i128, x1) as i64;
                let ph = ceil_div(x0 * q as i128, x1) as i64;
                let c = |a: [i64; 2], bb: [i64; 2]| {
                    (a[1] as i128 * bb[0] as i128).cmp(&(bb[1] as i128 * a[0] as i128))
                };
                let cl = [q, pl];
                if blo.is_none_or(|bb| c(cl, bb) == std::cmp::Ordering::Greater) {
                    blo = Some(cl);
                }
                let ch = [q, ph];
                if bhi.is_none_or(|bb| c(ch, bb) == std::cmp::Ordering::Less) {
                    bhi = Some(ch);
                }
            }
            assert_eq!(lo, blo.unwrap(), "{num}/{den} [{b},{bp}]");
            assert_eq!(hi, bhi.unwrap(), "{num}/{den} [{b},{bp}]");
            assert!(best == lo || best == hi);
        }
    }

    fn brute_chains(a: i64, b: i64, c: i64, b0: i64, b1: i64) -> (Vec<[i64; 2]>, Vec<[i64; 2]>) {
        // b > 0 assumed
        let up: Vec<[i128; 2]> = (b0..=b1)
            .map(|x| {
                [
                    x as i128,
                    floor_div(c as i128 - a as i128 * x as i128, b as i128) + 1,
                ]
            })
            .collect();
        let lo: Vec<[i128; 2]> = (b0..=b1)
            .map(|x| {
                [
                    x as i128,
                    floor_div(c as i128 - a as i128 * x as i128, b as i128),
                ]
            })
            .collect();
        (
            chain_to_i64(convex_chain(up, true).unwrap()).unwrap(),
            chain_to_i64(convex_chain(lo, false).unwrap()).unwrap(),
        )
    }

    /// The phases without the final convexity pass must already give exactly the vertices
    /// (plus duplicates): checks the output-sensitivity claim, not just the hull.
    fn raw_union(a: i64, b: i64, c: i64, b0: i64, b1: i64) -> (usize, usize) {
        let (u1, l1) = hull_phase(a as i128, b as i128, c as i128, b0 as i128, b1 as i128).unwrap();
        let (u2, l2) = hull_phase(
            -(a as i128),
            b as i128,
            c as i128,
            -(b1 as i128),
            -(b0 as i128),
        )
        .unwrap();
        let mut u: Vec<[i128; 2]> = u1
            .into_iter()
            .chain(u2.into_iter().map(|p| [-p[0], p[1]]))
            .collect();
        let mut l: Vec<[i128; 2]> = l1
            .into_iter()
            .chain(l2.into_iter().map(|p| [-p[0], p[1]]))
            .collect();
        u.sort();
        u.dedup();
        l.sort();
        l.dedup();
        (u.len(), l.len())
    }

    #[test]
    fn p1_hulls_vs_brute() {
        let mut rng = Rng(3);
        for _ in 0..20000 {
            let q = rng.range(1, 60);
            let p = rng.range(-3 * q, 3 * q);
            // y <= (p/q) x + t,  t = tn/td  ->  -p td x + q td y <= q tn
            let td = rng.range(1, 40);
            let tn = rng.range(-500, 500);
            let (a, b, c) = (-p * td, q * td, q * tn);
            let b0 = rng.range(-50, 50);
            let w = [3, 20, 200][rng.range(0, 2) as usize];
            let b1 = b0 + rng.range(0, w);
            let (u, l) = lattice_hulls_in_strip((a, b, c), b0, b1).unwrap();
            let (ub, lb) = brute_chains(a, b, c, b0, b1);
            assert_eq!(u, ub, "upper {a} {b} {c} [{b0},{b1}]");
            assert_eq!(l, lb, "lower {a} {b} {c} [{b0},{b1}]");
            let (nu, nl) = raw_union(a, b, c, b0, b1);
            assert_eq!(
                (nu, nl),
                (u.len(), l.len()),
                "raw phases emit only vertices"
            );
            // b < 0: the same half-planes written the other way round
            let (u2, l2) = lattice_hulls_in_strip((-a, -b, -c - 1), b0, b1).unwrap();
            assert_eq!((u2, l2), (l.clone(), u.clone()));
        }
    }

    #[test]
    fn f3_klein_sails() {
        // y = 4x/11: below chain over [1, 11]
        let (_, lo) = lattice_hulls_in_strip((-4, 11, 0), 1, 11).unwrap();
        assert_eq!(lo, vec![[1, 0], [3, 1], [11, 4]]);
        // points on the line counted above: the sail K_U over [1, 11] (F3 lists (0,1) too,
        // with (1,1) on its first edge)
        let (up, _) = lattice_hulls_in_strip((-4, 11, -1), 1, 11).unwrap();
        assert_eq!(up, vec![[1, 1], [2, 1], [11, 4]]);
        // b0 == b1
        let (up, lo) = lattice_hulls_in_strip((-4, 11, 0), 5, 5).unwrap();
        assert_eq!((up, lo), (vec![[5, 2]], vec![[5, 1]]));
        assert!(lattice_hulls_in_strip((1, 0, 0), 0, 1).is_err());
    }

    /// Example 3 line: y <= (sqrt2 - 1) x + 5 sqrt5 / 2 written with 15-digit coefficients
    /// (exact on 0 <= x <= 800: the chains match the thesis's lists).
    const F5_LINE: (i64, i64, i64) = (
        -414_213_562_373_095,
        1_000_000_000_000_000,
        5_590_169_943_749_474,
    );

    #[test]
    fn f5_reduction() {
        let (up, lo) = lattice_hulls_in_strip(F5_LINE, 0, 800).unwrap();
        assert_eq!(
            up,
            vec![
                [0, 6],
                [3, 7],
                [13, 11],
                [71, 35],
                [479, 204],
                [718, 303],
                [788, 332],
                [800, 337]
            ]
        );
        assert_eq!(
            lo,
            vec![
                [0, 5],
                [1, 6],
                [240, 105],
                [648, 274],
                [747, 315],
                [776, 327],
                [793, 334],
                [798, 336],
                [800, 336]
            ]
        );
        let (al, be, ga) = reduce_line(F5_LINE, 0, 800).unwrap();
        assert!(al.abs().max(be.abs()) <= 800, "{al} {be} {ga}");
        for x in 0..=800i128 {
            let (a, b, c) = (F5_LINE.0 as i128, F5_LINE.1 as i128, F5_LINE.2 as i128);
            let y0 = floor_div(c - a * x, b);
            let y1 = floor_div(ga as i128 - al as i128 * x, be as i128);
            assert_eq!(y0, y1, "column {x}");
        }
        // the strictly equivalent reduction of the notes
        assert_eq!((al, be, ga), (-169, 408, 2280));
    }

    #[test]
    fn reduce_line_random() {
        let mut rng = Rng(19);
        for _ in 0..3000 {
            let a = rng.range(-100_000, 100_000);
            let b = rng.range(1, 100_000) * if rng.range(0, 1) == 0 { 1 } else { -1 };
            let c = rng.range(-10_000_000, 10_000_000);
            let b0 = rng.range(-100, 100);
            let b1 = b0 + rng.range(0, 120);
            let (al, be, ga) = reduce_line((a, b, c), b0, b1).unwrap();
            for x in b0..=b1 {
                // the set {y : a x + b y <= c} must equal {y : al x + be y <= ga}
                let f = |aa: i64, bb: i64, cc: i64, y: i64| {
                    aa as i128 * x as i128 + bb as i128 * y as i128 <= cc as i128
                };
                let yb = if b > 0 {
                    floor_div(c as i128 - a as i128 * x as i128, b as i128) as i64
                } else {
                    ceil_div(c as i128 - a as i128 * x as i128, b as i128) as i64
                };
                for y in [yb - 1, yb, yb + 1] {
                    assert_eq!(
                        f(a, b, c, y),
                        f(al, be, ga, y),
                        "{a} {b} {c} [{b0},{b1}] x={x}"
                    );
                }
            }
            // Def. 10 bound (for |slope| <= 1; beta is always bounded by the strip width)
            assert!(
                be.abs() <= (b1 - b0).max(1) || be.abs() <= b.abs(),
                "{al} {be} {ga}"
            );
            if a.abs() <= b.abs() && b1 > b0 {
                assert!(
                    al.abs().max(be.abs()) <= (b1 - b0),
                    "{a} {b} {c} [{b0},{b1}]: {al} {be} {ga}"
                );
            }
        }
    }

    // ---------------- lattice width ----------------

    /// Exhaustive oracle (as in lw2.py): directions u with |a_j . u| <= R for an independent
    /// chord basis chosen at random, R = min width over the unit vectors.
    fn oracle_width<const D: usize>(k: &[[i64; D]], rng: &mut Rng) -> i64 {
        let r = (0..D)
            .map(|i| {
                let mut e = [0i64; D];
                e[i] = 1;
                width_along(k, e).unwrap()
            })
            .min()
            .unwrap();
        let chords: Vec<Vec<i128>> = loop {
            let ch: Vec<Vec<i128>> = (0..D)
                .map(|_| {
                    let i = rng.range(0, k.len() as i64 - 1) as usize;
                    let j = rng.range(0, k.len() as i64 - 1) as usize;
                    (0..D).map(|t| (k[i][t] - k[j][t]) as i128).collect()
                })
                .collect();
            if det_n(&ch).unwrap() != 0 {
                break ch;
            }
        };
        let det = det_n(&chords).unwrap().abs();
        let adj = adjugate(&chords).unwrap();
        let bounds: Vec<i64> = (0..D)
            .map(|i| (r as i128 * adj[i].iter().map(|x| x.abs()).sum::<i128>() / det) as i64)
            .collect();
        let mut best = r;
        let mut u = [0i64; D];
        // plain nested enumeration
        fn go<const D: usize>(
            k: &[[i64; D]],
            chords: &[Vec<i128>],
            bounds: &[i64],
            u: &mut [i64; D],
            t: usize,
            best: &mut i64,
        ) {
            if t == D {
                if u.iter().any(|&x| x != 0)
                    && chords.iter().all(|a| {
                        (0..D).map(|q| a[q] * u[q] as i128).sum::<i128>().abs() <= *best as i128
                    })
                {
                    *best = (*best).min(width_along(k, *u).unwrap());
                }
                return;
            }
            for v in -bounds[t]..=bounds[t] {
                u[t] = v;
                go(k, chords, bounds, u, t + 1, best);
            }
        }
        go(k, &chords, &bounds, &mut u, 0, &mut best);
        best
    }

    fn random_set<const D: usize>(rng: &mut Rng) -> Vec<[i64; D]> {
        let n = rng.range(D as i64 + 1, 12) as usize;
        let r = [3, 6, 10][rng.range(0, 2) as usize] - if D == 3 { 1 } else { 0 };
        let mut k: Vec<[i64; D]> = (0..n)
            .map(|_| std::array::from_fn(|_| rng.range(-r, r)))
            .collect();
        if rng.range(0, 1) == 0 {
            // shear
            let s1 = rng.range(-4, 4);
            let s2 = rng.range(-3, 3);
            for p in k.iter_mut() {
                if D == 2 {
                    p[0] += s1 * p[1];
                } else {
                    p[0] += s1 * p[1];
                    p[1] += s2 * p[2];
                }
            }
        }
        k
    }

    thread_local!(static TIME_ALG: std::cell::Cell<f64> = const { std::cell::Cell::new(0.0) });

    fn check_lw<const D: usize>(seed: u64, trials: usize) {
        let mut rng = Rng(seed);
        let mut done = 0;
        for _ in 0..trials {
            let k: Vec<[i64; D]> = random_set(&mut rng);
            let t0 = std::time::Instant::now();
            let (w, c) = lattice_width(&k).unwrap();
            TIME_ALG.with(|x| x.set(x.get() + t0.elapsed().as_secs_f64()));
            assert_eq!(width_along(&k, c).unwrap(), w);
            if w == 0 {
                continue;
            }
            let wb = oracle_width(&k, &mut rng);
            assert_eq!(w, wb, "{k:?}");
            // P15: <= min unit width
            for i in 0..D {
                let mut e = [0i64; D];
                e[i] = 1;
                assert!(w <= width_along(&k, e).unwrap());
            }
            // P6: unimodular invariance and translation
            let t: [i64; D] = std::array::from_fn(|_| rng.range(-1000, 1000));
            let s = [rng.range(-5, 5), rng.range(-5, 5), rng.range(-5, 5)];
            let k2: Vec<[i64; D]> = k
                .iter()
                .map(|p| {
                    let mut q = *p;
                    if D == 2 {
                        q[1] += s[0] * q[0];
                        q[0] += s[1] * q[1];
                    } else {
                        q[1] += s[0] * q[0];
                        q[2] += s[1] * q[1];
                        q[0] += s[2] * q[2];
                    }
                    for i in 0..D {
                        q[i] += t[i];
                    }
                    q
                })
                .collect();
            assert_eq!(lattice_width(&k2).unwrap().0, w, "P6 {k:?}");
            done += 1;
        }
        assert!(done > trials / 2);
        eprintln!(
            "lattice width D={D}: algorithm time {:.3}s",
            TIME_ALG.with(|x| x.get())
        );
    }

    #[test]
    fn lattice_width_2d_oracle() {
        check_lw::<2>(2, 1500);
    }

    #[test]
    fn lattice_width_3d_oracle() {
        check_lw::<3>(4, 250);
    }

    #[test]
    fn f8_and_flat() {
        assert_eq!(width_along(&[[0, 6], [7, 0]], [1, -2]).unwrap(), 19);
        assert_eq!(lattice_width_2d(&[[3, 4]]).unwrap(), (0, [1, 0]));
        assert_eq!(
            lattice_width_2d(&[[0, 0], [2, 4], [5, 10]]).unwrap(),
            (0, [2, -1])
        );
        assert_eq!(lattice_width_3d(&[[1, 1, 1], [1, 1, 1]]).unwrap().0, 0);
        let (w, c) = lattice_width_3d(&[[0, 0, 0], [1, 2, 3], [2, 4, 6]]).unwrap();
        assert_eq!(w, 0);
        assert_eq!(c[0] + 2 * c[1] + 3 * c[2], 0);
        let (w, c) = lattice_width_3d(&[[0, 0, 0], [1, 0, 2], [0, 1, 3], [5, 5, 25]]).unwrap();
        assert_eq!((w, c), (0, [2, 3, -1]));
        // unit square / cube
        assert_eq!(
            lattice_width_2d(&[[0, 0], [1, 0], [0, 1], [1, 1]])
                .unwrap()
                .0,
            1
        );
        assert_eq!(
            lattice_width_3d(&[[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
                .unwrap()
                .0,
            1
        );
        // thin sheared strip: width 1 along a large direction
        let pts: Vec<[i64; 2]> = (0..50)
            .flat_map(|i| [[i * 37, i * 11], [i * 37 + 10, i * 11 + 3]])
            .collect();
        let (w, c) = lattice_width_2d(&pts).unwrap();
        assert_eq!(width_along(&pts, c).unwrap(), w);
        assert!(w <= 1);
        assert!(lattice_width_2d(&[]).is_err());
    }
}
