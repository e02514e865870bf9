//! Topology of the digital surface: its connected components and, for each, the Euler
//! characteristic and genus, computed on the surfel complex of `surface::surfels`.
//!
//! # The complex
//!
//! Every surfel is a unit square (a face). Its four edges are glued to the four
//! neighbours of `Surfels::neighbours`; the adjacency is symmetric and a surfel never
//! shares two edges with another one (two distinct unit squares share at most one
//! edge), so every edge belongs to exactly two faces: `E = 2F`. A vertex of the
//! complex is *not* a pointel: it is a cycle of (surfel, corner) pairs obtained by
//! turning around a pointel through the glued edges (enter a surfel through one edge
//! of the corner, leave it through the other). Gluing squares edge to edge this way
//! always gives a closed surface, and a pointel where the surface touches itself
//! carries one vertex per sheet, so the fixed rule of the adjacency decides every
//! non-manifold voxel configuration once and consistently. Each surfel is oriented by
//! its outward normal (from the set to the unset voxel); the flat, convex (two faces of
//! the set inner voxel) and concave (two faces of the shared unset outer voxel) gluings
//! all induce opposite orientations on the shared edge, so every component is a closed
//! orientable surface and `euler = V - E + F = 2 - 2 genus`.
//!
//! What the rule means for the voxels: the concave-first choice joins two set voxels
//! that share only an edge (they are 18-adjacent) and never lets two unset voxels that
//! share only an edge or a vertex touch, so the surface is the boundary of the
//! 18-connected set against the 6-connected background. Two cubes sharing an edge are
//! one sphere (V = 14, E = 24, F = 12); two cubes sharing only a vertex are two spheres
//! (a pointel keeps one vertex per corner cycle). Each component is the set of surfels
//! between one 18-component of the set voxels and one 6-component of the background.
//! Locally, a pointel whose 2x2x2 block holds both set and unset voxels carries
//! `k18(set) + k6(unset) - 1` vertices (the numbers of 18-components of its set voxels
//! and of 6-components of its unset voxels inside the block); the tests use this as an
//! independent oracle of the Euler characteristic.
//!
//! The signed volume of a component is `sum (z + 1)` over its +z surfels minus
//! `sum z` over its -z surfels (divergence theorem with the field `(0, 0, z)`): the
//! number of voxels it encloses, positive when the set lies inside (the outer boundary
//! of a solid), negative when the set lies outside (the boundary of a cavity, `inner`).
//!
//! # Complexity
//!
//! O(S) time and memory for S surfels: a depth-first traversal of the surfel graph for
//! the components, one walk per vertex visiting each of the 4S corners once, and one
//! pass for the volumes. No hashing and no sorting.

use crate::surface::{tangents, Surfels, DIRECTIONS};

/// One connected component of the digital surface: a closed orientable surface.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SurfaceComponent {
    /// Smallest surfel index of the component; components are sorted by it.
    pub first: u32,
    /// Number of surfels (faces, F).
    pub surfels: usize,
    /// Number of vertices (V): cycles of surfel corners around a pointel.
    pub vertices: usize,
    /// Number of edges (E = 2F).
    pub edges: usize,
    /// Euler characteristic V - E + F (even).
    pub euler: i64,
    /// Genus (2 - euler) / 2: 0 for a sphere, 1 for a torus, ...
    pub genus: i64,
    /// Signed enclosed volume in voxels: positive for the outer boundary of a solid,
    /// negative for the boundary of a cavity.
    pub volume: i64,
    /// Whether the component bounds a cavity (the set lies outside it): `volume < 0`.
    pub inner: bool,
}

/// The two edge slots (indices into `tangents(dir)`) incident to corner `c`.
///
/// Corner `c` of a surfel with tangents `[a+, a-, b+, b-]` lies on the `+a` side if bit 0
/// of `c` is clear, on the `-a` side otherwise, and likewise for `b` with bit 1.
const CORNER_EDGES: [[usize; 2]; 4] = [[0, 2], [1, 2], [0, 3], [1, 3]];

/// Centre of surfel `f` in doubled coordinates and its two tangent axes.
#[inline]
fn frame(s: &Surfels, f: usize) -> ([i64; 3], usize, usize) {
    let v = s.voxel[f];
    let dir = s.dir[f];
    let d = DIRECTIONS[dir as usize];
    let centre = [0, 1, 2].map(|i| 2 * v[i] as i64 + 1 + d[i]);
    let t = tangents(dir);
    (centre, (t[0] / 2) as usize, (t[2] / 2) as usize)
}

