//! Topology repair: label changes that bring the genus of the result to the voxels', and
//! that join the solids the labels cut off from their body.
//!
//! Where a feature is about as thin as a cell, the labels can open a tunnel the voxels do
//! not have (a sliver lid over a slot, labelled by its neighbours' area, or a hole through a
//! thin wall) or close one they have. A cell, or a connected group of cells of one label,
//! changes the topology when flipped only if its contact with the other cells of its own
//! label (it then cuts that region: a bridge removed, a hole plugged) or of the other label
//! (it joins that region) is in two parts or more; flipping a group whose contact is one
//! disk changes nothing. So the repair tries, fewest voxel centres against the flip first:
//!
//! * the groups of cells whose label differs from their plain one (majority of their voxel
//!   centres, or the voxel holding the centroid for a weak cell): the labels the
//!   neighbour-area rule and the manifold and pinch repairs decided;
//! * single cells whose voxel centres decide their label narrowly (see [`SINGLE_MARGIN`]),
//!   closest in/out count first;
//!
//! and keeps a flip only when, after the non-manifold repair, the total genus is closer to
//! the voxels', the shells are no more, no non-manifold edge or pinch is added and the solid
//! stays inside the box.
//!
//! Cost: a trial does not extract the boundary anew (seconds on a CT scan of millions of
//! cells) but updates it where its cells change ([`Boundary`]: the groups of one plane and
//! orientation that gain or lose a piece or whose T-vertices change, each recomputed as
//! the extraction computes it, so the faces are the same); what remains is one pass over
//! the labels and over the faces (genus, defects). The single-cell candidates are kept
//! from round to round and looked at again only around the cells a flip changed, and a
//! candidate a trial rejected is not tried again until a flip changes a cell of it or next
//! to it (each round used to try again every candidate before the one it accepted). Each
//! accepted flip changes the genus by about one, so the trials allowed grow with the
//! handles to restore ([`TRIALS`] plus [`TRIALS_PER_HANDLE`] per handle, at most
//! [`MAX_TRIALS`]): a count of trials, not a time, so the result is deterministic.
//!
//! Reconnection ([`reconnect`]), after the genus: a limb one or two voxels thick (a
//! lobster's leg or feeler) holds its voxel centres as a minority of the cells along it,
//! so the labels may cut it and leave its end as a solid of its own, of the right genus,
//! which the flips above never join (they only accept a closer genus). While the inside
//! cells form more regions (connected across pieces: solids, specks included) than the
//! voxels have bodies (outer components of their surface enclosing at least
//! [`SPECK_VOXELS`] voxels: 18-connected, so limbs that touch the body only at a voxel
//! corner are bodies of their own), each region but the main body (the most inside voxel
//! centres) looks for the cheapest path of outside cells that hold an inside voxel
//! centre, or no centre at all (a sliver), to another inside region ([`joining_path`]);
//! the paths are tried fewest outside centres first, each flipped as a group, and one is
//! kept when, after the non-manifold repair, the shells are fewer, the genus is no
//! farther from the voxels', no pinch is added and the solid stays inside the box (the
//! trials of both steps share that judgement, [`keep_first`]). Its trials are budgeted
//! as above, per region too many instead of per handle. A region no path joins is left as
//! it is (a speck of fewer than 8 voxels is dropped on the Python side).

use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap, HashMap};

use crate::error::CoreResult;
use crate::grid::VoxelGrid;

use super::arrangement;
use super::boundary::{self, Boundary, Face};
use super::overlay::{Piece, OUTSIDE};
use super::{flip_smallest_cell_around, Complex, Labelling, MANIFOLD_REPAIRS};

/// The trial budget: [`TRIALS`], plus [`TRIALS_PER_HANDLE`] for each handle the labels
/// miss (or have too many) when the repair starts, at most [`MAX_TRIALS`] in all. An
/// accepted flip brings the genus closer by one at least, so the rounds are at most the
/// handles to restore; a scan missing a hundred handles (the lobster) gets about a
/// thousand trials, a part missing one gets 72. The budget counts trials, not time, so
/// the result is deterministic; each trial is one update of the boundary and one pass
/// over the labels and the faces, so the cap keeps the repair linear in the model's size.
const TRIALS: usize = 64;
const TRIALS_PER_HANDLE: usize = 8;
const MAX_TRIALS: usize = 4096;
/// The trials a repair may make to fix `excess` handles or solids too many (see
/// [`TRIALS`]).
fn trial_budget(excess: usize) -> usize {
    TRIALS
        .saturating_add(TRIALS_PER_HANDLE.saturating_mul(excess))
        .min(MAX_TRIALS)
}

