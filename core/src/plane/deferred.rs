//! A [`SurfelPlaneRecognizer`] that answers most questions from one held normal.
//!
//! Growing a segment offers its recogniser one frontier surfel (or a batch) at a time, and
//! almost every offer is accepted; yet each accepted voxel is a new extreme of the set, so
//! the exact preimage is clipped on nearly every call, and storing a voxel in the exact
//! recogniser (its columns and row hulls) costs thousands of instructions. Most offers can
//! be answered without the preimage. Let `N` be an integer normal with dominant component
//! `m`; if the points so far plus the new ones satisfy
//!
//! * thickness: `den (max N.v - min N.v) < num m`, strictly, and
//! * orientation: `N . d > 0` for every surfel direction `d`, or `N . d = 0` for the
//!   directions of a set `Z` holding no two opposite directions,
//!
//! then the union is a digital plane: with `t` the sum of the directions of `Z` (orthogonal
//! unit vectors), the real normal `N / m + eps t` for a small enough `eps > 0` is a witness
//! of the definition in [`super::preimage`] (the thickness is continuous in the normal and
//! strict at `N / m`; every direction gets a positive product; the components off the
//! dominant axis where `N` is non-zero do not move). So the exact recogniser would accept
//! too. Such points are only *pending*: they reach the exact recogniser in one batch
//! ([`DeferredRecognizer::flush`]) when an offer does not fit `N`, or when the preimage
//! itself is needed. An offer that does not fit while many points are pending is first put
//! to the exact recogniser of the flushed points alone (without storing it): if those
//! refuse it, so would all (a subset of a digital plane is one), and the pending points
//! stay pending (along a face's boundary, where most offers that do not fit are
//! refused). Every answer is the exact recogniser's, so a segmentation using this one is
//! the same.
//!
//! The held normal is the exact recogniser's simplest normal (for the faces of CAD parts the
//! face's own normal once a few points are in), chosen again after an exact extension once
//! the exact set has grown by a fraction since the last choice (each choice scans the
//! stored voxels once; the fraction keeps those scans linear in all). In between, an exact
//! extension keeps a held normal when a quick one is found: the centre of the new
//! preimage rounded to a multiple of the last one's dominant component
//! ([`SurfelPlaneRecognizer::quick_witness`]); without it, every offer up to the next
//! choice would go to the exact recogniser. A set of a few points without a held normal
//! (a new segment, before that fraction is reached) first looks for one among the small
//! normals with components in `-2..=2` ([`DeferredRecognizer::small_witness`]): the small
//! segments at a face's edges then often never reach the exact recogniser at all.
//!
//! The simplest normal itself is often answered without the preimage too: when exactly one
//! of the 26 normals with components in `{-1, 0, 1}` holds the points strictly (both
//! conditions above with `Z` empty), that normal is the simplest one, since the exact search
//! tries the dominant component 1 first and keeps the candidates that hold the points.
//! Otherwise, for many pending points, the simplest normal (and the normal near a fit) come
//! from the exact recogniser of a *reduced* set with the same preimages ([`reduced`]), so
//! the points stay pending and the full exact recogniser is built only if an offer needs it.

use super::preimage::{
    spanning_plane, SurfelPlaneRecognizer, NO_DIRECTION, SIMPLEST_NORMAL_MAX_DENOMINATOR,
};
use crate::error::{CoreError, CoreResult};
use crate::surface::DIRECTIONS;

/// Largest normal component and voxel coordinate for which `N . v` is evaluated in `i64`
/// (`3 * 2^20 * 2^20 < 2^63`).
const FAST: i64 = 1 << 20;

/// A new normal is chosen after an exact extension once the exact set has grown by at least
/// `1 / REHOLD_FRACTION` since the last choice, and by `REHOLD_MIN` points (a small
/// segment of a curved surface changes its normal with nearly every point: choosing costs
/// more than it saves there).
const REHOLD_FRACTION: usize = 8;
const REHOLD_MIN: usize = 8;

/// A set of at most this many points without a held normal looks for one among
/// [`WITNESSES`] before the exact recogniser takes an offer (callgrind, one thread, the
/// segmentation's own thread: 8, 16, 32 or 64 points give the bracket the same 387 M
/// instructions instead of 418 M, the sphere 895-906 M instead of 1 000 M; 256 makes the
/// sphere's failing searches cost 1 624 M).
const SMALL_WITNESS: usize = 16;

/// Largest component of the normals [`DeferredRecognizer::small_witness`] tries (1 or 3
/// cost within 0.5 % of 2).
const WITNESS_RANGE: i64 = 2;

/// The primitive integer normals with components in `-WITNESS_RANGE..=WITNESS_RANGE`, by
/// increasing largest component, then sum of absolute values (simple normals first: they
/// hold a face's first points longest when the face is axis-aligned or nearly so).
static WITNESSES: std::sync::LazyLock<Vec<[i64; 3]>> = std::sync::LazyLock::new(|| {
    let r = WITNESS_RANGE;
    let gcd = |a: i64, b: i64| {
        let (mut a, mut b) = (a.abs(), b.abs());
        while b != 0 {
            (a, b) = (b, a % b);
        }
        a
    };
    let mut out: Vec<[i64; 3]> = (-r..=r)
        .flat_map(|a| (-r..=r).flat_map(move |b| (-r..=r).map(move |c| [a, b, c])))
        .filter(|n| gcd(gcd(n[0], n[1]), n[2]) == 1)
        .collect();
    out.sort_by_key(|n| {
        let big = n.iter().map(|c| c.abs()).max();
        (big, n.iter().map(|c| c.abs()).sum::<i64>(), *n)
    });
    out
});

/// An offer the held normal does not fit is first put to the exact recogniser of the
/// flushed points alone when at least this many points are pending (see
/// [`DeferredRecognizer::extend_many`]).
const PROBE_PENDING: usize = 32;

/// The simplest normal of at least this many pending points comes from [`reduced`] ones.
const REDUCE_MIN: usize = 256;

/// A subset of `voxels` (a digital plane of thickness `num / den` whose surfel directions
/// are the bit mask `dirs`) with the same preimages in every orientation, each point with
/// a direction, so that its recogniser answers [`SurfelPlaneRecognizer::simplest_normal`]
/// and [`SurfelPlaneRecognizer::normal_near`] as one of all the voxels would. It holds
///
/// * the vertices of the convex hull of every slice of constant `x`: a vertex of the 3D
///   hull is the only maximiser of some linear function with a non-zero part in `y, z`,
///   so a vertex of its slice's hull; the thickness `W = max f - min f` of every normal
///   is reached at vertices of the 3D hull, so the polygons `W <= t` are the same;
/// * each direction of `dirs` once (the orientation constraints do not depend on which
///   voxel carries a direction).
///
/// The recogniser's column rule (two voxels in one column of the dominant axis at least
/// `t` apart kill both orientations of the axis) needs nothing more: it changes the answer
/// only where the polygon has an interior, on which `W >= t` (the pair) and `W <= t`, so
/// `W = t` on an open set; there the maximiser and the minimiser of `f` are fixed hull
/// vertices whose difference does not depend on the normal, that is, a pair in one column:
/// the reduced set holds it.
///
/// `None` for no voxels or coordinates beyond `FAST` (the packed sort keys).
fn reduced(voxels: &[[i64; 3]], dirs: u8) -> Option<Vec<([i64; 3], u8)>> {
    let first = *voxels.first()?;
    if voxels.iter().flatten().any(|c| c.abs() >= FAST) {
        return None;
    }
    let mut out: Vec<([i64; 3], u8)> = Vec::new();
    let mut hull_of = |slice: &[[i64; 3]]| {
        out.extend(slice_hull(slice).into_iter().map(|v| (v, NO_DIRECTION)));
    };
    if !dense_slices(voxels, &mut hull_of) {
        sorted_slices(voxels, &mut hull_of);
    }
    with_directions(&mut out, Some(first), dirs);
    Some(out)
}

