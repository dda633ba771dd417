//! Online target detection: a scan of the tracking area on a floor grid with the person
//! box. At each cell, the occupancy in a camera is the foreground fraction of the box's
//! region there, read from the integral image of the foreground mask (four lookups per
//! cell and camera). A cell is a detection where the occupancy is at least
//! [`DetectParams::min_occupancy`] in every camera in which the cell is unoccluded by the
//! targets already tracked, and it is unoccluded in at least [`DetectParams::min_cameras`].
//! Cells near existing targets are skipped; detections are thinned by non-maximum
//! suppression and refined to the occupancy-weighted centre of their passing neighbours.
//!
//! The regions of every cell in every camera are static, so they are projected once, when
//! the grid is built, not per frame.

use glam::DVec2;
use rayon::prelude::*;

use crate::geometry::PersonBox;
use crate::occlusion::{self, MIN_UNCOVERED_FRACTION, Region, Span};
use crate::rig::Rig;
use crate::segment::Segmentation;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectParams {
    /// Floor grid spacing.
    pub cell_m: f64,
    /// Mean occupancy over the unoccluded cameras that a detection needs (the paper asks
    /// 70% of its projected box in each; docs/DESIGN.md, "Why 0.4", says why this is lower
    /// here).
    pub min_occupancy: f64,
    /// Occupancy that each unoccluded camera must reach on its own.
    pub min_camera_occupancy: f64,
    /// Paper: a target must be seen by at least 2 cameras. Not read from the config file:
    /// the tracker sets it to [`crate::track::TrackerConfig::min_views`].
    #[serde(skip)]
    pub min_cameras: usize,
    /// Detections closer than this to a stronger one are suppressed.
    pub nms_radius_m: f64,
    /// Cells closer than this to an existing target are not scanned.
    pub exclusion_radius_m: f64,
    /// Passing cells within this radius of a peak refine its position.
    pub refine_radius_m: f64,
    /// A tracked target explains the foreground within its silhouette widened by this
    /// fraction of its width on each side: arms, a stride and loose clothes reach past the
    /// 0.2 x 0.3 m box, and between two close companions that unexplained foreground can
    /// fill a ghost's box. Only the foreground is explained: which cameras can judge a
    /// cell (at most 30% of it under known silhouettes) does not change, so the margin can
    /// only remove detections, never let one through. 0 turns it off.
    pub cover_margin: f64,
    /// The most floor cells the scan grid may have (each holds its box's region in every
    /// camera): a tracking area too large for the cell size is refused, not allocated.
    pub max_cells: u64,
    /// A grid of more cells than this is scanned coarse to fine: first on cells twice
    /// the size with both occupancy thresholds lowered to `coarse_fraction` of theirs,
    /// then at `cell_m` only within one coarse cell of a coarse cell that passed; the
    /// other cells are not scored (0).
    /// The default, 10,000, is a 10 x 10 m area at 0.1 m: rooms are scanned whole.
    pub coarse_above_cells: u64,
    /// See `coarse_above_cells`.
    pub coarse_fraction: f64,
}

/// The default cap on the scan grid: a 100 x 100 m hall at 0.1 m cells.
pub const DEFAULT_MAX_CELLS: u64 = 1_000_000;

impl Default for DetectParams {
    fn default() -> Self {
        DetectParams {
            cell_m: 0.1,
            min_occupancy: 0.4,
            min_camera_occupancy: 0.25,
            min_cameras: 2,
            nms_radius_m: 0.4,
            exclusion_radius_m: 0.5,
            refine_radius_m: 0.25,
            cover_margin: 0.5,
            max_cells: DEFAULT_MAX_CELLS,
            coarse_above_cells: 10_000,
            coarse_fraction: 0.6,
        }
    }
}

struct Cell {
    position_m: DVec2,
    regions: Vec<Option<Region>>,
    /// Per camera, the pixels the region's bands share (they may overlap by a row at their
    /// boundaries): the bands' foreground is at most their span's plus this.
    overlap_px: Vec<u32>,
}

/// The floor grid over the tracking area, with every cell's region per camera.
pub struct DetectionGrid {
    pub origin_m: DVec2,
    pub cols: usize,
    pub rows: usize,
    pub cell_m: f64,
    /// Row-major, `rows x cols`; `None` for cells outside the tracking area.
    cells: Vec<Option<Cell>>,
    /// The coarse grid of a coarse-to-fine scan (see [`DetectParams::coarse_above_cells`]).
    coarse: Option<Box<DetectionGrid>>,
}