/// Single cells are tried only when at most this many more of their voxel centres vote
/// for their label than against it, or when the vote is close (the majority holds at most
/// three quarters of the centres); a group whose label differs from its plain one is tried
/// whatever its centres.
const SINGLE_MARGIN: u64 = 2;

/// Connected groups of the cells `member` (joined across pieces when of one label).
fn groups(
    member: &[bool],
    inside: &[bool],
    pieces_of: &[Vec<u32>],
    pieces: &[Piece],
) -> Vec<Vec<usize>> {
    let mut parent: Vec<usize> = (0..member.len()).collect();
    // Only the pieces of member cells can join two of them (a scan has millions of pieces
    // and a few thousand member cells).
    for c in (0..member.len()).filter(|&c| member[c]) {
        for &pi in &pieces_of[c] {
            let [a, b] = pieces[pi as usize].cells;
            if a == OUTSIDE || b == OUTSIDE {
                continue;
            }
            let (a, b) = (a as usize, b as usize);
            if member[a] && member[b] && inside[a] == inside[b] {
                let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
                parent[ra] = rb;
            }
        }
    }
    let mut out: HashMap<usize, Vec<usize>> = HashMap::new();
    for c in (0..member.len()).filter(|&c| member[c]) {
        let r = find(&mut parent, c);
        out.entry(r).or_default().push(c);
    }
    let mut out: Vec<Vec<usize>> = out.into_values().collect();
    out.sort_unstable();
    out
}

fn find(parent: &mut [usize], mut x: usize) -> usize {
    while parent[x] != x {
        parent[x] = parent[parent[x]];
        x = parent[x];
    }
    x
}

/// The parts of the contact of group `k` (cells with `mask` set) with the cells outside it
/// labelled `label` (the box's outside counts as outside): its pieces, joined when they
/// share a vertex. Two pieces meeting at a T-junction count as two parts, which only
/// costs a trial.
fn contact_parts(
    k: &[usize],
    mask: &[bool],
    label: bool,
    inside: &[bool],
    pieces_of: &[Vec<u32>],
    pieces: &[Piece],
) -> usize {
    let mut contact: Vec<&Piece> = Vec::new();
    for &c in k {
        for &pi in &pieces_of[c] {
            let p = &pieces[pi as usize];
            let o = if p.cells[0] == c as u32 {
                p.cells[1]
            } else {
                p.cells[0]
            };
            if o != OUTSIDE && mask[o as usize] {
                continue;
            }
            if (o != OUTSIDE && inside[o as usize]) == label {
                contact.push(p);
            }
        }
    }
    let mut parent: Vec<usize> = (0..contact.len()).collect();
    let mut owner: HashMap<u32, usize> = HashMap::new();
    for (i, p) in contact.iter().enumerate() {
        for &(v, _) in &p.lp {
            match owner.get(&v) {
                Some(&j) => {
                    let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                    parent[a] = b;
                }
                None => {
                    owner.insert(v, i);
                }
            }
        }
    }
    (0..contact.len())
        .filter(|&i| find(&mut parent, i) == i)
        .count()
}

/// The plain label of each cell of `complex`: the majority of its voxel centres (ties
/// outside), or for a weak cell (see `arrangement::labels`) the voxel holding its vertex
/// centroid.
fn plain_labels(complex: &Complex) -> Vec<bool> {
    let Complex {
        cells,
        pieces,
        counts,
        vt,
        grid,
        ..
    } = *complex;
    let thin = arrangement::thin_cells(cells, pieces, &complex.set.planes, vt);
    cells
        .iter()
        .enumerate()
        .map(|(c, cell)| {
            let (set, unset) = counts[c];
            if !arrangement::is_weak(set + unset, thin[c]) {
                return set > unset;
            }
            let idx = vt.centroid(&cell.verts).map(|x| (x / 2.0).floor() as i64);
            grid.get(idx[0], idx[1], idx[2])
        })
        .collect()
}

