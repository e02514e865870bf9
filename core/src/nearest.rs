//! Nearest surfel centres: a bucket grid over integer points (surfel centres in doubled
//! grid coordinates) for exact nearest-point and fixed-radius queries.
//!
//! The facet stage asks, for every vertex of a model (a few dozen to a few 10^4), how far
//! the nearest surfel centre is (the spike check and the report's checked distance) and
//! which surfels lie within a few voxels (the spike repair). The points lie on a surface,
//! so a dense grid of buckets a few voxels wide holds a handful of points per non-empty
//! bucket and a query visits a few rings of buckets; building it is a counting sort.

use rayon::prelude::*;

use crate::surface::DIRECTIONS;

/// Buckets allowed per point: keeps the dense bucket array near the point count however
/// large the grid's box is (a surface of `n` points in a box of side `L` has `n ~ L^2`).
const BUCKETS_PER_POINT: usize = 4;

/// Smallest bucket edge, in doubled units (two voxels).
const MIN_BUCKET: i64 = 4;

/// A bucket grid over integer points.
#[derive(Debug, Clone)]
pub struct PointIndex {
    points: Vec<[i64; 3]>,
    /// Corner of bucket (0, 0, 0) and the bucket edge, in the points' units.
    low: [i64; 3],
    edge: i64,
    dims: [usize; 3],
    /// Bucket `b` holds `order[starts[b]..starts[b + 1]]`.
    starts: Vec<u32>,
    order: Vec<u32>,
}

/// The surfel centres `2 voxel + 1 + direction` in doubled grid coordinates.
pub fn surfel_centres(voxel: &[[i32; 3]], dir: &[u8]) -> Vec<[i64; 3]> {
    voxel
        .iter()
        .zip(dir)
        .map(|(v, &d)| {
            let step = DIRECTIONS[d as usize];
            std::array::from_fn(|a| 2 * v[a] as i64 + 1 + step[a])
        })
        .collect()
}

fn squared(p: [i64; 3], q: [f64; 3]) -> f64 {
    (0..3).map(|a| (p[a] as f64 - q[a]).powi(2)).sum()
}

impl PointIndex {
    /// Index `points` (fewer than `u32::MAX`).
    pub fn new(points: Vec<[i64; 3]>) -> Self {
        let n = points.len();
        let mut low = [i64::MAX; 3];
        let mut high = [i64::MIN; 3];
        for p in &points {
            for a in 0..3 {
                low[a] = low[a].min(p[a]);
                high[a] = high[a].max(p[a]);
            }
        }
        if n == 0 {
            low = [0; 3];
            high = [0; 3];
        }
        let extent: [i64; 3] = std::array::from_fn(|a| high[a] - low[a] + 1);
        let budget = (BUCKETS_PER_POINT * n).max(1) as f64;
        let volume: f64 = extent.iter().map(|&e| e as f64).product();
        let mut edge = ((volume / budget).cbrt().ceil() as i64).max(MIN_BUCKET);
        let dims_for = |edge: i64| -> [usize; 3] {
            std::array::from_fn(|a| ((extent[a] + edge - 1) / edge) as usize)
        };
        // The cube root can round down by one bucket per axis: widen until it fits.
        while dims_for(edge).iter().product::<usize>() > budget as usize + 27 {
            edge += 1;
        }
        let dims = dims_for(edge);
        let mut index = PointIndex {
            points,
            low,
            edge,
            dims,
            starts: Vec::new(),
            order: Vec::new(),
        };
        index.fill();
        index
    }

    /// The number of points indexed.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether no point is indexed.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Counting sort of the points into their buckets.
    fn fill(&mut self) {
        let buckets = self.dims.iter().product::<usize>();
        let of: Vec<usize> = self
            .points
            .iter()
            .map(|&p| self.linear(self.bucket_of(p.map(|c| c as f64))))
            .collect();
        let mut starts = vec![0u32; buckets + 1];
        for &b in &of {
            starts[b + 1] += 1;
        }
        for b in 0..buckets {
            starts[b + 1] += starts[b];
        }
        let mut next = starts.clone();
        let mut order = vec![0u32; of.len()];
        for (i, &b) in of.iter().enumerate() {
            order[next[b] as usize] = i as u32;
            next[b] += 1;
        }
        self.starts = starts;
        self.order = order;
    }

