//! Voxelisation by generalised winding number: any triangle mesh -> `VoxelGrid`,
//! for meshes that are not closed (scans with holes, triangle soups, overlapping
//! shells), where the parity voxeliser of [`crate::voxel`] is not meaningful.
//!
//! # Rule
//! Voxel `(i, j, k)` is set iff the generalised winding number
//! `w(c) = sum_t Omega_t(c) / (4 pi)` at its centre `c = origin + (index + 0.5) * pitch`
//! (the f64 formula of [`crate::voxel::voxelise`]) is at least 1/2, `Omega_t` being the
//! signed solid angle of triangle `t` (Van Oosterom-Strackee, positive behind its
//! counter-clockwise side). For a closed, outward mesh `w` is the usual integer winding
//! number (1 inside, 0 outside, 2 where two shells overlap, -1 inside an inverted
//! shell, which therefore stays empty); holes and stray triangles only shift `w`
//! near them. Tie choice: `w == 1/2` exactly counts as inside. A centre lying exactly
//! on a triangle gets whatever the floating-point sum gives there (a triangle seen
//! edge-on contributes `+-2 pi` depending on rounding), so centres within about 1e-12
//! (relative) of the surface are unspecified.
//!
//! # Algorithm
//! * Fast winding numbers (Barill et al. 2018, "Fast winding numbers for soups and
//!   clouds"): a median-split bounding-box tree over the triangles stores, per node,
//!   the Taylor expansion of its solid angle about its area-weighted centroid up to
//!   third order (area-weighted normal, first and second moments). A query point
//!   farther than `beta` times the node radius from that centroid uses the
//!   expansion, a nearer one descends, and leaves near the point are summed directly.
//! * Each evaluation also returns an error estimate, `sum_nodes A r^3 / (4 pi d^5)`
//!   over the expanded nodes (`A` their unsigned area, `r` their radius, `d` the
//!   distance): the size of the first neglected term. A centre is decided by the
//!   `beta = 2` evaluation if its value is farther from 1/2 than its estimate, else by
//!   `beta = 3`, else by `beta = 6` under the same condition, else by the direct sum
//!   over every triangle.
//! * Grid structure. The grid is split into bricks of 16^3 voxels (processed in
//!   parallel with rayon) and each box is recursively halved. A box of centres that
//!   no triangle meets (exact-up-to-rounding separating-axis test, inflated) holds no
//!   jump of `w`, and there `|grad w| <= (1/4 pi) sum_e |e| / dist(box, e)^2` over the
//!   *boundary* edges `e` (those not cancelled by an opposite copy with identical end
//!   points: the gradient of a solid angle is the Biot-Savart field of its boundary,
//!   and interior edges cancel). Such a box is filled from one evaluation at its
//!   centre when that value is clear of 1/2 by its error estimate plus half the box
//!   diagonal times that bound (closed meshes have no boundary edges, so every
//!   triangle-free box is filled at once). Otherwise, if the analogous bound on the
//!   Hessian (`2 |e| / dist^3`) makes trilinear interpolation between the box's corner
//!   centres good to 0.01, the box is interpolated from `beta = 6` corner values and
//!   only the voxels whose interpolated value is within the interpolation plus
//!   corner error of 1/2 are evaluated on their own. Every voxel of a box that meets
//!   the mesh ends up in a single-voxel box and is evaluated on its own.
//!
//! # Accuracy
//! Fills and interpolations are justified by rigorous bounds; the only approximation
//! is the fast evaluation, trusted where it is clear of 1/2 by its estimate. The
//! estimate is not a proof but is conservative: on the test meshes the actual error
//! stayed below 0.21, 0.1 and 0.02 times it at `beta = 2, 3, 6` (largest errors at
//! random points: about 5e-3, 8e-4 and 4e-5; median errors 6e-4, 8e-5 and 3e-6). So
//! the grid is that of the direct f64 sum except, at worst, at centres whose winding
//! number is very close to 1/2, which only open meshes have (along the surface that
//! spans a hole, or just behind a lone sheet).
//!
//! # Complexity
//! Building the trees is `O(T log T)` for `T` triangles. An evaluation costs about
//! `O(beta^2 log T)` node visits (1 to 2 microseconds at `beta = 2` for 10^4
//! triangles). Evaluations are needed once per voxel next to the surface, once per
//! triangle-free box and, for open meshes, per voxel or per interpolated box along
//! the surface where `w = 1/2` spans a hole; the far field of a closed mesh costs one
//! evaluation per box. Memory is `O(T)` plus the grid and one brick of bit rows per
//! running task.

use crate::error::CoreResult;
use crate::grid::VoxelGrid;
use crate::voxel::{validate_mesh, Frame};
use rayon::prelude::*;
use std::f64::consts::PI;

const FOUR_PI: f64 = 4.0 * PI;
/// Triangles (or boundary segments) per tree leaf.
const LEAF: usize = 8;
/// Far-field acceptance (`beta`) of the fast evaluation stages, cheapest first.
const STAGES: [f64; 3] = [2.0, 3.0, 6.0];
/// The most accurate stage, used for interpolation corners.
const LAST: usize = STAGES.len() - 1;
/// Largest trilinear interpolation error bound for which a box is interpolated.
const INTERPOLATION_ERROR: f64 = 0.01;
/// Side (in voxels) of the bricks the parallel tasks start from.
const BRICK: usize = 16;

/// Voxelise any triangle mesh by generalised winding number (see the module doc for
/// the rule, the algorithm and its accuracy).
///
/// Same arguments as [`crate::voxel::voxelise`], and the same inputs are rejected with
/// the same [`CoreError::InvalidInput`] messages: no triangles, a vertex index out of
/// range, a non-finite vertex coordinate, a non-finite origin, `pitch <= 0` or
/// non-finite, a shape with a zero dimension, a shape whose voxel count overflows
/// `usize`, a grid whose last centre is not finite. Orientation matters (an inverted
/// closed mesh gives an empty grid) but connectivity does not: a soup of unshared
/// triangles gives the grid of the indexed mesh. Degenerate (zero-area) triangles
/// are ignored.
pub fn voxelise_winding(
    vertices: &[[f64; 3]],
    triangles: &[[u32; 3]],
    origin: [f64; 3],
    pitch: f64,
    shape: [usize; 3],
) -> CoreResult<VoxelGrid> {
    let frame = Frame::new(origin, pitch, shape)?;
    validate_mesh(vertices, triangles)?;
    let mut grid = VoxelGrid::new(shape);
    let Some(field) = Field::new(vertices, triangles) else {
        return Ok(grid); // only degenerate triangles: the winding number is 0
    };
    let [nx, ny, nz] = shape;
    let bricks: Vec<[usize; 2]> = (0..nz)
        .step_by(BRICK)
        .flat_map(|k0| (0..ny).step_by(BRICK).map(move |j0| [j0, k0]))
        .collect();
    let rows: Vec<Rows> = bricks
        .par_iter()
        .map(|&[j0, k0]| {
            let (j1, k1) = ((j0 + BRICK).min(ny), (k0 + BRICK).min(nz));
            let mut rows = Rows::new([j0, k0], [j1, k1], nx);
            for i0 in (0..nx).step_by(BRICK) {
                let hi = [(i0 + BRICK).min(nx), j1, k1];
                field.block(&frame, [i0, j0, k0], hi, &mut rows);
            }
            rows
        })
        .collect();
    let words = grid.words_mut();
    for r in &rows {
        r.merge_into(words, shape);
    }
    Ok(grid)
}

/// Whether `triangles` form a closed, consistently oriented surface combinatorially:
/// every undirected edge is used by exactly two triangles, once in each direction
/// (so no boundary, no non-manifold edge, no repeated index within a triangle).
/// Then the winding number is an integer off the surface, and the parity voxeliser
/// [`crate::voxel::voxelise`] gives the same grid as [`voxelise_winding`] wherever the
/// winding number is 0 or 1 (they differ inside inverted shells, -1: inside for
/// `voxelise`, outside here). Vertex positions are not looked at: a soup whose
/// triangles do not share vertex indices is not closed. An empty list is (vacuously)
/// closed; both voxelisers reject it.
pub fn mesh_is_closed(triangles: &[[u32; 3]]) -> bool {
    let mut edges: Vec<(u32, u32)> = triangles
        .iter()
        .flat_map(|&[a, b, c]| [(a, b), (b, c), (c, a)])
        .collect();
    if edges.iter().any(|&(a, b)| a == b) {
        return false;
    }
    edges.sort_unstable();
    if edges.windows(2).any(|w| w[0] == w[1]) {
        return false; // a directed edge used twice
    }
    edges
        .iter()
        .all(|&(a, b)| edges.binary_search(&(b, a)).is_ok())
}

