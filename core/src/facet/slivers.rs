//! Sliver repair: small faces where several planes meet near one point, removed by
//! flipping a small cell next to them.
//!
//! Where three or more fitted planes pass near one point, the exact arrangement splits
//! that point into a few vertices, and a plane whose segment lies elsewhere can bound a
//! cell a fraction of a voxel across there: its face is a sliver, often a triangle under
//! a voxel face in area, that stands for nothing in the part. Flipping a cell next to
//! it (the corner cut off, or the notch filled) removes it; the flip is kept only when
//! the cell holds few voxel centres (so the surface moves by about a voxel at most), the
//! model then has fewer faces, no more slivers and no new vertex more than 1.25 voxels
//! from every surfel centre, and after the non-manifold repair its shells, total genus
//! and pinches are what they were.

use std::collections::hash_map::Entry;
use std::collections::{HashMap, HashSet};

use crate::error::CoreResult;
use crate::grid::VoxelGrid;

use super::boundary::Face;
use super::exact::{normal, Vertices};
use super::repair::{keep_first, Kept, Trials};
use super::{boundary, cells_at, Complex, Labelling};

/// Faces smaller than this (doubled grid units squared: four voxel faces) are slivers.
pub(super) const SLIVER_AREA: f64 = 16.0;
/// A cell is flipped only when it holds at most this many voxel centres, none of them
/// against the flip (a set centre in a cell flipped outside, or an unset one inside).
const SLIVER_CELL_CENTRES: u64 = 4;
/// The most flips tried in all, and the face-trials a model may spend: a trial costs a
/// pass over the faces (a quarter of a second on the lobster's 40 000), so a model of
/// `f` faces gets `SLIVER_FACE_TRIALS / f` trials, between 1 and [`SLIVER_TRIALS`] (counts,
/// so the result is deterministic).
const SLIVER_TRIALS: usize = 64;
const SLIVER_FACE_TRIALS: usize = 320_000;

/// The trials a model of `faces` faces gets.
pub(super) fn trial_budget(faces: usize) -> usize {
    (SLIVER_FACE_TRIALS / faces.max(1)).clamp(1, SLIVER_TRIALS)
}
/// A flip may not make a vertex farther than this from every surfel centre (doubled grid
/// units: 1.25 voxels, the chamfers' bound for naive planes, within the spike repair's
/// 1.5): filling a sliver's corner can leave its planes meeting out beyond the voxels.
pub(super) const SLIVER_VERTEX_GAP: f64 = 2.5;

/// The area of `face` (doubled grid units squared; holes, wound the other way,
/// subtracted), rounded.
pub(super) fn face_area(face: &Face, planes: &[[i64; 4]], vt: &Vertices) -> f64 {
    let m = normal(&planes[face.plane]).map(|x| x * face.orient as i128);
    let len = m
        .map(|x| x as f64)
        .iter()
        .map(|x| x * x)
        .sum::<f64>()
        .sqrt();
    let twice: f64 = face
        .loops
        .iter()
        .map(|lp| boundary::signed_area(lp, vt, &m))
        .sum();
    twice / (2.0 * len)
}

/// Whether point `x` (doubled grid units) lies within `gap` of the centre of a surfel of
/// `grid` (a face between a set voxel and an unset one).
pub(super) fn near_surfels(grid: &VoxelGrid, x: &[f64; 3], gap: f64) -> bool {
    // Voxel `i`'s surfel centres lie within 1 of its centre `2 i + 1` along each axis.
    let range = |a: usize| {
        let lo = ((x[a] - gap - 2.0) / 2.0).floor() as i64;
        let hi = ((x[a] + gap) / 2.0).ceil() as i64;
        lo..=hi
    };
    for k in range(2) {
        for j in range(1) {
            for i in range(0) {
                if !grid.get(i, j, k) {
                    continue;
                }
                let centre = [2 * i + 1, 2 * j + 1, 2 * k + 1].map(|c| c as f64);
                for axis in 0..3 {
                    for step in [-1i64, 1] {
                        let mut n = [i, j, k];
                        n[axis] += step;
                        if grid.get(n[0], n[1], n[2]) {
                            continue;
                        }
                        let mut c = centre;
                        c[axis] += step as f64;
                        let d2: f64 = (0..3).map(|a| (c[a] - x[a]).powi(2)).sum();
                        if d2 <= gap * gap {
                            return true;
                        }
                    }
                }
            }
        }
    }
    false
}

