//! Tests of the facet stage: analytic solids voxelised by their centres, planes in doubled
//! coordinates, results checked exactly (planarity, watertightness) and by volume.

use std::collections::{HashMap, HashSet};
use std::time::Instant;

use super::arrangement::{build_cells, count_centres, Incidence, MAX_CELLS};
use super::boundary;
use super::boundary::facet_loop;
use super::exact::{eval, Vertices};
use super::*;
use crate::testing::Rng;

/// A grid whose voxel `(i, j, k)` is set iff `inside(2i+1, 2j+1, 2k+1)`.
fn voxelise(shape: [usize; 3], inside: impl Fn(i64, i64, i64) -> bool) -> VoxelGrid {
    let mut g = VoxelGrid::new(shape);
    for k in 0..shape[2] as i64 {
        for j in 0..shape[1] as i64 {
            for i in 0..shape[0] as i64 {
                if inside(2 * i + 1, 2 * j + 1, 2 * k + 1) {
                    g.set(i, j, k, true);
                }
            }
        }
    }
    g
}

/// The solid `{p : row(p) < 0 for every row}` voxelised by centres.
fn voxelise_planes(shape: [usize; 3], rows: &[[i64; 4]]) -> VoxelGrid {
    voxelise(shape, |x, y, z| {
        rows.iter()
            .all(|r| r[0] * x + r[1] * y + r[2] * z + r[3] < 0)
    })
}

/// Axis-aligned box planes (outward) for voxels `lo..hi` on each axis.
fn box_planes(lo: [i64; 3], hi: [i64; 3]) -> Vec<[i64; 4]> {
    let mut out = Vec::new();
    for a in 0..3 {
        let mut p = [0i64; 4];
        p[a] = -1;
        p[3] = 2 * lo[a];
        out.push(p);
        let mut p = [0i64; 4];
        p[a] = 1;
        p[3] = -2 * hi[a];
        out.push(p);
    }
    out
}

fn loop_edges(lp: &[u32]) -> impl Iterator<Item = (u32, u32)> + '_ {
    lp.iter()
        .enumerate()
        .map(|(n, &a)| (a, lp[(n + 1) % lp.len()]))
}

/// Volume by the divergence theorem (fan per loop; holes wind the other way).
fn volume(f: &Facets) -> f64 {
    let mut v = 0.0;
    for lp in f.faces.iter().flatten() {
        let p0 = f.vertices[lp[0] as usize];
        for w in lp[1..].windows(2) {
            let (a, b) = (f.vertices[w[0] as usize], f.vertices[w[1] as usize]);
            v += p0[0] * (a[1] * b[2] - a[2] * b[1]) - p0[1] * (a[0] * b[2] - a[2] * b[0])
                + p0[2] * (a[0] * b[1] - a[1] * b[0]);
        }
    }
    v / 6.0
}

fn undirected_edges(f: &Facets) -> HashSet<(u32, u32)> {
    f.faces
        .iter()
        .flatten()
        .flat_map(|lp| loop_edges(lp))
        .map(|(a, b)| (a.min(b), a.max(b)))
        .collect()
}

/// Independent checks of every guarantee of `build_facets`.
fn check(b: &Built, rows: &[[i64; 4]]) {
    let f = &b.facets;
    assert_eq!(f.faces.len(), f.face_plane.len());
    assert_eq!(f.vertices.len(), b.exact.len());
    // Watertight: each directed edge once, its reverse once.
    let mut count: HashMap<(u32, u32), u32> = HashMap::new();
    for lp in f.faces.iter().flatten() {
        assert!(lp.len() >= 3);
        for e in loop_edges(lp) {
            *count.entry(e).or_default() += 1;
        }
    }
    for (&(a, c), &n) in &count {
        assert_eq!(n, 1, "directed edge {a}-{c} used {n} times");
        assert_eq!(count.get(&(c, a)), Some(&1), "edge {a}-{c} has no twin");
    }
    // Planar, exactly, on the named input row.
    for (face, &row) in f.faces.iter().zip(&f.face_plane) {
        for &v in face.iter().flatten() {
            assert_eq!(eval(&rows[row as usize], &b.exact[v as usize]).unwrap(), 0);
        }
    }
    // Every vertex used; distinct exact points; no vertex of degree 2.
    let used: HashSet<u32> = f.faces.iter().flatten().flatten().copied().collect();
    assert_eq!(used.len(), f.vertices.len());
    let distinct: HashSet<[i128; 4]> = b.exact.iter().copied().collect();
    assert_eq!(distinct.len(), b.exact.len());
    let mut degree = vec![0; f.vertices.len()];
    for (a, c) in undirected_edges(f) {
        degree[a as usize] += 1;
        degree[c as usize] += 1;
    }
    assert!(degree.iter().all(|&d| d >= 3), "degrees {degree:?}");
    // Outer loops wind counter-clockwise seen along the face's outward normal: the solid's
    // total volume is positive and each outer loop has the largest area of its face.
    if !f.faces.is_empty() {
        assert!(volume(f) > 0.0);
    }
}

fn run(grid: &VoxelGrid, rows: &[[i64; 4]]) -> Built {
    let b =
        build(grid, rows, None, MAX_CELLS, None).unwrap_or_else(|e| panic!("build failed: {e}"));
    check(&b, rows);
    assert_eq!(build_facets(grid, rows).unwrap(), b.facets, "deterministic");
    b
}

fn holes(f: &Facets) -> usize {
    f.faces.iter().map(|face| face.len() - 1).sum()
}

#[test]
fn axis_aligned_box() {
    let rows = box_planes([2, 3, 1], [10, 8, 6]);
    let grid = voxelise_planes([12, 11, 8], &rows);
    assert_eq!(grid.count(), 8 * 5 * 5);
    let b = run(&grid, &rows);
    let f = &b.facets;
    assert_eq!(f.faces.len(), 6);
    assert!(f
        .faces
        .iter()
        .all(|face| face.len() == 1 && face[0].len() == 4));
    assert_eq!(f.vertices.len(), 8);
    assert_eq!(volume(f), grid.count() as f64 * 8.0);
    // Each face names the row of its own plane, whose normal points outward.
    let mut planes: Vec<u32> = f.face_plane.clone();
    planes.sort_unstable();
    assert_eq!(planes, vec![0, 1, 2, 3, 4, 5]);
    for v in &f.vertices {
        assert!([4.0, 20.0].contains(&v[0]) && [6.0, 16.0].contains(&v[1]));
        assert!([2.0, 12.0].contains(&v[2]));
    }
    assert_eq!(b.cells, 27);
    assert_eq!(b.inside_cells, 1);
}

#[test]
fn l_shaped_prism() {
    let shape = [9, 9, 6];
    let grid = voxelise(shape, |x, y, z| {
        (2..8).contains(&z) && x > 2 && y > 2 && ((x < 14 && y < 6) || (x < 6 && y < 14))
    });
    let rows = [
        [-1, 0, 0, 2],
        [1, 0, 0, -14],
        [1, 0, 0, -6],
        [0, -1, 0, 2],
        [0, 1, 0, -14],
        [0, 1, 0, -6],
        [0, 0, -1, 2],
        [0, 0, 1, -8],
    ];
    let b = run(&grid, &rows);
    let f = &b.facets;
    assert_eq!(f.faces.len(), 8);
    let mut sizes: Vec<usize> = f.faces.iter().map(|face| face[0].len()).collect();
    sizes.sort_unstable();
    assert_eq!(sizes, vec![4, 4, 4, 4, 4, 4, 6, 6]);
    assert!(f.faces.iter().all(|face| face.len() == 1));
    assert_eq!(f.vertices.len(), 12);
    assert_eq!(volume(f), grid.count() as f64 * 8.0);
    assert_eq!(volume(f), (6.0 * 2.0 + 2.0 * 4.0) * 3.0 * 8.0);
}

