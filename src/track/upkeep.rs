//! Step 6 of [`Tracker::step`]: the background model kept up to date
//! ([`crate::segment::upkeep`]), guarded by every target's and detection's box, and the
//! GPU's copy of each camera's model rewritten where it changed.

use rayon::prelude::*;

use super::Tracker;
use crate::detect::{Detection, top_occupancy};
use crate::occlusion::{Region, Span};
use crate::segment::upkeep::widened;
use crate::segment::{Upkeep, UpkeepReport};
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
                    guards[c].push(widened(&region.span, margin));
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
