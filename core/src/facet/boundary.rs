//! The boundary between inside and outside cells: kept 2-faces, merged per plane into
//! maximal polygons with holes, collinear vertices removed, watertightness checked.

use std::cmp::Ordering;
use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet};

use crate::error::{CoreError, CoreResult};
use crate::hash::FastMap;

use super::arrangement::{Cell, Incidence};
use super::exact::{cross, dot, normal, reduce, Vec3, Vertices};
use super::overlay::{Piece, OUTSIDE};

fn internal(msg: impl Into<String>) -> CoreError {
    CoreError::Internal(format!("facet boundary: {}", msg.into()))
}

/// A face of the model: loops of vertex indices (outer first, counter-clockwise seen from
/// outside, then holes), on plane `plane` (a distinct-plane index) with outward normal
/// `orient * (a, b, c)`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) struct Face {
    pub loops: Vec<Vec<u32>>,
    pub plane: usize,
    pub orient: i8,
}

/// A polygon on one plane: its vertices in order, each with the second plane of the edge
/// that leaves it (the edge from `lp[n].0` to `lp[n + 1].0` lies on that plane too).
pub(super) type Loop = Vec<(u32, u32)>;

/// The facet of `cell` on plane `q` as a loop counter-clockwise seen from outside the cell.
pub(super) fn facet_loop(
    cell: &Cell,
    inc: &Incidence,
    q: usize,
    planes: &[[i64; 4]],
    vt: &Vertices,
) -> CoreResult<Loop> {
    let qn = cell
        .planes
        .iter()
        .position(|&(p, _)| p as usize == q)
        .ok_or_else(|| internal("a facet on a plane that is not the cell's"))?;
    let vs: Vec<usize> = (0..cell.verts.len()).filter(|&i| inc.on(i, qn)).collect();
    let n = vs.len();
    if n < 3 {
        return Err(internal("a facet with fewer than 3 vertices"));
    }
    // Two vertices of the facet are adjacent iff they share a second cell plane.
    let mut nb: Vec<Vec<(usize, u32)>> = vec![Vec::with_capacity(2); n];
    for a in 0..n {
        for b in a + 1..n {
            if let (Some(r), _) = inc.common(vs[a], vs[b], qn) {
                let r = cell.planes[r].0;
                nb[a].push((b, r));
                nb[b].push((a, r));
            }
        }
    }
    if nb.iter().any(|l| l.len() != 2) {
        return Err(internal("a facet is not a simple cycle"));
    }
    let mut order: Loop = Vec::with_capacity(n);
    let (mut prev, mut cur) = (usize::MAX, 0usize);
    for _ in 0..n {
        let (next, r) = if nb[cur][0].0 != prev {
            nb[cur][0]
        } else {
            nb[cur][1]
        };
        order.push((cell.verts[vs[cur]], r));
        prev = cur;
        cur = next;
    }
    if cur != 0 {
        return Err(internal("a facet cycle does not close"));
    }
    // Orient: the facet lies on the cell's side of the second plane r of edge u -> v; seen
    // from the outward normal m = -side_q n_q, the facet is on the left: (m x d) . s_r n_r > 0.
    let ((u, r), (v, _)) = (order[0], order[1]);
    let r = r as usize;
    let m = normal(&planes[q]).map(|x| -x * cell.side_of(q) as i128);
    let d = vt.edge_dir(u, v, &planes[q], &planes[r])?;
    let left = dot(&cross(&m, &d)?, &normal(&planes[r]))? * cell.side_of(r) as i128;
    match left.cmp(&0) {
        Ordering::Greater => Ok(order),
        Ordering::Less => Ok(reversed(&order)),
        Ordering::Equal => Err(internal("a degenerate facet edge")),
    }
}

/// The same polygon traversed the other way (each edge keeps its second plane).
pub(super) fn reversed(lp: &[(u32, u32)]) -> Loop {
    let n = lp.len();
    (0..n)
        .map(|i| {
            let v = lp[n - 1 - i].0;
            // The edge leaving v backwards is the edge that entered v forwards.
            let r = lp[(2 * n - 2 - i) % n].1;
            (v, r)
        })
        .collect()
}

