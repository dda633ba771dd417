//! What the known targets cover: per camera, the rows of their silhouettes (widened by a
//! margin), and the foreground a region has that they do not explain.

use glam::DVec2;

use crate::occlusion::{self, MIN_UNCOVERED_FRACTION, Region, Span};
use crate::segment::Segmentation;

/// A target already tracked, as the scan needs it.
#[derive(Debug, Clone)]
pub struct Known {
    pub position_m: DVec2,
    /// Its region per camera (`None` where not seen).
    pub regions: Vec<Option<Region>>,
}

/// Per camera, what the known targets cover, as disjoint spans ordered by rows
/// ([`occlusion::union_by_rows`]): computed once per scan, so that splitting a cell's
/// region by it is a sum over pieces, not a union per cell.
#[derive(Debug, Clone, Default, PartialEq)]
pub(super) struct Cover {
    /// The union of their silhouettes' bands: a cell's region mostly under it cannot be
    /// judged in this camera.
    pub(super) silhouettes: Rows,
    /// The union of those bands, each widened by the margin on both sides: the
    /// foreground the targets explain (empty when the margin is 0: then it is
    /// `silhouettes`).
    pub(super) reach: Rows,
}

/// Disjoint spans in [`occlusion::union_by_rows`] order, indexed by row interval: a band
/// meets only the runs of the intervals it crosses, and of those only the runs between
/// its columns, found by binary search on both.
#[derive(Debug, Clone, Default, PartialEq)]
pub(super) struct Rows {
    pub(super) spans: Vec<Span>,
    /// `(v0, v1, first, end)`: the runs `spans[first..end]` of one row interval.
    pub(super) intervals: Vec<(u32, u32, usize, usize)>,
}

impl Rows {
    pub(super) fn new(spans: Vec<Span>) -> Rows {
        let mut intervals: Vec<(u32, u32, usize, usize)> = Vec::new();
        for (i, s) in spans.iter().enumerate() {
            match intervals.last_mut() {
                Some(last) if (last.0, last.1) == (s.v0, s.v1) => last.3 = i + 1,
                _ => intervals.push((s.v0, s.v1, i, i + 1)),
            }
        }
        Rows { spans, intervals }
    }

    pub(super) fn is_empty(&self) -> bool {
        self.spans.is_empty()
    }

    /// Calls `each` on every run that meets `band`, in list order.
    pub(super) fn meeting(&self, band: &Span, mut each: impl FnMut(&Span)) {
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

pub(super) fn cover(known: &[Known], cameras: usize, margin: f64) -> Vec<Cover> {
    (0..cameras)
        .map(|c| {
            let bands: Vec<Span> = known
                .iter()
                .filter_map(|k| k.regions.get(c).copied().flatten())
                .flat_map(|r| r.bands)
                .filter(|b| !b.is_empty())
                .collect();
            let reach = if margin > 0.0 {
                let widened: Vec<Span> = bands.iter().map(|b| b.grown(margin, 0.0)).collect();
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

/// Occupancy of the part of `region` that no known target's silhouette overlaps, with
/// the foreground within the targets' reach (`cover.reach`) explained: foreground there
/// belongs to a tracked person, so it neither creates nor hides a new one. `None` when
/// the silhouettes overlap more than `1 - MIN_UNCOVERED_FRACTION` of the region
/// (occluded, or occluding a tracked person): the camera cannot judge this cell. The
/// reach only ever lowers the occupancy; which cameras judge a cell does not depend on it.
///
/// An occupancy below `floor` fails its cell whatever its exact value, and the reach only
/// lowers it: below `floor` without the reach, it is returned without the reach's lookups.
pub(super) fn unexplained_occupancy(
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
pub(super) fn covered(seg: &Segmentation, band: &Span, rows: &Rows) -> (u64, u64) {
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
