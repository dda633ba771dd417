//! The cues beyond colour in a step: the frame state and each cue's feature images, and
//! the online rating that weighs the cues (adaptive fusion).

use std::time::Instant;

use super::times::{StageTimes, ms};
use super::{InputRef, Tracker, TrackerConfig};
use crate::cue::{CueName, Model, Reference};
use crate::features;
use crate::occlusion::Region;
use crate::rating::Rater;
use crate::source::FrameSet;

/// The rater of a tracker's cues (colour where enabled, and the cues beyond colour): the
/// models of `[rating] models` where it has them, else the built-in ones. A folder whose
/// models do not load is reported and the built-in models are used (the command line
/// checks them before it builds a tracker: [`crate::rating::load_models`]).
pub(super) fn rater_for(config: &TrackerConfig, cameras: usize) -> Option<Rater> {
    let cues: Vec<CueName> = CueName::ALL
        .into_iter()
        .filter(|c| config.cue.enabled.contains(c))
        .collect();
    let models = crate::rating::load_models(&cues, config.rating.models.as_deref())
        .or_else(|e| {
            tracing::error!("{e}; the built-in models rate the cues");
            crate::rating::load_models(&cues, None)
        })
        .map_err(|e| tracing::error!("{e}; the cues are not rated"))
        .ok()?;
    Some(Rater::new(config.rating.clone(), cues, models, cameras))
}

impl Tracker {
    /// The frame state and every cue's feature images of a frame set (when a cue beyond
    /// colour is in use).
    pub(super) fn prepare_cues(&mut self, set: &FrameSet, times: &mut StageTimes) {
        if self.cues.is_empty() {
            return;
        }
        let t = Instant::now();
        features::advance_all(&mut self.frames, &set.images);
        if !self.scorer.cue_names().is_empty() {
            let delivered: Vec<bool> = set.images.iter().map(Option::is_some).collect();
            if let Err(e) = self.scorer.prepare_features(&delivered) {
                self.gpu_failed("cue features", e);
            }
        }
        times.features = ms(t);
        let on_device = self.scorer.cue_names();
        for (q, cue) in self.cues.iter_mut().enumerate() {
            // A cue the GPU scores prepares its CPU features only when a registration
            // needs a model from them (`register`).
            self.cpu_cues_stale[q] = on_device.contains(&cue.name());
            if self.cpu_cues_stale[q] {
                continue;
            }
            let t = Instant::now();
            cue.prepare(&self.frames);
            times.add_cue(cue.name(), ms(t));
        }
    }

    /// Rates the cues in the cameras that are due ([`Rater::observe`]) and sets the
    /// weights the scoring uses.
    pub(super) fn rate_cues(&mut self, input: InputRef<'_>) {
        let Some(rater) = &mut self.rater else {
            return;
        };
        match input {
            InputRef::Images(set) => {
                rater.observe(set.index, &set.images, &self.frames);
            }
            InputRef::Feeds(set) => {
                let thumbs = (0..self.cue_weights.len())
                    .map(|c| set.feeds.get(c).and_then(|f| f.as_ref()).map(|f| f.thumb()))
                    .collect();
                rater.observe_thumbs(set.index, thumbs, &self.frames);
            }
        }
        for (c, weights) in self.cue_weights.iter_mut().enumerate() {
            for cue in CueName::ALL {
                weights[cue as usize] = rater.weight(c, cue);
            }
        }
        self.all_dropped = rater.all_dropped();
        for (c, (down, lens)) in self
            .rated_down
            .iter_mut()
            .zip(&mut self.lens_trouble)
            .enumerate()
        {
            *down = rater.rated_down(c);
            *lens = rater.lens_trouble(c);
        }
    }

    /// Per camera, the class and weight of every rated cue (empty without adaptive
    /// fusion).
    pub fn ratings(&self) -> Vec<Vec<crate::rating::Rating>> {
        self.rater.as_ref().map(Rater::ratings).unwrap_or_default()
    }

    /// [`Tracker::ratings`] by camera name and cue name, as `--json-out` and the link
    /// report them (empty without adaptive fusion).
    pub fn ratings_by_camera(&self) -> crate::rating::CueWeights {
        self.rig
            .cameras()
            .iter()
            .zip(self.ratings())
            .map(|(camera, ratings)| {
                let cues = ratings
                    .into_iter()
                    .map(|r| {
                        let weight = crate::rating::CueWeight {
                            class: r.class,
                            weight: r.weight,
                        };
                        (r.cue.to_string(), weight)
                    })
                    .collect();
                (camera.name().to_string(), cues)
            })
            .collect()
    }

    /// Whether every cue is dropped in every camera, so that the targets coast.
    pub fn all_cues_dropped(&self) -> bool {
        self.all_dropped
    }

    /// Prepares on the CPU, for this frame set, the cues whose models a registration is
    /// about to take and whose features only the GPU has.
    pub(super) fn refresh_cpu_cues(&mut self) {
        for (q, cue) in self.cues.iter_mut().enumerate() {
            if self.cpu_cues_stale[q] && cue.needs_model() {
                cue.prepare(&self.frames);
                self.cpu_cues_stale[q] = false;
            }
        }
    }

    /// Segmentation, frame state and cue features of a frame set, without tracking (for
    /// calibration).
    pub fn prepare(&mut self, set: &FrameSet) {
        self.segment(set);
        self.await_labels(set);
        self.prepare_cues(set, &mut StageTimes::default());
    }

    /// Segments a frame set without tracking (for `register_at` before the first step).
    pub fn segment_only(&mut self, set: &FrameSet) {
        self.segment(set);
        self.await_labels(set);
    }

    /// Cue `q`'s reference in camera `c` at `region`, what its hypotheses there are
    /// compared with: `None` where the cue needs a model and `model` is none, where the
    /// camera has no labels in this frame set, or where the cue cannot judge there. The
    /// tracker's scoring, the likelihood calibration and the rating labels all build their
    /// references here.
    pub fn cue_reference(
        &self,
        q: usize,
        c: usize,
        region: &Region,
        model: Option<&Model>,
    ) -> Option<Reference> {
        let cue = &self.cues[q];
        if cue.needs_model() && model.is_none() {
            return None;
        }
        let seg = self.segmentations[c].as_ref()?;
        cue.reference(&crate::cue::ReferenceAt {
            camera: c,
            frames: self.frames[c].as_ref(),
            region,
            seg,
            model,
        })
    }
}