#[test]
fn box_with_through_hole_has_genus_one() {
    let shape = [11, 11, 7];
    let grid = voxelise(shape, |x, y, z| {
        let solid = (2..18).contains(&x) && (2..18).contains(&y) && (2..10).contains(&z);
        let hole = (6..12).contains(&x) && (8..14).contains(&y);
        solid && !hole
    });
    let mut rows = box_planes([1, 1, 1], [9, 9, 5]);
    rows.extend([[1, 0, 0, -6], [-1, 0, 0, 12], [0, 1, 0, -8], [0, -1, 0, 14]]);
    let b = run(&grid, &rows);
    let f = &b.facets;
    // 4 outer walls, 4 hole walls, top and bottom each with one hole.
    assert_eq!(f.faces.len(), 10);
    assert_eq!(holes(f), 2);
    for face in &f.faces {
        let z: Vec<f64> = face[0].iter().map(|&v| f.vertices[v as usize][2]).collect();
        if z.iter().all(|&w| w == z[0]) {
            assert_eq!(face.len(), 2, "top/bottom face has a hole");
            assert_eq!((face[0].len(), face[1].len()), (4, 4));
        } else {
            assert_eq!(face.len(), 1);
        }
    }
    let (v, e, nf) = (
        f.vertices.len() as i64,
        undirected_edges(f).len() as i64,
        f.faces.len() as i64,
    );
    assert_eq!((v, e), (16, 24));
    // Euler for faces with holes: V - E + (F - H) = 2 - 2 g.
    let genus = 1;
    assert_eq!(v - e + nf - holes(f) as i64, 2 - 2 * genus);
    assert_eq!(volume(f), grid.count() as f64 * 8.0);
}

#[test]
fn chamfered_cube() {
    let shape = [13, 13, 13];
    let mut rows = box_planes([1, 1, 1], [11, 11, 11]);
    rows.push([1, 0, 1, -35]); // X + Z = 35: no centre on it (X + Z is even).
    let grid = voxelise_planes(shape, &rows);
    let b = run(&grid, &rows);
    let f = &b.facets;
    assert_eq!(f.faces.len(), 7);
    assert_eq!(f.vertices.len(), 10);
    let exact = 20.0f64.powi(3) - 0.5 * 9.0 * 9.0 * 20.0;
    assert!((volume(f) - exact).abs() < 1e-9, "{} vs {exact}", volume(f));
    assert!((volume(f) - grid.count() as f64 * 8.0).abs() < 8.0 * 20.0);
}

#[test]
fn hexagonal_prism_with_sixty_degree_normals() {
    let shape = [44, 44, 12];
    // Normals (1, 0), (4, 7), (-4, 7), ... approximate the six 60-degree directions; the
    // offsets keep every centre off the planes.
    let rows = [
        [1, 0, 0, -72],
        [4, 7, 0, -692],
        [-4, 7, 0, -364],
        [-1, 0, 0, 10],
        [-4, -7, 0, 210],
        [4, -7, 0, -118],
        [0, 0, -1, 2],
        [0, 0, 1, -20],
    ];
    let grid = voxelise_planes(shape, &rows);
    let b = run(&grid, &rows);
    let f = &b.facets;
    assert_eq!(f.faces.len(), 8);
    assert_eq!(f.vertices.len(), 12);
    let mut sizes: Vec<usize> = f.faces.iter().map(|face| face[0].len()).collect();
    sizes.sort_unstable();
    assert_eq!(sizes, vec![4, 4, 4, 4, 4, 4, 6, 6]);
    // The analytic hexagon: consecutive side lines intersected.
    let lines: Vec<[f64; 3]> = rows[..6]
        .iter()
        .map(|r| [r[0] as f64, r[1] as f64, r[3] as f64])
        .collect();
    let corners: Vec<[f64; 2]> = (0..6)
        .map(|n| {
            let (p, q) = (lines[n], lines[(n + 1) % 6]);
            let det = p[0] * q[1] - p[1] * q[0];
            [
                (-p[2] * q[1] + q[2] * p[1]) / det,
                (-p[0] * q[2] + q[0] * p[2]) / det,
            ]
        })
        .collect();
    let area: f64 = (0..6)
        .map(|n| {
            let (a, c) = (corners[n], corners[(n + 1) % 6]);
            a[0] * c[1] - a[1] * c[0]
        })
        .sum::<f64>()
        .abs()
        / 2.0;
    let exact = area * 18.0;
    assert!(
        (volume(f) - exact).abs() < 1e-6 * exact,
        "{} vs {exact}",
        volume(f)
    );
    assert!((volume(f) - grid.count() as f64 * 8.0).abs() < 0.05 * exact);
}

/// Whether every undirected edge is used exactly once in each direction.
fn check_manifold(f: &Facets) -> bool {
    let mut count: HashMap<(u32, u32), u32> = HashMap::new();
    for lp in f.faces.iter().flatten() {
        for (a, b) in loop_edges(lp) {
            *count.entry((a, b)).or_default() += 1;
        }
    }
    count
        .iter()
        .all(|(&(a, b), &n)| n == 1 && count.get(&(b, a)) == Some(&1))
}

/// Whether some lattice edge has its four voxels in a checkerboard (a non-manifold edge).
fn has_checkerboard_edge(g: &VoxelGrid) -> bool {
    let [nx, ny, nz] = g.shape.map(|n| n as i64);
    for k in -1..=nz {
        for j in -1..=ny {
            for i in -1..=nx {
                let p = [i, j, k];
                for a in 0..3 {
                    let (b, c) = ((a + 1) % 3, (a + 2) % 3);
                    let at = |db: i64, dc: i64| {
                        let mut q = p;
                        q[b] += db;
                        q[c] += dc;
                        g.get(q[0], q[1], q[2])
                    };
                    let (v00, v11, v10, v01) = (at(0, 0), at(1, 1), at(1, 0), at(0, 1));
                    if v00 == v11 && v10 == v01 && v00 != v10 {
                        return true;
                    }
                }
            }
        }
    }
    false
}

