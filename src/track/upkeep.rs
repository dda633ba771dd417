//! Step 6 of [`Tracker::step`]: the background model kept up to date
//! ([`crate::segment::upkeep`]), guarded by every target's and detection's box, and the
//! GPU's copy of each camera's model rewritten where it changed.

use rayon::prelude::*;

use super::Tracker;
use crate::detect::{Detection, top_occupancy};
use crate::occlusion::{Region, Span};
use crate::segment::{Light, LocalLight, Upkeep, UpkeepReport};
use crate::source::FrameSet;

impl Tracker {
    /// Per camera, what the upkeep did (`None`: the camera delivered no frame; nothing
    /// where the model is not kept up).
    pub(super) fn keep_background_up(
        &mut self,
        set: &FrameSet,
        detections: &[Detection],
    ) -> Vec<Option<UpkeepReport>> {
        let cameras = self.rig.cameras().len();
        let params = self.config.background;
        if !params.keep_up {
            return set
                .images
                .iter()
                .map(|i| i.as_ref().map(|_| UpkeepReport::default()))
                .collect();
        }
        let guards = self.guards(detections, params.guard_margin);
        self.upkeep.resize_with(cameras, Upkeep::default);
        let timestamp_s = set.timestamp_s;
        let reports: Vec<Option<UpkeepReport>> = self
            .upkeep
            .par_iter_mut()
            .zip(self.background.cameras.par_iter_mut())
            .zip(set.images.par_iter())
            .zip(self.segmentations.par_iter())
            .zip(guards.par_iter().zip(self.lights.par_iter()))
            .map(|((((upkeep, background), image), seg), (guards, light))| {
                let (Some(image), Some(seg)) = (image, seg) else {
                    return None;
                };
                Some(upkeep.step(background, image, seg, guards, light, timestamp_s, &params))
            })
            .collect();
        for (c, report) in reports.iter().enumerate() {
            if report.is_some_and(|r| r.absorbed_px > 0)
                && let Err(e) = self.scorer.write_background(c, &self.background.cameras[c])
            {
                self.gpu_failed("background upkeep", e);
            }
        }
        reports
    }

    /// Per camera, the spans no pixel of which is absorbed, widened by `margin`: the box
    /// of every target at its estimate and of every detection, unless it looks like an
    /// object (a target that never moved and whose top band was emptier than a person's
    /// in this frame set, a detection whose top band is): an object is not guarded, or it
    /// would never become background.
    fn guards(&self, detections: &[Detection], margin: f64) -> Vec<Vec<Span>> {
        let shape = self.config.shape;
        let targets = self
            .targets
            .iter()
            .filter(|t| t.object_frames == 0)
            .map(|t| self.project(&shape, t.position_m));
        let detections = detections
            .iter()
            .filter(|d| !self.at_object_place(d.position_m))
            .map(|d| self.project(&shape, d.position_m.extend(0.0)))
            .filter(|regions| self.is_tall(regions));
        let mut guards = vec![Vec::new(); self.rig.cameras().len()];
        for regions in targets.chain(detections) {
            for (c, region) in regions.into_iter().enumerate() {
                if let Some(region) = region {
                    guards[c].push(region.span.grown(margin, margin));
                }
            }
        }
        guards
    }

    /// Whether a box with these regions (per rig camera) has a person's top band: at
    /// least [`crate::detect::DetectParams::min_top_occupancy`] full on average over the
    /// cameras that delivered.
    pub(super) fn is_tall(&self, regions: &[Option<Region>]) -> bool {
        let (mut sum, mut n) = (0.0, 0usize);
        for (region, seg) in regions.iter().zip(&self.segmentations) {
            if let (Some(region), Some(seg)) = (region, seg) {
                sum += top_occupancy(seg, region);
                n += 1;
            }
        }
        n > 0 && sum >= self.config.detect.min_top_occupancy * n as f64
    }
}

/// One camera's background in one frame set, as fractions of its image: what `--json-out`
/// and the robot link's `targets` reply say.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BackgroundState {
    /// Pixels absorbed into the background model in this frame set (0 with
    /// `[background] keep_up = false`).
    pub updated: f64,
    /// Pixels that differ from the model outside every box, counting towards absorption.
    pub waiting: f64,
    /// Where the light was followed per tile ([`LocalLight`]): the fraction of the
    /// image's tiles whose light differs from the camera's.
    pub local_light: f64,
    /// The bounding box of those tiles in pixels, `[u0, v0, u1, v1]`; `null` where there
    /// are none.
    pub local_light_px: Option<[u32; 4]>,
}

impl BackgroundState {
    pub fn new(
        report: &UpkeepReport,
        local: Option<&LocalLight>,
        light: &Light,
        size_px: (u32, u32),
    ) -> BackgroundState {
        let image_px = size_px.0 as u64 * size_px.1 as u64;
        let fraction = |px: u32| px as f64 / image_px.max(1) as f64;
        BackgroundState {
            updated: fraction(report.absorbed_px),
            waiting: fraction(report.waiting_px),
            local_light: local.map_or(0.0, |l| {
                l.followed_tiles(light) as f64 / l.gains.len().max(1) as f64
            }),
            local_light_px: local.and_then(|l| l.followed_bounds(light, size_px)),
        }
    }
}

impl Tracker {
    /// Camera `c`'s upkeep per pixel, for display ([`Upkeep::marks`]: absorbed within the
    /// last `recent_s`, waiting, neither); empty before its first frame or without upkeep.
    pub fn upkeep_marks(&self, c: usize, recent_s: f32) -> Vec<u8> {
        self.upkeep
            .get(c)
            .map_or_else(Vec::new, |u| u.marks(recent_s))
    }

    /// Per rig camera, its background in the last frame set (`None`: no frame, or a
    /// camera node segmented it).
    pub fn background_states(&self) -> Vec<Option<BackgroundState>> {
        (0..self.rig.cameras().len())
            .map(|c| {
                let upkeep = self.upkept.get(c).and_then(Option::as_ref)?;
                let seg = self.segmentations.get(c).and_then(Option::as_ref)?;
                Some(BackgroundState::new(
                    upkeep,
                    self.local_lights.get(c).and_then(Option::as_ref),
                    &self.lights[c],
                    (seg.width_px, seg.height_px),
                ))
            })
            .collect()
    }
}