// ---------- small vector helpers ----------

type V3 = [f64; 3];

#[inline]
fn sub(p: V3, q: V3) -> V3 {
    [p[0] - q[0], p[1] - q[1], p[2] - q[2]]
}

#[inline]
fn dot(u: V3, v: V3) -> f64 {
    u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
}

#[inline]
fn cross(u: V3, v: V3) -> V3 {
    [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ]
}

#[inline]
fn norm(u: V3) -> f64 {
    dot(u, u).sqrt()
}

/// The quadratic form with coefficients `[xx, yy, zz, xy, xz, yz]` at `r`.
#[inline]
fn quad(c: &[f64; 6], r: V3) -> f64 {
    let [x, y, z] = r;
    c[0] * x * x + c[1] * y * y + c[2] * z * z + c[3] * x * y + c[4] * x * z + c[5] * y * z
}

/// Squared distance between the boxes `[alo, ahi]` and `[blo, bhi]` (0 if they meet).
#[inline]
fn box_dist2(alo: V3, ahi: V3, blo: V3, bhi: V3) -> f64 {
    let mut d2 = 0.0;
    for a in 0..3 {
        let gap = (blo[a] - ahi[a]).max(alo[a] - bhi[a]).max(0.0);
        d2 += gap * gap;
    }
    d2
}

/// `(num, den)` with `tan(Omega / 2) = num / den` for the signed solid angle `Omega`
/// of triangle `v` seen from `q` (Van Oosterom-Strackee): positive when `q` is behind
/// its counter-clockwise side.
#[inline]
fn half_angle(v: &[V3; 3], q: V3) -> (f64, f64) {
    let (a, b, c) = (sub(v[0], q), sub(v[1], q), sub(v[2], q));
    let (la, lb, lc) = (norm(a), norm(b), norm(c));
    let num = dot(a, cross(b, c));
    let den = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb;
    (num, den)
}

/// The signed solid angle of triangle `v` seen from `q`.
#[cfg(test)]
fn solid_angle(v: &[V3; 3], q: V3) -> f64 {
    let (num, den) = half_angle(v, q);
    2.0 * num.atan2(den)
}

/// A sum of angles `atan2(y, x)` kept as the product of the complex numbers
/// `x + i y` and a count of turns, so that summing `n` angles needs one `atan2`.
struct AngleSum {
    x: f64,
    y: f64,
    turns: i32,
}

impl AngleSum {
    fn new() -> AngleSum {
        AngleSum {
            x: 1.0,
            y: 0.0,
            turns: 0,
        }
    }

    /// Adds `atan2(y, x)`, in `(-pi, pi]`.
    #[inline]
    fn add(&mut self, y: f64, x: f64) {
        if x == 0.0 && y == 0.0 {
            return; // atan2(0, 0) = 0
        }
        let (px, py) = (self.x * x - self.y * y, self.x * y + self.y * x);
        // Both angles in [0, pi]: the sum passed pi iff the product is below the real
        // axis; both in (-pi, 0): it passed -pi iff the product is on or above it.
        if self.y >= 0.0 && y >= 0.0 {
            self.turns += i32::from(py < 0.0);
        } else if self.y < 0.0 && y < 0.0 {
            self.turns -= i32::from(py >= 0.0);
        }
        let size = px.abs() + py.abs();
        if (1e-150..=1e150).contains(&size) {
            (self.x, self.y) = (px, py);
        } else {
            (self.x, self.y) = (px / size, py / size); // rarely: keep the product finite
        }
    }

    fn value(&self) -> f64 {
        self.y.atan2(self.x) + 2.0 * PI * self.turns as f64
    }
}

/// Calls `f` on every index of the box `lo..hi`, x fastest.
#[inline]
fn for_each_index(lo: [usize; 3], hi: [usize; 3], mut f: impl FnMut([usize; 3])) {
    for k in lo[2]..hi[2] {
        for j in lo[1]..hi[1] {
            for i in lo[0]..hi[0] {
                f([i, j, k]);
            }
        }
    }
}

/// The two halves of the box `lo..hi` cut across its longest side.
fn halves(lo: [usize; 3], hi: [usize; 3]) -> [([usize; 3], [usize; 3]); 2] {
    let axis = (0..3).max_by_key(|&a| hi[a] - lo[a]).unwrap_or(0);
    let mid = lo[axis] + (hi[axis] - lo[axis]) / 2;
    let (mut hi1, mut lo2) = (hi, lo);
    hi1[axis] = mid;
    lo2[axis] = mid;
    [(lo, hi1), (lo2, hi)]
}

// ---------- bounding-box tree ----------

#[derive(Clone, Copy)]
struct TreeNode {
    lo: V3,
    hi: V3,
    /// The node's items are `first..first + len` (in tree order).
    first: usize,
    len: usize,
    /// Inner nodes: children `self + 1` and `right`; leaves: 0.
    right: usize,
}

impl TreeNode {
    #[inline]
    fn is_leaf(&self) -> bool {
        self.right == 0
    }

    #[inline]
    fn items(&self) -> std::ops::Range<usize> {
        self.first..self.first + self.len
    }
}

/// A median-split bounding-box tree, nodes in depth-first order. `order[n]` is the
/// input item at tree position `n`. The depth is at most `log2(items) + 1`.
struct Tree {
    nodes: Vec<TreeNode>,
    order: Vec<usize>,
}

/// Traversal stack size: more than the depth of any tree over `usize` items.
const STACK: usize = 2 * usize::BITS as usize;

impl Tree {
    fn new(boxes: &[(V3, V3)]) -> Tree {
        let centres: Vec<V3> = boxes
            .iter()
            .map(|(lo, hi)| [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a])))
            .collect();
        let mut order: Vec<usize> = (0..boxes.len()).collect();
        let mut nodes = Vec::with_capacity(2 * boxes.len().div_ceil(LEAF));
        Tree::build(boxes, &centres, &mut order, 0, &mut nodes);
        Tree { nodes, order }
    }

    fn build(
        boxes: &[(V3, V3)],
        centres: &[V3],
        items: &mut [usize],
        first: usize,
        nodes: &mut Vec<TreeNode>,
    ) {
        let me = nodes.len();
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        let (mut clo, mut chi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for &n in items.iter() {
            for a in 0..3 {
                lo[a] = lo[a].min(boxes[n].0[a]);
                hi[a] = hi[a].max(boxes[n].1[a]);
                clo[a] = clo[a].min(centres[n][a]);
                chi[a] = chi[a].max(centres[n][a]);
            }
        }
        nodes.push(TreeNode {
            lo,
            hi,
            first,
            len: items.len(),
            right: 0,
        });
        if items.len() <= LEAF {
            return;
        }
        let axis = (0..3)
            .max_by(|&a, &b| (chi[a] - clo[a]).total_cmp(&(chi[b] - clo[b])))
            .unwrap_or(0);
        let mid = items.len() / 2;
        items.select_nth_unstable_by(mid, |&p, &q| centres[p][axis].total_cmp(&centres[q][axis]));
        let (left, right) = items.split_at_mut(mid);
        Tree::build(boxes, centres, left, first, nodes);
        nodes[me].right = nodes.len();
        Tree::build(boxes, centres, right, first + mid, nodes);
    }
}

// ---------- the winding-number field ----------

