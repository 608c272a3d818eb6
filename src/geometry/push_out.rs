//! The collision-aware correction after Procrustes: push the placed action cloud out of the
//! anchor cloud by small translations, from the two observed clouds only (no meshes, no
//! targets, no oracle).
//!
//! Each iteration takes every pair of a placed action point and an anchor point closer than
//! the clearance c and moves the cloud by `s · Σ w u / Σ w`: u the unit vector from the anchor
//! point to the action point, w = c − d, and s the largest shortfall `max (c − d)`, at most the
//! largest step. The mean vector is not normalised, so contacts that push opposite ways cancel
//! into a short move instead of a jump. It stops when nothing is closer than c, or after the
//! iteration budget.
//!
//! Every quantity is a continuous function of the two clouds (a pair's weight goes to 0 as it
//! leaves the clearance, and there is no arg-max over iterates or neighbours), and depends
//! only on distances and difference vectors, so the push commutes with rigid motions of the
//! scene up to float rounding: the whole `Predictor` stays SE(3) bi-equivariant. (The
//! yardstick's rule, nearest neighbours and the best of 20 iterates, is not continuous: a
//! rounding-level change of the input flipped its choice by millimetres.)

use super::distinct::on_distinct_poses;
use crate::model::config::PushOutConfig;
use crate::model::lanes::with_avx2;
use nalgebra::{Isometry3, Point3, Translation3, Vector3};
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// What the push did to one placement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PushOut {
    /// The cross-pose before the push (`placed_from_observed`, world frame).
    pub before: Isometry3<f64>,
    /// The cross-pose after it: `Translation(moved) · before`.
    pub after: Isometry3<f64>,
    /// The translation applied, world frame, metres.
    pub moved_m: Vector3<f64>,
    /// Smallest placed-action-to-anchor distance before, metres, capped at the clearance.
    pub min_distance_before_m: f64,
    /// The same after, metres, capped at the clearance.
    pub min_distance_after_m: f64,
    /// Iterations run (0: the placement was already clear).
    pub iterations: usize,
}

/// FxHash-style mixing for the three cell coordinates: the std SipHash was most of the push's
/// time (27 lookups per point per pass). Deterministic; the keys come from our own grid, so
/// hash flooding is not a concern.
#[derive(Clone, Copy, Default)]
struct CellHasher(u64);

impl Hasher for CellHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(u64::from(b));
        }
    }
    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
    fn write_i64(&mut self, v: i64) {
        self.write_u64(v as u64);
    }
}

type Cell = (i64, i64, i64);

/// The observed anchor cloud hashed into cubic cells of the clearance's size, for radius
/// queries: built once per observation and shared by the K placements (world frame, metres).
/// The points of a cell are stored together, in their input order, so every query visits the
/// same points in the same order as a scan of the input would: the result does not depend on
/// how the grid is laid out.
pub struct AnchorGrid {
    cell_m: f64,
    /// Cell → the range of points (indices into `xs`, `ys`, `zs`) it holds.
    cells: CellMap,
    /// The anchor points grouped by cell, `[N_B]`, world frame, metres, by axis (point i is
    /// `(xs[i], ys[i], zs[i])`), for [`distances`].
    xs: Vec<f64>,
    ys: Vec<f64>,
    zs: Vec<f64>,
    /// The occupied cells of a grid [`COARSE`] times coarser: a point with no occupied coarse
    /// cell around it is far from every anchor point, and the push can skip it for a while.
    coarse: CellMap,
}

/// Most cells a [`CellMap`] lays out densely (16 MiB of ranges); a larger bounding box (a
/// cloud with far outliers) is hashed instead.
const MAX_DENSE_CELLS: usize = 1 << 21;

/// Occupied cells → a range `(start, end)`: an array over the occupied cells' bounding box
/// (a lookup is an index computation, 27 per point per pass), or a hash map where that box
/// would be too large. Both answer every query alike.
enum CellMap {
    Dense {
        /// The bounding box's lowest cell.
        origin: Cell,
        /// The box's size in cells per axis.
        dims: [usize; 3],
        /// Row-major over the box, x slowest; `(0, 0)` for an empty cell.
        ranges: Vec<(u32, u32)>,
    },
    Sparse(HashMap<Cell, (u32, u32), BuildHasherDefault<CellHasher>>),
}

