//! The GUI's background controls, acted on between frame sets: Train collects the next N
//! frame sets into a background trainer on its own thread while tracking goes on with the
//! old model, then swaps the new model in (targets kept; pixels the targets covered
//! meanwhile keep the old model, [`crate::gui::retrain`]); the replaced model is kept for
//! Revert.

use crate::background::BackgroundModel;
use crate::gui::retrain::{BackgroundState, TrainingRun, fingerprint};
use crate::gui::{Controls, Training};
use crate::rig::Rig;
use crate::track::{Input, Tracker};

/// A training under way, and the model the last training replaced.
pub struct BackgroundSwap {
    training: Option<TrainingRun>,
    previous: Option<BackgroundModel>,
    /// With camera nodes the images stay at the nodes: no training here.
    nodes: bool,
}

impl BackgroundSwap {
    pub fn new(nodes: bool) -> BackgroundSwap {
        BackgroundSwap {
            training: None,
            previous: None,
            nodes,
        }
    }

    /// Puts the previous model back, if the GUI asked and there is one; true when it did.
    pub fn revert_if_asked(&mut self, tracker: &mut Tracker, controls: &Controls) -> bool {
        if !controls.take_revert_request() {
            return false;
        }
        let Some(model) = self.previous.take() else {
            return false;
        };
        let frames = model.frames;
        let fingerprint = fingerprint(&model);
        match tracker.set_background(model) {
            Ok(()) => {
                tracing::info!("background reverted to the previous model");
                controls.set_background(BackgroundState {
                    source: "reverted",
                    frames,
                    kept_percent: Vec::new(),
                    fingerprint,
                    can_revert: false,
                });
                true
            }
            Err(e) => {
                tracing::error!("background revert failed: {e}");
                false
            }
        }
    }

    /// Starts a training the GUI asked for (none while one is under way).
    pub fn start_if_asked(&mut self, controls: &Controls, rig: &Rig) {
        if self.nodes && controls.take_training_request().is_some() {
            controls.set_training(Training::Failed {
                message: "with camera nodes the background is trained at the nodes".into(),
            });
        }
        if self.training.is_none()
            && let Some(request) = controls.take_training_request()
        {
            tracing::info!(
                "training the background from the next {} frame sets",
                request.frames
            );
            self.training = Some(TrainingRun::start(request, rig));
        }
    }

    /// Hands a frame set to the training under way; once it has finished, swaps the new
    /// model in and returns how it ended, for the GUI.
    pub fn take(
        &mut self,
        input: &Input,
        tracker: &mut Tracker,
        controls: &Controls,
    ) -> Option<Training> {
        if let Some(run) = self.training.as_mut()
            && let Some(images) = input.images()
        {
            run.feed(images, tracker, controls);
        }
        let run = self.training.take_if(|r| r.is_finished())?;
        let trained = match run.finish(tracker.background()) {
            Ok(trained) => trained,
            Err(message) => return Some(Training::Failed { message }),
        };
        let state = BackgroundState {
            source: "trained",
            frames: trained.frames,
            kept_percent: trained.kept_percent,
            fingerprint: fingerprint(&trained.model),
            can_revert: true,
        };
        let old = tracker.background().clone();
        Some(match tracker.set_background(trained.model) {
            Ok(()) => {
                tracing::info!(
                    "background trained from {} frame sets and in use (pixels covered by targets kept the previous model: {:.1?} %)",
                    trained.frames,
                    state.kept_percent
                );
                self.previous = Some(old);
                controls.set_background(state);
                Training::Done {
                    frames: trained.frames,
                }
            }
            Err(e) => Training::Failed {
                message: e.to_string(),
            },
        })
    }
}
