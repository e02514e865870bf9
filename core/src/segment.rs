//! Segmentation: `Surfels` -> digital-plane segments and one fitted plane each.
//!
//! 0. **Smoothed normals** (floating point, used for *ordering only*; plane membership is
//!    always decided by the exact [`SurfelPlaneRecognizer`](crate::plane::SurfelPlaneRecognizer)): starting from the surfel
//!    directions, each normal is replaced `SMOOTH_ITERS` times by the normalised sum of
//!    itself and its four neighbours. The *flatness* of a surfel is the mean agreement
//!    (cosine) of its smoothed normal with those of its 2-ring.
//! 1. **Best-first growth.** Seeds are taken flattest first (ties by index); in the first
//!    growth only seeds of flatness `>= SEED_FLATNESS`. A region grows from a priority
//!    queue: the frontier surfel whose smoothed normal agrees best with the region's mean
//!    smoothed normal first (ties first in, first out), so a face's interior is absorbed
//!    before its edges, whose surfels would tilt the preimage away from the true plane. In
//!    the first growth a region stops at surfels agreeing less than `GROW_AGREEMENT`; edge
//!    strips stay unlabelled for step 2. The frontier is offered in batches with
//!    `extend_many` (up to a quarter of the region), falling back to single extends for a
//!    batch that fails; a rejected surfel is not offered again to that region (its
//!    preimage only shrinks, it would be rejected again). On more than one thread the
//!    first growth grows faces in parallel: later seeds of other normals are grown
//!    speculatively and labelled in seed order if what they took is still free, so the
//!    result is the sequential one (see `grow_speculative`).
//! 2. **Reassignment** (`REASSIGN_PASSES` times, each followed by steps 3 and 4). Every
//!    segment with at least `CORE_MIN` surfels at bel distance `> CORE_DIST` (else `> 1`)
//!    from other segments is rebuilt from that core; the cores then compete, best first,
//!    for all other surfels (non-core surfels, small segments, unlabelled ones): first
//!    the surfels that *exit* the core's estimated half-space (inner voxel in, outer voxel
//!    out: for a solid digitised by voxel centres such a surfel is in the face's naive
//!    plane), then by agreement of the smoothed normal with the core's normal. A surfel
//!    nobody takes stays in its segment when that segment's new recogniser or (for a
//!    segment without a core) its rebuilt leftover accepts it; the rest are grown into
//!    new segments (step 1 without limits). Segments are then split into connected
//!    components.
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
//!
//! Every segment's recogniser is a [`DeferredRecognizer`]: offers that fit its held normal
//! (for a face of a CAD part, the face's normal once a few surfels are in) are answered
//! without the exact preimage, which is built only where an offer does not fit or the
//! preimage itself is asked for; its answers are the exact recogniser's, so the
//! segmentation is the same as with exact recognisers throughout.

use std::collections::{BTreeSet, VecDeque};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{mpsc, Mutex};

use rayon::prelude::*;

use crate::error::{CoreError, CoreResult};
use crate::plane::{rational_normal, DeferredRecognizer};
use crate::queue::BucketQueue;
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

/// Number of reassignment passes (step 4).
const REASSIGN_PASSES: usize = 2;

const NONE: u32 = u32::MAX;

struct State<'a> {
    surfels: &'a Surfels,
    points: Vec<([i64; 3], u8)>,
    num: u32,
    den: u32,
    labels: Vec<u32>,
    /// Recogniser of each segment (`None`: segment deleted).
    recs: Vec<Option<DeferredRecognizer>>,
    members: Vec<Vec<u32>>,
    /// Smoothed unit normal of each surfel (floating point, for ordering only).
    smooth: Vec<[f64; 3]>,
    /// Flatness of each surfel (see [`flatness`]; depends only on the smoothed normals).
    flat: Vec<f64>,
}

/// First growth: only seeds of at least this flatness, and regions take only surfels whose
/// smoothed normal agrees with theirs at least this much (cosines).
const SEED_FLATNESS: f64 = 0.97;
const GROW_AGREEMENT: f64 = 0.8;

/// Smoothing iterations of the per-surfel normal estimate.
const SMOOTH_ITERS: usize = 4;

/// Region growth offers up to `size / BATCH_FRACTION` (at most `MAX_BATCH`) frontier
/// surfels at once.
const BATCH_FRACTION: usize = 4;
const MAX_BATCH: usize = 1024;

/// Reassignment: the core of a segment is its surfels at bel distance `> CORE_DIST` from
/// every other segment (`> 1` when that leaves too few); a segment needs at least
/// `CORE_MIN` core surfels to compete.
const CORE_DIST: u32 = 2;
const CORE_MIN: usize = 8;

/// A segment keeps the simplest normal of its preimage when it is within this angle
/// (radians) of the least-squares normal of its surfels.
const SNAP_ANGLE: f64 = 0.5 * std::f64::consts::PI / 180.0;

/// The least-squares fit uses the surfels farther than `CORE_DIST` from the segment's
/// boundary when there are at least this many.
const FIT_CORE_MIN: usize = 64;

/// Otherwise its normal is the simplest one of the preimage within this angle of the
/// least-squares normal.
const NEAR_ANGLE: f64 = 0.05 * std::f64::consts::PI / 180.0;

/// How far past the next seed (in seed order) the speculative first growth looks for
/// seeds of other faces.
const SPECULATION_WINDOW: usize = 1 << 15;

/// Labels as region growth reads them: whether a surfel is still free.
trait FreeLabels: Sync {
    fn is_free(&self, s: u32) -> bool;
}

impl FreeLabels for [u32] {
    fn is_free(&self, s: u32) -> bool {
        self[s as usize] == NONE
    }
}

/// Labels that another thread sets while a region grows (see
/// [`grow_speculative`]: a label seen set stays set).
impl FreeLabels for [AtomicU32] {
    fn is_free(&self, s: u32) -> bool {
        self[s as usize].load(Ordering::Relaxed) == NONE
    }
}

/// A region grown by [`GrowInput::grow`], not yet labelled.
struct Region {
    rec: DeferredRecognizer,
    /// Accepted surfels, the seed first, in the order they were accepted.
    members: Vec<u32>,
    /// Every surfel taken from the frontier, accepted or refused (when recorded).
    popped: Vec<u32>,
}

/// Work buffers of region growth, kept from region to region (the frontier's 8 193
/// buckets and a mark per surfel cost too much to make for every region).
struct GrowScratch {
    /// Tag of the last region that queued each surfel.
    queued: Vec<u32>,
    frontier: BucketQueue<u32>,
    batch: Vec<u32>,
    pts: Vec<([i64; 3], u8)>,
    near: Vec<u32>,
    near_nrm: Vec<[f64; 3]>,
}

impl GrowScratch {
    fn new(n: usize) -> Self {
        GrowScratch {
            queued: vec![NONE; n],
            frontier: BucketQueue::new(AGREEMENT_KEYS),
            batch: Vec::new(),
            pts: Vec::new(),
            near: Vec::new(),
            near_nrm: Vec::new(),
        }
    }
}

/// Growth buffers for the threads of [`grow_speculative`], made when first needed.
struct ScratchPool {
    surfels: usize,
    spare: Mutex<Vec<GrowScratch>>,
}

impl ScratchPool {
    fn new(surfels: usize) -> Self {
        ScratchPool {
            surfels,
            spare: Mutex::new(Vec::new()),
        }
    }

    /// [`GrowInput::grow`] with spare buffers (made when none is spare).
    fn grow(
        &self,
        input: &GrowInput,
        labels: &[AtomicU32],
        seed: u32,
        tag: u32,
        record_popped: bool,
    ) -> CoreResult<Region> {
        let spare = self.spare.lock().expect("scratch pool").pop();
        let mut scratch = spare.unwrap_or_else(|| GrowScratch::new(self.surfels));
        let region = input.grow(labels, seed, tag, &mut scratch, record_popped);
        self.spare.lock().expect("scratch pool").push(scratch);
        region
    }
}

/// What region growth reads besides the labels (the fields of a [`State`]); frontier
/// keys above `stop` are never taken.
struct GrowInput<'a> {
    neighbours: &'a [[u32; 4]],
    smooth: &'a [[f64; 3]],
    points: &'a [([i64; 3], u8)],
    num: u32,
    den: u32,
    stop: u32,
}