/// Compare the counter-clockwise angles (seen from `m`) from `b` to `d1` and to `d2`.
fn cmp_angle(b: &Vec3, d1: &Vec3, d2: &Vec3, m: &Vec3) -> CoreResult<Ordering> {
    let half = |d: &Vec3| -> CoreResult<u8> {
        let c = dot(&cross(b, d)?, m)?;
        Ok(if c > 0 || (c == 0 && dot(b, d)? > 0) {
            0
        } else {
            1
        })
    };
    let (h1, h2) = (half(d1)?, half(d2)?);
    if h1 != h2 {
        return Ok(h1.cmp(&h2));
    }
    // Same half-turn: d1 comes first iff d2 is counter-clockwise of d1.
    Ok(0.cmp(&dot(&cross(d1, d2)?, m)?))
}

struct UnionFind(Vec<usize>);

impl UnionFind {
    fn find(&mut self, mut a: usize) -> usize {
        while self.0[a] != a {
            self.0[a] = self.0[self.0[a]];
            a = self.0[a];
        }
        a
    }
    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            self.0[ra.max(rb)] = ra.min(rb);
        }
    }
}

/// Merge the polygons of one plane and orientation (outward normal `m`) into faces.
fn merge_group(
    q: usize,
    orient: i8,
    polys: &[Loop],
    planes: &[[i64; 4]],
    vt: &Vertices,
) -> CoreResult<Vec<Face>> {
    let m = normal(&planes[q]).map(|x| x * orient as i128);
    let mut uf = UnionFind((0..polys.len()).collect());
    let mut open: HashMap<(u32, u32), (usize, u32)> = HashMap::new();
    for (pi, poly) in polys.iter().enumerate() {
        for (n, &(a, r)) in poly.iter().enumerate() {
            let b = poly[(n + 1) % poly.len()].0;
            if let Some((pj, _)) = open.remove(&(b, a)) {
                uf.union(pi, pj);
            } else if open.insert((a, b), (pi, r)).is_some() {
                return Err(internal("two coplanar faces share a directed edge"));
            }
        }
    }
    let mut edges: Vec<((u32, u32), (usize, u32))> = open.into_iter().collect();
    edges.sort_unstable();
    let mut out: HashMap<u32, Vec<usize>> = HashMap::new();
    let mut dirs = Vec::with_capacity(edges.len());
    for (e, &((a, b), (_, r))) in edges.iter().enumerate() {
        out.entry(a).or_default().push(e);
        dirs.push(vt.edge_dir(a, b, &planes[q], &planes[r as usize])?);
    }
    let edges: Vec<((u32, u32), usize)> = edges.into_iter().map(|(e, (pi, _))| (e, pi)).collect();
    // Trace loops with the region on the left; at a vertex with several outgoing edges take
    // the first clockwise from the reversed incoming edge (the sharpest left turn), which
    // keeps each region corner with its own loop, so loops touch but never cross.
    let mut used = vec![false; edges.len()];
    let mut loops: BTreeMap<usize, Vec<(Vec<u32>, f64)>> = BTreeMap::new();
    for start in 0..edges.len() {
        if used[start] {
            continue;
        }
        let comp = uf.find(edges[start].1);
        let mut lp = Vec::new();
        let mut cur = start;
        loop {
            used[cur] = true;
            lp.push(edges[cur].0 .0);
            if uf.find(edges[cur].1) != comp {
                return Err(internal("a boundary loop spans two regions"));
            }
            let cands = out
                .get(&edges[cur].0 .1)
                .ok_or_else(|| internal("a boundary edge leads to a dead end"))?;
            let mut next = cands[0];
            if cands.len() > 1 {
                let back = dirs[cur].map(|x| -x);
                for &c in &cands[1..] {
                    if cmp_angle(&back, &dirs[c], &dirs[next], &m)? == Ordering::Greater {
                        next = c;
                    }
                }
            }
            if next == start {
                break;
            }
            if used[next] {
                return Err(internal("boundary loops cross"));
            }
            cur = next;
        }
        let area = signed_area(&lp, vt, &m);
        loops.entry(comp).or_default().push((lp, area));
    }
    let mut faces = Vec::with_capacity(loops.len());
    for (_, mut ls) in loops {
        // Exactly one loop per region winds positively (its outer boundary, possibly with
        // holes pinched onto it); the largest signed area is the robust way to find it.
        let outer = (0..ls.len())
            .max_by(|&a, &b| ls[a].1.total_cmp(&ls[b].1))
            .expect("a region has a loop");
        let first = ls.swap_remove(outer);
        let mut face = vec![first.0];
        face.extend(ls.into_iter().map(|l| l.0));
        faces.push(Face {
            loops: face,
            plane: q,
            orient,
        });
    }
    Ok(faces)
}

