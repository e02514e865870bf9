//! Digital surface: `VoxelGrid` -> oriented surfels with their bel adjacency.
//!
//! A surfel is the square between a set voxel (its *inner* voxel) and an unset
//! 6-neighbour (its *outer* voxel). Each surfel has exactly four edge-neighbours on the
//! surface: across each edge, take the concave neighbour if there is one, else the flat
//! one, else the convex one. The rule is symmetric, so the adjacency is an undirected
//! 4-regular graph, and every connected component of it is a closed orientable surface
//! ([`crate::topology`]). Where the surface touches itself (two set voxels sharing only
//! an edge) the concave-first rule joins the two sides: the surface separates an
//! 18-connected set from a 6-connected background, the (18, 6) pair of digital topology.
//! Voxels sharing only a vertex stay apart.

use crate::grid::VoxelGrid;
use crate::voxel::ColumnRuns;
use rayon::prelude::*;

/// Direction of a surfel: the unit step from its inner (set) voxel to its outer voxel.
/// 0: +x, 1: -x, 2: +y, 3: -y, 4: +z, 5: -z.
pub const DIRECTIONS: [[i64; 3]; 6] = [
    [1, 0, 0],
    [-1, 0, 0],
    [0, 1, 0],
    [0, -1, 0],
    [0, 0, 1],
    [0, 0, -1],
];

/// Oriented boundary faces between a set voxel and an unset 6-neighbour.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Surfels {
    /// Inner (set) voxel of each surfel.
    pub voxel: Vec<[i32; 3]>,
    /// Direction index (into `DIRECTIONS`) from the inner to the outer voxel.
    pub dir: Vec<u8>,
    /// The four edge-neighbours of each surfel on the surface (indices into the arrays),
    /// in the order of the tangent directions returned by `tangents(dir)`.
    pub neighbours: Vec<[u32; 4]>,
}

impl Surfels {
    pub fn len(&self) -> usize {
        self.voxel.len()
    }
    pub fn is_empty(&self) -> bool {
        self.voxel.is_empty()
    }
}

/// The four tangent direction indices of a surfel of direction `dir`.
pub fn tangents(dir: u8) -> [u8; 4] {
    match dir / 2 {
        0 => [2, 3, 4, 5],
        1 => [0, 1, 4, 5],
        _ => [0, 1, 2, 3],
    }
}

/// Opposite direction index.
pub fn opposite(dir: u8) -> u8 {
    dir ^ 1
}

fn step(v: [i64; 3], dir: u8) -> [i64; 3] {
    let d = DIRECTIONS[dir as usize];
    [v[0] + d[0], v[1] + d[1], v[2] + d[2]]
}

/// Sort key of a surfel: linear voxel index (x fastest) times 6 plus direction. Surfels
/// are enumerated in increasing key order, so a binary search finds any of them.
fn key([nx, ny]: [usize; 2], v: [i64; 3], dir: u8) -> u64 {
    let linear = v[0] as u64 + nx as u64 * (v[1] as u64 + ny as u64 * v[2] as u64);
    linear * 6 + dir as u64
}

/// 64 bits of the grid from linear bit `start` on (bit `m` of the result is voxel
/// `start + m`); bits before the first or past the last word read as 0.
#[inline]
fn bits_at(words: &[u64], start: i64) -> u64 {
    let (w, shift) = (start.div_euclid(64), start.rem_euclid(64) as u32);
    let word = |n: i64| {
        if n >= 0 && (n as usize) < words.len() {
            words[n as usize]
        } else {
            0
        }
    };
    if shift == 0 {
        word(w)
    } else {
        (word(w) >> shift) | (word(w + 1) << (64 - shift))
    }
}

/// The surfels of layer `k`, in (y, x, direction) order: per row, 64 voxels at a time,
/// the voxels that have an unset 6-neighbour are found by word operations and only
/// those are visited.
fn layer_surfels(grid: &VoxelGrid, k: usize) -> (Vec<[i32; 3]>, Vec<u8>) {
    let [nx, ny, nz] = grid.shape;
    let words = grid.words();
    let plane = (nx * ny) as i64;
    let (mut voxel, mut dir) = (Vec::new(), Vec::new());
    for j in 0..ny {
        for start in (0..nx).step_by(64) {
            let len = (nx - start).min(64);
            let valid = if len == 64 {
                u64::MAX
            } else {
                (1u64 << len) - 1
            };
            let n = (start + nx * (j + ny * k)) as i64;
            let here = bits_at(words, n) & valid;
            if here == 0 {
                continue;
            }
            // Neighbour bits in direction order +x, -x, +y, -y, +z, -z, with the voxels
            // beyond the grid's faces (in x, y and z) read as unset.
            let mut xp = bits_at(words, n + 1);
            if start + len == nx {
                xp &= !(1u64 << (len - 1));
            }
            let mut xm = bits_at(words, n - 1);
            if start == 0 {
                xm &= !1;
            }
            let yp = if j + 1 < ny {
                bits_at(words, n + nx as i64)
            } else {
                0
            };
            let ym = if j > 0 {
                bits_at(words, n - nx as i64)
            } else {
                0
            };
            let zp = if k + 1 < nz {
                bits_at(words, n + plane)
            } else {
                0
            };
            let zm = if k > 0 { bits_at(words, n - plane) } else { 0 };
            let outward = [xp, xm, yp, ym, zp, zm];
            let mut boundary = here & !(xp & xm & yp & ym & zp & zm);
            while boundary != 0 {
                let b = boundary.trailing_zeros();
                boundary &= boundary - 1;
                for (d, bits) in outward.iter().enumerate() {
                    if bits >> b & 1 == 0 {
                        voxel.push([(start + b as usize) as i32, j as i32, k as i32]);
                        dir.push(d as u8);
                    }
                }
            }
        }
    }
    (voxel, dir)
}

