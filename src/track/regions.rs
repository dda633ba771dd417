//! Step 2 of [`Tracker::step`] and what it rests on: every target's region in every
//! camera at its current estimate, and the occlusion test far to near.

use glam::DVec3;
use rayon::prelude::*;

use super::Tracker;
use super::weigh::nearer_spans;
use crate::cue::colour;
use crate::detect::Known;
use crate::geometry::PersonBox;
use crate::occlusion::{self, MIN_UNCOVERED_FRACTION, Region};

impl Tracker {
    /// The region of `shape` at `position_m` in every rig camera, whether or not it
    /// delivered a frame in this set (see [`Tracker::delivered`]).
    pub(super) fn project(&self, shape: &PersonBox, position_m: DVec3) -> Vec<Option<Region>> {
        self.rig
            .cameras()
            .iter()
            .map(|c| occlusion::region(c, shape, position_m))
            .collect()
    }

    /// `regions` without the cameras that delivered no frame in this set.
    pub(super) fn delivered(&self, regions: &[Option<Region>]) -> Vec<Option<Region>> {
        regions
            .iter()
            .zip(&self.in_set)
            .map(|(r, &delivered)| r.filter(|_| delivered))
            .collect()
    }

    /// Projects every target at its current estimate, once per step (after the filters
    /// moved them); the occlusion test of the next step, the lifecycle and the detection
    /// scan all read these.
    pub(super) fn project_targets(&mut self) {
        let projected = self
            .targets
            .par_iter()
            .map(|t| self.project(&t.shape, t.position_m))
            .collect();
        self.projected = projected;
    }

    /// Every target's region per camera at its current estimate (in `targets` order), in
    /// the cameras that delivered.
    pub(super) fn target_regions(&self) -> Vec<Vec<Option<Region>>> {
        debug_assert_eq!(self.projected.len(), self.targets.len());
        self.projected.iter().map(|r| self.delivered(r)).collect()
    }

    /// The targets as the detection scan and registration see them.
    pub(super) fn known_targets(&self) -> Vec<Known> {
        self.targets
            .iter()
            .zip(self.target_regions())
            .map(|(t, regions)| Known {
                position_m: t.position_m.truncate(),
                regions,
            })
            .collect()
    }

    pub(super) fn occlusion_test(&mut self) {
        self.regions = self.target_regions();
        for c in 0..self.rig.cameras().len() {
            let in_camera: Vec<Option<Region>> = self.regions.iter().map(|r| r[c]).collect();
            let uncovered = occlusion::uncovered_fractions(&in_camera);
            for (target, f) in self.targets.iter_mut().zip(uncovered) {
                target.visible[c] = f >= MIN_UNCOVERED_FRACTION;
                target.uncovered[c] = f;
            }
        }
    }

    /// Diagnostics: what a hypothesis at `position_m` for target `id` scores in each camera
    /// against the last step's segmentation and occlusion test: `(camera, visible, score)`
    /// for every camera where the target has a model and the box projects.
    pub fn probe(&self, id: u64, position_m: DVec3) -> Vec<(usize, bool, colour::Score)> {
        let Some(i) = self.targets.iter().position(|t| t.id == id) else {
            return Vec::new();
        };
        if self.regions.len() != self.targets.len() {
            return Vec::new();
        }
        let target = &self.targets[i];
        let exclude = nearer_spans(&self.regions, i);
        (0..self.rig.cameras().len())
            .filter_map(|c| {
                let seg = self.segmentations[c].as_ref()?;
                let model = target.models[c].as_ref()?;
                let region = occlusion::region(&self.rig.cameras()[c], &target.shape, position_m)?;
                let score = colour::bhattacharyya(seg, &region, model, &exclude[c]);
                Some((c, target.visible[c], score))
            })
            .collect()
    }
}