/// The faces of labels `inside` (a trial's, of the cells of `complex`) after the
/// non-manifold repair and their shells' genera, if the repair leaves no non-manifold edge
/// and the solid stays inside the box; `inside` is updated with the repair's flips, and
/// `surface` (a labelling's boundary) to `inside`.
fn faces_of(
    complex: &Complex,
    surface: &mut Boundary,
    inside: &mut [bool],
) -> CoreResult<Option<(Vec<Face>, Vec<i64>)>> {
    let set = complex.set;
    surface.update(inside)?;
    let mut faces = surface.faces();
    let mut repairs = 0;
    loop {
        // Shell genera exist only where no directed edge is used twice, so where no edge
        // is non-manifold: most trials need this one pass over the faces, not two.
        if let Some(genera) = boundary::shell_genera(&faces) {
            let enclosed = faces
                .iter()
                .all(|f| set.input_row(f.plane, f.orient).is_some());
            return Ok(enclosed.then_some((faces, genera)));
        }
        let edges = boundary::non_manifold_edges(&faces);
        if edges.is_empty() || repairs == MANIFOLD_REPAIRS {
            return Ok(None);
        }
        repairs += 1;
        for (a, b) in edges {
            flip_smallest_cell_around(a, b, complex, inside)?;
        }
        surface.update(inside)?;
        faces = surface.faces();
    }
}

/// A flip to try: its kind (0 a group whose label differs from its plain one, 1 a single
/// cell), the voxel centres against it, its volume and its cells; tried in this order.
type Candidate = (u8, u64, f64, Vec<usize>);

/// The centres of the cells `k` against flipping them from `label` (those on its side of
/// the vote) and all their centres.
fn margin_of(k: &[usize], label: bool, counts: &[(u64, u64)]) -> (u64, u64) {
    let margin = k
        .iter()
        .map(|&c| {
            let (s, u) = counts[c];
            if label {
                s.saturating_sub(u)
            } else {
                u.saturating_sub(s)
            }
        })
        .sum();
    let centres = k.iter().map(|&c| counts[c].0 + counts[c].1).sum();
    (margin, centres)
}

/// Whether flipping the cells `k` (of one label) may change the topology: their contact
/// with the label the flip must cut (`own`: their own) or join is in two parts or more.
fn may_change_topology(
    k: &[usize],
    own: bool,
    inside: &[bool],
    mask: &mut [bool],
    pieces_of: &[Vec<u32>],
    pieces: &[Piece],
) -> bool {
    let label = inside[k[0]];
    for &c in k {
        mask[c] = true;
    }
    let parts = contact_parts(k, mask, label == own, inside, pieces_of, pieces);
    for &c in k {
        mask[c] = false;
    }
    parts >= 2
}

/// The margin of cell `c` as a single-cell candidate, if it is one: narrowly labelled
/// (see [`SINGLE_MARGIN`]) and [`may_change_topology`].
fn single(
    c: usize,
    own: bool,
    inside: &[bool],
    counts: &[(u64, u64)],
    mask: &mut [bool],
    pieces_of: &[Vec<u32>],
    pieces: &[Piece],
) -> Option<u64> {
    let (margin, centres) = margin_of(&[c], inside[c], counts);
    if margin > SINGLE_MARGIN && 2 * margin > centres {
        return None;
    }
    may_change_topology(&[c], own, inside, mask, pieces_of, pieces).then_some(margin)
}

/// The single-cell candidates, kept from round to round: whether a cell is one depends
/// only on its label and its neighbours' (the cells across its pieces), so after a flip
/// only the flipped cells and their neighbours are looked at again (a scan's millions of
/// cells took seconds a round).
struct Singles {
    /// The direction and the labels the margins were found for (`None` before the first).
    own: Option<bool>,
    labels: Vec<bool>,
    margins: BTreeMap<usize, u64>,
}