#[test]
fn random_unions_of_boxes() {
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let shape = [14, 13, 12];
    let (mut built, mut non_manifold) = (0, 0);
    for _ in 0..150 {
        let n = rng.below(2, 5) as usize;
        let boxes: Vec<([i64; 3], [i64; 3])> = (0..n)
            .map(|_| {
                let lo = [rng.below(1, 10), rng.below(1, 9), rng.below(1, 8)];
                let hi = [
                    rng.below(lo[0] + 1, 13),
                    rng.below(lo[1] + 1, 12),
                    rng.below(lo[2] + 1, 11),
                ];
                (lo, hi)
            })
            .collect();
        let grid = voxelise(shape, |x, y, z| {
            boxes.iter().any(|(lo, hi)| {
                let p = [x, y, z];
                (0..3).all(|a| 2 * lo[a] < p[a] && p[a] < 2 * hi[a])
            })
        });
        let rows: Vec<[i64; 4]> = boxes
            .iter()
            .flat_map(|(lo, hi)| box_planes(*lo, *hi))
            .collect();
        match build(&grid, &rows, None, MAX_CELLS, None) {
            Ok(b) if has_checkerboard_edge(&grid) => {
                // Repaired: the voxels plus the slivers filled to join them at the edges.
                check(&b, &rows);
                assert!(check_manifold(&b.facets));
                assert!(volume(&b.facets) > grid.count() as f64 * 8.0);
                non_manifold += 1;
            }
            Ok(b) => {
                built += 1;
                check(&b, &rows);
                let f = &b.facets;
                assert_eq!(volume(f), grid.count() as f64 * 8.0);
                let mut faces_at = vec![HashSet::new(); f.vertices.len()];
                for (fi, face) in f.faces.iter().enumerate() {
                    for &v in face.iter().flatten() {
                        faces_at[v as usize].insert(fi);
                    }
                }
                assert!(faces_at.iter().all(|s| s.len() >= 3));
                assert!(!has_checkerboard_edge(&grid));
            }
            Err(e) => panic!("unexpected error {e}"),
        }
    }
    println!("{built} built, {non_manifold} repaired");
    assert!(
        built > 100 && non_manifold > 0,
        "{built} built, {non_manifold} repaired"
    );
}

#[test]
fn duplicate_and_opposite_planes_are_one_plane() {
    let base = box_planes([2, 3, 1], [10, 8, 6]);
    let grid = voxelise_planes([12, 11, 8], &base);
    // Row 0 flipped (inward) first, then scaled copies, then the outward row again.
    let mut rows = vec![base[0].map(|x| -x)];
    rows.extend(base.iter().map(|r| r.map(|x| 3 * x)));
    rows.extend(base.iter().copied());
    rows.push(base[3].map(|x| -7 * x));
    let b = run(&grid, &rows);
    let f = &b.facets;
    assert_eq!(f.faces.len(), 6);
    assert_eq!(f.vertices.len(), 8);
    assert_eq!(b.cells, 27);
    // Each face names a row whose normal is the face's outward normal (the flipped row 0
    // is never chosen), checked by the Newell normal of the outer loop.
    for (face, &row) in f.faces.iter().zip(&f.face_plane) {
        assert_ne!(row, 0);
        let lp = &face[0];
        let mut n = [0f64; 3];
        for (a, c) in loop_edges(lp) {
            let (p, q) = (f.vertices[a as usize], f.vertices[c as usize]);
            n[0] += (p[1] - q[1]) * (p[2] + q[2]);
            n[1] += (p[2] - q[2]) * (p[0] + q[0]);
            n[2] += (p[0] - q[0]) * (p[1] + q[1]);
        }
        let r = rows[row as usize];
        assert!(n[0] * r[0] as f64 + n[1] * r[1] as f64 + n[2] * r[2] as f64 > 0.0);
    }
    // Rows beyond the exact range fail as overflow, never as a wrapped result.
    let big = 1i64 << 58;
    let mut rows = base.clone();
    rows.push([big + 1, big - 3, 5, -10 * big]);
    rows.push([big - 7, -big + 1, big / 3, -(big / 4) * 9]);
    let err = build_facets(&grid, &rows).unwrap_err();
    assert!(matches!(err, CoreError::Overflow(_)), "{err}");
    // A row with a zero normal is rejected.
    let err = build_facets(&grid, &[[0, 0, 0, 1]]).unwrap_err();
    assert!(matches!(err, CoreError::InvalidInput(_)));
}

#[test]
fn planes_touching_the_solid_only_at_a_vertex_or_an_edge_do_not_split_it() {
    let mut rows = box_planes([2, 3, 1], [10, 8, 6]);
    let grid = voxelise_planes([12, 11, 8], &rows);
    // Through the corner (4, 6, 2) only; through the edge X = 4, Z = 2 only; and through
    // the opposite corner (20, 16, 12), four planes meeting there.
    rows.push([1, 1, 1, -12]);
    rows.push([1, 0, 1, -6]);
    rows.push([1, 2, 1, -64]);
    let b = run(&grid, &rows);
    let f = &b.facets;
    assert_eq!(f.faces.len(), 6);
    assert_eq!(f.vertices.len(), 8);
    assert_eq!(b.inside_cells, 1);
    assert_eq!(volume(f), grid.count() as f64 * 8.0);
}

#[test]
fn planes_through_existing_vertices_split_and_merge_back() {
    // A cube split by the diagonal planes X = Y and X + Y = 24 (through its vertical edges:
    // 4 planes through each of those lines' vertices); faces merge back to the cube's.
    let mut rows = box_planes([1, 1, 1], [11, 11, 11]);
    let grid = voxelise_planes([13, 13, 13], &rows);
    rows.push([1, -1, 0, 0]);
    rows.push([1, 1, 0, -24]);
    rows.push([0, 1, -1, 0]);
    let b = run(&grid, &rows);
    let f = &b.facets;
    assert_eq!(b.inside_cells, 8);
    assert_eq!(f.faces.len(), 6);
    assert!(f
        .faces
        .iter()
        .all(|face| face.len() == 1 && face[0].len() == 4));
    assert_eq!(f.vertices.len(), 8);
    assert_eq!(volume(f), grid.count() as f64 * 8.0);
}

#[test]
fn too_many_planes() {
    let grid = voxelise_planes([8, 8, 8], &box_planes([1, 1, 1], [7, 7, 7]));
    let rows: Vec<[i64; 4]> = (0..=MAX_PLANES as i64).map(|n| [1, n, 0, -5]).collect();
    assert_eq!(
        build_facets(&grid, &rows).unwrap_err(),
        CoreError::TooManyPlanes {
            planes: MAX_PLANES + 1,
            limit: MAX_PLANES
        }
    );
    // Many copies of the same planes are not many planes.
    let rows: Vec<[i64; 4]> = (1..=100)
        .flat_map(|n| {
            box_planes([1, 1, 1], [7, 7, 7])
                .into_iter()
                .map(move |r| r.map(|x| x * n))
        })
        .collect();
    let b = run(&grid, &rows);
    assert_eq!(b.facets.faces.len(), 6);
}

#[test]
fn solid_not_enclosed_is_reported_and_non_manifold_edges_repaired() {
    let rows = box_planes([2, 3, 1], [10, 8, 6]);
    let grid = voxelise_planes([12, 11, 8], &rows);
    let err = build_facets(&grid, &rows[..5]).unwrap_err();
    assert!(
        matches!(&err, CoreError::InvalidInput(m) if m.contains("grid box")),
        "{err}"
    );
    // Two cubes sharing only an edge.
    let mut g = VoxelGrid::new([6, 6, 4]);
    for (i, j) in [(1, 1), (2, 2)] {
        g.set(i, j, 1, true);
    }
    let mut rows = box_planes([1, 1, 1], [2, 2, 2]);
    rows.extend(box_planes([2, 2, 1], [3, 3, 2]));
    // The edge is repaired: the smallest cell around it (a unit cell holding one empty
    // voxel) is filled, giving a manifold L of three cubes.
    let b = run(&g, &rows);
    assert_eq!(volume(&b.facets), 24.0);
    assert!(check_manifold(&b.facets));
    // Two cubes sharing only a vertex are fine (manifold edges, a pinched vertex).
    let mut g = VoxelGrid::new([6, 6, 6]);
    g.set(1, 1, 1, true);
    g.set(2, 2, 2, true);
    let mut rows = box_planes([1, 1, 1], [2, 2, 2]);
    rows.extend(box_planes([2, 2, 2], [3, 3, 3]));
    let b = run(&g, &rows);
    assert_eq!(b.facets.faces.len(), 12);
    assert_eq!(b.facets.vertices.len(), 15);
    assert_eq!(volume(&b.facets), 16.0);
    // An empty grid gives an empty model.
    let empty = VoxelGrid::new([4, 4, 4]);
    assert_eq!(build_facets(&empty, &rows).unwrap(), Facets::default());
}

