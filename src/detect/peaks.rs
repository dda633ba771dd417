//! The detections among the passing cells: non-maximum suppression, and each peak refined
//! to the occupancy-weighted centre of its passing neighbours.

use glam::DVec2;

use super::DetectParams;
use super::cover::{Known, cover};
use super::grid::DetectionGrid;
use super::scan::{Detection, OccupancyMap, score_cell};
use crate::segment::Segmentation;

impl DetectionGrid {
    pub(super) fn peaks(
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