/// Occupancy per grid cell (row-major): the mean occupancy, over the cameras that can
/// judge the cell, of the foreground no tracked target explains (0 where one of them is
/// below [`DetectParams::min_camera_occupancy`], or where the cell cannot reach the
/// threshold whatever the targets explain), or a negative code (see the constants) where
/// it was not scored.
#[derive(Debug, Clone, Default)]
pub struct OccupancyMap {
    pub cols: usize,
    pub rows: usize,
    pub values: Vec<f32>,
}

pub const OCCUPANCY_OUTSIDE: f32 = -1.0;
pub const OCCUPANCY_TOO_FEW_CAMERAS: f32 = -2.0;
pub const OCCUPANCY_NEAR_TARGET: f32 = -3.0;

/// A detected person: ground position and the occupancy it was detected with.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    pub position_m: DVec2,
    pub occupancy: f64,
}

/// A target already tracked, as the scan needs it.
#[derive(Debug, Clone)]
pub struct Known {
    pub position_m: DVec2,
    /// Its region per camera (`None` where not seen).
    pub regions: Vec<Option<Region>>,
}

impl DetectionGrid {
    /// The cells of `rig`'s tracking area at `cell_m` (a float: a huge area would overflow
    /// any integer count).
    pub fn cell_count(rig: &Rig, cell_m: f64) -> f64 {
        let (min, max) = rig.area().bounds_m();
        let side = |extent: f64| (extent / cell_m).ceil().max(1.0);
        side(max.x - min.x) * side(max.y - min.y)
    }

    pub fn new(rig: &Rig, shape: &PersonBox, cell_m: f64) -> DetectionGrid {
        let (min, max) = rig.area().bounds_m();
        let cols = (((max.x - min.x) / cell_m).ceil() as usize).max(1);
        let rows = (((max.y - min.y) / cell_m).ceil() as usize).max(1);
        let cells: Vec<Option<Cell>> = (0..rows * cols)
            .into_par_iter()
            .map(|i| {
                let position_m =
                    min + DVec2::new((i % cols) as f64 + 0.5, (i / cols) as f64 + 0.5) * cell_m;
                rig.area().contains(position_m).then(|| {
                    let regions: Vec<Option<Region>> = rig
                        .cameras()
                        .iter()
                        .map(|c| occlusion::region(c, shape, position_m.extend(0.0)))
                        .collect();
                    let overlap_px = regions
                        .iter()
                        .map(|r| r.as_ref().map_or(0, band_overlap_px))
                        .collect();
                    Cell {
                        position_m,
                        regions,
                        overlap_px,
                    }
                })
            })
            .collect();
        DetectionGrid {
            origin_m: min,
            cols,
            rows,
            cell_m,
            cells,
            coarse: None,
        }
    }

    /// The grid `params` ask for: at `params.cell_m`, with a coarse grid at twice the cell
    /// size where it has more than `params.coarse_above_cells` cells.
    pub fn for_params(rig: &Rig, shape: &PersonBox, params: &DetectParams) -> DetectionGrid {
        let mut grid = DetectionGrid::new(rig, shape, params.cell_m);
        if (grid.cols * grid.rows) as u64 > params.coarse_above_cells {
            grid.coarse = Some(Box::new(DetectionGrid::new(
                rig,
                shape,
                2.0 * params.cell_m,
            )));
        }
        grid
    }

    /// Whether the scan goes coarse to fine.
    pub fn is_coarse_to_fine(&self) -> bool {
        self.coarse.is_some()
    }

    /// The value of every cell: the outside and near-target codes, else the cell's score
    /// where `live` (by index) allows, else 0.
    fn score_cells(
        &self,
        segmentations: &[Option<Segmentation>],
        known: &[Known],
        cover: &[Cover],
        params: &DetectParams,
        live: Option<&[bool]>,
        values: &mut Vec<f32>,
    ) {
        values.clear();
        values.resize(self.cells.len(), OCCUPANCY_OUTSIDE);
        let near = self.near_known(known, params.exclusion_radius_m);
        values
            .par_iter_mut()
            .zip(self.cells.par_iter())
            .enumerate()
            .for_each(|(i, (value, cell))| {
                let Some(cell) = cell else {
                    *value = OCCUPANCY_OUTSIDE;
                    return;
                };
                if near[i] {
                    *value = OCCUPANCY_NEAR_TARGET;
                    return;
                }
                *value = if live.is_none_or(|live| live[i]) {
                    score_cell(cell, segmentations, cover, params)
                } else {
                    0.0
                };
            });
    }