/// Far field of a tree node: the Taylor expansion, to third order, of
/// `sum_t int_t (x - q).n / |x - q|^3 dA` about the area-weighted centroid `p`, with
/// moments `N = sum_t n_t`, `M = sum_t n_t (c_t - p)^T` and
/// `H_ijk = sum_t n_ti int_t (x - p)_j (x - p)_k dA / A_t` (`n_t` the area vector).
#[derive(Clone, Copy, Default)]
struct Expansion {
    centre: V3,
    /// Squared radius of the ball about `centre` that holds the node's triangles.
    r2: f64,
    /// `A r^3` (unsigned area): the scale of the first neglected term.
    err: f64,
    n: V3,
    /// Trace and quadratic form of `M`.
    tr_m: f64,
    m: [f64; 6],
    /// `u_k = 2 sum_i H_iik + tr H_k` and the quadratic forms `H_i = H_i..`.
    u: V3,
    h: [[f64; 6]; 3],
}

impl Expansion {
    fn new(tris: &[[V3; 3]]) -> Expansion {
        let area_vector = |v: &[V3; 3]| cross(sub(v[1], v[0]), sub(v[2], v[0])).map(|x| 0.5 * x);
        let mut e = Expansion::default();
        let mut area = 0.0;
        let (mut weighted, mut plain) = ([0.0; 3], [0.0; 3]);
        for v in tris {
            let nt = area_vector(v);
            let at = norm(nt);
            area += at;
            for a in 0..3 {
                let c = (v[0][a] + v[1][a] + v[2][a]) / 3.0;
                e.n[a] += nt[a];
                weighted[a] += at * c;
                plain[a] += c;
            }
        }
        e.centre = if area > 0.0 {
            weighted.map(|x| x / area)
        } else {
            plain.map(|x| x / tris.len() as f64) // every area underflowed
        };
        let mut mm = [[0.0; 3]; 3];
        let mut hh = [[[0.0; 3]; 3]; 3];
        for v in tris {
            let nt = area_vector(v);
            let d = v.map(|p| sub(p, e.centre));
            let s = [0, 1, 2].map(|a| d[0][a] + d[1][a] + d[2][a]);
            for p in &d {
                e.r2 = e.r2.max(dot(*p, *p));
            }
            // int_t (x - p)(x - p)^T dA = A_t (sum_v d_v d_v^T + s s^T) / 12.
            let mut s2 = [[0.0; 3]; 3];
            for j in 0..3 {
                for k in 0..3 {
                    s2[j][k] =
                        (d[0][j] * d[0][k] + d[1][j] * d[1][k] + d[2][j] * d[2][k] + s[j] * s[k])
                            / 12.0;
                }
            }
            for i in 0..3 {
                for j in 0..3 {
                    mm[i][j] += nt[i] * s[j] / 3.0;
                    for k in 0..3 {
                        hh[i][j][k] += nt[i] * s2[j][k];
                    }
                }
            }
        }
        e.err = area * e.r2 * e.r2.sqrt();
        let form = |m: &[[f64; 3]; 3]| {
            [
                m[0][0],
                m[1][1],
                m[2][2],
                m[0][1] + m[1][0],
                m[0][2] + m[2][0],
                m[1][2] + m[2][1],
            ]
        };
        e.tr_m = mm[0][0] + mm[1][1] + mm[2][2];
        e.m = form(&mm);
        for (i, hi) in hh.iter().enumerate() {
            e.h[i] = form(hi);
            e.u[i] += hi[0][0] + hi[1][1] + hi[2][2];
            for (u, &x) in e.u.iter_mut().zip(&hi[i]) {
                *u += 2.0 * x;
            }
        }
        e
    }

    /// The expansion (a solid angle) at `r = centre - q`, `d2 = |r|^2`: with
    /// `g(r) = r / |r|^3`, `g.N + Dg : M + D^2 g : H / 2`.
    #[inline]
    fn eval(&self, r: V3, d2: f64) -> f64 {
        let inv2 = 1.0 / d2;
        let inv3 = inv2 * inv2.sqrt();
        let inv5 = inv3 * inv2;
        let first = dot(r, self.n) * inv3;
        let second = self.tr_m * inv3 - 3.0 * quad(&self.m, r) * inv5;
        let cubic =
            r[0] * quad(&self.h[0], r) + r[1] * quad(&self.h[1], r) + r[2] * quad(&self.h[2], r);
        let third = -1.5 * dot(self.u, r) * inv5 + 7.5 * cubic * inv5 * inv2;
        first + second + third
    }
}

/// A boundary segment (an edge without an opposite copy), as its bounding box and
/// its length times its multiplicity.
#[derive(Clone, Copy)]
struct Seg {
    lo: V3,
    hi: V3,
    weight: f64,
}

/// The directed edges of `tris` that no opposite copy with bit-identical end points
/// cancels, with their multiplicities. Their Biot-Savart field is the gradient of the
/// solid angle of `tris` (the cancelled edges contribute exactly nothing).
fn boundary_segments(tris: &[[V3; 3]]) -> Vec<Seg> {
    /// An edge as its end points in key order, `+1` if directed that way, else `-1`.
    struct Edge {
        key: ([u64; 3], [u64; 3]),
        sign: i64,
        p: V3,
        q: V3,
    }
    let key = |p: V3| p.map(|x| (x + 0.0).to_bits()); // + 0.0 turns -0.0 into 0.0
    let mut edges = Vec::with_capacity(3 * tris.len());
    for v in tris {
        for e in 0..3 {
            let (p, q) = (v[e], v[(e + 1) % 3]);
            let (kp, kq) = (key(p), key(q));
            edges.push(if kp < kq {
                Edge {
                    key: (kp, kq),
                    sign: 1,
                    p,
                    q,
                }
            } else {
                Edge {
                    key: (kq, kp),
                    sign: -1,
                    p: q,
                    q: p,
                }
            });
        }
    }
    edges.sort_unstable_by_key(|e| e.key);
    let mut segs = Vec::new();
    for group in edges.chunk_by(|x, y| x.key == y.key) {
        let net: i64 = group.iter().map(|e| e.sign).sum();
        if net != 0 {
            let (p, q) = (group[0].p, group[0].q);
            segs.push(Seg {
                lo: [0, 1, 2].map(|a| p[a].min(q[a])),
                hi: [0, 1, 2].map(|a| p[a].max(q[a])),
                weight: net.unsigned_abs() as f64 * norm(sub(q, p)),
            });
        }
    }
    segs
}

/// Separating-axis test (Akenine-Moeller) of triangle `v` against the box with centre
/// `c` and half-extents `h`: false only if they are disjoint.
fn tri_box_overlap(v: &[V3; 3], c: V3, h: V3) -> bool {
    let p = v.map(|x| sub(x, c));
    for a in 0..3 {
        let lo = p[0][a].min(p[1][a]).min(p[2][a]);
        let hi = p[0][a].max(p[1][a]).max(p[2][a]);
        if lo > h[a] || hi < -h[a] {
            return false;
        }
    }
    let edges = [sub(p[1], p[0]), sub(p[2], p[1]), sub(p[0], p[2])];
    let separated = |axis: V3| {
        let d = [dot(axis, p[0]), dot(axis, p[1]), dot(axis, p[2])];
        let r = h[0] * axis[0].abs() + h[1] * axis[1].abs() + h[2] * axis[2].abs();
        d[0].min(d[1]).min(d[2]) > r || d[0].max(d[1]).max(d[2]) < -r
    };
    if separated(cross(edges[0], edges[1])) {
        return false;
    }
    !edges.iter().any(|e| {
        [[0.0, -e[2], e[1]], [e[2], 0.0, -e[0]], [-e[1], e[0], 0.0]]
            .into_iter()
            .any(separated)
    })
}

struct Field {
    /// The non-degenerate triangles, in tree order.
    tris: Vec<[V3; 3]>,
    tree: Tree,
    exps: Vec<Expansion>,
    /// Boundary segments in tree order, their tree and each node's total weight.
    segs: Vec<Seg>,
    seg_tree: Tree,
    seg_weight: Vec<f64>,
}

