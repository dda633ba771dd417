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
//! 5. the detection scan registers new targets; the particle budget is re-split.
//!
//! Coordinates: world metres, z up, the floor at z = 0; a target's position is its box's
//! ground point. Every random draw comes from the target's own seeded RNG, so results do
//! not depend on thread scheduling.

mod backend;
pub mod calibrate;
mod config;
pub mod crossing;
pub mod feed;
pub mod filter;
mod input;
pub mod labels;
mod lifecycle;
mod register;
pub use register::particle_share;
mod target;
mod weigh;

use std::time::Instant;

use glam::{DVec2, DVec3};
use rayon::prelude::*;
use serde::Serialize;

pub use crate::cue::colour::Appearance;
pub use crate::cue::score::{TargetJob, ViewJob};
pub use backend::{Backend, BackendError};
pub use config::{
    ConfigError, DEFAULT_PARTICLES, InvalidParameter, MAX_PARTICLES, TrackerConfig, check_models,
    config_to_toml, load_config, parse_config,
};
pub use feed::{CameraFeed, FEED_VERSION, FeedError};
pub use filter::ParticleFilter;
pub use input::{FeedSet, ImageInput, Input, InputRef, InputSource};
pub use lifecycle::Removal;
pub use target::Target;

use crate::background::BackgroundModel;
use crate::cue::colour;
use crate::cue::{Cue, CueName};
use crate::detect::{Detection, DetectionGrid, Known, OccupancyMap};
use crate::features::{self, CameraFrames};
use crate::geometry::PersonBox;
use crate::occlusion::{self, MIN_UNCOVERED_FRACTION, Region};
use crate::rating::Rater;
use crate::rig::Rig;
use crate::segment::{
    FloorViews, Light, Segmentation, ShadowColours, integrate, label_pixels, light,
};
use crate::source::FrameSet;
use weigh::nearer_spans;

/// Segmentation looks only where a box within this distance of the tracking area can
/// project (targets are kept until 3 frame sets outside, particles spread beyond them).
const RELEVANT_MARGIN_M: f64 = 1.0;
/// ...widened by this many pixels (the z range of particles, rounding).
const RELEVANT_PAD_PX: u32 = 12;

/// Milliseconds per stage of one step. A cue's stage is its feature images (after
/// segmentation) and its references (per target and camera, before scoring); the scoring
/// of the hypotheses, all cues in one pass, is part of `filters`, and the time `filters`
/// reports excludes the cues' references.
#[derive(Debug, Clone, Copy, Default)]
pub struct StageTimes {
    pub segment: f64,
    pub occlusion: f64,
    pub filters: f64,
    pub resample: f64,
    pub lifecycle: f64,
    pub detect: f64,
    /// The shared frame state (grey pyramids), when a cue beyond colour is in use.
    pub features: f64,
    pub edges: f64,
    pub motion: f64,
    pub flow: f64,
    /// The online rating of the cues (adaptive fusion).
    pub rating: f64,
}

impl StageTimes {
    pub const NAMES: [&'static str; 11] = [
        "segment",
        "occlusion",
        "filters",
        "resample",
        "lifecycle",
        "detect",
        "features",
        "edges",
        "motion",
        "flow",
        "rating",
    ];

    /// The stages that only cues beyond colour have: the shared frame state and each cue's
    /// own stage.
    pub const CUE_STAGES: [&'static str; 4] = ["features", "edges", "motion", "flow"];

    pub fn values(&self) -> [f64; 11] {
        [
            self.segment,
            self.occlusion,
            self.filters,
            self.resample,
            self.lifecycle,
            self.detect,
            self.features,
            self.edges,
            self.motion,
            self.flow,
            self.rating,
        ]
    }

    pub fn total(&self) -> f64 {
        self.values().iter().sum()
    }

    /// Adds to a cue's own stage: its feature images and its references (colour's is
    /// `segment`).
    fn add_cue(&mut self, cue: CueName, ms: f64) {
        match cue {
            CueName::Colour => self.segment += ms,
            CueName::Edges => self.edges += ms,
            CueName::Motion => self.motion += ms,
            CueName::Flow => self.flow += ms,
        }
    }
}

impl Serialize for StageTimes {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut map = serializer.serialize_map(Some(Self::NAMES.len()))?;
        for (name, value) in Self::NAMES.iter().zip(self.values()) {
            map.serialize_entry(name, &value)?;
        }
        map.end()
    }
}