    /// Per cell, whether it lies within `radius_m` of a known target: each target marks
    /// the cells of its neighbourhood, rather than every cell testing every target.
    fn near_known(&self, known: &[Known], radius_m: f64) -> Vec<bool> {
        let mut near = vec![false; self.cells.len()];
        let radius2 = radius_m * radius_m;
        if radius_m <= 0.0 {
            return near;
        }
        let index = |x: f64, extent: usize| (x.floor().max(0.0) as usize).min(extent);
        for k in known {
            let lo = (k.position_m - DVec2::splat(radius_m) - self.origin_m) / self.cell_m;
            let hi = (k.position_m + DVec2::splat(radius_m) - self.origin_m) / self.cell_m;
            for r in index(lo.y, self.rows)..(index(hi.y, self.rows - 1) + 1).min(self.rows) {
                for c in index(lo.x, self.cols)..(index(hi.x, self.cols - 1) + 1).min(self.cols) {
                    let i = r * self.cols + c;
                    if let Some(cell) = &self.cells[i]
                        && k.position_m.distance_squared(cell.position_m) < radius2
                    {
                        near[i] = true;
                    }
                }
            }
        }
        near
    }

    /// Which of this (fine) grid's cells a coarse scan leaves to score: those within one
    /// coarse cell of a coarse cell at `coarse_fraction` of the threshold or above.
    fn live_cells(
        &self,
        coarse: &DetectionGrid,
        values: &[f32],
        params: &DetectParams,
    ) -> Vec<bool> {
        let bar = (params.coarse_fraction * params.min_occupancy) as f32;
        let (cols, rows) = (coarse.cols as i64, coarse.rows as i64);
        let hot = |c: i64, r: i64| {
            (0..cols).contains(&c)
                && (0..rows).contains(&r)
                && values[(r * cols + c) as usize] >= bar
        };
        // Cells outside the area are never scored: their entry does not matter.
        self.cells
            .iter()
            .map(|cell| {
                cell.as_ref().is_some_and(|cell| {
                    let q = (cell.position_m - coarse.origin_m) / coarse.cell_m;
                    let (c, r) = (q.x.floor() as i64, q.y.floor() as i64);
                    (-1..=1).any(|dr| (-1..=1).any(|dc| hot(c + dc, r + dr)))
                })
            })
            .collect()
    }

    /// Scans one frame set. `segmentations[c]` is `None` for a camera missing from it.
    pub fn scan(
        &self,
        segmentations: &[Option<Segmentation>],
        known: &[Known],
        params: &DetectParams,
        map: &mut OccupancyMap,
    ) -> Vec<Detection> {
        map.cols = self.cols;
        map.rows = self.rows;
        let cover = cover(known, segmentations.len(), params.cover_margin);
        let live = self.coarse.as_ref().map(|coarse| {
            let mut values = Vec::new();
            // A coarse cell is off centre by up to half a fine cell or so: both thresholds
            // are lowered by `coarse_fraction`. No coarse cell is passed over for being
            // near a target: a fine cell just outside the exclusion radius may have only
            // such coarse neighbours.
            let everywhere = DetectParams {
                exclusion_radius_m: 0.0,
                min_occupancy: params.min_occupancy * params.coarse_fraction,
                min_camera_occupancy: params.min_camera_occupancy * params.coarse_fraction,
                ..*params
            };
            coarse.score_cells(segmentations, known, &cover, &everywhere, None, &mut values);
            self.live_cells(coarse, &values, params)
        });
        self.score_cells(
            segmentations,
            known,
            &cover,
            params,
            live.as_deref(),
            &mut map.values,
        );
        self.peaks(segmentations, known, params, map)
    }