impl Field {
    /// `None` if every triangle is degenerate.
    fn new(vertices: &[[f64; 3]], triangles: &[[u32; 3]]) -> Option<Field> {
        let tris: Vec<[V3; 3]> = triangles
            .iter()
            .map(|t| t.map(|v| vertices[v as usize]))
            .filter(|v| cross(sub(v[1], v[0]), sub(v[2], v[0])) != [0.0; 3])
            .collect();
        if tris.is_empty() {
            return None;
        }
        let boxes: Vec<(V3, V3)> = tris
            .iter()
            .map(|v| {
                (
                    [0, 1, 2].map(|a| v[0][a].min(v[1][a]).min(v[2][a])),
                    [0, 1, 2].map(|a| v[0][a].max(v[1][a]).max(v[2][a])),
                )
            })
            .collect();
        let tree = Tree::new(&boxes);
        let tris: Vec<[V3; 3]> = tree.order.iter().map(|&n| tris[n]).collect();
        let exps = tree
            .nodes
            .par_iter()
            .map(|node| Expansion::new(&tris[node.items()]))
            .collect();
        let segs = boundary_segments(&tris);
        let seg_tree = Tree::new(&segs.iter().map(|s| (s.lo, s.hi)).collect::<Vec<_>>());
        let segs: Vec<Seg> = seg_tree.order.iter().map(|&n| segs[n]).collect();
        let seg_weight = seg_tree
            .nodes
            .iter()
            .map(|node| segs[node.items()].iter().map(|s| s.weight).sum())
            .collect();
        Some(Field {
            tris,
            tree,
            exps,
            segs,
            seg_tree,
            seg_weight,
        })
    }

    /// The fast winding number at `q` with acceptance `beta`, and its error estimate.
    fn winding(&self, q: V3, beta: f64) -> (f64, f64) {
        let beta2 = beta * beta;
        let mut stack = [0usize; STACK];
        let mut sp = 1;
        let (mut sum, mut est) = (0.0, 0.0);
        let mut near = AngleSum::new();
        while sp > 0 {
            sp -= 1;
            let n = stack[sp];
            let e = &self.exps[n];
            let r = sub(e.centre, q);
            let d2 = dot(r, r);
            if d2 > beta2 * e.r2 {
                sum += e.eval(r, d2);
                est += e.err / (d2 * d2 * d2.sqrt());
                continue;
            }
            let node = &self.tree.nodes[n];
            if node.is_leaf() {
                for v in &self.tris[node.items()] {
                    let (num, den) = half_angle(v, q);
                    near.add(num, den);
                }
            } else {
                stack[sp] = node.right;
                stack[sp + 1] = n + 1;
                sp += 2;
            }
        }
        ((sum + 2.0 * near.value()) / FOUR_PI, est / FOUR_PI)
    }

    /// The direct sum over every triangle.
    fn winding_direct(&self, q: V3) -> f64 {
        let mut total = AngleSum::new();
        for v in &self.tris {
            let (num, den) = half_angle(v, q);
            total.add(num, den);
        }
        2.0 * total.value() / FOUR_PI
    }

    /// Whether the winding number at `q` is at least 1/2: the fast stages from `first`
    /// on decide when clear of 1/2 by their error estimate, else the direct sum does.
    fn inside(&self, q: V3, first: usize) -> bool {
        for &beta in &STAGES[first..] {
            let (w, est) = self.winding(q, beta);
            if (w - 0.5).abs() > est {
                return w >= 0.5;
            }
        }
        self.winding_direct(q) >= 0.5
    }

    /// Whether some triangle may meet the box `[lo, hi]` (false only if none does).
    fn touches(&self, lo: V3, hi: V3) -> bool {
        let c = [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]));
        let scale = (0..3)
            .map(|a| lo[a].abs().max(hi[a].abs()))
            .fold(0.0, f64::max);
        // Inflated to cover the rounding of the separating-axis test.
        let h = [0, 1, 2].map(|a| 0.5 * (hi[a] - lo[a]) + 1e-9 * scale);
        let mut stack = [0usize; STACK];
        let mut sp = 1;
        while sp > 0 {
            sp -= 1;
            let n = stack[sp];
            let node = &self.tree.nodes[n];
            if box_dist2(lo, hi, node.lo, node.hi) > 0.0 {
                continue;
            }
            if node.is_leaf() {
                if self.tris[node.items()]
                    .iter()
                    .any(|v| tri_box_overlap(v, c, h))
                {
                    return true;
                }
            } else {
                stack[sp] = node.right;
                stack[sp + 1] = n + 1;
                sp += 2;
            }
        }
        false
    }

    /// An upper bound of `sum_e weight_e / dist(box, e)^p` over the boundary segments
    /// `e`, `p = 3` if `cube` else 2; may stop early once above `limit`. In a box that
    /// no triangle meets, `|grad w| <= bound_2 / (4 pi)` (Biot-Savart) and the norm of
    /// the Hessian of `w` is at most `2 bound_3 / (4 pi)`.
    fn segment_bound(&self, lo: V3, hi: V3, cube: bool, limit: f64) -> f64 {
        if self.segs.is_empty() {
            return 0.0;
        }
        let inv = |d2: f64| {
            if cube {
                1.0 / (d2 * d2.sqrt())
            } else {
                1.0 / d2
            }
        };
        let mut total = 0.0;
        let mut stack = [0usize; STACK];
        let mut sp = 1;
        while sp > 0 {
            sp -= 1;
            let n = stack[sp];
            let node = &self.seg_tree.nodes[n];
            let d2 = box_dist2(lo, hi, node.lo, node.hi);
            if d2 > 0.0 && box_dist2(node.lo, node.lo, node.hi, node.hi) <= d2 {
                total += self.seg_weight[n] * inv(d2); // far compared to its size
            } else if node.is_leaf() {
                for s in &self.segs[node.items()] {
                    let d2 = box_dist2(lo, hi, s.lo, s.hi);
                    if d2 == 0.0 {
                        return f64::INFINITY;
                    }
                    total += s.weight * inv(d2);
                }
            } else {
                stack[sp] = node.right;
                stack[sp + 1] = n + 1;
                sp += 2;
            }
            if total > limit {
                return total;
            }
        }
        total
    }

    /// Decides the voxels of the index box `lo..hi` into `rows`.
    fn block(&self, frame: &Frame, lo: [usize; 3], hi: [usize; 3], rows: &mut Rows) {
        if (0..3).all(|a| hi[a] - lo[a] == 1) {
            if self.inside(frame.point(lo), 0) {
                rows.set(lo[0], hi[0], lo[1], lo[2]);
            }
            return;
        }
        let cmin = frame.point(lo);
        let cmax = frame.point(hi.map(|x| x - 1));
        if !self.touches(cmin, cmax) {
            // Fill from the centre value if the gradient bound keeps all of the box on
            // its side of 1/2.
            let q0 = [0, 1, 2].map(|a| 0.5 * (cmin[a] + cmax[a]));
            let (w0, est) = self.winding(q0, STAGES[0]);
            let slack = FOUR_PI * ((w0 - 0.5).abs() - est);
            let h = 0.5 * norm(sub(cmax, cmin));
            if slack > 0.0 && h * self.segment_bound(cmin, cmax, false, slack / h) < slack {
                if w0 >= 0.5 {
                    for k in lo[2]..hi[2] {
                        for j in lo[1]..hi[1] {
                            rows.set(lo[0], hi[0], j, k);
                        }
                    }
                }
                return;
            }
            // Trilinear interpolation error: at most sum_a H_a^2 / 8 times the Hessian
            // bound.
            if (0..3).all(|a| hi[a] - lo[a] >= 3) {
                let h2: f64 = (0..3).map(|a| (cmax[a] - cmin[a]).powi(2)).sum();
                let scale = h2 / 8.0 * 2.0 / FOUR_PI;
                let limit = INTERPOLATION_ERROR / scale;
                let e_int = scale * self.segment_bound(cmin, cmax, true, limit);
                if e_int <= INTERPOLATION_ERROR {
                    self.interpolate(frame, lo, hi, e_int, rows);
                    return;
                }
            }
        }
        for (lo, hi) in halves(lo, hi) {
            self.block(frame, lo, hi, rows);
        }
    }

    /// Decides a box that no triangle meets from accurate values at its eight corner
    /// centres, interpolated trilinearly with error at most `e_int`. A voxel too close
    /// to 1/2 for that is evaluated on its own; if there are many, the box is split in
    /// two first (the bound shrinks with the square of the size).
    fn interpolate(
        &self,
        frame: &Frame,
        lo: [usize; 3],
        hi: [usize; 3],
        e_int: f64,
        rows: &mut Rows,
    ) {
        let last = hi.map(|x| x - 1);
        let mut corner = [0.0; 8];
        let mut err = 0.0f64;
        for (c, value) in corner.iter_mut().enumerate() {
            let idx = [0, 1, 2].map(|a| if c >> a & 1 == 1 { last[a] } else { lo[a] });
            let (w, est) = self.winding(frame.point(idx), STAGES[LAST]);
            *value = w;
            err = err.max(est);
        }
        let margin = e_int + err;
        let t = |a: usize, n: usize| (n - lo[a]) as f64 / (last[a] - lo[a]).max(1) as f64;
        let value = |[i, j, k]: [usize; 3]| {
            let (tx, ty, tz) = (t(0, i), t(1, j), t(2, k));
            let c = [0, 1, 2, 3].map(|n| corner[n] + tz * (corner[n + 4] - corner[n]));
            let (y0, y1) = (c[0] + ty * (c[2] - c[0]), c[1] + ty * (c[3] - c[1]));
            y0 + tx * (y1 - y0)
        };
        if (0..3).any(|a| hi[a] - lo[a] >= 4) {
            let mut unclear = 0;
            for_each_index(lo, hi, |idx| {
                unclear += usize::from((value(idx) - 0.5).abs() <= margin);
            });
            if unclear > 16 {
                let size2 = |lo: [usize; 3], hi: [usize; 3]| -> f64 {
                    (0..3).map(|a| ((hi[a] - 1 - lo[a]) as f64).powi(2)).sum()
                };
                let whole = size2(lo, hi);
                for (lo, hi) in halves(lo, hi) {
                    self.interpolate(frame, lo, hi, e_int * size2(lo, hi) / whole, rows);
                }
                return;
            }
        }
        for_each_index(lo, hi, |idx| {
            let w = value(idx);
            let inside = if (w - 0.5).abs() > margin {
                w >= 0.5
            } else {
                self.inside(frame.point(idx), LAST)
            };
            if inside {
                rows.set(idx[0], idx[0] + 1, idx[1], idx[2]);
            }
        });
    }
}