impl Singles {
    fn update(
        &mut self,
        own: bool,
        inside: &[bool],
        counts: &[(u64, u64)],
        mask: &mut [bool],
        pieces_of: &[Vec<u32>],
        pieces: &[Piece],
    ) {
        let dirty: Vec<usize> = if self.own == Some(own) {
            let mut dirty = Vec::new();
            for c in (0..inside.len()).filter(|&c| inside[c] != self.labels[c]) {
                dirty.push(c);
                for &pi in &pieces_of[c] {
                    dirty.extend(
                        pieces[pi as usize]
                            .cells
                            .iter()
                            .filter(|&&o| o != OUTSIDE)
                            .map(|&o| o as usize),
                    );
                }
            }
            dirty.sort_unstable();
            dirty.dedup();
            dirty
        } else {
            self.margins.clear();
            (0..inside.len()).collect()
        };
        for c in dirty {
            match single(c, own, inside, counts, mask, pieces_of, pieces) {
                Some(m) => self.margins.insert(c, m),
                None => self.margins.remove(&c),
            };
        }
        self.own = Some(own);
        self.labels.clear();
        self.labels.extend_from_slice(inside);
    }
}

/// The candidates of a round for the labels `labelling.inside`, in the order they are
/// tried: the groups of cells whose label differs from their plain one, then the single
/// cells, each fewest centres against the flip first, then smallest volume (`volumes`
/// keeps each cell's once computed).
fn candidates(
    complex: &Complex,
    labelling: &Labelling,
    own: bool,
    plain: &[bool],
    singles: &Singles,
    mask: &mut [bool],
    volumes: &mut HashMap<usize, f64>,
) -> CoreResult<Vec<Candidate>> {
    let Complex {
        cells,
        pieces,
        counts,
        vt,
        ..
    } = *complex;
    let planes = &complex.set.planes;
    let inside = &labelling.inside;
    let pieces_of = labelling.surface.pieces_of();
    let differ: Vec<bool> = (0..cells.len()).map(|c| plain[c] != inside[c]).collect();
    let mut out: Vec<Candidate> = Vec::new();
    for k in groups(&differ, inside, pieces_of, pieces) {
        if may_change_topology(&k, own, inside, mask, pieces_of, pieces) {
            let (margin, _) = margin_of(&k, inside[k[0]], counts);
            out.push((0, margin, 0.0, k));
        }
    }
    out.extend(singles.margins.iter().map(|(&c, &m)| (1, m, 0.0, vec![c])));
    for (_, _, volume, k) in &mut out {
        for &c in k.iter() {
            *volume += match volumes.get(&c) {
                Some(&v) => v,
                None => {
                    let v = arrangement::cell_volume(&cells[c], planes, vt)?;
                    volumes.insert(c, v);
                    v
                }
            };
        }
    }
    out.sort_by(|a, b| {
        (a.0, a.1)
            .cmp(&(b.0, b.1))
            .then(a.2.total_cmp(&b.2))
            .then(a.3.cmp(&b.3))
    });
    Ok(out)
}

/// Whether a cell of `k`, or a cell across one of their pieces, changed in round `since`
/// or later (`changed[c]`: the last round that flipped cell `c`).
fn changed_near(
    k: &[usize],
    since: u32,
    changed: &[u32],
    pieces_of: &[Vec<u32>],
    pieces: &[Piece],
) -> bool {
    k.iter().any(|&c| {
        changed[c] >= since
            || pieces_of[c].iter().any(|&pi| {
                pieces[pi as usize]
                    .cells
                    .iter()
                    .any(|&o| o != OUTSIDE && changed[o as usize] >= since)
            })
    })
}

/// What the repairs' trials are judged against: the shells of the labels kept so far,
/// their total genus and their pinches.
pub(super) struct Kept {
    pub shells: usize,
    pub genus: i64,
    pub pinches: usize,
}

impl Kept {
    /// The figures of `faces`, whose shells have the genera `genera`: with shell genera no
    /// directed edge is used twice, so no edge is non-manifold and the pinches are all of
    /// the model's defects.
    pub(super) fn of(faces: &[Face], genera: &[i64]) -> Self {
        Kept {
            shells: genera.len(),
            genus: genera.iter().sum(),
            pinches: boundary::pinched_vertices(faces).len(),
        }
    }
}

