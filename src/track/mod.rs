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
//! 4. lifecycle: cameras that became visible get a model; a target that left the area, lost
//!    its likelihood for [`TrackerConfig::lost_frames`] frames or coasted too long is
//!    removed; of two targets closer than [`TrackerConfig::merge_distance_m`] the weaker is
//!    removed, so two filters never settle on one person;
//! 5. the detection scan registers new targets; the particle budget is re-split.
//!
//! Coordinates: world metres, z up, the floor at z = 0; a target's position is its box's
//! ground point. Every random draw comes from the target's own seeded RNG, so results do
//! not depend on thread scheduling.

pub mod appearance;
mod backend;
pub mod filter;
pub mod score;
mod target;

use std::time::Instant;

use glam::{DVec2, DVec3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

pub use appearance::Appearance;
pub use backend::{Backend, BackendError};
pub use filter::ParticleFilter;
pub use score::{TargetJob, ViewJob};
pub use target::Target;

use crate::background::BackgroundModel;
use crate::detect::{DetectParams, Detection, DetectionGrid, Known, OccupancyMap};
use crate::geometry::PersonBox;
use crate::occlusion::{self, MIN_UNCOVERED_FRACTION, Region, Span};
use crate::rig::Rig;
use crate::segment::{FloorViews, SegmentParams, Segmentation, integrate, label_pixels};
use crate::source::FrameSet;

/// Segmentation looks only where a box within this distance of the tracking area can
/// project (targets are kept until 3 frame sets outside, particles spread beyond them).
const RELEVANT_MARGIN_M: f64 = 1.0;
/// ...widened by this many pixels (the z range of particles, rounding).
const RELEVANT_PAD_PX: u32 = 12;

/// Unsupported targets closer than this take each other's support away: only the weakest
/// of them is removed at a time.
const UNSUPPORTED_NEIGHBOURHOOD_M: f64 = 1.0;

/// Paper default for the global particle budget N_p.
pub const DEFAULT_PARTICLES: usize = 2000;

#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    /// Global particle budget N_p, split N_p / N among the N targets.
    pub particles: usize,
    /// A filter never gets fewer particles than this.
    pub min_particles_per_target: usize,
    /// Brownian motion: standard deviation per frame on x, y, z.
    pub motion_sigma_m: [f64; 3],
    /// The box's ground point may move this far from the floor (z).
    pub z_range_m: [f64; 2],
    /// Variance lambda of the Gaussian in the squared Bhattacharyya distance.
    pub lambda: f32,
    /// Variance of the Gaussian in a hypothesis's emptiness (1 - foreground fraction).
    pub lambda_fill: f32,
    /// Exponential smoothing: weight of the new weighted mean.
    pub smoothing: f64,
    /// A frame counts as lost when the best particle's mean Bhattacharyya coefficient is
    /// below this, its mean foreground fraction below [`TrackerConfig::lost_fill`], or its
    /// foreground fraction in one of the scoring cameras below
    /// [`TrackerConfig::lost_camera_fill`] (a filter that has slid off its person keeps
    /// part of the person in some views, but not in all).
    pub lost_bhattacharyya: f32,
    pub lost_fill: f32,
    pub lost_camera_fill: f32,
    /// A target lost this many frames in a row is removed.
    pub lost_frames: u32,
    /// A target that cannot be scored this many frames in a row is removed.
    pub max_coast_frames: u32,
    /// A target outside the area this many frames in a row is removed.
    pub exit_frames: u32,
    /// Two targets closer than this (on the floor) for [`TrackerConfig::merge_frames`]
    /// frame sets in a row are one person: the weaker goes.
    pub merge_distance_m: f64,
    pub merge_frames: u32,
    /// A target whose own foreground (not overlapped by other targets' regions, as a
    /// fraction of its region, in its best visible camera) stays below this for
    /// [`TrackerConfig::unsupported_frames`] frames duplicates others and is removed.
    pub min_support: f64,
    /// Long enough that people walking close together for a while keep their targets.
    pub unsupported_frames: u32,
    /// A new target needs appearance models from at least this many cameras where it
    /// overlaps no other target; models for the others follow as it becomes visible there.
    pub min_models: usize,
    /// A detection is registered once seen in this many consecutive frame sets...
    pub confirm_frames: u32,
    /// ...within this distance of where it was the frame set before.
    pub confirm_radius_m: f64,
    /// Partial views: a camera where nearer targets leave at least this fraction of a
    /// target's region uncovered scores it too, on the uncovered sample points only, with
    /// weight equal to that fraction. The paper scores only visible cameras (at least 70%
    /// uncovered): set 0.7 for that. Lower, an occluded view still says whether the
    /// visible part of the box holds the person, which is what tells a filter on a ghost
    /// (an intersection of two other people's rays) from one on its person.
    pub partial_view_fraction: f64,
    /// Radius of the exclusion around other targets' estimates: a particle at distance d
    /// from another target has its weight multiplied by `1 - exp(-d^2 / (2 r^2))`.
    pub repulsion_radius_m: f64,
    pub shape: PersonBox,
    pub segment: SegmentParams,
    pub detect: DetectParams,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            particles: DEFAULT_PARTICLES,
            min_particles_per_target: 50,
            motion_sigma_m: [0.11, 0.11, 0.01],
            z_range_m: [-0.2, 0.2],
            lambda: 0.01,
            lambda_fill: 0.05,
            smoothing: 0.8,
            lost_bhattacharyya: 0.6,
            lost_fill: 0.25,
            lost_camera_fill: 0.1,
            lost_frames: 10,
            max_coast_frames: 25,
            exit_frames: 3,
            merge_distance_m: 0.15,
            merge_frames: 5,
            repulsion_radius_m: 0.25,
            min_support: 0.3,
            unsupported_frames: 25,
            min_models: 2,
            confirm_frames: 3,
            confirm_radius_m: 0.25,
            partial_view_fraction: 0.15,
            shape: PersonBox::default(),
            segment: SegmentParams::default(),
            detect: DetectParams::default(),
        }
    }
}