/// Pointel of corner `c` of surfel `f`, in doubled coordinates.
#[inline]
fn corner_point(s: &Surfels, f: usize, c: usize) -> [i64; 3] {
    let (mut p, a, b) = frame(s, f);
    p[a] += if c & 1 == 0 { 1 } else { -1 };
    p[b] += if c & 2 == 0 { 1 } else { -1 };
    p
}

/// The corner of surfel `f` at pointel `p` (doubled coordinates); `p` must be one.
#[inline]
fn corner_at(s: &Surfels, f: usize, p: [i64; 3]) -> usize {
    let (q, a, b) = frame(s, f);
    debug_assert!(
        (0..3).all(|i| (p[i] - q[i]).abs() == if i == a || i == b { 1 } else { 0 }),
        "pointel {p:?} is not a corner of surfel {f}"
    );
    ((p[a] < q[a]) as usize) | (((p[b] < q[b]) as usize) << 1)
}

/// Connected components of the surface and their topology.
///
/// Returns the component id of every surfel and the components, numbered in increasing
/// order of their smallest surfel index.
///
/// Panics if the adjacency is not that of a closed surface (an asymmetric neighbour
/// list), which `surface::surfels` never produces.
pub fn components(s: &Surfels) -> (Vec<u32>, Vec<SurfaceComponent>) {
    let n = s.len();
    assert!(
        s.dir.len() == n && s.neighbours.len() == n,
        "inconsistent Surfels arrays"
    );
    const NONE: u32 = u32::MAX;

    // Components: depth-first traversal from each unlabelled surfel in index order.
    let mut comp = vec![NONE; n];
    let mut out: Vec<SurfaceComponent> = Vec::new();
    let mut stack: Vec<u32> = Vec::new();
    for start in 0..n {
        if comp[start] != NONE {
            continue;
        }
        let id = out.len() as u32;
        let mut size = 0usize;
        comp[start] = id;
        stack.push(start as u32);
        while let Some(f) = stack.pop() {
            size += 1;
            for &g in &s.neighbours[f as usize] {
                if comp[g as usize] == NONE {
                    comp[g as usize] = id;
                    stack.push(g);
                }
            }
        }
        out.push(SurfaceComponent {
            first: start as u32,
            surfels: size,
            vertices: 0,
            edges: 2 * size,
            euler: 0,
            genus: 0,
            volume: 0,
            inner: false,
        });
    }

    // Vertices: walk around each pointel, entering a surfel through one edge of the
    // corner and leaving through the other; every corner is visited exactly once.
    let mut visited = vec![false; 4 * n];
    for start in 0..4 * n {
        if visited[start] {
            continue;
        }
        out[comp[start / 4] as usize].vertices += 1;
        let (mut f, mut c) = (start / 4, start % 4);
        let mut exit = CORNER_EDGES[c][0];
        loop {
            visited[4 * f + c] = true;
            let g = s.neighbours[f][exit] as usize;
            let cg = corner_at(s, g, corner_point(s, f, c));
            let [e0, e1] = CORNER_EDGES[cg];
            exit = if s.neighbours[g][e0] as usize == f {
                e1
            } else {
                assert!(
                    s.neighbours[g][e1] as usize == f,
                    "surfel adjacency {f} -> {g} is not symmetric"
                );
                e0
            };
            (f, c) = (g, cg);
            if visited[4 * f + c] {
                assert!(
                    4 * f + c == start,
                    "corners around a pointel do not form a cycle at surfel {f}"
                );
                break;
            }
        }
    }

    // Signed volumes from the horizontal surfels.
    for f in 0..n {
        let z = s.voxel[f][2] as i64;
        let dv = match s.dir[f] {
            4 => z + 1,
            5 => -z,
            _ => continue,
        };
        out[comp[f] as usize].volume += dv;
    }

    for c in &mut out {
        c.euler = c.vertices as i64 - c.edges as i64 + c.surfels as i64;
        debug_assert!(c.euler % 2 == 0, "odd Euler characteristic {}", c.euler);
        c.genus = (2 - c.euler) / 2;
        c.inner = c.volume < 0;
    }
    (comp, out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::VoxelGrid;
    use crate::surface::surfels;
    use crate::testing::Rng;

    fn grid_of(shape: [usize; 3], set: &[[i64; 3]]) -> VoxelGrid {
        let mut g = VoxelGrid::new(shape);
        for v in set {
            g.set(v[0], v[1], v[2], true);
        }
        g
    }

    /// Voxels of the half-open box `lo..hi`.
    fn cuboid(lo: [i64; 3], hi: [i64; 3]) -> Vec<[i64; 3]> {
        let mut v = Vec::new();
        for k in lo[2]..hi[2] {
            for j in lo[1]..hi[1] {
                for i in lo[0]..hi[0] {
                    v.push([i, j, k]);
                }
            }
        }
        v
    }

    fn fill(g: &mut VoxelGrid, voxels: &[[i64; 3]], value: bool) {
        for v in voxels {
            g.set(v[0], v[1], v[2], value);
        }
    }

    /// Components of `g`, after checking them against every oracle below.
    fn analyse(g: &VoxelGrid) -> Vec<SurfaceComponent> {
        let s = surfels(g);
        let (comp, cs) = components(&s);
        check_all(g, &s, &comp, &cs);
        cs
    }

    fn genera(cs: &[SurfaceComponent]) -> Vec<(i64, bool)> {
        cs.iter().map(|c| (c.genus, c.inner)).collect()
    }

    // ---- oracles ------------------------------------------------------------------

    /// Brute-force components: union-find on the neighbour lists, relabelled by smallest
    /// surfel index.
    fn union_find_components(s: &Surfels) -> Vec<u32> {
        fn find(p: &mut [usize], mut x: usize) -> usize {
            while p[x] != x {
                p[x] = p[p[x]];
                x = p[x];
            }
            x
        }
        let mut parent: Vec<usize> = (0..s.len()).collect();
        for (a, nb) in s.neighbours.iter().enumerate() {
            for &b in nb {
                let (ra, rb) = (find(&mut parent, a), find(&mut parent, b as usize));
                parent[ra.max(rb)] = ra.min(rb);
            }
        }
        let mut label = vec![u32::MAX; s.len()];
        let mut next = 0;
        (0..s.len())
            .map(|a| {
                let r = find(&mut parent, a);
                if label[r] == u32::MAX {
                    label[r] = next;
                    next += 1;
                }
                label[r]
            })
            .collect()
    }

    /// Connected components of the voxels of a 2x2x2 block (bit `dx + 2 dy + 4 dz`)
    /// selected by `mask`, under 6-adjacency or 18-adjacency (inside a block: one or two
    /// differing coordinates).
    fn block_components(mask: u8, eighteen: bool) -> i64 {
        let mut seen = 0u8;
        let mut count = 0;
        for b in 0..8u8 {
            if mask >> b & 1 == 0 || seen >> b & 1 == 1 {
                continue;
            }
            count += 1;
            let mut stack = vec![b];
            seen |= 1 << b;
            while let Some(x) = stack.pop() {
                for y in 0..8u8 {
                    let diff = (x ^ y).count_ones();
                    let adjacent = diff == 1 || (eighteen && diff == 2);
                    if adjacent && mask >> y & 1 == 1 && seen >> y & 1 == 0 {
                        seen |= 1 << y;
                        stack.push(y);
                    }
                }
            }
        }
        count
    }

    /// Independent Euler characteristic of the whole surface: every pointel whose block
    /// is mixed carries k18(set) + k6(unset) - 1 vertices (the regions of its link on
    /// the sphere around it, minus one, are the corner cycles), so chi = V - F.
    fn pointel_euler(g: &VoxelGrid, faces: usize) -> i64 {
        let [nx, ny, nz] = g.shape.map(|n| n as i64);
        let mut v = 0;
        for k in 0..=nz {
            for j in 0..=ny {
                for i in 0..=nx {
                    let mut mask = 0u8;
                    for b in 0..8 {
                        let (dx, dy, dz) = (b & 1, b >> 1 & 1, b >> 2 & 1);
                        if g.get(i - 1 + dx, j - 1 + dy, k - 1 + dz) {
                            mask |= 1 << b;
                        }
                    }
                    if mask != 0 && mask != 255 {
                        v += block_components(mask, true) + block_components(!mask, false) - 1;
                    }
                }
            }
        }
        v - faces as i64
    }

    /// Labels of the voxels of the grid padded by one layer: set voxels by 18-connected
    /// components, unset ones by 6-connected components (the padding makes the outside
    /// one background component). Returns the labels and the index function.
    fn voxel_labels(g: &VoxelGrid) -> (Vec<u32>, impl Fn([i64; 3]) -> usize) {
        let [nx, ny, nz] = g.shape.map(|n| n as i64 + 2);
        let index = move |v: [i64; 3]| ((v[0] + 1) + nx * ((v[1] + 1) + ny * (v[2] + 1))) as usize;
        let mut label = vec![u32::MAX; (nx * ny * nz) as usize];
        let mut next = 0;
        let mut stack = Vec::new();
        for k in -1..nz - 1 {
            for j in -1..ny - 1 {
                for i in -1..nx - 1 {
                    if label[index([i, j, k])] != u32::MAX {
                        continue;
                    }
                    let value = g.get(i, j, k);
                    label[index([i, j, k])] = next;
                    stack.push([i, j, k]);
                    while let Some(v) = stack.pop() {
                        for d in 0..27 {
                            let o = [d % 3 - 1, d / 3 % 3 - 1, d / 9 - 1];
                            let nonzero = o.iter().filter(|&&x| x != 0).count();
                            if nonzero == 0 || nonzero > if value { 2 } else { 1 } {
                                continue;
                            }
                            let w = [v[0] + o[0], v[1] + o[1], v[2] + o[2]];
                            if (0..3).any(|a| w[a] < -1 || w[a] > [nx, ny, nz][a] - 2) {
                                continue;
                            }
                            if g.get(w[0], w[1], w[2]) == value && label[index(w)] == u32::MAX {
                                label[index(w)] = next;
                                stack.push(w);
                            }
                        }
                    }
                    next += 1;
                }
            }
        }
        (label, index)
    }

    /// Every check that does not need to know the expected shape.
    fn check_all(g: &VoxelGrid, s: &Surfels, comp: &[u32], cs: &[SurfaceComponent]) {
        // Components agree with union-find and are sorted by smallest surfel.
        assert_eq!(comp, union_find_components(s).as_slice());
        for (id, c) in cs.iter().enumerate() {
            assert_eq!(comp[c.first as usize], id as u32);
            assert!(comp[..c.first as usize].iter().all(|&x| x != id as u32));
            assert_eq!(c.surfels, comp.iter().filter(|&&x| x == id as u32).count());
            assert_eq!(c.edges, 2 * c.surfels);
            assert_eq!(c.euler, c.vertices as i64 - c.surfels as i64);
            assert_eq!(c.euler % 2, 0);
            assert!(c.euler <= 2 && c.genus >= 0);
            assert_eq!(c.euler, 2 - 2 * c.genus);
            assert_ne!(c.volume, 0);
            assert_eq!(c.inner, c.volume < 0);
        }
        // Total Euler characteristic against the pointel-configuration oracle.
        let total: i64 = cs.iter().map(|c| c.euler).sum();
        assert_eq!(total, pointel_euler(g, s.len()), "Euler characteristic");
        // Volumes add up to the number of set voxels.
        assert_eq!(cs.iter().map(|c| c.volume).sum::<i64>(), g.count() as i64);

        // Components are exactly the (18-component of the set, 6-component of the
        // background) pairs that touch, and each solid has one outer boundary.
        let (label, index) = voxel_labels(g);
        let mut pair = vec![None; cs.len()];
        for f in 0..s.len() {
            let v = s.voxel[f].map(|x| x as i64);
            let d = DIRECTIONS[s.dir[f] as usize];
            let o = [v[0] + d[0], v[1] + d[1], v[2] + d[2]];
            let p = (label[index(v)], label[index(o)]);
            let c = comp[f] as usize;
            assert_eq!(
                *pair[c].get_or_insert(p),
                p,
                "component spans two voxel pairs"
            );
        }
        let mut pairs: Vec<_> = pair.iter().map(|p| p.unwrap()).collect();
        pairs.sort();
        pairs.dedup();
        assert_eq!(pairs.len(), cs.len(), "two components share a voxel pair");
        let mut solids: Vec<u32> = pairs.iter().map(|p| p.0).collect();
        solids.dedup();
        assert_eq!(cs.iter().filter(|c| !c.inner).count(), solids.len());

        // `inner` against the topmost horizontal surfel: the inside lies below it.
        for (id, c) in cs.iter().enumerate() {
            let top = (0..s.len())
                .filter(|&f| comp[f] == id as u32 && s.dir[f] >= 4)
                .map(|f| (s.voxel[f][2] as i64 + (s.dir[f] == 4) as i64, s.dir[f]))
                .max()
                .unwrap();
            let all_same = (0..s.len()).all(|f| {
                comp[f] != id as u32
                    || s.dir[f] < 4
                    || s.voxel[f][2] as i64 + (s.dir[f] == 4) as i64 != top.0
                    || s.dir[f] == top.1
            });
            assert!(all_same, "mixed top level of component {id}");
            assert_eq!(c.inner, top.1 == 5, "inner flag of component {id}");
        }
    }

    /// The outward orientations of two glued surfels traverse their shared edge in
    /// opposite directions, so every component is orientable.
    fn check_orientable(s: &Surfels) {
        let oriented_edge = |f: usize, slot: usize| -> ([i64; 3], [i64; 3]) {
            let corners: Vec<usize> = (0..4)
                .filter(|c| CORNER_EDGES[*c].contains(&slot))
                .collect();
            let (p, q) = (
                corner_point(s, f, corners[0]),
                corner_point(s, f, corners[1]),
            );
            let (c, _, _) = frame(s, f);
            let n = DIRECTIONS[s.dir[f] as usize];
            let (u, w) = (
                [0, 1, 2].map(|i| p[i] - c[i]),
                [0, 1, 2].map(|i| q[i] - c[i]),
            );
            let cross = [
                u[1] * w[2] - u[2] * w[1],
                u[2] * w[0] - u[0] * w[2],
                u[0] * w[1] - u[1] * w[0],
            ];
            if cross[0] * n[0] + cross[1] * n[1] + cross[2] * n[2] > 0 {
                (p, q)
            } else {
                (q, p)
            }
        };
        for f in 0..s.len() {
            for slot in 0..4 {
                let g = s.neighbours[f][slot] as usize;
                let back = s.neighbours[g]
                    .iter()
                    .position(|&x| x as usize == f)
                    .unwrap();
                let (p, q) = oriented_edge(f, slot);
                assert_eq!(oriented_edge(g, back), (q, p), "surfels {f} and {g}");
            }
        }
    }

    // ---- shapes -------------------------------------------------------------------

    #[test]
    fn single_voxel_is_a_cube_sphere() {
        let cs = analyse(&grid_of([3, 3, 3], &[[1, 1, 1]]));
        assert_eq!(cs.len(), 1);
        let c = cs[0];
        assert_eq!((c.vertices, c.edges, c.surfels), (8, 12, 6));
        assert_eq!((c.euler, c.genus, c.volume, c.inner), (2, 0, 1, false));
    }

    #[test]
    fn box_is_a_sphere() {
        let cs = analyse(&grid_of([7, 6, 5], &cuboid([1, 1, 1], [6, 5, 4])));
        assert_eq!(cs.len(), 1);
        let c = cs[0];
        // Pointels on the boundary of a 5 x 4 x 3 box.
        let (a, b, h) = (5, 4, 3);
        let pointels = (a + 1) * (b + 1) * (h + 1) - (a - 1) * (b - 1) * (h - 1);
        assert_eq!(c.vertices, pointels);
        assert_eq!(c.surfels, 2 * (a * b + b * h + h * a));
        assert_eq!((c.genus, c.volume, c.inner), (0, 60, false));
    }

    #[test]
    fn square_rings_are_tori() {
        // 3 x 3 ring one voxel thick.
        let mut set = cuboid([1, 1, 1], [4, 4, 2]);
        set.retain(|v| *v != [2, 2, 1]);
        let cs = analyse(&grid_of([5, 5, 3], &set));
        assert_eq!(genera(&cs), [(1, false)]);
        assert_eq!(cs[0].euler, 0);
        // Thicker ring: 6 x 5 x 2 with a 2 x 1 hole.
        let mut set = cuboid([1, 1, 1], [7, 6, 3]);
        set.retain(|v| !(3..5).contains(&v[0]) || v[1] != 3);
        assert_eq!(genera(&analyse(&grid_of([8, 7, 4], &set))), [(1, false)]);
    }

    #[test]
    fn thick_box_with_two_and_three_holes() {
        let mut set = cuboid([1, 1, 1], [9, 5, 4]);
        set.retain(|v| !(v[1] == 2 && (v[0] == 2 || v[0] == 5)));
        let cs = analyse(&grid_of([10, 6, 5], &set));
        assert_eq!(genera(&cs), [(2, false)]);
        assert_eq!(cs[0].euler, -2);
        // A third hole along y, crossing none of the others.
        set.retain(|v| !(v[0] == 7 && v[2] == 2));
        assert_eq!(genera(&analyse(&grid_of([10, 6, 5], &set))), [(3, false)]);
    }

    #[test]
    fn hollow_box_has_an_inner_sphere() {
        let mut g = grid_of([7, 7, 7], &cuboid([1, 1, 1], [6, 6, 6]));
        fill(&mut g, &cuboid([2, 2, 2], [5, 5, 5]), false);
        let cs = analyse(&g);
        assert_eq!(genera(&cs), [(0, false), (0, true)]);
        assert_eq!((cs[0].volume, cs[1].volume), (125, -27));
        assert_eq!((cs[0].surfels, cs[1].surfels), (150, 54));
        // A solid blob floating in the cavity is an outer boundary again.
        g.set(3, 3, 3, true);
        let cs = analyse(&g);
        assert_eq!(genera(&cs), [(0, false), (0, true), (0, false)]);
        assert_eq!(
            cs.iter().map(|c| c.volume).collect::<Vec<_>>(),
            [125, -27, 1]
        );
    }

    #[test]
    fn hollow_torus_has_an_inner_torus() {
        // A thick square ring with a ring-shaped cavity inside: two tori.
        let mut g = grid_of([11, 11, 5], &cuboid([1, 1, 1], [10, 10, 4]));
        fill(&mut g, &cuboid([4, 4, 1], [7, 7, 4]), false);
        let mut cavity = cuboid([2, 2, 2], [9, 9, 3]);
        cavity.retain(|v| !(3..8).contains(&v[0]) || !(3..8).contains(&v[1]));
        fill(&mut g, &cavity, false);
        assert_eq!(genera(&analyse(&g)), [(1, false), (1, true)]);
    }

    #[test]
    fn cubes_sharing_an_edge_are_one_sphere() {
        // Concave-first joins 18-adjacent set voxels: one component, and each end of the
        // shared edge carries a single vertex (8 + 8 - 2).
        let cs = analyse(&grid_of([4, 4, 3], &[[1, 1, 1], [2, 2, 1]]));
        assert_eq!(cs.len(), 1);
        assert_eq!((cs[0].vertices, cs[0].edges, cs[0].surfels), (14, 24, 12));
        assert_eq!((cs[0].genus, cs[0].volume), (0, 2));
    }

    #[test]
    fn cubes_sharing_a_vertex_are_two_spheres() {
        let cs = analyse(&grid_of([4, 4, 4], &[[1, 1, 1], [2, 2, 2]]));
        assert_eq!(genera(&cs), [(0, false), (0, false)]);
        for c in &cs {
            assert_eq!((c.vertices, c.edges, c.surfels, c.volume), (8, 12, 6, 1));
        }
    }

    #[test]
    fn cavities_sharing_an_edge_or_a_vertex_stay_apart() {
        // The background is 6-connected: two unset voxels inside a solid that share only
        // an edge, or only a vertex, are two cavities.
        for hole in [[3, 3, 2], [3, 3, 3]] {
            let mut g = grid_of([6, 6, 6], &cuboid([1, 1, 1], [5, 5, 5]));
            fill(&mut g, &[[2, 2, 2], hole], false);
            let cs = analyse(&g);
            assert_eq!(genera(&cs), [(0, false), (0, true), (0, true)]);
            assert_eq!((cs[1].volume, cs[2].volume), (-1, -1));
        }
    }

    #[test]
    fn edge_chains_and_rings() {
        // Three cubes in a zigzag, consecutive ones sharing an edge: one sphere.
        let cs = analyse(&grid_of([5, 4, 3], &[[1, 1, 1], [2, 2, 1], [3, 1, 1]]));
        assert_eq!(genera(&cs), [(0, false)]);
        assert_eq!(cs[0].vertices, 24 - 4);
        // An L of three cubes, two of them sharing only an edge with the corner one's
        // neighbours: still one sphere.
        let cs = analyse(&grid_of([5, 5, 3], &[[1, 1, 1], [2, 1, 1], [3, 2, 1]]));
        assert_eq!(genera(&cs), [(0, false)]);
        // Four cubes around an empty column, each sharing an edge with the next: a ring,
        // so a torus (the column is a 6-connected tunnel).
        let ring = [[2, 1, 1], [1, 2, 1], [2, 3, 1], [3, 2, 1]];
        let cs = analyse(&grid_of([5, 5, 3], &ring));
        assert_eq!(genera(&cs), [(1, false)]);
        assert_eq!((cs[0].vertices, cs[0].surfels), (24, 24));
    }

    #[test]
    fn checkerboard_block_is_one_sphere_and_its_holes_four_cavities() {
        // The four even voxels of a 2x2x2 block touch pairwise along edges; the central
        // pointel carries one vertex per odd (unset) voxel, leaving a ball.
        let even: Vec<[i64; 3]> = cuboid([1, 1, 1], [3, 3, 3])
            .into_iter()
            .filter(|v| (v[0] + v[1] + v[2]) % 2 == 1)
            .collect();
        let cs = analyse(&grid_of([4, 4, 4], &even));
        assert_eq!(genera(&cs), [(0, false)]);
        // The complement inside a solid: four separate cavities.
        let mut g = grid_of([6, 6, 6], &cuboid([1, 1, 1], [5, 5, 5]));
        let odd: Vec<[i64; 3]> = cuboid([2, 2, 2], [4, 4, 4])
            .into_iter()
            .filter(|v| (v[0] + v[1] + v[2]) % 2 == 0)
            .collect();
        fill(&mut g, &odd, false);
        let cs = analyse(&g);
        assert_eq!(cs.len(), 5);
        assert!(cs.iter().all(|c| c.genus == 0));
        assert_eq!(cs.iter().filter(|c| c.inner).count(), 4);
    }

    #[test]
    fn empty_and_full_grids() {
        let (comp, cs) = components(&surfels(&VoxelGrid::new([3, 3, 3])));
        assert!(comp.is_empty() && cs.is_empty());
        // A full grid: its surface lies on the grid border (outside reads empty).
        let cs = analyse(&grid_of([3, 2, 4], &cuboid([0, 0, 0], [3, 2, 4])));
        assert_eq!(genera(&cs), [(0, false)]);
        assert_eq!(cs[0].volume, 24);
    }

    // ---- exhaustive and random ----------------------------------------------------

    #[test]
    fn every_small_block_configuration() {
        // Every configuration of a 2x2x3 block, standing free and carved out of a solid
        // (so that both the set and the background see every pointel configuration).
        for mask in 0u32..1 << 12 {
            let block: Vec<[i64; 3]> = (0..12)
                .filter(|b| mask >> b & 1 == 1)
                .map(|b| [b & 1, b >> 1 & 1, b >> 2])
                .collect();
            let free: Vec<[i64; 3]> = block
                .iter()
                .map(|v| [v[0] + 1, v[1] + 1, v[2] + 1])
                .collect();
            let g = grid_of([4, 4, 5], &free);
            let s = surfels(&g);
            let (comp, cs) = components(&s);
            check_all(&g, &s, &comp, &cs);
            check_orientable(&s);
            let mut g = grid_of([6, 6, 7], &cuboid([1, 1, 1], [5, 5, 6]));
            let carved: Vec<[i64; 3]> = block
                .iter()
                .map(|v| [v[0] + 2, v[1] + 2, v[2] + 2])
                .collect();
            fill(&mut g, &carved, false);
            let s = surfels(&g);
            let (comp, cs) = components(&s);
            check_all(&g, &s, &comp, &cs);
        }
    }

    #[test]
    fn random_blobs_match_the_oracles() {
        let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
        for _ in 0..400 {
            let shape = [0; 3].map(|_| rng.range(2, 8) as usize);
            // Densities from sparse (many touching pieces) to dense (cavities, tunnels).
            let density = rng.range(15, 85) as u64;
            let mut g = VoxelGrid::new(shape);
            for k in 0..shape[2] as i64 {
                for j in 0..shape[1] as i64 {
                    for i in 0..shape[0] as i64 {
                        if rng.next() % 100 < density {
                            g.set(i, j, k, true);
                        }
                    }
                }
            }
            let s = surfels(&g);
            let (comp, cs) = components(&s);
            check_all(&g, &s, &comp, &cs);
            check_orientable(&s);
        }
    }
}