    /// The bucket holding `q`, clamped into the grid (a point outside the box is as far
    /// from every bucket as its projection onto the box, or farther).
    fn bucket_of(&self, q: [f64; 3]) -> [i64; 3] {
        std::array::from_fn(|a| {
            let b = ((q[a] - self.low[a] as f64) / self.edge as f64).floor();
            (b.max(0.0) as i64).min(self.dims[a] as i64 - 1)
        })
    }

    fn linear(&self, b: [i64; 3]) -> usize {
        (b[0] as usize) + self.dims[0] * ((b[1] as usize) + self.dims[1] * (b[2] as usize))
    }

    /// The points of the buckets at Chebyshev distance exactly `ring` from `centre`.
    fn for_ring(&self, centre: [i64; 3], ring: i64, mut visit: impl FnMut(u32)) {
        let range = |a: usize| {
            let lo = (centre[a] - ring).max(0);
            let hi = (centre[a] + ring).min(self.dims[a] as i64 - 1);
            lo..=hi
        };
        for z in range(2) {
            for y in range(1) {
                let inner = (z - centre[2]).abs() < ring && (y - centre[1]).abs() < ring;
                let (first, last) = (*range(0).start(), *range(0).end());
                // Inside the ring's z and y span only the two ends of a row are on it.
                let (mut x, step) = if inner {
                    (centre[0] - ring, 2 * ring)
                } else {
                    (first, 1)
                };
                while x <= last {
                    if x >= first {
                        self.visit_bucket(self.linear([x, y, z]), &mut visit);
                    }
                    x += step;
                }
            }
        }
    }

    /// The points of bucket `b`.
    fn bucket(&self, b: usize) -> &[u32] {
        &self.order[self.starts[b] as usize..self.starts[b + 1] as usize]
    }

    fn visit_bucket(&self, b: usize, visit: &mut impl FnMut(u32)) {
        for &i in self.bucket(b) {
            visit(i);
        }
    }

    /// Rings needed to cover the whole grid from any bucket.
    fn max_ring(&self) -> i64 {
        self.dims.iter().copied().max().unwrap_or(1) as i64
    }

    /// The nearest point to `q`: `(squared distance, index)`; `None` without points.
    /// Ties go to the smallest index.
    pub fn nearest(&self, q: [f64; 3]) -> Option<(f64, u32)> {
        if self.points.is_empty() {
            return None;
        }
        let centre = self.bucket_of(q);
        let mut best: Option<(f64, u32)> = None;
        for ring in 0..=self.max_ring() {
            self.for_ring(centre, ring, |i| {
                let d = squared(self.points[i as usize], q);
                if best.is_none_or(|(bd, bi)| d < bd || (d == bd && i < bi)) {
                    best = Some((d, i));
                }
            });
            // Buckets beyond this ring are at least `ring` edges away from `q`.
            let reach = (ring * self.edge) as f64;
            if let Some((d, _)) = best {
                if d < reach * reach {
                    break;
                }
            }
        }
        best
    }

    /// Indices of the points within distance `radius` of `q` (inclusive), increasing.
    pub fn within(&self, q: [f64; 3], radius: f64) -> Vec<u32> {
        let mut found = Vec::new();
        if self.points.is_empty() || radius.is_nan() || radius < 0.0 {
            return found;
        }
        let centre = self.bucket_of(q);
        let rings = ((radius / self.edge as f64).ceil() as i64 + 1).min(self.max_ring());
        for ring in 0..=rings {
            self.for_ring(centre, ring, |i| {
                if squared(self.points[i as usize], q) <= radius * radius {
                    found.push(i);
                }
            });
        }
        found.sort_unstable();
        found
    }

