//! Exact lattice polygons for COBA's discretised search domain (Charrier 2009 §2.5):
//! convex hull, the integer hull after a half-plane cut, and a rounded centroid.
//!
//! Coordinates are grid units of COBA's domain, `|k| <= G` with `G = 2 den D^3`; cross
//! products reach `~ 32 G^2`, beyond `i128` from `D ~ 2^20`. The polygons are therefore
//! kept in 256-bit integers ([`W`], `ethnum::I256`, a fixed-width `Copy` big integer), so
//! that every set whose coordinates fit `+-2^20` (bounding-box side up to `2^21 + 1`) is
//! handled exactly, with room to spare (`D` up to about `2^40`). Every operation is checked:
//! an overflow is [`CoreError::Overflow`], never a wrapped value. The polygons have
//! `O(log D)` vertices, so the wider arithmetic costs little next to COBA's `O(n)` passes
//! over the points.

use crate::error::{CoreError, CoreResult};

/// The 256-bit integer of the polygon geometry.
pub type W = ethnum::I256;
/// A lattice point in grid units.
pub type Pt = [W; 2];

const OV: &str = "COBA plane recognition";

pub fn ovf() -> CoreError {
    CoreError::Overflow(OV)
}

const ZERO: W = W::ZERO;
const ONE: W = W::ONE;

/// `x` as a 256-bit integer.
#[inline]
pub const fn w(x: i128) -> W {
    W::new(x)
}

/// `x` back in `i128`, or `Overflow`.
#[inline]
pub fn narrow(x: W) -> CoreResult<i128> {
    i128::try_from(x).map_err(|_| ovf())
}

#[inline]
pub fn add(a: W, b: W) -> CoreResult<W> {
    a.checked_add(b).ok_or_else(ovf)
}
#[inline]
pub fn sub(a: W, b: W) -> CoreResult<W> {
    a.checked_sub(b).ok_or_else(ovf)
}
#[inline]
pub fn mul(a: W, b: W) -> CoreResult<W> {
    a.checked_mul(b).ok_or_else(ovf)
}
#[inline]
pub fn neg(a: W) -> CoreResult<W> {
    a.checked_neg().ok_or_else(ovf)
}

pub fn dot(a: Pt, b: Pt) -> CoreResult<W> {
    add(mul(a[0], b[0])?, mul(a[1], b[1])?)
}
fn psub(a: Pt, b: Pt) -> CoreResult<Pt> {
    Ok([sub(a[0], b[0])?, sub(a[1], b[1])?])
}
fn padd(a: Pt, b: Pt) -> CoreResult<Pt> {
    Ok([add(a[0], b[0])?, add(a[1], b[1])?])
}
fn pscale(k: W, a: Pt) -> CoreResult<Pt> {
    Ok([mul(k, a[0])?, mul(k, a[1])?])
}
/// `(a - o) x (b - o)`.
pub fn cross(o: Pt, a: Pt, b: Pt) -> CoreResult<W> {
    let u = psub(a, o)?;
    let v = psub(b, o)?;
    sub(mul(u[0], v[1])?, mul(u[1], v[0])?)
}
/// `floor(a / b)`, `b != 0`.
pub fn fdiv(a: W, b: W) -> CoreResult<W> {
    let q = a.checked_div(b).ok_or_else(ovf)?;
    let r = a % b;
    Ok(if r != 0 && ((r < 0) != (b < 0)) {
        q - ONE
    } else {
        q
    })
}
/// `ceil(a / b)`, `b != 0`.
pub fn cdiv(a: W, b: W) -> CoreResult<W> {
    let q = a.checked_div(b).ok_or_else(ovf)?;
    let r = a % b;
    Ok(if r != 0 && ((r > 0) == (b > 0)) {
        q + ONE
    } else {
        q
    })
}
/// `(g, x, y)` with `a x + b y = g = gcd(a, b) >= 0` (`|a|, |b| < 2^254`).
fn ext_gcd(a: W, b: W) -> (W, W, W) {
    let (mut r0, mut r1) = (a, b);
    let (mut s0, mut s1) = (ONE, ZERO);
    let (mut t0, mut t1) = (ZERO, ONE);
    while r1 != 0 {
        let q = r0 / r1;
        (r0, r1) = (r1, r0 - q * r1);
        (s0, s1) = (s1, s0 - q * s1);
        (t0, t1) = (t1, t0 - q * t1);
    }
    if r0 < 0 {
        (-r0, -s0, -t0)
    } else {
        (r0, s0, t0)
    }
}
fn gcd(a: W, b: W) -> W {
    let (mut a, mut b) = (a.unsigned_abs(), b.unsigned_abs());
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a.as_i256()
}
/// Primitive direction of a non-zero vector and the gcd.
fn prim(v: Pt) -> (Pt, W) {
    let g = gcd(v[0], v[1]);
    ([v[0] / g, v[1] / g], g)
}

