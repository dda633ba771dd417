//! Training the background while the tracker runs, without training the people into it.
//!
//! The next N frame sets go to a background trainer on its own thread while tracking goes
//! on with the old model. Each frame set comes with the targets' projected person boxes,
//! widened by [`MASK_MARGIN`]; a pixel that any box covered in any of those frame sets is
//! not trusted to show the background and keeps the previous model's mean and spread. Only
//! where no target stood is the new model used, so a person standing still through the
//! training is not absorbed (which would leave them untracked, and a ghost where they stood
//! once they walk away).
//!
//! The model that was replaced is kept, so that the GUI can revert to it.
//!
//! Pixels: row-major per camera, `u` right, `v` down, as in [`crate::geometry`].

use std::sync::mpsc;
use std::thread::JoinHandle;

use serde::Serialize;

use super::controls::{Controls, TrainRequest, Training};
use crate::background::{BackgroundError, BackgroundModel};
use crate::geometry::BoxRegion;
use crate::rig::Rig;
use crate::source::{FrameSet, FrameSource};
use crate::track::Tracker;

/// Each side of a target's projected box is pushed out by this fraction of the box's width
/// (left and right) or height (top and bottom): the box is an estimate, and a limb or a
/// shadow may stick out of it.
pub const MASK_MARGIN: f64 = 0.15;

/// Per rig camera, the pixels some target covered during a training.
#[derive(Debug, Clone, PartialEq)]
pub struct CoverMask {
    pub width_px: u32,
    pub height_px: u32,
    pub covered: Vec<bool>,
}

impl CoverMask {
    pub fn new(width_px: u32, height_px: u32) -> CoverMask {
        CoverMask {
            width_px,
            height_px,
            covered: vec![false; width_px as usize * height_px as usize],
        }
    }

    /// Marks the rectangle `[u0, u1) x [v0, v1)` (pixels, any values: cut to the image).
    pub fn cover(&mut self, u0: f64, v0: f64, u1: f64, v1: f64) {
        let clamp = |x: f64, max: u32| x.clamp(0.0, max as f64) as usize;
        let (u0, u1) = (
            clamp(u0.floor(), self.width_px),
            clamp(u1.ceil(), self.width_px),
        );
        let (v0, v1) = (
            clamp(v0.floor(), self.height_px),
            clamp(v1.ceil(), self.height_px),
        );
        let w = self.width_px as usize;
        for v in v0..v1 {
            self.covered[v * w + u0..v * w + u1].fill(true);
        }
    }

    /// Covered pixels, percent of the image.
    pub fn percent(&self) -> f64 {
        let n = self.covered.iter().filter(|&&c| c).count();
        100.0 * n as f64 / self.covered.len().max(1) as f64
    }
}

/// Marks every target's widened box in every camera it projects into.
pub fn cover_targets(tracker: &Tracker, masks: &mut [CoverMask]) {
    let cameras = tracker.rig().cameras();
    for t in tracker.targets() {
        for (camera, mask) in cameras.iter().zip(masks.iter_mut()) {
            if let BoxRegion::InImage { full, .. } = t.shape.project(camera, t.position_m) {
                let (mu, mv) = (
                    (full.u1 - full.u0) * MASK_MARGIN,
                    (full.v1 - full.v0) * MASK_MARGIN,
                );
                mask.cover(full.u0 - mu, full.v0 - mv, full.u1 + mu, full.v1 + mv);
            }
        }
    }
}

/// The new model where nothing covered the pixel, the previous one where something did.
/// A camera whose sizes differ between the models (not the same rig) keeps the new model.
pub fn merge_masked(
    mut trained: BackgroundModel,
    previous: &BackgroundModel,
    masks: &[CoverMask],
) -> BackgroundModel {
    for ((new, old), mask) in trained.cameras.iter_mut().zip(&previous.cameras).zip(masks) {
        let pixels = new.spread.len();
        if old.spread.len() != pixels || mask.covered.len() != pixels {
            continue;
        }
        for (p, _) in mask.covered.iter().enumerate().filter(|(_, c)| **c) {
            new.mean[p * 3..p * 3 + 3].copy_from_slice(&old.mean[p * 3..p * 3 + 3]);
            new.spread[p] = old.spread[p];
        }
    }
    trained
}

/// A short hash (FNV-1a, 64 bits, hex) of a model's means and spreads, so that the GUI and
/// the tests can tell models apart and see a revert bring the old one back.
pub fn fingerprint(model: &BackgroundModel) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for camera in &model.cameras {
        for &b in camera.mean.iter().chain(&camera.spread) {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    format!("{h:016x}")
}

/// Where the background in use came from, as `/api/state` shows it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BackgroundState {
    /// "initial" (the one `serve` started with), "trained" (from the GUI) or "reverted".
    pub source: &'static str,
    /// Frame sets the model in use was trained from (the initial one: as its file says).
    pub frames: usize,
    /// After a masked training: per rig camera, the percent of pixels that kept the previous
    /// model because a target covered them.
    pub kept_percent: Vec<f64>,
    pub fingerprint: String,
    /// A previous model is kept: revert can bring it back.
    pub can_revert: bool,
}

