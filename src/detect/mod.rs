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
    /// Paper: a target must be seen by at least 2 cameras.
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
        }
    }
}

struct Cell {
    position_m: DVec2,
    regions: Vec<Option<Region>>,
}

/// The floor grid over the tracking area, with every cell's region per camera.
pub struct DetectionGrid {
    pub origin_m: DVec2,
    pub cols: usize,
    pub rows: usize,
    pub cell_m: f64,
    /// Row-major, `rows x cols`; `None` for cells outside the tracking area.
    cells: Vec<Option<Cell>>,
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
        let cells = (0..rows * cols)
            .into_par_iter()
            .map(|i| {
                let position_m =
                    min + DVec2::new((i % cols) as f64 + 0.5, (i / cols) as f64 + 0.5) * cell_m;
                rig.area().contains(position_m).then(|| Cell {
                    position_m,
                    regions: rig
                        .cameras()
                        .iter()
                        .map(|c| occlusion::region(c, shape, position_m.extend(0.0)))
                        .collect(),
                })
            })
            .collect();
        DetectionGrid {
            origin_m: min,
            cols,
            rows,
            cell_m,
            cells,
        }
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
        map.values.resize(self.cells.len(), OCCUPANCY_OUTSIDE);
        let exclusion2 = params.exclusion_radius_m * params.exclusion_radius_m;
        let cover = cover(known, segmentations.len(), params.cover_margin);
        map.values
            .par_iter_mut()
            .zip(self.cells.par_iter())
            .for_each(|(value, cell)| {
                let Some(cell) = cell else {
                    *value = OCCUPANCY_OUTSIDE;
                    return;
                };
                if known
                    .iter()
                    .any(|k| k.position_m.distance_squared(cell.position_m) < exclusion2)
                {
                    *value = OCCUPANCY_NEAR_TARGET;
                    return;
                }
                *value = score_cell(cell, segmentations, &cover, params);
            });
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
    if !can_pass(cell, segmentations, params) {
        return 0.0;
    }
    let mut cameras = 0;
    let mut sum = 0.0;
    for (c, region) in cell.regions.iter().enumerate() {
        let (Some(region), Some(Some(seg))) = (region, segmentations.get(c)) else {
            continue;
        };
        let Some(occupancy) =
            unexplained_occupancy(seg, region, &cover[c], params.min_camera_occupancy)
        else {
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
fn can_pass(cell: &Cell, segmentations: &[Option<Segmentation>], params: &DetectParams) -> bool {
    let (mut strong, mut best) = (0, 0.0f64);
    for (c, region) in cell.regions.iter().enumerate() {
        let (Some(region), Some(Some(seg))) = (region, segmentations.get(c)) else {
            continue;
        };
        let bound = occupancy(seg, region) / MIN_UNCOVERED_FRACTION;
        if bound >= params.min_camera_occupancy {
            strong += 1;
        }
        best = best.max(bound);
    }
    strong >= params.min_cameras && best >= params.min_occupancy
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
    silhouettes: Vec<Span>,
    /// The union of those bands, each widened by the margin on both sides: the
    /// foreground the targets explain (empty when the margin is 0: then it is
    /// `silhouettes`).
    reach: Vec<Span>,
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
                silhouettes: occlusion::union_by_rows(&bands),
                reach,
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
    for band in &region.bands {
        if band.is_empty() {
            continue;
        }
        let (covered_fg, covered_px) = covered(seg, band, &cover.silhouettes);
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
    for band in &region.bands {
        if !band.is_empty() {
            beside += covered(seg, band, &cover.reach).0 - covered(seg, band, &cover.silhouettes).0;
        }
    }
    Some(occupancy(split.foreground_px - beside))
}

/// Foreground and pixels of `band` under `spans` (disjoint, ordered by rows: only a run
/// of them can meet the band's rows).
fn covered(seg: &Segmentation, band: &Span, spans: &[Span]) -> (u64, u64) {
    let (mut fg, mut px) = (0u64, 0u64);
    let first = spans.partition_point(|s| s.v1 <= band.v0);
    let last = first + spans[first..].partition_point(|s| s.v0 < band.v1);
    for piece in spans[first..last].iter().map(|s| s.intersect(band)) {
        if !piece.is_empty() {
            fg += seg.count(piece.u0, piece.u1, piece.v0, piece.v1) as u64;
            px += piece.area_px();
        }
    }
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
