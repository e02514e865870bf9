//! Segmentation: `Surfels` -> digital-plane segments and one fitted plane each.
//!
//! 1. **Growth.** Seeds are ordered by flatness — the number of surfels of the same
//!    direction within the 2-ring of the adjacency, more first, ties by index — so large
//!    flat planes are found first and deterministically. Each region grows breadth-first
//!    (ring by ring) over the adjacency, offering every frontier surfel to its
//!    [`PlaneRecognizer`]; a rejected surfel is not offered again to that region (its
//!    preimage only shrinks, it would be rejected again).
//! 2. **Boundary refinement.** A greedy region can take rows of a neighbouring face (e.g.
//!    the top face of a box takes the top row of a side face: voxels and directions are
//!    consistent with a plane tilted by 1/size), which tilts its normal. A boundary surfel
//!    moves to a neighbouring segment that accepts it if its direction is more than twice
//!    as dominant there (`n.d / |n|_inf`), or at least 2/3 as dominant and the surfel
//!    centre strictly closer to that segment's real plane. Segments that lost surfels are
//!    rebuilt and split into connected components (at most `REFINE_PASSES` passes).
//! 3. **Small segments** (fewer than [`MIN_SEGMENT_SIZE`] surfels) are absorbed, all or
//!    nothing, by a neighbouring segment whose recogniser accepts all their surfels,
//!    largest neighbour first; failing that, and for fragments below [`DISSOLVE_SIZE`],
//!    they are dissolved surfel by surfel into neighbours that accept them (all or
//!    nothing).
//! 4. **Merging.** Two neighbouring segments merge when their union is still one digital
//!    plane (recogniser of the larger + `extend_many` of the smaller).
//! 5. Labels are renumbered `0..s` by decreasing size (ties: smallest surfel index).
//!
//! Every segment is connected in the adjacency and is recognised as one digital plane.

use std::collections::{BTreeSet, VecDeque};

use crate::error::{CoreError, CoreResult};
use crate::plane::PlaneRecognizer;
use crate::surface::{Surfels, DIRECTIONS};

/// One segment's plane.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SegmentPlane {
    /// Fitted real plane in doubled grid coordinates (voxel corner `i` at `X = 2 i`):
    /// `normal . X + offset = 0`, `normal` outward, integer, gcd-reduced.
    pub normal: [i64; 3],
    pub offset: i64,
    /// Digital plane on the inner voxels of the segment: `(a, b, c, mu)` with
    /// `0 <= a i + b j + c k + mu < bound` for every inner voxel `(i, j, k)`.
    pub digital: [i64; 4],
    pub bound: i64,
    /// Number of surfels in the segment.
    pub size: usize,
}

/// A label per surfel and one plane per label.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Segmentation {
    pub labels: Vec<u32>,
    pub planes: Vec<SegmentPlane>,
}

/// Segments with fewer surfels are offered to their neighbours (step 3).
pub const MIN_SEGMENT_SIZE: usize = 8;

/// Segments below this size are also dissolved surfel by surfel into their neighbours
/// when every surfel fits one of them (step 3).
pub const DISSOLVE_SIZE: usize = 2 * MIN_SEGMENT_SIZE;

/// Maximal number of boundary-refinement passes (step 2).
const REFINE_PASSES: usize = 8;

const NONE: u32 = u32::MAX;

/// (dominance fraction, squared-distance fraction) of a surfel against a segment.
type Key = ((i128, i128), (i128, i128));

struct State<'a> {
    surfels: &'a Surfels,
    points: Vec<([i64; 3], u8)>,
    num: u32,
    den: u32,
    labels: Vec<u32>,
    /// Recogniser of each segment (`None`: segment deleted).
    recs: Vec<Option<PlaneRecognizer>>,
    members: Vec<Vec<u32>>,
}

/// Segment `surfels` into digital planes of thickness `num/den` times the naive one.
///
/// Deterministic (the result depends only on the input arrays). Cost: about
/// O(S log S) plus O(n) per preimage clip of a region of n surfels.
pub fn segment_planes(surfels: &Surfels, num: u32, den: u32) -> CoreResult<Segmentation> {
    let n = surfels.len();
    if num == 0 || den == 0 {
        return Err(CoreError::InvalidInput(format!(
            "plane thickness {num}/{den} must be positive"
        )));
    }
    if surfels.dir.len() != n || surfels.neighbours.len() != n {
        return Err(CoreError::InvalidInput(
            "surfel arrays differ in length".into(),
        ));
    }
    if n >= NONE as usize {
        return Err(CoreError::InvalidInput("too many surfels".into()));
    }
    if let Some(d) = surfels.dir.iter().find(|&&d| d >= 6) {
        return Err(CoreError::InvalidInput(format!(
            "surfel direction {d} is not in 0..6"
        )));
    }
    if surfels
        .neighbours
        .iter()
        .flatten()
        .any(|&b| b as usize >= n)
    {
        return Err(CoreError::InvalidInput(
            "surfel neighbour index out of range".into(),
        ));
    }
    let points = (0..n)
        .map(|s| (surfels.voxel[s].map(|c| c as i64), surfels.dir[s]))
        .collect();
    let mut st = State {
        surfels,
        points,
        num,
        den,
        labels: vec![NONE; n],
        recs: Vec::new(),
        members: Vec::new(),
    };
    st.grow()?;
    st.refine()?;
    st.absorb_small()?;
    st.merge()?;
    st.finish()
}