/// Hand `each` every slice of constant `x` of `voxels`, sorted by `(y, z)`, keeping only
/// the lowest and highest `z` of each `(x, y)` column (no other voxel of a column can be
/// a vertex of its slice's hull), from a dense table of the columns: `false` (nothing
/// done) when the `(x, y)` box is much larger than the voxels.
fn dense_slices(voxels: &[[i64; 3]], each: &mut dyn FnMut(&[[i64; 3]])) -> bool {
    let (mut lo, mut hi) = ([i64::MAX; 2], [i64::MIN; 2]);
    for v in voxels {
        for a in 0..2 {
            lo[a] = lo[a].min(v[a]);
            hi[a] = hi[a].max(v[a]);
        }
    }
    let (w, h) = ((hi[0] - lo[0] + 1) as usize, (hi[1] - lo[1] + 1) as usize);
    if w.saturating_mul(h) > 8 * voxels.len() + 1024 {
        return false;
    }
    let mut low = vec![i64::MAX; w * h];
    let mut high = vec![i64::MIN; w * h];
    for v in voxels {
        let at = (v[0] - lo[0]) as usize * h + (v[1] - lo[1]) as usize;
        low[at] = low[at].min(v[2]);
        high[at] = high[at].max(v[2]);
    }
    let mut slice: Vec<[i64; 3]> = Vec::new();
    for i in 0..w {
        slice.clear();
        for j in 0..h {
            let at = i * h + j;
            let (x, y) = (lo[0] + i as i64, lo[1] + j as i64);
            if low[at] <= high[at] {
                slice.push([x, y, low[at]]);
            }
            if low[at] < high[at] {
                slice.push([x, y, high[at]]);
            }
        }
        if !slice.is_empty() {
            each(&slice);
        }
    }
    true
}

/// [`dense_slices`] by sorting packed keys instead (any box within the fast range), with
/// every distinct voxel.
fn sorted_slices(voxels: &[[i64; 3]], each: &mut dyn FnMut(&[[i64; 3]])) {
    const BITS: u32 = 21;
    let field = |key: u64, n: u32| ((key >> (BITS * (2 - n))) & ((1 << BITS) - 1)) as i64 - FAST;
    let mut keys: Vec<u64> = voxels
        .iter()
        .map(|v| {
            v.iter()
                .fold(0u64, |key, &c| (key << BITS) | (c + FAST) as u64)
        })
        .collect();
    keys.sort_unstable();
    keys.dedup();
    for slice in keys.chunk_by(|a, b| a >> (2 * BITS) == b >> (2 * BITS)) {
        let pts: Vec<[i64; 3]> = slice
            .iter()
            .map(|&key| [field(key, 0), field(key, 1), field(key, 2)])
            .collect();
        each(&pts);
    }
}

/// The vertices of the convex hull of `pts` in the `(y, z)` plane (`pts` sorted by `(y, z)`,
/// distinct), by Andrew's monotone chain: strict turns only, so no point inside an edge.
fn slice_hull(pts: &[[i64; 3]]) -> Vec<[i64; 3]> {
    if pts.len() <= 2 {
        return pts.to_vec();
    }
    let cross = |o: &[i64; 3], a: &[i64; 3], b: &[i64; 3]| -> i64 {
        (a[1] - o[1]) * (b[2] - o[2]) - (a[2] - o[2]) * (b[1] - o[1])
    };
    let mut hull: Vec<[i64; 3]> = Vec::with_capacity(pts.len() + 1);
    let chain = |iter: &mut dyn Iterator<Item = &[i64; 3]>, hull: &mut Vec<[i64; 3]>| {
        let start = hull.len();
        for p in iter {
            while hull.len() >= start + 2
                && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], p) <= 0
            {
                hull.pop();
            }
            hull.push(*p);
        }
        hull.pop(); // the last point starts the other chain
    };
    chain(&mut pts.iter(), &mut hull);
    chain(&mut pts.iter().rev(), &mut hull);
    hull
}

/// Linear forms whose extremes [`extreme_voxels`] keeps: the 13 directions of a voxel's
/// 26 neighbours.
const EXTREME_FORMS: [[i64; 3]; 13] = [
    [1, 0, 0],
    [0, 1, 0],
    [0, 0, 1],
    [1, 1, 0],
    [1, -1, 0],
    [1, 0, 1],
    [1, 0, -1],
    [0, 1, 1],
    [0, 1, -1],
    [1, 1, 1],
    [1, 1, -1],
    [1, -1, 1],
    [1, -1, -1],
];

/// At most this many voxels are scanned for extremes (evenly spaced): any subset of a set
/// serves [`DeferredRecognizer::extend_many_unlikely`]'s refusal, only less often
/// (callgrind, one thread, `segment_planes`: 4 096 / 1 024 / 256 cost the STEP-to-STEP
/// part 705 / 683 / 677 M instructions, the bracket 312 / 302 / 298 M, the sphere 906 M
/// each).
const EXTREME_SCAN: usize = 1024;

/// For each of [`EXTREME_FORMS`], a voxel of `voxel(0..len)` (of an even sample of at
/// most [`EXTREME_SCAN`]) where it is least and one where it is greatest, without
/// repeats and without directions.
fn extreme_voxels(len: usize, voxel: impl Fn(usize) -> [i64; 3]) -> Vec<([i64; 3], u8)> {
    if len == 0 {
        return Vec::new();
    }
    let first = voxel(0);
    let value = |f: &[i64; 3], v: &[i64; 3]| f[0] * v[0] + f[1] * v[1] + f[2] * v[2];
    let mut low = EXTREME_FORMS.map(|f| (value(&f, &first), first));
    let mut high = low;
    for i in (0..len).step_by(len.div_ceil(EXTREME_SCAN)) {
        let v = voxel(i);
        for (k, f) in EXTREME_FORMS.iter().enumerate() {
            let x = value(f, &v);
            if x < low[k].0 {
                low[k] = (x, v);
            }
            if x > high[k].0 {
                high[k] = (x, v);
            }
        }
    }
    let mut out: Vec<([i64; 3], u8)> = Vec::with_capacity(2 * EXTREME_FORMS.len() + 6);
    for (_, v) in low.iter().chain(high.iter()) {
        if !out.iter().any(|p| p.0 == *v) {
            out.push((*v, NO_DIRECTION));
        }
    }
    out
}

/// Append each direction of the mask `dirs` once, carried by `first` (the orientation
/// constraints do not depend on which voxel carries a direction, see [`reduced`]).
fn with_directions(out: &mut Vec<([i64; 3], u8)>, first: Option<[i64; 3]>, dirs: u8) {
    if let Some(first) = first {
        out.extend((0..6u8).filter(|d| dirs >> d & 1 == 1).map(|d| (first, d)));
    }
}

