//! The tracker: per frame set, segmentation, occlusion test, one SIR particle filter per
//! target over a shared particle budget, lifecycle, and detection of new targets.
//!
//! Order within [`Tracker::step`]:
//! 1. segment every camera's image (foreground, shadow, hue-saturation bins, integral);
//! 2. occlusion test at the targets' current estimates, per camera, far to near;
//! 3. each filter moves its particles (Brownian), weights them by the colour likelihood
//!    averaged over the cameras where the target is visible and has a model, takes the
//!    weighted mean, smooths it exponentially and resamples; with fewer than two such
//!    cameras it coasts (moves its particles, keeps its estimate);
//! 4. close passes: two targets that came out of a close pass on each other's person
//!    (judged by their velocities before and after, `crossing`) trade identities;
//!    lifecycle: cameras that became visible get a model; a target that left the area, lost
//!    its likelihood for [`TrackerConfig::lost_frames`] frames or coasted too long is
//!    removed; of two targets closer than [`TrackerConfig::merge_distance_m`] the weaker is
//!    removed, so two filters never settle on one person;
//! 5. the detection scan registers new targets; the particle budget is re-split;
//! 6. the background model is kept up to date where no target's or detection's box is
//!    (`upkeep`).
//!
//! Coordinates: world metres, z up, the floor at z = 0; a target's position is its box's
//! ground point. Every random draw comes from the target's own seeded RNG, so results do
//! not depend on thread scheduling.

mod backend;
pub mod calibrate;
mod config;
pub mod crossing;
mod cues;
pub mod feed;
pub mod filter;
mod front;
mod health;
mod input;
mod labelling;
pub mod labels;
mod lifecycle;
pub mod refine;
mod regions;
mod register;
pub mod reid;
mod score;
mod scorer;
mod target;
mod times;
mod upkeep;
mod weigh;

use std::time::Instant;

use glam::DVec2;
use image::RgbImage;
use rayon::prelude::*;

pub use crate::cue::colour::Appearance;
pub use crate::cue::score::{TargetJob, ViewJob};
pub use backend::{Backend, BackendError};
pub use config::{
    ConfigError, DEFAULT_PARTICLES, InvalidParameter, MAX_PARTICLES, TrackerConfig, check_models,
    config_to_toml, load_config, parse_config,
};
use cues::rater_for;
pub use feed::{CameraFeed, FEED_VERSION, FeedError};
pub use filter::ParticleFilter;
pub use health::{CameraHealth, HealthState, PersonObservation, Shift};
pub use input::{FeedSet, ImageInput, Input, InputRef, InputSource};
pub use labelling::relevant_rows;
pub use lifecycle::Removal;
pub use register::particle_share;
pub use reid::Reidentified;
pub use target::Target;
pub use times::StageTimes;
use times::ms;
pub use upkeep::BackgroundState;

use crate::background::BackgroundModel;
use crate::cue::{Cue, CueName};
use crate::detect::{Detection, DetectionGrid, OccupancyMap};
use crate::features::CameraFrames;
use crate::occlusion::Region;
use crate::rating::Rater;
use crate::rig::Rig;
use crate::segment::{FloorViews, Light, LocalLight, Segmentation, Upkeep, UpkeepReport};

/// What one step produced.
#[derive(Debug, Clone, Default)]
pub struct StepReport {
    pub index: u64,
    pub timestamp_s: f64,
    pub detections: Vec<Detection>,
    pub registered: Vec<u64>,
    pub removed: Vec<(u64, Removal)>,
    /// Registrations of this frame set that took a departed target's ID back ([`reid`]).
    pub reidentified: Vec<Reidentified>,
    /// Pairs of targets that traded identities after a close pass.
    pub swapped: Vec<(u64, u64)>,
    /// Per rig camera, what keeping its background up to date did in this frame set
    /// (`None`: no frame, or camera-node input; nothing with `[background] keep_up =
    /// false`).
    pub background: Vec<Option<UpkeepReport>>,
    pub stage_ms: StageTimes,
}