/// Twice the area of loop `lp` times `|m|`, positive when it winds counter-clockwise seen
/// from `m` (rounded: it only orders loops and weighs faces).
pub(super) fn signed_area(lp: &[u32], vt: &Vertices, m: &Vec3) -> f64 {
    let mf = m.map(|x| x as f64);
    let p0 = vt.approx[lp[0] as usize];
    let mut s = 0.0;
    for w in lp[1..].windows(2) {
        let (a, b) = (vt.approx[w[0] as usize], vt.approx[w[1] as usize]);
        let u = [a[0] - p0[0], a[1] - p0[1], a[2] - p0[2]];
        let v = [b[0] - p0[0], b[1] - p0[1], b[2] - p0[2]];
        s += (u[1] * v[2] - u[2] * v[1]) * mf[0]
            + (u[2] * v[0] - u[0] * v[2]) * mf[1]
            + (u[0] * v[1] - u[1] * v[0]) * mf[2];
    }
    s
}

/// The faces between inside and outside cells, merged into maximal polygons per plane:
/// every facet piece with an inside cell on one side and an outside cell (or the box's
/// outside) on the other, split where another piece's vertex lies on its edge, then merged.
/// Only the tests call it: the reference for the incremental [`Boundary`] the facet stage
/// keeps.
#[cfg(test)]
pub(super) fn extract(
    pieces: &[Piece],
    inside: &[bool],
    planes: &[[i64; 4]],
    vt: &Vertices,
) -> CoreResult<Vec<Face>> {
    let mut groups: BTreeMap<(usize, i8), Vec<Loop>> = BTreeMap::new();
    for piece in pieces {
        if let Some(g) = side_of(piece, inside) {
            groups.entry(g).or_default().push(wound(piece, g.1));
        }
    }
    insert_t_vertices(&mut groups, planes, vt)?;
    let mut faces = Vec::new();
    for ((q, orient), polys) in groups {
        faces.extend(merge_group(q, orient, &polys, planes, vt)?);
    }
    Ok(faces)
}

/// The line where planes `q` and `r` meet, canonically: its reduced direction `t` (first
/// non-zero component positive) and its point with coordinate 0 along `t`'s largest
/// component, as reduced homogeneous `(x_u, x_v, w)`, `w > 0`. Edges on one geometric line
/// get one key, whichever planes define them.
fn line_key(q: &[i64; 4], r: &[i64; 4]) -> CoreResult<([i128; 3], [i128; 3])> {
    let mut t = reduce(cross(&normal(q), &normal(r))?);
    if let Some(&first) = t.iter().find(|&&x| x != 0) {
        if first < 0 {
            t = t.map(|x| -x);
        }
    } else {
        return Err(internal("an edge on two parallel planes"));
    }
    let axis = (0..3).max_by_key(|&i| t[i].unsigned_abs()).unwrap_or(0);
    let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
    let [qu, qv, q3] = [q[u], q[v], q[3]].map(|x| x as i128);
    let [ru, rv, r3] = [r[u], r[v], r[3]].map(|x| x as i128);
    // [qu qv; ru rv] (x_u, x_v) = (-q3, -r3) by Cramer's rule; |entries| < 2^55.
    let mut w = qu * rv - qv * ru;
    let mut xu = qv * r3 - q3 * rv;
    let mut xv = q3 * ru - qu * r3;
    if w == 0 {
        return Err(internal("a line without a point off its axis"));
    }
    if w < 0 {
        (w, xu, xv) = (-w, -xu, -xv);
    }
    let g = super::exact::gcd(
        super::exact::gcd(w.unsigned_abs(), xu.unsigned_abs()),
        xv.unsigned_abs(),
    ) as i128;
    Ok((t, [xu / g, xv / g, w / g]))
}