    /// Whether some point lies within distance `radius` of `q` (inclusive, measured as
    /// `nearest` measures: the square root of the squared distance).
    pub fn any_within(&self, q: [f64; 3], radius: f64) -> bool {
        if self.points.is_empty() || radius.is_nan() || radius < 0.0 {
            return false;
        }
        // The buckets meeting the box of the ball around `q`.
        let low = self.bucket_of(q.map(|c| c - radius));
        let high = self.bucket_of(q.map(|c| c + radius));
        for z in low[2]..=high[2] {
            for y in low[1]..=high[1] {
                for x in low[0]..=high[0] {
                    if self
                        .bucket(self.linear([x, y, z]))
                        .iter()
                        .any(|&i| squared(self.points[i as usize], q).sqrt() <= radius)
                    {
                        return true;
                    }
                }
            }
        }
        false
    }

    /// `any_within` for many queries, in parallel.
    pub fn any_within_all(&self, queries: &[[f64; 3]], radius: f64) -> Vec<bool> {
        queries
            .par_iter()
            .map(|&q| self.any_within(q, radius))
            .collect()
    }

    /// `nearest` for many queries, in parallel: (distances, indices).
    pub fn nearest_all(&self, queries: &[[f64; 3]]) -> (Vec<f64>, Vec<u32>) {
        queries
            .par_iter()
            .map(|&q| match self.nearest(q) {
                Some((d, i)) => (d.sqrt(), i),
                None => (f64::INFINITY, u32::MAX),
            })
            .unzip()
    }

    /// `within` for each of many queries, in parallel: the found indices of query `i` are
    /// `found[starts[i]..starts[i + 1]]` (each list increasing).
    pub fn within_each(&self, queries: &[[f64; 3]], radius: f64) -> (Vec<usize>, Vec<u32>) {
        let lists: Vec<Vec<u32>> = queries
            .par_iter()
            .map(|&q| self.within(q, radius))
            .collect();
        let mut starts = Vec::with_capacity(lists.len() + 1);
        starts.push(0);
        for list in &lists {
            starts.push(starts.last().copied().unwrap_or(0) + list.len());
        }
        (starts, lists.concat())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic pseudo-random generator (xorshift) for the oracle tests.
    fn generator(seed: u64) -> impl FnMut() -> u64 {
        let mut state = seed;
        move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        }
    }

    fn brute_nearest(points: &[[i64; 3]], q: [f64; 3]) -> (f64, u32) {
        let mut best = (f64::INFINITY, u32::MAX);
        for (i, &p) in points.iter().enumerate() {
            let d = squared(p, q);
            if d < best.0 {
                best = (d, i as u32);
            }
        }
        best
    }

    /// Points on the faces of a box (a surface, like surfel centres) plus a few strays.
    fn surface_points(next: &mut impl FnMut() -> u64, n: usize) -> Vec<[i64; 3]> {
        (0..n)
            .map(|k| {
                let mut p: [i64; 3] = std::array::from_fn(|_| (next() % 200) as i64 - 50);
                if k % 50 != 0 {
                    let axis = (next() % 3) as usize;
                    p[axis] = if next().is_multiple_of(2) { -50 } else { 150 };
                }
                p
            })
            .collect()
    }

