//! Facets: planes + occupancy -> a watertight planar [`Facets`] model (arrangement route).
//!
//! The grid box is cut by every plane into convex cells, exactly (integer homogeneous
//! vertices, `i128`, checked); each cell is labelled inside or outside by the voxel centres
//! it holds; the 2-faces between inside and outside cells, merged per plane into maximal
//! polygons with holes and stripped of collinear vertices, are the faces of the model.
//!
//! Submodules: `exact` (integer kernel and vertex table), `arrangement` (cells, labels),
//! `overlay` (facet pieces), `boundary` (faces, merging, watertightness, genus), `repair`
//! (label flips that keep the voxels' genus and join limbs the labels cut off,
//! [`build_facets_keeping`]), `slivers` (flips of small cells that remove sliver faces
//! where several planes meet near a point, in [`build_facets_keeping`] too).

mod arrangement;
mod boundary;
mod exact;
mod overlay;
mod repair;
mod slivers;
#[cfg(test)]
mod tests;

use crate::error::{CoreError, CoreResult};
use crate::grid::VoxelGrid;

use exact::{canonical, Vertices};

pub use arrangement::MAX_CELLS;

/// The most distinct planes `build_facets` accepts without regions (the six planes of the
/// grid box come on top and are not counted, unless an input plane coincides with one):
/// each of them cuts the whole box, so the cells grow with the cube of their number.
pub const MAX_PLANES: usize = 64;

/// Where a plane cuts: the box `[x0, y0, z0, x1, y1, z1]` (doubled grid coordinates) of
/// the cells it may split.
pub type Region = [i64; 6];

/// A watertight polygonal model in doubled grid coordinates.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Facets {
    /// Vertex coordinates in doubled grid coordinates (voxel corner `i` at `X = 2 i`).
    pub vertices: Vec<[f64; 3]>,
    /// Per face, its loops of vertex indices: outer loop first, counter-clockwise seen
    /// from outside, then holes (clockwise).
    pub faces: Vec<Vec<Vec<u32>>>,
    /// Per face, the index of its plane in the `planes` argument of `build_facets`.
    pub face_plane: Vec<u32>,
}

/// Build the solid bounded by `planes` (rows `[a, b, c, d]`: `a X + b Y + c Z + d = 0`
/// in doubled grid coordinates, normal outward) whose cells agree with `grid`.
///
/// The grid box `[0, 2 nx] x [0, 2 ny] x [0, 2 nz]` is cut exactly by every distinct plane
/// (rows equal up to a non-zero factor, of either sign, are one plane); each convex cell is
/// inside iff it holds more set than unset voxel centres (a centre on a plane counts for the
/// cell on the positive side of the plane scaled so that its first non-zero of `a, b, c` is
/// positive). A cell without centres (a sliver thinner than a voxel) takes the label that
/// minimises the area of the inside/outside boundary around it, the voxel holding its
/// vertex centroid breaking ties (see `arrangement::labels`).
///
/// Guarantees on success:
/// * watertight: every undirected edge is used by exactly two loops, once in each direction;
/// * each face is one connected planar region: an outer loop counter-clockwise seen from
///   outside, then its holes; loops never cross (they may touch at a vertex);
/// * one vertex index per distinct exact point, each used by some face, and no vertex with
///   only two incident edges; `vertices` are the exact points rounded to `f64`;
/// * `face_plane[f]` is an input row of face `f`'s plane, one whose normal points out of
///   the solid when the input holds such a row.
///
/// Integer ranges: `|a|, |b|, |c|` up to about `2^20` and `|d|` up to about `2^34` are exact
/// in `i128`; every operation is checked, larger rows fail with [`CoreError::Overflow`].
///
/// Errors: [`CoreError::TooManyPlanes`] beyond [`MAX_PLANES`] distinct planes;
/// [`CoreError::InvalidInput`] for a row with `a = b = c = 0`, an empty grid shape, an
/// inside cell reaching the grid box (the planes do not enclose the solid) or inside cells
/// meeting along a non-manifold edge; [`CoreError::Internal`] if the result fails its own
/// watertightness check.
///
/// Cost: `k` planes make `O(k^3)` cells; splitting is `O(cells * vertices^2)` per plane,
/// labelling `O(bounding-box rows * planes)` per cell, the boundary `O(faces log faces)`.
pub fn build_facets(grid: &VoxelGrid, planes: &[[i64; 4]]) -> CoreResult<Facets> {
    build(grid, planes, None, MAX_CELLS, None).map(|b| b.facets)
}