    fn peaks(
        &self,
        segmentations: &[Option<Segmentation>],
        known: &[Known],
        params: &DetectParams,
        map: &OccupancyMap,
    ) -> Vec<Detection> {
        let threshold = params.min_occupancy as f32;
        let mut candidates: Vec<usize> = (0..map.values.len())
            .filter(|&i| map.values[i] >= threshold)
            .collect();
        candidates.sort_by(|&a, &b| {
            map.values[b]
                .partial_cmp(&map.values[a])
                .unwrap_or(std::cmp::Ordering::Equal)
                .then(a.cmp(&b))
        });
        let mut detections: Vec<Detection> = Vec::new();
        let nms2 = params.nms_radius_m * params.nms_radius_m;
        let refine2 = params.refine_radius_m * params.refine_radius_m;
        // Strongest first, each accepted detection explains its foreground for the rest: a
        // ghost made of two people's silhouettes fails once one of them is accepted.
        let mut explained: Vec<Known> = known.to_vec();
        // The union of the explained regions, rebuilt only when a detection is accepted.
        let mut explained_cover = Vec::new();
        for &i in &candidates {
            let Some(cell) = &self.cells[i] else { continue };
            if detections
                .iter()
                .any(|d| d.position_m.distance_squared(cell.position_m) < nms2)
            {
                continue;
            }
            if explained.len() > known.len()
                && score_cell(cell, segmentations, &explained_cover, params) < threshold
            {
                continue;
            }
            explained.push(Known {
                position_m: cell.position_m,
                regions: cell.regions.clone(),
            });
            explained_cover = cover(&explained, segmentations.len(), params.cover_margin);
            let (mut sum, mut weight) = (DVec2::ZERO, 0.0);
            for &j in &candidates {
                let Some(other) = &self.cells[j] else {
                    continue;
                };
                if other.position_m.distance_squared(cell.position_m) <= refine2 {
                    let w = (map.values[j] - threshold) as f64 + 1e-3;
                    sum += other.position_m * w;
                    weight += w;
                }
            }
            detections.push(Detection {
                position_m: sum / weight,
                occupancy: map.values[i] as f64,
            });
        }
        detections
    }
}

/// The occupancy-map value of one cell given the targets already known (see
/// [`OccupancyMap`]).
fn score_cell(
    cell: &Cell,
    segmentations: &[Option<Segmentation>],
    cover: &[Cover],
    params: &DetectParams,
) -> f32 {
    let Some(pass) = can_pass(cell, segmentations, params) else {
        return 0.0;
    };
    // Any judging camera below the floor fails the cell, whichever is found first, so
    // the likeliest to fail are tried first; the mean is then summed in camera order.
    // A weak camera that can judge the cell fails it (its unexplained occupancy is at
    // most its bound): which of them judge needs only the silhouettes' pixel counts.
    let mut known = [Judged::Unknown; MAX_ORDERED_CAMERAS];
    for (c, region) in cell.regions.iter().enumerate().take(MAX_ORDERED_CAMERAS) {
        if pass.weak & (1 << c) != 0
            && let Some(region) = region
        {
            if judges(region, &cover[c]) {
                return 0.0;
            }
            known[c] = Judged::No;
        }
    }
    let mut strong: [(f32, u8); MAX_ORDERED_CAMERAS] = [(0.0, 0); MAX_ORDERED_CAMERAS];
    let mut n = 0;
    for (c, &bound) in pass.bound.iter().enumerate() {
        if pass.weak & (1 << c) == 0 && bound >= 0.0 {
            strong[n] = (bound, c as u8);
            n += 1;
        }
    }
    let strong = &mut strong[..n];
    strong.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    for &(_, c) in strong.iter() {
        let c = c as usize;
        let (Some(region), Some(Some(seg))) = (&cell.regions[c], segmentations.get(c)) else {
            continue;
        };
        known[c] = match unexplained_occupancy(seg, region, &cover[c], params.min_camera_occupancy)
        {
            None => Judged::No,
            Some(o) if o < params.min_camera_occupancy => return 0.0,
            Some(o) => Judged::Occupancy(o),
        };
    }
    let mut cameras = 0;
    let mut sum = 0.0;
    for (c, region) in cell.regions.iter().enumerate() {
        let (Some(region), Some(Some(seg))) = (region, segmentations.get(c)) else {
            continue;
        };
        let judged = match known.get(c) {
            Some(Judged::No) => None,
            Some(Judged::Occupancy(o)) => Some(*o),
            _ => unexplained_occupancy(seg, region, &cover[c], params.min_camera_occupancy),
        };
        let Some(occupancy) = judged else {
            continue;
        };
        if occupancy < params.min_camera_occupancy {
            // The cell fails whatever the other cameras say.
            return 0.0;
        }
        cameras += 1;
        sum += occupancy;
    }
    if cameras >= params.min_cameras {
        (sum / cameras as f64) as f32
    } else {
        OCCUPANCY_TOO_FEW_CAMERAS
    }
}

