//! Facet pieces: where two cells of the complex meet across a plane, with positive area.
//!
//! The cells on the two sides of a plane tile the same part of it, but they are cut
//! differently (a plane only cuts the cells near its segment), so a facet of one cell can
//! face several cells on the other side. A piece is the intersection of a facet of a cell on
//! the negative side with a cell on the positive side: the pieces of a plane are the common
//! refinement of its two sides' facets, each knowing both of its cells.

use std::collections::HashMap;

use rayon::prelude::*;

use crate::error::CoreResult;

use super::arrangement::{facet_area, Cell, Incidence};
use super::boundary::{facet_loop, reversed, Loop};
use super::exact::{intersect, rounded, side, Vertices};

/// The cell index standing for the outside of the grid box.
pub(super) const OUTSIDE: u32 = u32::MAX;

/// A convex polygon where two cells meet on plane `plane`.
#[derive(Debug, Clone)]
pub(super) struct Piece {
    pub plane: usize,
    /// The cells on the negative and on the positive side ([`OUTSIDE`] beyond the box).
    pub cells: [u32; 2],
    /// Counter-clockwise seen from the positive side of the plane.
    pub lp: Loop,
    /// Area (rounded, doubled grid units squared): only used to weigh labels.
    pub area: f64,
}

struct Facet {
    cell: u32,
    lp: Loop,
    lo: [f64; 3],
    hi: [f64; 3],
}

impl Facet {
    fn new(cell: usize, lp: Loop, vt: &Vertices) -> Facet {
        let (lo, hi) = vt.bounds(lp.iter().map(|&(v, _)| v));
        Facet {
            cell: cell as u32,
            lp,
            lo,
            hi,
        }
    }

    fn overlaps(&self, other: &Facet) -> bool {
        (0..3).all(|a| self.lo[a] <= other.hi[a] + 1e-6 && other.lo[a] <= self.hi[a] + 1e-6)
    }
}

/// Side of the buckets that find the facets facing a facet (doubled grid units).
const BUCKET: f64 = 16.0;
/// Facets spanning more buckets than this are checked against every facet of their plane.
const MAX_BUCKETS: i64 = 4096;

/// Every piece of the complex: per plane, each facet on its negative side clipped by each
/// cell on its positive side whose facet's bounding box meets it; on the six planes of the
/// grid box, each facet faces [`OUTSIDE`]. Facet loops and clipping run in parallel over
/// cells and planes (reading the vertex table only); the new vertices are inserted after,
/// in a fixed order, so the result does not depend on the thread count.
pub(super) fn pieces(
    cells: &[Cell],
    planes: &[[i64; 4]],
    vt: &mut Vertices,
) -> CoreResult<Vec<Piece>> {
    let shared: &Vertices = vt;
    let loops: Vec<Vec<(u32, i8, Loop)>> = cells
        .par_iter()
        .map(|cell| -> CoreResult<Vec<(u32, i8, Loop)>> {
            let inc = Incidence::of(cell, planes, shared)?;
            let mut out = Vec::with_capacity(cell.planes.len());
            for &(q, s) in &cell.planes {
                // facet_loop winds counter-clockwise seen from outside the cell, i.e. from
                // the positive side of q when the cell is on the negative side.
                let lp = facet_loop(cell, &inc, q as usize, planes, shared)?;
                out.push((q, s, if s < 0 { lp } else { reversed(&lp) }));
            }
            Ok(out)
        })
        .collect::<CoreResult<_>>()?;
    let mut sides: Vec<[Vec<Facet>; 2]> = (0..planes.len()).map(|_| [vec![], vec![]]).collect();
    for (ci, facets) in loops.into_iter().enumerate() {
        for (q, s, lp) in facets {
            sides[q as usize][usize::from(s > 0)].push(Facet::new(ci, lp, shared));
        }
    }
    let clipped: Vec<Vec<RawPiece>> = sides
        .par_iter()
        .enumerate()
        .map(|(q, [neg, pos])| plane_pieces(q, neg, pos, cells, planes, shared))
        .collect::<CoreResult<_>>()?;
    let mut out = Vec::new();
    for (q, list) in clipped.into_iter().enumerate() {
        for (plane, cells, points) in list {
            let mut lp = Vec::with_capacity(points.len());
            for (point, r) in points {
                let v = match point {
                    Point::Known(v) => v,
                    Point::New(h, _) => vt.get_or_insert(h)?,
                };
                lp.push((v, r));
            }
            debug_assert_eq!(plane, q);
            let area = facet_area(&lp, vt);
            out.push(Piece {
                plane,
                cells,
                lp,
                area,
            });
        }
    }
    Ok(out)
}

/// A polygon vertex while clipping: one of the table, or a new exact point with its
/// coordinates rounded (see [`rounded`]: rounded once, tested against many planes).
#[derive(Debug, Clone, Copy)]
enum Point {
    Known(u32),
    New([i128; 4], [f64; 4]),
}