impl CellMap {
    /// The map of `entries` (distinct cells, non-empty ranges); dense when its box holds at
    /// most `max_dense` cells.
    fn new(entries: &[(Cell, (u32, u32))], max_dense: usize) -> Self {
        let sparse = || CellMap::Sparse(entries.iter().copied().collect());
        let Some(&(first, _)) = entries.first() else {
            return sparse();
        };
        let (mut lo, mut hi) = (first, first);
        for &((x, y, z), _) in entries {
            lo = (lo.0.min(x), lo.1.min(y), lo.2.min(z));
            hi = (hi.0.max(x), hi.1.max(y), hi.2.max(z));
        }
        // Extents in i128: saturated keys (±i64::MAX) must not overflow.
        let extent = |a: i64, b: i64| usize::try_from(i128::from(b) - i128::from(a) + 1).ok();
        let dims = match (extent(lo.0, hi.0), extent(lo.1, hi.1), extent(lo.2, hi.2)) {
            (Some(x), Some(y), Some(z)) => [x, y, z],
            _ => return sparse(),
        };
        let total = dims[0]
            .checked_mul(dims[1])
            .and_then(|n| n.checked_mul(dims[2]))
            .filter(|&n| n <= max_dense);
        let Some(total) = total else {
            return sparse();
        };
        let mut ranges = vec![(0, 0); total];
        for &(k, r) in entries {
            if let Some(i) = dense_index(lo, dims, k) {
                ranges[i] = r;
            }
        }
        CellMap::Dense {
            origin: lo,
            dims,
            ranges,
        }
    }

    /// The range of cell `k`, `None` when it holds no point.
    #[inline]
    fn get(&self, k: Cell) -> Option<(u32, u32)> {
        match self {
            CellMap::Dense {
                origin,
                dims,
                ranges,
            } => dense_index(*origin, *dims, k)
                .map(|i| ranges[i])
                .filter(|r| r.0 != r.1),
            CellMap::Sparse(map) => map.get(&k).copied(),
        }
    }
}

/// Index of cell `k` in a dense box at `origin` of `dims` cells, `None` outside it.
#[inline]
fn dense_index(origin: Cell, dims: [usize; 3], k: Cell) -> Option<usize> {
    let axis = |v: i64, o: i64, n: usize| {
        let d = v.checked_sub(o)?;
        usize::try_from(d).ok().filter(|&d| d < n)
    };
    let x = axis(k.0, origin.0, dims[0])?;
    let y = axis(k.1, origin.1, dims[1])?;
    let z = axis(k.2, origin.2, dims[2])?;
    Some((x * dims[1] + y) * dims[2] + z)
}

/// How many fine cells make one coarse cell, per axis.
const COARSE: f64 = 4.0;

/// A lower bound on the distance from `p` to any point outside the 3 × 3 × 3 block of cells of
/// size `cell_m` around p's cell: at least `cell_m`.
fn block_cover(cell_m: f64, p: &Point3<f64>) -> f64 {
    let mut cover = f64::INFINITY;
    for k in 0..3 {
        let lo = ((p[k] / cell_m).floor() - 1.0) * cell_m;
        cover = cover.min(p[k] - lo).min(lo + 3.0 * cell_m - p[k]);
    }
    cover.max(0.0)
}

impl AnchorGrid {
    fn key(cell_m: f64, p: &Point3<f64>) -> Cell {
        // `as` saturates on huge or non-finite values: never a panic.
        (
            (p.x / cell_m).floor() as i64,
            (p.y / cell_m).floor() as i64,
            (p.z / cell_m).floor() as i64,
        )
    }

    /// The grid of `anchor_m` (world frame, metres) for queries of radius `clearance_m`.
    pub fn new(anchor_m: &[Point3<f32>], clearance_m: f64) -> Self {
        Self::with_dense_limit(anchor_m, clearance_m, MAX_DENSE_CELLS)
    }

    /// [`AnchorGrid::new`] with cell maps dense up to `max_dense` cells (0: always hashed).
    fn with_dense_limit(anchor_m: &[Point3<f32>], clearance_m: f64, max_dense: usize) -> Self {
        let cell_m = clearance_m;
        let mut by_cell: HashMap<Cell, Vec<u32>, BuildHasherDefault<CellHasher>> =
            HashMap::default();
        let mut order: Vec<Cell> = Vec::new();
        for (i, p) in anchor_m.iter().enumerate() {
            let k = Self::key(cell_m, &p.cast::<f64>());
            by_cell
                .entry(k)
                .or_insert_with(|| {
                    order.push(k);
                    Vec::new()
                })
                .push(i as u32);
        }
        // Cells in lexicographic order of their keys, the order `within` visits a block in:
        // then ascending point indices are the visiting order of any query (what the
        // neighbour lists of `contacts` rely on). The queries do not depend on the layout.
        order.sort_unstable();
        let mut cells = Vec::with_capacity(order.len());
        let mut points = Vec::with_capacity(anchor_m.len());
        for k in order {
            let ids = &by_cell[&k];
            let start = points.len() as u32;
            points.extend(ids.iter().map(|&i| anchor_m[i as usize].cast::<f64>()));
            cells.push((k, (start, points.len() as u32)));
        }
        // Only occupancy matters for the coarse cells: each gets the non-empty range (0, 1).
        let mut coarse: Vec<(Cell, (u32, u32))> = points
            .iter()
            .map(|p| (Self::key(cell_m * COARSE, p), (0, 1)))
            .collect();
        coarse.sort_unstable_by_key(|e| e.0);
        coarse.dedup_by_key(|e| e.0);
        Self {
            cell_m,
            cells: CellMap::new(&cells, max_dense),
            xs: points.iter().map(|p| p.x).collect(),
            ys: points.iter().map(|p| p.y).collect(),
            zs: points.iter().map(|p| p.z).collect(),
            coarse: CellMap::new(&coarse, max_dense),
        }
    }

