//! The plane-fitting helpers of the recogniser against brute force: `rational_normal`,
//! `normal_near` and `digital_plane_spanning`.

use facetize_core::plane::{rational_normal, SurfelPlaneRecognizer};

fn unit(v: [f64; 3]) -> [f64; 3] {
    let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    v.map(|c| c / len)
}

fn cosine(a: [i64; 3], b: [f64; 3]) -> f64 {
    let a = unit(a.map(|c| c as f64));
    let b = unit(b);
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn gcd(a: i64, b: i64) -> i64 {
    if b == 0 {
        a.abs()
    } else {
        gcd(b, a % b)
    }
}

/// The surfels of the naive digital plane `0 <= n . p + mu < max|n|` over a square patch
/// of the two minor axes, with the dominant axis `k` solved for (direction `+k` or `-k`).
fn naive_patch(n: [i64; 3], mu: i64, half: i64) -> Vec<([i64; 3], u8)> {
    let k = (0..3).max_by_key(|&a| n[a].abs()).unwrap();
    let (i, j) = [(1, 2), (0, 2), (0, 1)][k];
    let big = n[k].abs();
    let dir = (2 * k + usize::from(n[k] < 0)) as u8;
    let mut out = Vec::new();
    for u in -half..=half {
        for v in -half..=half {
            // n_k x_k in [-mu - n_i u - n_j v, ... + big): exactly one x_k per column.
            let rest = n[i] * u + n[j] * v + mu;
            let x = (-rest).div_euclid(n[k]);
            let x = (0..3)
                .map(|d| x - 1 + d)
                .find(|&x| (0..big).contains(&(n[k] * x + rest)))
                .unwrap();
            let mut p = [0; 3];
            p[i] = u;
            p[j] = v;
            p[k] = x;
            out.push((p, dir));
        }
    }
    out
}

#[test]
fn rational_normal_is_the_smallest_within_the_tolerance() {
    let targets = [
        [0.31, -0.12, 0.94],
        [-0.7, 0.5, 0.1],
        [0.0, 0.0, -1.0],
        [0.577, 0.577, 0.578],
    ];
    for target in targets {
        for tolerance in [1e-2, 1e-3, 1e-4] {
            let n = rational_normal(target, tolerance).unwrap();
            assert!(
                cosine(n, target) >= tolerance.cos(),
                "{target:?} {tolerance}"
            );
            assert_eq!(gcd(gcd(n[0], n[1]), n[2]), 1, "{n:?} not reduced");
            let big = n.iter().map(|c| c.abs()).max().unwrap();
            // Brute force: no normal with a smaller largest component is close enough.
            for q in 1..big {
                for a in -q..=q {
                    for b in -q..=q {
                        for c in [q, -q] {
                            for m in [[a, b, c], [a, c, b], [c, a, b]] {
                                assert!(
                                    cosine(m, target) < tolerance.cos(),
                                    "{m:?} beats {n:?} for {target:?}"
                                );
                            }
                        }
                    }
                }
                if q > 60 {
                    break; // the brute force is quadratic per q: spot check the rest
                }
            }
        }
    }
    assert!(rational_normal([0.0, 0.0, 0.0], 1e-3).is_none());
    assert!(rational_normal([f64::NAN, 0.0, 1.0], 1e-3).is_none());
}

#[test]
fn normal_near_stays_in_the_preimage() {
    let truth = [5i64, -3, 17];
    let mut rec = SurfelPlaneRecognizer::new(1, 1);
    assert!(rec.extend_many(&naive_patch(truth, 4, 12)).unwrap());
    let real = truth.map(|c| c as f64);
    // Aimed at the true normal: the answer is within the tolerance and in the preimage.
    let near = rec.normal_near(real, 1e-3).unwrap();
    assert!(cosine(near, real) >= (1e-3f64).cos());
    assert!(rec.digital_plane_of(near).is_some());
    // Aimed far outside (20 degrees off): the answer is still in the preimage, and closer
    // to the aim than the simplest normal.
    let off = unit([0.29 + 0.35, -0.17, 0.94]);
    let aimed = rec.normal_near(off, 0.05).unwrap();
    assert!(
        rec.digital_plane_of(aimed).is_some(),
        "{aimed:?} not in the preimage"
    );
    let simplest = rec.simplest_normal().unwrap();
    assert!(cosine(aimed, off) >= cosine(simplest, off) - 1e-9);
    // A normal of the other orientation is refused.
    assert!(rec.normal_near([-5.0, 3.0, -17.0], 1e-3).is_none());
}

#[test]
fn digital_plane_spanning_matches_brute_force() {
    let truth = [2i64, 7, -11];
    let points = naive_patch(truth, 0, 9);
    let mut rec = SurfelPlaneRecognizer::new(1, 1);
    assert!(rec.extend_many(&points).unwrap());
    for n in [truth, [1, 3, -5], [0, 0, -1], [3, 10, -17]] {
        let (digital, bound) = rec.digital_plane_spanning(n).unwrap();
        assert_eq!(&digital[..3], &n[..]);
        let values: Vec<i64> = points
            .iter()
            .map(|(p, _)| n[0] * p[0] + n[1] * p[1] + n[2] * p[2] + digital[3])
            .collect();
        let (lo, hi) = (*values.iter().min().unwrap(), *values.iter().max().unwrap());
        let naive = n.iter().map(|c| c.abs()).max().unwrap();
        assert_eq!(lo, 0, "{n:?}: mu is not -min");
        assert_eq!(bound, naive.max(hi + 1), "{n:?}");
        // In the preimage exactly when the naive bound suffices.
        assert_eq!(rec.digital_plane_of(n).is_some(), hi < naive, "{n:?}");
    }
    assert!(rec.digital_plane_spanning([0, 0, 0]).is_none());
}