/// A tracker parameter file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: cannot read tracker config: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: invalid tracker config: {source}")]
    Parse {
        path: String,
        source: toml::de::Error,
    },
    #[error("{path}: invalid tracker config: {why}")]
    Invalid { path: String, why: String },
}

/// Reads tracker parameters from a TOML file: any fields of [`TrackerConfig`] (nested
/// tables `[segment]`, `[detect]`, `[shape]`), the rest keep their defaults.
/// `fixtures/tracker.toml` lists every field with its default.
pub fn load_config(path: &std::path::Path) -> Result<TrackerConfig, ConfigError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: name.clone(),
        source,
    })?;
    let config: TrackerConfig = toml::from_str(&text).map_err(|source| ConfigError::Parse {
        path: name.clone(),
        source,
    })?;
    config
        .validate()
        .map_err(|why| ConfigError::Invalid { path: name, why })?;
    Ok(config)
}

impl TrackerConfig {
    /// Checks the values a tracker cannot run with.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("lambda", self.lambda as f64),
            ("lambda_fill", self.lambda_fill as f64),
            ("repulsion_radius_m", self.repulsion_radius_m),
            ("detect.cell_m", self.detect.cell_m),
            ("shape.size_x_m", self.shape.size_x_m),
            ("shape.size_y_m", self.shape.size_y_m),
            ("shape.height_m", self.shape.height_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be positive, not {v}"));
            }
        }
        if self.particles == 0 || self.min_particles_per_target == 0 {
            return Err("particles and min_particles_per_target must be at least 1".into());
        }
        if !(self.smoothing > 0.0 && self.smoothing <= 1.0) {
            return Err(format!(
                "smoothing must be in (0, 1], not {}",
                self.smoothing
            ));
        }
        if self
            .motion_sigma_m
            .iter()
            .any(|s| !(s.is_finite() && *s >= 0.0))
        {
            return Err("motion_sigma_m must be finite and not negative".into());
        }
        if self.z_range_m.iter().any(|z| !z.is_finite()) || self.z_range_m[0] > self.z_range_m[1] {
            return Err("z_range_m must be [low, high] with low <= high".into());
        }
        if !(self.partial_view_fraction > 0.0 && self.partial_view_fraction <= 1.0) {
            return Err(format!(
                "partial_view_fraction must be in (0, 1], not {}",
                self.partial_view_fraction
            ));
        }
        if self.detect.cell_m < 0.01 {
            return Err("detect.cell_m below 0.01 m would make a huge grid".into());
        }
        Ok(())
    }
}

