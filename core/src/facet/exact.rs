//! Exact integer kernel of the facet stage: canonical planes, checked `i128` arithmetic,
//! three-plane intersections (Cramer's rule) and the shared table of arrangement vertices.
//!
//! Integer ranges (doubled grid coordinates): with plane coefficients `|a|, |b|, |c| <= 2^20`
//! and `|d| <= 2^34`, a vertex has `W = det <= 6 * 2^60 < 2^63` and `|X|, |Y|, |Z| < 2^77`,
//! and evaluating a plane at a vertex stays below `2^99`. Every operation is checked, so
//! larger inputs fail with [`CoreError::Overflow`] instead of wrapping.

use std::collections::HashMap;

use ethnum::I256;

use crate::error::{CoreError, CoreResult};

const OVERFLOW: CoreError = CoreError::Overflow("facet arrangement");

crate::exact::checked_i128!(pub(super), "facet arrangement");

pub(super) fn gcd(mut a: u128, mut b: u128) -> u128 {
    while b != 0 {
        let t = a % b;
        a = b;
        b = t;
    }
    a
}

pub(super) type Vec3 = [i128; 3];

pub(super) fn cross(u: &Vec3, v: &Vec3) -> CoreResult<Vec3> {
    Ok([
        sub(mul(u[1], v[2])?, mul(u[2], v[1])?)?,
        sub(mul(u[2], v[0])?, mul(u[0], v[2])?)?,
        sub(mul(u[0], v[1])?, mul(u[1], v[0])?)?,
    ])
}

pub(super) fn dot(u: &Vec3, v: &Vec3) -> CoreResult<i128> {
    add(add(mul(u[0], v[0])?, mul(u[1], v[1])?)?, mul(u[2], v[2])?)
}

/// `v / gcd(v)` (the zero vector stays zero).
pub(super) fn reduce(v: Vec3) -> Vec3 {
    let g = gcd(
        gcd(v[0].unsigned_abs(), v[1].unsigned_abs()),
        v[2].unsigned_abs(),
    );
    if g <= 1 {
        return v;
    }
    let g = g as i128; // g <= max |v_i| < 2^127
    [v[0] / g, v[1] / g, v[2] / g]
}

pub(super) fn normal(p: &[i64; 4]) -> Vec3 {
    [p[0] as i128, p[1] as i128, p[2] as i128]
}

/// The canonical form of plane `p`: divided by the gcd of its four coefficients and signed
/// so that the first non-zero of `(a, b, c)` is positive, with `+1` if `p` is a positive
/// multiple of it and `-1` if a negative one. `None` if `a = b = c = 0`.
pub(super) fn canonical(p: &[i64; 4]) -> CoreResult<Option<([i64; 4], i8)>> {
    let q = p.map(|x| x as i128);
    let Some(&first) = q[..3].iter().find(|&&x| x != 0) else {
        return Ok(None);
    };
    let g = q
        .iter()
        .fold(0u128, |g, &x| gcd(g, x.unsigned_abs()))
        .max(1) as i128;
    let sign: i128 = if first > 0 { 1 } else { -1 };
    let mut out = [0i64; 4];
    for (o, &x) in out.iter_mut().zip(&q) {
        *o = i64::try_from(x / g * sign).map_err(|_| OVERFLOW)?;
    }
    Ok(Some((out, sign as i8)))
}

fn det3(m: [[i128; 3]; 3]) -> CoreResult<i128> {
    let c0 = sub(mul(m[1][1], m[2][2])?, mul(m[1][2], m[2][1])?)?;
    let c1 = sub(mul(m[1][0], m[2][2])?, mul(m[1][2], m[2][0])?)?;
    let c2 = sub(mul(m[1][0], m[2][1])?, mul(m[1][1], m[2][0])?)?;
    add(
        sub(mul(m[0][0], c0)?, mul(m[0][1], c1)?)?,
        mul(m[0][2], c2)?,
    )
}

/// The common point of three planes as reduced homogeneous integers `(X, Y, Z, W)`,
/// `W > 0` and `gcd(X, Y, Z, W) = 1` (so equal points have equal representations);
/// `None` if the planes are not independent.
pub(super) fn intersect(p: &[i64; 4], q: &[i64; 4], r: &[i64; 4]) -> CoreResult<Option<[i128; 4]>> {
    let rows = [p, q, r].map(|s| s.map(|x| x as i128));
    let m = rows.map(|s| [s[0], s[1], s[2]]);
    let w = det3(m)?;
    if w == 0 {
        return Ok(None);
    }
    let mut h = [0i128; 4];
    for (axis, slot) in h.iter_mut().take(3).enumerate() {
        let mut mc = m;
        for (row, src) in mc.iter_mut().zip(&rows) {
            row[axis] = -src[3];
        }
        *slot = det3(mc)?;
    }
    h[3] = w;
    if w < 0 {
        for x in h.iter_mut() {
            *x = -*x;
        }
    }
    let g = h.iter().fold(0u128, |g, &x| gcd(g, x.unsigned_abs()));
    if g > 1 {
        let g = g as i128;
        for x in h.iter_mut() {
            *x /= g;
        }
    }
    Ok(Some(h))
}