    /// Whether some anchor point may lie within `cell_m · COARSE` of `p`: false guarantees
    /// none does closer than [`block_cover`] at the coarse size.
    fn coarse_near(&self, p: &Point3<f64>) -> bool {
        let (x, y, z) = Self::key(self.cell_m * COARSE, p);
        (-1..=1i64).any(|dx| {
            (-1..=1i64).any(|dy| {
                (-1..=1i64).any(|dz| {
                    self.coarse
                        .get((
                            x.saturating_add(dx),
                            y.saturating_add(dy),
                            z.saturating_add(dz),
                        ))
                        .is_some()
                })
            })
        })
    }

    /// Calls `f(d, q)` for every anchor point q closer than the clearance to `p` (distance d),
    /// in input order per cell. Returns a lower bound on p's distance to every anchor point.
    /// The plain 27-cell scan: the tests' reference for the neighbour lists of `contacts`.
    #[cfg(test)]
    fn within(&self, p: &Point3<f64>, mut f: impl FnMut(f64, &Point3<f64>)) -> f64 {
        let mut nearest = block_cover(self.cell_m, p);
        self.for_each_in_block(p, 1, |q| {
            let d = (p - q).norm();
            nearest = nearest.min(d);
            if d < self.cell_m {
                f(d, q);
            }
        });
        nearest
    }

    /// Appends to `out` every anchor point closer than `radius_m` to `p`, in ascending index
    /// (into `xs`, `ys`, `zs`): the order a 27-cell scan of the points within the clearance
    /// visits them in (cells lexicographically, then input order). `scratch` holds a run's
    /// distances.
    fn gather(&self, p: &Point3<f64>, radius_m: f64, out: &mut Near, scratch: &mut Vec<f64>) {
        let reach = (radius_m / self.cell_m).ceil().max(1.0) as i64;
        self.for_each_run_in_block(p, reach, |start, end| {
            let run = start as usize..end as usize;
            scratch.resize(run.len(), 0.0);
            let (xs, ys, zs) = (&self.xs[run.clone()], &self.ys[run.clone()], &self.zs[run]);
            distances([p.x, p.y, p.z], xs, ys, zs, scratch);
            for (i, &d) in scratch.iter().enumerate() {
                if d < radius_m {
                    out.xs.push(xs[i]);
                    out.ys.push(ys[i]);
                    out.zs.push(zs[i]);
                }
            }
        });
    }

    /// Calls `f(start, end)` for the points `start..end` (indices into `xs`, `ys`, `zs`) of the
    /// cells within `reach` cells of p's cell per axis, in the order a per-cell scan visits them
    /// (cells lexicographically, then input order): one call per column of cells along z in a
    /// dense map (the cells of a column are adjacent in the map, and their points adjacent in
    /// `xs`, `ys`, `zs`, since both follow the cells' lexicographic order), one per occupied cell
    /// in a hashed one.
    fn for_each_run_in_block(&self, p: &Point3<f64>, reach: i64, mut f: impl FnMut(u32, u32)) {
        let (x, y, z) = Self::key(self.cell_m, p);
        for dx in -reach..=reach {
            for dy in -reach..=reach {
                let (cx, cy) = (x.saturating_add(dx), y.saturating_add(dy));
                match &self.cells {
                    CellMap::Dense {
                        origin,
                        dims,
                        ranges,
                    } => {
                        // The column's cells z − reach ..= z + reach, clamped to the box (in
                        // i128: keys may be saturated).
                        let Some(column) = dense_index(*origin, *dims, (cx, cy, origin.2)) else {
                            continue;
                        };
                        let lo = (i128::from(z) - i128::from(reach) - i128::from(origin.2)).max(0);
                        let hi = (i128::from(z) + i128::from(reach) - i128::from(origin.2))
                            .min(dims[2] as i128 - 1);
                        if lo > hi {
                            continue;
                        }
                        let cells = &ranges[column + lo as usize..=column + hi as usize];
                        let (mut start, mut end) = (u32::MAX, 0);
                        for &(s, e) in cells.iter().filter(|r| r.0 != r.1) {
                            start = start.min(s);
                            end = end.max(e);
                        }
                        if start < end {
                            f(start, end);
                        }
                    }
                    CellMap::Sparse(_) => {
                        for dz in -reach..=reach {
                            if let Some((s, e)) = self.cells.get((cx, cy, z.saturating_add(dz))) {
                                f(s, e);
                            }
                        }
                    }
                }
            }
        }
    }

