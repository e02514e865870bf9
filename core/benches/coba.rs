//! COBA throughput on dense naive planes (plain `fn main`, run with
//! `cargo bench --bench coba`; `COBA_SIZES=200,500` picks the sizes).
//!
//! For each D: random primitive normal (a, b, c) with |a|, |b| <= c <= 3D, the D x D
//! patch z = ceil((mu - a x - b y) / c), points shuffled. Measured: batch recognition
//! (`is_digital_plane`, reduced initial domain, with and without MTO), incremental point
//! by point (shuffled order), incremental by rows (`extend_many`, row order), and the
//! rejection of the same set with one interior point moved by 2 along z.
//!
//! `COBA_POINTS=a.bin,b.bin` instead times the point sets in those files (raw
//! little-endian int64 triples, as `benchmarks/core.py --compare-rust` writes them):
//! `extend_many` on a new recogniser and batch recognition, axis unknown, best of 5, so
//! that the Python figures can be compared on identical inputs.

use facetize_core::plane::coba::{is_digital_plane, CobaRecognizer};
use facetize_core::plane::{Axis, PlaneKind, PlaneRecognizer};
use std::time::Instant;

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn range(&mut self, lo: i64, hi: i64) -> i64 {
        lo + (self.next() % ((hi - lo + 1) as u64)) as i64
    }
}

fn gcd(a: i64, b: i64) -> i64 {
    if b == 0 {
        a.abs()
    } else {
        gcd(b, a % b)
    }
}

fn plane(rng: &mut Rng, d: i64) -> Vec<Vec<[i64; 3]>> {
    let (a, b, c) = loop {
        let c = rng.range(1, 3 * d);
        let a = rng.range(-c, c);
        let b = rng.range(-c, c);
        if gcd(gcd(a, b), c) == 1 {
            break (a, b, c);
        }
    };
    let mu = rng.range(-c * d, c * d);
    (0..d)
        .map(|y| {
            (0..d)
                .map(|x| {
                    [
                        x,
                        y,
                        (mu - a * x - b * y).div_euclid(c)
                            + ((mu - a * x - b * y).rem_euclid(c) != 0) as i64,
                    ]
                })
                .collect()
        })
        .collect()
}

fn best<F: FnMut() -> usize>(reps: usize, mut f: F) -> (f64, usize) {
    let mut t = f64::INFINITY;
    let mut it = 0;
    for _ in 0..reps {
        let t0 = Instant::now();
        it = f();
        t = t.min(t0.elapsed().as_secs_f64());
    }
    (t, it)
}

/// Times the point sets of the files in `COBA_POINTS` (see the module documentation).
fn time_files(files: &str) {
    println!(
        "{:<40} {:>9} {:>16} {:>16}",
        "file", "points", "extend_many ms", "batch ms"
    );
    for file in files.split(',').filter(|f| !f.is_empty()) {
        let bytes = std::fs::read(file).unwrap_or_else(|e| panic!("{file}: {e}"));
        let values: Vec<i64> = bytes
            .chunks_exact(8)
            .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
            .collect();
        let pts: Vec<[i64; 3]> = values.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let (many, _) = best(5, || {
            let mut r = CobaRecognizer::new(PlaneKind::Naive, None, 1, 1).unwrap();
            std::hint::black_box(r.extend_many(&pts).unwrap());
            0
        });
        let (batch, _) = best(5, || {
            let r = CobaRecognizer::from_points(&pts, PlaneKind::Naive, None, 1, 1).unwrap();
            std::hint::black_box(r.is_some());
            0
        });
        println!(
            "{file:<40} {:>9} {:>16.3} {:>16.3}",
            pts.len(),
            many * 1e3,
            batch * 1e3
        );
    }
}