/// Whether a cell can reach the detection threshold at all, from its plain occupancy per
/// camera (no targets taken into account): a judging camera leaves at least
/// `MIN_UNCOVERED_FRACTION` of the region unexplained, so its unexplained occupancy is at
/// most `occupancy / MIN_UNCOVERED_FRACTION`. A cell needs two cameras whose bound reaches
/// the per-camera floor and one whose bound reaches the mean threshold; the rest (most
/// cells near people, along their lines of sight) cannot pass and are not split by the
/// known targets' regions, which is the scan's expensive part.
///
/// A camera whose span (four lookups, not four per band) cannot bring its bound up to
/// either threshold is passed over: it would count neither as strong nor as the best.
///
/// Returns `None` when the cell cannot pass, else which cameras are weak and the bounds.
fn can_pass(
    cell: &Cell,
    segmentations: &[Option<Segmentation>],
    params: &DetectParams,
) -> Option<Pass> {
    let (mut strong, mut best, mut weak) = (0, 0.0f64, 0u64);
    let mut bounds = [-1.0f32; MAX_ORDERED_CAMERAS];
    let pass_over_below = params.min_camera_occupancy.min(params.min_occupancy);
    for (c, region) in cell.regions.iter().enumerate() {
        let (Some(region), Some(Some(seg))) = (region, segmentations.get(c)) else {
            continue;
        };
        let area = region.area_px().max(1) as f64;
        let s = &region.span;
        let most = seg.count(s.u0, s.u1, s.v0, s.v1) as u64 + cell.overlap_px[c] as u64;
        let bound = if most as f64 / area / MIN_UNCOVERED_FRACTION < pass_over_below {
            // Below both thresholds whatever its bands hold: weak, and not the best.
            None
        } else {
            Some(occupancy(seg, region) / MIN_UNCOVERED_FRACTION)
        };
        match bound {
            Some(b) if b >= params.min_camera_occupancy => strong += 1,
            _ if c < MAX_ORDERED_CAMERAS => weak |= 1 << c,
            _ => {}
        }
        if let Some(b) = bound {
            best = best.max(b);
            if let Some(slot) = bounds.get_mut(c) {
                *slot = b as f32;
            }
        }
    }
    (strong >= params.min_cameras && best >= params.min_occupancy).then_some(Pass {
        weak,
        bound: bounds,
    })
}

/// The cameras whose checks [`score_cell`] orders (the rest follow in camera order).
const MAX_ORDERED_CAMERAS: usize = 64;

/// What [`can_pass`] found out about a cell that may pass.
struct Pass {
    /// Bit `c`: camera `c`'s bound is below the per-camera floor (a weak camera fails the
    /// cell if it can judge it).
    weak: u64,
    /// Camera `c`'s bound, or a negative value where it has none.
    bound: [f32; MAX_ORDERED_CAMERAS],
}

/// A camera's verdict on a cell, once known.
#[derive(Clone, Copy)]
enum Judged {
    Unknown,
    /// It cannot judge the cell.
    No,
    /// Its unexplained occupancy, at or above the floor.
    Occupancy(f64),
}

/// Whether a camera can judge `region`: the known silhouettes leave at least
/// [`MIN_UNCOVERED_FRACTION`] of it uncovered (the test of [`unexplained_occupancy`],
/// on pixel counts alone).
fn judges(region: &Region, cover: &Cover) -> bool {
    let (mut covered_px, mut total_px) = (0u64, 0u64);
    for band in region.bands.iter().filter(|b| !b.is_empty()) {
        cover.silhouettes.meeting(band, |s| {
            let piece = s.intersect(band);
            if !piece.is_empty() {
                covered_px += piece.area_px();
            }
        });
        total_px += band.area_px();
    }
    let uncovered_px = total_px - covered_px;
    covered_px == 0
        || (total_px > 0 && uncovered_px as f64 >= MIN_UNCOVERED_FRACTION * total_px as f64)
}

/// The pixels that a region's bands count twice or more: their total area less the area
/// of their union.
fn band_overlap_px(region: &Region) -> u32 {
    let union: u64 = occlusion::union_by_rows(&region.bands)
        .iter()
        .map(Span::area_px)
        .sum();
    (region.area_px() - union) as u32
}

/// Foreground fraction of a region: four integral-image lookups per band.
pub fn occupancy(seg: &Segmentation, region: &Region) -> f64 {
    let inside: u32 = region
        .bands
        .iter()
        .map(|b| seg.count(b.u0, b.u1, b.v0, b.v1))
        .sum();
    inside as f64 / region.area_px().max(1) as f64
}