/// `a X + b Y + c Z + d W` (its sign is the side of the point, since `W > 0`).
pub(super) fn eval(p: &[i64; 4], h: &[i128; 4]) -> CoreResult<i128> {
    let mut s = mul(p[3] as i128, h[3])?;
    for axis in 0..3 {
        s = add(s, mul(p[axis] as i128, h[axis])?)?;
    }
    Ok(s)
}

/// A sign from [`side`]'s floating-point sum is certain when the sum exceeds this many
/// times the sum of its terms' magnitudes: rounding the four coefficients and vertex
/// coordinates, the four products and the three additions err by at most `6 u` of it
/// (`u = 2^-53`, about `1.1e-16`), so `9 u` leaves a margin.
const FILTER: f64 = 1e-15;

/// `h` rounded to `f64`, for the floating-point filter of [`side`].
pub(super) fn rounded(h: &[i128; 4]) -> [f64; 4] {
    h.map(|x| x as f64)
}

/// The sign of [`eval`]`(p, h)`, with `hf` = [`rounded`]`(h)`: from floating point where
/// its error cannot flip it (nearly every call: a vertex is rarely close to a plane it is
/// not on), else exactly. Never wrong, overflow or not: the exact path still checks.
#[inline]
pub(super) fn side(p: &[i64; 4], h: &[i128; 4], hf: &[f64; 4]) -> CoreResult<i8> {
    let t = [0, 1, 2, 3].map(|a| p[a] as f64 * hf[a]);
    let sum = t[3] + t[0] + t[1] + t[2];
    let size = t[0].abs() + t[1].abs() + t[2].abs() + t[3].abs();
    if sum.abs() > FILTER * size {
        return Ok(if sum > 0.0 { 1 } else { -1 });
    }
    // With coefficients below 2^35 and coordinates below 2^89 (the documented ranges are
    // 2^34 and 2^77) the products stay below 2^124 and their sum below 2^126: plain
    // `i128` arithmetic, without the checked multiplication's cost.
    let small = (0..4).all(|a| p[a].unsigned_abs() < 1 << 35 && hf[a].abs() < 2f64.powi(89));
    if small {
        let exact: i128 = (0..4).map(|a| p[a] as i128 * h[a]).sum();
        return Ok(exact.signum() as i8);
    }
    Ok(eval(p, h)?.signum() as i8)
}

/// All vertices of the cell complex, one per distinct exact point, with their rounded
/// coordinates. Sides of planes are evaluated exactly on demand ([`eval`]), so any number
/// of planes can be used.
#[derive(Debug, Default)]
pub(super) struct Vertices {
    pub coords: Vec<[i128; 4]>,
    /// `coords` rounded (see [`rounded`]).
    pub rounded: Vec<[f64; 4]>,
    pub approx: Vec<[f64; 3]>,
    index: HashMap<[i128; 4], u32>,
}

impl Vertices {
    /// The index of point `h` (reduced homogeneous), inserting it if it is new.
    pub fn get_or_insert(&mut self, h: [i128; 4]) -> CoreResult<u32> {
        if let Some(&v) = self.index.get(&h) {
            return Ok(v);
        }
        let v = u32::try_from(self.coords.len())
            .map_err(|_| CoreError::Internal("too many arrangement vertices".into()))?;
        let w = h[3] as f64;
        self.approx
            .push([h[0] as f64 / w, h[1] as f64 / w, h[2] as f64 / w]);
        self.coords.push(h);
        self.rounded.push(rounded(&h));
        self.index.insert(h, v);
        Ok(v)
    }

    /// The bounding box `(lo, hi)` of vertices `vs`, from their rounded coordinates.
    pub fn bounds(&self, vs: impl IntoIterator<Item = u32>) -> ([f64; 3], [f64; 3]) {
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for v in vs {
            let x = self.approx[v as usize];
            for a in 0..3 {
                lo[a] = lo[a].min(x[a]);
                hi[a] = hi[a].max(x[a]);
            }
        }
        (lo, hi)
    }

    /// The mean of vertices `vs` (rounded coordinates; the origin for none).
    pub fn centroid(&self, vs: &[u32]) -> [f64; 3] {
        let mut c = [0f64; 3];
        for &v in vs {
            for (ca, xa) in c.iter_mut().zip(self.approx[v as usize]) {
                *ca += xa;
            }
        }
        let n = vs.len().max(1) as f64;
        c.map(|ca| ca / n)
    }

    /// The sign of plane `p` at vertex `v`: `0` on it, `1` on its positive side, `-1` on its
    /// negative side.
    #[inline]
    pub fn side(&self, v: u32, p: &[i64; 4]) -> CoreResult<i8> {
        side(p, &self.coords[v as usize], &self.rounded[v as usize])
    }