/// Append to `out`, each with `r`, the vertices of a line (`vs`, sorted along it) strictly
/// between the ends `a` and `b` of an edge on it, from `a` to `b`: the T-vertices the
/// edge must pass through so that every edge is shared by exactly two faces.
fn push_between(out: &mut Loop, vs: &[u32], a: u32, b: u32, r: u32) -> CoreResult<()> {
    if vs.len() == 2 {
        return Ok(());
    }
    let (Some(ia), Some(ib)) = (
        vs.iter().position(|&x| x == a),
        vs.iter().position(|&x| x == b),
    ) else {
        return Err(internal("an edge end missing from its line"));
    };
    if ia < ib {
        out.extend(vs[ia + 1..ib].iter().map(|&w| (w, r)));
    } else {
        out.extend(vs[ib + 1..ia].iter().rev().map(|&w| (w, r)));
    }
    Ok(())
}

/// Sort `vs` along `t` exactly.
fn sort_along(vs: &mut [u32], t: &Vec3, vt: &Vertices) -> CoreResult<()> {
    let mut err = None;
    vs.sort_by(|&x, &y| {
        vt.cmp_along(x, y, t).unwrap_or_else(|e| {
            err = Some(e);
            Ordering::Equal
        })
    });
    err.map_or(Ok(()), Err)
}

/// Where a vertex of one polygon lies inside an edge of another (cells on either side of a
/// facet are cut differently, so their pieces meet in T-junctions), insert it into that
/// edge, so that every edge is then shared whole. The edges are grouped by their exact
/// line; on a closed surface, the vertices inside an edge are the ends of the edges across
/// it, on the same line.
#[cfg(test)]
fn insert_t_vertices(
    groups: &mut BTreeMap<(usize, i8), Vec<Loop>>,
    planes: &[[i64; 4]],
    vt: &Vertices,
) -> CoreResult<()> {
    type Key = ([i128; 3], [i128; 3]);
    let mut lines: HashMap<Key, Vec<u32>> = HashMap::new();
    let mut keys: Vec<Key> = Vec::new();
    for (&(q, _), polys) in groups.iter() {
        for lp in polys {
            for (n, &(a, r)) in lp.iter().enumerate() {
                let b = lp[(n + 1) % lp.len()].0;
                let key = line_key(&planes[q], &planes[r as usize])?;
                let on = lines.entry(key).or_default();
                on.push(a);
                on.push(b);
                keys.push(key);
            }
        }
    }
    for ((t, _), vs) in lines.iter_mut() {
        vs.sort_unstable();
        vs.dedup();
        sort_along(vs, t, vt)?;
    }
    let mut next_key = keys.iter();
    for polys in groups.values_mut() {
        for lp in polys.iter_mut() {
            let mut out: Loop = Vec::with_capacity(lp.len());
            for (n, &(a, r)) in lp.iter().enumerate() {
                out.push((a, r));
                let b = lp[(n + 1) % lp.len()].0;
                let key = next_key
                    .next()
                    .ok_or_else(|| internal("edge keys out of step"))?;
                push_between(&mut out, &lines[key], a, b, r)?;
            }
            *lp = out;
        }
    }
    Ok(())
}