/// The decided voxels of a brick `j0..j1` x `k0..k1` (all of x): one bit row per
/// `(j, k)`, bit `i` of row `(j, k)` being voxel `(i, j, k)`.
struct Rows {
    lo: [usize; 2],
    hi: [usize; 2],
    words_per_row: usize,
    bits: Vec<u64>,
}

impl Rows {
    fn new(lo: [usize; 2], hi: [usize; 2], nx: usize) -> Rows {
        let words_per_row = nx.div_ceil(64);
        let n = (hi[0] - lo[0]) * (hi[1] - lo[1]);
        Rows {
            lo,
            hi,
            words_per_row,
            bits: vec![0; n * words_per_row],
        }
    }

    fn row(&self, j: usize, k: usize) -> std::ops::Range<usize> {
        let r = (j - self.lo[0]) + (self.hi[0] - self.lo[0]) * (k - self.lo[1]);
        r * self.words_per_row..(r + 1) * self.words_per_row
    }

    /// Sets voxels `i0..i1` of row `(j, k)`.
    fn set(&mut self, i0: usize, i1: usize, j: usize, k: usize) {
        let range = self.row(j, k);
        let words = &mut self.bits[range];
        let mut i = i0;
        while i < i1 {
            let (w, b) = (i / 64, i % 64);
            let n = (64 - b).min(i1 - i);
            words[w] |= if n == 64 { !0 } else { ((1u64 << n) - 1) << b };
            i += n;
        }
    }