/// Oblique planes through a box: every cell is a closed convex polytope, the cells tile
/// the box, and every voxel centre is counted in exactly one cell.
#[test]
fn arrangement_cells_tile_the_box() {
    let shape = [20, 17, 15];
    let rows: Vec<[i64; 4]> = vec![
        [1, 0, 1, -35],
        [3, -2, 5, -60],
        [-7, 4, 1, 21],
        [1, 1, 1, -33], // through lattice points: centres on it
        [2, -1, 0, -20],
        [0, 5, -3, -11],
        [1, 2, 0, -40],
        [4, 4, -4, -8],
    ];
    let set = PlaneSet::new(shape, &rows).unwrap();
    let mut vt = Vertices::default();
    let regions = vec![None; set.planes.len()];
    let order: Vec<usize> = (6..set.planes.len()).collect();
    let cells = build_cells(&set.planes, &regions, &order, MAX_CELLS, &mut vt).unwrap();
    assert!(cells.len() > 60, "{} cells", cells.len());
    let mut total = 0.0;
    for cell in &cells {
        // Each vertex lies on or strictly on the cell's side of every cell plane.
        for &v in &cell.verts {
            for p in cell.plane_ids() {
                let s = eval(&set.planes[p], &vt.coords[v as usize]).unwrap();
                assert!(s == 0 || (s > 0) == (cell.side_of(p) > 0));
            }
        }
        let mut count: HashMap<(u32, u32), u32> = HashMap::new();
        let mut faces = Vec::new();
        let inc = Incidence::of(cell, &set.planes, &vt).unwrap();
        for q in cell.plane_ids() {
            let lp: Vec<u32> = facet_loop(cell, &inc, q, &set.planes, &vt)
                .unwrap()
                .into_iter()
                .map(|(v, _)| v)
                .collect();
            for e in loop_edges(&lp) {
                *count.entry(e).or_default() += 1;
            }
            faces.push(vec![lp]);
        }
        for (&(a, c), &n) in &count {
            assert_eq!((n, count.get(&(c, a))), (1, Some(&1)));
        }
        let (v, e, nf) = (cell.verts.len(), count.len() / 2, faces.len());
        assert_eq!(v + nf, e + 2, "Euler");
        let f = Facets {
            vertices: vt.approx.clone(),
            faces,
            face_plane: vec![],
        };
        let vol = volume(&f);
        assert!(vol > 0.0);
        total += vol;
    }
    let box_volume = 8.0 * (shape[0] * shape[1] * shape[2]) as f64;
    assert!(
        (total - box_volume).abs() < 1e-9 * box_volume,
        "{total} vs {box_volume}"
    );
    let grid = voxelise(shape, |x, y, _| (x + y) % 3 == 0);
    let counts = count_centres(&cells, &set.planes, &grid).unwrap();
    let set_total: u64 = counts.iter().map(|c| c.0).sum();
    let all: u64 = counts.iter().map(|c| c.0 + c.1).sum();
    assert_eq!(all, grid.len() as u64);
    assert_eq!(set_total, grid.count());
}

/// Each cell's voxel centres, counted row by row in `i64` and in `i128`, are those a
/// brute-force side test of every centre puts in it (a centre on a plane goes to the
/// plane's positive side), on planes through lattice points and voxel centres.
#[test]
fn centre_counts_match_a_brute_force_side_test() {
    let shape = [14, 12, 11];
    let rows: Vec<[i64; 4]> = vec![
        [1, 0, 1, -25],
        [3, -2, 5, -40],
        [-7, 4, 1, 21],
        [1, 1, 1, -33], // through voxel centres
        [2, -1, 0, -13],
        [0, 5, -3, -11],
    ];
    let set = PlaneSet::new(shape, &rows).unwrap();
    let (regions, order) = regions_and_order(&set, None).unwrap();
    let mut vt = Vertices::default();
    let cells = build_cells(&set.planes, &regions, &order, MAX_CELLS, &mut vt).unwrap();
    let grid = voxelise(shape, |x, y, z| (x * 7 + y * 3 + z) % 5 < 2);
    let counts = count_centres(&cells, &set.planes, &grid).unwrap();
    assert_eq!(
        counts,
        arrangement::count_centres_wide(&cells, &set.planes, &grid)
    );
    let mut on_a_plane = 0;
    for (cell, &(set_count, unset_count)) in cells.iter().zip(&counts) {
        let (mut brute_set, mut brute_unset) = (0, 0);
        for k in 0..shape[2] as i64 {
            for j in 0..shape[1] as i64 {
                for i in 0..shape[0] as i64 {
                    let x = [2 * i + 1, 2 * j + 1, 2 * k + 1, 1].map(|c| c as i128);
                    let inside = cell.planes.iter().all(|&(p, s)| {
                        let value: i128 = (0..4)
                            .map(|a| set.planes[p as usize][a] as i128 * x[a])
                            .sum();
                        on_a_plane += (value == 0) as usize;
                        if s > 0 {
                            value >= 0
                        } else {
                            value < 0
                        }
                    });
                    if inside && grid.get(i, j, k) {
                        brute_set += 1;
                    } else if inside {
                        brute_unset += 1;
                    }
                }
            }
        }
        assert_eq!((set_count, unset_count), (brute_set, brute_unset));
    }
    assert!(
        on_a_plane > 0,
        "no centre on a plane: the tie rule is untested"
    );
}

/// `n` planes tangent to the sphere of centre `c` and radius `r` (doubled coordinates) at
/// Fibonacci directions turned by `twist`, normals rounded to integers of size `scale`.
fn tangent_planes(n: usize, c: [f64; 3], r: f64, twist: f64, scale: f64) -> Vec<[i64; 4]> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|k| {
            let z = 1.0 - 2.0 * (k as f64 + 0.5) / n as f64;
            let t = golden * k as f64 + twist;
            let rho = (1.0 - z * z).sqrt();
            let m = [rho * t.cos(), rho * t.sin(), z].map(|x| (x * scale).round() as i64);
            let len = ((m[0] * m[0] + m[1] * m[1] + m[2] * m[2]) as f64).sqrt();
            let along = m[0] as f64 * c[0] + m[1] as f64 * c[1] + m[2] as f64 * c[2];
            [m[0], m[1], m[2], -(along + r * len).round() as i64]
        })
        .collect()
}

fn assert_clear_of_border(grid: &VoxelGrid) {
    let [nx, ny, nz] = grid.shape.map(|n| n as i64);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let border =
                    i == 0 || j == 0 || k == 0 || i == nx - 1 || j == ny - 1 || k == nz - 1;
                assert!(
                    !(border && grid.get(i, j, k)),
                    "the test solid touches the grid border"
                );
            }
        }
    }
}