/// What one step produced.
#[derive(Debug, Clone, Default)]
pub struct StepReport {
    pub index: u64,
    pub timestamp_s: f64,
    pub detections: Vec<Detection>,
    pub registered: Vec<u64>,
    pub removed: Vec<(u64, Removal)>,
    /// Pairs of targets that traded identities after a close pass.
    pub swapped: Vec<(u64, u64)>,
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
    targets: Vec<Target>,
    next_id: u64,
    occupancy: OccupancyMap,
    /// Detections of the last frame set and for how many frame sets each has been seen.
    pending: Vec<(DVec2, u32)>,
    last_timestamp_s: Option<f64>,
    /// The GPU kernels, when the GPU path runs the image work.
    gpu: Option<backend::GpuStages>,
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
}

/// The rater of a tracker's cues (colour where enabled, and the cues beyond colour): the
/// models of `[rating] models` where it has them, else the built-in ones. A folder whose
/// models do not load is reported and the built-in models are used (the command line
/// checks them before it builds a tracker: [`crate::rating::load_models`]).
fn rater_for(config: &TrackerConfig, cameras: usize) -> Option<Rater> {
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

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// Per camera and image row, the columns the tracker's segmentation looks at: where the
/// region of a `shape` standing within [`RELEVANT_MARGIN_M`] of the area can reach.
pub fn relevant_rows(rig: &Rig, shape: &PersonBox) -> Vec<Vec<(u32, u32)>> {
    rig.cameras()
        .par_iter()
        .map(|c| {
            crate::segment::relevant_columns(
                c,
                rig.area(),
                shape,
                RELEVANT_MARGIN_M,
                0.1,
                RELEVANT_PAD_PX,
            )
        })
        .collect()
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
            .flatten();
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
            lights: vec![Light::UNCHANGED; cameras],
            labels_pending: false,
            regions: Vec::new(),
            projected: Vec::new(),
            targets: Vec::new(),
            next_id: 1,
            occupancy: OccupancyMap::default(),
            pending: Vec::new(),
            last_timestamp_s: None,
            gpu: None,
            frames: vec![None; cameras],
            cues,
            gpu_failure: None,
            cpu_cues_stale: vec![false; cues_len],
            rater,
            cue_weights: vec![[1.0; 4]; cameras],
            all_dropped: false,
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
        tracker.gpu = backend::GpuStages::for_backend(
            backend,
            &tracker.rig,
            &tracker.background,
            &tracker.floor_views,
            &tracker.relevant_rows,
            &tracker.config.segment,
            &tracker.config.cue,
        )?;
        Ok(tracker)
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
        if let Some(gpu) = &self.gpu {
            let label = format!("gpu: {}", gpu.ctx.adapter);
            let stages = backend::GpuStages::for_backend(
                Backend::Gpu,
                &self.rig,
                &background,
                &self.floor_views,
                &self.relevant_rows,
                &self.config.segment,
                &self.config.cue,
            )?;
            tracing::info!("background replaced ({label})");
            self.gpu = stages;
        }
        self.background = background;
        self.frames.iter_mut().for_each(|f| *f = None);
        Ok(())
    }

    /// On the GPU path, what crossed the bus between the CPU and the GPU so far (frames,
    /// labels); `None` on the CPU path.
    pub fn gpu_transfers(&self) -> Option<crate::gpu::labels::Transfers> {
        self.gpu.as_ref().map(|g| g.transfers())
    }

    /// "cpu", or "gpu" with the adapter.
    pub fn backend_name(&self) -> String {
        match &self.gpu {
            Some(g) => format!("gpu: {}", g.ctx.adapter),
            None => "cpu".into(),
        }
    }

    /// The cues beyond colour that the GPU scores (empty on the CPU path; a cue the device
    /// cannot run, such as flow without 64-bit integers, scores on the CPU).
    pub fn gpu_cues(&self) -> Vec<crate::cue::CueName> {
        self.gpu.as_ref().map(|g| g.cue_names()).unwrap_or_default()
    }

    /// The GPU's own milliseconds per kernel pass in the last step (empty on the CPU path
    /// or without timestamp queries).
    pub fn gpu_kernel_ms(&self) -> Vec<(&'static str, f64)> {
        self.gpu
            .as_ref()
            .map(|g| g.last_gpu_ms())
            .unwrap_or_default()
    }

    /// A GPU failure mid-run (device lost, readback failed): logged once, and the tracker
    /// carries on with the CPU path.
    pub(super) fn gpu_failed(&mut self, stage: &str, e: crate::gpu::GpuError) {
        tracing::error!("GPU {stage} failed ({e}); continuing on the CPU path");
        self.gpu = None;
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

    /// Processes one frame set: of images ([`FrameSet`]), or of camera nodes' feeds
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

        match input {
            InputRef::Images(set) => {
                let t = Instant::now();
                self.segment(set);
                times.segment = ms(t);
                self.prepare_cues(set, &mut times);
            }
            InputRef::Feeds(set) => self.take_feeds(set, &mut times),
        }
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
        times.resample = ms(t);

        let t = Instant::now();
        let swapped = self.resolve_crossings(timestamp_s);
        let removed = self.lifecycle();
        times.lifecycle = ms(t);

        let t = Instant::now();
        let known = self.known_targets();
        // With every cue dropped the frames say nothing to trust: no one is detected.
        let detections = if self.all_dropped {
            Vec::new()
        } else {
            self.grid.scan(
                &self.segmentations,
                &known,
                &self.config.detect,
                &mut self.occupancy,
            )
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
        let confirmed: Vec<Detection> = detections
            .iter()
            .zip(&streaks)
            .filter(|(_, (_, n))| *n >= self.config.confirm_frames)
            .map(|(d, _)| d.clone())
            .collect();
        self.pending = streaks;
        let registered = self.register(&confirmed, known, true);
        self.split_budget();
        times.detect = ms(t);

        StepReport {
            index,
            timestamp_s,
            detections,
            registered,
            removed,
            swapped,
            stage_ms: times,
        }
    }

    /// The per-camera half of a step, as a camera node runs it on its cameras' frames
    /// (the other cameras `None` in `set`), on the CPU: each camera's light, first-pass
    /// labels, frame state, cue features and thumb, as [`CameraFeed`]s. A tracker given
    /// these in a [`FeedSet`] steps exactly as on the images.
    pub fn front(&mut self, set: &FrameSet) -> Vec<Option<CameraFeed>> {
        self.measure_light(set);
        self.label_cpu(set);
        if !self.cues.is_empty() {
            features::advance_all(&mut self.frames, &set.images);
            for cue in &mut self.cues {
                cue.prepare(&self.frames);
            }
        }
        let (cameras, segs, lights, cues) = (
            self.rig.cameras(),
            &self.segmentations,
            &self.lights,
            &self.cues,
        );
        (0..cameras.len())
            .into_par_iter()
            .map(|c| {
                let image = set.images.get(c)?.as_ref()?;
                let seg = segs.get(c)?.as_ref()?;
                let light = lights.get(c).copied().unwrap_or_default();
                let rgb = image.as_raw();
                let shadow_bins = seg
                    .shadow_px
                    .iter()
                    .map(|&p| light.pixel_bin(rgb, p))
                    .collect();
                let thumb = crate::rating::Thumb::of(image);
                Some(CameraFeed {
                    version: FEED_VERSION,
                    camera: cameras[c].name().to_string(),
                    frame: set.index,
                    capture_s: set.timestamp_s,
                    light: light.gain,
                    width_px: seg.width_px,
                    height_px: seg.height_px,
                    labels: seg.labels.clone(),
                    shadow_px: seg.shadow_px.clone(),
                    shadow_bins,
                    cues: cues
                        .iter()
                        .filter_map(|q| Some((q.name(), q.export(c)?)))
                        .collect(),
                    thumb_width_px: thumb.width_px,
                    thumb_height_px: thumb.height_px,
                    thumb_rgb: thumb.rgb,
                })
            })
            .collect()
    }

    /// The per-camera half of a step from camera nodes' feeds ([`Tracker::front`]): their
    /// lights, labels and cue features are installed, and the cross-view shadow test and
    /// the integral images are made here, as [`Tracker::segment`] does on the images.
    fn take_feeds(&mut self, set: &FeedSet, times: &mut StageTimes) {
        if self.gpu.take().is_some() {
            let why = "camera nodes send labels, which the GPU path does not take";
            tracing::warn!("{why}; the CPU tracks");
            self.gpu_failure = Some(why.into());
        }
        let t = Instant::now();
        let n = self.rig.cameras().len();
        let cameras = self.rig.cameras();
        // A feed that does not fit its camera is that camera lost (the node side checks
        // this too: `node::NodeSource`).
        let feeds: Vec<Option<&CameraFeed>> = (0..n)
            .map(|c| {
                let feed = set.feeds.get(c).and_then(|f| f.as_deref())?;
                let camera = &cameras[c];
                match feed.check_camera(camera.width_px(), camera.height_px()) {
                    Ok(()) => Some(feed),
                    Err(e) => {
                        tracing::warn!("frame set {}: {e}; camera left out", set.index);
                        None
                    }
                }
            })
            .collect();
        self.in_set = feeds.iter().map(Option::is_some).collect();
        for (c, feed) in feeds.iter().enumerate() {
            if let Some(feed) = feed {
                self.lights[c] = feed.light();
            }
            self.segmentations[c] = feed.map(CameraFeed::segmentation);
        }
        self.finish_labels(InputRef::Feeds(set));
        times.segment = ms(t);
        let cameras = self.rig.cameras();
        for cue in &mut self.cues {
            let t = Instant::now();
            for (c, feed) in feeds.iter().enumerate() {
                let data = feed.and_then(|f| {
                    f.cues
                        .iter()
                        .find(|(name, _)| *name == cue.name())
                        .map(|(_, d)| &d[..])
                });
                let size = (cameras[c].width_px(), cameras[c].height_px());
                if let Err(e) = cue.import(c, data, size) {
                    tracing::warn!(
                        "frame set {}, camera {}: {e}; the cue does not judge there",
                        set.index,
                        cameras[c].name()
                    );
                }
            }
            times.add_cue(cue.name(), ms(t));
        }
    }

    /// Labels the frame set. On the CPU path the segmentations are complete on return; on
    /// the GPU path the labels are only submitted, and [`Tracker::await_labels`] reads
    /// them back in the scoring's wait (one readback per frame set).
    fn segment(&mut self, set: &FrameSet) {
        self.in_set = set.images.iter().map(Option::is_some).collect();
        self.measure_light(set);
        if let Some(gpu) = &mut self.gpu {
            match gpu.submit_labels(&set.images, &self.lights) {
                Ok(()) => {
                    self.labels_pending = true;
                    return;
                }
                Err(e) => self.gpu_failed("segmentation", e),
            }
        }
        self.label_cpu(set);
        self.finish_labels(InputRef::Images(set));
    }

    /// The GPU's labels of this frame set, when they are still on their way: after the
    /// scoring's wait, or waiting for them here. A GPU that fails here is given up, and
    /// the CPU labels the frame set.
    pub(super) fn await_labels(&mut self, set: &FrameSet) {
        if !std::mem::take(&mut self.labels_pending) {
            return;
        }
        // Without the GPU (it failed since the labels were submitted) nothing comes back.
        let collected = self
            .gpu
            .as_mut()
            .map(|gpu| gpu.collect_labels(&mut self.segmentations));
        match collected {
            Some(Ok(())) => {}
            Some(Err(e)) => {
                self.gpu_failed("segmentation", e);
                self.label_cpu(set);
            }
            None => self.label_cpu(set),
        }
        self.finish_labels(InputRef::Images(set));
    }

    /// The shadow confirmation (where the GPU did not make it) and the integral images.
    /// A turned shadow pixel's bin comes from the image, or from its camera node's feed.
    fn finish_labels(&mut self, input: InputRef<'_>) {
        // The GPU confirms shadows in its segmentation's submission.
        if !self.gpu.as_ref().is_some_and(|g| g.confirms_shadows()) {
            let bins: Vec<Option<&[u8]>> = match input {
                InputRef::Images(_) => Vec::new(),
                InputRef::Feeds(set) => set
                    .feeds
                    .iter()
                    .map(|f| f.as_deref().map(|f| &f.shadow_bins[..]))
                    .collect(),
            };
            let colours = match input {
                InputRef::Images(set) => ShadowColours::Images(&set.images, &self.lights),
                InputRef::Feeds(_) => ShadowColours::Bins(&bins),
            };
            self.floor_views
                .confirm_shadows_with(&mut self.segmentations, colours);
        }
        self.segmentations
            .par_iter_mut()
            .flatten()
            .for_each(integrate);
    }

    /// Each delivered camera's light against its background model (kept as it was for a
    /// camera missing from the set or a frame that cannot say, such as a blackout;
    /// unchanged throughout without `follow_light`).
    fn measure_light(&mut self, set: &FrameSet) {
        let params = self.config.segment;
        if !params.follow_light {
            return;
        }
        self.lights
            .par_iter_mut()
            .zip(set.images.par_iter())
            .zip(self.background.cameras.par_iter())
            .zip(self.relevant_rows.par_iter())
            .for_each(|(((light, image), background), rows)| {
                if let Some(image) = image
                    && let Some(measured) =
                        light::estimate(image, background, rows, params.light_deadband)
                {
                    *light = measured;
                }
            });
    }

    fn label_cpu(&mut self, set: &FrameSet) {
        let params = self.config.segment;
        self.segmentations
            .par_iter_mut()
            .zip(set.images.par_iter())
            .zip(self.background.cameras.par_iter())
            .zip(self.floor_views.eligible.par_iter())
            .zip(self.relevant_rows.par_iter().zip(self.lights.par_iter()))
            .for_each(
                |((((slot, image), background), floor), (rows, light))| match image {
                    Some(image) => {
                        let mut seg = slot.take().unwrap_or_default();
                        label_pixels(image, background, floor, rows, &params, light, &mut seg);
                        *slot = Some(seg);
                    }
                    None => *slot = None,
                },
            );
    }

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

    fn occlusion_test(&mut self) {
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

    /// The frame state and every cue's feature images of a frame set (when a cue beyond
    /// colour is in use).
    fn prepare_cues(&mut self, set: &FrameSet, times: &mut StageTimes) {
        if self.cues.is_empty() {
            return;
        }
        let t = Instant::now();
        features::advance_all(&mut self.frames, &set.images);
        let on_gpu = self.gpu.as_ref().map(|g| g.cue_names()).unwrap_or_default();
        if !on_gpu.is_empty() {
            let delivered: Vec<bool> = set.images.iter().map(Option::is_some).collect();
            if let Some(gpu) = &mut self.gpu
                && let Err(e) = gpu.prepare_features(&delivered)
            {
                self.gpu_failed("cue features", e);
            }
        }
        times.features = ms(t);
        let on_gpu = self.gpu.as_ref().map(|g| g.cue_names()).unwrap_or_default();
        for (q, cue) in self.cues.iter_mut().enumerate() {
            // A cue the GPU scores prepares its CPU features only when a registration
            // needs a model from them (`register`).
            self.cpu_cues_stale[q] = on_gpu.contains(&cue.name());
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
    fn rate_cues(&mut self, input: InputRef<'_>) {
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
}