/// Convex hull (CCW, no collinear vertices) of lattice points.
pub fn hull(mut pts: Vec<Pt>) -> CoreResult<Vec<Pt>> {
    pts.sort_unstable();
    pts.dedup();
    if pts.len() <= 2 {
        return Ok(pts);
    }
    let mut lo: Vec<Pt> = Vec::with_capacity(pts.len());
    for &p in &pts {
        while lo.len() >= 2 && cross(lo[lo.len() - 2], lo[lo.len() - 1], p)? <= 0 {
            lo.pop();
        }
        lo.push(p);
    }
    let mut up: Vec<Pt> = Vec::with_capacity(pts.len());
    for &p in pts.iter().rev() {
        while up.len() >= 2 && cross(up[up.len() - 2], up[up.len() - 1], p)? <= 0 {
            up.pop();
        }
        up.push(p);
    }
    lo.pop();
    up.pop();
    lo.extend(up);
    Ok(lo)
}

/// One phase of the cut rebuild (§2.5(b)): `r` CCW, edge `j -> j+1` enters
/// `H = {g.k <= c}`, edge `i -> i+1` leaves it. Returns the lattice chain inside `H` along
/// the cut, starting on the entering edge.
fn phase(r: &[Pt], j: usize, i: usize, g: Pt, c: W) -> CoreResult<Vec<Pt>> {
    let n = r.len();
    let f = |p: Pt| -> CoreResult<W> { sub(dot(g, p)?, c) };
    let p_out = r[j];
    let p_in = r[(j + 1) % n];
    let (u, _) = prim(psub(p_in, p_out)?);
    let gu = dot(g, u)?; // < 0
    let m = fdiv(sub(c, dot(g, p_in)?)?, neg(gu)?)?;
    let mut b = psub(p_in, pscale(m, u)?)?;
    let mut a = psub(b, u)?;
    let mut uu = u;
    let (gg, x, y) = ext_gcd(uu[0], neg(uu[1])?);
    if gg != 1 {
        return Err(CoreError::Internal("COBA cut: non-primitive edge".into()));
    }
    let mut v: Pt = [y, x];
    let kk = sub(cdiv(f(padd(a, v)?)?, neg(dot(g, uu)?)?)?, ONE)?;
    v = padd(v, pscale(kk, uu)?)?;
    let q0 = r[i];
    let q1 = r[(i + 1) % n];
    let e = psub(q1, q0)?;
    let nx: Pt = [e[1], neg(e[0])?];
    let cx = dot(nx, q0)?;
    let mut chain = vec![b];
    // Each step adds a hull vertex or advances A; the number of steps is O(log D).
    for _ in 0..100_000 {
        let d = dot(g, v)?;
        if d < 0 {
            let kl = sub(cdiv(f(a)?, neg(d)?)?, ONE)?;
            let nv = dot(nx, v)?;
            let k = if nv <= 0 {
                kl
            } else {
                kl.min(fdiv(sub(cx, dot(nx, a)?)?, nv)?)
            };
            if k < 1 {
                break;
            }
            a = padd(a, pscale(k, v)?)?;
        } else if d > 0 {
            let kl = fdiv(neg(f(b)?)?, d)?;
            let nv = dot(nx, v)?;
            let k = if nv <= 0 {
                kl
            } else {
                kl.min(fdiv(sub(cx, dot(nx, b)?)?, nv)?)
            };
            if k < 1 {
                break;
            }
            b = padd(b, pscale(k, v)?)?;
            chain.push(b);
        } else {
            break;
        }
        uu = psub(b, a)?;
        let fu = dot(g, uu)?;
        let kk = sub(cdiv(f(padd(a, v)?)?, neg(fu)?)?, ONE)?;
        v = padd(v, pscale(kk, uu)?)?;
    }
    Ok(chain)
}

