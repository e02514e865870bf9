//! Even-odd point-in-polygon tests in a face's plane: the facet stage asks, for the
//! lattice points of every face and for every surfel centre over its own face, whether
//! the point lies inside the face's outer loop and outside its holes.
//!
//! The arithmetic is that of the numpy test it replaced (the crossing test
//! `(a.y > y) != (b.y > y)`, then `x < a.x + (y - a.y) (b.x - a.x) / (b.y - a.y)`), in
//! the same order of operations, so that both give the same answer on every point,
//! points on an edge included; the numpy version is the oracle of
//! `tests/test_facet_model.py`.

use rayon::prelude::*;

/// Points at or above which the test runs on rayon's threads.
const PARALLEL_POINTS: usize = 4096;

/// Whether `point` is inside the loops (`xy[starts[k]..starts[k + 1]]` is loop `k`,
/// outer or hole, any orientation) by the even-odd rule.
fn inside(point: [f64; 2], xy: &[[f64; 2]], starts: &[usize]) -> bool {
    let [x, y] = point;
    let mut odd = false;
    for window in starts.windows(2) {
        let ring = &xy[window[0]..window[1]];
        for (i, a) in ring.iter().enumerate() {
            let b = ring[(i + 1) % ring.len()];
            if (a[1] > y) != (b[1] > y) {
                let at = a[0] + (y - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
                if x < at {
                    odd = !odd;
                }
            }
        }
    }
    odd
}

/// Whether each of `points` is inside the polygon with holes whose loops are
/// `xy[starts[k]..starts[k + 1]]` (even-odd rule; `starts` begins with 0).
pub fn inside_loops(points: &[[f64; 2]], xy: &[[f64; 2]], starts: &[usize]) -> Vec<bool> {
    if points.len() < PARALLEL_POINTS {
        points.iter().map(|&p| inside(p, xy, starts)).collect()
    } else {
        points.par_iter().map(|&p| inside(p, xy, starts)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_with_a_square_hole() {
        let xy = [
            [0.0, 0.0],
            [4.0, 0.0],
            [4.0, 4.0],
            [0.0, 4.0],
            [1.0, 1.0],
            [1.0, 3.0],
            [3.0, 3.0],
            [3.0, 1.0],
        ];
        let starts = [0, 4, 8];
        let points = [[0.5, 0.5], [2.0, 2.0], [3.5, 2.0], [5.0, 2.0], [-1.0, 2.0]];
        let got = inside_loops(&points, &xy, &starts);
        assert_eq!(got, vec![true, false, true, false, false]);
    }

    /// Whether `p` lies strictly inside the triangle (origin, a, b), counter-clockwise.
    fn in_fan_triangle(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> bool {
        let cross = |u: [f64; 2], v: [f64; 2], w: [f64; 2]| {
            (v[0] - u[0]) * (w[1] - u[1]) - (v[1] - u[1]) * (w[0] - u[0])
        };
        let o = [0.0, 0.0];
        cross(o, a, p) > 0.0 && cross(a, b, p) > 0.0 && cross(b, o, p) > 0.0
    }

    #[test]
    fn a_concave_star_matches_its_fan_of_triangles() {
        // Seven points: concave, so the count of crossings matters; star-shaped about the
        // origin, so it is the union of the triangles (origin, v_k, v_k+1).
        let xy: Vec<[f64; 2]> = (0..14)
            .map(|k| {
                let angle = k as f64 * std::f64::consts::PI / 7.0 + 0.1;
                let radius = if k % 2 == 0 { 3.0 } else { 1.2 };
                [radius * angle.cos(), radius * angle.sin()]
            })
            .collect();
        let starts = [0, xy.len()];
        // Enough points for the parallel path, none on an edge or a fan spoke (checked).
        let points: Vec<[f64; 2]> = (0..10_000)
            .map(|i| {
                [
                    (i % 100) as f64 * 0.0713 - 3.51,
                    (i / 100) as f64 * 0.0711 - 3.49,
                ]
            })
            .collect();
        let got = inside_loops(&points, &xy, &starts);
        for (p, &inside) in points.iter().zip(&got) {
            let fan = (0..xy.len()).any(|k| in_fan_triangle(*p, xy[k], xy[(k + 1) % xy.len()]));
            assert_eq!(inside, fan, "{p:?}");
        }
        assert!(got.iter().filter(|&&b| b).count() > 1000);
    }
}