/// The vertices of `faces`.
fn vertices_of(faces: &[Face]) -> HashSet<u32> {
    faces
        .iter()
        .flat_map(|f| f.loops.iter().flatten().copied())
        .collect()
}

/// The faces of `faces` smaller than [`SLIVER_AREA`], smallest first.
fn slivers(faces: &[Face], planes: &[[i64; 4]], vt: &Vertices) -> Vec<usize> {
    let mut out: Vec<(f64, usize)> = faces
        .iter()
        .enumerate()
        .map(|(f, face)| (face_area(face, planes, vt), f))
        .filter(|&(a, _)| a < SLIVER_AREA)
        .collect();
    out.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    out.into_iter().map(|(_, f)| f).collect()
}

/// The cells that may carry a piece of `face`: those with a facet on its plane whose
/// closure holds one of its vertices, small enough to flip (see [`SLIVER_CELL_CENTRES`]),
/// fewest centres first. `at` keeps the cells at each vertex (geometry only, so valid
/// from round to round; a scan's tens of thousands of slivers made the search a cost).
fn cells_beside(
    face: &Face,
    complex: &Complex,
    inside: &[bool],
    at: &mut HashMap<u32, Vec<usize>>,
) -> CoreResult<Vec<(u64, usize)>> {
    let planes = &complex.set.planes;
    let mut out = Vec::new();
    for &v in &face.loops[0] {
        let cells = match at.entry(v) {
            Entry::Occupied(e) => e.into_mut(),
            Entry::Vacant(e) => e.insert(cells_at(
                complex.cells,
                complex.index,
                &[v],
                planes,
                complex.vt,
            )?),
        };
        for &c in cells.iter() {
            if complex.cells[c]
                .planes
                .binary_search_by_key(&(face.plane as u32), |&(q, _)| q)
                .is_err()
            {
                continue;
            }
            let (set, unset) = complex.counts[c];
            let against = if inside[c] { set } else { unset };
            if against == 0 && set + unset <= SLIVER_CELL_CENTRES {
                out.push((set + unset, c));
            }
        }
    }
    out.sort_unstable();
    out.dedup();
    Ok(out)
}

/// Flip small cells next to sliver faces (see the module documentation) while a flip
/// gives fewer faces, no more slivers and the same shells, genus and pinches, within
/// [`trial_budget`] trials. `labelling.faces` are the faces of `labelling.inside` on
/// entry; on return they are the kept labels' faces, and `labelling.surface` holds the
/// labels of its last trial.
pub(super) fn repair_slivers(complex: &Complex, labelling: &mut Labelling) -> CoreResult<()> {
    let planes = &complex.set.planes;
    let vt = complex.vt;
    let Some(genera) = boundary::shell_genera(&labelling.faces) else {
        return Ok(());
    };
    let mut kept = Kept::of(&labelling.faces, &genera);
    let budget = trial_budget(labelling.faces.len());
    let mut trials = Trials::new(budget, complex.cells.len());
    let mut at = HashMap::new();
    for round in 1u32.. {
        let small = slivers(&labelling.faces, planes, vt);
        if small.is_empty() || trials.spent() {
            break;
        }
        // The cells beside the smallest slivers first, each once, worth a trial, no more
        // than the trials left.
        let pieces_of = labelling.surface.pieces_of();
        let (mut flips, mut seen) = (Vec::new(), HashSet::new());
        'slivers: for &f in &small {
            let face = &labelling.faces[f];
            for (_, c) in cells_beside(face, complex, &labelling.inside, &mut at)? {
                if seen.insert(c) && trials.worth(&[c], pieces_of, complex.pieces) {
                    flips.push(vec![c]);
                    if flips.len() == trials.left() {
                        break 'slivers;
                    }
                }
            }
        }
        let (faces, count) = (labelling.faces.len(), small.len());
        let before = vertices_of(&labelling.faces);
        let fewer = |got: &[Face], shells: usize, sum: i64, kept: &Kept| {
            shells == kept.shells
                && sum == kept.genus
                && got.len() < faces
                && slivers(got, planes, vt).len() <= count
                && vertices_of(got).iter().all(|v| {
                    before.contains(v)
                        || near_surfels(complex.grid, &vt.approx[*v as usize], SLIVER_VERTEX_GAP)
                })
        };
        if !keep_first(
            complex,
            labelling,
            flips,
            fewer,
            round,
            &mut trials,
            &mut kept,
        )? {
            break;
        }
    }
    Ok(())
}