/// Integer hull of the lattice points of `conv(r)` with `g.k <= c` (`r` CCW lattice
/// polygon, possibly a point or a segment or empty).
pub fn cut(r: &[Pt], g: Pt, c: W) -> CoreResult<Vec<Pt>> {
    let n = r.len();
    if n == 0 {
        return Ok(Vec::new());
    }
    if g == [ZERO, ZERO] {
        return Ok(if c >= 0 { r.to_vec() } else { Vec::new() });
    }
    let mut vals = Vec::with_capacity(n);
    for &p in r {
        vals.push(sub(dot(g, p)?, c)?);
    }
    if vals.iter().all(|&x| x <= 0) {
        return Ok(r.to_vec());
    }
    if vals.iter().all(|&x| x > 0) {
        return Ok(Vec::new());
    }
    if n == 2 {
        let (p, q) = (r[0], r[1]);
        let (dir, l) = prim(psub(q, p)?);
        let gd = dot(g, dir)?;
        let base = vals[0];
        let (lo, hi) = if gd > 0 {
            (ZERO, l.min(fdiv(neg(base)?, gd)?))
        } else {
            (ZERO.max(cdiv(neg(base)?, gd)?), l)
        };
        if lo > hi {
            return Ok(Vec::new());
        }
        let p2 = padd(p, pscale(lo, dir)?)?;
        let q2 = padd(p, pscale(hi, dir)?)?;
        return Ok(if lo == hi { vec![p2] } else { vec![p2, q2] });
    }
    let ins: Vec<bool> = vals.iter().map(|&x| x <= 0).collect();
    let j = (0..n).find(|&k| !ins[k] && ins[(k + 1) % n]);
    let i = (0..n).find(|&k| ins[k] && !ins[(k + 1) % n]);
    let (j, i) = match (j, i) {
        (Some(j), Some(i)) => (j, i),
        _ => return Err(CoreError::Internal("COBA cut: polygon not convex".into())),
    };
    let mut pts: Vec<Pt> = (0..n).filter(|&k| ins[k]).map(|k| r[k]).collect();
    pts.extend(phase(r, j, i, g, c)?);
    let rm: Vec<Pt> = r.iter().rev().map(|p| [-p[0], p[1]]).collect();
    let gm = [-g[0], g[1]];
    let jm = (2 * n - 2 - i) % n;
    let im = (2 * n - 2 - j) % n;
    pts.extend(
        phase(&rm, jm, im, gm, c)?
            .into_iter()
            .map(|p| [-p[0], p[1]]),
    );
    hull(pts)
}

/// `round(2^e * k / m)` (`m > 0`, ties up), exactly.
fn scaled_round(k: W, m: W, e: u32) -> CoreResult<W> {
    let a = fdiv(k, m)?;
    // Long division of the remainder `0 <= b < m`, one bit of the fraction at a time.
    let mut b = sub(k, mul(a, m)?)?;
    let mut f = ZERO;
    for _ in 0..e {
        b = mul(b, w(2))?;
        f = mul(f, w(2))?;
        if b >= m {
            b -= m;
            f += ONE;
        }
    }
    if mul(b, w(2))? >= m {
        f += ONE;
    }
    add(mul(a, ONE.checked_shl(e).ok_or_else(ovf)?)?, f)
}