    #[test]
    fn any_within_matches_brute_force() {
        let mut next = generator(0x2545_f491_4f6c_dd1d);
        let points = surface_points(&mut next, 3000);
        let index = PointIndex::new(points.clone());
        let (mut near, mut far) = (0, 0);
        for k in 0..2000 {
            // Half the queries near a point (as lattice points of a face are), half anywhere.
            let q: [f64; 3] = if k % 2 == 0 {
                let p = points[(next() % points.len() as u64) as usize];
                std::array::from_fn(|a| p[a] as f64 + (next() % 1600) as f64 / 100.0 - 8.0)
            } else {
                std::array::from_fn(|_| (next() % 40_000) as f64 / 100.0 - 150.0)
            };
            let radius = (next() % 1200) as f64 / 100.0;
            let brute = points.iter().any(|&p| squared(p, q).sqrt() <= radius);
            assert_eq!(
                index.any_within(q, radius),
                brute,
                "query {q:?} radius {radius}"
            );
            near += brute as usize;
            far += !brute as usize;
        }
        assert!(near > 100 && far > 100, "{near} near, {far} far");
        // A point at exactly the radius counts.
        let p = points[7].map(|c| c as f64);
        assert!(index.any_within([p[0] + 3.0, p[1], p[2]], 3.0));
        assert!(!PointIndex::new(Vec::new()).any_within([0.0; 3], 5.0));
    }

    #[test]
    fn nearest_matches_brute_force() {
        let mut next = generator(0x9e37_79b9_7f4a_7c15);
        let points = surface_points(&mut next, 3000);
        let index = PointIndex::new(points.clone());
        for _ in 0..500 {
            // Queries inside, near and well outside the points' box.
            let q: [f64; 3] = std::array::from_fn(|_| (next() % 40_000) as f64 / 100.0 - 150.0);
            let (d, i) = index.nearest(q).unwrap();
            let (bd, bi) = brute_nearest(&points, q);
            assert_eq!(d, bd, "query {q:?}");
            assert_eq!(i, bi, "query {q:?}");
        }
    }

    #[test]
    fn within_matches_brute_force() {
        let mut next = generator(42);
        let points = surface_points(&mut next, 2000);
        let index = PointIndex::new(points.clone());
        for k in 0..200 {
            let q: [f64; 3] = std::array::from_fn(|_| (next() % 30_000) as f64 / 100.0 - 100.0);
            let radius = (k % 7) as f64 * 3.5;
            let want: Vec<u32> = (0..points.len() as u32)
                .filter(|&i| squared(points[i as usize], q) <= radius * radius)
                .collect();
            assert_eq!(index.within(q, radius), want, "query {q:?} radius {radius}");
        }
    }

    #[test]
    fn within_each_lists_each_query_s_within() {
        let mut next = generator(7);
        let points = surface_points(&mut next, 1500);
        let index = PointIndex::new(points);
        let queries: Vec<[f64; 3]> = (0..50)
            .map(|_| std::array::from_fn(|_| (next() % 30_000) as f64 / 100.0 - 100.0))
            .collect();
        let (starts, found) = index.within_each(&queries, 12.5);
        assert_eq!(starts.len(), queries.len() + 1);
        for (i, &q) in queries.iter().enumerate() {
            assert_eq!(found[starts[i]..starts[i + 1]], index.within(q, 12.5)[..]);
        }
        assert!(
            starts.windows(2).any(|w| w[1] > w[0]),
            "some query finds points"
        );
    }

    #[test]
    fn empty_and_single_point() {
        let empty = PointIndex::new(Vec::new());
        assert_eq!(empty.nearest([0.0; 3]), None);
        assert!(empty.within([0.0; 3], 10.0).is_empty());
        let one = PointIndex::new(vec![[3, 4, 0]]);
        assert_eq!(one.nearest([0.0; 3]), Some((25.0, 0)));
        assert_eq!(one.within([0.0; 3], 5.0), vec![0]);
        assert!(one.within([0.0; 3], 4.9).is_empty());
    }

    #[test]
    fn surfel_centres_are_doubled_face_centres() {
        // Voxel (1, 2, 3), +x face: centre (2 + 1 + 1, 4 + 1, 6 + 1); -z face.
        let dirs: Vec<u8> = (0..6).collect();
        let voxels = vec![[1, 2, 3]; 6];
        let centres = surfel_centres(&voxels, &dirs);
        for (c, d) in centres.iter().zip(&dirs) {
            let step = DIRECTIONS[*d as usize];
            for a in 0..3 {
                assert_eq!(c[a], [2, 4, 6][a] + 1 + step[a]);
            }
        }
    }
}
