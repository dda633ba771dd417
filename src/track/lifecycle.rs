//! Step 4 of [`Tracker::step`]: models for cameras where a target became visible, support,
//! and the removal of targets that left, were lost, coasted too long or duplicate others.

use serde::Serialize;

use super::Tracker;
use super::weigh::overlap_free;
use crate::cue::colour::Appearance;
use crate::occlusion::{Region, Span};

/// Unsupported targets closer than this take each other's support away: only the weakest
/// of them is removed at a time.
const UNSUPPORTED_NEIGHBOURHOOD_M: f64 = 1.0;

/// Why a target was removed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Removal {
    LeftArea,
    Lost,
    Coasted,
    Duplicate,
}

/// With `min_views = 1`, two targets whose boxes overlap by at least this fraction of the
/// smaller one in every camera that sees both are on one silhouette.
const SAME_SILHOUETTE_OVERLAP: f64 = 0.7;

impl Tracker {
    pub(super) fn lifecycle(&mut self) -> Vec<(u64, Removal)> {
        // Regions at the new estimates, for the models and the support below.
        self.project_targets();
        let regions = self.target_regions();
        let ids: Vec<u64> = self.targets.iter().map(|t| t.id).collect();
        self.take_models(&regions);
        self.update_support(&regions);
        let mut removed = self.remove_expired();
        self.remove_merged(&ids, &regions, &mut removed);
        let projected = std::mem::take(&mut self.projected);
        self.projected = ids
            .into_iter()
            .zip(projected)
            .filter(|(id, _)| !removed.iter().any(|(r, _)| r == id))
            .map(|(_, p)| p)
            .collect();
        removed
    }