/// All surfels of `grid`, in increasing (z, y, x, direction) order, with their adjacency.
///
/// Complexity: `O(V / 64)` word operations to find the boundary voxels, then
/// `O(S log r)` for the adjacency (`S` surfels, `r` the most surfels in one row); layers and surfels are processed in
/// parallel (rayon), and the result does not depend on the thread count.
pub fn surfels(grid: &VoxelGrid) -> Surfels {
    let layers: Vec<(Vec<[i32; 3]>, Vec<u8>)> = (0..grid.shape[2])
        .into_par_iter()
        .map(|k| layer_surfels(grid, k))
        .collect();
    let mut out = Surfels::default();
    for (voxel, dir) in layers {
        out.voxel.extend(voxel);
        out.dir.extend(dir);
    }
    let index = SurfelIndex::new(&out, grid.shape);
    out.neighbours = index.neighbours(&out, 0..out.len(), |v| grid.get(v[0], v[1], v[2]));
    out
}

/// The surfels of the grid that `runs` describe, computed slab by slab of `slab` z-layers
/// without ever holding the whole grid: the same result as `surfels(&runs.grid())`.
/// Memory: the runs (they grow with the surface), one slab plus a halo layer on each
/// side, and the surfels. Two passes over the slabs: the surfels, then their adjacency
/// (a neighbour is at most one layer away).
pub fn surfels_by_slabs(runs: &ColumnRuns, slab: usize) -> Surfels {
    let [_, _, nz] = runs.shape();
    let slab = slab.max(1);
    let with_halo = |k0: usize, k1: usize| {
        let lo = k0.saturating_sub(1);
        (lo, runs.slab(lo, (k1 + 1).min(nz)))
    };
    let mut out = Surfels::default();
    let mut starts = Vec::new();
    for k0 in (0..nz).step_by(slab) {
        let k1 = (k0 + slab).min(nz);
        let (lo, grid) = with_halo(k0, k1);
        starts.push(out.len());
        let layers: Vec<(Vec<[i32; 3]>, Vec<u8>)> = (k0..k1)
            .into_par_iter()
            .map(|k| layer_surfels(&grid, k - lo))
            .collect();
        for (voxel, dir) in layers {
            out.voxel
                .extend(voxel.into_iter().map(|v| [v[0], v[1], v[2] + lo as i32]));
            out.dir.extend(dir);
        }
    }
    starts.push(out.len());
    let index = SurfelIndex::new(&out, runs.shape());
    let mut neighbours = Vec::with_capacity(out.len());
    for (n, k0) in (0..nz).step_by(slab).enumerate() {
        let (lo, grid) = with_halo(k0, (k0 + slab).min(nz));
        let local = |v: [i64; 3]| grid.get(v[0], v[1], v[2] - lo as i64);
        neighbours.extend(index.neighbours(&out, starts[n]..starts[n + 1], local));
    }
    out.neighbours = neighbours;
    out
}

/// Where each surfel is in the sorted list: its key, and the start of each row (y, z),
/// so that a neighbour is searched among the few surfels of its own row.
struct SurfelIndex {
    shape: [usize; 3],
    keys: Vec<u64>,
    row_start: Vec<usize>,
}

impl SurfelIndex {
    fn new(s: &Surfels, shape: [usize; 3]) -> Self {
        let [nx, ny, nz] = shape;
        let keys = s
            .voxel
            .par_iter()
            .zip(&s.dir)
            .map(|(v, &d)| key([nx, ny], v.map(|c| c as i64), d))
            .collect();
        let mut row_start = vec![0usize; ny * nz + 1];
        for v in &s.voxel {
            row_start[v[1] as usize + ny * v[2] as usize + 1] += 1;
        }
        for r in 0..ny * nz {
            row_start[r + 1] += row_start[r];
        }
        SurfelIndex {
            shape,
            keys,
            row_start,
        }
    }

    fn find(&self, v: [i64; 3], dir: u8) -> u32 {
        let [nx, ny, _] = self.shape;
        let row = v[1] as usize + ny * v[2] as usize;
        let (lo, hi) = (self.row_start[row], self.row_start[row + 1]);
        let at = self.keys[lo..hi]
            .binary_search(&key([nx, ny], v, dir))
            .expect("bel adjacency points at an existing surfel");
        (lo + at) as u32
    }