pub struct Tracker {
    rig: Rig,
    background: BackgroundModel,
    config: TrackerConfig,
    grid: DetectionGrid,
    seed: u64,
    segmentations: Vec<Option<Segmentation>>,
    /// Per camera, whether it delivered a frame in this frame set (known before its labels
    /// are, on the GPU path).
    in_set: Vec<bool>,
    /// Per camera, whether it delivered a frame in this frame set, drifted or not
    /// (`in_set` leaves a drifted camera out).
    delivered: Vec<bool>,
    /// The GPU's labels of this frame set have been submitted but not read back yet
    /// ([`Tracker::await_labels`]).
    labels_pending: bool,
    /// Per target (in `targets` order) and camera, the region at the current estimate,
    /// from this frame's occlusion test.
    regions: Vec<Vec<Option<Region>>>,
    /// Where shadow may be, and the cross-view floor correspondences that confirm it.
    floor_views: FloorViews,
    /// Per target (in `targets` order) and rig camera, the region at its current estimate
    /// (projected once per step, see [`Tracker::project_targets`]).
    projected: Vec<Vec<Option<Region>>>,
    /// Per camera and image row, the columns segmentation needs to look at.
    relevant_rows: Vec<Vec<(u32, u32)>>,
    /// Per camera, the light of its latest frame against its background model.
    lights: Vec<Light>,
    /// Per camera, its light per tile where that differs from `lights`.
    local_lights: Vec<Option<LocalLight>>,
    /// Per camera, how long each pixel has differed from the background model.
    upkeep: Vec<Upkeep>,
    /// Per camera, what the upkeep did in the last frame set.
    upkept: Vec<Option<UpkeepReport>>,
    targets: Vec<Target>,
    next_id: u64,
    occupancy: OccupancyMap,
    /// Detections of the last frame set and for how many frame sets each has been seen.
    pending: Vec<(DVec2, u32)>,
    last_timestamp_s: Option<f64>,
    /// The first frame set's timestamp: targets registered within a second of it were in
    /// the room when tracking started.
    first_timestamp_s: Option<f64>,
    /// Where targets were removed as objects, and when: detections there are neither
    /// registered nor guarded until the object has had time to become background.
    object_places: Vec<(DVec2, f64)>,
    /// Where detections were refused as light in the last frame set.
    lit_refused: Vec<DVec2>,
    /// Targets lost or gone out of the area, kept for re-identification ([`reid`]).
    departed: Vec<reid::Departed>,
    /// Registrations of this frame set that took a departed target's ID back.
    reidentified: Vec<Reidentified>,
    /// Re-identifications so far: each re-identified target's filter draws from a stream
    /// of its own.
    reid_count: u64,
    /// Where the image work runs (the CPU, or the GPU kernels): chosen once, and replaced
    /// by the CPU when the GPU fails mid-run.
    scorer: Box<dyn scorer::Scorer>,
    /// Per camera, the current and previous frame (kept only when a cue beyond colour
    /// is in use).
    frames: Vec<Option<CameraFrames>>,
    /// The cues beyond colour in use, in [`CueName`] order.
    cues: Vec<Box<dyn Cue>>,
    /// Set when the GPU path failed mid-run and the CPU took over.
    gpu_failure: Option<String>,
    /// Per cue: its CPU features are not this frame set's (the GPU prepared its own).
    cpu_cues_stale: Vec<bool>,
    /// The online rating of the cues, with adaptive fusion.
    rater: Option<Rater>,
    /// Per camera and cue (indexed by [`CueName`]), the weight the rating gives it (1
    /// without a rating).
    cue_weights: Vec<[f32; 4]>,
    /// Every cue is dropped in every camera: the targets coast.
    all_dropped: bool,
    /// Per camera, whether its latest rating put some cue at OK or worse: it is then left
    /// out of the detection scan.
    rated_down: Vec<bool>,
    /// Per camera, what its latest rating found wrong with its lens (a smudge, the sun in
    /// it): it is then `degraded` and left out of the detection scan.
    lens_trouble: Vec<Option<String>>,
    /// Per camera, its agreement with the others ([`health`]).
    drift: Vec<health::Drift>,
    /// Per camera, the background it was calibrated with, to align its frames to (kept
    /// when the background is retrained: the calibration has not changed).
    references: Vec<Option<health::Reference>>,
    /// Frame sets since the frames were last aligned to their references.
    sets_since_aligned: u32,
    /// Where the cameras saw the tracked people in the last frame set.
    observations: Vec<health::PersonObservation>,
}