/// Per camera, what the known targets cover, as disjoint spans ordered by rows
/// ([`occlusion::union_by_rows`]): computed once per scan, so that splitting a cell's
/// region by it is a sum over pieces, not a union per cell.
#[derive(Debug, Clone, Default, PartialEq)]
struct Cover {
    /// The union of their silhouettes' bands: a cell's region mostly under it cannot be
    /// judged in this camera.
    silhouettes: Rows,
    /// The union of those bands, each widened by the margin on both sides: the
    /// foreground the targets explain (empty when the margin is 0: then it is
    /// `silhouettes`).
    reach: Rows,
}

/// Disjoint spans in [`occlusion::union_by_rows`] order, indexed by row interval: a band
/// meets only the runs of the intervals it crosses, and of those only the runs between
/// its columns, found by binary search on both.
#[derive(Debug, Clone, Default, PartialEq)]
struct Rows {
    spans: Vec<Span>,
    /// `(v0, v1, first, end)`: the runs `spans[first..end]` of one row interval.
    intervals: Vec<(u32, u32, usize, usize)>,
}

impl Rows {
    fn new(spans: Vec<Span>) -> Rows {
        let mut intervals: Vec<(u32, u32, usize, usize)> = Vec::new();
        for (i, s) in spans.iter().enumerate() {
            match intervals.last_mut() {
                Some(last) if (last.0, last.1) == (s.v0, s.v1) => last.3 = i + 1,
                _ => intervals.push((s.v0, s.v1, i, i + 1)),
            }
        }
        Rows { spans, intervals }
    }

    fn is_empty(&self) -> bool {
        self.spans.is_empty()
    }

    /// Calls `each` on every run that meets `band`, in list order.
    fn meeting(&self, band: &Span, mut each: impl FnMut(&Span)) {
        let first = self.intervals.partition_point(|r| r.1 <= band.v0);
        for &(v0, _, start, end) in &self.intervals[first..] {
            if v0 >= band.v1 {
                break;
            }
            let runs = &self.spans[start..end];
            let from = runs.partition_point(|s| s.u1 <= band.u0);
            for run in &runs[from..] {
                if run.u0 >= band.u1 {
                    break;
                }
                each(run);
            }
        }
    }
}

fn cover(known: &[Known], cameras: usize, margin: f64) -> Vec<Cover> {
    (0..cameras)
        .map(|c| {
            let bands: Vec<Span> = known
                .iter()
                .filter_map(|k| k.regions.get(c).copied().flatten())
                .flat_map(|r| r.bands)
                .filter(|b| !b.is_empty())
                .collect();
            let reach = if margin > 0.0 {
                let widened: Vec<Span> = bands.iter().map(|&b| widen(b, margin)).collect();
                occlusion::union_by_rows(&widened)
            } else {
                Vec::new()
            };
            Cover {
                silhouettes: Rows::new(occlusion::union_by_rows(&bands)),
                reach: Rows::new(reach),
            }
        })
        .collect()
}

/// `band` widened by `margin` of its width on each side (the left edge clamped at 0; the
/// cover is only ever intersected with regions inside the image).
fn widen(band: Span, margin: f64) -> Span {
    let grow = ((band.u1 - band.u0) as f64 * margin.max(0.0)).round() as u32;
    Span {
        u0: band.u0.saturating_sub(grow),
        u1: band.u1.saturating_add(grow),
        ..band
    }
}