    /// The four neighbours of the surfels `range` of `s` (see the module documentation
    /// for the rule), reading the grid through `set` (whether a voxel is set).
    fn neighbours(
        &self,
        s: &Surfels,
        range: std::ops::Range<usize>,
        set: impl Fn([i64; 3]) -> bool + Sync,
    ) -> Vec<[u32; 4]> {
        s.voxel[range.clone()]
            .par_iter()
            .zip(&s.dir[range])
            .map(|(v, &d)| {
                let v = v.map(|c| c as i64);
                tangents(d).map(|t| {
                    let concave = step(step(v, t), d);
                    let flat = step(v, t);
                    if set(concave) {
                        self.find(concave, opposite(t))
                    } else if set(flat) {
                        self.find(flat, d)
                    } else {
                        self.find(v, t)
                    }
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid_of(shape: [usize; 3], set: &[[i64; 3]]) -> VoxelGrid {
        let mut g = VoxelGrid::new(shape);
        for v in set {
            g.set(v[0], v[1], v[2], true);
        }
        g
    }

    fn check_symmetric_4_regular(s: &Surfels) {
        for (a, nb) in s.neighbours.iter().enumerate() {
            for &b in nb {
                assert_ne!(b as usize, a, "surfel {a} is its own neighbour");
                assert!(
                    s.neighbours[b as usize].contains(&(a as u32)),
                    "adjacency {a} -> {b} is not symmetric"
                );
            }
        }
    }

    #[test]
    fn single_voxel_has_six_surfels_each_touching_four() {
        let s = surfels(&grid_of([3, 3, 3], &[[1, 1, 1]]));
        assert_eq!(s.len(), 6);
        check_symmetric_4_regular(&s);
        for (a, nb) in s.neighbours.iter().enumerate() {
            let mut dirs: Vec<u8> = nb.iter().map(|&b| s.dir[b as usize]).collect();
            dirs.sort();
            let mut expected: Vec<u8> = tangents(s.dir[a]).to_vec();
            expected.sort();
            assert_eq!(dirs, expected);
        }
    }

    #[test]
    fn box_surfel_count_matches_its_area() {
        let mut set = Vec::new();
        for k in 1..4 {
            for j in 1..5 {
                for i in 1..6 {
                    set.push([i, j, k]);
                }
            }
        }
        let s = surfels(&grid_of([7, 6, 5], &set));
        // 2 (5*4 + 5*3 + 4*3) unit squares.
        assert_eq!(s.len(), 2 * (20 + 15 + 12));
        check_symmetric_4_regular(&s);
    }

    #[test]
    fn word_scan_finds_exactly_the_boundary_faces() {
        // Brute force over every voxel and direction, on shapes whose rows straddle
        // words, with voxels on every face of the grid.
        let mut rng = crate::testing::Rng(99);
        for shape in [
            [70, 5, 4],
            [64, 3, 3],
            [130, 2, 3],
            [1, 1, 1],
            [3, 1, 2],
            [129, 1, 1],
        ] {
            for density in [2, 5, 9] {
                let mut grid = VoxelGrid::new(shape);
                for k in 0..shape[2] as i64 {
                    for j in 0..shape[1] as i64 {
                        for i in 0..shape[0] as i64 {
                            if rng.below(0, 10) < density {
                                grid.set(i, j, k, true);
                            }
                        }
                    }
                }
                let (mut voxel, mut dir) = (Vec::new(), Vec::new());
                for k in 0..shape[2] as i64 {
                    for j in 0..shape[1] as i64 {
                        for i in 0..shape[0] as i64 {
                            for d in 0..6u8 {
                                let o = step([i, j, k], d);
                                if grid.get(i, j, k) && !grid.get(o[0], o[1], o[2]) {
                                    voxel.push([i as i32, j as i32, k as i32]);
                                    dir.push(d);
                                }
                            }
                        }
                    }
                }
                let s = surfels(&grid);
                assert_eq!((&s.voxel, &s.dir), (&voxel, &dir), "shape {shape:?}");
                check_symmetric_4_regular(&s);
            }
        }
    }

    #[test]
    fn edge_touching_voxels_give_a_consistent_graph() {
        // Two voxels sharing only an edge, and a random blob: adjacency stays symmetric.
        let s = surfels(&grid_of([4, 4, 3], &[[1, 1, 1], [2, 2, 1]]));
        assert_eq!(s.len(), 12);
        check_symmetric_4_regular(&s);
        let mut set = Vec::new();
        let mut x: u64 = 12345;
        for k in 1..7 {
            for j in 1..7 {
                for i in 1..7 {
                    x = x
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    if x >> 62 != 0 {
                        set.push([i, j, k]);
                    }
                }
            }
        }
        check_symmetric_4_regular(&surfels(&grid_of([8, 8, 8], &set)));
    }
}