/// [`build_facets`] where plane `n` only cuts the cells that meet `regions[n]` (in
/// practice its segment's box, widened by a few voxels): the local complex, whose size
/// grows with the planes that meet near each point rather than with the cube of all of
/// them, so any number of planes is accepted (up to [`MAX_CELLS`] cells).
///
/// The guarantees are those of [`build_facets`]: cells stay convex and tile the box, since
/// each cut splits a whole cell; where the two sides of a facet are cut differently, the
/// pieces are matched exactly and T-junctions are split, so the result is watertight.
pub fn build_facets_local(
    grid: &VoxelGrid,
    planes: &[[i64; 4]],
    regions: &[Region],
) -> CoreResult<Facets> {
    build_facets_limited(grid, planes, regions, MAX_CELLS)
}

/// [`build_facets_local`] with a limit of `max_cells` cells instead of
/// [`MAX_CELLS`] ([`CoreError::TooManyCells`] beyond).
pub fn build_facets_limited(
    grid: &VoxelGrid,
    planes: &[[i64; 4]],
    regions: &[Region],
    max_cells: usize,
) -> CoreResult<Facets> {
    build(grid, planes, Some(regions), max_cells, None).map(|b| b.facets)
}

/// [`build_facets_limited`] (or, without `regions`, [`build_facets`]) that keeps the
/// topology of the voxels: when the shells' total genus differs from `genus` (the genus of
/// the voxel surface, summed over its components), cells or groups of cells whose flip
/// changes the topology are flipped, least clearly labelled first, while a flip brings
/// the genus closer without adding shells, non-manifold edges or pinches (see
/// `repair::repair_topology`; 64 trials plus 8 per handle to restore, at most 4096, each
/// an update of the boundary where its cells change rather than a whole extraction).
/// Then, while the result has more solids than the voxels have bodies, a solid cut off
/// from its body (a thin limb whose cells the labels put outside) is joined back by a
/// path of outside cells that hold inside voxel centres, when that lowers the shells
/// without adding a non-manifold edge or pinch and leaves the genus no farther
/// (`repair::reconnect`). Last, small cells next to sliver faces (under four voxel faces
/// in area, where several planes meet near a point) are flipped when no voxel centre
/// they hold votes against it and the model gets fewer faces, no more slivers and keeps
/// its shells, genus and pinches (`slivers::repair_slivers`).
pub fn build_facets_keeping(
    grid: &VoxelGrid,
    planes: &[[i64; 4]],
    regions: Option<&[Region]>,
    max_cells: usize,
    genus: i64,
) -> CoreResult<Facets> {
    build(grid, planes, regions, max_cells, Some(genus)).map(|b| b.facets)
}

/// The distinct planes: `0..6` the grid box (`X = 0`, `X = 2 nx`, `Y = 0`, ...), then the
/// other input planes, all canonical; per distinct plane, its input rows and their sign.
struct PlaneSet {
    planes: Vec<[i64; 4]>,
    inputs: Vec<Vec<(u32, i8)>>,
    distinct_inputs: usize,
}

impl PlaneSet {
    fn new(shape: [usize; 3], rows: &[[i64; 4]]) -> CoreResult<PlaneSet> {
        let mut planes = Vec::new();
        for (axis, &n) in shape.iter().enumerate() {
            let extent = i64::try_from(n)
                .ok()
                .and_then(|n| n.checked_mul(2))
                .ok_or(CoreError::Overflow("grid box"))?;
            let mut p = [0i64; 4];
            p[axis] = 1;
            planes.push(p);
            p[3] = -extent;
            planes.push(p);
        }
        let mut inputs = vec![Vec::new(); 6];
        let mut index: std::collections::HashMap<[i64; 4], usize> =
            planes.iter().enumerate().map(|(n, &p)| (p, n)).collect();
        for (row, p) in rows.iter().enumerate() {
            let (c, sign) = canonical(p)?.ok_or_else(|| {
                CoreError::InvalidInput(format!("plane {row} has a zero normal: {p:?}"))
            })?;
            let n = *index.entry(c).or_insert_with(|| {
                planes.push(c);
                inputs.push(Vec::new());
                planes.len() - 1
            });
            let row = u32::try_from(row)
                .map_err(|_| CoreError::InvalidInput("too many planes".into()))?;
            inputs[n].push((row, sign));
        }
        let distinct_inputs = inputs.iter().filter(|l| !l.is_empty()).count();
        Ok(PlaneSet {
            planes,
            inputs,
            distinct_inputs,
        })
    }