/// A query point `q / m` (grid units) inside `conv(poly)`; `e` is `log2` of the preferred
/// denominator for the rounded centroid.
pub fn query_point(poly: &[Pt], e: u32) -> CoreResult<(Pt, W)> {
    let n = poly.len();
    if n == 1 {
        return Ok((poly[0], ONE));
    }
    if n == 2 {
        return Ok((padd(poly[0], poly[1])?, w(2)));
    }
    let o = poly[0];
    let rel: Vec<Pt> = poly
        .iter()
        .map(|&p| psub(p, o))
        .collect::<CoreResult<_>>()?;
    let big = rel
        .iter()
        .map(|p| p[0].abs().max(p[1].abs()))
        .max()
        .unwrap_or(ZERO);
    // The centroid sums are cubic in the coordinates: shift them to ~40 bits first.
    let bits = 256 - big.leading_zeros();
    let mut shift = bits.saturating_sub(40);
    let mut centroid = None;
    while shift <= 250 && centroid.is_none() {
        let s: Vec<Pt> = rel.iter().map(|p| [p[0] >> shift, p[1] >> shift]).collect();
        let attempt = (|| -> CoreResult<(W, W, W)> {
            let (mut a2, mut kx, mut ky) = (ZERO, ZERO, ZERO);
            for k in 0..n {
                let (p, q) = (s[k], s[(k + 1) % n]);
                let c = sub(mul(p[0], q[1])?, mul(q[0], p[1])?)?;
                a2 = add(a2, c)?;
                kx = add(kx, mul(add(p[0], q[0])?, c)?)?;
                ky = add(ky, mul(add(p[1], q[1])?, c)?)?;
            }
            Ok((kx, ky, mul(w(3), a2)?))
        })();
        match attempt {
            Ok(v) => centroid = Some(v),
            Err(_) => shift += 8,
        }
    }
    if let Some((kx, ky, m)) = centroid {
        if m > 0 {
            let e_tot = e + shift;
            let cand = (|| -> CoreResult<Pt> {
                let mo = pscale(ONE.checked_shl(e).ok_or_else(ovf)?, o)?;
                padd(
                    mo,
                    [scaled_round(kx, m, e_tot)?, scaled_round(ky, m, e_tot)?],
                )
            })();
            if let Ok(q) = cand {
                let mm = ONE << e;
                let inside = (0..n).all(|k| {
                    let (p, p2) = (poly[k], poly[(k + 1) % n]);
                    (|| -> CoreResult<bool> {
                        let ed = psub(p2, p)?;
                        let d = psub(q, pscale(mm, p)?)?;
                        Ok(sub(mul(ed[0], d[1])?, mul(ed[1], d[0])?)? >= 0)
                    })()
                    .unwrap_or(false)
                });
                if inside {
                    return Ok((q, mm));
                }
            }
        }
    }
    // Fallback: the vertex average, inside any convex polygon.
    let mut s: Pt = [ZERO, ZERO];
    for &p in poly {
        s = padd(s, p)?;
    }
    Ok((s, w(n as i128)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::Rng;

    fn pt(x: i64, y: i64) -> Pt {
        [w(x as i128), w(y as i128)]
    }

    /// Lattice points of `conv(poly)` with `g.k <= c`, by enumeration, then their hull.
    fn brute_hull(poly: &[Pt], g: Pt, c: W) -> Vec<Pt> {
        let h = hull(poly.to_vec()).unwrap();
        let lim = |k: usize| {
            let xs = h.iter().map(|p| p[k].as_i64());
            (xs.clone().min().unwrap(), xs.max().unwrap())
        };
        let ((x0, x1), (y0, y1)) = (lim(0), lim(1));
        let mut pts = Vec::new();
        for x in x0..=x1 {
            for y in y0..=y1 {
                let p = pt(x, y);
                let inside =
                    (0..h.len()).all(|k| cross(h[k], h[(k + 1) % h.len()], p).unwrap() >= 0);
                if inside && dot(g, p).unwrap() <= c {
                    pts.push(p);
                }
            }
        }
        hull(pts).unwrap()
    }

    #[test]
    fn p5_cut_rebuild_matches_brute_force() {
        let mut rng = Rng(3);
        let mut tested = 0;
        for _ in 0..4000 {
            let k = rng.range(3, 8);
            let pts: Vec<Pt> = (0..k)
                .map(|_| pt(rng.range(-30, 30), rng.range(-30, 30)))
                .collect();
            let poly = hull(pts).unwrap();
            if poly.len() < 3 {
                continue;
            }
            let g = pt(rng.range(-25, 25), rng.range(-25, 25));
            let vals: Vec<i64> = poly.iter().map(|&p| dot(g, p).unwrap().as_i64()).collect();
            let lo = *vals.iter().min().unwrap() - 3;
            let hi = *vals.iter().max().unwrap() + 3;
            let c = w(rng.range(lo, hi) as i128);
            let mut got = cut(&poly, g, c).unwrap();
            let mut want = brute_hull(&poly, g, c);
            got.sort();
            want.sort();
            assert_eq!(got, want, "poly {poly:?} g {g:?} c {c}");
            tested += 1;
            // Segments and points too.
            let seg = hull(vec![poly[0], poly[1]]).unwrap();
            for p in &cut(&seg, g, c).unwrap() {
                assert!(dot(g, *p).unwrap() <= c);
            }
        }
        assert!(tested > 3000);
    }

    #[test]
    fn cut_at_coordinates_beyond_i128_products() {
        // A thin lattice triangle with coordinates near 2^100: its cross products
        // (~2^200) only fit the 256-bit path. Cut by a line through its middle, then
        // compare with the same cut on the triangle scaled down (translated by a lattice
        // vector, which commutes with the integer hull).
        let big = w(1) << 100;
        let small = [pt(0, 0), pt(40, 3), pt(7, 35)];
        let shifted: Vec<Pt> = small.iter().map(|p| [p[0] + big, p[1] - big]).collect();
        let g = pt(3, 2);
        let c0 = w(60);
        let c = c0 + dot(g, [big, -big]).unwrap();
        let mut got: Vec<Pt> = cut(&hull(shifted).unwrap(), g, c)
            .unwrap()
            .into_iter()
            .map(|p| [p[0] - big, p[1] + big])
            .collect();
        let mut want = brute_hull(&small, g, c0);
        got.sort();
        want.sort();
        assert_eq!(got, want);
        let (q, m) = query_point(&hull(small.to_vec()).unwrap(), 8).unwrap();
        assert!(m > 0 && q[0] > 0 && q[1] > 0);
    }

    #[test]
    fn overflow_is_an_error() {
        let huge = W::MAX >> 1;
        assert!(matches!(
            cut(&[pt(0, 0), [huge, ZERO], [ZERO, huge]], [huge, ZERO], w(5)),
            Err(CoreError::Overflow(_))
        ));
        assert!(narrow(W::MAX).is_err());
        assert_eq!(narrow(w(-7)).unwrap(), -7);
    }
}