impl GrowInput<'_> {
    /// Grow one region from `seed` over the free surfels of `labels` (only read), best
    /// first (see the module documentation); with `record_popped`, keep every surfel taken
    /// from the frontier in `popped`. `tag` must differ from every tag used before with
    /// `scratch`.
    fn grow<L: FreeLabels + ?Sized>(
        &self,
        labels: &L,
        seed: u32,
        tag: u32,
        scratch: &mut GrowScratch,
        record_popped: bool,
    ) -> CoreResult<Region> {
        let (nb, nrm, points) = (self.neighbours, self.smooth, self.points);
        let GrowScratch {
            queued,
            frontier,
            batch,
            pts,
            near,
            near_nrm,
        } = scratch;
        let mut rec = DeferredRecognizer::new(self.num, self.den);
        if !rec.extend_many(&[points[seed as usize]])? {
            return Err(CoreError::Internal("a single surfel is not a plane".into()));
        }
        // Surfels queued by this region (its members among them: each was queued first).
        queued[seed as usize] = tag;
        frontier.clear();
        let mut members: Vec<u32> = Vec::new();
        let mut popped: Vec<u32> = Vec::new();
        let mut sum = [0.0f64; 3];
        // Take the surfels `ts` in order, each queueing its free neighbours by agreement
        // with the region's normal sum as it stands after that surfel: the neighbour lists
        // and normals of the whole run are read first (independent loads, so they overlap
        // instead of one cache miss after another), then used in the same order as one
        // surfel at a time.
        let mut accept = |ts: &[u32], members: &mut Vec<u32>, frontier: &mut BucketQueue<u32>| {
            near.clear();
            near.extend(ts.iter().flat_map(|&t| nb[t as usize]));
            near_nrm.clear();
            near_nrm.extend(near.iter().map(|&u| nrm[u as usize]));
            for (i, &t) in ts.iter().enumerate() {
                members.push(t);
                for a in 0..3 {
                    sum[a] += nrm[t as usize][a];
                }
                let len = dot3(&sum, &sum).sqrt().max(1e-300);
                for k in 4 * i..4 * i + 4 {
                    let u = near[k];
                    if labels.is_free(u) && queued[u as usize] != tag {
                        queued[u as usize] = tag;
                        frontier.push(bucket(dot3(&near_nrm[k], &sum) / len), u);
                    }
                }
            }
            members.len()
        };
        let mut size_now = accept(&[seed], &mut members, frontier);
        let mut want = 1usize;
        loop {
            batch.clear();
            while batch.len() < want {
                match frontier.min_key() {
                    Some(key) if key <= self.stop => {
                        batch.push(frontier.pop().expect("occupied").1);
                    }
                    _ => break,
                }
            }
            if batch.is_empty() {
                break;
            }
            if record_popped {
                popped.extend_from_slice(batch);
            }
            let cap = (size_now / BATCH_FRACTION).clamp(1, MAX_BATCH);
            if batch.len() > 1 {
                pts.clear();
                pts.extend(batch.iter().map(|&t| points[t as usize]));
                if rec.extend_many(pts)? {
                    size_now = accept(batch, &mut members, frontier);
                    want = (2 * want).min(cap);
                    continue;
                }
                want = (want / 4).max(1);
            }
            // Singles, in priority order (a failed batch, or a batch of one).
            for &t in batch.iter() {
                if rec.extend_many(&[points[t as usize]])? {
                    size_now = accept(&[t], &mut members, frontier);
                    if batch.len() == 1 {
                        want = (2 * want).min(cap);
                    }
                }
            }
        }
        Ok(Region {
            rec,
            members,
            popped,
        })
    }
}

/// Book-keeping of [`grow_speculative`] on the labelling thread.
struct Speculation<'a> {
    order: &'a [u32],
    smooth: &'a [[f64; 3]],
    free: FreeSeeds,
    /// Speculative regions grown and not yet labelled or dropped.
    waiting: Vec<Option<Region>>,
    /// Index into `waiting` of the region seeded at each surfel, and of the region
    /// that accepted it (a surfel another face will likely take is no seed to try).
    waiting_at: Vec<u32>,
    taken_by: Vec<u32>,
    /// Seeds being grown by other threads.
    in_flight: Vec<u32>,
    /// Next growth tag (see [`GrowInput::grow`]).
    tag: u32,
}

impl<'a> Speculation<'a> {
    fn new(n: usize, order: &'a [u32], smooth: &'a [[f64; 3]]) -> Self {
        Speculation {
            order,
            smooth,
            free: FreeSeeds::new(order.len()),
            waiting: Vec::new(),
            waiting_at: vec![NONE; n],
            taken_by: vec![NONE; n],
            in_flight: Vec::new(),
            tag: 0,
        }
    }

    fn new_tag(&mut self) -> u32 {
        self.tag += 1;
        self.tag
    }

    /// The first seed in order that is still free.
    fn next_seed(&mut self, is_free: impl Fn(u32) -> bool) -> Option<u32> {
        let order = self.order;
        let pos = self.free.next(0, |k| is_free(order[k]));
        order.get(pos).copied()
    }

    /// A speculative region has been grown from `seed` (a failed one is not kept: the
    /// sequential growth may never grow it, and grows it again, failing there, if it
    /// does).
    fn arrived(&mut self, seed: u32, region: CoreResult<Region>) {
        self.in_flight.retain(|&s| s != seed);
        if let Ok(region) = region {
            let w = self.waiting.len() as u32;
            self.waiting_at[seed as usize] = w;
            for &t in &region.members {
                self.taken_by[t as usize] = w;
            }
            self.waiting.push(Some(region));
        }
    }

    /// The waiting region seeded at `seed`, if any, no longer waiting.
    fn take_waiting(&mut self, seed: u32) -> Option<Region> {
        let w = std::mem::replace(&mut self.waiting_at[seed as usize], NONE);
        (w != NONE).then(|| self.waiting[w as usize].take().expect("waiting region"))
    }

    /// A free seed after `next` in order, not grown or being grown, outside the waiting
    /// regions, whose smoothed normal differs from those of `next` and of the seeds
    /// being grown.
    fn pick(&mut self, next: u32, is_free: impl Fn(u32) -> bool) -> Option<u32> {
        let order = self.order;
        let nrm = self.smooth;
        let start = self.free.next(0, |k| is_free(order[k]));
        let end = order.len().min(start + 1 + SPECULATION_WINDOW);
        let mut k = self.free.next(start + 1, |k| is_free(order[k]));
        while k < end {
            let s = order[k];
            k = self.free.next(k + 1, |k| is_free(order[k]));
            let t = self.taken_by[s as usize];
            let claimed = t != NONE && self.waiting[t as usize].is_some();
            if claimed || self.waiting_at[s as usize] != NONE {
                continue;
            }
            let differs = |p: &u32| dot3(&nrm[s as usize], &nrm[*p as usize]) < GROW_AGREEMENT;
            if differs(&next) && self.in_flight.iter().all(differs) {
                return Some(s);
            }
        }
        None
    }
}

/// The next result of a speculative growth, helping the thread pool meanwhile when
/// this thread is one of its workers (so that waiting cannot hold up the very task
/// waited for).
fn wait_for<T>(receiver: &mpsc::Receiver<T>) -> T {
    loop {
        match receiver.recv_timeout(std::time::Duration::from_micros(200)) {
            Ok(item) => return item,
            Err(mpsc::RecvTimeoutError::Timeout) => {
                rayon::yield_now();
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                unreachable!("a sender is kept by the caller")
            }
        }
    }
}

/// The positions of a seed order whose seeds are still free, found by skipping runs of
/// labelled ones (a union-find "next" structure with path halving: labels are only ever
/// set, so a position found labelled is skipped for good).
struct FreeSeeds {
    /// `jump[k] == k` for a position not yet found labelled, else a later position.
    jump: Vec<u32>,
}

impl FreeSeeds {
    fn new(len: usize) -> Self {
        FreeSeeds {
            jump: (0..=len as u32).collect(),
        }
    }

    /// The first position `>= k` whose seed `is_free`, or the order's length.
    fn next(&mut self, mut k: usize, is_free: impl Fn(usize) -> bool) -> usize {
        let end = self.jump.len() - 1;
        loop {
            while self.jump[k] as usize != k {
                let up = self.jump[self.jump[k] as usize];
                self.jump[k] = up;
                k = up as usize;
            }
            if k == end || is_free(k) {
                return k;
            }
            self.jump[k] = k as u32 + 1;
            k += 1;
        }
    }
}

/// The regions of the free seeds of `order`, grown one after another, each labelled
/// with a new segment (appended to `recs`).
fn grow_sequential(
    input: &GrowInput,
    order: &[u32],
    labels: &mut [u32],
    recs: &mut Vec<Option<DeferredRecognizer>>,
) -> CoreResult<()> {
    let mut scratch = GrowScratch::new(labels.len());
    for (tag, &seed) in order.iter().enumerate() {
        if labels[seed as usize] == NONE {
            let region = input.grow(&*labels, seed, tag as u32, &mut scratch, false)?;
            let r = recs.len() as u32;
            for &t in &region.members {
                labels[t as usize] = r;
            }
            recs.push(Some(region.rec));
        }
    }
    Ok(())
}