impl State<'_> {
    fn new_rec(&self) -> PlaneRecognizer {
        PlaneRecognizer::new(self.num, self.den)
    }

    fn rec(&self, seg: u32) -> CoreResult<&PlaneRecognizer> {
        self.recs[seg as usize]
            .as_ref()
            .ok_or_else(|| CoreError::Internal(format!("segment {seg} has no recogniser")))
    }

    fn seg_points(&self, seg: u32) -> Vec<([i64; 3], u8)> {
        self.members[seg as usize]
            .iter()
            .map(|&s| self.points[s as usize])
            .collect()
    }

    /// A recogniser for the members of `seg` (they must form one digital plane).
    fn rebuild(&self, seg: u32) -> CoreResult<PlaneRecognizer> {
        let mut rec = self.new_rec();
        if !rec.extend_many(&self.seg_points(seg))? {
            return Err(CoreError::Internal(format!(
                "segment {seg} is no longer a digital plane"
            )));
        }
        Ok(rec)
    }

    fn rebuild_members(&mut self) {
        self.members = vec![Vec::new(); self.recs.len()];
        for (s, &l) in self.labels.iter().enumerate() {
            self.members[l as usize].push(s as u32);
        }
    }

    /// Step 1: seeded breadth-first region growth.
    fn grow(&mut self) -> CoreResult<()> {
        let n = self.labels.len();
        let nb = &self.surfels.neighbours;
        let dir = &self.surfels.dir;
        // Flatness priority: surfels of the same direction within the 2-ring.
        let priority: Vec<u32> = (0..n)
            .map(|s| {
                let mut ring: Vec<u32> = Vec::with_capacity(20);
                for &a in &nb[s] {
                    ring.push(a);
                    ring.extend_from_slice(&nb[a as usize]);
                }
                ring.sort_unstable();
                ring.dedup();
                ring.iter()
                    .filter(|&&t| t as usize != s && dir[t as usize] == dir[s])
                    .count() as u32
            })
            .collect();
        let mut order: Vec<u32> = (0..n as u32).collect();
        order.sort_by_key(|&s| (std::cmp::Reverse(priority[s as usize]), s));
        let mut tried = vec![NONE; n];
        let mut queue = VecDeque::new();
        for &seed in &order {
            if self.labels[seed as usize] != NONE {
                continue;
            }
            let r = self.recs.len() as u32;
            let mut rec = self.new_rec();
            let (p, d) = self.points[seed as usize];
            if !rec.extend(p, d)? {
                return Err(CoreError::Internal("a single surfel is not a plane".into()));
            }
            self.labels[seed as usize] = r;
            tried[seed as usize] = r;
            queue.push_back(seed);
            while let Some(s) = queue.pop_front() {
                for &t in &nb[s as usize] {
                    let t = t as usize;
                    if self.labels[t] != NONE || tried[t] == r {
                        continue;
                    }
                    tried[t] = r;
                    let (p, d) = self.points[t];
                    if rec.extend(p, d)? {
                        self.labels[t] = r;
                        queue.push_back(t as u32);
                    }
                }
            }
            self.recs.push(Some(rec));
        }
        self.rebuild_members();
        Ok(())
    }

    fn normals(&self) -> CoreResult<Vec<Option<[i64; 3]>>> {
        self.recs
            .iter()
            .enumerate()
            .map(|(seg, r)| match r {
                None => Ok(None),
                Some(r) => r
                    .simplest_normal()
                    .map(Some)
                    .ok_or_else(|| CoreError::Internal(format!("segment {seg} has no normal"))),
            })
            .collect()
    }

    /// Step 2: move boundary surfels to the neighbouring segment where their direction
    /// is more dominant; rebuild and split the segments that lost surfels.
    fn refine(&mut self) -> CoreResult<()> {
        let nb = &self.surfels.neighbours;
        for _ in 0..REFINE_PASSES {
            let normals = self.normals()?;
            // Real plane n . X + o = 0 of each segment (doubled coordinates, o from the
            // mean surfel centre) and |n|^2.
            let mut planes: Vec<Option<([i128; 3], i128, i128)>> = vec![None; normals.len()];
            for (g, n) in normals.iter().enumerate() {
                let Some(n) = n else { continue };
                let n = n.map(|c| c as i128);
                let members = &self.members[g];
                let mut sum = 0i128;
                for &s in members {
                    sum = sum
                        .checked_add(Self::centre_dot(&self.points, &n, s)?)
                        .ok_or(OVERFLOW)?;
                }
                let cnt = members.len().max(1) as i128;
                let o = -(2 * sum + cnt).div_euclid(2 * cnt);
                planes[g] = Some((n, o, n.iter().map(|c| c * c).sum()));
            }
            let points = &self.points;
            // Squared distance of the centre of surfel s to the plane of g, as a fraction.
            let dist = |g: u32, s: u32| -> CoreResult<(i128, i128)> {
                let (n, o, nn) = planes[g as usize].expect("live segment");
                let r = Self::centre_dot(points, &n, s)? + o;
                Ok((r.checked_mul(r).ok_or(OVERFLOW)?, nn))
            };
            let closer = |x: (i128, i128), y: (i128, i128)| -> CoreResult<bool> {
                Ok(x.0.checked_mul(y.1).ok_or(OVERFLOW)? < y.0.checked_mul(x.1).ok_or(OVERFLOW)?)
            };
            // Dominance of direction d in the normal of g: n.d / |n|_inf as a fraction.
            let score = |g: u32, d: u8| -> (i128, i128) {
                let (n, _, _) = planes[g as usize].expect("live segment");
                let e = DIRECTIONS[d as usize];
                let dot = (0..3).map(|a| n[a] * e[a] as i128).sum::<i128>();
                (dot, n.iter().map(|c| c.abs()).max().unwrap_or(1))
            };
            // x beats y: its direction is more than twice as dominant, or at least 2/3
            // as dominant and the plane strictly closer.
            let key_less = |x: ((i128, i128), (i128, i128)),
                            y: ((i128, i128), (i128, i128))|
             -> CoreResult<bool> {
                let (sx, sy) = (x.0 .0 * y.0 .1, y.0 .0 * x.0 .1);
                Ok(sx > 2 * sy || (3 * sx >= 2 * sy && closer(x.1, y.1)?))
            };
            let mut lost = vec![false; self.recs.len()];
            let mut moved = false;
            #[allow(clippy::needless_range_loop)] // labels change inside the loop
            for s in 0..self.labels.len() {
                let a = self.labels[s];
                let d = self.points[s].1;
                let mut best: Option<(u32, Key)> = None;
                for &t in &nb[s] {
                    let b = self.labels[t as usize];
                    if b == a || best.is_some_and(|(bb, _)| bb == b) {
                        continue;
                    }
                    let kb = (score(b, d), dist(b, s as u32)?);
                    let beats = match best {
                        None => key_less(kb, (score(a, d), dist(a, s as u32)?))?,
                        Some((bb, kc)) => key_less(kb, kc)? || (!key_less(kc, kb)? && b < bb),
                    };
                    if beats {
                        best = Some((b, kb));
                    }
                }
                let Some((b, _)) = best else { continue };
                let (p, dd) = self.points[s];
                let rec = self.recs[b as usize].as_mut().expect("live segment");
                if rec.extend(p, dd)? {
                    self.labels[s] = b;
                    lost[a as usize] = true;
                    moved = true;
                }
            }
            if !moved {
                break;
            }
            self.rebuild_members();
            for seg in 0..self.recs.len() as u32 {
                if lost[seg as usize] {
                    self.split_and_rebuild(seg)?;
                }
            }
        }
        Ok(())
    }

    /// `n . (2 voxel + 1 + d)` for surfel `s`: the normal against its doubled centre.
    fn centre_dot(points: &[([i64; 3], u8)], n: &[i128; 3], s: u32) -> CoreResult<i128> {
        let (p, d) = points[s as usize];
        let e = DIRECTIONS[d as usize];
        let mut sum = 0i128;
        for a in 0..3 {
            let x = 2 * p[a] as i128 + 1 + e[a] as i128;
            sum = sum
                .checked_add(n[a].checked_mul(x).ok_or(OVERFLOW)?)
                .ok_or(OVERFLOW)?;
        }
        Ok(sum)
    }

    /// Rebuild the recogniser of `seg` from its members; give each connected component
    /// but the first (the one of the smallest surfel) a new label.
    fn split_and_rebuild(&mut self, seg: u32) -> CoreResult<()> {
        let members = std::mem::take(&mut self.members[seg as usize]);
        if members.is_empty() {
            self.recs[seg as usize] = None;
            return Ok(());
        }
        let nb = &self.surfels.neighbours;
        let mut comp_of = std::collections::HashMap::new();
        let mut comps: Vec<Vec<u32>> = Vec::new();
        for &s in &members {
            if comp_of.contains_key(&s) {
                continue;
            }
            let c = comps.len();
            let mut comp = vec![s];
            comp_of.insert(s, c);
            let mut head = 0;
            while head < comp.len() {
                let x = comp[head];
                head += 1;
                for &t in &nb[x as usize] {
                    if self.labels[t as usize] == seg && !comp_of.contains_key(&t) {
                        comp_of.insert(t, c);
                        comp.push(t);
                    }
                }
            }
            comp.sort_unstable();
            comps.push(comp);
        }
        for (c, comp) in comps.into_iter().enumerate() {
            let label = if c == 0 {
                seg
            } else {
                self.recs.push(None);
                self.members.push(Vec::new());
                self.recs.len() as u32 - 1
            };
            for &s in &comp {
                self.labels[s as usize] = label;
            }
            self.members[label as usize] = comp;
            self.recs[label as usize] = Some(self.rebuild(label)?);
        }
        Ok(())
    }

    /// Distinct labels adjacent to `seg`, sorted by decreasing size then label.
    fn neighbours_of(&self, seg: u32) -> Vec<u32> {
        let nb = &self.surfels.neighbours;
        let mut out: Vec<u32> = self.members[seg as usize]
            .iter()
            .flat_map(|&s| nb[s as usize])
            .map(|t| self.labels[t as usize])
            .filter(|&l| l != seg)
            .collect();
        out.sort_unstable();
        out.dedup();
        out.sort_by_key(|&l| (std::cmp::Reverse(self.members[l as usize].len()), l));
        out
    }

    /// Move all members of `from` into `into` (whose recogniser already holds them).
    fn relabel(&mut self, from: u32, into: u32) {
        let moved = std::mem::take(&mut self.members[from as usize]);
        for &s in &moved {
            self.labels[s as usize] = into;
        }
        self.members[into as usize].extend(moved);
        self.recs[from as usize] = None;
    }

    /// Step 3: absorb the small segments into a neighbour, all or nothing.
    fn absorb_small(&mut self) -> CoreResult<()> {
        let mut small: Vec<u32> = (0..self.recs.len() as u32)
            .filter(|&g| {
                self.recs[g as usize].is_some() && self.members[g as usize].len() < MIN_SEGMENT_SIZE
            })
            .collect();
        small.sort_by_key(|&g| (self.members[g as usize].len(), g));
        for g in small {
            if self.recs[g as usize].is_none() || self.members[g as usize].len() >= MIN_SEGMENT_SIZE
            {
                continue;
            }
            let pts = self.seg_points(g);
            let mut done = false;
            for b in self.neighbours_of(g) {
                let rec = self.recs[b as usize].as_mut().expect("live neighbour");
                if rec.extend_many(&pts)? {
                    self.relabel(g, b);
                    done = true;
                    break;
                }
            }
            if !done {
                self.dissolve(g)?;
            }
        }
        // Fragments a little larger that fit, surfel by surfel, their neighbours' planes.
        let mut frags: Vec<u32> = (0..self.recs.len() as u32)
            .filter(|&g| {
                let n = self.members[g as usize].len();
                self.recs[g as usize].is_some() && (MIN_SEGMENT_SIZE..DISSOLVE_SIZE).contains(&n)
            })
            .collect();
        frags.sort_by_key(|&g| (self.members[g as usize].len(), g));
        for g in frags {
            if self.recs[g as usize].is_some() {
                self.dissolve(g)?;
            }
        }
        Ok(())
    }

    /// Hand the surfels of `g` one by one (ring by ring from its boundary) to adjacent
    /// segments whose recogniser accepts them; all or nothing.
    fn dissolve(&mut self, g: u32) -> CoreResult<bool> {
        let nb = &self.surfels.neighbours;
        let around = self.neighbours_of(g);
        let saved: Vec<(u32, PlaneRecognizer)> = around
            .iter()
            .map(|&b| (b, self.recs[b as usize].clone().expect("live neighbour")))
            .collect();
        let mut left = self.members[g as usize].clone();
        let mut moved: Vec<u32> = Vec::new();
        loop {
            let before = left.len();
            left.retain(|&s| {
                for &t in &nb[s as usize] {
                    let b = self.labels[t as usize];
                    if b == g {
                        continue;
                    }
                    let (p, d) = self.points[s as usize];
                    let rec = self.recs[b as usize].as_mut().expect("live neighbour");
                    if rec.extend(p, d).unwrap_or(false) {
                        self.labels[s as usize] = b;
                        moved.push(s);
                        return false;
                    }
                }
                true
            });
            if left.is_empty() || left.len() == before {
                break;
            }
        }
        if !left.is_empty() {
            for s in moved {
                self.labels[s as usize] = g;
            }
            for (b, rec) in saved {
                self.recs[b as usize] = Some(rec);
            }
            return Ok(false);
        }
        for s in std::mem::take(&mut self.members[g as usize]) {
            let b = self.labels[s as usize];
            self.members[b as usize].push(s);
        }
        self.recs[g as usize] = None;
        Ok(true)
    }

    /// Step 4: merge neighbouring segments whose union is one digital plane.
    fn merge(&mut self) -> CoreResult<()> {
        let nb = &self.surfels.neighbours;
        let mut failed: BTreeSet<(u32, u32)> = BTreeSet::new();
        loop {
            let mut pairs: BTreeSet<(u32, u32)> = BTreeSet::new();
            for (s, nbs) in nb.iter().enumerate() {
                let a = self.labels[s];
                for &t in nbs {
                    let b = self.labels[t as usize];
                    if a < b && !failed.contains(&(a, b)) {
                        pairs.insert((a, b));
                    }
                }
            }
            let mut pairs: Vec<(u32, u32)> = pairs.into_iter().collect();
            let sizes: Vec<usize> = self.members.iter().map(Vec::len).collect();
            pairs.sort_by_key(|&(a, b)| {
                (
                    std::cmp::Reverse(sizes[a as usize] + sizes[b as usize]),
                    a,
                    b,
                )
            });
            let mut merged = false;
            let mut touched = vec![false; self.recs.len()];
            for (a, b) in pairs {
                if touched[a as usize] || touched[b as usize] {
                    continue;
                }
                let size = |g: u32| self.members[g as usize].len();
                let (big, small) =
                    if (size(a), std::cmp::Reverse(a)) >= (size(b), std::cmp::Reverse(b)) {
                        (a, b)
                    } else {
                        (b, a)
                    };
                let pts = self.seg_points(small);
                let rec = self.recs[big as usize].as_mut().expect("live segment");
                if rec.extend_many(&pts)? {
                    self.relabel(small, big);
                    touched[a as usize] = true;
                    touched[b as usize] = true;
                    merged = true;
                } else {
                    failed.insert((a, b));
                }
            }
            if !merged {
                return Ok(());
            }
            // Pairs that failed against a segment that has since grown stay failed: a
            // larger set is never more extendable.
        }
    }

    /// Step 5: renumber by decreasing size and fit one plane per segment.
    fn finish(self) -> CoreResult<Segmentation> {
        let mut live: Vec<u32> = (0..self.recs.len() as u32)
            .filter(|&g| self.recs[g as usize].is_some())
            .collect();
        let first = |g: u32| {
            self.members[g as usize]
                .iter()
                .min()
                .copied()
                .unwrap_or(NONE)
        };
        live.sort_by_key(|&g| (std::cmp::Reverse(self.members[g as usize].len()), first(g)));
        let mut relabel = vec![NONE; self.recs.len()];
        let mut planes = Vec::with_capacity(live.len());
        for (new, &g) in live.iter().enumerate() {
            relabel[g as usize] = new as u32;
            let members = &self.members[g as usize];
            if members.is_empty() {
                return Err(CoreError::Internal(format!("segment {g} is empty")));
            }
            let rec = self.rec(g)?;
            if rec.len() != members.len() {
                return Err(CoreError::Internal(format!(
                    "segment {g}: recogniser holds {} voxels for {} surfels",
                    rec.len(),
                    members.len()
                )));
            }
            let (digital, bound) = rec
                .digital_plane()
                .ok_or_else(|| CoreError::Internal(format!("segment {g} has no normal")))?;
            let normal = [digital[0], digital[1], digital[2]];
            // offset = -round(mean of normal . (2 voxel + 1 + d)), rounding half up.
            let mut sum: i128 = 0;
            for &s in members {
                let (p, d) = self.points[s as usize];
                let e = DIRECTIONS[d as usize];
                for a in 0..3 {
                    let x = 2 * p[a] as i128 + 1 + e[a] as i128;
                    sum = sum
                        .checked_add((normal[a] as i128).checked_mul(x).ok_or(OVERFLOW)?)
                        .ok_or(OVERFLOW)?;
                }
            }
            let cnt = members.len() as i128;
            let mean = (2 * sum + cnt).div_euclid(2 * cnt);
            let offset = i64::try_from(-mean).map_err(|_| OVERFLOW)?;
            planes.push(SegmentPlane {
                normal,
                offset,
                digital,
                bound,
                size: members.len(),
            });
        }
        let labels = self
            .labels
            .iter()
            .map(|&l| relabel[l as usize])
            .collect::<Vec<u32>>();
        if labels.contains(&NONE) {
            return Err(CoreError::Internal("a surfel has no segment".into()));
        }
        Ok(Segmentation { labels, planes })
    }
}

