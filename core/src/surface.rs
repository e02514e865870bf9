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
fn key(grid: &VoxelGrid, v: [i64; 3], dir: u8) -> u64 {
    let [nx, ny, _] = grid.shape;
    let linear = v[0] as u64 + nx as u64 * (v[1] as u64 + ny as u64 * v[2] as u64);
    linear * 6 + dir as u64
}

/// All surfels of `grid`, in increasing (z, y, x, direction) order, with their adjacency.
///
/// Complexity: O(V) to scan the grid plus O(S log S) for the adjacency, S surfels.
pub fn surfels(grid: &VoxelGrid) -> Surfels {
    let [nx, ny, nz] = grid.shape;
    let mut out = Surfels::default();
    let mut keys = Vec::new();
    for k in 0..nz as i64 {
        for j in 0..ny as i64 {
            for i in 0..nx as i64 {
                if !grid.get(i, j, k) {
                    continue;
                }
                for dir in 0..6u8 {
                    let o = step([i, j, k], dir);
                    if !grid.get(o[0], o[1], o[2]) {
                        out.voxel.push([i as i32, j as i32, k as i32]);
                        out.dir.push(dir);
                        keys.push(key(grid, [i, j, k], dir));
                    }
                }
            }
        }
    }
    let find = |v: [i64; 3], dir: u8| -> u32 {
        keys.binary_search(&key(grid, v, dir))
            .expect("bel adjacency points at an existing surfel") as u32
    };
    out.neighbours = (0..out.voxel.len())
        .map(|s| {
            let v = out.voxel[s].map(|c| c as i64);
            let d = out.dir[s];
            tangents(d).map(|t| {
                let concave = step(step(v, t), d);
                let flat = step(v, t);
                if grid.get(concave[0], concave[1], concave[2]) {
                    find(concave, opposite(t))
                } else if grid.get(flat[0], flat[1], flat[2]) {
                    find(flat, d)
                } else {
                    find(v, t)
                }
            })
        })
        .collect();
    out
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
