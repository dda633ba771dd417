//! The scan of the grid: each cell's occupancy per camera from the integral images, of
//! the foreground the known targets do not explain, and whether it passes.

use glam::DVec2;
use rayon::prelude::*;

use super::DetectParams;
use super::cover::Known;
use super::cover::{Cover, cover, unexplained_occupancy};
use super::grid::{Cell, DetectionGrid};
use crate::occlusion::{MIN_UNCOVERED_FRACTION, Region};
use crate::segment::Segmentation;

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

impl DetectionGrid {
    /// The value of every cell: the outside and near-target codes, else the cell's score
    /// where `live` (by index) allows, else 0.
    pub(super) fn score_cells(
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
    pub(super) fn near_known(&self, known: &[Known], radius_m: f64) -> Vec<bool> {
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
    pub(super) fn live_cells(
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
}

/// The occupancy-map value of one cell given the targets already known (see
/// [`OccupancyMap`]).
pub(super) fn score_cell(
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
pub(super) fn can_pass(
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
pub(super) const MAX_ORDERED_CAMERAS: usize = 64;

/// What [`can_pass`] found out about a cell that may pass.
pub(super) struct Pass {
    /// Bit `c`: camera `c`'s bound is below the per-camera floor (a weak camera fails the
    /// cell if it can judge it).
    pub(super) weak: u64,
    /// Camera `c`'s bound, or a negative value where it has none.
    pub(super) bound: [f32; MAX_ORDERED_CAMERAS],
}

/// A camera's verdict on a cell, once known.
#[derive(Clone, Copy)]
pub(super) enum Judged {
    Unknown,
    /// It cannot judge the cell.
    No,
    /// Its unexplained occupancy, at or above the floor.
    Occupancy(f64),
}

/// Whether a camera can judge `region`: the known silhouettes leave at least
/// [`MIN_UNCOVERED_FRACTION`] of it uncovered (the test of [`unexplained_occupancy`],
/// on pixel counts alone).
pub(super) fn judges(region: &Region, cover: &Cover) -> bool {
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

/// Foreground fraction of a region: four integral-image lookups per band.
pub fn occupancy(seg: &Segmentation, region: &Region) -> f64 {
    let inside: u32 = region
        .bands
        .iter()
        .map(|b| seg.count(b.u0, b.u1, b.v0, b.v1))
        .sum();
    inside as f64 / region.area_px().max(1) as f64
}

/// Foreground fraction of a region's top band (for the 1.8 m box, from 1.35 m up): a
/// standing or walking person's head and shoulders, and what an object lower than that, or
/// a patch of light on the floor seen steeply, leaves mostly empty.
pub fn top_occupancy(seg: &Segmentation, region: &Region) -> f64 {
    let top = &region.bands[crate::occlusion::BANDS - 1];
    seg.count(top.u0, top.u1, top.v0, top.v1) as f64 / top.area_px().max(1) as f64
}