    /// ORs the rows into the words of a grid of `shape`.
    fn merge_into(&self, words: &mut [u64], shape: [usize; 3]) {
        let [nx, ny, _] = shape;
        for k in self.lo[1]..self.hi[1] {
            for j in self.lo[0]..self.hi[0] {
                let offset = nx * (j + ny * k);
                for (w, &s) in self.bits[self.row(j, k)].iter().enumerate() {
                    if s == 0 {
                        continue;
                    }
                    let bit = offset + 64 * w;
                    let (n, shift) = (bit / 64, bit % 64);
                    words[n] |= s << shift;
                    if shift != 0 && s >> (64 - shift) != 0 {
                        words[n + 1] |= s >> (64 - shift);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::Rng;
    use crate::voxel::voxelise;

    use crate::testing::meshes::{
        flipped, merge, rotation, surface_distance, transformed, uv_sphere, winding_number, Mesh,
    };

    // ---------- mesh builders ----------

    /// Axis-aligned box `[lo, hi]`, 12 outward triangles.
    fn boxed(lo: V3, hi: V3) -> Mesh {
        let v: Vec<V3> = (0..8)
            .map(|m| [0, 1, 2].map(|a| if m >> a & 1 == 1 { hi[a] } else { lo[a] }))
            .collect();
        // Outward quads by corner bit masks.
        let quads = [
            [0, 2, 3, 1], // z = lo
            [4, 5, 7, 6], // z = hi
            [0, 1, 5, 4], // y = lo
            [2, 6, 7, 3], // y = hi
            [0, 4, 6, 2], // x = lo
            [1, 3, 7, 5], // x = hi
        ];
        let t = quads
            .iter()
            .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
            .collect();
        (v, t)
    }

    fn l_prism(z0: f64, z1: f64) -> Mesh {
        let poly = [
            [0.0, 0.0],
            [2.0, 0.0],
            [2.0, 1.0],
            [1.0, 1.0],
            [1.0, 2.0],
            [0.0, 2.0],
        ];
        let m = poly.len() as u32;
        let mut v: Vec<V3> = poly.iter().map(|p| [p[0], p[1], z0]).collect();
        v.extend(poly.iter().map(|p| [p[0], p[1], z1]));
        // A fan from the reflex vertex 3, which sees the whole polygon.
        let mut t: Vec<[u32; 3]> = Vec::new();
        for [a, b, c] in [[3, 4, 5], [3, 5, 0], [3, 0, 1], [3, 1, 2]] {
            t.push([a + m, b + m, c + m]); // top: counter-clockwise seen from above
            t.push([a, c, b]); // bottom
        }
        for p in 0..m {
            let q = (p + 1) % m;
            t.push([p, q, q + m]);
            t.push([p, q + m, p + m]);
        }
        (v, t)
    }

    /// The mesh without the triangles `holes`.
    fn without((v, t): &Mesh, holes: &[usize]) -> Mesh {
        let t = (0..t.len())
            .filter(|n| !holes.contains(n))
            .map(|n| t[n])
            .collect();
        (v.clone(), t)
    }

    /// Shuffled triangles with three vertices of their own each, randomly rotated.
    fn soup((v, t): &Mesh, seed: u64) -> Mesh {
        let mut rng = Rng(seed);
        let mut t = t.clone();
        rng.shuffle(&mut t);
        let (mut sv, mut st) = (Vec::new(), Vec::new());
        for tri in &mut t {
            tri.rotate_left((rng.next() % 3) as usize);
            let base = sv.len() as u32;
            sv.extend(tri.iter().map(|&x| v[x as usize]));
            st.push([base, base + 1, base + 2]);
        }
        (sv, st)
    }

    /// The triangles of a UV sphere whose centroid has `z > 0` (an open cap).
    fn hemisphere(stacks: usize, slices: usize) -> Mesh {
        let (v, t) = uv_sphere([0.0; 3], 1.0, stacks, slices);
        let t = t
            .into_iter()
            .filter(|x| x.iter().map(|&i| v[i as usize][2]).sum::<f64>() > 0.0)
            .collect();
        (v, t)
    }

    // ---------- independent oracle ----------

    /// Every voxel index and centre of a grid, x fastest.
    fn centres(origin: V3, pitch: f64, shape: [usize; 3]) -> Vec<([usize; 3], V3)> {
        let mut out = Vec::new();
        for_each_index([0; 3], shape, |idx| {
            let c = [0, 1, 2].map(|a| origin[a] + (idx[a] as f64 + 0.5) * pitch);
            out.push((idx, c));
        });
        out
    }

    fn get(grid: &VoxelGrid, idx: [usize; 3]) -> bool {
        grid.get(idx[0] as i64, idx[1] as i64, idx[2] as i64)
    }

    fn random_point(rng: &mut Rng, lo: f64, hi: f64) -> V3 {
        [0, 1, 2].map(|_| lo + (hi - lo) * (rng.next() % 1_000_003) as f64 / 1_000_003.0)
    }

    // ---------- tests ----------

    #[test]
    fn closed_meshes_match_the_parity_voxeliser() {
        let cavity = merge(&[
            boxed([0.13, 0.21, 0.17], [4.71, 4.63, 4.83]),
            flipped(boxed([1.37, 1.29, 1.41], [3.33, 3.47, 3.61])),
        ]);
        let two_boxes = merge(&[
            boxed([0.31, 0.27, 0.33], [3.71, 2.69, 2.77]),
            boxed([1.29, 1.33, 1.27], [4.69, 3.73, 3.71]),
        ]);
        let cases: [(Mesh, V3, f64, [usize; 3]); 6] = [
            (
                boxed([1.23, 0.37, 2.11], [5.71, 3.93, 9.27]),
                [0.0; 3],
                0.5,
                [14, 10, 21],
            ),
            (
                uv_sphere([0.02, -0.03, 0.01], 1.0, 12, 20),
                [-1.13; 3],
                0.097,
                [24, 25, 23],
            ),
            (
                transformed(
                    l_prism(-0.41, 0.83),
                    rotation([0.3, -0.5, 0.8], 0.7),
                    [0.1, 0.05, -0.2],
                ),
                [-1.61, -1.57, -1.63],
                0.123,
                [30, 29, 31],
            ),
            (cavity.clone(), [-0.03; 3], 0.25, [20, 20, 20]),
            (two_boxes, [0.0; 3], 0.25, [20, 17, 17]),
            // The cavity again, sticking out of a grid that is not a multiple of 64 long.
            (cavity, [1.01, -0.3, 0.9], 0.11, [37, 19, 23]),
        ];
        for (n, (mesh, origin, pitch, shape)) in cases.iter().enumerate() {
            assert!(mesh_is_closed(&mesh.1), "case {n}");
            let nearest = centres(*origin, *pitch, *shape)
                .iter()
                .map(|(_, c)| surface_distance(mesh, *c))
                .fold(f64::INFINITY, f64::min);
            assert!(nearest > 1e-6, "case {n}: a centre lies on the surface");
            let parity = voxelise(&mesh.0, &mesh.1, *origin, *pitch, *shape).unwrap();
            let winding = voxelise_winding(&mesh.0, &mesh.1, *origin, *pitch, *shape).unwrap();
            let total = (shape[0] * shape[1] * shape[2]) as u64;
            assert!(parity.count() > 50 && parity.count() < total, "case {n}");
            assert_eq!(winding, parity, "case {n}");
        }
    }

    #[test]
    fn sphere_with_a_small_hole_gives_the_closed_grid() {
        // Triangles about 0.05 across, voxels 0.1: a hole of three adjacent triangles
        // (one quad and a neighbour) does not move any centre across 1/2.
        let closed = uv_sphere([0.013, -0.021, 0.007], 1.0, 60, 120);
        let slices = 120;
        let quad = 2 * slices + 2 * (25 * slices + 37);
        let open = without(&closed, &[quad, quad + 1, quad + 2]);
        assert!(!mesh_is_closed(&open.1) && mesh_is_closed(&closed.1));
        let (origin, pitch, shape) = ([-1.2; 3], 0.1, [24, 24, 24]);
        let expect = voxelise(&closed.0, &closed.1, origin, pitch, shape).unwrap();
        let got = voxelise_winding(&open.0, &open.1, origin, pitch, shape).unwrap();
        assert!(expect.count() > 3000);
        assert_eq!(got, expect);
        // The hole has a boundary of 5 edges and the closed sphere none.
        let field = |m: &Mesh| Field::new(&m.0, &m.1).unwrap();
        assert_eq!(field(&open).segs.len(), 5);
        assert!(field(&closed).segs.is_empty());
    }

    #[test]
    fn overlapping_shells_give_their_union() {
        let a = uv_sphere([-0.31, 0.02, 0.01], 1.0, 10, 18);
        let b = transformed(
            uv_sphere([0.0; 3], 0.8, 9, 14),
            rotation([1.0, 2.0, 0.5], 0.4),
            [0.47, 0.11, -0.06],
        );
        let both = merge(&[a.clone(), b.clone()]);
        let (origin, pitch, shape) = ([-1.45, -1.13, -1.07], 0.1, [30, 23, 22]);
        let ga = voxelise(&a.0, &a.1, origin, pitch, shape).unwrap();
        let gb = voxelise(&b.0, &b.1, origin, pitch, shape).unwrap();
        let got = voxelise_winding(&both.0, &both.1, origin, pitch, shape).unwrap();
        let mut overlap = 0;
        for (idx, c) in centres(origin, pitch, shape) {
            let (ia, ib) = (get(&ga, idx), get(&gb, idx));
            assert_eq!(get(&got, idx), ia || ib, "{idx:?}");
            if ia && ib {
                overlap += 1;
                assert!((winding_number(&both, c) - 2.0).abs() < 1e-9);
            }
        }
        assert!(overlap > 100, "{overlap}");
    }

    #[test]
    fn inverted_meshes_give_empty_grids() {
        for mesh in [
            flipped(uv_sphere([0.0; 3], 1.0, 10, 16)),
            flipped(boxed([-0.73, -0.61, -0.87], [0.91, 0.77, 0.69])),
            flipped(hemisphere(10, 16)),
        ] {
            let grid = voxelise_winding(&mesh.0, &mesh.1, [-1.2; 3], 0.1, [24, 24, 24]).unwrap();
            assert_eq!(grid.count(), 0);
            // ... while the parity voxeliser counts winding -1 as inside.
            if mesh_is_closed(&mesh.1) {
                let parity = voxelise(&mesh.0, &mesh.1, [-1.2; 3], 0.1, [24, 24, 24]).unwrap();
                assert!(parity.count() > 1000);
            }
        }
    }

    #[test]
    fn a_soup_gives_the_grid_of_the_indexed_mesh() {
        let sphere = uv_sphere([0.01, 0.02, -0.03], 1.0, 14, 22);
        let cap = hemisphere(14, 22);
        let (origin, pitch, shape) = ([-1.17, -1.21, -1.19], 0.1, [24, 25, 23]);
        for (n, mesh) in [sphere, cap].iter().enumerate() {
            let indexed = voxelise_winding(&mesh.0, &mesh.1, origin, pitch, shape).unwrap();
            assert!(indexed.count() > 1000, "{n}");
            for seed in 1..4 {
                let s = soup(mesh, seed);
                assert!(!mesh_is_closed(&s.1));
                let grid = voxelise_winding(&s.0, &s.1, origin, pitch, shape).unwrap();
                assert_eq!(grid, indexed, "mesh {n} seed {seed}");
                // Unshared but identical vertices still cancel their edges.
                let segs = Field::new(&s.0, &s.1).unwrap().segs.len();
                assert_eq!(segs, [0, 22][n]);
            }
        }
    }

    #[test]
    fn closedness_is_combinatorial() {
        let sphere = uv_sphere([0.0; 3], 1.0, 8, 12);
        let cavity = merge(&[
            boxed([0.0; 3], [4.0; 3]),
            flipped(boxed([1.0; 3], [2.0; 3])),
        ]);
        for mesh in [
            &sphere,
            &boxed([0.0; 3], [1.0; 3]),
            &l_prism(0.0, 1.0),
            &cavity,
        ] {
            assert!(mesh_is_closed(&mesh.1));
        }
        assert!(!mesh_is_closed(&without(&sphere, &[40]).1));
        assert!(!mesh_is_closed(&soup(&sphere, 3).1));
        let mut one_flipped = sphere.1.clone();
        one_flipped[17].swap(1, 2);
        assert!(!mesh_is_closed(&one_flipped));
        let mut doubled = sphere.1.clone();
        doubled.push(sphere.1[5]);
        assert!(!mesh_is_closed(&doubled));
        // Two copies of a closed mesh on the same vertices: every edge used 4 times.
        let twice: Vec<[u32; 3]> = sphere.1.iter().chain(&sphere.1).copied().collect();
        assert!(!mesh_is_closed(&twice));
        assert!(!mesh_is_closed(&[[0, 1, 1], [1, 0, 1]]));
        assert!(mesh_is_closed(&[]));
    }

    #[test]
    fn open_meshes_match_the_direct_oracle() {
        // Meshes with boundaries, on grids large enough for box fills, interpolated
        // boxes and refined stages to happen; every centre clear of 1/2 and of the
        // surface is compared with the direct sum.
        let open_box = without(&boxed([-0.71, -0.63, -0.59], [0.67, 0.73, 0.61]), &[2, 3]);
        let tube = {
            let (v, t) = uv_sphere([0.0; 3], 1.0, 8, 14);
            let t = t
                .into_iter()
                .filter(|x| x.iter().all(|&i| v[i as usize][2].abs() < 0.99))
                .collect();
            (v, t)
        };
        let sheet: Mesh = (
            vec![
                [-0.9, -0.8, 0.1],
                [0.8, -0.9, -0.2],
                [0.0, 0.9, 0.3],
                [0.2, 0.1, 0.9],
            ],
            vec![[0, 1, 2], [1, 3, 2]],
        );
        let cases = [
            (hemisphere(10, 18), 32),
            (open_box, 28),
            (tube, 28),
            (sheet, 24),
            (
                soup(&without(&uv_sphere([0.0; 3], 0.9, 9, 16), &[30, 31, 50]), 5),
                24,
            ),
        ];
        for (n, (mesh, size)) in cases.iter().enumerate() {
            let pitch = 2.5 / *size as f64;
            let origin = [-1.25 + 0.013, -1.25 - 0.007, -1.25 + 0.003];
            let shape = [*size, size + 1, size - 1];
            let grid = voxelise_winding(&mesh.0, &mesh.1, origin, pitch, shape).unwrap();
            let (mut compared, mut set) = (0, 0);
            for (idx, c) in centres(origin, pitch, shape) {
                let w = winding_number(mesh, c);
                if (w - 0.5).abs() < 1e-6 || surface_distance(mesh, c) < 1e-9 {
                    continue;
                }
                assert_eq!(get(&grid, idx), w >= 0.5, "mesh {n} voxel {idx:?} w {w}");
                compared += 1;
                set += usize::from(w >= 0.5);
            }
            let total = shape[0] * shape[1] * shape[2];
            assert!(compared + 10 > total, "mesh {n}: {compared}");
            // Off a lone sheet w < 1/2 (it tends to 1/2 just behind it).
            assert!(if n == 3 { set == 0 } else { set > 200 }, "mesh {n}: {set}");
        }
    }

    #[test]
    fn values_near_one_half_follow_the_direct_sum() {
        // A cap bounded by the plane z = 0 has w = 1/2 exactly on the disc it spans.
        // Layers of centres 2e-4 and 3e-4 off that disc have |w - 1/2| ~ 1e-4: below
        // the error of the fast stages, so only their estimates (and the interpolation
        // bounds) keep the decisions right.
        let cap = hemisphere(10, 18);
        let pitch = 2.5 / 24.0;
        let mut near = 0;
        for dz in [2e-4, -3e-4] {
            let origin = [-1.25 + 0.013, -1.25 - 0.007, dz - 3.5 * pitch];
            let shape = [24, 25, 7];
            let grid = voxelise_winding(&cap.0, &cap.1, origin, pitch, shape).unwrap();
            for (idx, c) in centres(origin, pitch, shape) {
                let w = winding_number(&cap, c);
                if (w - 0.5).abs() < 1e-6 || surface_distance(&cap, c) < 1e-9 {
                    continue;
                }
                near += usize::from((w - 0.5).abs() < 1e-3);
                assert_eq!(get(&grid, idx), w >= 0.5, "voxel {idx:?} w {w}");
            }
        }
        assert!(near > 500, "{near}");
    }

    #[test]
    fn interpolated_boxes_follow_the_direct_sum() {
        // A grid over the opening of a large box without its top face, 1.4 to 3.8 from
        // one edge of it: there the boxes straddling w = 1/2 (exactly 1/2 on the
        // opening) are interpolated, and a layer of centres 2e-4 above the opening
        // (inside interpolated boxes) has |w - 1/2| ~ 2e-5, below the interpolation
        // error.
        let pitch = 0.05;
        let open_box = without(&boxed([-2.6, -4.1, -6.0], [5.0, 3.9, 0.0]), &[2, 3]);
        let origin = [-1.2 + 0.011, -1.2 - 0.009, 2e-4 - 26.5 * pitch];
        let shape = [48, 49, 47];
        let grid = voxelise_winding(&open_box.0, &open_box.1, origin, pitch, shape).unwrap();
        let (mut near, mut set) = (0, 0);
        for (idx, c) in centres(origin, pitch, shape) {
            let w = winding_number(&open_box, c);
            if (w - 0.5).abs() < 1e-6 {
                continue;
            }
            near += usize::from((w - 0.5).abs() < 1e-4);
            set += usize::from(w >= 0.5);
            assert_eq!(get(&grid, idx), w >= 0.5, "voxel {idx:?} w {w}");
        }
        assert!(near > 1000 && set > 10_000, "{near} {set}");
    }

    #[test]
    fn fast_evaluation_matches_the_direct_sum() {
        // 10^4 random points around an open sphere of 3 200 triangles: each stage is
        // within its error estimate (what the decisions rely on) and a fine acceptance
        // reaches 1e-6.
        let mesh = without(&uv_sphere([0.0; 3], 1.0, 40, 40), &[700, 701, 702]);
        let field = Field::new(&mesh.0, &mesh.1).unwrap();
        let mut rng = Rng(0x5eed);
        let mut worst = [0.0f64; 4];
        let mut tested = 0;
        while tested < 10_000 {
            let p = random_point(&mut rng, -1.6, 1.6);
            if (norm(p) - 1.0).abs() < 0.01 {
                continue; // near the surface (the polyhedron is within 0.01 of the unit sphere)
            }
            tested += 1;
            let exact = field.winding_direct(p);
            if tested % 100 == 0 {
                assert!((exact - winding_number(&mesh, p)).abs() < 1e-9);
            }
            for (s, beta) in STAGES.into_iter().chain([16.0]).enumerate() {
                let (w, est) = field.winding(p, beta);
                let err = (w - exact).abs();
                assert!(
                    err <= est,
                    "beta {beta} at {p:?}: error {err} > estimate {est}"
                );
                worst[s] = worst[s].max(err);
            }
        }
        let bounds = [1e-2, 2e-3, 1e-4, 1e-6];
        assert!((0..4).all(|s| worst[s] < bounds[s]), "{worst:?}");
        // The far field was really used (a flat stack of tiny triangles is all direct).
        assert!(worst[0] > 1e-6, "{worst:?}");
    }

    #[test]
    fn expansion_is_third_order() {
        // The error of the far field of a patch falls like d^-5 (d^-4 without the
        // third-order term).
        let (v, t) = uv_sphere([0.3, 0.1, -0.2], 1.0, 8, 12);
        let tris: Vec<[V3; 3]> = t[30..37].iter().map(|x| x.map(|i| v[i as usize])).collect();
        let e = Expansion::new(&tris);
        let error = |d: f64| {
            let q = [0, 1, 2].map(|a| e.centre[a] + d * [0.6, -0.48, 0.64][a]);
            let exact: f64 = tris.iter().map(|x| solid_angle(x, q)).sum();
            let r = sub(e.centre, q);
            (exact - e.eval(r, dot(r, r))).abs()
        };
        for d in [4.0, 8.0, 16.0] {
            let ratio = error(d) / error(2.0 * d);
            assert!(ratio > 26.0 && ratio < 40.0, "d {d}: {ratio}");
        }
        assert!(error(4.0) < 3e-6, "{}", error(4.0));
    }

    #[test]
    fn gradient_and_hessian_bounds_hold() {
        // |grad w| <= B2 / 4pi and |d2w/du2| <= 2 B3 / 4pi in boxes that no triangle meets,
        // checked by central differences of the direct sum.
        let mesh = hemisphere(8, 12);
        let field = Field::new(&mesh.0, &mesh.1).unwrap();
        let mut rng = Rng(99);
        let mut checked = 0;
        for _ in 0..400 {
            let c = random_point(&mut rng, -1.5, 1.5);
            let half = 0.05 + 0.2 * (rng.next() % 1000) as f64 / 1000.0;
            let (lo, hi) = (c.map(|x| x - half), c.map(|x| x + half));
            if field.touches(lo, hi) {
                continue;
            }
            let g = field.segment_bound(lo, hi, false, f64::INFINITY) / FOUR_PI;
            let hb = 2.0 * field.segment_bound(lo, hi, true, f64::INFINITY) / FOUR_PI;
            let p = [0, 1, 2].map(|a| lo[a] + (hi[a] - lo[a]) * (rng.next() % 100) as f64 / 99.0);
            let w = |q: V3| field.winding_direct(q);
            let step = 1e-4;
            let at = |u: V3, s: f64| [0, 1, 2].map(|a| p[a] + s * u[a]);
            let grad = [0, 1, 2].map(|a| {
                let mut u = [0.0; 3];
                u[a] = 1.0;
                (w(at(u, step)) - w(at(u, -step))) / (2.0 * step)
            });
            assert!(
                norm(grad) <= g * (1.0 + 1e-3) + 1e-6,
                "{} > {g}",
                norm(grad)
            );
            let u = random_point(&mut rng, -1.0, 1.0);
            let u = u.map(|x| x / norm(u));
            let second = (w(at(u, step)) - 2.0 * w(p) + w(at(u, -step))) / (step * step);
            assert!(second.abs() <= hb * (1.0 + 1e-3) + 1e-3, "{second} > {hb}");
            checked += 1;
        }
        assert!(checked > 100, "{checked}");
    }

    #[test]
    fn degenerate_and_outside_cases() {
        // Only zero-area triangles: winding number 0 everywhere.
        let flat: Mesh = (
            vec![[0.0; 3], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]],
            vec![[0, 1, 2], [0, 0, 1]],
        );
        let grid = voxelise_winding(&flat.0, &flat.1, [-1.0; 3], 0.5, [5, 5, 5]).unwrap();
        assert_eq!(grid.count(), 0);
        // A box around the whole grid fills it, one beside it leaves it empty.
        let (v, t) = boxed([-10.0; 3], [10.0; 3]);
        let grid = voxelise_winding(&v, &t, [-8.0; 3], 0.2, [67, 3, 5]).unwrap();
        assert_eq!(grid.count(), 67 * 15);
        let (v, t) = boxed([10.0; 3], [11.0; 3]);
        let grid = voxelise_winding(&v, &t, [0.0; 3], 1.0, [3, 4, 5]).unwrap();
        assert_eq!(grid.count(), 0);
        // A lone triangle: w is below 1/2 everywhere off it.
        let tri: Mesh = (
            vec![[0.1, 0.2, 0.3], [2.1, 0.4, 0.2], [0.3, 1.9, 0.5]],
            vec![[0, 1, 2]],
        );
        let grid = voxelise_winding(&tri.0, &tri.1, [-0.5; 3], 0.25, [12, 12, 12]).unwrap();
        assert_eq!(grid.count(), 0);
    }

    #[test]
    fn validation_errors_match_voxelise() {
        let (v, t) = boxed([0.0; 3], [1.0; 3]);
        let mut nan = v.clone();
        nan[5][1] = f64::NAN;
        let mut inf = v.clone();
        inf[2][0] = f64::INFINITY;
        let mut bad_t = t.clone();
        bad_t[7][2] = 8;
        let ok = ([0.0; 3], 0.5, [2, 2, 2]);
        type Case = (Vec<V3>, Vec<[u32; 3]>, (V3, f64, [usize; 3]));
        let cases: Vec<Case> = vec![
            (nan, t.clone(), ok),
            (inf, t.clone(), ok),
            (v.clone(), bad_t, ok),
            (v.clone(), vec![], ok),
            (v.clone(), t.clone(), ([0.0; 3], 0.0, [2, 2, 2])),
            (v.clone(), t.clone(), ([0.0; 3], -1.0, [2, 2, 2])),
            (v.clone(), t.clone(), ([0.0; 3], f64::NAN, [2, 2, 2])),
            (v.clone(), t.clone(), ([0.0; 3], f64::INFINITY, [2, 2, 2])),
            (v.clone(), t.clone(), ([f64::NAN, 0.0, 0.0], 0.5, [2, 2, 2])),
            (
                v.clone(),
                t.clone(),
                ([0.0, 0.0, f64::NEG_INFINITY], 0.5, [2, 2, 2]),
            ),
            (v.clone(), t.clone(), ([0.0; 3], 0.5, [0, 2, 2])),
            (v.clone(), t.clone(), ([0.0; 3], 0.5, [2, 2, 0])),
            (v.clone(), t.clone(), ([0.0; 3], 0.5, [usize::MAX, 2, 2])),
            (v.clone(), t.clone(), ([1e308; 3], 1e308, [2, 2, 2])),
            // Several faults: the grid is checked first, as in `voxelise`.
            (vec![[f64::NAN; 3]], vec![], ([0.0; 3], 0.0, [2, 2, 2])),
        ];
        for (v, t, (origin, pitch, shape)) in &cases {
            let expect = voxelise(v, t, *origin, *pitch, *shape).unwrap_err();
            assert!(matches!(expect, crate::error::CoreError::InvalidInput(_)));
            assert_eq!(
                voxelise_winding(v, t, *origin, *pitch, *shape).unwrap_err(),
                expect
            );
        }
        assert!(voxelise_winding(&v, &t, ok.0, ok.1, ok.2).is_ok());
    }

    /// CPU seconds used by this process so far (Linux; 0 elsewhere).
    fn cpu_seconds() -> f64 {
        let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
        let fields: Vec<&str> = stat
            .rsplit(')')
            .next()
            .unwrap_or("")
            .split_whitespace()
            .collect();
        let ticks = |n: usize| {
            fields
                .get(n)
                .and_then(|x| x.parse::<f64>().ok())
                .unwrap_or(0.0)
        };
        (ticks(11) + ticks(12)) / 100.0
    }

    /// `cargo test --release -- --ignored --nocapture winding_timing`
    #[test]
    #[ignore]
    fn winding_timing() {
        let sphere = uv_sphere([0.0; 3], 1.0, 51, 100);
        let open = without(&sphere, &(2000..2006).collect::<Vec<_>>());
        let cap = hemisphere(51, 100);
        for (name, mesh) in [("open sphere", &open), ("hemisphere", &cap)] {
            for n in [128, 256] {
                let pitch = 2.2 / n as f64;
                let mut times = Vec::new();
                let mut count = 0;
                let cpu = cpu_seconds();
                for _ in 0..3 {
                    let start = std::time::Instant::now();
                    let grid =
                        voxelise_winding(&mesh.0, &mesh.1, [-1.1; 3], pitch, [n, n, n]).unwrap();
                    times.push(start.elapsed().as_secs_f64());
                    count = grid.count();
                }
                let cpu = (cpu_seconds() - cpu) / 3.0;
                times.sort_by(f64::total_cmp);
                let vol = count as f64 * pitch.powi(3);
                println!(
                    "{name}, {} triangles, {n}^3: best {:.3} s, median {:.3} s, cpu {cpu:.3} s, \
                     volume {vol:.4}",
                    mesh.1.len(),
                    times[0],
                    times[1]
                );
            }
        }
        let (origin, pitch) = ([-1.1; 3], 2.2 / 256.0);
        let start = std::time::Instant::now();
        let closed = voxelise(&sphere.0, &sphere.1, origin, pitch, [256; 3]).unwrap();
        println!(
            "parity voxelise, closed sphere, 256^3: {:?}",
            start.elapsed()
        );
        let holed = voxelise_winding(&open.0, &open.1, origin, pitch, [256; 3]).unwrap();
        let differ: u32 = (closed.words().iter().zip(holed.words()))
            .map(|(a, b)| (a ^ b).count_ones())
            .sum();
        println!("open sphere vs closed sphere at 256^3: {differ} voxels differ");
        for (idx, c) in centres(origin, pitch, [256; 3]) {
            if get(&closed, idx) != get(&holed, idx) {
                let w = winding_number(&open, c);
                println!("  {idx:?}: direct w = {w:.6}");
                assert_eq!(get(&holed, idx), w >= 0.5);
            }
        }
    }
}