/// Milliseconds per stage of one step.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct StageTimes {
    pub segment: f64,
    pub occlusion: f64,
    pub filters: f64,
    pub resample: f64,
    pub lifecycle: f64,
    pub detect: f64,
}

impl StageTimes {
    pub const NAMES: [&'static str; 6] = [
        "segment",
        "occlusion",
        "filters",
        "resample",
        "lifecycle",
        "detect",
    ];

    pub fn values(&self) -> [f64; 6] {
        [
            self.segment,
            self.occlusion,
            self.filters,
            self.resample,
            self.lifecycle,
            self.detect,
        ]
    }

    pub fn total(&self) -> f64 {
        self.values().iter().sum()
    }
}

/// Why a target was removed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Removal {
    LeftArea,
    Lost,
    Coasted,
    Duplicate,
}

/// What one step produced.
#[derive(Debug, Clone, Default)]
pub struct StepReport {
    pub index: u64,
    pub timestamp_s: f64,
    pub detections: Vec<Detection>,
    pub registered: Vec<u64>,
    pub removed: Vec<(u64, Removal)>,
    pub stage_ms: StageTimes,
}

pub struct Tracker {
    rig: Rig,
    background: BackgroundModel,
    config: TrackerConfig,
    grid: DetectionGrid,
    seed: u64,
    segmentations: Vec<Option<Segmentation>>,
    /// Per target (in `targets` order) and camera, the region at the current estimate,
    /// from this frame's occlusion test.
    regions: Vec<Vec<Option<Region>>>,
    /// Where shadow may be, and the cross-view floor correspondences that confirm it.
    floor_views: FloorViews,
    /// Per camera and image row, the columns segmentation needs to look at.
    relevant_rows: Vec<Vec<(u32, u32)>>,
    targets: Vec<Target>,
    next_id: u64,
    occupancy: OccupancyMap,
    /// Detections of the last frame set and for how many frame sets each has been seen.
    pending: Vec<(DVec2, u32)>,
    last_timestamp_s: Option<f64>,
    /// The GPU kernels, when the GPU path runs the image work.
    gpu: Option<backend::GpuStages>,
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

/// Mixes a seed and a target ID into an independent RNG stream.
fn target_rng(seed: u64, id: u64) -> ChaCha8Rng {
    let mut z = seed ^ id.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    ChaCha8Rng::seed_from_u64(z ^ (z >> 31))
}

impl Tracker {
    /// A tracker for `rig` with a trained `background` (one model per rig camera).
    pub fn new(rig: Rig, background: BackgroundModel, config: TrackerConfig, seed: u64) -> Tracker {
        let grid = DetectionGrid::new(&rig, &config.shape, config.detect.cell_m);
        let cameras = rig.cameras().len();
        let floor_views = FloorViews::new(&rig, config.segment.shadow_margin_m);
        let relevant_rows = relevant_rows(&rig, &config.shape);
        Tracker {
            floor_views,
            relevant_rows,
            rig,
            background,
            config,
            grid,
            seed,
            segmentations: vec![None; cameras],
            regions: Vec::new(),
            targets: Vec::new(),
            next_id: 1,
            occupancy: OccupancyMap::default(),
            pending: Vec::new(),
            last_timestamp_s: None,
            gpu: None,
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
        let mut tracker = Tracker::new(rig, background, config, seed);
        tracker.gpu = backend::GpuStages::for_backend(
            backend,
            &tracker.rig,
            &tracker.background,
            &tracker.floor_views.eligible,
            &tracker.relevant_rows,
            &tracker.config.segment,
        )?;
        Ok(tracker)
    }

    /// Swaps in a new background model (one trained while running, from the GUI); the
    /// targets and their IDs stay. On the GPU path the model is uploaded again.
    pub fn set_background(&mut self, background: BackgroundModel) -> Result<(), BackendError> {
        if let Some(gpu) = &self.gpu {
            let label = format!("gpu: {}", gpu.ctx.adapter);
            let stages = backend::GpuStages::for_backend(
                Backend::Gpu,
                &self.rig,
                &background,
                &self.floor_views.eligible,
                &self.relevant_rows,
                &self.config.segment,
            )?;
            tracing::info!("background replaced ({label})");
            self.gpu = stages;
        }
        self.background = background;
        Ok(())
    }

    /// "cpu", or "gpu" with the adapter.
    pub fn backend_name(&self) -> String {
        match &self.gpu {
            Some(g) => format!("gpu: {}", g.ctx.adapter),
            None => "cpu".into(),
        }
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
    fn gpu_failed(&mut self, stage: &str, e: crate::gpu::GpuError) {
        tracing::error!("GPU {stage} failed ({e}); continuing on the CPU path");
        self.gpu = None;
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

    /// Processes one frame set.
    pub fn step(&mut self, set: &FrameSet) -> StepReport {
        let mut times = StageTimes::default();
        let dt_s = self
            .last_timestamp_s
            .map(|t| (set.timestamp_s - t).max(1e-3))
            .unwrap_or(1.0 / crate::source::DEFAULT_FPS);
        self.last_timestamp_s = Some(set.timestamp_s);

        let t = Instant::now();
        self.segment(set);
        times.segment = ms(t);

        let t = Instant::now();
        self.occlusion_test();
        times.occlusion = ms(t);

        let t = Instant::now();
        self.weigh_filters();
        times.filters = ms(t);

        let t = Instant::now();
        let smoothing = self.config.smoothing;
        self.targets.par_iter_mut().for_each(|target| {
            if target.scored_cameras < 2 {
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
        let removed = self.lifecycle();
        times.lifecycle = ms(t);

        let t = Instant::now();
        let known = self.known_targets();
        let detections = self.grid.scan(
            &self.segmentations,
            &known,
            &self.config.detect,
            &mut self.occupancy,
        );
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
            index: set.index,
            timestamp_s: set.timestamp_s,
            detections,
            registered,
            removed,
            stage_ms: times,
        }
    }

    fn segment(&mut self, set: &FrameSet) {
        if let Some(gpu) = &mut self.gpu
            && let Err(e) = gpu.label(&set.images, &mut self.segmentations)
        {
            self.gpu_failed("segmentation", e);
        }
        if self.gpu.is_none() {
            self.label_cpu(set);
        }
        self.floor_views
            .confirm_shadows(&mut self.segmentations, &set.images);
        self.segmentations
            .par_iter_mut()
            .flatten()
            .for_each(integrate);
        if let Some(gpu) = &self.gpu
            && let Err(e) = gpu.upload_labels(&self.segmentations)
        {
            self.gpu_failed("label upload", e);
        }
    }

    fn label_cpu(&mut self, set: &FrameSet) {
        let params = self.config.segment;
        self.segmentations
            .par_iter_mut()
            .zip(set.images.par_iter())
            .zip(self.background.cameras.par_iter())
            .zip(self.floor_views.eligible.par_iter())
            .zip(self.relevant_rows.par_iter())
            .for_each(|((((slot, image), background), floor), rows)| match image {
                Some(image) => {
                    let mut seg = slot.take().unwrap_or_default();
                    label_pixels(image, background, floor, rows, &params, &mut seg);
                    *slot = Some(seg);
                }
                None => *slot = None,
            });
    }

    /// Step 3 without the resampling: every filter moves its particles, every particle is
    /// scored (on the CPU per target, or in one GPU submission for all of them), and the
    /// weights are set.
    fn weigh_filters(&mut self) {
        let config = &self.config;
        let segs = &self.segmentations;
        let picked: Vec<Option<Vec<Option<f32>>>> = self
            .targets
            .par_iter_mut()
            .map(|t| move_and_pick_views(t, segs, config))
            .collect();
        let excludes: Vec<Vec<Vec<Span>>> = (0..self.targets.len())
            .map(|i| nearer_spans(&self.regions, i))
            .collect();
        let weighed: Vec<Option<Weighed>> = {
            // The scoring targets (`indices[k]` is the target of `jobs[k]`).
            let mut indices = Vec::new();
            let mut jobs = Vec::new();
            for (i, weights) in picked.iter().enumerate() {
                let Some(weights) = weights else { continue };
                let target = &self.targets[i];
                let views = weights
                    .iter()
                    .enumerate()
                    .map(|(c, w)| {
                        Some(ViewJob {
                            weight: (*w)?,
                            model: target.models[c].as_ref()?,
                            exclude: &excludes[i][c],
                        })
                    })
                    .collect();
                indices.push(i);
                jobs.push(TargetJob {
                    shape: target.shape,
                    particles: &target.filter.particles,
                    views,
                });
            }
            let cameras = self.rig.cameras();
            let cpu = |jobs: &[TargetJob]| -> Vec<Vec<u32>> {
                jobs.par_iter()
                    .map(|job| {
                        let mut out = Vec::new();
                        score::score_cpu(cameras, segs, job, &mut out);
                        out
                    })
                    .collect()
            };
            let mut failure = None;
            let means = match &mut self.gpu {
                Some(gpu) if !jobs.is_empty() => gpu.score(&jobs).unwrap_or_else(|e| {
                    failure = Some(e);
                    cpu(&jobs)
                }),
                _ => cpu(&jobs),
            };
            let others: Vec<(u64, DVec2)> = self
                .targets
                .iter()
                .map(|t| (t.id, t.position_m.truncate()))
                .collect();
            let results: Vec<Weighed> = jobs
                .par_iter()
                .zip(&indices)
                .zip(&means)
                .map(|((job, &i), means)| {
                    weights_of(&self.targets[i], job, means, &others, cameras, segs, config)
                })
                .collect();
            let mut weighed: Vec<Option<Weighed>> = (0..self.targets.len()).map(|_| None).collect();
            for (i, w) in indices.into_iter().zip(results) {
                weighed[i] = Some(w);
            }
            if let Some(e) = failure {
                drop(jobs);
                self.gpu_failed("scoring", e);
            }
            weighed
        };
        let config = &self.config;
        self.targets
            .par_iter_mut()
            .zip(weighed)
            .for_each(|(target, w)| {
                if let Some(w) = w {
                    apply_weights(target, w, config);
                }
            });
    }

    fn regions_at(&self, shape: &PersonBox, position_m: DVec3) -> Vec<Option<Region>> {
        self.rig
            .cameras()
            .iter()
            .zip(&self.segmentations)
            .map(|(c, s)| {
                s.as_ref()
                    .and_then(|_| occlusion::region(c, shape, position_m))
            })
            .collect()
    }

    /// Every target's region per camera at its current estimate (in `targets` order).
    fn target_regions(&self) -> Vec<Vec<Option<Region>>> {
        self.targets
            .iter()
            .map(|t| self.regions_at(&t.shape, t.position_m))
            .collect()
    }

    /// The targets as the detection scan and registration see them.
    fn known_targets(&self) -> Vec<Known> {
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

    fn lifecycle(&mut self) -> Vec<(u64, Removal)> {
        // Regions at the new estimates, for the models and the support below.
        let regions = self.target_regions();
        // Models for cameras in which a target has become visible, and where its region
        // overlaps no other target's (a farther neighbour's pixels would leak into it).
        for i in 0..self.targets.len() {
            for c in 0..self.rig.cameras().len() {
                let target = &self.targets[i];
                if !target.visible[c] || target.models[c].is_some() {
                    continue;
                }
                let (Some(seg), Some(region)) = (&self.segmentations[c], &regions[i][c]) else {
                    continue;
                };
                let others = regions
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != i)
                    .filter_map(|(_, r)| r[c].as_ref());
                if !overlap_free(region, others) {
                    continue;
                }
                self.targets[i].models[c] = Appearance::from_region(seg, region);
            }
        }
        // Support: the foreground that only this target explains, in its best camera. A
        // filter that has settled beside a person another target already explains has
        // almost none in every view; a real neighbour has some in at least one.
        for (i, target) in self.targets.iter_mut().enumerate() {
            if target.scored_cameras < 2 {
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
        // Duplicates: the weaker of two targets closer than the merge distance for
        // `merge_frames` frame sets in a row goes (people brushing past each other can
        // pull two filters together for a moment; they part again when the people do).
        let merge2 = config.merge_distance_m * config.merge_distance_m;
        let mut merging = vec![false; self.targets.len()];
        for i in 0..self.targets.len() {
            for j in i + 1..self.targets.len() {
                let (a, b) = (&self.targets[i], &self.targets[j]);
                if a.position_m
                    .truncate()
                    .distance_squared(b.position_m.truncate())
                    < merge2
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
        removed
    }

    /// Registers detections as targets, strongest first: models from the cameras where the
    /// new target is unoccluded by all other targets, old and new.
    fn register(
        &mut self,
        detections: &[Detection],
        mut known: Vec<Known>,
        strict: bool,
    ) -> Vec<u64> {
        let mut registered = Vec::new();
        let cameras = self.rig.cameras().len();
        for detection in detections {
            let position_m = detection.position_m.extend(0.0);
            let shape = self.config.shape;
            let regions = self.regions_at(&shape, position_m);
            let mut models = vec![None; cameras];
            let mut visible = vec![false; cameras];
            let mut with_model = 0;
            for c in 0..cameras {
                let (Some(region), Some(seg)) = (regions[c], &self.segmentations[c]) else {
                    continue;
                };
                let others = known.iter().filter_map(|k| k.regions[c].as_ref());
                if strict && !overlap_free(&region, others) {
                    continue;
                }
                visible[c] = true;
                models[c] = Appearance::from_region(seg, &region);
                with_model += models[c].is_some() as usize;
            }
            if with_model < self.config.min_models {
                continue;
            }
            let id = self.next_id;
            self.next_id += 1;
            let mut rng = target_rng(self.seed, id);
            let sigma = DVec3::from(self.config.motion_sigma_m);
            let filter = ParticleFilter::new(
                position_m,
                self.config.min_particles_per_target,
                sigma,
                &mut rng,
            );
            self.targets.push(Target {
                id,
                position_m,
                velocity_m_s: DVec3::ZERO,
                shape,
                models,
                uncovered: visible.iter().map(|&v| v as u8 as f64).collect(),
                visible,
                scored_cameras: 0,
                likelihood: 0.0,
                bhattacharyya: 0.0,
                fill: 0.0,
                quality: 0.0,
                support: 1.0,
                unsupported_frames: 0,
                filter,
                rng,
                low_frames: 0,
                merging_frames: 0,
                coast_frames: 0,
                outside_frames: 0,
                age_frames: 0,
            });
            known.push(Known {
                position_m: detection.position_m,
                regions,
            });
            registered.push(id);
        }
        registered
    }

    /// Re-splits the particle budget N_p / N after targets were added or removed.
    fn split_budget(&mut self) {
        if self.targets.is_empty() {
            return;
        }
        let share =
            (self.config.particles / self.targets.len()).max(self.config.min_particles_per_target);
        for target in &mut self.targets {
            if target.filter.particles.len() != share {
                let (filter, rng) = (&mut target.filter, &mut target.rng);
                filter.resample(share, rng);
            }
        }
    }

    /// Registers a target at `position_m` now (for benchmarks and tests), with models
    /// sampled from the current segmentation in every camera that sees it, overlapped by
    /// other targets or not.
    pub fn register_at(&mut self, position_m: DVec2) -> Option<u64> {
        let known = self.known_targets();
        let detection = Detection {
            position_m,
            occupancy: 1.0,
        };
        let id = self.register(&[detection], known, false).first().copied();
        self.split_budget();
        id
    }

    /// Diagnostics: what a hypothesis at `position_m` for target `id` scores in each camera
    /// against the last step's segmentation and occlusion test: `(camera, visible, score)`
    /// for every camera where the target has a model and the box projects.
    pub fn probe(&self, id: u64, position_m: DVec3) -> Vec<(usize, bool, appearance::Score)> {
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
                let score = appearance::bhattacharyya(seg, &region, model, &exclude[c]);
                Some((c, target.visible[c], score))
            })
            .collect()
    }

    /// Segments a frame set without tracking (for `register_at` before the first step).
    pub fn segment_only(&mut self, set: &FrameSet) {
        self.segment(set);
    }
}

/// Per camera, the regions of targets nearer than target `i` (from an occlusion test's
/// `regions`) that its hypotheses can meet: their pixels hide it.
fn nearer_spans(regions: &[Vec<Option<Region>>], i: usize) -> Vec<Vec<Span>> {
    (0..regions[i].len())
        .map(|c| {
            let Some(own) = regions[i][c] else {
                return Vec::new();
            };
            regions
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .filter_map(|(_, r)| r[c])
                .filter(|r| r.depth_m < own.depth_m && near_span(&own.span, &r.span))
                .map(|r| r.span)
                .collect()
        })
        .collect()
}

/// Unoccluded both ways: no other region, nearer or farther, covers more than
/// `1 - MIN_UNCOVERED_FRACTION` of `region`, so that neither hides it nor leaks into a
/// model sampled from it.
fn overlap_free<'a>(region: &Region, others: impl IntoIterator<Item = &'a Region>) -> bool {
    let area = region.span.area_px().max(1) as f64;
    others.into_iter().all(|o| {
        let shared = occlusion::covered_px(&region.span, &[o.span]) as f64;
        shared / area <= 1.0 - MIN_UNCOVERED_FRACTION
    })
}

/// Whether `other` lies within one region size of `own`: only those can meet the
/// hypotheses of a filter.
fn near_span(own: &Span, other: &Span) -> bool {
    let (w, h) = (own.u1 - own.u0, own.v1 - own.v0);
    other.u0 < own.u1 + w && own.u0 < other.u1 + w && other.v0 < own.v1 + h && own.v0 < other.v1 + h
}

/// Moves a target's particles (Brownian) and picks the cameras that score it: per camera
/// its weight (1 where visible, the uncovered fraction for a partial view), `None` where it
/// does not score. With fewer than two the target coasts and `None` is returned.
fn move_and_pick_views(
    target: &mut Target,
    segs: &[Option<Segmentation>],
    config: &TrackerConfig,
) -> Option<Vec<Option<f32>>> {
    target.age_frames += 1;
    let sigma = DVec3::from(config.motion_sigma_m);
    {
        let (filter, rng) = (&mut target.filter, &mut target.rng);
        filter.propagate(sigma, config.z_range_m, rng);
    }
    let partial = config.partial_view_fraction.min(MIN_UNCOVERED_FRACTION);
    let weights: Vec<Option<f32>> = (0..segs.len())
        .map(|c| {
            let scores = (target.visible[c] || target.uncovered[c] >= partial)
                && segs[c].is_some()
                && target.models[c].is_some();
            scores.then(|| {
                if target.visible[c] {
                    1.0
                } else {
                    target.uncovered[c] as f32
                }
            })
        })
        .collect();
    target.scored_cameras = weights.iter().flatten().count();
    if target.scored_cameras < 2 {
        target.coast_frames += 1;
        target.likelihood = 0.0;
        return None;
    }
    target.coast_frames = 0;
    Some(weights)
}

/// A filter's particle weights for this frame set and what its best particle scored.
struct Weighed {
    weights: Vec<f64>,
    best: f64,
    hypothesis: score::Hypothesis,
}

/// Weights from the colour likelihoods of the particles' packed [`score::Means`] (one u32
/// per particle, from either backend) times the repulsion from other targets; the best
/// particle is scored again on the CPU for its least fill (one hypothesis, so that only one
/// u32 per particle has to come back from the GPU).
fn weights_of(
    target: &Target,
    job: &TargetJob<'_>,
    means: &[u32],
    others: &[(u64, DVec2)],
    cameras: &[crate::geometry::Camera],
    segs: &[Option<Segmentation>],
    config: &TrackerConfig,
) -> Weighed {
    let near: Vec<DVec2> = others
        .iter()
        .filter(|(other, p)| {
            *other != target.id
                && p.distance(target.position_m.truncate()) < 4.0 * config.repulsion_radius_m + 1.0
        })
        .map(|(_, p)| *p)
        .collect();
    let repulsion = -0.5 / (config.repulsion_radius_m * config.repulsion_radius_m);
    let weights: Vec<f64> = job
        .particles
        .iter()
        .zip(means)
        .map(|(p, &means)| {
            let colour = score::Means::unpack(means).likelihood(config.lambda, config.lambda_fill);
            // Two people cannot stand in one place: a hypothesis on another target's
            // estimate is suppressed, so two filters do not settle on one person.
            let apart: f64 = near
                .iter()
                .map(|q| 1.0 - (p.truncate().distance_squared(*q) * repulsion).exp())
                .product();
            colour as f64 * apart
        })
        .collect();
    let (best, best_index) =
        weights.iter().enumerate().fold(
            (0.0, None),
            |a, (i, &w)| if w > a.0 { (w, Some(i)) } else { a },
        );
    let hypothesis = best_index
        .map(|i| score::hypothesis(cameras, segs, job, job.particles[i]))
        .unwrap_or_default();
    Weighed {
        weights,
        best,
        hypothesis,
    }
}

/// Sets a filter's weights and its target's scores (step 3, without the resampling).
fn apply_weights(target: &mut Target, weighed: Weighed, config: &TrackerConfig) {
    let score::Hypothesis { means, min_fill } = weighed.hypothesis;
    let (bc, fill) = (means.bc(), means.fill());
    target.filter.weights = weighed.weights;
    target.likelihood = weighed.best;
    target.bhattacharyya = bc;
    target.fill = fill;
    target.quality += ((bc * fill) as f64 - target.quality) * 0.2;
    if bc < config.lost_bhattacharyya
        || fill < config.lost_fill
        || min_fill < config.lost_camera_fill
    {
        target.low_frames += 1;
    } else {
        target.low_frames = 0;
    }
    target.filter.normalise();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fixture_lists_every_default() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/tracker.toml");
        assert_eq!(load_config(&path).unwrap(), TrackerConfig::default());
        // Every field is written out: the file re-serialised has the same keys.
        let text = std::fs::read_to_string(&path).unwrap();
        let written: toml::Table = toml::from_str(&text).unwrap();
        let defaults = toml::Table::try_from(TrackerConfig::default()).unwrap();
        let keys = |t: &toml::Table| -> Vec<String> {
            let mut k: Vec<String> = t
                .iter()
                .flat_map(|(name, v)| match v.as_table() {
                    Some(sub) => sub.keys().map(|s| format!("{name}.{s}")).collect(),
                    None => vec![name.clone()],
                })
                .collect();
            k.sort();
            k
        };
        assert_eq!(keys(&written), keys(&defaults));
    }

    #[test]
    fn configs_a_tracker_cannot_run_with_are_refused() {
        let bad = [
            TrackerConfig {
                smoothing: 0.0,
                ..TrackerConfig::default()
            },
            TrackerConfig {
                z_range_m: [0.2, -0.2],
                ..TrackerConfig::default()
            },
            TrackerConfig {
                particles: 0,
                ..TrackerConfig::default()
            },
            TrackerConfig {
                partial_view_fraction: 0.0,
                ..TrackerConfig::default()
            },
        ];
        for config in bad {
            assert!(config.validate().is_err(), "{config:?}");
        }
        assert!(TrackerConfig::default().validate().is_ok());
    }
}