const OVERFLOW: CoreError = CoreError::Overflow("segment plane offset");

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::VoxelGrid;
    use crate::surface::surfels;

    fn grid_where(shape: [usize; 3], inside: impl Fn(i64, i64, i64) -> bool) -> VoxelGrid {
        let mut g = VoxelGrid::new(shape);
        for k in 0..shape[2] as i64 {
            for j in 0..shape[1] as i64 {
                for i in 0..shape[0] as i64 {
                    if inside(i, j, k) {
                        g.set(i, j, k, true);
                    }
                }
            }
        }
        g
    }

    /// Labels cover every surfel, sizes add up, every segment is connected and is a
    /// digital plane of its own `digital`/`bound`, with outward normals and the offset of
    /// the mean surfel centre.
    fn check(s: &Surfels, seg: &Segmentation) {
        let n = s.len();
        assert_eq!(seg.labels.len(), n);
        let mut members = vec![Vec::new(); seg.planes.len()];
        for (i, &l) in seg.labels.iter().enumerate() {
            assert!((l as usize) < seg.planes.len());
            members[l as usize].push(i);
        }
        for (l, (m, p)) in members.iter().zip(&seg.planes).enumerate() {
            assert_eq!(m.len(), p.size, "segment {l} size");
            if l > 0 {
                assert!(seg.planes[l - 1].size >= p.size, "not sorted by size");
            }
            // Connected.
            let mut seen = vec![m[0]];
            let mut head = 0;
            while head < seen.len() {
                let x = seen[head];
                head += 1;
                for &t in &s.neighbours[x] {
                    let t = t as usize;
                    if seg.labels[t] as usize == l && !seen.contains(&t) {
                        seen.push(t);
                    }
                }
            }
            assert_eq!(seen.len(), m.len(), "segment {l} is not connected");
            let [a, b, c, mu] = p.digital;
            assert_eq!([a, b, c], p.normal);
            let g = gcd3(p.normal);
            assert_eq!(g, 1, "normal {:?} not reduced", p.normal);
            let big = a.abs().max(b.abs()).max(c.abs());
            assert_eq!(p.bound, big, "naive bound");
            let mut sum = 0i64;
            for &i in m {
                let v = s.voxel[i].map(|x| x as i64);
                let e = DIRECTIONS[s.dir[i] as usize];
                let f = a * v[0] + b * v[1] + c * v[2] + mu;
                assert!(
                    0 <= f && f < p.bound,
                    "segment {l}: voxel {v:?} off its plane"
                );
                assert!(
                    a * e[0] + b * e[1] + c * e[2] > 0,
                    "segment {l}: normal not outward"
                );
                sum += (0..3)
                    .map(|k| p.normal[k] * (2 * v[k] + 1 + e[k]))
                    .sum::<i64>();
            }
            let mean = sum as f64 / m.len() as f64;
            assert!((p.offset as f64 + mean).abs() <= 0.5, "segment {l} offset");
        }
    }

    fn gcd3(n: [i64; 3]) -> i64 {
        fn g(a: i64, b: i64) -> i64 {
            if b == 0 {
                a.abs()
            } else {
                g(b, a % b)
            }
        }
        g(g(n[0], n[1]), n[2])
    }

    fn sorted_normals(seg: &Segmentation) -> Vec<[i64; 3]> {
        let mut v: Vec<[i64; 3]> = seg.planes.iter().map(|p| p.normal).collect();
        v.sort();
        v
    }

    #[test]
    fn box_gives_six_axis_faces() {
        let g = grid_where([14, 12, 10], |i, j, k| {
            (1..13).contains(&i) && (2..11).contains(&j) && (1..8).contains(&k)
        });
        let s = surfels(&g);
        let seg = segment_planes(&s, 1, 1).unwrap();
        check(&s, &seg);
        assert_eq!(seg.planes.len(), 6);
        assert_eq!(
            sorted_normals(&seg),
            vec![
                [-1, 0, 0],
                [0, -1, 0],
                [0, 0, -1],
                [0, 0, 1],
                [0, 1, 0],
                [1, 0, 0]
            ]
        );
        // Each face is exactly the surfels of its direction.
        for (i, &l) in seg.labels.iter().enumerate() {
            let n = seg.planes[l as usize].normal;
            assert_eq!(n, DIRECTIONS[s.dir[i] as usize]);
        }
        let sizes: Vec<usize> = seg.planes.iter().map(|p| p.size).collect();
        assert_eq!(sizes, vec![108, 108, 84, 84, 63, 63]);
        // Offsets: the +x face is the plane X = 2 * 13 in doubled coordinates.
        let px = seg.planes.iter().find(|p| p.normal == [1, 0, 0]).unwrap();
        assert_eq!(px.offset, -26);
        let mz = seg.planes.iter().find(|p| p.normal == [0, 0, -1]).unwrap();
        assert_eq!(mz.offset, 2);
        // Thicker planes change nothing on a box.
        let thick = segment_planes(&s, 2, 1).unwrap();
        assert_eq!(sorted_normals(&thick), sorted_normals(&seg));
        assert_eq!(thick.labels, seg.labels);
    }

    #[test]
    fn l_prism_gives_eight_faces() {
        // An L in the xz plane, extruded along y.
        let g = grid_where([14, 10, 14], |i, j, k| {
            (1..9).contains(&j)
                && (((1..12).contains(&i) && (1..6).contains(&k))
                    || ((1..6).contains(&i) && (1..12).contains(&k)))
        });
        let s = surfels(&g);
        let seg = segment_planes(&s, 1, 1).unwrap();
        check(&s, &seg);
        assert_eq!(seg.planes.len(), 8);
        assert_eq!(
            sorted_normals(&seg),
            vec![
                [-1, 0, 0],
                [0, -1, 0],
                [0, 0, -1],
                [0, 0, 1],
                [0, 0, 1],
                [0, 1, 0],
                [1, 0, 0],
                [1, 0, 0]
            ]
        );
        for (i, &l) in seg.labels.iter().enumerate() {
            let n = seg.planes[l as usize].normal;
            assert_eq!(n, DIRECTIONS[s.dir[i] as usize]);
        }
    }

    /// Voxels `v` with `n . v <= c` for every half-space.
    fn convex(shape: [usize; 3], planes: &[([i64; 3], i64)]) -> VoxelGrid {
        grid_where(shape, |i, j, k| {
            planes
                .iter()
                .all(|(n, c)| n[0] * i + n[1] * j + n[2] * k <= *c)
        })
    }

    #[test]
    fn cut_box_gives_one_segment_per_face() {
        let size = 36i64;
        let mut planes = vec![
            ([1, 0, 0], size - 2),
            ([-1, 0, 0], -1),
            ([0, 1, 0], size - 2),
            ([0, -1, 0], -1),
            ([0, 0, 1], size - 2),
            ([0, 0, -1], -1),
        ];
        // A corner cut, an edge chamfer and two oblique cuts.
        planes.push(([1, 1, 1], 2 * size + 12));
        planes.push(([-1, 0, 1], size / 2));
        planes.push(([2, -1, 0], 2 * size - 12));
        planes.push(([0, -3, -2], -30));
        let g = convex([size as usize + 1; 3], &planes);
        let s = surfels(&g);
        let seg = segment_planes(&s, 1, 1).unwrap();
        check(&s, &seg);
        // Attribute each surfel to the planes its outer voxel violates; a face "exists"
        // with its surfels attributed to it alone.
        let mut face_of = Vec::with_capacity(s.len());
        let mut pure = vec![0usize; planes.len()];
        for i in 0..s.len() {
            let v = s.voxel[i].map(|x| x as i64);
            let e = DIRECTIONS[s.dir[i] as usize];
            let o = [v[0] + e[0], v[1] + e[1], v[2] + e[2]];
            let out: Vec<usize> = (0..planes.len())
                .filter(|&h| {
                    let (n, c) = planes[h];
                    n[0] * o[0] + n[1] * o[1] + n[2] * o[2] > c
                })
                .collect();
            if out.len() == 1 {
                pure[out[0]] += 1;
                face_of.push(Some(out[0]));
            } else {
                face_of.push(None);
            }
        }
        let faces: Vec<usize> = (0..planes.len()).filter(|&h| pure[h] >= 40).collect();
        assert_eq!(
            faces.len(),
            planes.len(),
            "every cut makes a face: {pure:?}"
        );
        assert_eq!(seg.planes.len(), faces.len(), "{:?}", sorted_normals(&seg));
        // Each segment covers mostly one face, each face by one segment, and the segment
        // normal is close to the face normal.
        let mut covered = vec![false; planes.len()];
        for (l, p) in seg.planes.iter().enumerate() {
            let mut count = vec![0usize; planes.len()];
            for (i, &ll) in seg.labels.iter().enumerate() {
                if ll as usize == l {
                    if let Some(h) = face_of[i] {
                        count[h] += 1;
                    }
                }
            }
            let h = (0..planes.len()).max_by_key(|&h| count[h]).unwrap();
            assert!(
                count[h] * 10 >= p.size * 8,
                "segment {l} mixes faces: {count:?}"
            );
            assert!(!covered[h], "face {h} split");
            covered[h] = true;
            let n = planes[h].0.map(|c| c as f64);
            let m = p.normal.map(|c| c as f64);
            let cos = (n[0] * m[0] + n[1] * m[1] + n[2] * m[2])
                / (n.iter().map(|c| c * c).sum::<f64>() * m.iter().map(|c| c * c).sum::<f64>())
                    .sqrt();
            assert!(
                cos > 0.99,
                "segment {l} normal {:?} vs face {:?}",
                p.normal,
                planes[h].0
            );
        }
    }

    #[test]
    fn sphere_segmentation_is_valid_and_deterministic() {
        let r = 12i64;
        let c = r + 2;
        let shape = [(2 * c + 1) as usize; 3];
        let g = grid_where(shape, |i, j, k| {
            (i - c).pow(2) + (j - c).pow(2) + (k - c).pow(2) <= r * r
        });
        let s = surfels(&g);
        for (num, den) in [(1, 1), (2, 1), (3, 2)] {
            let a = segment_planes(&s, num, den).unwrap();
            let b = segment_planes(&s, num, den).unwrap();
            assert_eq!(a, b, "not deterministic");
            if num == 1 {
                check(&s, &a);
            }
            assert!(a.planes.len() > 6);
            // Every segment is a digital plane of the requested thickness.
            for (l, p) in a.planes.iter().enumerate() {
                let big = p.normal.iter().map(|c| c.abs()).max().unwrap();
                assert_eq!(p.bound, (num as i64 * big + den as i64 - 1) / den as i64);
                for (i, &ll) in a.labels.iter().enumerate() {
                    if ll as usize == l {
                        let v = s.voxel[i].map(|x| x as i64);
                        let [x, y, z, mu] = p.digital;
                        let f = x * v[0] + y * v[1] + z * v[2] + mu;
                        assert!(0 <= f && f < p.bound);
                    }
                }
            }
        }
    }

    #[test]
    fn bad_input_is_reported() {
        let g = grid_where([3, 3, 3], |i, j, k| (i, j, k) == (1, 1, 1));
        let mut s = surfels(&g);
        assert!(matches!(
            segment_planes(&s, 0, 1),
            Err(CoreError::InvalidInput(_))
        ));
        let one = segment_planes(&s, 1, 1).unwrap();
        check(&s, &one);
        // A lone voxel: e.g. +x+y+z and -x-y-z, two (1, 1, 1)-like planes.
        assert_eq!(one.planes.len(), 2);
        s.dir[0] = 7;
        assert!(matches!(
            segment_planes(&s, 1, 1),
            Err(CoreError::InvalidInput(_))
        ));
        assert_eq!(
            segment_planes(&Surfels::default(), 1, 1).unwrap(),
            Segmentation::default()
        );
    }

    /// Timings: `cargo test --release -- --ignored --nocapture segment_timings`.
    #[test]
    #[ignore]
    fn segment_timings() {
        use std::time::Instant;
        let cases: Vec<(&str, VoxelGrid)> = vec![
            (
                "box 128^3",
                grid_where([130; 3], |i, j, k| {
                    (1..129).contains(&i) && (1..129).contains(&j) && (1..129).contains(&k)
                }),
            ),
            ("sphere r=50", {
                let c = 52i64;
                grid_where([105; 3], |i, j, k| {
                    (i - c).pow(2) + (j - c).pow(2) + (k - c).pow(2) <= 50 * 50
                })
            }),
        ];
        for (name, g) in cases {
            let t0 = Instant::now();
            let s = surfels(&g);
            let t1 = Instant::now();
            let seg = segment_planes(&s, 1, 1).unwrap();
            let t2 = Instant::now();
            println!(
                "{name}: {} surfels, surfels() {:.1} ms, segment_planes {:.1} ms, {} segments",
                s.len(),
                (t1 - t0).as_secs_f64() * 1e3,
                (t2 - t1).as_secs_f64() * 1e3,
                seg.planes.len()
            );
            check(&s, &seg);
        }
    }
}