/// Occupancy of the part of `region` that no known target's silhouette overlaps, with
/// the foreground within the targets' reach (`cover.reach`) explained: foreground there
/// belongs to a tracked person, so it neither creates nor hides a new one. `None` when
/// the silhouettes overlap more than `1 - MIN_UNCOVERED_FRACTION` of the region
/// (occluded, or occluding a tracked person): the camera cannot judge this cell. The
/// reach only ever lowers the occupancy; which cameras judge a cell does not depend on it.
///
/// An occupancy below `floor` fails its cell whatever its exact value, and the reach only
/// lowers it: below `floor` without the reach, it is returned without the reach's lookups.
fn unexplained_occupancy(
    seg: &Segmentation,
    region: &Region,
    cover: &Cover,
    floor: f64,
) -> Option<f64> {
    let mut split = Exclusive::default();
    let mut touched = false;
    let mut under_silhouettes = [0u64; occlusion::BANDS];
    for (k, band) in region.bands.iter().enumerate() {
        if band.is_empty() {
            continue;
        }
        let (covered_fg, covered_px) = covered(seg, band, &cover.silhouettes);
        under_silhouettes[k] = covered_fg;
        touched |= covered_px > 0;
        split.foreground_px += seg.count(band.u0, band.u1, band.v0, band.v1) as u64 - covered_fg;
        split.area_px += band.area_px() - covered_px;
        split.covered_px += covered_px;
    }
    let total = split.area_px + split.covered_px;
    if touched && (total == 0 || (split.area_px as f64) < MIN_UNCOVERED_FRACTION * total as f64) {
        return None;
    }
    let occupancy = |foreground_px: u64| foreground_px as f64 / split.area_px.max(1) as f64;
    if cover.reach.is_empty() || occupancy(split.foreground_px) < floor {
        return Some(occupancy(split.foreground_px));
    }
    // The foreground within the targets' reach but outside their silhouettes.
    let mut beside = 0u64;
    for (k, band) in region.bands.iter().enumerate() {
        if !band.is_empty() {
            beside += covered(seg, band, &cover.reach).0 - under_silhouettes[k];
        }
    }
    Some(occupancy(split.foreground_px - beside))
}

/// Foreground and pixels of `band` under `rows` (disjoint spans).
fn covered(seg: &Segmentation, band: &Span, rows: &Rows) -> (u64, u64) {
    let (mut fg, mut px) = (0u64, 0u64);
    rows.meeting(band, |s| {
        let piece = s.intersect(band);
        if !piece.is_empty() {
            fg += seg.count(piece.u0, piece.u1, piece.v0, piece.v1) as u64;
            px += piece.area_px();
        }
    });
    (fg, px)
}

/// A region split by other regions into the part they overlap and the rest.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Exclusive {
    /// Foreground pixels in the part no other region overlaps.
    pub foreground_px: u64,
    /// Pixels in that part.
    pub area_px: u64,
    /// Pixels the other regions overlap.
    pub covered_px: u64,
}