impl Tracker {
    /// A tracker for `rig` with a trained `background` (one model per rig camera).
    pub fn new(
        rig: Rig,
        background: BackgroundModel,
        mut config: TrackerConfig,
        seed: u64,
    ) -> Tracker {
        config.detect.min_cameras = config.min_views;
        let grid = DetectionGrid::for_params(&rig, &config.shape, &config.detect);
        let cameras = rig.cameras().len();
        let floor_views = FloorViews::new(&rig, config.segment.shadow_margin_m);
        let relevant_rows = relevant_rows(&rig, &config.shape);
        let cues = config.cue.build(cameras);
        let cues_len = cues.len();
        let rater = config
            .rating
            .adaptive
            .then(|| rater_for(&config, cameras))
            .flatten()
            .map(|mut rater| {
                rater.set_backgrounds(&background);
                rater
            });
        let references = background
            .cameras
            .par_iter()
            .zip(rig.cameras().par_iter())
            .map(|(b, camera)| health::Reference::new(b, camera))
            .collect();
        Tracker {
            floor_views,
            relevant_rows,
            rig,
            background,
            config,
            grid,
            seed,
            segmentations: vec![None; cameras],
            in_set: vec![false; cameras],
            delivered: vec![false; cameras],
            lights: vec![Light::UNCHANGED; cameras],
            local_lights: vec![None; cameras],
            upkeep: vec![Upkeep::default(); cameras],
            upkept: vec![None; cameras],
            labels_pending: false,
            regions: Vec::new(),
            projected: Vec::new(),
            targets: Vec::new(),
            next_id: 1,
            occupancy: OccupancyMap::default(),
            pending: Vec::new(),
            last_timestamp_s: None,
            first_timestamp_s: None,
            object_places: Vec::new(),
            lit_refused: Vec::new(),
            departed: Vec::new(),
            reidentified: Vec::new(),
            reid_count: 0,
            scorer: Box::new(scorer::CpuScorer),
            frames: vec![None; cameras],
            cues,
            gpu_failure: None,
            cpu_cues_stale: vec![false; cues_len],
            rater,
            cue_weights: vec![[1.0; 4]; cameras],
            all_dropped: false,
            rated_down: vec![false; cameras],
            lens_trouble: vec![None; cameras],
            drift: vec![health::Drift::default(); cameras],
            references,
            sets_since_aligned: health::ALIGN_EVERY_SETS,
            observations: Vec::new(),
        }
    }

    /// A tracker whose segmentation and particle scoring run on `backend` (see
    /// [`Backend`]; `Tracker::new` is the CPU path).
    pub fn with_backend(
        rig: Rig,
        background: BackgroundModel,
        config: TrackerConfig,
        seed: u64,
        backend: Backend,
    ) -> Result<Tracker, BackendError> {
        config.validate_for(&rig).map_err(BackendError::Rig)?;
        let mut tracker = Tracker::new(rig, background, config, seed);
        tracker.scorer = backend::GpuStages::for_backend(backend, tracker.scorer_setup())?;
        Ok(tracker)
    }