/// The bookkeeping of a repair's trials: how many it may make and has made, the flips a
/// trial rejected with the round of that trial, and the last round that flipped each
/// cell (rounds count from 1).
pub(super) struct Trials {
    budget: usize,
    used: usize,
    rejected: HashMap<Vec<usize>, u32>,
    changed: Vec<u32>,
}

impl Trials {
    pub(super) fn new(budget: usize, cells: usize) -> Trials {
        Trials {
            budget,
            used: 0,
            rejected: HashMap::new(),
            changed: vec![0; cells],
        }
    }

    pub(super) fn spent(&self) -> bool {
        self.used == self.budget
    }

    /// The trials the budget has left.
    pub(super) fn left(&self) -> usize {
        self.budget - self.used
    }

    /// Whether flip `k` is worth a trial: no trial rejected it, or a flip changed a cell
    /// of it or next to it since (its trial would give what it gave).
    pub(super) fn worth(&self, k: &[usize], pieces_of: &[Vec<u32>], pieces: &[Piece]) -> bool {
        self.rejected
            .get(k)
            .is_none_or(|&r| changed_near(k, r, &self.changed, pieces_of, pieces))
    }
}

/// Try the flips `flips` (each a group of cells whose labels are reversed) in order while
/// the budget lasts, and keep the first one whose result, after the non-manifold repair,
/// has no non-manifold edge, stays inside the box, `accept`s (given its faces, its
/// shells, its total genus and `kept`) and has no more pinches than `kept`: `labelling.inside`,
/// `labelling.faces` and `kept` then hold its labels, faces and figures. Whether one was
/// kept; `labelling.surface` holds the labels of the last trial.
pub(super) fn keep_first(
    complex: &Complex,
    labelling: &mut Labelling,
    flips: impl IntoIterator<Item = Vec<usize>>,
    accept: impl Fn(&[Face], usize, i64, &Kept) -> bool,
    round: u32,
    trials: &mut Trials,
    kept: &mut Kept,
) -> CoreResult<bool> {
    for k in flips {
        if trials.spent() {
            break;
        }
        trials.used += 1;
        let mut trial = labelling.inside.clone();
        for &c in &k {
            trial[c] = !trial[c];
        }
        let Some((got, genera)) = faces_of(complex, &mut labelling.surface, &mut trial)? else {
            trials.rejected.insert(k, round);
            continue;
        };
        let sum: i64 = genera.iter().sum();
        if !accept(&got, genera.len(), sum, kept) {
            trials.rejected.insert(k, round);
            continue;
        }
        let figures = Kept::of(&got, &genera);
        if figures.pinches > kept.pinches {
            trials.rejected.insert(k, round);
            continue;
        }
        *kept = figures;
        for c in (0..trial.len()).filter(|&c| trial[c] != labelling.inside[c]) {
            trials.changed[c] = round;
        }
        labelling.inside = trial;
        labelling.faces = got;
        return Ok(true);
    }
    Ok(false)
}