    /// Calls `f(q)` for every anchor point q in the cells within `reach` cells of p's cell per
    /// axis: cells lexicographically, then input order. The plain per-cell scan: the tests'
    /// reference for the runs above.
    #[cfg(test)]
    fn for_each_in_block(&self, p: &Point3<f64>, reach: i64, mut f: impl FnMut(&Point3<f64>)) {
        let (x, y, z) = Self::key(self.cell_m, p);
        for dx in -reach..=reach {
            for dy in -reach..=reach {
                for dz in -reach..=reach {
                    let k = (
                        x.saturating_add(dx),
                        y.saturating_add(dy),
                        z.saturating_add(dz),
                    );
                    let Some((start, end)) = self.cells.get(k) else {
                        continue;
                    };
                    for i in start as usize..end as usize {
                        f(&Point3::new(self.xs[i], self.ys[i], self.zs[i]));
                    }
                }
            }
        }
    }
}

/// How far (in clearances) beyond the clearance a placed point's neighbour list reaches: the
/// list stays complete until the cloud has moved this far from where it was gathered.
const NEAR_REACH: f64 = 0.5;

/// A placed point's neighbour list: the anchor points within `c · (1 + NEAR_REACH)` of it at
/// the offset `at`, in ascending index into the grid's points, their coordinates stored by axis
/// (world frame, metres) so that [`distances`] reads them four at a time.
#[derive(Clone, Default)]
struct Near {
    at: Option<Vector3<f64>>,
    xs: Vec<f64>,
    ys: Vec<f64>,
    zs: Vec<f64>,
}

impl Near {
    fn clear(&mut self) {
        self.xs.clear();
        self.ys.clear();
        self.zs.clear();
    }
}

with_avx2! {
    /// `ds[i] = |p − q_i|` for the points `q_i = (xs[i], ys[i], zs[i])` (metres), and the least
    /// of them (`+∞` for none). Computed as nalgebra's `(p − q).norm()` is,
    /// `√((dx² + dy²) + dz²)`, so the bits are the same; four points at a time (the AVX2 copy
    /// runs them in one vector; the minimum does not depend on the order).
    fn distances(p: [f64; 3], xs: &[f64], ys: &[f64], zs: &[f64], ds: &mut [f64]) -> f64 {
        const WIDTH: usize = 4;
        let distance = |x: f64, y: f64, z: f64| {
            let (dx, dy, dz) = (p[0] - x, p[1] - y, p[2] - z);
            (dx * dx + dy * dy + dz * dz).sqrt()
        };
        let full = ds.len() / WIDTH * WIDTH;
        let (ds_full, ds_tail) = ds.split_at_mut(full);
        let mut least = [f64::INFINITY; WIDTH];
        for (((d, x), y), z) in ds_full
            .chunks_exact_mut(WIDTH)
            .zip(xs.chunks_exact(WIDTH))
            .zip(ys.chunks_exact(WIDTH))
            .zip(zs.chunks_exact(WIDTH))
        {
            for l in 0..WIDTH {
                let v = distance(x[l], y[l], z[l]);
                d[l] = v;
                least[l] = if v < least[l] { v } else { least[l] };
            }
        }
        let mut nearest = least.into_iter().fold(f64::INFINITY, f64::min);
        for (i, d) in ds_tail.iter_mut().enumerate() {
            *d = distance(xs[full + i], ys[full + i], zs[full + i]);
            nearest = nearest.min(*d);
        }
        nearest
    }
}

/// Per placed point: a lower bound on its distance to the anchor cloud, valid at the offset it
/// was measured at. A point whose bound, less the distance moved since, is still at least the
/// clearance has no pair within it and is skipped (exactly: it would contribute nothing).
#[derive(Clone, Copy)]
struct Bound {
    free_m: f64,
    at: Vector3<f64>,
}

/// Slack for the triangle inequality in floating point, metres.
const BOUND_SLACK_M: f64 = 1e-9;