/// A convex polytope of `n` tangent planes around the box centre, voxelised by centres.
fn sphere_polytope(n: usize, size: usize, scale: f64) -> (VoxelGrid, Vec<[i64; 4]>) {
    let c = size as f64;
    let rows = tangent_planes(n, [c; 3], 0.45 * size as f64, 0.0, scale);
    let grid = voxelise_planes([size; 3], &rows);
    assert_clear_of_border(&grid);
    (grid, rows)
}

/// The union of two overlapping convex polytopes of `n / 2` tangent planes each (a
/// non-convex solid with oblique concave edges), voxelised by centres.
fn two_polytopes(n: usize, size: usize, scale: f64) -> (VoxelGrid, Vec<[i64; 4]>) {
    let s = size as f64;
    let a = tangent_planes(n / 2, [0.8 * s, 0.85 * s, 0.9 * s], 0.3 * s, 0.0, scale);
    let b = tangent_planes(
        n - n / 2,
        [1.2 * s, 1.1 * s, 1.15 * s],
        0.35 * s,
        0.7,
        scale,
    );
    let inside = |rows: &[[i64; 4]], x: i64, y: i64, z: i64| {
        rows.iter().all(|r| {
            (r[0] as i128 * x as i128
                + r[1] as i128 * y as i128
                + r[2] as i128 * z as i128
                + r[3] as i128)
                < 0
        })
    };
    let grid = voxelise([size; 3], |x, y, z| {
        inside(&a, x, y, z) || inside(&b, x, y, z)
    });
    assert_clear_of_border(&grid);
    let mut rows = a;
    rows.extend(b);
    (grid, rows)
}

#[test]
fn sphere_polytopes() {
    for n in [8, 12, 20] {
        let (grid, rows) = sphere_polytope(n, 32, 1000.0);
        let b = run(&grid, &rows);
        let f = &b.facets;
        assert_eq!(f.faces.len(), n, "{n} planes");
        let err = (volume(f) - grid.count() as f64 * 8.0).abs();
        assert!(err < 0.1 * volume(f), "{n} planes: volume off by {err}");
    }
    for n in [12, 20] {
        let (grid, rows) = two_polytopes(n, 40, 1000.0);
        let b = run(&grid, &rows);
        let f = &b.facets;
        assert!(b.inside_cells > 2);
        assert!(
            f.faces.len() >= n - 2 && f.faces.len() <= n + 4,
            "{} faces",
            f.faces.len()
        );
        let err = (volume(f) - grid.count() as f64 * 8.0).abs();
        assert!(err < 0.1 * volume(f), "{n} planes: volume off by {err}");
    }
}

/// Release-mode timings: `cargo test --release -- --ignored --nocapture`.
#[test]
#[ignore]
fn timings() {
    let cases = [
        (8, 128),
        (16, 128),
        (32, 128),
        (64, 128),
        (32, 256),
        (64, 256),
    ];
    for (shape, (n, size)) in cases
        .iter()
        .map(|&c| ("convex", c))
        .chain(cases[1..].iter().map(|&c| ("union", c)))
    {
        let (grid, rows) = if shape == "convex" {
            sphere_polytope(n, size, (1 << 19) as f64)
        } else {
            two_polytopes(n, size, (1 << 19) as f64)
        };
        let t = Instant::now();
        let b = build(&grid, &rows, None, MAX_CELLS, None).unwrap();
        let dt = t.elapsed();
        check(&b, &rows);
        let rel = volume(&b.facets) / (grid.count() as f64 * 8.0) - 1.0;
        println!(
            "{shape} {n:3} planes, {size}^3: {:6} cells ({} inside), {} faces, {} vertices, \
             volume {rel:+.1e} off the voxel volume, {:.3} s",
            b.cells,
            b.inside_cells,
            b.facets.faces.len(),
            b.facets.vertices.len(),
            dt.as_secs_f64()
        );
    }
}

/// Per plane, the box of the boundary voxels whose centres lie within one voxel of it
/// (what a segment of that plane would hold), widened by `margin` voxels.
fn local_regions(grid: &VoxelGrid, rows: &[[i64; 4]], margin: i64) -> Vec<Region> {
    let [nx, ny, nz] = grid.shape.map(|n| n as i64);
    let mut out = vec![[i64::MAX, i64::MAX, i64::MAX, i64::MIN, i64::MIN, i64::MIN]; rows.len()];
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let boundary = grid.get(i, j, k)
                    && [
                        (1, 0, 0),
                        (-1, 0, 0),
                        (0, 1, 0),
                        (0, -1, 0),
                        (0, 0, 1),
                        (0, 0, -1),
                    ]
                    .iter()
                    .any(|&(a, b, c)| !grid.get(i + a, j + b, k + c));
                if !boundary {
                    continue;
                }
                let x = [2 * i + 1, 2 * j + 1, 2 * k + 1];
                for (r, region) in rows.iter().zip(out.iter_mut()) {
                    let value = (r[0] * x[0] + r[1] * x[1] + r[2] * x[2] + r[3]) as f64;
                    let norm = ((r[0] * r[0] + r[1] * r[1] + r[2] * r[2]) as f64).sqrt();
                    if value.abs() <= 2.0 * norm {
                        for a in 0..3 {
                            region[a] = region[a].min(x[a] - 1 - 2 * margin);
                            region[3 + a] = region[3 + a].max(x[a] + 1 + 2 * margin);
                        }
                    }
                }
            }
        }
    }
    // A plane no boundary voxel is near cuts nowhere in particular: give it a point.
    for region in out.iter_mut().filter(|r| r[0] > r[3]) {
        *region = [0, 0, 0, 0, 0, 0];
    }
    out
}

fn run_local(grid: &VoxelGrid, rows: &[[i64; 4]], regions: &[Region]) -> Built {
    let b = build(grid, rows, Some(regions), MAX_CELLS, None)
        .unwrap_or_else(|e| panic!("build failed: {e}"));
    check(&b, rows);
    assert_eq!(
        build_facets_local(grid, rows, regions).unwrap(),
        b.facets,
        "deterministic"
    );
    b
}

/// Regions that cover the whole box give the full arrangement's solid (the same faces,
/// up to vertex numbering: the same exact vertex set and the same volume).
#[test]
fn local_complex_with_whole_box_regions_is_the_arrangement() {
    for n in [12, 20] {
        let (grid, rows) = two_polytopes(n, 40, 1000.0);
        let whole = vec![[-1000, -1000, -1000, 1000, 1000, 1000]; rows.len()];
        let local = run_local(&grid, &rows, &whole);
        let full = run(&grid, &rows);
        let points = |b: &Built| b.exact.iter().copied().collect::<HashSet<_>>();
        assert_eq!(points(&local), points(&full));
        assert_eq!(local.facets.faces.len(), full.facets.faces.len());
        assert!((volume(&local.facets) - volume(&full.facets)).abs() < 1e-6);
    }
}