    /// `t . x(v)` as the exact fraction `(t . (X, Y, Z), W)` of vertex `v`.
    fn along(&self, v: u32, t: &Vec3) -> CoreResult<(I256, I256)> {
        let h = &self.coords[v as usize];
        Ok((I256::from(dot(t, &[h[0], h[1], h[2]])?), I256::from(h[3])))
    }

    /// Compare vertices `u` and `v` along direction `t` exactly: `t . x(u)` vs `t . x(v)`.
    pub fn cmp_along(&self, u: u32, v: u32, t: &Vec3) -> CoreResult<std::cmp::Ordering> {
        let ((nu, wu), (nv, wv)) = (self.along(u, t)?, self.along(v, t)?);
        // W > 0, so cross-multiplying keeps the order; |t . X| < 2^120, W < 2^63.
        Ok((nu * wv).cmp(&(nv * wu)))
    }

    /// The direction from vertex `u` to vertex `v`, two distinct points of the line where
    /// planes `q` and `r` meet, as a reduced integer vector: `+-(n_q x n_r)`.
    pub fn edge_dir(&self, u: u32, v: u32, q: &[i64; 4], r: &[i64; 4]) -> CoreResult<Vec3> {
        let t = reduce(cross(&normal(q), &normal(r))?);
        if t == [0, 0, 0] {
            return Err(CoreError::Internal("an edge on two parallel planes".into()));
        }
        match self.cmp_along(u, v, &t)? {
            std::cmp::Ordering::Less => Ok(t),
            std::cmp::Ordering::Greater => Ok(t.map(|x| -x)),
            std::cmp::Ordering::Equal => {
                Err(CoreError::Internal(format!("edge {u}-{v} has no length")))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn canonical_form_and_intersection() {
        assert_eq!(
            canonical(&[-2, 0, 4, 6]).unwrap(),
            Some(([1, 0, -2, -3], -1))
        );
        assert_eq!(canonical(&[0, 3, 0, -9]).unwrap(), Some(([0, 1, 0, -3], 1)));
        assert_eq!(canonical(&[0, 0, 0, 5]).unwrap(), None);
        // x = 1, y = 2, x + y + 2 z = 0  ->  (1, 2, -3/2): (2, 4, -3, 2).
        let h = intersect(&[1, 0, 0, -1], &[0, 1, 0, -2], &[1, 1, 2, 0])
            .unwrap()
            .unwrap();
        assert_eq!(h, [2, 4, -3, 2]);
        assert_eq!(eval(&[1, 1, 2, 0], &h).unwrap(), 0);
        assert_eq!(
            intersect(&[1, 0, 0, 0], &[2, 0, 0, 1], &[0, 1, 0, 0]).unwrap(),
            None
        );
        // Coefficients at the documented limits stay exact.
        let big = [
            [(1 << 20) - 1, -(1 << 20) + 3, 7, 1 << 34],
            [5, (1 << 20) - 5, -(1 << 20), -(1 << 34) + 1],
            [-(1 << 20), 11, (1 << 20) - 7, 12345678901],
        ];
        let h = intersect(&big[0], &big[1], &big[2]).unwrap().unwrap();
        for p in &big {
            assert_eq!(eval(p, &h).unwrap(), 0);
        }
        // Beyond i128 the answer is an error, never a wrapped value.
        let huge = [i64::MAX, i64::MAX - 1, 3, i64::MAX];
        let r = intersect(
            &huge,
            &[1, i64::MAX, 0, i64::MAX],
            &[i64::MAX, 2, i64::MAX, 1],
        );
        assert!(matches!(r, Err(CoreError::Overflow(_))));
    }

    /// The filtered side against the exact sign of `eval`: at vertices of three random
    /// planes (coefficients up to the documented limits), for planes through the vertex,
    /// planes one unit of `d` off it (the closest a plane can pass without containing it)
    /// and random planes.
    #[test]
    fn filtered_side_is_the_exact_sign() {
        let mut rng = crate::testing::Rng(11);
        let mut checked = [0usize; 3];
        for round in 0..3000 {
            let (c, d) = if round % 2 == 0 {
                (1 << 20, 1 << 34)
            } else {
                (40, 4000)
            };
            let plane = |rng: &mut crate::testing::Rng| {
                [
                    rng.range(-c, c),
                    rng.range(-c, c),
                    rng.range(-c, c),
                    rng.range(-d, d),
                ]
            };
            let (p, q, r) = (plane(&mut rng), plane(&mut rng), plane(&mut rng));
            let Some(h) = intersect(&p, &q, &r).unwrap() else {
                continue;
            };
            let hf = rounded(&h);
            let mut near = p;
            for t in [p, q, r, plane(&mut rng)] {
                for shift in [0, 1, -1] {
                    near[..3].copy_from_slice(&t[..3]);
                    near[3] = t[3] + shift;
                    let want = eval(&near, &h).unwrap().signum() as i8;
                    assert_eq!(side(&near, &h, &hf).unwrap(), want, "{near:?} at {h:?}");
                    checked[(want + 1) as usize] += 1;
                }
            }
        }
        // Every sign was met, zeros included.
        assert!(checked.iter().all(|&n| n > 100), "{checked:?}");
    }
}