/// Drop every vertex with exactly two incident edges (the middle of a straight edge) from
/// the loops using it.
pub(super) fn remove_collinear(faces: &mut [Face], nverts: usize) -> CoreResult<()> {
    let mut edges = HashSet::new();
    for lp in faces.iter().flat_map(|f| &f.loops) {
        for (n, &a) in lp.iter().enumerate() {
            let b = lp[(n + 1) % lp.len()];
            edges.insert((a.min(b), a.max(b)));
        }
    }
    let mut degree = vec![0u32; nverts];
    for (a, b) in edges {
        degree[a as usize] += 1;
        degree[b as usize] += 1;
    }
    for lp in faces.iter_mut().flat_map(|f| f.loops.iter_mut()) {
        lp.retain(|&v| degree[v as usize] != 2);
        if lp.len() < 3 {
            return Err(internal("a loop collapsed under collinear-vertex removal"));
        }
    }
    Ok(())
}

/// The vertices some loop visits twice (a face touching itself at a vertex), sorted.
pub(super) fn pinched_vertices(faces: &[Face]) -> Vec<u32> {
    let mut pinched = Vec::new();
    for lp in faces.iter().flat_map(|f| &f.loops) {
        let mut seen: Vec<u32> = lp.clone();
        seen.sort_unstable();
        pinched.extend(seen.windows(2).filter(|w| w[0] == w[1]).map(|w| w[0]));
    }
    pinched.sort_unstable();
    pinched.dedup();
    pinched
}

/// The undirected edges `(a, b)`, `a < b`, used more than once in each direction: where
/// two inside cells meet only along an edge (non-manifold), in a deterministic order.
pub(super) fn non_manifold_edges(faces: &[Face]) -> Vec<(u32, u32)> {
    let mut count: FastMap<(u32, u32), u32> = FastMap::default();
    for lp in faces.iter().flat_map(|f| &f.loops) {
        for (n, &a) in lp.iter().enumerate() {
            *count.entry((a, lp[(n + 1) % lp.len()])).or_default() += 1;
        }
    }
    let mut edges: Vec<(u32, u32)> = count
        .iter()
        .filter(|&(&(a, b), &f)| a < b && f > 1 && count.get(&(b, a)) == Some(&f))
        .map(|(&e, _)| e)
        .collect();
    edges.sort_unstable();
    edges
}

/// Every undirected edge must be used by exactly two loops, once in each direction. An edge
/// used `2k > 2` times, balanced, is a non-manifold edge of the labelled cells (two inside
/// cells meeting only along an edge): reported as invalid input, not a bug.
pub(super) fn check_watertight(faces: &[Face], vt: &Vertices) -> CoreResult<()> {
    let mut count: HashMap<(u32, u32), u32> = HashMap::new();
    for lp in faces.iter().flat_map(|f| &f.loops) {
        for (n, &a) in lp.iter().enumerate() {
            let b = lp[(n + 1) % lp.len()];
            if a == b {
                return Err(internal("a loop repeats a vertex consecutively"));
            }
            *count.entry((a, b)).or_default() += 1;
        }
    }
    for (&(a, b), &f) in &count {
        let r = count.get(&(b, a)).copied().unwrap_or(0);
        if f == 1 && r == 1 {
            continue;
        }
        if f == r {
            let (p, q) = (vt.approx[a as usize], vt.approx[b as usize]);
            return Err(CoreError::InvalidInput(format!(
                "the labelled cells meet along a non-manifold edge {p:?} - {q:?} \
                 (used by {} faces); the solid is not a manifold there",
                2 * f
            )));
        }
        return Err(internal(format!(
            "the model is not watertight at edge {a}-{b} ({f} vs {r} uses)"
        )));
    }
    Ok(())
}