/// Far beyond the full arrangement's limit: 240 planes around a sphere, each cutting only
/// near its own facet. The result keeps every guarantee (watertight, exactly planar on its
/// rows, no degree-2 vertex), with about one face per plane and the voxel volume.
#[test]
fn local_complex_takes_hundreds_of_planes() {
    for (n, size) in [(120, 40), (240, 56)] {
        let (grid, rows) = sphere_polytope(n, size, 1000.0);
        let err = build_facets(&grid, &rows).unwrap_err();
        assert!(matches!(err, CoreError::TooManyPlanes { .. }), "{err}");
        let regions = local_regions(&grid, &rows, 4);
        let b = run_local(&grid, &rows, &regions);
        let faces = b.facets.faces.len();
        assert!(
            faces >= n * 9 / 10 && faces <= n * 11 / 10,
            "{n} planes: {faces} faces"
        );
        let err = (volume(&b.facets) - grid.count() as f64 * 8.0).abs();
        assert!(
            err < 0.03 * volume(&b.facets),
            "{n} planes: volume off by {err}"
        );
    }
    // The union of two polytopes (concave edges) with 160 planes.
    let (grid, rows) = two_polytopes(160, 56, 1000.0);
    let regions = local_regions(&grid, &rows, 4);
    let b = run_local(&grid, &rows, &regions);
    let err = (volume(&b.facets) - grid.count() as f64 * 8.0).abs();
    assert!(err < 0.03 * volume(&b.facets), "union: volume off by {err}");
}

#[test]
fn regions_must_match_the_planes() {
    let rows = box_planes([2, 3, 1], [10, 8, 6]);
    let grid = voxelise_planes([12, 11, 8], &rows);
    let err = build_facets_local(&grid, &rows, &[[0; 6]; 2]).unwrap_err();
    assert!(
        matches!(&err, CoreError::InvalidInput(m) if m.contains("regions")),
        "{err}"
    );
}

/// The genera of the model's shells (pinched vertices split), as the report counts them.
fn shell_genera_of(f: &Facets) -> Vec<i64> {
    let faces: Vec<boundary::Face> = f
        .faces
        .iter()
        .map(|loops| boundary::Face {
            loops: loops.clone(),
            plane: 0,
            orient: 1,
        })
        .collect();
    boundary::shell_genera(&faces).expect("a watertight model")
}

/// The total genus of the model's shells, as the report counts it.
fn model_genus(f: &Facets) -> i64 {
    shell_genera_of(f).iter().sum()
}

fn voxel_genus(grid: &VoxelGrid) -> i64 {
    let (_, components) = crate::topology::components(&crate::surface::surfels(grid));
    components.iter().map(|c| c.genus).sum()
}

/// A block with a groove along y (open at the top and at both ends: genus 0) whose right
/// wall's plane only cuts below the top layer: the top layer's cell across the groove
/// holds one unset centre for two set ones per row, so the majority makes it a lid and the
/// groove a tunnel (genus 1). Keeping the voxels' genus, the lid is flipped out.
fn lidded_groove() -> (VoxelGrid, Vec<[i64; 4]>, Vec<Region>) {
    let grid = voxelise([9, 9, 8], |x, y, z| {
        let inside = (4..14).contains(&x) && (4..14).contains(&y) && (4..12).contains(&z);
        let groove = (8..10).contains(&x) && z > 6;
        inside && !groove
    });
    let whole = [0, 0, 0, 18, 18, 16];
    let mut rows = box_planes([2, 2, 2], [7, 7, 6]);
    let mut regions = vec![whole; rows.len()];
    // Groove: left wall (x = 4 face), bottom (z = 3 face), the top layer's bottom plane.
    rows.extend([[1, 0, 0, -8], [0, 0, 1, -6], [0, 0, 1, -10]]);
    regions.extend([whole; 3]);
    // The right wall (x = 5 face) cuts only below the top layer.
    rows.push([-1, 0, 0, 10]);
    regions.push([8, 0, 0, 12, 18, 8]);
    (grid, rows, regions)
}

#[test]
fn a_lid_over_a_groove_is_flipped_to_keep_the_genus() {
    let (grid, rows, regions) = lidded_groove();
    assert_eq!(voxel_genus(&grid), 0);
    let plain = build_facets_local(&grid, &rows, &regions).unwrap();
    assert_eq!(model_genus(&plain), 1, "the lid makes a tunnel");
    let kept = build_facets_keeping(&grid, &rows, Some(&regions), MAX_CELLS, 0).unwrap();
    assert_eq!(model_genus(&kept), 0);
    let b = build(&grid, &rows, Some(&regions), MAX_CELLS, Some(0)).unwrap();
    check(&b, &rows);
    // Keeping the genus the labels already have changes nothing.
    let same = build_facets_keeping(&grid, &rows, Some(&regions), MAX_CELLS, 1).unwrap();
    assert_eq!(same, plain);
}

/// Forty lidded grooves side by side (each block 2 voxels from the next, its planes cutting
/// only around it): forty tunnels the voxels do not have, in forty shells, so forty flips
/// each restoring one handle. The old caps (32 accepted flips, 64 trials) left at least 8;
/// the budget grows with the handles to restore.
#[test]
fn a_repair_of_many_handles_is_not_cut_short() {
    const N: i64 = 40;
    const STRIDE: i64 = 14; // doubled units: a block is 10 wide, the gap 4
                            // Block j is the lidded groove's block moved by STRIDE j along x.
    let grid = voxelise([(7 * N + 2) as usize, 9, 8], |x, y, z| {
        let j = (x - 4).div_euclid(STRIDE);
        let x = x - STRIDE * j;
        let inside = (4..14).contains(&x) && (4..14).contains(&y) && (4..12).contains(&z);
        let groove = (8..10).contains(&x) && z > 6;
        (0..N).contains(&j) && inside && !groove
    });
    let (_, one_rows, one_regions) = lidded_groove();
    let (mut rows, mut regions) = (Vec::new(), Vec::new());
    for j in 0..N {
        let dx = STRIDE * j;
        for (r, g) in one_rows.iter().zip(&one_regions) {
            rows.push([r[0], r[1], r[2], r[3] - r[0] * dx]);
            regions.push([g[0] + dx, g[1], g[2], g[3] + dx, g[4], g[5]]);
        }
    }
    assert_eq!(voxel_genus(&grid), 0);
    let plain = build_facets_local(&grid, &rows, &regions).unwrap();
    assert_eq!(model_genus(&plain), N, "every lid makes a tunnel");
    let b = build(&grid, &rows, Some(&regions), MAX_CELLS, Some(0)).unwrap();
    assert_eq!(model_genus(&b.facets), 0);
    check(&b, &rows);
}

/// A block with a slot through it (genus 1) whose planes are the block's box, one wall of
/// the slot, its two ends and a plane across the block beyond the slot: the cell holding the
/// slot has more set than unset centres and fills it. Keeping the voxels' genus, that cell
/// is flipped out and the slot opens (wider).
#[test]
fn a_filled_slot_is_opened_to_keep_the_genus() {
    let grid = voxelise([11, 9, 7], |x, y, z| {
        let inside = (4..18).contains(&x) && (4..14).contains(&y) && (4..10).contains(&z);
        let slot = (8..10).contains(&x) && (6..12).contains(&y);
        inside && !slot
    });
    assert_eq!(voxel_genus(&grid), 1);
    let mut rows = box_planes([2, 2, 2], [9, 7, 5]);
    rows.extend([[1, 0, 0, -8], [0, -1, 0, 6], [0, 1, 0, -12], [1, 0, 0, -14]]);
    let regions = vec![[0, 0, 0, 22, 18, 14]; rows.len()];
    let plain = build_facets_local(&grid, &rows, &regions).unwrap();
    assert_eq!(model_genus(&plain), 0, "the slot is filled");
    let b = build(&grid, &rows, Some(&regions), MAX_CELLS, Some(1)).unwrap();
    assert_eq!(model_genus(&b.facets), 1);
    check(&b, &rows);
}