/// One pass over the placed points: the smallest distance (capped at the clearance), the mean
/// push direction `Σ w u / Σ w` (w = c − d) over the pairs closer than c (length ≤ 1), and the
/// largest shortfall `c − d`.
///
/// `bounds` (one per placed point) skip the points that cannot be within c, and `nears` (one
/// per placed point) hold each remaining point's neighbour list, gathered again once the cloud
/// has moved `c · NEAR_REACH` from where it was gathered. The sums visit the remaining pairs in
/// the same order as a full 27-cell scan of each point, with the same arithmetic, so the
/// result is bit-identical to one. `scratch` holds one list's distances at a time (reused, so
/// a pass allocates nothing).
fn contacts(
    grid: &AnchorGrid,
    placed: &[Point3<f64>],
    bounds: &mut [Bound],
    nears: &mut [Near],
    scratch: &mut Vec<f64>,
    offset: &Vector3<f64>,
    c: f64,
) -> (f64, Vector3<f64>, f64) {
    let reach_m = c * NEAR_REACH;
    let mut min_d = c;
    let mut dir = Vector3::zeros();
    let mut total_w = 0.0;
    for ((p, bound), near) in placed.iter().zip(bounds.iter_mut()).zip(nears.iter_mut()) {
        if bound.free_m - (offset - bound.at).norm() >= c + BOUND_SLACK_M {
            continue;
        }
        let p = p + offset;
        bound.at = *offset;
        // Moved since the list was gathered; a list more than the reach behind is gathered
        // again (the slack keeps the triangle inequality safe in floating point), unless no
        // anchor point is near at all. A list still valid is complete without that check.
        let moved_m = near.at.map(|at| (offset - at).norm());
        let moved_m = match moved_m.filter(|&m| m <= reach_m - BOUND_SLACK_M) {
            Some(m) => m,
            None if !grid.coarse_near(&p) => {
                bound.free_m = block_cover(grid.cell_m * COARSE, &p);
                near.at = None;
                continue;
            }
            None => {
                near.clear();
                grid.gather(&p, c + reach_m, near, scratch);
                near.at = Some(*offset);
                0.0
            }
        };
        // Every point left out of the list is at least this far now.
        let left_out_m = c + reach_m - moved_m - BOUND_SLACK_M;
        scratch.resize(near.xs.len(), 0.0);
        let nearest = distances([p.x, p.y, p.z], &near.xs, &near.ys, &near.zs, scratch);
        // The pairs within c, in list order (the sums' order).
        for (i, &d) in scratch.iter().enumerate() {
            if d < c {
                min_d = min_d.min(d);
                if d > 1e-12 {
                    let q = Point3::new(near.xs[i], near.ys[i], near.zs[i]);
                    dir += (p - q) * ((c - d) / d);
                    total_w += c - d;
                }
            }
        }
        bound.free_m = left_out_m.min(nearest).max(0.0);
    }
    if total_w > 0.0 {
        dir /= total_w;
    }
    (min_d, dir, c - min_d)
}

/// Pushes `action_m` (the observed action cloud, world frame), placed by
/// `placed_from_observed`, out of `anchor_m` (the observed anchor cloud, world frame) to the
/// configured clearance. Bounded time: at most `iterations` passes over the action points, each
/// a 27-cell lookup per point.
pub fn push_out(
    action_m: &[Point3<f32>],
    anchor_m: &[Point3<f32>],
    placed_from_observed: &Isometry3<f64>,
    config: &PushOutConfig,
) -> PushOut {
    let grid = AnchorGrid::new(anchor_m, config.clearance_m);
    push_out_in(&grid, action_m, placed_from_observed, config)
}

/// [`push_out`] for each of `placements_from_observed`, with one grid for all of them, each
/// distinct placement pushed once, split over the available cores. The result is the same as
/// calling [`push_out`] on each in turn, bit for bit (each placement is computed alone, in the
/// same order of operations).
pub fn push_out_all(
    action_m: &[Point3<f32>],
    anchor_m: &[Point3<f32>],
    placements_from_observed: &[Isometry3<f64>],
    config: &PushOutConfig,
) -> Vec<PushOut> {
    on_distinct_poses(placements_from_observed, |distinct| {
        push_out_distinct(action_m, anchor_m, distinct, config)
    })
}