    /// The input row for a face on plane `q` with outward normal `orient * n_q`.
    fn input_row(&self, q: usize, orient: i8) -> Option<u32> {
        let rows = &self.inputs[q];
        rows.iter()
            .find(|&&(_, s)| s == orient)
            .or(rows.first())
            .map(|&(r, _)| r)
    }
}

/// The result with what the tests inspect.
#[cfg_attr(not(test), allow(dead_code))]
struct Built {
    facets: Facets,
    /// The exact point of each output vertex (homogeneous, `W > 0`).
    exact: Vec<[i128; 4]>,
    cells: usize,
    inside_cells: usize,
}

/// The cell complex the repairs work on, as `build` made it: read-only while the labels
/// change.
struct Complex<'a> {
    /// The distinct planes that cut the cells (the grid box's six first).
    set: &'a PlaneSet,
    /// The convex cells of the arrangement.
    cells: &'a [arrangement::Cell],
    /// The cells by block, for [`cells_at`].
    index: &'a CellIndex,
    /// The convex polygons where two cells meet (or a cell and the outside of the box).
    pieces: &'a [overlay::Piece],
    /// Per cell, how many set and unset voxel centres it holds.
    counts: &'a [(u64, u64)],
    /// The exact vertices of the cells and pieces.
    vt: &'a Vertices,
    /// The voxels the cells are labelled by.
    grid: &'a VoxelGrid,
}

/// The labels of the cells of a [`Complex`] and the faces they make, changed by the repairs.
struct Labelling<'a> {
    /// The boundary, updated where cells change rather than extracted anew. It holds the
    /// labels of its last update: `inside`, except after the trials of `repair::keep_first`,
    /// where they are the last trial's (each trial updates it first, which is all the
    /// repairs need).
    surface: boundary::Boundary<'a>,
    /// Per cell, whether it is inside the solid.
    inside: Vec<bool>,
    /// The faces of `inside`.
    faces: Vec<boundary::Face>,
}

/// Rounds of non-manifold repair before the edge is reported (each round fixes every
/// non-manifold edge found; a flip can expose a new one next to it).
const MANIFOLD_REPAIRS: usize = 8;

/// Where inside cells meet only along edge `a b`, make the solid a manifold there: fill
/// the outside cell around the edge with the fewest voxel centres (then the smallest
/// volume), joining the two inside cells, as the surfel adjacency joins two set voxels
/// that share an edge (the set is 18-connected). `inside` are the labels of `complex`'s
/// cells (the labelling's, or a trial's).
fn flip_smallest_cell_around(
    a: u32,
    b: u32,
    complex: &Complex,
    inside: &mut [bool],
) -> CoreResult<()> {
    let planes = &complex.set.planes;
    let mut best: Option<(u64, f64, usize)> = None;
    for ci in cells_at(complex.cells, complex.index, &[a, b], planes, complex.vt)? {
        let cell = &complex.cells[ci];
        if inside[ci] {
            continue;
        }
        let centres = complex.counts[ci].0 + complex.counts[ci].1;
        let volume = arrangement::cell_volume(cell, planes, complex.vt)?;
        if best.is_none_or(|(c, v, _)| (centres, volume) < (c, v)) {
            best = Some((centres, volume, ci));
        }
    }
    if let Some((_, _, ci)) = best {
        inside[ci] = true;
    }
    Ok(())
}

/// Side of the blocks of [`CellIndex`] (doubled grid units), the most blocks a cell is
/// listed in (a wider cell, far from the surface, is looked at for every point), and the
/// tolerance of the bounding-box test of [`cells_at`].
const CELL_BLOCK: f64 = 16.0;
const CELL_BLOCKS: i64 = 512;
const BOX_TOLERANCE: f64 = 1e-6;