    /// What this tracker's scorer is built from.
    fn scorer_setup(&self) -> scorer::ScorerSetup<'_> {
        scorer::ScorerSetup {
            rig: &self.rig,
            background: &self.background,
            floor: &self.floor_views,
            rows: &self.relevant_rows,
            params: &self.config.segment,
            cue: &self.config.cue,
        }
    }

    /// The background model in use.
    pub fn background(&self) -> &BackgroundModel {
        &self.background
    }

    /// Swaps in a new background model (one trained while running, from the GUI); the
    /// targets and their IDs stay. On the GPU path the model is uploaded again (the GPU
    /// stages are rebuilt). On either path the frame state starts afresh, as after a
    /// missed frame set: the motion cues see no previous frame in the next frame set, so
    /// both paths keep writing the same tracks.
    pub fn set_background(&mut self, background: BackgroundModel) -> Result<(), BackendError> {
        let setup = scorer::ScorerSetup {
            background: &background,
            ..self.scorer_setup()
        };
        self.scorer = self.scorer.rebuilt(setup)?;
        if let Some(rater) = &mut self.rater {
            rater.set_backgrounds(&background);
        }
        self.background = background;
        self.upkeep.iter_mut().for_each(|u| *u = Upkeep::default());
        self.frames.iter_mut().for_each(|f| *f = None);
        Ok(())
    }

    /// On the GPU path, what crossed the bus between the CPU and the GPU so far (frames,
    /// labels); `None` on the CPU path.
    pub fn gpu_transfers(&self) -> Option<crate::gpu::labels::Transfers> {
        self.scorer.transfers()
    }

    /// "cpu", or "gpu" with the adapter.
    pub fn backend_name(&self) -> String {
        self.scorer.name()
    }

    /// The cues beyond colour that the GPU scores (empty on the CPU path; a cue the device
    /// cannot run, such as flow without 64-bit integers, scores on the CPU).
    pub fn gpu_cues(&self) -> Vec<crate::cue::CueName> {
        self.scorer.cue_names()
    }

    /// The GPU's own milliseconds per kernel pass in the last step (empty on the CPU path
    /// or without timestamp queries).
    pub fn gpu_kernel_ms(&self) -> Vec<(&'static str, f64)> {
        self.scorer.kernel_ms()
    }

    /// A GPU failure mid-run (device lost, readback failed): logged once, and the tracker
    /// carries on with the CPU path.
    pub(super) fn gpu_failed(&mut self, stage: &str, e: crate::gpu::GpuError) {
        tracing::error!("GPU {stage} failed ({e}); continuing on the CPU path");
        self.scorer = Box::new(scorer::CpuScorer);
        self.gpu_failure = Some(format!("GPU {stage} failed: {e}"));
    }

    /// Why the GPU path was given up mid-run (the tracker then runs on the CPU path), if
    /// it was.
    pub fn gpu_failure(&self) -> Option<&str> {
        self.gpu_failure.as_deref()
    }

    /// The cues in use and their fusion weights.
    pub fn cue_weights(&self) -> Vec<(CueName, f64)> {
        self.config
            .cue
            .enabled
            .iter()
            .map(|&c| (c, self.config.cue.weight(c)))
            .collect()
    }

    pub fn rig(&self) -> &Rig {
        &self.rig
    }
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }
    /// Targets, sorted by ID.
    pub fn targets(&self) -> &[Target] {
        &self.targets
    }

    /// Per rig camera, the light of its latest frame against its background model.
    pub fn lights(&self) -> &[Light] {
        &self.lights
    }

    /// Per camera, its light per tile in the latest frame set, where that was followed
    /// (`None`: the camera's light everywhere).
    pub fn local_lights(&self) -> &[Option<LocalLight>] {
        &self.local_lights
    }

    pub fn segmentations(&self) -> &[Option<Segmentation>] {
        &self.segmentations
    }
    pub fn occupancy(&self) -> &OccupancyMap {
        &self.occupancy
    }
    pub fn grid(&self) -> &DetectionGrid {
        &self.grid
    }

    /// Targets inside the tracking area: what a run reports.
    pub fn reported_targets(&self) -> impl Iterator<Item = &Target> {
        self.targets
            .iter()
            .filter(|t| self.rig.area().contains(t.position_m.truncate()))
    }

    /// Processes one frame set: of images ([`crate::source::FrameSet`]), or of camera nodes' feeds
    /// ([`FeedSet`]).
    pub fn step<'a>(&mut self, input: impl Into<InputRef<'a>>) -> StepReport {
        let input = input.into();
        let (index, timestamp_s) = (input.index(), input.timestamp_s());
        let mut times = StageTimes::default();
        let dt_s = self
            .last_timestamp_s
            .map(|t| (timestamp_s - t).max(1e-3))
            .unwrap_or(1.0 / crate::source::DEFAULT_FPS);
        self.last_timestamp_s = Some(timestamp_s);
        self.first_timestamp_s.get_or_insert(timestamp_s);

        // A knocked camera's frames turned back onto its calibration (camera health); its
        // alignment reads its frames as they came.
        let t = Instant::now();
        let (raw_images, steadied) = match input {
            InputRef::Images(set) => (Some(set.images.as_slice()), self.steadied(set)),
            InputRef::Feeds(_) => (None, None),
        };
        let steady_ms = ms(t);
        let input = match &steadied {
            Some(set) => InputRef::Images(set),
            None => input,
        };
        match input {
            InputRef::Images(set) => {
                let t = Instant::now();
                self.segment(set);
                // Turning a knocked camera's frames back counts as segmentation.
                times.segment = ms(t) + steady_ms;
                self.prepare_cues(set, &mut times);
            }
            InputRef::Feeds(set) => self.take_feeds(set, &mut times),
        }
        self.leave_out_drifted();
        let t = Instant::now();
        self.rate_cues(input);
        times.rating = ms(t);

        let t = Instant::now();
        self.occlusion_test();
        times.occlusion = ms(t);

        let t = Instant::now();
        let cues_before = times.edges + times.motion + times.flow;
        let segment_before = times.segment;
        self.weigh_filters(input, &mut times);
        let references = times.edges + times.motion + times.flow - cues_before;
        // Reading the GPU's labels back and integrating them counts as segmentation.
        let late_labels = times.segment - segment_before;
        times.filters = ms(t) - references - late_labels;

        let t = Instant::now();
        self.resample(dt_s);
        times.resample = ms(t);

        // The frames (camera nodes send labels, not images), for the lit shares of the
        // targets' boxes and of the detections.
        let images = match input {
            InputRef::Images(set) => Some(set.images.as_slice()),
            InputRef::Feeds(_) => None,
        };
        let t = Instant::now();
        let swapped = self.resolve_crossings(timestamp_s);
        let removed = self.lifecycle(images);
        self.check_cameras(timestamp_s, raw_images);
        times.lifecycle = ms(t);

        let t = Instant::now();
        let (detections, registered) = self.detect_new(images);
        times.detect = ms(t);

        let t = Instant::now();
        let background = match input {
            InputRef::Images(set) => self.keep_background_up(set, &detections),
            InputRef::Feeds(_) => vec![None; self.rig.cameras().len()],
        };
        self.upkept.clone_from(&background);
        times.background = ms(t);

        StepReport {
            index,
            timestamp_s,
            detections,
            registered,
            removed,
            reidentified: std::mem::take(&mut self.reidentified),
            swapped,
            background,
            stage_ms: times,
        }
    }

    /// Each scored filter's weighted mean, smoothed exponentially into its target's
    /// estimate and velocity (`dt_s` since the last frame set), then resampled.
    fn resample(&mut self, dt_s: f64) {
        let (smoothing, min_views) = (self.config.smoothing, self.config.min_views);
        self.targets.par_iter_mut().for_each(|target| {
            if target.scored_cameras < min_views {
                return;
            }
            let count = target.filter.particles.len();
            let mean = target.filter.mean();
            let previous = target.position_m;
            target.position_m = previous + (mean - previous) * smoothing;
            let velocity = (target.position_m - previous) / dt_s;
            target.velocity_m_s += (velocity - target.velocity_m_s) * smoothing;
            let (filter, rng) = (&mut target.filter, &mut target.rng);
            filter.resample(count, rng);
        });
    }

    /// Step 5: the detection scan, and the registration of the detections seen in
    /// `confirm_frames` consecutive frame sets; the particle budget is re-split. Returns
    /// this frame set's detections and the IDs registered.
    fn detect_new(&mut self, images: Option<&[Option<RgbImage>]>) -> (Vec<Detection>, Vec<u64>) {
        let known = self.known_targets();
        // With every cue dropped the frames say nothing to trust: no one is detected.
        let detections = if self.all_dropped {
            Vec::new()
        } else {
            // A drifted camera's foreground is not where its calibration says, and a
            // camera whose cues are rated OK or worse sees through a troubled lens: both
            // are left out of the scan.
            let scans = self.scanning_cameras();
            let drifted: Vec<(usize, Option<Segmentation>)> = (0..self.segmentations.len())
                .filter(|&c| !scans[c])
                .map(|c| (c, self.segmentations[c].take()))
                .collect();
            let detections = self.grid.scan(
                &self.segmentations,
                &known,
                &self.config.detect,
                &mut self.occupancy,
            );
            for (c, seg) in drifted {
                self.segmentations[c] = seg;
            }
            detections
        };
        // A detection becomes a target once it has been seen in
        // `confirm_frames` consecutive frame sets at nearly the same place.
        let radius2 = self.config.confirm_radius_m * self.config.confirm_radius_m;
        let streaks: Vec<(DVec2, u32)> = detections
            .iter()
            .map(|d| {
                let before = self
                    .pending
                    .iter()
                    .filter(|(p, _)| p.distance_squared(d.position_m) <= radius2)
                    .map(|(_, n)| *n)
                    .max()
                    .unwrap_or(0);
                (d.position_m, before + 1)
            })
            .collect();
        // One that may be a target lost a moment ago is registered at once if it is
        // re-identified as it ([`reid`]): its appearance is the confirmation.
        let now_s = self.last_timestamp_s.unwrap_or(0.0);
        self.forget_departed(now_s);
        let confirmed: Vec<(Detection, bool)> = detections
            .iter()
            .zip(&streaks)
            .filter(|(d, _)| !self.at_object_place(d.position_m))
            .filter_map(|(d, (_, n))| {
                if *n >= self.config.confirm_frames {
                    Some((d.clone(), false))
                } else {
                    self.may_be_returning(d.position_m, now_s)
                        .then(|| (d.clone(), true))
                }
            })
            .collect();
        self.pending = streaks;
        let registered = self.register(&confirmed, known, true, images);
        self.split_budget();
        (detections, registered)
    }
}