/// [`push_out_all`] without the deduplication.
fn push_out_distinct(
    action_m: &[Point3<f32>],
    anchor_m: &[Point3<f32>],
    placements_from_observed: &[Isometry3<f64>],
    config: &PushOutConfig,
) -> Vec<PushOut> {
    let grid = AnchorGrid::new(anchor_m, config.clearance_m);
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .clamp(1, placements_from_observed.len().max(1));
    let per = placements_from_observed.len().div_ceil(threads).max(1);
    let grid = &grid;
    std::thread::scope(|scope| {
        let handles: Vec<_> = placements_from_observed
            .chunks(per)
            .map(|chunk| {
                scope.spawn(move || {
                    chunk
                        .iter()
                        .map(|t| push_out_in(grid, action_m, t, config))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| match h.join() {
                Ok(v) => v,
                // The push has no panicking path; re-raise if one ever appears.
                Err(payload) => std::panic::resume_unwind(payload),
            })
            .collect()
    })
}

/// [`push_out`] against a prebuilt grid of the anchor cloud (its clearance is the grid's).
pub fn push_out_in(
    grid: &AnchorGrid,
    action_m: &[Point3<f32>],
    placed_from_observed: &Isometry3<f64>,
    config: &PushOutConfig,
) -> PushOut {
    let c = grid.cell_m;
    let placed: Vec<Point3<f64>> = action_m
        .iter()
        .map(|p| placed_from_observed * p.cast::<f64>())
        .collect();
    let mut offset = Vector3::zeros();
    let mut bounds = vec![
        Bound {
            free_m: 0.0,
            at: offset,
        };
        placed.len()
    ];
    let mut nears = vec![Near::default(); placed.len()];
    let mut scratch = Vec::new();
    let mut pass = |offset: &Vector3<f64>| {
        contacts(
            grid,
            &placed,
            &mut bounds,
            &mut nears,
            &mut scratch,
            offset,
            c,
        )
    };
    let (d0, mut dir, mut shortfall) = pass(&offset);
    let mut d_now = d0;
    let mut iterations = 0;
    while iterations < config.iterations && shortfall > 0.0 {
        if dir.norm() < 1e-9 {
            break; // enclosed evenly: no direction to push in
        }
        offset += dir * shortfall.min(config.max_step_m);
        iterations += 1;
        (d_now, dir, shortfall) = pass(&offset);
    }
    PushOut {
        before: *placed_from_observed,
        after: Translation3::from(offset) * placed_from_observed,
        moved_m: offset,
        min_distance_before_m: d0,
        min_distance_after_m: d_now,
        iterations,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plane(z: f32, spacing: f32, n: i32) -> Vec<Point3<f32>> {
        let mut v = Vec::new();
        for i in -n..=n {
            for j in -n..=n {
                v.push(Point3::new(i as f32 * spacing, j as f32 * spacing, z));
            }
        }
        v
    }

    #[test]
    fn a_cloud_sunk_into_a_plane_is_pushed_out_along_its_normal() {
        // Anchor: a plane at z = 0, 3 mm spacing. Action: a small patch 2 mm above it, placed
        // 3 mm down by T (so 1 mm below the plane).
        let anchor = plane(0.0, 0.003, 10);
        let action = plane(0.002, 0.003, 3);
        let t = Isometry3::translation(0.0, 0.0, -0.003);
        let cfg = PushOutConfig::default();
        let r = push_out(&action, &anchor, &t, &cfg);
        assert!(r.min_distance_before_m < 0.002, "{r:?}");
        assert!(r.min_distance_after_m > r.min_distance_before_m, "{r:?}");
        // Mostly along the normal; the cloud starts below the plane, and pushing down gets
        // it clear as well: either way the move is vertical.
        assert!(r.moved_m.z.abs() > 5.0 * r.moved_m.xy().norm(), "{r:?}");
        assert!(r.iterations >= 1);
        assert!((r.after.translation.vector - (t.translation.vector + r.moved_m)).norm() < 1e-12);
    }

    #[test]
    fn the_distances_are_nalgebras_norms_bit_for_bit_in_both_copies() {
        // 4k + 3 points (the vector body and the tail), spread over a metre and very close.
        let qs: Vec<Point3<f64>> = (0..23)
            .map(|i| {
                let t = f64::from(i) * 0.731;
                let scale = if i % 3 == 0 { 1e-4 } else { 0.5 };
                Point3::new(
                    scale * t.sin(),
                    scale * (1.7 * t).cos(),
                    scale * (0.3 * t).sin(),
                )
            })
            .collect();
        let p = Point3::new(0.0123, -0.0456, 0.0789);
        let axis = |k: usize| -> Vec<f64> { qs.iter().map(|q| q[k]).collect() };
        let (xs, ys, zs) = (axis(0), axis(1), axis(2));
        let run = || {
            let mut ds = vec![0.0; qs.len()];
            let nearest = distances([p.x, p.y, p.z], &xs, &ys, &zs, &mut ds);
            (ds, nearest)
        };
        let (ds, nearest) = run();
        let norms: Vec<f64> = qs.iter().map(|q| (p - q).norm()).collect();
        assert_eq!(ds, norms);
        assert_eq!(nearest, norms.iter().copied().fold(f64::INFINITY, f64::min));
        assert_eq!(distances([0.0; 3], &[], &[], &[], &mut []), f64::INFINITY);
        match crate::model::lanes::both_copies(run) {
            Some((wide, base)) => assert_eq!(wide, base),
            None => eprintln!("no AVX2 on this CPU: one copy only, nothing to compare"),
        }
    }

    #[test]
    fn the_push_is_the_same_in_both_copies() {
        let anchor = post_column();
        let action = plane(0.0, 0.004, 12);
        let cfg = PushOutConfig::wide();
        let grid = AnchorGrid::new(&anchor, cfg.clearance_m);
        let pose = Isometry3::new(
            Vector3::new(0.003, -0.002, 0.1),
            Vector3::new(0.2, 0.1, 0.7),
        );
        let run = || push_out_in(&grid, &action, &pose, &cfg);
        assert!(run().iterations > 0, "the pose must need a push");
        match crate::model::lanes::both_copies(run) {
            Some((wide, base)) => assert_eq!(wide, base),
            None => eprintln!("no AVX2 on this CPU: one copy only, nothing to compare"),
        }
    }

    #[test]
    fn a_clear_placement_is_not_moved() {
        let anchor = plane(0.0, 0.003, 10);
        let action = plane(0.05, 0.003, 3);
        let t = Isometry3::identity();
        let r = push_out(&action, &anchor, &t, &PushOutConfig::default());
        assert_eq!(r.iterations, 0);
        assert_eq!(r.moved_m, Vector3::zeros());
        assert_eq!(r.after, t);
        assert_eq!(
            r.min_distance_before_m,
            PushOutConfig::default().clearance_m
        );
    }

    #[test]
    fn the_move_is_bounded_by_the_iterations_and_largest_step() {
        let anchor = plane(0.0, 0.003, 10);
        let action = plane(0.0, 0.003, 3);
        let cfg = PushOutConfig::default();
        let r = push_out(&action, &anchor, &Isometry3::identity(), &cfg);
        assert!(r.iterations <= cfg.iterations);
        assert!(r.moved_m.norm() <= cfg.max_step_m * cfg.iterations as f64 + 1e-12);
    }

    #[test]
    fn the_grid_finds_exactly_the_points_within_the_clearance() {
        let anchor: Vec<Point3<f32>> = (0..400)
            .map(|i| {
                let t = i as f32 * 0.37;
                Point3::new(
                    0.03 * t.sin(),
                    0.03 * (1.3 * t).cos(),
                    0.0005 * i as f32 % 0.04,
                )
            })
            .collect();
        let grid = AnchorGrid::new(&anchor, 0.006);
        let mut hits = 0;
        for q in [
            Point3::new(0.0, 0.0, 0.01),
            Point3::new(0.02, -0.01, 0.03),
            Point3::new(-0.029, 0.0, 0.0),
            Point3::new(0.0, 0.03, 0.0),
        ] {
            let mut found = Vec::new();
            let bound = grid.within(&q, |d, _| found.push(d));
            let nearest = anchor
                .iter()
                .map(|a| (q - a.cast::<f64>()).norm())
                .fold(f64::INFINITY, f64::min);
            assert!(bound <= nearest, "{bound} > {nearest}");
            if !grid.coarse_near(&q) {
                assert!(block_cover(0.006 * COARSE, &q) <= nearest);
            }
            let mut brute: Vec<f64> = anchor
                .iter()
                .map(|a| (q - a.cast::<f64>()).norm())
                .filter(|&d| d < 0.006)
                .collect();
            found.sort_by(f64::total_cmp);
            brute.sort_by(f64::total_cmp);
            assert_eq!(found, brute);
            hits += brute.len();
        }
        assert!(hits > 0, "the queries must meet some points");
    }

    /// The push without the distance bounds: every placed point queried every iteration.
    fn push_without_bounds(
        grid: &AnchorGrid,
        action_m: &[Point3<f32>],
        pose: &Isometry3<f64>,
        config: &PushOutConfig,
    ) -> PushOut {
        let c = grid.cell_m;
        let placed: Vec<Point3<f64>> = action_m.iter().map(|p| pose * p.cast::<f64>()).collect();
        let pass = |offset: &Vector3<f64>| {
            let (mut min_d, mut dir, mut total_w) = (c, Vector3::zeros(), 0.0);
            for p in &placed {
                let p = p + offset;
                grid.within(&p, |d, q| {
                    min_d = min_d.min(d);
                    if d > 1e-12 {
                        dir += (p - q) * ((c - d) / d);
                        total_w += c - d;
                    }
                });
            }
            if total_w > 0.0 {
                dir /= total_w;
            }
            (min_d, dir, c - min_d)
        };
        let mut offset = Vector3::zeros();
        let (d0, mut dir, mut shortfall) = pass(&offset);
        let (mut d_now, mut iterations) = (d0, 0);
        while iterations < config.iterations && shortfall > 0.0 && dir.norm() >= 1e-9 {
            offset += dir * shortfall.min(config.max_step_m);
            iterations += 1;
            (d_now, dir, shortfall) = pass(&offset);
        }
        PushOut {
            before: *pose,
            after: Translation3::from(offset) * pose,
            moved_m: offset,
            min_distance_before_m: d0,
            min_distance_after_m: d_now,
            iterations,
        }
    }

    /// 3000 anchor points on a post-like column: radius 1 cm, 30 cm tall.
    fn post_column() -> Vec<Point3<f32>> {
        (0..3000)
            .map(|i| {
                let t = i as f32 * 0.61;
                let z = (i as f32 * 0.00011) % 0.3;
                Point3::new(0.01 * t.cos(), 0.01 * t.sin(), z)
            })
            .collect()
    }

    #[test]
    fn skipping_far_points_changes_nothing_bit_for_bit() {
        // A post-like column of anchor points and a wide action patch sunk into it, plus a
        // far part that the bounds skip.
        let anchor = post_column();
        let mut action = plane(0.0, 0.004, 12);
        action.extend(
            plane(0.0, 0.01, 4)
                .into_iter()
                .map(|p| p + Vector3::new(0.3, 0.0, 0.0)),
        );
        let cfg = PushOutConfig::wide();
        let grid = AnchorGrid::new(&anchor, cfg.clearance_m);
        let mut moved = 0;
        for (i, z) in [0.05, 0.1, 0.2, 0.31, 0.5].into_iter().enumerate() {
            let pose = Isometry3::new(
                Vector3::new(0.004 * i as f64, -0.003, z),
                Vector3::new(0.3, 0.1 * i as f64, 0.7),
            );
            let fast = push_out_in(&grid, &action, &pose, &cfg);
            let slow = push_without_bounds(&grid, &action, &pose, &cfg);
            assert_eq!(fast, slow, "pose {i}");
            moved += usize::from(fast.iterations > 0);
        }
        assert!(moved >= 3, "most poses must need a push ({moved})");
    }

    #[test]
    fn the_dense_and_the_hashed_grid_push_alike_bit_for_bit() {
        let anchor = post_column();
        let action = plane(0.0, 0.004, 12);
        let cfg = PushOutConfig::wide();
        let dense = AnchorGrid::new(&anchor, cfg.clearance_m);
        let hashed = AnchorGrid::with_dense_limit(&anchor, cfg.clearance_m, 0);
        assert!(matches!(dense.cells, CellMap::Dense { .. }));
        assert!(matches!(dense.coarse, CellMap::Dense { .. }));
        assert!(matches!(hashed.cells, CellMap::Sparse(_)));
        let mut moved = 0;
        for i in 0..8 {
            let pose = Isometry3::new(
                Vector3::new(0.003 * i as f64, -0.002, 0.04 * i as f64),
                Vector3::new(0.2 * i as f64, 0.1, 0.7),
            );
            let a = push_out_in(&dense, &action, &pose, &cfg);
            assert_eq!(a, push_out_in(&hashed, &action, &pose, &cfg), "pose {i}");
            moved += usize::from(a.iterations > 0);
        }
        assert!(moved >= 4, "most poses must need a push ({moved})");
        // Queries far outside the dense box (and saturated keys) find nothing, as hashed.
        for q in [Point3::new(5.0, 0.0, 0.0), Point3::new(-1e300, 1e300, 0.0)] {
            assert_eq!(dense.within(&q, |_, _| panic!("no point is near")), {
                hashed.within(&q, |_, _| panic!("no point is near"))
            });
            assert!(!dense.coarse_near(&q) && !hashed.coarse_near(&q));
        }
    }

    #[test]
    fn pushing_all_at_once_equals_pushing_each() {
        let anchor = plane(0.0, 0.003, 10);
        let action = plane(0.002, 0.003, 3);
        let cfg = PushOutConfig::default();
        let mut poses: Vec<Isometry3<f64>> = (0..7)
            .map(|i| {
                Isometry3::new(
                    Vector3::new(0.001 * i as f64, 0.0, -0.004 + 0.001 * i as f64),
                    Vector3::new(0.05 * i as f64, 0.0, 0.1),
                )
            })
            .collect();
        // Repeated placements (equal latent draws) are pushed once, with the same result.
        poses.extend([poses[2], poses[0], poses[2]]);
        let all = push_out_all(&action, &anchor, &poses, &cfg);
        let each: Vec<PushOut> = poses
            .iter()
            .map(|t| push_out(&action, &anchor, t, &cfg))
            .collect();
        assert_eq!(all, each);
        assert!(all.iter().any(|p| p.iterations > 0));
        assert!(push_out_all(&action, &anchor, &[], &cfg).is_empty());
    }

    #[test]
    fn absurd_coordinates_finish() {
        let anchor = vec![Point3::new(1e30f32, -1e30, 0.0), Point3::origin()];
        let action = vec![Point3::new(1e30f32, -1e30, 0.0)];
        let r = push_out(
            &action,
            &anchor,
            &Isometry3::identity(),
            &PushOutConfig::default(),
        );
        assert!(r.iterations <= PushOutConfig::default().iterations);
    }
}