/// [`extreme_voxels`] of `points` with their directions: as far as the preimages go, a
/// subset of `points`.
fn extreme_points(points: &[([i64; 3], u8)]) -> Vec<([i64; 3], u8)> {
    let mut out = extreme_voxels(points.len(), |i| points[i].0);
    // Directions out of range are left out (still a subset): the offer itself is then
    // turned down with an error by the exact recogniser.
    let dirs = mask_of(points).unwrap_or(0);
    with_directions(&mut out, points.first().map(|p| p.0), dirs);
    out
}

/// The [`reduced`] points of a batch of points with their own directions (`None` where
/// [`reduced`] or the directions give none).
fn stand_ins(points: &[([i64; 3], u8)]) -> Option<Vec<([i64; 3], u8)>> {
    let voxels: Vec<[i64; 3]> = points.iter().map(|p| p.0).collect();
    mask_of(points).and_then(|dirs| reduced(&voxels, dirs))
}

/// An integer normal that holds the points (exact and pending) of a [`DeferredRecognizer`]
/// in the sense of the module documentation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Held {
    normal: [i64; 3],
    /// The largest `hi - lo` that keeps the thickness: `den (hi - lo) < num m`.
    span: i64,
    /// Directions `d` with `N . d > 0`, and with `N . d = 0` (bit masks over
    /// [`DIRECTIONS`]).
    positive: u8,
    zero: u8,
    /// The directions of `Z`: seen, with `N . d = 0`.
    tilt: u8,
    lo: i64,
    hi: i64,
}

/// The opposite of each direction of a mask (directions come in pairs `2 a, 2 a + 1`).
fn opposite(mask: u8) -> u8 {
    ((mask & 0b01_0101) << 1) | ((mask & 0b10_1010) >> 1)
}

/// `normal . v` in `i64`, or `None` outside the fast range.
fn value(normal: &[i64; 3], v: &[i64; 3]) -> Option<i64> {
    if v.iter().any(|c| c.abs() > FAST) {
        return None;
    }
    Some((0..3).map(|a| normal[a] * v[a]).sum())
}

impl Held {
    /// `normal` before any point (`None` for a zero normal or one outside the fast range).
    fn empty(normal: [i64; 3], num: u32, den: u32) -> Option<Held> {
        let big = normal.iter().map(|c| c.abs()).max()?;
        if big == 0 || big > FAST {
            return None;
        }
        let (mut positive, mut zero) = (0u8, 0u8);
        for (d, e) in DIRECTIONS.iter().enumerate() {
            match (0..3).map(|a| normal[a] * e[a]).sum::<i64>() {
                x if x > 0 => positive |= 1 << d,
                0 => zero |= 1 << d,
                _ => {}
            }
        }
        let span = (num as i128 * big as i128 - 1) / den as i128;
        Some(Held {
            normal,
            span: i64::try_from(span).ok()?,
            positive,
            zero,
            tilt: 0,
            lo: i64::MAX,
            hi: i64::MIN,
        })
    }

    /// Whether the directions of `mask` keep the orientation condition, and the new `Z`.
    fn tilt_with(&self, mask: u8) -> Option<u8> {
        if mask & !(self.positive | self.zero) != 0 {
            return None;
        }
        let tilt = self.tilt | (mask & self.zero);
        (tilt & opposite(tilt) == 0).then_some(tilt)
    }

    /// This normal after adding `voxels` with the directions `mask`, when it still holds.
    fn with<'a>(&self, voxels: impl Iterator<Item = &'a [i64; 3]>, mask: u8) -> Option<Held> {
        let tilt = self.tilt_with(mask)?;
        let (mut lo, mut hi) = (self.lo, self.hi);
        for v in voxels {
            let f = value(&self.normal, v)?;
            lo = lo.min(f);
            hi = hi.max(f);
            if hi - lo > self.span {
                return None;
            }
        }
        Some(Held {
            tilt,
            lo,
            hi,
            ..*self
        })
    }
}

/// The directions of `points` as a bit mask (`None` for a direction out of range).
fn mask_of(points: &[([i64; 3], u8)]) -> Option<u8> {
    let mut mask = 0u8;
    for &(_, d) in points {
        match d {
            NO_DIRECTION => {}
            0..=5 => mask |= 1 << d,
            _ => return None,
        }
    }
    Some(mask)
}

/// Exact incremental recogniser with the contract of [`SurfelPlaneRecognizer`]
/// (`extend_many` adds all points or none, and answers exactly), answering offers that fit
/// a held normal without touching the preimage (see the module documentation).
#[derive(Debug, Clone)]
pub struct DeferredRecognizer {
    /// Exact recogniser of a set with the preimages of the flushed points: they
    /// themselves, or for a batch of at least `REDUCE_MIN` its [`reduced`] points (the
    /// preimages of a union depend on each part only through its hull vertices and
    /// directions, see [`reduced`]), so a face's thousands of voxels cost the exact
    /// recogniser a few hundred.
    rec: SurfelPlaneRecognizer,
    /// The voxels of every flushed point, and their number of points.
    flushed: Vec<[i64; 3]>,
    flushed_len: usize,
    num: u32,
    den: u32,
    /// Accepted points not yet handed to `rec`, and their directions.
    pending: Vec<([i64; 3], u8)>,
    pending_dirs: u8,
    held: Option<Held>,
    /// Number of flushed points when the held normal was last chosen.
    held_at: usize,
    /// The exact recogniser of the [`reduced`] points of every accepted point, once built
    /// (until the next accepted point).
    hull: Option<SurfelPlaneRecognizer>,
    /// The [`reduced`] points of every accepted point, once computed (until the next
    /// accepted point).
    reduced: Option<Vec<([i64; 3], u8)>>,
    /// [`extreme_points`] of every accepted point, once computed (until the next accepted
    /// point).
    extremes: Option<Vec<([i64; 3], u8)>>,
}

impl DeferredRecognizer {
    /// An empty recogniser of thickness `num / den` (it holds no normal before a point).
    pub fn new(num: u32, den: u32) -> Self {
        DeferredRecognizer {
            rec: SurfelPlaneRecognizer::new(num, den),
            flushed: Vec::new(),
            flushed_len: 0,
            num,
            den,
            pending: Vec::new(),
            pending_dirs: 0,
            held: None,
            held_at: 0,
            hull: None,
            reduced: None,
            extremes: None,
        }
    }

    /// A recogniser of `points`, all pending when `witness` holds them, else built exactly;
    /// `None` when they are not a digital plane.
    pub fn of_points(
        points: Vec<([i64; 3], u8)>,
        num: u32,
        den: u32,
        witness: Option<[i64; 3]>,
    ) -> CoreResult<Option<Self>> {
        let mask = mask_of(&points);
        let held = witness
            .and_then(|n| Held::empty(n, num, den))
            .zip(mask)
            .and_then(|(h, mask)| h.with(points.iter().map(|p| &p.0), mask));
        let mut out = Self::new(num, den);
        if let (Some(held), Some(mask)) = (held, mask) {
            (out.pending, out.pending_dirs, out.held) = (points, mask, Some(held));
            return Ok(Some(out));
        }
        Ok(out.extend_many(&points)?.then_some(out))
    }