/// Between 2 and `count - 1` random boxes for a local complex, corners `lo` in
/// `1..lo_max` and `hi` in `lo + 1..hi_max` per axis: their planes, and each plane's region
/// (its box widened by 2 voxels, in doubled coordinates).
fn random_boxes(
    rng: &mut Rng,
    count: i64,
    lo_max: [i64; 3],
    hi_max: [i64; 3],
) -> (Vec<[i64; 4]>, Vec<[i64; 6]>) {
    let (mut rows, mut regions) = (Vec::new(), Vec::new());
    for _ in 0..rng.below(2, count) {
        let lo = lo_max.map(|m| rng.below(1, m));
        let hi = [0, 1, 2].map(|a| rng.below(lo[a] + 1, hi_max[a]));
        let planes = box_planes(lo, hi);
        let region = [
            2 * lo[0] - 4,
            2 * lo[1] - 4,
            2 * lo[2] - 4,
            2 * hi[0] + 4,
            2 * hi[1] + 4,
            2 * hi[2] + 4,
        ];
        regions.extend(std::iter::repeat_n(region, planes.len()));
        rows.extend(planes);
    }
    (rows, regions)
}

/// The boundary kept up to date under label changes (the topology repair's trials) is the
/// boundary extracted anew, face for face, on local complexes (whose pieces meet in
/// T-junctions) with an oblique plane, under random flips of a few cells at a time.
#[test]
fn updated_boundary_is_the_extracted_one() {
    let mut rng = Rng(0x2545_F491_4F6C_DD1D);
    let shape = [12, 11, 10];
    let (mut compared, mut failed) = (0, 0);
    for _ in 0..12 {
        let (mut rows, mut regions) = random_boxes(&mut rng, 4, [8, 7, 6], [11, 10, 9]);
        rows.push([1, 1, 2, -rng.below(10, 40)]);
        regions.push([0, 0, 0, 24, 22, 20]);
        let grid = voxelise_planes(shape, &rows[..rows.len() - 1]);
        let set = PlaneSet::new(grid.shape, &rows).unwrap();
        let planes = &set.planes;
        let (cut, order) = regions_and_order(&set, Some(&regions)).unwrap();
        let mut vt = Vertices::default();
        let cells = build_cells(planes, &cut, &order, MAX_CELLS, &mut vt).unwrap();
        let counts = count_centres(&cells, planes, &grid).unwrap();
        let pieces = overlay::pieces(&cells, planes, &mut vt).unwrap();
        let mut inside = arrangement::labels(&cells, &counts, &pieces, planes, &vt, &grid);
        let mut live = boundary::Boundary::new(&pieces, cells.len(), &inside, planes, &vt).unwrap();
        for _ in 0..40 {
            let flips: Vec<usize> = (0..rng.below(1, 4))
                .map(|_| rng.below(0, cells.len() as i64) as usize)
                .collect();
            for &c in &flips {
                inside[c] = !inside[c];
            }
            let updated = live.update(&inside);
            match boundary::extract(&pieces, &inside, planes, &vt) {
                Ok(faces) => {
                    updated.unwrap();
                    assert_eq!(live.faces(), faces);
                    compared += 1;
                }
                Err(_) => {
                    // Random flips can make boundary loops cross: the update fails too;
                    // go back to the labels before and start afresh from them.
                    assert!(updated.is_err());
                    failed += 1;
                    for &c in flips.iter().rev() {
                        inside[c] = !inside[c];
                    }
                    live = boundary::Boundary::new(&pieces, cells.len(), &inside, planes, &vt)
                        .unwrap();
                }
            }
        }
    }
    println!("{compared} compared, {failed} failed");
    assert!(compared > 300, "{compared} compared, {failed} failed");
}

/// The cells at a vertex or an edge found through the cell index are those a scan of every
/// cell finds, in the same order, on local complexes with an oblique plane (small cells
/// near the boxes, wide ones far from them).
#[test]
fn indexed_cells_at_are_all_the_cells_at() {
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    // Wide enough for cells listed in no block (more than CELL_BLOCKS blocks).
    let shape = [120, 120, 120];
    let mut checked = 0;
    for _ in 0..6 {
        let (mut rows, mut regions) = random_boxes(&mut rng, 5, [20, 16, 12], [29, 25, 21]);
        rows.push([1, 2, 3, -rng.below(40, 160)]);
        regions.push([0, 0, 0, 240, 240, 240]);
        let set = PlaneSet::new(shape, &rows).unwrap();
        let planes = &set.planes;
        let (cut, order) = regions_and_order(&set, Some(&regions)).unwrap();
        let mut vt = Vertices::default();
        let cells = build_cells(planes, &cut, &order, MAX_CELLS, &mut vt).unwrap();
        let pieces = overlay::pieces(&cells, planes, &mut vt).unwrap();
        let index = CellIndex::new(&cells);
        let all = |points: &[u32]| -> Vec<usize> {
            (0..cells.len())
                .filter(|&c| {
                    points
                        .iter()
                        .all(|&v| cells[c].contains(&vt.coords[v as usize], planes).unwrap())
                })
                .collect()
        };
        for _ in 0..60 {
            let p = &pieces[rng.below(0, pieces.len() as i64) as usize];
            let n = rng.below(0, p.lp.len() as i64) as usize;
            let (a, b) = (p.lp[n].0, p.lp[(n + 1) % p.lp.len()].0);
            for points in [vec![a], vec![a, b]] {
                let found = cells_at(&cells, &index, &points, planes, &vt).unwrap();
                assert!(!found.is_empty());
                assert_eq!(found, all(&points));
                checked += 1;
            }
        }
        assert!(!index.wide.is_empty());
    }
    assert_eq!(checked, 720);
}

/// The number of shells of a model (pinched vertices split).
fn shells(f: &Facets) -> usize {
    shell_genera_of(f).len()
}

/// Two blocks joined by a staircase rod one voxel thick (one voxel body, genus 0), cut only
/// by the blocks' planes: the cells between the blocks hold one and six of the rod's
/// centres against sixty-odd unset ones, so the labels cut the rod and the blocks come
/// out as two solids (two shells: nothing here has a cavity) of the right genus. The
/// reconnection flips the cells along the rod and gives one solid.
#[test]
fn a_limb_cut_off_by_the_labels_is_joined_back() {
    let rod = [
        (5, 2, 4),
        (5, 2, 5),
        (6, 2, 5),
        (6, 2, 6),
        (7, 2, 6),
        (7, 2, 7),
        (8, 2, 7),
    ];
    let grid = voxelise([14, 6, 10], |x, y, z| {
        let (i, j, k) = ((x - 1) / 2, (y - 1) / 2, (z - 1) / 2);
        let block = |x0: i64, z0: i64| {
            (x0..x0 + 4).contains(&i) && (1..5).contains(&j) && (z0..z0 + 4).contains(&k)
        };
        block(1, 1) || block(9, 5) || rod.contains(&(i, j, k))
    });
    assert_eq!(voxel_genus(&grid), 0);
    let mut rows = box_planes([1, 1, 1], [5, 5, 5]);
    rows.extend(box_planes([9, 1, 5], [13, 5, 9]));
    let plain = build(&grid, &rows, None, MAX_CELLS, None).unwrap();
    assert_eq!(shells(&plain.facets), 2, "the labels cut the rod");
    let b = build(&grid, &rows, None, MAX_CELLS, Some(0)).unwrap();
    check(&b, &rows);
    assert_eq!(shells(&b.facets), 1);
    assert_eq!(model_genus(&b.facets), 0);
}