/// [`grow_sequential`] with faces grown in parallel and labelled in seed order: the same
/// segmentation as growing one region after another.
///
/// This thread labels the regions in seed order, growing the next seed itself when no
/// other thread has it. The other threads grow later seeds whose smoothed normals differ
/// from those of the seeds being grown (likely other faces), each against the labels as
/// it finds them. Such a speculative region is exactly the region the sequential growth
/// makes from its seed if none of the surfels it took from its frontier (accepted or
/// refused) is labelled when the order reaches that seed: a surfel labelled meanwhile
/// would not have been queued at all, and the frontier pops everything else in the same
/// order (first in, first out among equal keys). If one is, the region is dropped and
/// grown again.
///
/// Returns how many speculative regions were dropped.
fn grow_speculative(
    input: &GrowInput,
    order: &[u32],
    labels: &mut [u32],
    recs: &mut Vec<Option<DeferredRecognizer>>,
) -> CoreResult<usize> {
    let n = labels.len();
    let shared: Vec<AtomicU32> = labels.iter().map(|&l| AtomicU32::new(l)).collect();
    let first_label = recs.len() as u32;
    let helpers = rayon::current_num_threads() - 1;
    let pool = ScratchPool::new(n);
    let pool = &pool;
    let (sender, receiver) = mpsc::channel::<(u32, CoreResult<Region>)>();
    let mut spec = Speculation::new(n, order, input.smooth);
    let mut grown: Vec<DeferredRecognizer> = Vec::new();
    let mut dropped = 0usize;
    let done = rayon::in_place_scope(|scope| -> CoreResult<()> {
        let labels = &shared[..];
        let is_free = |s: u32| labels.is_free(s);
        let commit = |region: Region, grown: &mut Vec<DeferredRecognizer>| {
            let r = first_label + grown.len() as u32;
            for &t in &region.members {
                labels[t as usize].store(r, Ordering::Relaxed);
            }
            grown.push(region.rec);
        };
        loop {
            while let Ok((seed, region)) = receiver.try_recv() {
                spec.arrived(seed, region);
            }
            let Some(seed) = spec.next_seed(is_free) else {
                break;
            };
            if let Some(region) = spec.take_waiting(seed) {
                if region.popped.iter().all(|&u| is_free(u)) {
                    commit(region, &mut grown);
                    continue;
                }
                dropped += 1;
            }
            let busy = spec.in_flight.contains(&seed);
            while spec.in_flight.len() < helpers {
                let Some(s) = spec.pick(seed, is_free) else {
                    break;
                };
                spec.in_flight.push(s);
                let sender = sender.clone();
                let tag = spec.new_tag();
                scope.spawn(move |_| {
                    let region = pool.grow(input, labels, s, tag, true);
                    // The receiver outlives the scope: sending cannot fail.
                    let _ = sender.send((s, region));
                });
            }
            if !busy {
                commit(
                    pool.grow(input, labels, seed, spec.new_tag(), false)?,
                    &mut grown,
                );
            } else if let Some(s) = spec.pick(seed, is_free) {
                // The next seed is being grown elsewhere: grow a later one meanwhile.
                let region = pool.grow(input, labels, s, spec.new_tag(), true);
                spec.arrived(s, region);
            } else {
                let (s, region) = wait_for(&receiver);
                spec.arrived(s, region);
            }
        }
        Ok(())
    });
    done?;
    for (label, atomic) in labels.iter_mut().zip(shared) {
        *label = atomic.into_inner();
    }
    recs.extend(grown.into_iter().map(Some));
    Ok(dropped)
}

/// Integer normal of a core, its unit vector, and the estimated half-space `N . v <= c`.
type CorePlane = ([i64; 3], [f64; 3], f64);