    /// Models for the cameras where a target is visible, overlaps no other target and has
    /// none yet (colour, and each cue beyond colour that needs one).
    fn take_models(&mut self, regions: &[Vec<Option<Region>>]) {
        // Which models to take: (target, camera, colour's missing, cues missing).
        let mut wanted: Vec<(usize, usize, bool, Vec<usize>)> = Vec::new();
        for i in 0..self.targets.len() {
            for c in 0..self.rig.cameras().len() {
                let target = &self.targets[i];
                let colour_missing = target.models[c].is_none();
                let cues_missing: Vec<usize> = (0..self.cues.len())
                    .filter(|&q| self.cues[q].needs_model() && target.cue_models[q][c].is_none())
                    .collect();
                if !target.visible[c] || (!colour_missing && cues_missing.is_empty()) {
                    continue;
                }
                let (Some(_), Some(region)) = (&self.segmentations[c], &regions[i][c]) else {
                    continue;
                };
                let others = regions
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != i)
                    .filter_map(|(_, r)| r[c].as_ref());
                if overlap_free(region, others) {
                    wanted.push((i, c, colour_missing, cues_missing));
                }
            }
        }
        if wanted.iter().any(|w| !w.3.is_empty()) {
            self.refresh_cpu_cues();
        }
        for (i, c, colour_missing, cues_missing) in wanted {
            let (Some(seg), Some(region)) = (&self.segmentations[c], &regions[i][c]) else {
                continue;
            };
            if colour_missing {
                self.targets[i].models[c] = Appearance::from_region(seg, region);
            }
            for q in cues_missing {
                self.targets[i].cue_models[q][c] = self.cues[q].model(c, region, seg);
            }
        }
    }

    /// Support: the foreground that only this target explains, in its best camera. A
    /// filter that has settled beside a person another target already explains has almost
    /// none in every view; a real neighbour has some in at least one.
    fn update_support(&mut self, regions: &[Vec<Option<Region>>]) {
        for (i, target) in self.targets.iter_mut().enumerate() {
            if target.scored_cameras < self.config.min_views {
                continue;
            }
            let mut support: f64 = 0.0;
            for c in 0..self.rig.cameras().len() {
                let (Some(region), Some(seg), true) =
                    (regions[i][c], &self.segmentations[c], target.visible[c])
                else {
                    continue;
                };
                let others: Vec<Span> = regions
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != i)
                    .filter_map(|(_, r)| r[c].map(|r| r.span))
                    .filter(|s| !s.intersect(&region.span).is_empty())
                    .collect();
                let split = crate::detect::exclusive_foreground(seg, &region, &others);
                let total = (split.area_px + split.covered_px).max(1);
                support = support.max(split.foreground_px as f64 / total as f64);
            }
            target.support = support;
            if support < self.config.min_support {
                target.unsupported_frames += 1;
            } else {
                target.unsupported_frames = 0;
            }
        }
    }

    /// Removes the targets that left the area, were lost, coasted too long or stayed
    /// unsupported.
    fn remove_expired(&mut self) -> Vec<(u64, Removal)> {
        let mut removed = Vec::new();
        let area = self.rig.area().clone();
        for target in &mut self.targets {
            if area.contains(target.position_m.truncate()) {
                target.outside_frames = 0;
            } else {
                target.outside_frames += 1;
            }
        }
        let config = &self.config;
        // Of unsupported targets near each other (they take each other's support away),
        // only the weakest goes; the others get their support back once it has.
        let expired: Vec<usize> = (0..self.targets.len())
            .filter(|&i| self.targets[i].unsupported_frames >= config.unsupported_frames)
            .collect();
        let spared: Vec<u64> = expired
            .iter()
            .filter(|&&i| {
                let a = &self.targets[i];
                expired.iter().any(|&j| {
                    let b = &self.targets[j];
                    j != i
                        && a.position_m.truncate().distance(b.position_m.truncate())
                            < UNSUPPORTED_NEIGHBOURHOOD_M
                        && (b.quality, std::cmp::Reverse(b.id))
                            < (a.quality, std::cmp::Reverse(a.id))
                })
            })
            .map(|&i| self.targets[i].id)
            .collect();
        self.targets.retain(|t| {
            let why = if t.outside_frames >= config.exit_frames {
                Some(Removal::LeftArea)
            } else if t.low_frames >= config.lost_frames {
                Some(Removal::Lost)
            } else if t.coast_frames >= config.max_coast_frames {
                Some(Removal::Coasted)
            } else if t.unsupported_frames >= config.unsupported_frames && !spared.contains(&t.id) {
                Some(Removal::Duplicate)
            } else {
                None
            };
            if let Some(why) = why {
                removed.push((t.id, why));
            }
            why.is_none()
        });
        removed
    }

    /// Duplicates: the weaker of two targets closer than the merge distance for
    /// `merge_frames` frame sets in a row goes (people brushing past each other can pull
    /// two filters together for a moment; they part again when the people do). `ids` and
    /// `regions` are of the targets before [`Tracker::remove_expired`].
    fn remove_merged(
        &mut self,
        ids: &[u64],
        regions: &[Vec<Option<Region>>],
        removed: &mut Vec<(u64, Removal)>,
    ) {
        let config = &self.config;
        let merge2 = config.merge_distance_m * config.merge_distance_m;
        let mut merging = vec![false; self.targets.len()];
        // With a single view the depth along a ray is the least certain coordinate, and
        // two filters on one silhouette can sit metres apart on the floor: there they are
        // duplicates where their boxes overlap in every camera that sees both.
        let region_of = |id: u64| ids.iter().position(|&k| k == id).map(|i| &regions[i]);
        let one_silhouette = |a: u64, b: u64| {
            if config.min_views >= 2 {
                return false;
            }
            let (Some(ra), Some(rb)) = (region_of(a), region_of(b)) else {
                return false;
            };
            let mut shared = 0;
            for (x, y) in ra.iter().zip(rb) {
                let (Some(x), Some(y)) = (x, y) else {
                    continue;
                };
                let smaller = x.span.area_px().min(y.span.area_px()).max(1);
                let overlap = x.span.intersect(&y.span).area_px();
                if (overlap as f64) < SAME_SILHOUETTE_OVERLAP * smaller as f64 {
                    return false;
                }
                shared += 1;
            }
            shared > 0
        };
        for i in 0..self.targets.len() {
            for j in i + 1..self.targets.len() {
                let (a, b) = (&self.targets[i], &self.targets[j]);
                if a.position_m
                    .truncate()
                    .distance_squared(b.position_m.truncate())
                    < merge2
                    || one_silhouette(a.id, b.id)
                {
                    // Ties go to the older target (lower ID, earlier in the list).
                    let weaker = if b.quality > a.quality { i } else { j };
                    merging[weaker] = true;
                }
            }
        }
        let mut gone = vec![false; self.targets.len()];
        for (i, target) in self.targets.iter_mut().enumerate() {
            target.merging_frames = if merging[i] {
                target.merging_frames + 1
            } else {
                0
            };
            if target.merging_frames >= config.merge_frames.max(1) {
                gone[i] = true;
                removed.push((target.id, Removal::Duplicate));
            }
        }
        let mut k = 0;
        self.targets.retain(|_| {
            k += 1;
            !gone[k - 1]
        });
    }
}