/// The shells of `faces` and the genus of each, from the Euler characteristic
/// `V - E + sum(1 - h)` per shell (a face with `h` holes counts `1 - h`), a vertex where
/// sheets only touch counted once per sheet (once per cycle of faces around it); `None`
/// when some directed edge is used twice (a non-manifold edge).
pub(super) fn shell_genera(faces: &[Face]) -> Option<Vec<i64>> {
    // Corner (face, loop, position): incoming edge lp[n-1] -> lp[n].
    let mut incoming: FastMap<(u32, u32), usize> = FastMap::default();
    let mut corners: Vec<(u32, u32, usize)> = Vec::new(); // (vertex, next vertex, face)
    for (f, face) in faces.iter().enumerate() {
        for lp in &face.loops {
            let n = lp.len();
            for i in 0..n {
                let (a, v, b) = (lp[(i + n - 1) % n], lp[i], lp[(i + 1) % n]);
                if incoming.insert((a, v), corners.len()).is_some() {
                    return None;
                }
                corners.push((v, b, f));
            }
        }
    }
    let mut parent: Vec<usize> = (0..faces.len()).collect();
    fn find(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    let mut seen = vec![false; corners.len()];
    let mut fans: Vec<(usize, i64)> = Vec::new(); // (a face of the fan, 1)
    for start in 0..corners.len() {
        if seen[start] {
            continue;
        }
        let mut c = start;
        loop {
            seen[c] = true;
            let (v, b, f) = corners[c];
            // The twin of the outgoing edge v -> b enters v in the next face around v.
            let next = *incoming.get(&(b, v))?;
            let (rf, rg) = (find(&mut parent, f), find(&mut parent, corners[next].2));
            parent[rf] = rg;
            c = next;
            if c == start {
                break;
            }
            if seen[c] {
                return None;
            }
        }
        fans.push((corners[start].2, 1));
    }
    let mut chi: FastMap<usize, i64> = FastMap::default();
    for (f, face) in faces.iter().enumerate() {
        let r = find(&mut parent, f);
        let edges: usize = face.loops.iter().map(Vec::len).sum();
        // Each directed edge is half an undirected edge: E counts sum / 2 per shell.
        *chi.entry(r).or_default() += 2 * (2 - face.loops.len() as i64) - edges as i64;
    }
    for (f, one) in fans {
        let r = find(&mut parent, f);
        *chi.entry(r).or_default() += 2 * one;
    }
    // chi values are doubled: 2 (V - E + F).
    let mut roots: Vec<usize> = chi.keys().copied().collect();
    roots.sort_unstable();
    Some(roots.iter().map(|r| (4 - chi[r]) / 4).collect())
}

/// A line's canonical key ([`line_key`]).
type LineKey = ([i128; 3], [i128; 3]);

/// The loop of `piece` for its group of orientation `orient`: `lp` winds counter-clockwise
/// seen from the positive side of the plane, so it is reversed for `-1`.
fn wound(piece: &Piece, orient: i8) -> Loop {
    if orient == 1 {
        piece.lp.clone()
    } else {
        reversed(&piece.lp)
    }
}

/// Which group of [`extract`] a piece falls in under labels `inside`: `(plane, 1)` when
/// its negative side is inside and its positive side not, `(plane, -1)` the other way,
/// `None` when it is not on the boundary.
fn side_of(piece: &Piece, inside: &[bool]) -> Option<(usize, i8)> {
    let is_in = |c: u32| c != OUTSIDE && inside[c as usize];
    match (is_in(piece.cells[0]), is_in(piece.cells[1])) {
        (true, false) => Some((piece.plane, 1)),
        (false, true) => Some((piece.plane, -1)),
        _ => None,
    }
}

/// The boundary pieces' edges on one line: how many of them end at each vertex, the
/// distinct ends sorted along the line (the T-vertices [`insert_t_vertices`] inserts),
/// and how many lie in each group.
struct Line {
    t: Vec3,
    ends: HashMap<u32, u32>,
    sorted: Vec<u32>,
    groups: HashMap<(usize, i8), u32>,
}

/// [`extract`] kept up to date while labels change a few cells at a time (the topology
/// repair's trials): the faces are kept per group of one plane and orientation, and a
/// change recomputes only the groups that gain or lose a piece and those with an edge on
/// a line whose set of piece ends changes (their T-vertices may change). Each group is
/// recomputed exactly as [`extract`] computes it, from its pieces in index order, so
/// [`Self::faces`] is always equal to `extract(pieces, inside, planes, vt)`.
pub(super) struct Boundary<'a> {
    pieces: &'a [Piece],
    planes: &'a [[i64; 4]],
    vt: &'a Vertices,
    /// The pieces of each cell.
    pieces_of: Vec<Vec<u32>>,
    inside: Vec<bool>,
    /// The line of each edge of a piece (in the order of `lp`), once it was on the boundary.
    edge_lines: HashMap<u32, Vec<u32>>,
    line_ids: HashMap<LineKey, u32>,
    lines: Vec<Line>,
    /// Per group, its pieces (in index order, as [`extract`] takes them) and its faces.
    groups: BTreeMap<(usize, i8), (BTreeSet<u32>, Vec<Face>)>,
}