fn dot3(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Agreement buckets per unit of `1 - cos`.
const BUCKETS_PER_UNIT: u32 = 4096;

/// Priority bucket of an agreement cosine (smaller is better).
fn bucket(cos: f64) -> u32 {
    ((1.0 - cos).clamp(0.0, 2.0) * BUCKETS_PER_UNIT as f64) as u32
}

/// Number of agreement buckets (`bucket(-1) + 1`).
const AGREEMENT_KEYS: usize = 2 * BUCKETS_PER_UNIT as usize + 1;

/// Smoothed normals: starting from the surfel directions, `SMOOTH_ITERS` times replace
/// each normal by the normalised sum of itself and its four neighbours.
fn smoothed_normals(surfels: &Surfels) -> Vec<[f64; 3]> {
    let nb = &surfels.neighbours;
    let mut cur: Vec<[f64; 3]> = surfels
        .dir
        .iter()
        .map(|&d| DIRECTIONS[d as usize].map(|c| c as f64))
        .collect();
    let mut next = cur.clone();
    for _ in 0..SMOOTH_ITERS {
        per_chunk(&mut next, |s, out| {
            let mut m = cur[s];
            for &t in &nb[s] {
                let v = &cur[t as usize];
                for a in 0..3 {
                    m[a] += v[a];
                }
            }
            let len = dot3(&m, &m).sqrt();
            *out = if len > 1e-9 {
                m.map(|c| c / len)
            } else {
                cur[s]
            };
        });
        std::mem::swap(&mut cur, &mut next);
    }
    cur
}

/// Surfels a parallel task handles in [`per_chunk`].
const CHUNK: usize = 4096;

/// `each(s, &mut out[s])` for every `s`, in parallel over chunks of [`CHUNK`] (a plain loop
/// per chunk: a per-item parallel iterator costs more than the work of these passes).
fn per_chunk<T: Send>(out: &mut [T], each: impl Fn(usize, &mut T) + Sync) {
    out.par_chunks_mut(CHUNK)
        .enumerate()
        .for_each(|(c, chunk)| {
            for (i, o) in chunk.iter_mut().enumerate() {
                each(c * CHUNK + i, o);
            }
        });
}

/// Flatness of every surfel: the mean agreement (cosine) of its smoothed normal with those
/// of its 2-ring, summed in increasing surfel index.
fn flatness(surfels: &Surfels, nrm: &[[f64; 3]]) -> Vec<f64> {
    let nb = &surfels.neighbours;
    let mut flat = vec![0.0; nb.len()];
    per_chunk(&mut flat, |s, out| {
        // The 2-ring without `s` (with repeats) on the stack, sorted: the summation order.
        let mut ring = [0u32; RING_MAX];
        let mut len = 0;
        for &a in &nb[s] {
            for t in std::iter::once(a).chain(nb[a as usize]) {
                ring[len] = t;
                len += usize::from(t as usize != s);
            }
        }
        // A surfel's four neighbours are distinct and each lists it once, so the ring
        // holds 16 values, which a sorting network orders without the branches an
        // insertion sort mispredicts (the general sort only guards a malformed graph).
        if len == RING_NETWORK {
            sort_network(&mut ring);
        } else {
            ring[..len].sort_unstable();
        }
        let (mut sum, mut cnt, mut prev) = (0.0, 0usize, NONE);
        for &t in &ring[..len] {
            if t != prev {
                sum += dot3(&nrm[s], &nrm[t as usize]);
                cnt += 1;
            }
            prev = t;
        }
        *out = sum / cnt.max(1) as f64;
    });
    flat
}

/// Room for a 2-ring: four neighbours and their four neighbours each.
const RING_MAX: usize = 20;

/// Length of the 2-ring without the surfel itself on a surface, sorted by [`sort_network`].
const RING_NETWORK: usize = 16;

/// Sort the first [`RING_NETWORK`] values of `v`: Batcher's odd-even merge sort (63
/// comparators, one row per merge stage), written out so that the values stay in
/// registers.
#[rustfmt::skip]
fn sort_network(v: &mut [u32; RING_MAX]) {
    macro_rules! network {
        ($(($a:literal, $b:literal)),* $(,)?) => {
            $(
                let (x, y) = (v[$a], v[$b]);
                v[$a] = x.min(y);
                v[$b] = x.max(y);
            )*
        };
    }
    network!(
        (0, 1), (2, 3), (4, 5), (6, 7), (8, 9), (10, 11), (12, 13), (14, 15),
        (0, 2), (1, 3), (4, 6), (5, 7), (8, 10), (9, 11), (12, 14), (13, 15),
        (1, 2), (5, 6), (9, 10), (13, 14),
        (0, 4), (1, 5), (2, 6), (3, 7), (8, 12), (9, 13), (10, 14), (11, 15),
        (2, 4), (3, 5), (10, 12), (11, 13),
        (1, 2), (3, 4), (5, 6), (9, 10), (11, 12), (13, 14),
        (0, 8), (1, 9), (2, 10), (3, 11), (4, 12), (5, 13), (6, 14), (7, 15),
        (4, 8), (5, 9), (6, 10), (7, 11),
        (2, 4), (3, 5), (6, 8), (7, 9), (10, 12), (11, 13),
        (1, 2), (3, 4), (5, 6), (7, 8), (9, 10), (11, 12), (13, 14),
    );
}

/// Buckets of the counting sort in [`order_by_flatness`] per unit of `1 - flatness`.
const FLAT_BUCKETS: f64 = 16384.0;

/// `seeds` (in increasing index) sorted by decreasing `flat`, ties by index: a counting
/// sort on `1 - flat` (monotone, so buckets never invert the order), then a stable sort
/// of each bucket (already in index order; mostly equal values on a CAD part's faces).
fn order_by_flatness(seeds: Vec<u32>, flat: &[f64]) -> Vec<u32> {
    let bucket = |s: u32| ((1.0 - flat[s as usize]).clamp(0.0, 2.0) * FLAT_BUCKETS) as usize;
    let mut start = vec![0usize; 2 * FLAT_BUCKETS as usize + 2];
    for &s in &seeds {
        start[bucket(s) + 1] += 1;
    }
    for b in 1..start.len() {
        start[b] += start[b - 1];
    }
    let mut order = vec![0u32; seeds.len()];
    let mut next = start.clone();
    for &s in &seeds {
        let b = bucket(s);
        order[next[b]] = s;
        next[b] += 1;
    }
    for w in start.windows(2) {
        if w[1] - w[0] > 1 {
            order[w[0]..w[1]].sort_by(|&a, &b| flat[b as usize].total_cmp(&flat[a as usize]));
        }
    }
    order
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
    segment_timed(surfels, num, den, &mut |_| {})
}

/// [`segment_planes`] after its input checks, calling `lap(phase)` at the end of each
/// phase (for timing them).
fn segment_timed(
    surfels: &Surfels,
    num: u32,
    den: u32,
    lap: &mut dyn FnMut(&'static str),
) -> CoreResult<Segmentation> {
    let mut st = State::new(surfels, num, den, lap);
    st.grow(true, true)?;
    lap("grow1");
    st.grow(false, true)?;
    lap("grow2");
    for _ in 0..REASSIGN_PASSES {
        st.reassign()?;
        lap("reassign");
        st.absorb_small()?;
        lap("absorb");
        st.merge()?;
        lap("merge");
    }
    let out = st.finish();
    lap("finish");
    out
}

impl<'a> State<'a> {
    /// Nothing labelled yet; the smoothed normals and flatness computed (`lap` after each).
    fn new(surfels: &'a Surfels, num: u32, den: u32, lap: &mut dyn FnMut(&'static str)) -> Self {
        let n = surfels.len();
        let points = (0..n)
            .map(|s| (surfels.voxel[s].map(|c| c as i64), surfels.dir[s]))
            .collect();
        let smooth = smoothed_normals(surfels);
        lap("smooth");
        let flat = flatness(surfels, &smooth);
        lap("flatness");
        State {
            surfels,
            points,
            num,
            den,
            labels: vec![NONE; n],
            recs: Vec::new(),
            members: Vec::new(),
            smooth,
            flat,
        }
    }

    fn new_rec(&self) -> DeferredRecognizer {
        DeferredRecognizer::new(self.num, self.den)
    }

    fn seg_points(&self, seg: u32) -> Vec<([i64; 3], u8)> {
        self.members[seg as usize]
            .iter()
            .map(|&s| self.points[s as usize])
            .collect()
    }

    /// A recogniser for the members of `seg` (they must form one digital plane), without
    /// the exact preimage when `witness` holds them (a normal held by a recogniser of a
    /// superset, see [`DeferredRecognizer::held_normal`]).
    fn rebuild(&self, seg: u32, witness: Option<[i64; 3]>) -> CoreResult<DeferredRecognizer> {
        DeferredRecognizer::of_points(self.seg_points(seg), self.num, self.den, witness)?
            .ok_or_else(|| {
                CoreError::Internal(format!("segment {seg} is no longer a digital plane"))
            })
    }

    fn rebuild_members(&mut self) {
        self.members = vec![Vec::new(); self.recs.len()];
        for (s, &l) in self.labels.iter().enumerate() {
            if l != NONE {
                self.members[l as usize].push(s as u32);
            }
        }
    }

    /// Seed order of the unlabelled surfels of flatness at least `min_flat`: flattest
    /// first, ties by index.
    fn seed_order(&self, min_flat: f64) -> Vec<u32> {
        let labels = &self.labels;
        let seeds: Vec<u32> = (0..labels.len() as u32)
            .filter(|&s| labels[s as usize] == NONE && self.flat[s as usize] >= min_flat)
            .collect();
        order_by_flatness(seeds, &self.flat)
    }

    /// Step 1: seeded best-first region growth of the unlabelled surfels (see the module
    /// documentation). New segments are appended, numbered in seed order. Returns how many
    /// speculative regions were dropped (see [`grow_speculative`]; 0 when the regions
    /// grow one after another).
    fn grow(&mut self, flat_seeds: bool, limited: bool) -> CoreResult<usize> {
        let order = self.seed_order(if flat_seeds {
            SEED_FLATNESS
        } else {
            f64::NEG_INFINITY
        });
        let input = GrowInput {
            neighbours: &self.surfels.neighbours,
            smooth: &self.smooth,
            points: &self.points,
            num: self.num,
            den: self.den,
            stop: if limited {
                bucket(GROW_AGREEMENT)
            } else {
                u32::MAX
            },
        };
        // The first growth makes the faces, thousands of surfels each: worth growing in
        // parallel. The later growths make many small regions along the edges.
        let dropped = if flat_seeds && rayon::current_num_threads() > 1 {
            grow_speculative(&input, &order, &mut self.labels, &mut self.recs)?
        } else {
            grow_sequential(&input, &order, &mut self.labels, &mut self.recs)?;
            0
        };
        self.rebuild_members();
        Ok(dropped)
    }

    /// The recogniser of the core of segment `g` and its [`CorePlane`].
    fn core_plane(&self, g: usize, core: &[u32]) -> CoreResult<(DeferredRecognizer, CorePlane)> {
        let pts: Vec<([i64; 3], u8)> = core.iter().map(|&s| self.points[s as usize]).collect();
        // The segment's held normal holds all its members, so its core too.
        let witness = self.recs[g].as_ref().and_then(|r| r.held_normal());
        let mut rec =
            DeferredRecognizer::of_points(pts, self.num, self.den, witness)?.ok_or_else(|| {
                CoreError::Internal(format!("core of segment {g} is not a digital plane"))
            })?;
        let nn = rec
            .simplest_normal()?
            .ok_or_else(|| CoreError::Internal(format!("core of {g} has no normal")))?;
        let top = core
            .iter()
            .map(|&s| &self.points[s as usize])
            .map(|(p, _)| (0..3).map(|a| nn[a] as f64 * p[a] as f64).sum::<f64>())
            .fold(f64::NEG_INFINITY, f64::max);
        let nf = nn.map(|c| c as f64);
        let len = dot3(&nf, &nf).sqrt();
        Ok((rec, (nn, nf.map(|c| c / len), top + 0.5)))
    }

    /// Bel distance of each surfel to the nearest surfel of another segment (0 on a
    /// segment's boundary) up to `CORE_DIST`, `u32::MAX` beyond (and for a segment that
    /// is the whole surface): the callers only compare it with `CORE_DIST` and less, so
    /// the search stops there instead of crossing every face.
    fn boundary_distance(&self) -> Vec<u32> {
        let n = self.labels.len();
        let nb = &self.surfels.neighbours;
        let labels = &self.labels;
        let mut dist = vec![u32::MAX; n];
        let mut queue = VecDeque::new();
        for s in 0..n {
            if nb[s].iter().any(|&t| labels[t as usize] != labels[s]) {
                dist[s] = 0;
                queue.push_back(s as u32);
            }
        }
        while let Some(s) = queue.pop_front() {
            if dist[s as usize] >= CORE_DIST {
                continue;
            }
            for &t in &nb[s as usize] {
                if labels[t as usize] == labels[s as usize] && dist[t as usize] == u32::MAX {
                    dist[t as usize] = dist[s as usize] + 1;
                    queue.push_back(t);
                }
            }
        }
        dist
    }

    /// Reassignment: rebuild every segment with a large enough core from that core, then
    /// let the cores compete for all other surfels, best first: a surfel whose outer voxel
    /// leaves the core's estimated half-space while its inner voxel is in it comes first,
    /// then by agreement of its smoothed normal with the core's normal. Surfels nobody
    /// takes stay in their segment when it accepts them, else they are grown into new
    /// segments. Every segment is finally split into connected components.
    fn reassign(&mut self) -> CoreResult<()> {
        let n = self.labels.len();
        let nb = &self.surfels.neighbours;
        let dist = self.boundary_distance();
        let nseg = self.recs.len();
        let mut new_labels = vec![NONE; n];
        let mut core_rec: Vec<Option<DeferredRecognizer>> = vec![None; nseg];
        // Per competing segment: integer normal, its unit vector, and the estimated
        // half-space `N . v <= c` of the inner voxels (`c` half a unit above the top).
        let mut planes: Vec<Option<CorePlane>> = vec![None; nseg];
        let mut cores: Vec<(usize, Vec<u32>)> = Vec::new();
        for g in 0..nseg {
            if self.recs[g].is_none() {
                continue;
            }
            let members = &self.members[g];
            let mut core = Vec::new();
            for d in [CORE_DIST, 1] {
                core = members
                    .iter()
                    .copied()
                    .filter(|&s| dist[s as usize] >= d)
                    .collect();
                if core.len() >= CORE_MIN {
                    break;
                }
            }
            if core.len() >= CORE_MIN {
                cores.push((g, core));
            }
        }
        // The cores' recognisers and planes are independent: build them in parallel,
        // largest first (a face's core takes up to half of the time alone).
        cores.sort_by_key(|(g, core)| (std::cmp::Reverse(core.len()), *g));
        let built: Vec<CoreResult<(DeferredRecognizer, CorePlane)>> = cores
            .par_iter()
            .with_max_len(1)
            .map(|(g, core)| self.core_plane(*g, core))
            .collect();
        for ((g, core), b) in cores.iter().zip(built) {
            let (rec, plane) = b?;
            planes[*g] = Some(plane);
            for &s in core {
                new_labels[s as usize] = *g as u32;
            }
            core_rec[*g] = Some(rec);
        }
        let points = &self.points;
        let nrm = &self.smooth;
        // Offers keyed by (class, agreement bucket), smallest first, first in first out
        // among equal keys; an entry is (sequence, surfel, segment).
        type Entry = (u64, u32, u32);
        let key = |t: u32, g: u32| -> u32 {
            let (nn, unit, c) = planes[g as usize].expect("competing segment");
            let (p, d) = points[t as usize];
            let e = DIRECTIONS[d as usize];
            let nd = (0..3).map(|a| nn[a] * e[a]).sum::<i64>() as f64;
            let f = (0..3).map(|a| nn[a] as f64 * p[a] as f64).sum::<f64>();
            // Inner voxel inside (f <= c), outer voxel outside (f + nd > c).
            let exits = nd > 0.0 && f <= c && f + nd > c;
            u32::from(!exits) * AGREEMENT_KEYS as u32 + bucket(dot3(&nrm[t as usize], &unit))
        };
        let class = |key: u32| key / AGREEMENT_KEYS as u32;
        // Segments `t` was offered to: only by its (at most four) neighbours' segments.
        let mut offered: Vec<[u32; 4]> = vec![[NONE; 4]; n];
        let mut queue: BucketQueue<Entry> = BucketQueue::new(2 * AGREEMENT_KEYS);
        let mut seq = 0u64;
        // Offer `t` to `g` unless it was already; returns the slot written.
        let offer = |t: u32,
                     g: u32,
                     queue: &mut BucketQueue<Entry>,
                     offered: &mut Vec<[u32; 4]>,
                     seq: &mut u64|
         -> Option<usize> {
            let slots = &mut offered[t as usize];
            if slots.contains(&g) {
                return None;
            }
            let free = slots
                .iter()
                .position(|&x| x == NONE)
                .expect("four neighbours");
            slots[free] = g;
            queue.push(key(t, g), (*seq, t, g));
            *seq += 1;
            Some(free)
        };
        for s in 0..n as u32 {
            let g = new_labels[s as usize];
            // A core surfel farther than `CORE_DIST` from its segment's border has only
            // core neighbours (theirs is at least `CORE_DIST`): nothing to offer.
            if g == NONE || dist[s as usize] == u32::MAX {
                continue;
            }
            for &t in &nb[s as usize] {
                if new_labels[t as usize] == NONE {
                    offer(t, g, &mut queue, &mut offered, &mut seq);
                }
            }
        }
        // Best first, one surfel at a time. Sped up by speculation: a run of consecutive
        // offers (in queue order, after the first all of class "exits") to one segment is
        // taken as if each were accepted, then offered to its recogniser at once; the
        // union being a plane, every prefix is, so one by one each would have been
        // accepted, with exactly these pops and pushes. Otherwise the run is undone and
        // taken one by one. Runs double after a success (up to `MAX_BATCH`) and restart
        // from single offers after a failure.
        let mut run = 1usize;
        let mut popped: Vec<(u32, Entry)> = Vec::new();
        let mut taken: Vec<u32> = Vec::new();
        let mut slots: Vec<(u32, usize)> = Vec::new();
        let mut pts: Vec<([i64; 3], u8)> = Vec::new();
        // Sequence numbers of the entries pushed by undone runs.
        let mut dead: Vec<bool> = Vec::new();
        let is_dead = |dead: &[bool], q: u64| dead.get(q as usize).copied().unwrap_or(false);
        loop {
            if run == 1 {
                let Some((_, (q, t, g))) = queue.pop() else {
                    break;
                };
                if new_labels[t as usize] != NONE || is_dead(&dead, q) {
                    continue;
                }
                let rec = core_rec[g as usize].as_mut().expect("competing segment");
                if rec.extend_many(&[points[t as usize]])? {
                    new_labels[t as usize] = g;
                    for &u in &nb[t as usize] {
                        if new_labels[u as usize] == NONE {
                            offer(u, g, &mut queue, &mut offered, &mut seq);
                        }
                    }
                    run = 2;
                }
                continue;
            }
            let seq0 = seq;
            popped.clear();
            taken.clear();
            slots.clear();
            let mut seg = NONE;
            while taken.len() < run {
                let Some((k, &e)) = queue.peek() else {
                    break;
                };
                let (q, t, g) = e;
                if is_dead(&dead, q) {
                    queue.pop();
                    continue;
                }
                if new_labels[t as usize] == NONE {
                    if seg == NONE {
                        seg = g;
                    } else if g != seg || class(k) != 0 {
                        break;
                    }
                }
                queue.pop();
                popped.push((k, e));
                if new_labels[t as usize] != NONE {
                    continue;
                }
                new_labels[t as usize] = g;
                taken.push(t);
                for &u in &nb[t as usize] {
                    if new_labels[u as usize] == NONE {
                        if let Some(k) = offer(u, g, &mut queue, &mut offered, &mut seq) {
                            slots.push((u, k));
                        }
                    }
                }
            }
            if taken.is_empty() {
                break;
            }
            pts.clear();
            pts.extend(taken.iter().map(|&t| points[t as usize]));
            let rec = core_rec[seg as usize].as_mut().expect("competing segment");
            if rec.extend_many(&pts)? {
                run = (2 * run).min(MAX_BATCH);
                continue;
            }
            // Undo the run: labels, offers (in reverse), pushes and pops.
            for &t in &taken {
                new_labels[t as usize] = NONE;
            }
            for &(u, k) in slots.iter().rev() {
                offered[u as usize][k] = NONE;
            }
            // The run's pushes are dropped when popped (later pushes keep the order of
            // their sequence numbers); its pops of older entries are put back in front of
            // their keys, in reverse, which restores the order they had.
            dead.resize(seq as usize, false);
            dead[seq0 as usize..].fill(true);
            for &(k, e) in popped.iter().rev().filter(|(_, e)| e.0 < seq0) {
                queue.push_front(k, e);
            }
            run = 1;
        }
        // Leftovers: a segment without a core keeps what nobody took; another segment
        // keeps a leftover of its own when it accepts it.
        let mut keeps = vec![false; nseg];
        for s in 0..n {
            if new_labels[s] != NONE {
                continue;
            }
            let g = self.labels[s] as usize;
            if g == NONE as usize {
                continue;
            }
            match core_rec[g].as_mut() {
                None => {
                    new_labels[s] = g as u32;
                    keeps[g] = true;
                }
                Some(rec) => {
                    if rec.extend_many(&[points[s]])? {
                        new_labels[s] = g as u32;
                    }
                }
            }
        }
        for g in 0..nseg {
            self.recs[g] = match core_rec[g].take() {
                Some(rec) => Some(rec),
                None if keeps[g] => Some(self.new_rec()), // rebuilt below
                None => None,
            };
        }
        self.labels = new_labels;
        self.grow(false, false)?;
        let root = self.component_roots();
        let mut slot = vec![NONE; n];
        let mut todo = Vec::new();
        for g in 0..self.recs.len() as u32 {
            if self.recs[g as usize].is_some() {
                self.split(g, &root, &mut slot, &mut todo);
            }
        }
        // The rebuilds are independent: run them in parallel.
        let built: Vec<CoreResult<DeferredRecognizer>> = todo
            .par_iter()
            .map(|&(l, witness)| self.rebuild(l, witness))
            .collect();
        for (&(l, _), rec) in todo.iter().zip(built) {
            self.recs[l as usize] = Some(rec?);
        }
        Ok(())
    }

    /// The connected components of the segments: for every surfel the smallest surfel
    /// joined to it through neighbours of its label (a union-find in one pass over the
    /// adjacency in index order, which reads it sequentially where a search from each
    /// component would jump across the surface).
    fn component_roots(&self) -> Vec<u32> {
        let nb = &self.surfels.neighbours;
        let labels = &self.labels;
        let mut parent: Vec<u32> = (0..labels.len() as u32).collect();
        fn find(parent: &mut [u32], mut x: u32) -> u32 {
            while parent[x as usize] != x {
                let up = parent[parent[x as usize] as usize];
                parent[x as usize] = up;
                x = up;
            }
            x
        }
        for s in 0..labels.len() as u32 {
            let l = labels[s as usize];
            if l == NONE {
                continue;
            }
            // The root of `s`'s component so far (`s` itself until it is joined: no
            // earlier surfel points to it, so joining it needs no search).
            let mut root = s;
            for &t in &nb[s as usize] {
                if t < s && labels[t as usize] == l {
                    let a = find(&mut parent, t);
                    if a != root {
                        // The smaller index becomes the root, so `parent[x] <= x`
                        // throughout.
                        let (lo, hi) = (a.min(root), a.max(root));
                        parent[hi as usize] = lo;
                        root = lo;
                    }
                }
            }
        }
        // In index order every parent is already a root once its own parent is.
        for s in 0..parent.len() {
            parent[s] = parent[parent[s] as usize];
        }
        parent
    }

    /// Give each connected component of `seg` but the first (the one of the smallest
    /// surfel) a new label; push every label to rebuild onto `todo` (a segment without
    /// members is deleted; a connected one whose recogniser holds as many voxels as it has
    /// surfels keeps that recogniser: in `reassign` a recogniser holds exactly the surfels
    /// it accepted, all labelled with its segment). `root` is [`Self::component_roots`];
    /// `slot` is all `NONE` on entry and on exit.
    fn split(
        &mut self,
        seg: u32,
        root: &[u32],
        slot: &mut [u32],
        todo: &mut Vec<(u32, Option<[i64; 3]>)>,
    ) {
        let members = std::mem::take(&mut self.members[seg as usize]);
        if members.is_empty() {
            self.recs[seg as usize] = None;
            return;
        }
        // Components in the order of their first member (the smallest surfel: members are
        // in increasing index, as `rebuild_members` makes them), each in member order.
        let mut count = 0u32;
        for &s in &members {
            let r = root[s as usize] as usize;
            if slot[r] == NONE {
                slot[r] = count;
                count += 1;
            }
        }
        let mut comps: Vec<Vec<u32>> = if count == 1 {
            slot[root[members[0] as usize] as usize] = NONE;
            vec![members]
        } else {
            let mut comps = vec![Vec::new(); count as usize];
            for &s in &members {
                comps[slot[root[s as usize] as usize] as usize].push(s);
            }
            for &s in &members {
                slot[root[s as usize] as usize] = NONE;
            }
            comps
        };
        if !comps.iter().all(|c| c.is_sorted()) {
            for comp in &mut comps {
                comp.sort_unstable();
            }
        }
        if let [comp] = &mut comps[..] {
            // Connected: a recogniser that holds exactly these surfels (every one it
            // accepted is labelled `seg`, and only those) is kept as it is.
            let held = self.recs[seg as usize].as_ref().map_or(0, |r| r.len());
            if held == comp.len() {
                self.members[seg as usize] = std::mem::take(comp);
                return;
            }
        }
        // Every component is a subset of what the old recogniser holds (see above).
        let witness = self.recs[seg as usize]
            .as_ref()
            .and_then(|r| r.held_normal());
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
            todo.push((label, witness));
        }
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
                if rec.extend_many_unlikely(&pts, None)? {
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
        // Recognisers as they were before their first change (restored on failure).
        let mut saved: Vec<(u32, DeferredRecognizer)> = Vec::new();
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
                    // Most offers fail: test first, so that only a recogniser about to
                    // change is saved.
                    if !rec.is_extendable(p, d).unwrap_or(false) {
                        continue;
                    }
                    if !saved.iter().any(|&(x, _)| x == b) {
                        saved.push((b, rec.clone()));
                    }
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
                // The small segment's recogniser holds exactly its points: what the tests
                // need of them (extremes, reduced points) is cached there for its other
                // pairs. Most pairs are refused on their extremes, before any copy.
                let mut owner = self.recs[small as usize].take().expect("live segment");
                let rec = self.recs[big as usize].as_mut().expect("live segment");
                let accepted = match rec.refuses_union_quickly(&mut owner) {
                    Ok(true) => Ok(false),
                    Ok(false) => {
                        let pts: Vec<([i64; 3], u8)> = self.members[small as usize]
                            .iter()
                            .map(|&s| self.points[s as usize])
                            .collect();
                        rec.extend_many_unlikely(&pts, Some(&mut owner))
                    }
                    Err(e) => Err(e),
                };
                self.recs[small as usize] = Some(owner);
                if accepted? {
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

    /// The normal of a segment: the simplest normal of its preimage when that is within
    /// [`SNAP_ANGLE`] of the least-squares normal of the surfel centres `fitted` (its
    /// core when `has_core`, else all its surfels) (design intent:
    /// axis-aligned and simple faces come out exact), else the simplest normal within
    /// [`NEAR_ANGLE`] of the least-squares one (a thick preimage spans degrees; its
    /// simplest normal would tilt a noisy face; for thick planes and a segment with a core
    /// the least-squares normal may also be outside the preimage, its bound is then
    /// measured), else the simplest.
    fn fitted_normal(
        &self,
        rec: &mut DeferredRecognizer,
        fitted: &[u32],
        has_core: bool,
    ) -> CoreResult<Option<[i64; 3]>> {
        let Some(simplest) = rec.simplest_normal()? else {
            return Ok(None);
        };
        let Some(fit) = self.least_squares_normal(fitted, &simplest) else {
            return Ok(Some(simplest));
        };
        let s = simplest.map(|c| c as f64);
        let cos = dot3(&s, &fit) / dot3(&s, &s).sqrt();
        if cos >= SNAP_ANGLE.cos() {
            return Ok(Some(simplest));
        }
        if self.num > self.den && has_core {
            // Thick planes are for noisy input, where extreme points (and the strip of a
            // neighbouring face a thick plane takes along an edge) tilt the preimage away
            // from the face: the least-squares normal of the core wins, inside the
            // preimage or not, with the digital bound it needs (`digital_plane_spanning`).
            if let Some(n) = rational_normal(fit, NEAR_ANGLE) {
                return Ok(Some(n));
            }
        }
        if let Some(near) = rec.normal_near(fit, NEAR_ANGLE)? {
            return Ok(Some(near));
        }
        Ok(Some(simplest))
    }

    /// Unit least-squares normal of the surfel centres of `members`, on the side of
    /// `towards`: the fit `X_k = alpha X_i + beta X_j + c` along the dominant axis `k` of
    /// `towards` (the axis the digital plane is functional along). `None` when the centres
    /// do not span a plane.
    fn least_squares_normal(&self, members: &[u32], towards: &[i64; 3]) -> Option<[f64; 3]> {
        let k = (0..3)
            .max_by_key(|&a| towards[a].abs())
            .expect("three axes");
        let (i, j) = [(1, 2), (0, 2), (0, 1)][k];
        // Centred moments of (X_i, X_j, X_k) in doubled coordinates.
        let centre = |s: u32| {
            let (p, d) = self.points[s as usize];
            let e = DIRECTIONS[d as usize];
            [0, 1, 2].map(|a| (2 * p[a] + 1 + e[a]) as f64)
        };
        let count = members.len() as f64;
        let mut mean = [0.0; 3];
        for &s in members {
            let x = centre(s);
            for a in 0..3 {
                mean[a] += x[a] / count;
            }
        }
        let (mut sii, mut sij, mut sjj, mut sik, mut sjk) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for &s in members {
            let x = centre(s);
            let (u, v, w) = (x[i] - mean[i], x[j] - mean[j], x[k] - mean[k]);
            sii += u * u;
            sij += u * v;
            sjj += v * v;
            sik += u * w;
            sjk += v * w;
        }
        let det = sii * sjj - sij * sij;
        if det.is_nan() || det <= 1e-9 * (sii * sjj).max(1.0) {
            return None;
        }
        let alpha = (sik * sjj - sjk * sij) / det;
        let beta = (sjk * sii - sik * sij) / det;
        // The plane's normal is (-alpha, -beta, 1) in (i, j, k), turned to `towards`.
        let sign = towards[k].signum() as f64;
        let mut n = [0.0; 3];
        n[i] = -alpha * sign;
        n[j] = -beta * sign;
        n[k] = sign;
        let len = dot3(&n, &n).sqrt();
        Some(n.map(|c| c / len))
    }

    /// Step 5: renumber by decreasing size and fit one plane per segment.
    fn finish(mut self) -> CoreResult<Segmentation> {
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
        live.sort_by_cached_key(|&g| (std::cmp::Reverse(self.members[g as usize].len()), first(g)));
        let mut relabel = vec![NONE; self.recs.len()];
        for (new, &g) in live.iter().enumerate() {
            relabel[g as usize] = new as u32;
        }
        let dist = self.boundary_distance();
        // The planes are independent: fit them in parallel (the first error in label
        // order wins, as sequentially).
        let jobs: Vec<(u32, DeferredRecognizer)> = live
            .iter()
            .map(|&g| (g, self.recs[g as usize].take().expect("live segment")))
            .collect();
        let planes: Vec<CoreResult<SegmentPlane>> = jobs
            .into_par_iter()
            .map(|(g, rec)| self.segment_plane(g, rec, &dist))
            .collect();
        let planes = planes.into_iter().collect::<CoreResult<Vec<_>>>()?;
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

    /// Step 5 for segment `g`: its fitted plane (`dist`: [`Self::boundary_distance`]).
    fn segment_plane(
        &self,
        g: u32,
        mut rec: DeferredRecognizer,
        dist: &[u32],
    ) -> CoreResult<SegmentPlane> {
        let members = &self.members[g as usize];
        if members.is_empty() {
            return Err(CoreError::Internal(format!("segment {g} is empty")));
        }
        if rec.len() != members.len() {
            return Err(CoreError::Internal(format!(
                "segment {g}: recogniser holds {} voxels for {} surfels",
                rec.len(),
                members.len()
            )));
        }
        // The fit leaves out the rim when there is a core: on a scan the surfels near
        // an edge are rounded off, and a thick plane takes a strip of the neighbouring
        // face along it; both would tilt the plane.
        let core: Vec<u32> = members
            .iter()
            .copied()
            .filter(|&s| dist[s as usize] > CORE_DIST)
            .collect();
        let has_core = core.len() >= FIT_CORE_MIN;
        let fitted = if has_core { &core[..] } else { members };
        let (digital, bound) = self
            .fitted_normal(&mut rec, fitted, has_core)?
            .and_then(|n| rec.digital_plane_spanning(n))
            .ok_or_else(|| CoreError::Internal(format!("segment {g} has no normal")))?;
        let normal = [digital[0], digital[1], digital[2]];
        // offset = -round(mean of normal . (2 voxel + 1 + d)), rounding half up, over
        // the members (the core for thick planes, see above).
        let placed = if self.num > self.den { fitted } else { members };
        // The centres summed per axis first (in `i128`: any count of any coordinates),
        // then `normal . sum`, the same integer as the sum of `normal . centre`.
        let mut centres = [0i128; 3];
        for &s in placed {
            let (p, d) = self.points[s as usize];
            let e = DIRECTIONS[d as usize];
            for a in 0..3 {
                centres[a] += 2 * p[a] as i128 + 1 + e[a] as i128;
            }
        }
        let mut sum: i128 = 0;
        for a in 0..3 {
            sum = sum
                .checked_add(
                    (normal[a] as i128)
                        .checked_mul(centres[a])
                        .ok_or(OVERFLOW)?,
                )
                .ok_or(OVERFLOW)?;
        }
        let cnt = placed.len() as i128;
        let mean = (2 * sum + cnt).div_euclid(2 * cnt);
        let offset = i64::try_from(-mean).map_err(|_| OVERFLOW)?;
        Ok(SegmentPlane {
            normal,
            offset,
            digital,
            bound,
            size: members.len(),
        })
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
            let mut mark = vec![false; n];
            mark[m[0]] = true;
            let mut head = 0;
            while head < seen.len() {
                let x = seen[head];
                head += 1;
                for &t in &s.neighbours[x] {
                    let t = t as usize;
                    if seg.labels[t] as usize == l && !mark[t] {
                        mark[t] = true;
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
        check_faces(&s, &seg, &planes, 40);
    }

    /// Attribute each surfel to the half-spaces `n . v <= c` its outer voxel violates; a
    /// face "exists" with at least `min_pure` surfels attributed to it alone. Each segment
    /// must cover mostly one face, each face one segment, with a close normal.
    fn check_faces(s: &Surfels, seg: &Segmentation, planes: &[([i64; 3], i64)], min_pure: usize) {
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
        let faces: Vec<usize> = (0..planes.len()).filter(|&h| pure[h] >= min_pure).collect();
        assert_eq!(
            faces.len(),
            planes.len(),
            "every cut makes a face: {pure:?}"
        );
        assert_eq!(seg.planes.len(), faces.len(), "{:?}", sorted_normals(seg));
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
    fn rotated_hex_prism_gives_eight_faces() {
        // A hexagonal prism (apothem 14, height 20) turned by 30 degrees about x and 20
        // about y: integer normals far from the axes, voxels whose centres are inside.
        let planes = [
            ([18, 9, -1], 958),
            ([3, 17, 9], 1026),
            ([-15, 9, 11], 419),
            ([-18, -9, 1], -394),
            ([-3, -17, -9], -482),
            ([15, -9, -11], 159),
            ([6, -10, 16], 509),
            ([-6, 10, -16], -115),
        ];
        let g = convex([53; 3], &planes);
        let s = surfels(&g);
        let seg = segment_planes(&s, 1, 1).unwrap();
        check(&s, &seg);
        assert_eq!(seg.planes.len(), 8, "{:?}", sorted_normals(&seg));
        check_faces(&s, &seg, &planes, 100);
        assert_eq!(segment_planes(&s, 1, 1).unwrap(), seg, "not deterministic");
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

    /// A rotated L-bracket (L profile extruded, a rectangular through-hole, two
    /// chamfers: 14 faces) filling about `n^3`; voxels whose centres are inside.
    fn bracket(n: usize) -> VoxelGrid {
        let s = n as f64;
        // Rotation by angles about z, then x.
        let (a, b) = (0.41f64, 0.27f64);
        let (ca, sa, cb, sb) = (a.cos(), a.sin(), b.cos(), b.sin());
        let c = s / 2.0;
        grid_where([n; 3], |i, j, k| {
            let p = [i as f64 - c, j as f64 - c, k as f64 - c];
            let q = [ca * p[0] - sa * p[1], sa * p[0] + ca * p[1], p[2]];
            let r = [q[0], cb * q[1] - sb * q[2], sb * q[1] + cb * q[2]];
            let (x, y, z) = (r[0] / s, r[1] / s, r[2] / s);
            if x.abs() > 0.3 || y.abs() > 0.3 || z.abs() > 0.25 {
                return false;
            }
            let foot = y < -0.18;
            let wall = x < -0.18;
            if !(foot || wall) {
                return false;
            }
            // Through-hole in the foot.
            if foot && (x - 0.08).abs() < 0.08 && z.abs() < 0.1 {
                return false;
            }
            // Chamfers on two outer edges.
            if x + y > 0.45 || x - z > 0.48 {
                return false;
            }
            true
        })
    }

    /// Random blob: union of balls and boxes.
    fn blob(seed: u64, n: usize) -> VoxelGrid {
        let mut rng = crate::testing::Rng(seed);
        let m = n as i64;
        let shapes: Vec<(bool, [i64; 3], i64, [i64; 3])> = (0..6)
            .map(|_| {
                let r = rng.range(3, m / 4);
                let c = [
                    rng.range(r + 1, m - r - 2),
                    rng.range(r + 1, m - r - 2),
                    rng.range(r + 1, m - r - 2),
                ];
                let h = [rng.range(2, r), rng.range(2, r), rng.range(2, r)];
                (rng.next().is_multiple_of(2), c, r, h)
            })
            .collect();
        grid_where([n; 3], |i, j, k| {
            shapes.iter().any(|&(ball, c, r, h)| {
                let d = [i - c[0], j - c[1], k - c[2]];
                if ball {
                    d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= r * r
                } else {
                    d[0].abs() <= h[0] && d[1].abs() <= h[1] && d[2].abs() <= h[2]
                }
            })
        })
    }

    /// By the zero-one principle a comparator network that sorts every sequence of 0s and
    /// 1s sorts every sequence.
    #[test]
    fn sort_network_sorts_every_zero_one_sequence() {
        for bits in 0u32..1 << RING_NETWORK {
            let mut v = [7u32; RING_MAX];
            for (i, x) in v.iter_mut().take(RING_NETWORK).enumerate() {
                *x = (bits >> i) & 1;
            }
            sort_network(&mut v);
            assert!(v[..RING_NETWORK].is_sorted(), "{bits:#x}: {v:?}");
            let ones = v[..RING_NETWORK].iter().sum::<u32>();
            assert_eq!(ones, bits.count_ones(), "{bits:#x}: values lost");
            assert!(
                v[RING_NETWORK..].iter().all(|&x| x == 7),
                "beyond the network"
            );
        }
    }

    /// Flatness equals its definition summed over the 2-ring as a set in increasing index,
    /// bit for bit, on one-voxel walls, cubes touching at an edge, noise and a bracket.
    #[test]
    fn flatness_sums_the_two_ring_in_index_order() {
        let thin = grid_where([12, 12, 12], |i, j, k| {
            (i == 5 && (1..11).contains(&j) && (1..11).contains(&k))
                || ((1..4).contains(&i) && (1..4).contains(&j) && (1..4).contains(&k))
                || ((4..7).contains(&i) && (4..7).contains(&j) && (1..4).contains(&k))
        });
        // Noise: about every other voxel set (a fixed hash of the position).
        let noise = grid_where([10, 10, 10], |i, j, k| {
            let h = ((i * 73_856_093) ^ (j * 19_349_663) ^ (k * 83_492_791)) as u64;
            let h = h.wrapping_mul(0x9E37_79B9_7F4A_7C15);
            (1..9).contains(&i) && (1..9).contains(&j) && (1..9).contains(&k) && h >> 63 == 1
        });
        for g in [thin, noise, bracket(48)] {
            let s = surfels(&g);
            let nrm = smoothed_normals(&s);
            let got = flatness(&s, &nrm);
            for (i, &f) in got.iter().enumerate() {
                let mut ring = BTreeSet::new();
                for &a in &s.neighbours[i] {
                    ring.insert(a);
                    ring.extend(s.neighbours[a as usize]);
                }
                ring.remove(&(i as u32));
                let sum = ring
                    .iter()
                    .fold(0.0, |acc, &t| acc + dot3(&nrm[i], &nrm[t as usize]));
                let want = sum / ring.len().max(1) as f64;
                assert_eq!(f.to_bits(), want.to_bits(), "surfel {i}: {f} != {want}");
            }
        }
    }

    fn fixture_cases() -> Vec<(String, VoxelGrid)> {
        let mut cases: Vec<(String, VoxelGrid)> = vec![
            (
                "box".into(),
                grid_where([14, 12, 10], |i, j, k| {
                    (1..13).contains(&i) && (2..11).contains(&j) && (1..8).contains(&k)
                }),
            ),
            (
                "lprism".into(),
                grid_where([14, 10, 14], |i, j, k| {
                    (1..9).contains(&j)
                        && (((1..12).contains(&i) && (1..6).contains(&k))
                            || ((1..6).contains(&i) && (1..12).contains(&k)))
                }),
            ),
            (
                "voxel".into(),
                grid_where([3, 3, 3], |i, j, k| (i, j, k) == (1, 1, 1)),
            ),
        ];
        let size = 36i64;
        let cut = vec![
            ([1, 0, 0], size - 2),
            ([-1, 0, 0], -1),
            ([0, 1, 0], size - 2),
            ([0, -1, 0], -1),
            ([0, 0, 1], size - 2),
            ([0, 0, -1], -1),
            ([1, 1, 1], 2 * size + 12),
            ([-1, 0, 1], size / 2),
            ([2, -1, 0], 2 * size - 12),
            ([0, -3, -2], -30),
        ];
        cases.push(("cutbox".into(), convex([size as usize + 1; 3], &cut)));
        let hex = [
            ([18, 9, -1], 958),
            ([3, 17, 9], 1026),
            ([-15, 9, 11], 419),
            ([-18, -9, 1], -394),
            ([-3, -17, -9], -482),
            ([15, -9, -11], 159),
            ([6, -10, 16], 509),
            ([-6, 10, -16], -115),
        ];
        cases.push(("hex".into(), convex([53; 3], &hex)));
        for r in [12i64, 30] {
            let c = r + 2;
            cases.push((
                format!("sphere{r}"),
                grid_where([(2 * c + 1) as usize; 3], |i, j, k| {
                    (i - c).pow(2) + (j - c).pow(2) + (k - c).pow(2) <= r * r
                }),
            ));
        }
        for seed in 1..=6u64 {
            cases.push((format!("blob{seed}"), blob(seed * 7919, 48)));
        }
        cases.push(("bracket64".into(), bracket(64)));
        cases.push(("bracket128".into(), bracket(128)));
        cases
    }

    /// FNV-1a digest of a segmentation (labels and planes).
    fn digest(seg: &Segmentation) -> u64 {
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        let mut eat = |x: i64| {
            for b in x.to_le_bytes() {
                h = (h ^ b as u64).wrapping_mul(0x100_0000_01b3);
            }
        };
        for &l in &seg.labels {
            eat(l as i64);
        }
        for p in &seg.planes {
            for x in p.normal.iter().chain(&p.digital) {
                eat(*x);
            }
            eat(p.offset);
            eat(p.bound);
            eat(p.size as i64);
        }
        h
    }

    /// Digests of the segmentations of the fixture cases: the labels as computed by the
    /// original (unoptimised) implementation, which the optimisations must not change, and
    /// the planes of the least-squares fit (checked when it came in to leave every label
    /// as it was).
    const REFERENCE_DIGESTS: &[(&str, u32, u32, u64)] = &[
        ("box", 1, 1, 0x7235c8f0bfacbc05),
        ("box", 2, 1, 0xd766a6dc10f96d05),
        ("box", 3, 2, 0xd766a6dc10f96d05),
        ("lprism", 1, 1, 0xbe6bfb747f952011),
        ("lprism", 2, 1, 0x18dd442fdedf0751),
        ("lprism", 3, 2, 0x18dd442fdedf0751),
        ("voxel", 1, 1, 0x9c71c477f96bc934),
        ("voxel", 2, 1, 0x30b83050c76821b4),
        ("voxel", 3, 2, 0x30b83050c76821b4),
        ("cutbox", 1, 1, 0xe3903c145c225a68),
        ("cutbox", 2, 1, 0x9f20a5ccd1bdc8f7),
        ("cutbox", 3, 2, 0x02aae34a7666923f),
        ("hex", 1, 1, 0xc30854b13161aef2),
        ("hex", 2, 1, 0x868dad6c81237992),
        ("hex", 3, 2, 0x78bbe5f5dc6f889d),
        ("sphere12", 1, 1, 0xe1f081f19930754b),
        ("sphere12", 2, 1, 0x29f210f3da314e03),
        ("sphere12", 3, 2, 0xcc7419d66b98f628),
        ("sphere30", 1, 1, 0x19416b2bb57354a1),
        ("sphere30", 2, 1, 0x5f264cf93427c312),
        ("sphere30", 3, 2, 0xc614b16f27ac3e15),
        ("blob1", 1, 1, 0x65e3532f3f583b65),
        ("blob1", 2, 1, 0x5d34132b8fbfde15),
        ("blob1", 3, 2, 0x4174eeb728fee34d),
        ("blob2", 1, 1, 0x837a1b87f436c331),
        ("blob2", 2, 1, 0x6c06fc85434e5b3e),
        ("blob2", 3, 2, 0x4d757e25d898c80b),
        ("blob3", 1, 1, 0x266a0dbbe5bdb785),
        ("blob3", 2, 1, 0xccf8a54bcea8a9e0),
        ("blob3", 3, 2, 0x96beff85d751fb51),
        ("blob4", 1, 1, 0xdf15b4f74e1cd47d),
        ("blob4", 2, 1, 0xa8ba69e61e04c5c2),
        ("blob4", 3, 2, 0xc9ffbf2563e67046),
        ("blob5", 1, 1, 0x89279272f7800e0c),
        ("blob5", 2, 1, 0xcd8dc35615967db6),
        ("blob5", 3, 2, 0xdb0de2b211a1621d),
        ("blob6", 1, 1, 0xf883dfc9db2f18ae),
        ("blob6", 2, 1, 0x59104858dba7a0f3),
        ("blob6", 3, 2, 0x8fd9b98cc7538bc3),
        ("bracket64", 1, 1, 0xc7e000638729fe71),
        ("bracket64", 2, 1, 0x8be0c844c5dd86fb),
        ("bracket64", 3, 2, 0x2d4accc1e47d5022),
        ("bracket128", 1, 1, 0xfeb3485426235939),
        ("bracket128", 2, 1, 0x5a2e27f3db6a197a),
        ("bracket128", 3, 2, 0x6c5b2e240ba749b8),
    ];

    #[test]
    fn segmentation_does_not_depend_on_the_thread_count() {
        // One thread grows the faces one after another; two and five grow them
        // speculatively, five with more threads than this machine has cores (so that the
        // growths interleave unpredictably). Each must give the sequential labels.
        let pool = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
        };
        let pools = [pool(1), pool(2), pool(5)];
        for (name, g) in fixture_cases()
            .into_iter()
            .chain([("bracket".into(), bracket(96))])
        {
            let s = surfels(&g);
            for (num, den) in [(1u32, 1u32), (2, 1)] {
                let runs: Vec<Segmentation> = pools
                    .iter()
                    .map(|p| p.install(|| segment_planes(&s, num, den).unwrap()))
                    .collect();
                for (seg, threads) in runs.iter().zip([1, 2, 5]).skip(1) {
                    assert_eq!(
                        seg.labels, runs[0].labels,
                        "{name} {num}/{den}, {threads} threads"
                    );
                    assert_eq!(
                        seg.planes, runs[0].planes,
                        "{name} {num}/{den}, {threads} threads"
                    );
                }
            }
        }
    }

    #[test]
    fn speculative_first_growth_drops_conflicts_and_matches_the_sequential_one() {
        let pool = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
        };
        let (one, two) = (pool(1), pool(2));
        let mut dropped = 0;
        for (name, g) in fixture_cases() {
            let s = surfels(&g);
            let mut sequential = State::new(&s, 1, 1, &mut |_| {});
            assert_eq!(one.install(|| sequential.grow(true, true)).unwrap(), 0);
            let mut speculative = State::new(&s, 1, 1, &mut |_| {});
            dropped += two.install(|| speculative.grow(true, true)).unwrap();
            assert_eq!(speculative.labels, sequential.labels, "{name}");
            assert_eq!(speculative.recs.len(), sequential.recs.len(), "{name}");
        }
        // The fixtures' curved surfaces make regions that meet: some speculative regions
        // must have been dropped, or the test shows nothing about dropping them.
        assert!(dropped > 0);
    }

    #[test]
    fn segmentation_matches_reference_digests() {
        let cases = fixture_cases();
        for &(name, num, den, want) in REFERENCE_DIGESTS {
            let (_, g) = cases.iter().find(|c| c.0 == name).expect("a fixture case");
            let s = surfels(g);
            let seg = segment_planes(&s, num, den).unwrap();
            assert_eq!(digest(&seg), want, "{name} {num}/{den} differs");
        }
    }

    /// Dump the segmentations of the fixture cases (labels and planes) to
    /// `$SEG_FIXTURE_DIR` for comparison between implementations.
    #[test]
    #[ignore]
    fn segment_fixture_dump() {
        use std::fmt::Write;
        let dir = std::env::var("SEG_FIXTURE_DIR").unwrap_or("/tmp/seg_fixture".into());
        std::fs::create_dir_all(&dir).unwrap();
        for (name, g) in fixture_cases() {
            let s = surfels(&g);
            for (num, den) in [(1u32, 1u32), (2, 1), (3, 2)] {
                let seg = segment_planes(&s, num, den).unwrap();
                let mut out = String::new();
                for p in &seg.planes {
                    writeln!(out, "{p:?}").unwrap();
                }
                writeln!(out, "{:?}", seg.labels).unwrap();
                std::fs::write(format!("{dir}/{name}_{num}_{den}.txt"), &out).unwrap();
                println!("{name} {num}/{den}: {} {:#018x}", s.len(), digest(&seg));
            }
        }
    }

    /// Profiling target: segment_planes only, on the timing inputs.
    #[test]
    #[ignore]
    fn segment_profile() {
        let box128 = grid_where([130; 3], |i, j, k| {
            (1..129).contains(&i) && (1..129).contains(&j) && (1..129).contains(&k)
        });
        let which = std::env::var("SEG_CASE").unwrap_or_default();
        let g = match which.as_str() {
            "box" => box128,
            "sphere" => {
                let c = 52i64;
                grid_where([105; 3], |i, j, k| {
                    (i - c).pow(2) + (j - c).pow(2) + (k - c).pow(2) <= 50 * 50
                })
            }
            // A grid saved elsewhere (`SEG_FILE`): three little-endian u64 dimensions,
            // then one byte per voxel, x fastest (the STEP-to-STEP part, say).
            "file" => {
                let path = std::env::var("SEG_FILE").expect("SEG_FILE names the grid");
                let bytes = std::fs::read(path).unwrap();
                let dim = |a: usize| {
                    u64::from_le_bytes(bytes[8 * a..8 * a + 8].try_into().unwrap()) as usize
                };
                let shape = [dim(0), dim(1), dim(2)];
                let body = &bytes[24..];
                grid_where(shape, |i, j, k| {
                    body[i as usize + shape[0] * (j as usize + shape[1] * k as usize)] != 0
                })
            }
            _ => bracket(256),
        };
        let s = surfels(&g);
        let iters = std::env::var("SEG_ITERS").map_or(3, |v| v.parse().unwrap_or(3));
        for _ in 0..iters {
            let t = std::time::Instant::now();
            let mut last = t;
            let mut phases = String::new();
            let seg = segment_timed(&s, 1, 1, &mut |name| {
                let now = std::time::Instant::now();
                phases += &format!(" {name} {:.1}", (now - last).as_secs_f64() * 1e3);
                last = now;
            })
            .unwrap();
            println!(
                "{which}: {} surfels, {:.1} ms, {} segments;{phases}",
                s.len(),
                t.elapsed().as_secs_f64() * 1e3,
                seg.planes.len()
            );
        }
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
            ("bracket 256^3", bracket(256)),
            ("sphere r=50", {
                let c = 52i64;
                grid_where([105; 3], |i, j, k| {
                    (i - c).pow(2) + (j - c).pow(2) + (k - c).pow(2) <= 50 * 50
                })
            }),
        ];
        // Repeated (`SEG_ITERS`, default 7): the minimum and the median are what the
        // benchmark docs quote, a single run on a shared VM varies by tens of percent.
        let iters = std::env::var("SEG_ITERS").map_or(7, |v| v.parse().unwrap_or(7));
        for (name, g) in cases {
            let t0 = Instant::now();
            let s = surfels(&g);
            let t1 = Instant::now();
            let mut times = Vec::new();
            let mut seg = Segmentation::default();
            for _ in 0..iters.max(1) {
                let t = Instant::now();
                seg = segment_planes(&s, 1, 1).unwrap();
                times.push(t.elapsed().as_secs_f64() * 1e3);
            }
            times.sort_by(f64::total_cmp);
            let (min, median) = (times[0], times[times.len() / 2]);
            println!(
                "{name}: {} surfels, surfels() {:.1} ms, segment_planes min {min:.1} ms, \
                 median {median:.1} ms of {} ({:.2} M surfels/s at the minimum), {} segments",
                s.len(),
                (t1 - t0).as_secs_f64() * 1e3,
                times.len(),
                s.len() as f64 / min / 1e3,
                seg.planes.len()
            );
            check(&s, &seg);
        }
    }
}