/// Flip groups of cells (see the module documentation) while the total genus of the
/// shells of `faces` differs from `genus`, a flip brings it closer and the trial budget
/// ([`TRIALS`], [`TRIALS_PER_HANDLE`], [`MAX_TRIALS`]) lasts. A candidate a trial rejected
/// is not tried again until a flip changes a cell of it or next to it (or the repair
/// turns from cutting handles to joining them): its trial would give what it gave.
/// `labelling.surface` holds the labels `labelling.inside` on entry (its faces are
/// `labelling.faces`); each trial updates it.
pub(super) fn repair_topology(
    complex: &Complex,
    genus: i64,
    labelling: &mut Labelling,
) -> CoreResult<()> {
    let Some(genera) = boundary::shell_genera(&labelling.faces) else {
        return Ok(());
    };
    let found = genera.iter().sum::<i64>();
    if found == genus {
        return Ok(());
    }
    let budget =
        trial_budget(usize::try_from((found - genus).unsigned_abs()).unwrap_or(usize::MAX));
    let Complex {
        cells,
        pieces,
        counts,
        ..
    } = *complex;
    let plain = plain_labels(complex);
    let mut mask = vec![false; cells.len()];
    let mut singles = Singles {
        own: None,
        labels: Vec::new(),
        margins: BTreeMap::new(),
    };
    let mut volumes = HashMap::new();
    let mut trials = Trials::new(budget, cells.len());
    let mut direction = None;
    let mut kept = Kept::of(&labelling.faces, &genera);
    for round in 1u32.. {
        if kept.genus == genus || trials.spent() {
            break;
        }
        // Too many handles: cut a region of one label (contact with its own label in
        // parts); too few: join the other label's region (contact with it in parts).
        let own = kept.genus > genus;
        if direction != Some(own) {
            trials.rejected.clear();
            direction = Some(own);
        }
        let pieces_of = labelling.surface.pieces_of();
        singles.update(own, &labelling.inside, counts, &mut mask, pieces_of, pieces);
        let mut candidates = candidates(
            complex,
            labelling,
            own,
            &plain,
            &singles,
            &mut mask,
            &mut volumes,
        )?;
        candidates.retain(|(_, _, _, k)| trials.worth(k, pieces_of, pieces));
        let closer = |_: &[Face], shells: usize, sum: i64, kept: &Kept| {
            shells <= kept.shells && (sum - genus).abs() < (kept.genus - genus).abs()
        };
        let flips = candidates.into_iter().map(|(_, _, _, k)| k);
        if !keep_first(
            complex,
            labelling,
            flips,
            closer,
            round,
            &mut trials,
            &mut kept,
        )? {
            break;
        }
    }
    Ok(())
}

/// Shells enclosing fewer voxels than this are specks, as the Python side's
/// `surface.SPECK_VOXELS`: they are not counted as bodies of the voxels.
const SPECK_VOXELS: i64 = 8;
/// The most cells a search for a joining path takes from its queue: a piece that finds no
/// other region within them is left detached (a count, so the result is deterministic).
const PATH_SEARCH: usize = 100_000;

/// The bodies of the voxels: the outer components of their surface that enclose at least
/// [`SPECK_VOXELS`] voxels.
fn voxel_bodies(grid: &VoxelGrid) -> usize {
    let (_, components) = crate::topology::components(&crate::surface::surfels(grid));
    components
        .iter()
        .filter(|c| !c.inner && c.volume >= SPECK_VOXELS)
        .count()
}

/// The cheapest path of outside cells from region `from` (an index into `region`, the
/// region of each inside cell) to a cell of another inside region, through cells
/// across pieces that hold an inside voxel centre or no centre at all (a sliver between
/// two cells of a thin limb); each cell costs one plus its outside centres, so the path
/// turns fewest centres against their vote. Its cells in index order, or `None` when no
/// other region is reached within [`PATH_SEARCH`] cells.
fn joining_path(
    from: &[usize],
    region: &[u32],
    inside: &[bool],
    counts: &[(u64, u64)],
    pieces_of: &[Vec<u32>],
    pieces: &[Piece],
) -> Option<Vec<usize>> {
    let own = region[from[0]];
    let mut best: HashMap<usize, (u64, usize)> = HashMap::new();
    let mut queue: BinaryHeap<Reverse<(u64, usize)>> = BinaryHeap::new();
    for &c in from {
        best.insert(c, (0, c));
        queue.push(Reverse((0, c)));
    }
    let mut taken = 0;
    while let Some(Reverse((cost, c))) = queue.pop() {
        if best[&c].0 < cost {
            continue;
        }
        if inside[c] && region[c] != own {
            let mut path = Vec::new();
            let mut at = best[&c].1;
            while !inside[at] {
                path.push(at);
                at = best[&at].1;
            }
            path.sort_unstable();
            return Some(path);
        }
        taken += 1;
        if taken == PATH_SEARCH {
            return None;
        }
        for &pi in &pieces_of[c] {
            let [a, b] = pieces[pi as usize].cells;
            let o = if a == c as u32 { b } else { a };
            if o == OUTSIDE {
                continue;
            }
            let o = o as usize;
            let (set, unset) = counts[o];
            let step = match inside[o] {
                true if region[o] == own => continue,
                true => 0,
                false if set == 0 && unset > 0 => continue,
                false => 1 + unset,
            };
            let next = cost + step;
            if best.get(&o).is_none_or(|&(d, _)| next < d) {
                best.insert(o, (next, c));
                queue.push(Reverse((next, o)));
            }
        }
    }
    None
}

