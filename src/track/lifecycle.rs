//! Step 4 of [`Tracker::step`]: models for cameras where a target became visible, support,
//! and the removal of targets that left, were lost, coasted too long or duplicate others.

use serde::Serialize;

use super::Tracker;
use super::weigh::overlap_free;
use crate::cue::colour::Appearance;
use crate::detect::top_occupancy;
use crate::occlusion::{Region, Span};
use image::RgbImage;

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
    /// It never moved and its box's top band stayed emptier than a person's: an object
    /// put down, or light on the floor, registered in passing.
    Object,
    /// Its box was light in every camera that sees it ([`super::TrackerConfig::lit_frames`]).
    Light,
}

/// A detection this near where a target was removed as an object is that object...
pub(super) const OBJECT_PLACE_M: f64 = 0.5;
/// ...for this many times `[background] absorb_s` after the removal: by then the object,
/// guarded by nothing, is background.
const OBJECT_PLACE_S_PER_ABSORB_S: f64 = 2.0;

/// Targets registered within this many seconds of the first frame set were in the room
/// when tracking started: standing there is no sign of an object.
const STARTUP_S: f64 = 1.0;

/// A target that has been this far from where it was registered has walked: it is a
/// person, whatever shape it takes later (sitting, bending down).
pub(super) const MOVED_M: f64 = 0.5;

/// With `min_views = 1`, two targets whose boxes overlap by at least this fraction of the
/// smaller one in every camera that sees both are on one silhouette.
const SAME_SILHOUETTE_OVERLAP: f64 = 0.7;

impl Tracker {
    /// `images`: this frame set's, where at hand (for [`Tracker::update_lit`]).
    pub(super) fn lifecycle(&mut self, images: Option<&[Option<RgbImage>]>) -> Vec<(u64, Removal)> {
        // Regions at the new estimates, for the models and the support below.
        self.project_targets();
        let regions = self.target_regions();
        let ids: Vec<u64> = self.targets.iter().map(|t| t.id).collect();
        self.take_models(&regions);
        self.update_support(&regions);
        self.update_stature(&regions);
        self.update_lit(images, &regions);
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
    /// Whether each target has walked since its registration, and for how long one that has
    /// not has looked like an object: its box's top band, on average over the cameras that
    /// see it unoccluded, emptier than [`crate::detect::DetectParams::min_top_occupancy`].
    fn update_stature(&mut self, regions: &[Vec<Option<Region>>]) {
        let min_top = self.config.detect.min_top_occupancy;
        let (absorb_s, object_frames) =
            (self.config.background.absorb_s, self.config.object_frames);
        let still_object_s = self.config.still_object_s;
        let now_s = self.last_timestamp_s.unwrap_or(0.0);
        let started_s = self.first_timestamp_s.unwrap_or(now_s);
        // The places of removed objects are kept until they can have become background.
        self.object_places
            .retain(|(_, removed_s)| now_s - removed_s < OBJECT_PLACE_S_PER_ABSORB_S * absorb_s);
        for (target, regions) in self.targets.iter_mut().zip(regions) {
            let floor_m = target.position_m.truncate();
            target.has_moved |= floor_m.distance(target.registered_m) > MOVED_M;
            // What was there when tracking started is in the background model: only a
            // target registered later can be an object that came since.
            if target.has_moved || target.registered_s - started_s < STARTUP_S {
                target.object_frames = 0;
                continue;
            }
            // Nobody appears in the middle of a room and stands there: a person walks in.
            // A target that has not moved since its registration, for `still_object_s`,
            // is an object put down (or light on the floor).
            if now_s - target.registered_s >= still_object_s {
                target.object_frames = target.object_frames.max(object_frames);
                continue;
            }
            let (mut sum, mut n) = (0.0, 0usize);
            for (c, region) in regions.iter().enumerate() {
                if let (true, Some(region), Some(seg)) =
                    (target.visible[c], region, &self.segmentations[c])
                {
                    sum += top_occupancy(seg, region);
                    n += 1;
                }
            }
            // A frame set that looks like a person takes one that did not back, so that an
            // object whose top band flickers about the threshold is still told.
            if n > 0 && sum < min_top * n as f64 {
                target.object_frames += 1;
            } else if n > 0 {
                target.object_frames = target.object_frames.saturating_sub(1);
            }
        }
    }

    /// Whether this frame set is within [`STARTUP_S`] of the first.
    pub(super) fn starting_up(&self) -> bool {
        match (self.first_timestamp_s, self.last_timestamp_s) {
            (Some(first), Some(now)) => now - first < STARTUP_S,
            _ => true,
        }
    }

    /// Whether a detection at `position_m` is at the place of a removed object.
    pub(super) fn at_object_place(&self, position_m: glam::DVec2) -> bool {
        self.object_places
            .iter()
            .any(|(p, _)| p.distance(position_m) < OBJECT_PLACE_M)
    }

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
        let now_s = self.last_timestamp_s.unwrap_or(0.0);
        let object_places = &mut self.object_places;
        let departed = &mut self.departed;
        let keep_departed = config.reid_s > 0.0;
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
            } else if config.lit_frames > 0 && t.lit_frames >= config.lit_frames {
                Some(Removal::Light)
            } else if t.coast_frames >= config.max_coast_frames {
                Some(Removal::Coasted)
            } else if t.unsupported_frames >= config.unsupported_frames && !spared.contains(&t.id) {
                Some(Removal::Duplicate)
            } else if config.object_frames > 0 && t.object_frames >= config.object_frames {
                Some(Removal::Object)
            } else {
                None
            };
            if let Some(why) = why {
                removed.push((t.id, why));
                if why == Removal::Object {
                    object_places.push((t.position_m.truncate(), now_s));
                }
                if keep_departed
                    && super::reid::may_return(why)
                    && now_s - t.registered_s >= super::reid::MIN_LIFE_S
                {
                    departed.push(super::reid::Departed {
                        id: t.id,
                        position_m: t.position_m.truncate(),
                        removed_s: now_s,
                        reason: why,
                        models: t.models.clone(),
                        has_moved: t.has_moved,
                    });
                }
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