fn main() {
    if let Ok(files) = std::env::var("COBA_POINTS") {
        time_files(&files);
        return;
    }
    let sizes: Vec<i64> = std::env::var("COBA_SIZES")
        .ok()
        .map(|s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![200, 500, 1000, 4000]);
    let mut rng = Rng(2024);
    println!(
        "{:>5} {:>9} {:<28} {:>10} {:>12} {:>6}",
        "D", "points", "mode", "ms", "Mpoints/s", "iters"
    );
    for &d in &sizes {
        let trials = if d >= 4000 { 1 } else { 3 };
        let reps = if d >= 2000 { 1 } else { 3 };
        for _ in 0..trials {
            let rows = plane(&mut rng, d);
            let mut pts: Vec<[i64; 3]> = rows.iter().flatten().copied().collect();
            for i in (1..pts.len()).rev() {
                let j = (rng.next() % (i as u64 + 1)) as usize;
                pts.swap(i, j);
            }
            let n = pts.len();
            let report = |mode: &str, t: f64, it: usize| {
                println!(
                    "{:>5} {:>9} {:<28} {:>10.2} {:>12.1} {:>6}",
                    d,
                    n,
                    mode,
                    t * 1e3,
                    n as f64 / t / 1e6,
                    it
                );
            };
            let (t, it) = best(reps, || {
                let r = CobaRecognizer::from_points(&pts, PlaneKind::Naive, Some(Axis::Z), 1, 1)
                    .unwrap()
                    .unwrap();
                r.iterations()
            });
            report("batch z-major", t, it);
            let (t, it) = best(reps, || {
                let r = CobaRecognizer::from_points(&pts, PlaneKind::Naive, None, 1, 1)
                    .unwrap()
                    .unwrap();
                r.iterations()
            });
            report("batch axis unknown", t, it);
            let (t, it) = best(reps, || {
                let r = CobaRecognizer::new(PlaneKind::Naive, Some(Axis::Z), 1, 1)
                    .unwrap()
                    .with_mto(true);
                let mut r = r;
                assert!(r.extend_many(&pts).unwrap());
                r.iterations()
            });
            report("batch MTO full grid", t, it);
            let (t, it) = best(reps, || {
                let pl = is_digital_plane(&pts, PlaneKind::Naive, Some(Axis::Z), 1, 1)
                    .unwrap()
                    .unwrap();
                std::hint::black_box(pl);
                0
            });
            report("batch + plane()", t, it);
            let (t, it) = best(reps, || {
                let mut r = CobaRecognizer::new(PlaneKind::Naive, Some(Axis::Z), 1, 1).unwrap();
                for &p in &pts {
                    assert!(r.extend(p).unwrap());
                }
                r.iterations()
            });
            report("incremental points z-major", t, it);
            let (t, it) = best(reps, || {
                let mut r = CobaRecognizer::new(PlaneKind::Naive, None, 1, 1).unwrap();
                for &p in &pts {
                    assert!(r.extend(p).unwrap());
                }
                r.iterations()
            });
            report("incremental points unknown", t, it);
            let (t, it) = best(reps, || {
                let mut r = CobaRecognizer::new(PlaneKind::Naive, Some(Axis::Z), 1, 1)
                    .unwrap()
                    .with_extent(d as u64);
                for &p in &pts {
                    assert!(r.extend(p).unwrap());
                }
                r.iterations()
            });
            report("incremental points, extent", t, it);
            let (t, it) = best(reps, || {
                let mut r = CobaRecognizer::new(PlaneKind::Naive, Some(Axis::Z), 1, 1).unwrap();
                for row in &rows {
                    assert!(r.extend_many(row).unwrap());
                }
                r.iterations()
            });
            report("incremental rows", t, it);
            // Rejection: one interior point moved by 2 along z.
            let mut bad = pts.clone();
            let k = bad
                .iter()
                .position(|p| p[0] == d / 2 && p[1] == d / 2)
                .unwrap();
            bad[k][2] += 2;
            let (t, it) = best(reps, || {
                let r = CobaRecognizer::from_points(&bad, PlaneKind::Naive, Some(Axis::Z), 1, 1)
                    .unwrap();
                assert!(r.is_none());
                0
            });
            report("rejection batch z-major", t, it);
            let (t, it) = best(reps, || {
                let r = CobaRecognizer::from_points(&bad, PlaneKind::Naive, None, 1, 1).unwrap();
                assert!(r.is_none());
                0
            });
            report("rejection batch unknown", t, it);
        }
    }
}