/// The cells by the blocks their bounding boxes (widened by [`BOX_TOLERANCE`]) meet, so
/// that [`cells_at`] looks at the cells near a point instead of all of them (a scan's
/// million cells took a tenth of a second a point, for every pinch and non-manifold edge
/// of every trial).
struct CellIndex {
    dims: [i64; 3],
    blocks: Vec<Vec<u32>>,
    wide: Vec<u32>,
}

impl CellIndex {
    fn new(cells: &[arrangement::Cell]) -> CellIndex {
        let extent = cells.iter().fold([0.0f64; 3], |e, c| {
            [e[0].max(c.hi[0]), e[1].max(c.hi[1]), e[2].max(c.hi[2])]
        });
        let dims = extent.map(|e| (e / CELL_BLOCK).floor() as i64 + 1);
        let mut index = CellIndex {
            dims,
            blocks: vec![Vec::new(); (dims[0] * dims[1] * dims[2]) as usize],
            wide: Vec::new(),
        };
        for (ci, cell) in cells.iter().enumerate() {
            let r: [(i64, i64); 3] = std::array::from_fn(|a| {
                (
                    index.block(cell.lo[a] - BOX_TOLERANCE, a),
                    index.block(cell.hi[a] + BOX_TOLERANCE, a),
                )
            });
            let blocks: i64 = r.iter().map(|&(lo, hi)| hi - lo + 1).product();
            if blocks > CELL_BLOCKS {
                index.wide.push(ci as u32);
                continue;
            }
            for z in r[2].0..=r[2].1 {
                for y in r[1].0..=r[1].1 {
                    for x in r[0].0..=r[0].1 {
                        let n = index.slot([x, y, z]);
                        index.blocks[n].push(ci as u32);
                    }
                }
            }
        }
        index
    }

    /// The block of coordinate `x` along `axis` (clamped to the box).
    fn block(&self, x: f64, axis: usize) -> i64 {
        ((x / CELL_BLOCK).floor() as i64).clamp(0, self.dims[axis] - 1)
    }

    fn slot(&self, b: [i64; 3]) -> usize {
        (b[0] + self.dims[0] * (b[1] + self.dims[1] * b[2])) as usize
    }

    /// The cells whose widened bounding box may hold point `x`, in index order: every cell
    /// whose box holds it is listed in its block (the block of a coordinate is monotone in
    /// it, so it lies between the blocks of the box's ends) or is wide.
    fn near(&self, x: &[f64; 3]) -> Vec<usize> {
        let b = self.slot(std::array::from_fn(|a| self.block(x[a], a)));
        let mut out: Vec<usize> = self.blocks[b]
            .iter()
            .chain(&self.wide)
            .map(|&c| c as usize)
            .collect();
        out.sort_unstable();
        out
    }
}

/// The cells whose closure holds every one of the vertices `points` (exactly), in index
/// order.
fn cells_at(
    cells: &[arrangement::Cell],
    index: &CellIndex,
    points: &[u32],
    planes: &[[i64; 4]],
    vt: &Vertices,
) -> CoreResult<Vec<usize>> {
    let mut out = Vec::new();
    let Some(&first) = points.first() else {
        return Ok((0..cells.len()).collect());
    };
    'cells: for ci in index.near(&vt.approx[first as usize]) {
        let cell = &cells[ci];
        for &v in points {
            let x = vt.approx[v as usize];
            if (0..3)
                .any(|a| x[a] < cell.lo[a] - BOX_TOLERANCE || x[a] > cell.hi[a] + BOX_TOLERANCE)
            {
                continue 'cells;
            }
        }
        for &v in points {
            if !cell.contains(&vt.coords[v as usize], planes)? {
                continue 'cells;
            }
        }
        out.push(ci);
    }
    Ok(out)
}

/// Rounds of pinch repair, the most voxel centres a cell may hold to be flipped, and the
/// most flips tried in all (a pinch left over is split into simple loops by the Python
/// side, so this only tidies the common cases).
const PINCH_REPAIRS: usize = 8;
const PINCH_CELL_CENTRES: u64 = 4;
const PINCH_TRIALS: usize = 8;