/// Splits `region`'s bands by the union of `others` (integral-image lookups on disjoint
/// rectangles).
pub fn exclusive_foreground(seg: &Segmentation, region: &Region, others: &[Span]) -> Exclusive {
    let mut split = Exclusive::default();
    for band in &region.bands {
        if band.is_empty() {
            continue;
        }
        let covered = occlusion::covered_spans(band, others);
        let covered_fg: u64 = covered
            .iter()
            .map(|s| seg.count(s.u0, s.u1, s.v0, s.v1) as u64)
            .sum();
        let covered_px: u64 = covered.iter().map(Span::area_px).sum();
        split.foreground_px += seg.count(band.u0, band.u1, band.v0, band.v1) as u64 - covered_fg;
        split.area_px += band.area_px() - covered_px;
        split.covered_px += covered_px;
    }
    split
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::segment::{self, LABEL_BACKGROUND};

    /// A `w x h` segmentation whose foreground is the columns `fg` (all rows).
    fn columns(w: u32, h: u32, fg: std::ops::Range<u32>) -> Segmentation {
        let mut seg = Segmentation {
            width_px: w,
            height_px: h,
            labels: (0..w * h)
                .map(|i| {
                    if fg.contains(&(i % w)) {
                        0
                    } else {
                        LABEL_BACKGROUND
                    }
                })
                .collect(),
            ..Segmentation::default()
        };
        segment::integrate(&mut seg);
        seg
    }

    fn region(u0: u32, u1: u32, h: u32) -> Region {
        let band = |k: u32| Span {
            u0,
            u1,
            v0: h - (k + 1) * h / 4,
            v1: h - k * h / 4,
        };
        Region {
            span: Span {
                u0,
                u1,
                v0: 0,
                v1: h,
            },
            bands: [band(0), band(1), band(2), band(3)],
            depth_m: 5.0,
        }
    }

    #[test]
    fn widen_grows_both_sides_and_clamps_at_the_left_edge() {
        let band = Span {
            u0: 10,
            u1: 30,
            v0: 4,
            v1: 8,
        };
        assert_eq!(
            widen(band, 0.5),
            Span {
                u0: 0,
                u1: 40,
                v0: 4,
                v1: 8
            }
        );
        assert_eq!(
            widen(band, 0.25),
            Span {
                u0: 5,
                u1: 35,
                v0: 4,
                v1: 8
            }
        );
        assert_eq!(widen(band, 0.0), band);
        assert_eq!(widen(band, -1.0), band);
        assert_eq!(widen(band, f64::NAN), band);
    }

    /// People painted as their boxes' regions in every hall16 camera: the coarse-to-fine
    /// scan finds each of them where the full scan does, and nothing else.
    #[test]
    fn coarse_to_fine_finds_what_the_full_scan_finds() {
        let rig = crate::synth::hall16_rig();
        let shape = PersonBox::default();
        let people = [
            DVec2::new(-7.3, 4.45),
            DVec2::new(0.12, 0.07),
            DVec2::new(1.0, 0.2),
            DVec2::new(6.66, -8.9),
            DVec2::new(-9.5, -9.5),
            DVec2::new(3.3, 7.77),
        ];
        let segmentations: Vec<Option<Segmentation>> = rig
            .cameras()
            .iter()
            .map(|camera| {
                let (w, h) = (camera.width_px(), camera.height_px());
                let mut labels = vec![LABEL_BACKGROUND; (w * h) as usize];
                for p in &people {
                    if let Some(region) = occlusion::region(camera, &shape, p.extend(0.0)) {
                        for b in &region.bands {
                            for v in b.v0..b.v1 {
                                for u in b.u0..b.u1 {
                                    labels[(v * w + u) as usize] = 0;
                                }
                            }
                        }
                    }
                }
                let mut seg = Segmentation {
                    width_px: w,
                    height_px: h,
                    labels,
                    ..Segmentation::default()
                };
                segment::integrate(&mut seg);
                Some(seg)
            })
            .collect();
        let params = DetectParams::default();
        let full = DetectionGrid::new(&rig, &shape, params.cell_m);
        let fine = DetectionGrid::for_params(&rig, &shape, &params);
        assert!(!full.is_coarse_to_fine() && fine.is_coarse_to_fine());
        let mut map = OccupancyMap::default();
        let sorted = |mut d: Vec<Detection>| {
            d.sort_by(|a, b| a.position_m.x.total_cmp(&b.position_m.x));
            d
        };
        let everywhere = sorted(full.scan(&segmentations, &[], &params, &mut map));
        let coarse_first = sorted(fine.scan(&segmentations, &[], &params, &mut map));
        assert_eq!(everywhere.len(), people.len(), "{everywhere:?}");
        assert_eq!(everywhere, coarse_first);
        for p in people {
            assert!(
                everywhere.iter().any(|d| d.position_m.distance(p) < 0.15),
                "{p:?} not found: {everywhere:?}"
            );
        }
        // A room is scanned whole.
        let room = DetectionGrid::for_params(&crate::synth::ceiling4_rig(), &shape, &params);
        assert!(!room.is_coarse_to_fine());
    }

    /// A tracked person at columns 40..60 whose arm (columns 60..68) reaches into the
    /// region of a candidate at columns 60..80 beside them: without a margin the arm is unexplained foreground of the candidate; with a margin of 0.5
    /// it is the person's, and the candidate's camera still judges it.
    #[test]
    fn the_margin_explains_what_sticks_out_of_a_known_box() {
        let (w, h) = (120, 40);
        let seg = columns(w, h, 40..68);
        let known = [Known {
            position_m: DVec2::ZERO,
            regions: vec![Some(region(40, 60, h))],
        }];
        let candidate = region(60, 80, h);
        let bare = unexplained_occupancy(&seg, &candidate, &cover(&known, 1, 0.0)[0], 0.0);
        assert_eq!(bare, Some(8.0 / 20.0));
        let widened = cover(&known, 1, 0.5);
        assert_eq!(widened[0].silhouettes, cover(&known, 1, 0.0)[0].silhouettes);
        assert_eq!(
            unexplained_occupancy(&seg, &candidate, &widened[0], 0.0),
            Some(0.0)
        );
        let overlapping = region(45, 65, h);
        assert_eq!(
            unexplained_occupancy(&seg, &overlapping, &widened[0], 0.0),
            None,
            "three quarters under the silhouette: not judged, margin or not"
        );
        let farther = region(68, 88, h);
        assert_eq!(
            unexplained_occupancy(&columns(w, h, 40..92), &farther, &widened[0], 0.0),
            Some(18.0 / 20.0),
            "past the reach (columns 30..70) a candidate keeps its own foreground"
        );
    }
}