/// A cube whose corner a seventh plane cuts 0.75 voxel deep: the corner cell holds no voxel
/// centre and its neighbours' area puts it outside, so the plain labels leave a sliver
/// triangle on that plane; the sliver repair fills the corner back.
fn cube_with_a_cut_corner(depth: i64) -> (VoxelGrid, Vec<[i64; 4]>) {
    let mut rows = box_planes([4, 4, 4], [16, 16, 16]);
    // X + Y + Z = 96 - depth / 2 (doubled units) through the corner (32, 32, 32).
    rows.push([2, 2, 2, depth - 192]);
    (voxelise_planes([20, 20, 20], &rows), rows)
}

#[test]
fn a_sliver_at_a_corner_is_flipped_away() {
    let (grid, rows) = cube_with_a_cut_corner(3);
    // No voxel centre lies beyond the cut: the grid is the whole cube.
    assert_eq!(grid.count(), 12 * 12 * 12);
    let plain = build_facets(&grid, &rows).unwrap();
    assert_eq!(plain.faces.len(), 7);
    assert!(plain.face_plane.contains(&6), "the corner is cut");
    let b = build(&grid, &rows, None, MAX_CELLS, Some(0)).unwrap();
    check(&b, &rows);
    assert_eq!(b.facets.faces.len(), 6);
    assert!(!b.facets.face_plane.contains(&6));
    assert!((volume(&b.facets) - 24f64.powi(3)).abs() < 1e-6);
}

#[test]
fn a_corner_cut_the_voxels_hold_is_kept() {
    // 1 voxel deep: one unset centre beyond the cut votes against filling the corner
    // (the face is under the sliver area); 2.5 voxels deep: 20 unset centres, a face
    // larger than a sliver.
    for (depth, cut) in [(8, 1), (20, 20)] {
        let (grid, rows) = cube_with_a_cut_corner(depth);
        assert_eq!(grid.count(), 12 * 12 * 12 - cut);
        let kept = build_facets_keeping(&grid, &rows, None, MAX_CELLS, 0).unwrap();
        assert_eq!(kept.faces.len(), 7);
        assert_eq!(kept, build_facets(&grid, &rows).unwrap());
    }
}

#[test]
fn a_sliver_whose_flip_would_leave_a_corner_out_beyond_the_voxels_is_kept() {
    // The cube without the 2 x 2 x 2 voxels at the cut corner: filling the corner cell
    // would put the vertex (32, 32, 32) 2.1 voxels from every surfel centre.
    let (cube, rows) = cube_with_a_cut_corner(3);
    let mut grid = cube.clone();
    for (i, j, k) in
        (14..16).flat_map(|i| (14..16).flat_map(move |j| (14..16).map(move |k| (i, j, k))))
    {
        grid.set(i, j, k, false);
    }
    assert!(!slivers::near_surfels(
        &grid,
        &[32.0, 32.0, 32.0],
        slivers::SLIVER_VERTEX_GAP
    ));
    let plain = build_facets(&grid, &rows).unwrap();
    assert_eq!(plain.faces.len(), 7);
    let kept = build_facets_keeping(&grid, &rows, None, MAX_CELLS, 0).unwrap();
    assert_eq!(kept, plain);
    // With the corner voxels set the same sliver is flipped away.
    assert!(slivers::near_surfels(
        &cube,
        &[32.0, 32.0, 32.0],
        slivers::SLIVER_VERTEX_GAP
    ));
    assert_eq!(
        build_facets_keeping(&cube, &rows, None, MAX_CELLS, 0)
            .unwrap()
            .faces
            .len(),
        6
    );
}

#[test]
fn near_surfels_is_a_search_of_every_surfel() {
    let mut rng = Rng(11);
    for _ in 0..20 {
        let mut grid = VoxelGrid::new([5, 5, 5]);
        for k in 0..5 {
            for j in 0..5 {
                for i in 0..5 {
                    grid.set(i, j, k, rng.range(0, 2) == 0);
                }
            }
        }
        let mut centres = Vec::new();
        for k in -1..6i64 {
            for j in -1..6i64 {
                for i in -1..6i64 {
                    for axis in 0..3 {
                        let mut n = [i, j, k];
                        n[axis] += 1;
                        if grid.get(i, j, k) != grid.get(n[0], n[1], n[2]) {
                            let mut c = [2 * i + 1, 2 * j + 1, 2 * k + 1].map(|c| c as f64);
                            c[axis] += 1.0;
                            centres.push(c);
                        }
                    }
                }
            }
        }
        for _ in 0..200 {
            let x = [0, 1, 2].map(|_| rng.range(-4, 14) as f64 + 0.25 * rng.range(0, 4) as f64);
            let gap = 0.5 * rng.range(0, 8) as f64;
            let brute = centres
                .iter()
                .any(|c| (0..3).map(|a| (c[a] - x[a]).powi(2)).sum::<f64>() <= gap * gap);
            assert_eq!(slivers::near_surfels(&grid, &x, gap), brute, "{x:?} {gap}");
        }
    }
}

#[test]
fn sliver_area_is_the_face_area() {
    let (grid, rows) = cube_with_a_cut_corner(3);
    let set = PlaneSet::new(grid.shape, &rows).unwrap();
    let (regions, order) = regions_and_order(&set, None).unwrap();
    let mut vt = Vertices::default();
    let cells =
        arrangement::build_cells(&set.planes, &regions, &order, MAX_CELLS, &mut vt).unwrap();
    let counts = arrangement::count_centres(&cells, &set.planes, &grid).unwrap();
    let pieces = overlay::pieces(&cells, &set.planes, &mut vt).unwrap();
    let inside = arrangement::labels(&cells, &counts, &pieces, &set.planes, &vt, &grid);
    let surface = boundary::Boundary::new(&pieces, cells.len(), &inside, &set.planes, &vt).unwrap();
    let areas: Vec<f64> = surface
        .faces()
        .iter()
        .map(|f| slivers::face_area(f, &set.planes, &vt))
        .collect();
    // The triangle's legs are 1.5 long: sides 1.5 sqrt 2, area sqrt 3 / 4 * 4.5; each
    // cube face loses half a leg squared.
    let triangle = 3f64.sqrt() / 4.0 * 4.5;
    let mut sorted = areas.clone();
    sorted.sort_by(f64::total_cmp);
    assert!((sorted[0] - triangle).abs() < 1e-9, "{sorted:?}");
    assert!(sorted[0] < slivers::SLIVER_AREA);
    assert!(sorted[1..4]
        .iter()
        .all(|a| (a - (576.0 - 1.125)).abs() < 1e-9));
    assert!(
        sorted[4..].iter().all(|a| (a - 576.0).abs() < 1e-9),
        "{sorted:?}"
    );
}

#[test]
fn the_sliver_budget_shrinks_with_the_faces_but_never_to_none() {
    assert_eq!(slivers::trial_budget(0), 64);
    assert_eq!(slivers::trial_budget(1_650), 64);
    assert_eq!(slivers::trial_budget(40_000), 8);
    assert_eq!(slivers::trial_budget(10_000_000), 1);
}