impl BackgroundState {
    pub fn initial(model: &BackgroundModel) -> BackgroundState {
        BackgroundState {
            source: "initial",
            frames: model.frames,
            kept_percent: Vec::new(),
            fingerprint: fingerprint(model),
            can_revert: false,
        }
    }
}

/// Feeds frame sets to a background trainer running on its own thread.
pub struct TrainingRun {
    frames: Option<mpsc::SyncSender<FrameSet>>,
    trainer: JoinHandle<Result<BackgroundModel, BackgroundError>>,
    masks: Vec<CoverMask>,
    sent: usize,
    total: usize,
}

/// The trainer's view of the frame sets sent to it.
struct Fed {
    cameras: Vec<String>,
    frames: mpsc::Receiver<FrameSet>,
    total: usize,
}

impl FrameSource for Fed {
    fn cameras(&self) -> &[String] {
        &self.cameras
    }
    fn next_set(&mut self) -> Result<Option<FrameSet>, crate::source::SourceError> {
        Ok(self.frames.recv().ok())
    }
    fn len_hint(&self) -> Option<u64> {
        Some(self.total as u64)
    }
}

/// A finished training: the merged model and how much of it kept the previous one.
pub struct Trained {
    pub model: BackgroundModel,
    pub frames: usize,
    pub kept_percent: Vec<f64>,
}

impl TrainingRun {
    pub fn start(request: TrainRequest, rig: &Rig) -> TrainingRun {
        let (tx, rx) = mpsc::sync_channel(2);
        let masks = rig
            .cameras()
            .iter()
            .map(|c| CoverMask::new(c.width_px(), c.height_px()))
            .collect();
        let rig = rig.clone();
        let total = request.frames;
        let trainer = std::thread::spawn(move || {
            let mut fed = Fed {
                cameras: rig.cameras().iter().map(|c| c.name().to_string()).collect(),
                frames: rx,
                total,
            };
            crate::background::train(&mut fed, &rig, request.method, Some(total))
        });
        TrainingRun {
            frames: Some(tx),
            trainer,
            masks,
            sent: 0,
            total,
        }
    }

    /// Hands a frame set over, with where `tracker`'s targets stand (its latest estimates);
    /// once `total` have gone, the trainer fits the model.
    pub fn feed(&mut self, set: &FrameSet, tracker: &Tracker, controls: &Controls) {
        let Some(tx) = &self.frames else { return };
        if set.available() < set.images.len() {
            // The trainer needs every camera; a set with one missing is skipped.
            return;
        }
        if tx.send(set.clone()).is_err() {
            self.frames = None;
            return;
        }
        cover_targets(tracker, &mut self.masks);
        self.sent += 1;
        if self.sent >= self.total {
            self.frames = None;
            controls.set_training(Training::Fitting { total: self.total });
        } else {
            controls.set_training(Training::Collecting {
                done: self.sent,
                total: self.total,
            });
        }
    }

    pub fn is_finished(&self) -> bool {
        self.trainer.is_finished()
    }

    /// The trained model with the covered pixels taken from `previous`.
    pub fn finish(self, previous: &BackgroundModel) -> Result<Trained, String> {
        let frames = self.sent;
        match self.trainer.join() {
            Ok(Ok(model)) => Ok(Trained {
                model: merge_masked(model, previous, &self.masks),
                frames,
                kept_percent: self.masks.iter().map(CoverMask::percent).collect(),
            }),
            Ok(Err(e)) => Err(e.to_string()),
            Err(_) => Err("the trainer thread panicked".into()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::background::{CameraBackground, Method};

    fn model(level: u8, spread: u8) -> BackgroundModel {
        BackgroundModel {
            method: Method::Median,
            frames: 3,
            cameras: vec![CameraBackground {
                camera: "c".into(),
                width_px: 5,
                height_px: 3,
                mean: vec![level; 5 * 3 * 3],
                spread: vec![spread; 5 * 3],
            }],
        }
    }

    #[test]
    fn covered_pixels_keep_the_previous_model_and_the_rest_take_the_new() {
        let mut mask = CoverMask::new(5, 3);
        // Cut at the border: columns 2 to 4 of rows 0 and 1.
        mask.cover(2.6, -4.0, 9.0, 1.2);
        let covered: Vec<usize> = (0..15).filter(|&p| mask.covered[p]).collect();
        assert_eq!(covered, vec![2, 3, 4, 7, 8, 9]);
        assert!((mask.percent() - 40.0).abs() < 1e-9);
        let merged = merge_masked(model(200, 9), &model(50, 4), &[mask]);
        let c = &merged.cameras[0];
        for p in 0..15 {
            let (mean, spread) = if covered.contains(&p) {
                (50, 4)
            } else {
                (200, 9)
            };
            assert_eq!(&c.mean[p * 3..p * 3 + 3], &[mean; 3], "pixel {p}");
            assert_eq!(c.spread[p], spread, "pixel {p}");
        }
        assert_ne!(fingerprint(&merged), fingerprint(&model(200, 9)));
        assert_eq!(fingerprint(&model(50, 4)), fingerprint(&model(50, 4)));
    }
}