/// The joins of a round, given the inside `regions` (connected across pieces): for each
/// region but the one with the most inside voxel centres (the main body), its
/// [`joining_path`], fewest centres against the flip first, then fewest cells.
fn joins(
    regions: &[Vec<usize>],
    inside: &[bool],
    counts: &[(u64, u64)],
    pieces_of: &[Vec<u32>],
    pieces: &[Piece],
) -> Vec<Vec<usize>> {
    let mut region = vec![u32::MAX; inside.len()];
    for (r, k) in regions.iter().enumerate() {
        for &c in k {
            region[c] = r as u32;
        }
    }
    let centres = |k: &[usize]| k.iter().map(|&c| counts[c].0).sum::<u64>();
    let body = (0..regions.len()).max_by_key(|&r| (centres(&regions[r]), Reverse(r)));
    let mut out: Vec<(u64, Vec<usize>)> = (0..regions.len())
        .filter(|&r| Some(r) != body)
        .filter_map(|r| joining_path(&regions[r], &region, inside, counts, pieces_of, pieces))
        .map(|path| (margin_of(&path, false, counts).0, path))
        .collect();
    out.sort_by(|a, b| (a.0, a.1.len(), &a.1).cmp(&(b.0, b.1.len(), &b.1)));
    // Two regions may find the same path between them.
    out.dedup();
    out.into_iter().map(|(_, path)| path).collect()
}

/// Join the solids the labels detached from their body (a thin limb whose cells hold its
/// voxel centres as a minority, cut where they are outside) while the inside cells form
/// more regions than the voxels have bodies: flip to inside, as one group, the cells of a
/// region's [`joining_path`] and keep the flip when, after the non-manifold repair, the
/// shells are fewer, the total genus is no farther from `genus`, no pinch is added and
/// the solid stays inside the box. A rejected path is not tried again until a flip
/// changes a cell of it or next to it. The trials are at most [`TRIALS`] plus
/// [`TRIALS_PER_HANDLE`] per region too many, at most [`MAX_TRIALS`]; a region no path
/// joins is left as it is. `labelling.faces` are the faces of `labelling.inside` on entry;
/// each trial updates `labelling.surface`.
pub(super) fn reconnect(
    complex: &Complex,
    genus: i64,
    labelling: &mut Labelling,
) -> CoreResult<()> {
    let Some(genera) = boundary::shell_genera(&labelling.faces) else {
        return Ok(());
    };
    let Complex {
        cells,
        pieces,
        counts,
        grid,
        ..
    } = *complex;
    let mut regions = groups(
        &labelling.inside,
        &labelling.inside,
        labelling.surface.pieces_of(),
        pieces,
    );
    // Most results are one region: the voxels' surface is not computed for them.
    if regions.len() <= 1 {
        return Ok(());
    }
    let bodies = voxel_bodies(grid);
    let budget = trial_budget(regions.len().saturating_sub(bodies));
    let mut trials = Trials::new(budget, cells.len());
    let mut kept = Kept::of(&labelling.faces, &genera);
    for round in 1u32.. {
        if regions.len() <= bodies || trials.spent() {
            break;
        }
        let pieces_of = labelling.surface.pieces_of();
        let mut paths = joins(&regions, &labelling.inside, counts, pieces_of, pieces);
        paths.retain(|k| trials.worth(k, pieces_of, pieces));
        // The path's cells are all outside: the flip turns them inside.
        let joined = |_: &[Face], shells: usize, sum: i64, kept: &Kept| {
            shells < kept.shells && (sum - genus).abs() <= (kept.genus - genus).abs()
        };
        if !keep_first(
            complex,
            labelling,
            paths,
            joined,
            round,
            &mut trials,
            &mut kept,
        )? {
            break;
        }
        regions = groups(
            &labelling.inside,
            &labelling.inside,
            labelling.surface.pieces_of(),
            pieces,
        );
    }
    Ok(())
}