    /// Number of points accepted (exact and pending).
    pub fn len(&self) -> usize {
        self.flushed_len + self.pending.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The held normal, if any: it holds every accepted point (see the module
    /// documentation), so it is a witness for any subset of them.
    pub fn held_normal(&self) -> Option<[i64; 3]> {
        self.held.map(|h| h.normal)
    }

    /// Add all `points` if the union stays a digital plane, else nothing.
    pub fn extend_many(&mut self, points: &[([i64; 3], u8)]) -> CoreResult<bool> {
        if points.is_empty() {
            return Ok(true);
        }
        if let Some(next) = self.fitting(points).or_else(|| self.small_witness(points)) {
            self.held = Some(next);
            (self.hull, self.reduced, self.extremes) = (None, None, None);
            self.pending.extend_from_slice(points);
            self.pending_dirs |= mask_of(points).expect("checked by `fitting`");
            return Ok(true);
        }
        // Before handing many pending points over: if the flushed ones and the offer are
        // already not one digital plane, neither is the union with the pending ones (a
        // subset of a digital plane is one), and a face's pending boundary stays pending.
        if self.pending.len() >= PROBE_PENDING
            && !self.rec.is_empty()
            && !self.rec.accepts(points)?
        {
            return Ok(false);
        }
        self.flush()?;
        if !self.commit(points)? {
            return Ok(false);
        }
        (self.hull, self.reduced, self.extremes) = (None, None, None);
        if self.flushed_len >= self.held_at + (self.held_at / REHOLD_FRACTION).max(REHOLD_MIN) {
            self.hold();
        } else {
            let hint = self
                .held
                .map(|h| h.normal.iter().map(|c| c.abs()).max().unwrap_or(0));
            self.held = hint
                .and_then(|q| self.rec.quick_witness(q))
                .and_then(|n| self.held_by(n));
        }
        Ok(true)
    }

    /// [`Self::extend_many`] for offers that usually fail (a neighbouring segment's points,
    /// in merging and absorbing). Where the held normal does not answer, the offer is
    /// first put to the exact recogniser of a few far-apart points of each set (a subset
    /// of a digital plane is one: a refusal there is final, and costs a few dozen points),
    /// then to that of the [`reduced`] union (its hull vertices are the union's: the same
    /// preimages, so the same answer), so that a refusal costs no full preimage. `owner`:
    /// a recogniser holding exactly `points`, when the caller has one (its reduced points
    /// are cached there).
    pub fn extend_many_unlikely(
        &mut self,
        points: &[([i64; 3], u8)],
        mut owner: Option<&mut DeferredRecognizer>,
    ) -> CoreResult<bool> {
        if self.fitting(points).is_none() && self.pending.len() >= REDUCE_MIN {
            let theirs = match owner.as_deref_mut() {
                Some(owner) => owner.extreme_accepted().to_vec(),
                None => extreme_points(points),
            };
            if self.probe_refuses(&theirs)? {
                return Ok(false);
            }
            // The hull vertices of the union are among those of the two sets.
            let reduced_here;
            let theirs = match owner {
                Some(owner) => owner.reduced_points(),
                None if points.len() >= REDUCE_MIN => {
                    reduced_here = stand_ins(points);
                    reduced_here.as_deref()
                }
                None => Some(points),
            };
            if let (Some(mine), Some(theirs)) = (self.reduced_exact()?, theirs) {
                if !mine.clone().extend_many(theirs)? {
                    return Ok(false);
                }
            }
        }
        self.extend_many(points)
    }

    /// The [`reduced`] points of every accepted point (the same preimages with far fewer
    /// points), cached until the next accepted point; `None` for fewer than `REDUCE_MIN`
    /// points (not worth it) or coordinates outside its range.
    pub fn reduced_points(&mut self) -> Option<&[([i64; 3], u8)]> {
        if self.len() < REDUCE_MIN {
            return None;
        }
        if self.reduced.is_none() {
            let voxels: Vec<[i64; 3]> = self.voxels().copied().collect();
            self.reduced = reduced(&voxels, self.directions());
        }
        self.reduced.as_deref()
    }

    /// Whether a few far-apart points of this set and of `other`'s are already not one
    /// digital plane together: then neither is the union of the two sets (a subset of a
    /// digital plane is one). `false` decides nothing. Only tried where the alternative,
    /// [`Self::extend_many_unlikely`], would reduce many pending points; on a small set
    /// the probe would cost more than the answer.
    pub fn refuses_union_quickly(&mut self, other: &mut DeferredRecognizer) -> CoreResult<bool> {
        if self.pending.len() < REDUCE_MIN {
            return Ok(false);
        }
        let theirs = other.extreme_accepted().to_vec();
        self.probe_refuses(&theirs)
    }

    /// Whether the [`Self::extreme_accepted`] points and `theirs` are not one digital plane.
    fn probe_refuses(&mut self, theirs: &[([i64; 3], u8)]) -> CoreResult<bool> {
        let mut probe = self.extreme_accepted().to_vec();
        probe.extend_from_slice(theirs);
        Ok(!SurfelPlaneRecognizer::new(self.num, self.den).extend_many(&probe)?)
    }

    /// The [`extreme_points`] of every accepted point, cached until the next accepted one.
    fn extreme_accepted(&mut self) -> &[([i64; 3], u8)] {
        if self.extremes.is_none() {
            let pending = &self.pending;
            let mut out = extreme_voxels(pending.len(), |i| pending[i].0);
            out.extend(extreme_voxels(self.flushed.len(), |i| self.flushed[i]));
            with_directions(&mut out, self.voxels().next().copied(), self.directions());
            self.extremes = Some(out);
        }
        self.extremes.as_deref().expect("just computed")
    }

    /// Add `(voxel, dir)` if the set stays a digital plane.
    pub fn extend(&mut self, voxel: [i64; 3], dir: u8) -> CoreResult<bool> {
        self.extend_many(&[(voxel, dir)])
    }

    /// Whether `extend(voxel, dir)` would succeed (may hand the pending points to the exact
    /// recogniser, which changes no answer).
    pub fn is_extendable(&mut self, voxel: [i64; 3], dir: u8) -> CoreResult<bool> {
        if self.fitting(&[(voxel, dir)]).is_some() {
            return Ok(true);
        }
        self.exact()?.is_extendable(voxel, dir)
    }

    /// For a small set (at most `SMALL_WITNESS` points with `points`), a normal with
    /// components in `-WITNESS_RANGE..=WITNESS_RANGE` that holds every accepted point and
    /// `points`, if one does. A new segment starts without a held normal and would
    /// otherwise extend the exact recogniser point by point (tens of thousands of
    /// instructions each) until `REHOLD_MIN` points are in; most of the small segments
    /// at a face's edges never get there. Any normal that holds is a witness, so the
    /// answer is the exact recogniser's.
    fn small_witness(&self, points: &[([i64; 3], u8)]) -> Option<Held> {
        if self.len() + points.len() > SMALL_WITNESS {
            return None;
        }
        let mask = self.directions() | mask_of(points)?;
        let voxels = || self.voxels().chain(points.iter().map(|p| &p.0));
        // First the normals facing every direction seen, then the others (a tilted one,
        // level with a direction, holds a row of the face only and fails at the next).
        let among = |facing: bool| {
            WITNESSES.iter().find_map(move |&normal| {
                let start = Held::empty(normal, self.num, self.den)?;
                if (mask & !start.positive == 0) != facing {
                    return None;
                }
                start.with(voxels(), mask)
            })
        };
        among(true).or_else(|| among(false))
    }

    /// The held normal after adding `points`, when it still holds.
    fn fitting(&self, points: &[([i64; 3], u8)]) -> Option<Held> {
        let held = self.held.as_ref()?;
        held.with(points.iter().map(|p| &p.0), mask_of(points)?)
    }

    /// Hand the pending points to the exact recogniser.
    fn flush(&mut self) -> CoreResult<()> {
        if self.pending.is_empty() {
            return Ok(());
        }
        let pending = std::mem::take(&mut self.pending);
        if !self.commit(&pending)? {
            return Err(CoreError::Internal(
                "points held by a normal were refused by the exact recogniser".into(),
            ));
        }
        self.pending = pending;
        self.pending.clear();
        self.pending_dirs = 0;
        Ok(())
    }

    /// Offer `points` to the exact recogniser (their [`reduced`] points for a large
    /// batch: the same answer and preimages); flushed when accepted.
    fn commit(&mut self, points: &[([i64; 3], u8)]) -> CoreResult<bool> {
        let few = if points.len() >= REDUCE_MIN {
            stand_ins(points)
        } else {
            None
        };
        if !self.rec.extend_many(few.as_deref().unwrap_or(points))? {
            return Ok(false);
        }
        self.flushed.extend(points.iter().map(|p| p.0));
        self.flushed_len += points.len();
        Ok(true)
    }

    /// An exact recogniser with the preimages of every accepted point.
    fn exact(&mut self) -> CoreResult<&SurfelPlaneRecognizer> {
        self.flush()?;
        Ok(&self.rec)
    }

    /// The surfel directions of every accepted point (a bit mask over [`DIRECTIONS`]).
    fn directions(&self) -> u8 {
        self.rec.directions() | self.pending_dirs
    }

    /// Every accepted voxel, flushed then pending.
    fn voxels(&self) -> impl Iterator<Item = &[i64; 3]> {
        self.flushed.iter().chain(self.pending.iter().map(|p| &p.0))
    }

    /// [`SurfelPlaneRecognizer::simplest_normal`] of every accepted point: the one normal
    /// in `{-1, 0, 1}^3` that holds them strictly when there is exactly one (see the module
    /// documentation), else the exact recogniser's.
    pub fn simplest_normal(&mut self) -> CoreResult<Option<[i64; 3]>> {
        if let Some(n) = self.unit_simplest() {
            return Ok(Some(n));
        }
        if let Some(rec) = self.reduced_exact()? {
            // Beyond the search's largest denominator the answer is a vertex centroid,
            // which depends on how the polygon is stored: leave that to the full one.
            let n = rec.simplest_normal();
            let searched = |n: &[i64; 3]| {
                n.iter().map(|c| c.abs()).max() <= Some(SIMPLEST_NORMAL_MAX_DENOMINATOR)
            };
            if n.as_ref().is_some_and(searched) {
                return Ok(n);
            }
        }
        Ok(self.exact()?.simplest_normal())
    }

    /// The exact recogniser of [`reduced`] points when many points are pending (`None`
    /// otherwise, or when they are outside its range).
    fn reduced_exact(&mut self) -> CoreResult<Option<&SurfelPlaneRecognizer>> {
        if self.pending.len() < REDUCE_MIN {
            return Ok(None);
        }
        if self.hull.is_none() {
            let mut rec = SurfelPlaneRecognizer::new(self.num, self.den);
            let Some(points) = self.reduced_points() else {
                return Ok(None);
            };
            if !rec.extend_many(points)? {
                return Err(CoreError::Internal(
                    "a subset of a digital plane was refused by the exact recogniser".into(),
                ));
            }
            self.hull = Some(rec);
        }
        Ok(self.hull.as_ref())
    }

    /// The only normal with components in `{-1, 0, 1}` holding the points strictly, if
    /// exactly one does and it is an axis.
    fn unit_simplest(&self) -> Option<[i64; 3]> {
        if self.is_empty() {
            return None;
        }
        let dirs = self.directions();
        let mut found = None;
        for code in 0..27 {
            let normal = [code / 9 - 1, code / 3 % 3 - 1, code % 3 - 1];
            let Some(start) = Held::empty(normal, self.num, self.den) else {
                continue;
            };
            if dirs & !start.positive != 0 {
                continue;
            }
            if start.with(self.voxels(), 0).is_some() {
                if found.is_some() {
                    return None;
                }
                found = Some(normal);
            }
        }
        // A normal with two non-zero components lies on the boundary of the square the
        // exact search ranges over: leave that case to it.
        found.filter(|n| n.iter().filter(|&&c| c != 0).count() == 1)
    }

    /// [`SurfelPlaneRecognizer::normal_near`] of every accepted point (from the reduced
    /// set's recogniser for many pending points: the same preimages give the same answer).
    pub fn normal_near(
        &mut self,
        target: [f64; 3],
        tolerance: f64,
    ) -> CoreResult<Option<[i64; 3]>> {
        if let Some(rec) = self.reduced_exact()? {
            return Ok(rec.normal_near(target, tolerance));
        }
        Ok(self.exact()?.normal_near(target, tolerance))
    }

    /// [`SurfelPlaneRecognizer::digital_plane_spanning`] of every accepted point.
    pub fn digital_plane_spanning(&self, n: [i64; 3]) -> Option<([i64; 4], i64)> {
        spanning_plane(self.voxels(), n, self.num, self.den)
    }

    /// Hold the simplest normal of the exact points when it holds every accepted point;
    /// no held normal otherwise. Needs no pending points.
    fn hold(&mut self) {
        debug_assert!(self.pending.is_empty());
        self.held_at = self.flushed_len;
        self.held = self.rec.simplest_normal().and_then(|n| self.held_by(n));
    }

    /// `normal` as the held normal of the exact points, when it holds them all. Needs no
    /// pending points: `rec` holds every hull vertex of the flushed points (those of each
    /// part of a union include the union's), so the same extremes as all of them.
    fn held_by(&self, normal: [i64; 3]) -> Option<Held> {
        Held::empty(normal, self.num, self.den)
            .and_then(|h| h.with(self.rec.voxels().iter(), self.rec.directions()))
            .filter(|h| h.lo <= h.hi)
    }
}

#[cfg(test)]
mod tests {
    //! The exact recogniser is the oracle: fed the same batches, the deferred one must give
    //! the same answers, the same simplest normal and the same digital planes.
    use super::*;
    use crate::testing::Rng;

    /// Surfels of a random naive or thick plane piece around the origin, with directions
    /// mostly along its dominant axis and now and then a side one (an edge surfel), some
    /// points moved off the plane.
    fn random_points(rng: &mut Rng) -> Vec<([i64; 3], u8)> {
        let c = rng.range(1, 5);
        let (a, b, mu) = (rng.range(-c, c), rng.range(-c, c), rng.range(-4, 4));
        let axis = rng.range(0, 2) as usize;
        let up = rng.range(0, 1) as u8;
        let n = rng.range(1, 60) as usize;
        (0..n)
            .map(|_| {
                let (x, y) = (rng.range(-6, 6), rng.range(-6, 6));
                let mut p = [x, y, -(a * x + b * y + mu).div_euclid(c)];
                if rng.below(0, 20) == 0 {
                    p[rng.range(0, 2) as usize] += rng.range(-1, 1);
                }
                p.swap(axis, 2);
                let dir = match rng.below(0, 8) {
                    0 => rng.range(0, 5) as u8,
                    1 => NO_DIRECTION,
                    _ => 2 * axis as u8 + up,
                };
                (p, dir)
            })
            .collect()
    }

    /// Feed `points` to both recognisers in random batches; compare every answer, then the
    /// simplest normal and the digital plane of every normal tried.
    fn compare(rng: &mut Rng, points: &[([i64; 3], u8)], num: u32, den: u32) -> usize {
        let mut exact = SurfelPlaneRecognizer::new(num, den);
        let mut deferred = DeferredRecognizer::new(num, den);
        let mut at = 0;
        let mut accepted = 0;
        while at < points.len() {
            let len = (rng.range(1, 6) as usize).min(points.len() - at);
            let batch = &points[at..at + len];
            at += len;
            let want = exact.extend_many(batch).unwrap();
            assert_eq!(deferred.extend_many(batch).unwrap(), want, "{batch:?}");
            accepted += usize::from(want);
            assert_eq!(deferred.len(), exact.len());
            let probe = points[rng.below(0, points.len() as i64) as usize];
            assert_eq!(
                deferred.is_extendable(probe.0, probe.1).unwrap(),
                exact.is_extendable(probe.0, probe.1).unwrap()
            );
        }
        let simplest = exact.simplest_normal();
        assert_eq!(deferred.simplest_normal().unwrap(), simplest);
        if let Some(n) = simplest {
            assert_eq!(
                deferred.digital_plane_spanning(n),
                exact.digital_plane_spanning(n)
            );
        }
        // The same voxels and feasible orientations (the polygons may start at another
        // vertex: the batches differ).
        let mut mine: Vec<[i64; 3]> = deferred.voxels().copied().collect();
        let mut theirs = exact.voxels().to_vec();
        mine.sort_unstable();
        theirs.sort_unstable();
        assert_eq!(mine, theirs);
        assert_eq!(
            deferred.exact().unwrap().orientations(),
            exact.orientations()
        );
        accepted
    }

    #[test]
    fn answers_as_the_exact_recogniser() {
        let mut rng = Rng(0x5eed_d3f3);
        let mut accepted = 0;
        for case in 0..3000 {
            let points = random_points(&mut rng);
            let (num, den) = [(1, 1), (3, 2), (2, 1)][case % 3];
            accepted += compare(&mut rng, &points, num, den);
        }
        // Both answers occur often (the comparison is not all refusals).
        assert!(accepted > 3000, "{accepted}");
    }

    /// A piece of a random plane of normal `(a, b, c)` over `size x size` columns, with
    /// outward directions and now and then a side direction; `None` when it is not one
    /// digital plane of the thickness.
    fn plane_piece(rng: &mut Rng, size: i64, num: u32, den: u32) -> Vec<([i64; 3], u8)> {
        let c = rng.range(1, 40);
        let (a, b, mu) = (rng.range(-c, c), rng.range(-c, c), rng.range(-50, 50));
        let axis = rng.range(0, 2) as usize;
        let (lo, hi) = (-rng.range(0, size), rng.range(1, size));
        let mut out = Vec::new();
        for x in lo..=hi {
            for y in lo..=hi {
                if rng.below(0, 5) == 0 {
                    continue; // holes: not every column
                }
                let z = -(a * x + b * y + mu).div_euclid(c);
                let mut p = [x, y, z];
                // A thick plane takes a second voxel now and then.
                if num > den && rng.below(0, 4) == 0 {
                    p[2] += 1;
                }
                p.swap(axis, 2);
                let dir = if rng.below(0, 30) == 0 {
                    rng.range(0, 5) as u8
                } else {
                    2 * axis as u8
                };
                out.push((p, dir));
            }
        }
        out
    }

    #[test]
    fn reduced_points_have_the_same_preimages() {
        let mut rng = Rng(0x00c0_ffee);
        let mut compared = 0;
        for case in 0..1500 {
            let (num, den) = [(1, 1), (3, 2), (2, 1)][case % 3];
            let points = plane_piece(&mut rng, 4 + case as i64 % 25, num, den);
            let mut full = SurfelPlaneRecognizer::new(num, den);
            if points.is_empty() || !full.extend_many(&points).unwrap() {
                continue;
            }
            let voxels: Vec<[i64; 3]> = points.iter().map(|p| p.0).collect();
            let few = reduced(&voxels, full.directions()).unwrap();
            // The dense and the sorted slicing keep the same hull vertices.
            let hulls = |dense: bool| {
                let mut got: Vec<[i64; 3]> = Vec::new();
                let mut each = |slice: &[[i64; 3]]| got.extend(slice_hull(slice));
                if dense {
                    assert!(dense_slices(&voxels, &mut each));
                } else {
                    sorted_slices(&voxels, &mut each);
                }
                got.sort_unstable();
                got
            };
            assert_eq!(hulls(true), hulls(false));
            let mut small = SurfelPlaneRecognizer::new(num, den);
            assert!(small.extend_many(&few).unwrap());
            assert_eq!(small.directions(), full.directions());
            assert_eq!(small.orientations(), full.orientations());
            for axis in 0..3 {
                let sorted = |r: &SurfelPlaneRecognizer| {
                    r.preimage(axis).map(|mut v| {
                        v.sort_unstable();
                        v
                    })
                };
                assert_eq!(sorted(&small), sorted(&full), "axis {axis}");
            }
            assert_eq!(small.simplest_normal(), full.simplest_normal());
            let target = [rng.range(-9, 9) as f64, rng.range(-9, 9) as f64, 9.5];
            assert_eq!(
                small.normal_near(target, 0.2),
                full.normal_near(target, 0.2)
            );
            // And through the deferred recogniser, with the points pending.
            let witness = full.simplest_normal();
            let mut deferred = DeferredRecognizer::of_points(points, num, den, witness)
                .unwrap()
                .unwrap();
            assert_eq!(deferred.simplest_normal().unwrap(), full.simplest_normal());
            compared += 1;
            assert!(few.len() <= voxels.len() + 12);
        }
        assert!(compared > 150, "{compared}");
    }

    /// Large pieces of planes (and strays that break them) in batches of hundreds, with
    /// and without a witness: the exact recogniser then gets reduced stand-ins for the
    /// batches, and every answer, the simplest normal, the near normal and the digital
    /// plane stay those of the exact recogniser of all the points.
    #[test]
    fn large_batches_answer_as_the_exact_recogniser() {
        let mut rng = Rng(0x0b16_ba7c);
        let (mut reduced_flushes, mut refusals) = (0, 0);
        let mut case = 0;
        while case < 200 {
            let (num, den) = [(1, 1), (3, 2), (2, 1)][case % 3];
            let mut points = plane_piece(&mut rng, 40, num, den);
            // Outward directions only: with a side direction now and then a piece this
            // large is seldom one plane.
            let mut count = [0usize; 6];
            for p in &points {
                count[p.1 as usize] += 1;
            }
            let outward = (0..6u8).max_by_key(|&d| count[d as usize]).expect("six");
            points.retain(|p| p.1 == outward);
            let mut whole = SurfelPlaneRecognizer::new(num, den);
            if points.len() < 4 * REDUCE_MIN || !whole.extend_many(&points).unwrap() {
                continue;
            }
            case += 1;
            // A voxel off the plane, late in the order, in half the cases.
            if case % 2 == 0 {
                let mut p = points[rng.below(0, points.len() as i64) as usize];
                p.0[rng.range(0, 2) as usize] += rng.range(2, 4);
                let at = rng.range(points.len() as i64 / 2, points.len() as i64) as usize;
                points.insert(at, p);
            }
            let mut exact = SurfelPlaneRecognizer::new(num, den);
            let mut deferred = DeferredRecognizer::new(num, den);
            let mut at = 0;
            while at < points.len() {
                let len = if rng.below(0, 3) == 0 {
                    1
                } else {
                    rng.range(REDUCE_MIN as i64, 3 * REDUCE_MIN as i64) as usize
                };
                let batch = &points[at..(at + len).min(points.len())];
                at += batch.len();
                let want = exact.extend_many(batch).unwrap();
                refusals += usize::from(!want);
                assert_eq!(deferred.extend_many(batch).unwrap(), want, "case {case}");
                assert_eq!(deferred.len(), exact.len());
            }
            reduced_flushes += usize::from(deferred.rec.len() < deferred.flushed_len);
            // Probes one voxel off the plane on either side: their answers depend on the
            // exact preimage.
            for _ in 0..8 {
                let (mut v, d) = points[rng.below(0, points.len() as i64) as usize];
                v[rng.range(0, 2) as usize] += [-1, 1][rng.range(0, 1) as usize];
                assert_eq!(
                    deferred.is_extendable(v, d).unwrap(),
                    exact.is_extendable(v, d).unwrap(),
                    "case {case}"
                );
            }
            let rec = deferred.exact().unwrap();
            for axis in 0..3 {
                let sorted = |r: &SurfelPlaneRecognizer| {
                    r.preimage(axis).map(|mut v| {
                        v.sort_unstable();
                        v
                    })
                };
                assert_eq!(sorted(rec), sorted(&exact), "case {case} axis {axis}");
            }
            let simplest = exact.simplest_normal();
            assert_eq!(deferred.simplest_normal().unwrap(), simplest, "case {case}");
            let target = [rng.range(-9, 9) as f64, rng.range(-9, 9) as f64, 9.5];
            assert_eq!(
                deferred.normal_near(target, 0.2).unwrap(),
                exact.normal_near(target, 0.2)
            );
            if let Some(n) = simplest {
                assert_eq!(
                    deferred.digital_plane_spanning(n),
                    exact.digital_plane_spanning(n)
                );
            }
            assert_eq!(
                deferred.exact().unwrap().orientations(),
                exact.orientations()
            );
        }
        // The reduced path and refusals both occur.
        assert!(reduced_flushes > 100, "{reduced_flushes}");
        assert!(refusals > 20, "{refusals}");
    }

    /// Offers of a neighbouring piece, as merging makes them: from the same plane (the
    /// union is one), from another plane, and from the same plane one voxel off. The
    /// answer must be the exact recogniser's of the union, whichever test decides it.
    #[test]
    fn unlikely_offers_answer_as_the_exact_recogniser() {
        let mut rng = Rng(0x0ff3_75ee);
        let (mut accepted, mut refused, mut quick) = (0, 0, 0);
        for case in 0..240 {
            let (num, den) = [(1, 1), (3, 2), (2, 1)][case % 3];
            let mut piece = plane_piece(&mut rng, 30, num, den);
            let outward = piece.first().map_or(0, |p| p.1);
            piece.retain(|p| p.1 == outward);
            if piece.len() < 2 * REDUCE_MIN {
                continue;
            }
            let split = piece.len() * (1 + case % 3) / 4;
            let theirs: Vec<([i64; 3], u8)> = match case % 4 {
                0 | 1 => piece[split..].to_vec(),
                2 => {
                    let mut other = plane_piece(&mut rng, 12, num, den);
                    other.retain(|p| p.1 == outward);
                    other
                }
                _ => piece[split..]
                    .iter()
                    .map(|&(mut v, d)| {
                        v[rng.range(0, 2) as usize] += 1;
                        (v, d)
                    })
                    .collect(),
            };
            let mine = &piece[..split];
            let mut whole = SurfelPlaneRecognizer::new(num, den);
            if theirs.is_empty() || !whole.extend_many(mine).unwrap() {
                continue;
            }
            let want = whole.extend_many(&theirs).unwrap();
            // Pending behind a witness, as a segment's points are after reassignment.
            let mut exact_mine = SurfelPlaneRecognizer::new(num, den);
            assert!(exact_mine.extend_many(mine).unwrap());
            let witness = exact_mine.simplest_normal();
            let mut deferred = DeferredRecognizer::of_points(mine.to_vec(), num, den, witness)
                .unwrap()
                .unwrap();
            let mut owner = DeferredRecognizer::of_points(theirs.clone(), num, den, None).unwrap();
            if let Some(owner) = owner.as_mut() {
                if deferred.clone().refuses_union_quickly(owner).unwrap() {
                    quick += 1;
                    assert!(!want, "case {case}: a plane refused on its extremes");
                }
            }
            let got = deferred
                .extend_many_unlikely(&theirs, owner.as_mut())
                .unwrap();
            assert_eq!(got, want, "case {case}");
            assert_eq!(
                deferred.len(),
                mine.len() + if want { theirs.len() } else { 0 }
            );
            (accepted, refused) = (accepted + usize::from(want), refused + usize::from(!want));
        }
        assert!(accepted > 20 && refused > 20, "{accepted} {refused}");
        // The quick refusal decides some of the refusals, not all.
        assert!(quick > 10 && quick < refused, "{quick} of {refused}");
    }

    #[test]
    fn extreme_points_are_points_of_the_set() {
        let mut rng = Rng(0x0e87_4e4e);
        for case in 0..200 {
            let points = plane_piece(&mut rng, 4 + case % 60, 1, 1);
            let probe = extreme_points(&points);
            for &(v, d) in &probe {
                assert!(points.iter().any(|p| p.0 == v), "case {case}");
                assert!(d == NO_DIRECTION || points.iter().any(|p| p.1 == d));
            }
            // Every direction is carried, and no voxel twice without one.
            for p in &points {
                assert!(probe.iter().any(|q| q.1 == p.1));
            }
            let bare: Vec<[i64; 3]> = probe
                .iter()
                .filter(|q| q.1 == NO_DIRECTION)
                .map(|q| q.0)
                .collect();
            let mut distinct = bare.clone();
            distinct.sort_unstable();
            distinct.dedup();
            assert_eq!(distinct.len(), bare.len());
            assert!(bare.len() <= 2 * EXTREME_FORMS.len());
        }
    }

    #[test]
    fn a_face_is_answered_without_the_preimage() {
        // A 20 x 20 face x = 3, outward +x: from the first point on, every offer fits
        // (1, 0, 0), the first of the small witnesses that holds it.
        let mut deferred = DeferredRecognizer::new(1, 1);
        for y in 0..20 {
            for z in 0..20 {
                assert!(deferred.extend_many(&[([3, y, z], 0)]).unwrap());
            }
        }
        assert_eq!(deferred.flushed_len, 0);
        assert_eq!(deferred.pending.len(), 400);
        assert_eq!(deferred.held_normal(), Some([1, 0, 0]));
        // Edge surfels of its +y rim tilt the witness towards +y: still a plane.
        assert!(deferred.extend_many(&[([3, 19, 5], 2)]).unwrap());
        assert_eq!(deferred.flushed_len, 0);
        // The opposite rim as well cannot tilt both ways: the exact recogniser refuses.
        assert!(!deferred.extend_many(&[([3, 0, 5], 3)]).unwrap());
        // The 401 pending points went to the exact recogniser as their reduced stand-ins.
        assert_eq!(deferred.flushed_len, 401);
        assert!(deferred.rec.len() < 100, "{}", deferred.rec.len());
        // The simplest normal comes from the unit normals, and is the exact one.
        let mut fresh = DeferredRecognizer::new(1, 1);
        let face: Vec<([i64; 3], u8)> = (0..100).map(|i| ([3, i / 10, i % 10], 0)).collect();
        assert!(fresh.extend_many(&face).unwrap());
        assert_eq!(fresh.unit_simplest(), Some([1, 0, 0]));
        assert_eq!(
            fresh.clone().exact().unwrap().simplest_normal(),
            Some([1, 0, 0])
        );
    }

    /// A quick witness holds every point of the set (the held normal's own test) and is a
    /// normal of one of its digital planes (the exact recogniser's).
    #[test]
    fn quick_witnesses_hold_the_set() {
        let mut rng = Rng(17);
        let (mut found, mut tried) = (0, 0);
        for _ in 0..150 {
            let pts = plane_piece(&mut rng, 12, 1, 1);
            let mut rec = SurfelPlaneRecognizer::new(1, 1);
            if pts.is_empty() || !rec.extend_many(&pts).unwrap() {
                continue;
            }
            let mask = mask_of(&pts).unwrap();
            for hint in 1..=40 {
                tried += 1;
                let Some(n) = rec.quick_witness(hint) else {
                    continue;
                };
                found += 1;
                let held =
                    Held::empty(n, 1, 1).and_then(|h| h.with(pts.iter().map(|p| &p.0), mask));
                assert!(held.is_some(), "{n:?} does not hold the set (hint {hint})");
                assert!(
                    rec.digital_plane_of(n).is_some(),
                    "{n:?} is no normal of the set"
                );
            }
        }
        assert!(
            found > tried / 10 && found < tried,
            "{found} witnesses in {tried} tries"
        );
    }

    /// An offer the flushed points already refuse is refused without handing the
    /// pending ones to the exact recogniser, as the exact recogniser of all would.
    #[test]
    fn a_refused_offer_leaves_the_pending_points_pending() {
        let mut deferred = DeferredRecognizer::new(1, 1);
        let face = |ys: std::ops::Range<i64>| -> Vec<([i64; 3], u8)> {
            ys.flat_map(|y| (0..20).map(move |z| ([3, y, z], 0)))
                .collect()
        };
        assert!(deferred.extend_many(&face(0..20)).unwrap());
        // A rim surfel of each side cannot tilt both ways: refused, after the flush.
        assert!(deferred.extend_many(&[([3, 19, 5], 2)]).unwrap());
        assert!(!deferred.extend_many(&[([3, 0, 5], 3)]).unwrap());
        assert_eq!((deferred.flushed_len, deferred.pending.len()), (401, 0));
        assert!(deferred.extend_many(&face(20..30)).unwrap());
        assert_eq!(deferred.pending.len(), 200);
        // Two voxels of one column two apart: the flushed face alone refuses.
        let off = ([5, 10, 10], 0);
        assert!(!deferred.extend_many(&[off]).unwrap());
        assert_eq!((deferred.flushed_len, deferred.pending.len()), (401, 200));
        let mut all = SurfelPlaneRecognizer::new(1, 1);
        assert!(all.extend_many(&face(0..30)).unwrap());
        assert!(all.extend_many(&[([3, 19, 5], 2)]).unwrap());
        assert!(!all.is_extendable(off.0, off.1).unwrap());
        // An offer the flushed points accept but the pending ones do not still goes to
        // the exact recogniser of all (the pending points flushed first).
        let beyond = ([2, 25, 10], 0);
        let mut flushed = deferred.rec.clone();
        assert!(
            flushed.extend_many(&[beyond]).unwrap(),
            "the flushed points accept"
        );
        assert!(
            !all.is_extendable(beyond.0, beyond.1).unwrap(),
            "all of them refuse"
        );
        assert!(!deferred.extend_many(&[beyond]).unwrap());
        assert_eq!((deferred.flushed_len, deferred.pending.len()), (601, 0));
    }

    #[test]
    fn a_small_set_is_held_by_a_simple_normal_without_the_exact_recogniser() {
        // An edge strip of a staircase x + y = 5 (naive, normal (1, 1, 0)): surfels
        // facing +x and +y, held by (1, 1, 0) from its second point on.
        let strip: Vec<([i64; 3], u8)> = (0..6)
            .flat_map(|x| (0..4).map(move |z| ([x, 5 - x, z], if x % 2 == 0 { 0 } else { 2 })))
            .collect();
        let mut deferred = DeferredRecognizer::new(1, 1);
        let mut exact = SurfelPlaneRecognizer::new(1, 1);
        for p in &strip {
            assert_eq!(
                deferred.extend_many(&[*p]).unwrap(),
                exact.extend_many(&[*p]).unwrap()
            );
        }
        assert_eq!(
            (deferred.flushed_len, deferred.pending.len()),
            (0, strip.len())
        );
        assert_eq!(deferred.held_normal(), Some([1, 1, 0]));
        // A point off the strip's plane fits no small witness: the exact recogniser
        // decides, as it would have.
        let off = ([2, 2, 0], 0);
        assert_eq!(
            deferred.extend_many(&[off]).unwrap(),
            exact.extend_many(&[off]).unwrap()
        );
        assert_eq!(deferred.simplest_normal().unwrap(), exact.simplest_normal());
    }

    #[test]
    fn a_witness_that_does_not_hold_is_checked() {
        // More points than a small witness is looked for.
        let face: Vec<([i64; 3], u8)> = (0..100).map(|i| ([i / 10, i % 10, 2], 4)).collect();
        // (0, 1, 0) does not hold a face z = 2: built exactly instead.
        let rec = DeferredRecognizer::of_points(face.clone(), 1, 1, Some([0, 1, 0]))
            .unwrap()
            .unwrap();
        assert_eq!(rec.flushed_len, 100);
        let rec = DeferredRecognizer::of_points(face.clone(), 1, 1, Some([0, 0, 1]))
            .unwrap()
            .unwrap();
        assert_eq!((rec.flushed_len, rec.pending.len()), (0, 100));
        // Points that are no plane are refused whatever the witness.
        let mut bad = face;
        bad.push(([0, 0, 4], 4));
        assert!(DeferredRecognizer::of_points(bad, 1, 1, Some([0, 0, 1]))
            .unwrap()
            .is_none());
    }
}