/// Defects a B-rep cannot take: vertices where a face touches itself, non-manifold edges.
fn defects(faces: &[boundary::Face]) -> usize {
    boundary::pinched_vertices(faces).len() + boundary::non_manifold_edges(faces).len()
}

/// Where a face touches itself at a vertex (a hole of the face meeting its outer boundary
/// there, or two parts of it meeting), try flipping each small cell at that vertex
/// (fewest voxel centres first, then smallest volume; at most [`PINCH_CELL_CENTRES`]
/// centres) and keep the first flip that lowers the number of defects without reaching
/// the grid box. Pinches no small flip removes are left to the caller. Each trial updates
/// `labelling.surface` where its cell changes (a whole extraction took a second on a
/// scan); on return `labelling.surface` holds the labels `labelling.inside` and
/// `labelling.faces` its faces.
fn repair_pinches(complex: &Complex, labelling: &mut Labelling) -> CoreResult<()> {
    let Complex {
        set,
        cells,
        index,
        counts,
        vt,
        ..
    } = *complex;
    let Labelling {
        surface,
        inside,
        faces,
    } = labelling;
    let planes = &set.planes;
    let mut trials = 0;
    'rounds: for _ in 0..PINCH_REPAIRS {
        let pinched = boundary::pinched_vertices(faces);
        if pinched.is_empty() {
            break;
        }
        let before = defects(faces);
        let mut repaired = false;
        'vertices: for v in pinched {
            let mut candidates = Vec::new();
            for ci in cells_at(cells, index, &[v], planes, vt)? {
                let centres = counts[ci].0 + counts[ci].1;
                if centres <= PINCH_CELL_CENTRES {
                    let volume = arrangement::cell_volume(&cells[ci], planes, vt)?;
                    candidates.push((centres, volume, ci));
                }
            }
            candidates.sort_by(|a, b| (a.0, a.1).partial_cmp(&(b.0, b.1)).unwrap_or(a.2.cmp(&b.2)));
            for (_, _, ci) in candidates {
                if trials == PINCH_TRIALS {
                    break 'rounds;
                }
                trials += 1;
                inside[ci] = !inside[ci];
                surface.update(inside)?;
                let trial = surface.faces();
                let enclosed = trial
                    .iter()
                    .all(|f| set.input_row(f.plane, f.orient).is_some());
                if enclosed && defects(&trial) < before {
                    *faces = trial;
                    repaired = true;
                    break 'vertices;
                }
                inside[ci] = !inside[ci];
            }
        }
        if !repaired {
            break;
        }
    }
    // The last trial may have been undone: the surface back to the labels kept.
    surface.update(inside)
}

/// The region of each distinct plane (the bounding box of its rows' regions, widened by
/// half a voxel against rounding; `None` everywhere without regions), and the order in
/// which the planes cut: widest region first, so the large faces shape the cells and the
/// small ones only refine them locally.
fn regions_and_order(
    set: &PlaneSet,
    regions: Option<&[Region]>,
) -> CoreResult<(Vec<Option<arrangement::Region>>, Vec<usize>)> {
    let n = set.planes.len();
    let mut out = vec![None; n];
    if let Some(regions) = regions {
        for (q, rows) in set.inputs.iter().enumerate().skip(6) {
            let mut r = [
                f64::INFINITY,
                f64::INFINITY,
                f64::INFINITY,
                -f64::INFINITY,
                -f64::INFINITY,
                -f64::INFINITY,
            ];
            for &(row, _) in rows {
                let g = regions
                    .get(row as usize)
                    .ok_or_else(|| CoreError::InvalidInput(format!("plane {row} has no region")))?;
                for a in 0..3 {
                    r[a] = r[a].min(g[a] as f64 - 1.0);
                    r[3 + a] = r[3 + a].max(g[3 + a] as f64 + 1.0);
                }
            }
            out[q] = Some(r);
        }
    }
    let volume = |r: &Option<arrangement::Region>| {
        r.map_or(f64::INFINITY, |r| {
            (0..3).map(|a| (r[3 + a] - r[a]).max(0.0)).product()
        })
    };
    let mut order: Vec<usize> = (6..n).collect();
    order.sort_by(|&p, &q| volume(&out[q]).total_cmp(&volume(&out[p])).then(p.cmp(&q)));
    Ok((out, order))
}