impl Point {
    fn coords<'a>(&'a self, vt: &'a Vertices) -> &'a [i128; 4] {
        match self {
            Point::Known(v) => &vt.coords[*v as usize],
            Point::New(h, _) => h,
        }
    }

    fn rounded<'a>(&'a self, vt: &'a Vertices) -> &'a [f64; 4] {
        match self {
            Point::Known(v) => &vt.rounded[*v as usize],
            Point::New(_, hf) => hf,
        }
    }
}

type RawPiece = (usize, [u32; 2], Vec<(Point, u32)>);

/// The pieces of plane `q` from its negative-side facets `neg` and positive-side `pos`.
fn plane_pieces(
    q: usize,
    neg: &[Facet],
    pos: &[Facet],
    cells: &[Cell],
    planes: &[[i64; 4]],
    vt: &Vertices,
) -> CoreResult<Vec<RawPiece>> {
    let known = |lp: &Loop| lp.iter().map(|&(v, r)| (Point::Known(v), r)).collect();
    let mut out = Vec::new();
    if q < 6 {
        out.extend(neg.iter().map(|f| (q, [f.cell, OUTSIDE], known(&f.lp))));
        out.extend(pos.iter().map(|f| (q, [OUTSIDE, f.cell], known(&f.lp))));
        return Ok(out);
    }
    let key = |x: f64| (x / BUCKET).floor() as i64;
    let mut buckets: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
    let mut big = Vec::new();
    for (n, f) in pos.iter().enumerate() {
        let (lo, hi) = (f.lo.map(key), f.hi.map(key));
        let count: i64 = (0..3).map(|a| hi[a] - lo[a] + 1).product();
        if count > MAX_BUCKETS {
            big.push(n);
            continue;
        }
        for x in lo[0]..=hi[0] {
            for y in lo[1]..=hi[1] {
                for z in lo[2]..=hi[2] {
                    buckets.entry([x, y, z]).or_default().push(n);
                }
            }
        }
    }
    let mut near = Vec::new();
    for a in neg {
        near.clear();
        near.extend_from_slice(&big);
        let (lo, hi) = (a.lo.map(key), a.hi.map(key));
        let count: i64 = (0..3).map(|i| hi[i] - lo[i] + 1).product();
        if count > MAX_BUCKETS {
            near.extend(0..pos.len());
        } else {
            for x in lo[0]..=hi[0] {
                for y in lo[1]..=hi[1] {
                    for z in lo[2]..=hi[2] {
                        if let Some(list) = buckets.get(&[x, y, z]) {
                            near.extend_from_slice(list);
                        }
                    }
                }
            }
        }
        near.sort_unstable();
        near.dedup();
        for &n in &near {
            let b = &pos[n];
            if !a.overlaps(b) {
                continue;
            }
            if let Some(lp) = clip(known(&a.lp), &cells[b.cell as usize], q, planes, vt)? {
                out.push((q, [a.cell, b.cell], lp));
            }
        }
    }
    Ok(out)
}

/// The part of polygon `lp` (on plane `q`) inside the closed `cell`, if it has positive
/// area (Sutherland-Hodgman, exact: new vertices are `q`, the crossed edge's plane and the
/// cutting plane intersected; each new edge lies on the cutting plane).
fn clip(
    mut cur: Vec<(Point, u32)>,
    cell: &Cell,
    q: usize,
    planes: &[[i64; 4]],
    vt: &Vertices,
) -> CoreResult<Option<Vec<(Point, u32)>>> {
    let mut sides = Vec::with_capacity(cur.len() + 4);
    for &(r, s) in &cell.planes {
        let r = r as usize;
        if r == q {
            continue;
        }
        sides.clear();
        for (point, _) in &cur {
            sides.push(side(&planes[r], point.coords(vt), point.rounded(vt))? * s);
        }
        if sides.iter().all(|&x| x >= 0) {
            continue;
        }
        if sides.iter().all(|&x| x <= 0) {
            // In the closed outer half-space: the polygons meet in an edge at most.
            return Ok(None);
        }
        let n = cur.len();
        let mut next = Vec::with_capacity(n + 2);
        for i in 0..n {
            let ((a, e), sa, sb) = (cur[i], sides[i], sides[(i + 1) % n]);
            let cross = || -> CoreResult<Point> {
                let h =
                    intersect(&planes[q], &planes[e as usize], &planes[r])?.ok_or_else(|| {
                        crate::error::CoreError::Internal(
                            "clipping: a parallel edge crosses".into(),
                        )
                    })?;
                Ok(Point::New(h, rounded(&h)))
            };
            if sa >= 0 {
                if sb >= 0 {
                    next.push((a, e));
                } else if sa == 0 {
                    next.push((a, r as u32));
                } else {
                    next.push((a, e));
                    next.push((cross()?, r as u32));
                }
            } else if sb > 0 {
                next.push((cross()?, e));
            }
        }
        if next.len() < 3 {
            return Ok(None);
        }
        cur = next;
    }
    Ok(Some(cur))
}