impl<'a> Boundary<'a> {
    /// The boundary of labels `inside` over `cells` cells.
    pub(super) fn new(
        pieces: &'a [Piece],
        cells: usize,
        inside: &[bool],
        planes: &'a [[i64; 4]],
        vt: &'a Vertices,
    ) -> CoreResult<Boundary<'a>> {
        let mut pieces_of = vec![Vec::new(); cells];
        for (i, p) in pieces.iter().enumerate() {
            for &c in &p.cells {
                if c != OUTSIDE {
                    pieces_of[c as usize].push(i as u32);
                }
            }
        }
        let mut b = Boundary {
            pieces,
            planes,
            vt,
            pieces_of,
            inside: inside.to_vec(),
            edge_lines: HashMap::new(),
            line_ids: HashMap::new(),
            lines: Vec::new(),
            groups: BTreeMap::new(),
        };
        let mut dirty_lines = HashSet::new();
        for (i, p) in pieces.iter().enumerate() {
            if let Some(g) = side_of(p, inside) {
                b.add(i as u32, g, &mut dirty_lines)?;
            }
        }
        let all: HashSet<(usize, i8)> = b.groups.keys().copied().collect();
        b.refresh(dirty_lines, all)?;
        Ok(b)
    }

    /// The pieces of each cell.
    pub(super) fn pieces_of(&self) -> &[Vec<u32>] {
        &self.pieces_of
    }

    /// The faces, as [`extract`] gives them for the current labels.
    pub(super) fn faces(&self) -> Vec<Face> {
        self.groups
            .values()
            .flat_map(|(_, faces)| faces.iter().cloned())
            .collect()
    }

    /// Change the labels to `inside`; the work is proportional to the pieces of the cells
    /// that change and to the groups they touch (plus one pass over the labels).
    pub(super) fn update(&mut self, inside: &[bool]) -> CoreResult<()> {
        let mut changed: Vec<u32> = Vec::new();
        for (c, (&new, old)) in inside.iter().zip(self.inside.iter_mut()).enumerate() {
            if new != *old {
                changed.extend_from_slice(&self.pieces_of[c]);
            }
        }
        changed.sort_unstable();
        changed.dedup();
        let before: Vec<Option<(usize, i8)>> = changed
            .iter()
            .map(|&p| side_of(&self.pieces[p as usize], &self.inside))
            .collect();
        self.inside.copy_from_slice(inside);
        let (mut dirty_lines, mut dirty_groups) = (HashSet::new(), HashSet::new());
        for (&p, old) in changed.iter().zip(before) {
            let new = side_of(&self.pieces[p as usize], inside);
            if new == old {
                continue;
            }
            if let Some(g) = old {
                self.remove(p, g, &mut dirty_lines);
                dirty_groups.insert(g);
            }
            if let Some(g) = new {
                self.add(p, g, &mut dirty_lines)?;
                dirty_groups.insert(g);
            }
        }
        self.refresh(dirty_lines, dirty_groups)
    }

    /// The lines of piece `p`'s edges (computed once).
    fn lines_of(&mut self, p: u32) -> CoreResult<&[u32]> {
        if !self.edge_lines.contains_key(&p) {
            let piece = &self.pieces[p as usize];
            let mut ids = Vec::with_capacity(piece.lp.len());
            for &(_, r) in &piece.lp {
                let key = line_key(&self.planes[piece.plane], &self.planes[r as usize])?;
                let next = self.lines.len() as u32;
                let id = *self.line_ids.entry(key).or_insert(next);
                if id == next {
                    self.lines.push(Line {
                        t: key.0,
                        ends: HashMap::new(),
                        sorted: Vec::new(),
                        groups: HashMap::new(),
                    });
                }
                ids.push(id);
            }
            self.edge_lines.insert(p, ids);
        }
        Ok(&self.edge_lines[&p])
    }

    /// Put piece `p` in group `g`; the lines whose set of ends grows go to `dirty`.
    fn add(&mut self, p: u32, g: (usize, i8), dirty: &mut HashSet<u32>) -> CoreResult<()> {
        let ids = self.lines_of(p)?.to_vec();
        let lp = &self.pieces[p as usize].lp;
        for (n, &id) in ids.iter().enumerate() {
            let line = &mut self.lines[id as usize];
            for v in [lp[n].0, lp[(n + 1) % lp.len()].0] {
                let count = line.ends.entry(v).or_default();
                *count += 1;
                if *count == 1 {
                    dirty.insert(id);
                }
            }
            *line.groups.entry(g).or_default() += 1;
        }
        self.groups.entry(g).or_default().0.insert(p);
        Ok(())
    }

    /// Take piece `p` out of group `g`; the lines whose set of ends shrinks go to `dirty`.
    fn remove(&mut self, p: u32, g: (usize, i8), dirty: &mut HashSet<u32>) {
        let ids = &self.edge_lines[&p];
        let lp = &self.pieces[p as usize].lp;
        for (n, &id) in ids.iter().enumerate() {
            let line = &mut self.lines[id as usize];
            for v in [lp[n].0, lp[(n + 1) % lp.len()].0] {
                let count = line.ends.get_mut(&v).expect("an end of a boundary edge");
                *count -= 1;
                if *count == 0 {
                    line.ends.remove(&v);
                    dirty.insert(id);
                }
            }
            let count = line.groups.get_mut(&g).expect("a group of a boundary edge");
            *count -= 1;
            if *count == 0 {
                line.groups.remove(&g);
            }
        }
        if let Some(group) = self.groups.get_mut(&g) {
            group.0.remove(&p);
        }
    }

    /// Sort the ends of the `lines` again and recompute the faces of the `groups` and of
    /// every group with an edge on one of those lines.
    fn refresh(&mut self, lines: HashSet<u32>, mut groups: HashSet<(usize, i8)>) -> CoreResult<()> {
        for id in lines {
            let line = &mut self.lines[id as usize];
            let mut vs: Vec<u32> = line.ends.keys().copied().collect();
            vs.sort_unstable();
            sort_along(&mut vs, &line.t, self.vt)?;
            line.sorted = vs;
            groups.extend(line.groups.keys().copied());
        }
        for g in groups {
            let faces = self.group_faces(g)?;
            match faces {
                Some(faces) => self.groups.entry(g).or_default().1 = faces,
                None => {
                    self.groups.remove(&g);
                }
            }
        }
        Ok(())
    }

    /// The faces of group `g` as [`extract`] computes them (`None` for an empty group):
    /// its pieces' loops, oriented, with the T-vertices of their lines, merged.
    fn group_faces(&self, g: (usize, i8)) -> CoreResult<Option<Vec<Face>>> {
        let Some((members, _)) = self.groups.get(&g) else {
            return Ok(None);
        };
        if members.is_empty() {
            return Ok(None);
        }
        let (q, orient) = g;
        let mut polys = Vec::with_capacity(members.len());
        for &p in members {
            let piece = &self.pieces[p as usize];
            let ids = &self.edge_lines[&p];
            let n = piece.lp.len();
            let lp = wound(piece, orient);
            // Edge `i` of the reversed loop is edge `(2 n - 2 - i) % n` of `lp` (see `reversed`).
            let line_of = |i: usize| if orient == 1 { i } else { (2 * n - 2 - i) % n };
            let mut out: Loop = Vec::with_capacity(n);
            for (i, &(a, r)) in lp.iter().enumerate() {
                out.push((a, r));
                let b = lp[(i + 1) % n].0;
                push_between(
                    &mut out,
                    &self.lines[ids[line_of(i)] as usize].sorted,
                    a,
                    b,
                    r,
                )?;
            }
            polys.push(out);
        }
        merge_group(q, orient, &polys, self.planes, self.vt).map(Some)
    }
}