fn build(
    grid: &VoxelGrid,
    rows: &[[i64; 4]],
    regions: Option<&[Region]>,
    max_cells: usize,
    genus: Option<i64>,
) -> CoreResult<Built> {
    if grid.shape.contains(&0) {
        return Err(CoreError::InvalidInput(format!(
            "empty grid shape {:?}",
            grid.shape
        )));
    }
    let set = PlaneSet::new(grid.shape, rows)?;
    if regions.is_none() && set.distinct_inputs > MAX_PLANES {
        return Err(CoreError::TooManyPlanes {
            planes: set.distinct_inputs,
            limit: MAX_PLANES,
        });
    }
    if let Some(r) = regions {
        if r.len() != rows.len() {
            return Err(CoreError::InvalidInput(format!(
                "{} regions for {} planes",
                r.len(),
                rows.len()
            )));
        }
    }
    let empty = Built {
        facets: Facets::default(),
        exact: Vec::new(),
        cells: 0,
        inside_cells: 0,
    };
    if grid.count() == 0 {
        return Ok(empty);
    }
    let planes = &set.planes;
    let (cut_regions, order) = regions_and_order(&set, regions)?;
    let mut vt = Vertices::default();
    let cells = arrangement::build_cells(planes, &cut_regions, &order, max_cells, &mut vt)?;
    let counts = arrangement::count_centres(&cells, planes, grid)?;
    let pieces = overlay::pieces(&cells, planes, &mut vt)?;
    let inside = arrangement::labels(&cells, &counts, &pieces, planes, &vt, grid);
    // The repairs below change a few cells at a time: the boundary is updated where they
    // change instead of extracted anew (seconds on a scan, for each round and trial).
    let surface = boundary::Boundary::new(&pieces, cells.len(), &inside, planes, &vt)?;
    let index = CellIndex::new(&cells);
    let faces = surface.faces();
    let complex = Complex {
        set: &set,
        cells: &cells,
        index: &index,
        pieces: &pieces,
        counts: &counts,
        vt: &vt,
        grid,
    };
    let mut labelling = Labelling {
        surface,
        inside,
        faces,
    };
    for _ in 0..MANIFOLD_REPAIRS {
        let edges = boundary::non_manifold_edges(&labelling.faces);
        if edges.is_empty() {
            break;
        }
        for (a, b) in edges {
            flip_smallest_cell_around(a, b, &complex, &mut labelling.inside)?;
        }
        labelling.surface.update(&labelling.inside)?;
        labelling.faces = labelling.surface.faces();
    }
    repair_pinches(&complex, &mut labelling)?;
    if let Some(genus) = genus {
        repair::repair_topology(&complex, genus, &mut labelling)?;
        repair::reconnect(&complex, genus, &mut labelling)?;
        slivers::repair_slivers(&complex, &mut labelling)?;
    }
    let Labelling {
        inside, mut faces, ..
    } = labelling;
    if faces
        .iter()
        .any(|f| set.input_row(f.plane, f.orient).is_none())
    {
        return Err(CoreError::InvalidInput(
            "an inside cell reaches the grid box: the planes do not enclose the solid".into(),
        ));
    }
    boundary::remove_collinear(&mut faces, vt.coords.len())?;
    boundary::check_watertight(&faces, &vt)?;

    let mut remap = vec![u32::MAX; vt.coords.len()];
    let mut out = Facets::default();
    let mut exact = Vec::new();
    for face in &faces {
        let row = set
            .input_row(face.plane, face.orient)
            .ok_or_else(|| CoreError::Internal("a face without an input plane".into()))?;
        let loops = face
            .loops
            .iter()
            .map(|lp| {
                lp.iter()
                    .map(|&v| {
                        if remap[v as usize] == u32::MAX {
                            remap[v as usize] = out.vertices.len() as u32;
                            out.vertices.push(vt.approx[v as usize]);
                            exact.push(vt.coords[v as usize]);
                        }
                        remap[v as usize]
                    })
                    .collect()
            })
            .collect();
        out.faces.push(loops);
        out.face_plane.push(row);
    }
    Ok(Built {
        facets: out,
        exact,
        cells: cells.len(),
        inside_cells: inside.iter().filter(|&&b| b).count(),
    })
}
