//! `cuetrack bench`: times the full per-frame step (segmentation, HSV, detection scan,
//! occlusion test, every filter, resampling) on a rendered synthetic scene.
//!
//! The scene is rendered once into a temporary folder (a few dozen frame sets), loaded
//! into memory, and played back and forth so that motion stays continuous. The targets
//! are registered at their ground-truth positions on the first frame set, so the run
//! times exactly the requested number of filters; then the tracker runs untouched,
//! including its detection scan and lifecycle. Times exclude decoding.

mod sweep;

pub use sweep::{Sweep, sweep, sweep_series, sweep_table};

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use glam::DVec3;
use serde::Serialize;

use crate::background::{BackgroundModel, Method, train};
use crate::eval::TrackTable;
use crate::geometry::Camera;
use crate::rig::{Rig, TrackingArea};
use crate::source::{FrameSet, FrameSource, ImageFolders};
use crate::synth;
use crate::track::{StageTimes, Tracker, TrackerConfig};

/// The synthetic rig a bench renders.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum BenchRig {
    /// Cameras on a ring around ceiling4's 6 x 6 m room (4 cameras: ceiling4 itself).
    #[default]
    Ring,
    /// The 20 x 20 m hall: the first `cameras` of hall16 in [`hall16_subset`]'s order.
    Hall16,
}

impl BenchRig {
    pub fn name(self) -> &'static str {
        match self {
            BenchRig::Ring => "ring",
            BenchRig::Hall16 => "hall16",
        }
    }

    /// Cameras when none are asked for.
    pub fn default_cameras(self) -> usize {
        match self {
            BenchRig::Ring => 4,
            BenchRig::Hall16 => 16,
        }
    }
}

#[derive(Debug, Clone)]
pub struct BenchConfig {
    pub backend: crate::track::Backend,
    pub rig: BenchRig,
    pub cameras: usize,
    pub targets: usize,
    pub particles: usize,
    /// The cues in use.
    pub cues: Vec<crate::cue::CueName>,
    /// Adaptive fusion (the cues rated online) or the fixed weights.
    pub adaptive: bool,
    /// Timed frame sets.
    pub iterations: usize,
    /// Untimed frame sets before them.
    pub warmup: usize,
    /// Frame sets rendered (played back and forth).
    pub rendered_frames: u32,
    pub seed: u64,
}

impl Default for BenchConfig {
    fn default() -> Self {
        BenchConfig {
            backend: crate::track::Backend::Cpu,
            rig: BenchRig::Ring,
            cameras: 4,
            targets: 8,
            cues: crate::track::TrackerConfig::default().cue.enabled,
            adaptive: crate::track::TrackerConfig::default().rating.adaptive,
            particles: crate::track::DEFAULT_PARTICLES,
            iterations: 300,
            warmup: 20,
            rendered_frames: 40,
            seed: 1,
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct BenchResult {
    pub backend: String,
    pub rig: BenchRig,
    pub cameras: usize,
    pub width: u32,
    pub height: u32,
    pub targets: usize,
    pub particles: usize,
    /// The cues in use.
    pub cues: Vec<String>,
    /// GPU backend: the cues beyond colour whose kernels score on the GPU (the others
    /// score on the CPU).
    pub gpu_cues: Vec<String>,
    pub iterations: usize,
    pub threads: usize,
    pub frame_sets_per_s: f64,
    pub p50_ms: f64,
    pub p95_ms: f64,
    pub mean_ms: f64,
    /// Stage name to median milliseconds.
    pub stages_ms: BTreeMap<String, f64>,
    /// GPU pass name to median milliseconds on the GPU's own clock (GPU backend, where the
    /// adapter has timestamp queries).
    pub gpu_kernels_ms: BTreeMap<String, f64>,
    /// GPU backend: bytes that crossed the bus per timed frame set (`frames_up`,
    /// `labels_down`; the labels the GPU scores on stay there, none go back up).
    pub gpu_transfer_bytes_per_frame_set: BTreeMap<String, f64>,
    /// GPU backend: how often per frame set the CPU waited for the GPU to hand results
    /// back (labels and scores come back in one wait).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gpu_readbacks_per_frame_set: Option<f64>,
    /// Targets still tracked after the timed run.
    pub targets_at_end: usize,
}

#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error("bench: {0}")]
    Setup(String),
    #[error("bench: tracker config: {0}")]
    Config(crate::params::InvalidParameter),
    #[error(transparent)]
    File(#[from] crate::files::FileError),
    #[error(transparent)]
    Synth(#[from] synth::SynthError),
    #[error(transparent)]
    Backend(#[from] crate::track::BackendError),
    #[error(transparent)]
    Source(#[from] crate::source::SourceError),
    #[error(transparent)]
    Background(#[from] crate::background::BackgroundError),
    #[error(transparent)]
    Eval(#[from] crate::eval::EvalError),
}

/// A rendered scene in memory.
pub struct BenchScene {
    pub rig: Rig,
    pub background: BackgroundModel,
    pub frames: Vec<FrameSet>,
    /// Ground-truth ground points on the first frame set.
    pub start_m: Vec<DVec3>,
}

/// `n` cameras on a ring around the ceiling4 area, at its cameras' height and radius and
/// with its lens, looking at the centre; `n = 4` is ceiling4 itself.
pub fn ring_rig(n: usize) -> Rig {
    let base = synth::ceiling4_rig();
    if n == 4 {
        return base;
    }
    let first: &Camera = &base.cameras()[0];
    let centre = first.centre_m();
    let radius = centre.truncate().length();
    let cameras = (0..n)
        .map(|i| {
            let angle = std::f64::consts::TAU * (i as f64 + 0.5) / n as f64;
            Camera::looking_at(
                format!("ring-{i}"),
                first.width_px(),
                first.height_px(),
                *first.intrinsics(),
                *first.distortion(),
                DVec3::new(radius * angle.cos(), radius * angle.sin(), centre.z),
                DVec3::new(0.0, 0.0, 1.0),
            )
        })
        .collect();
    Rig::new(cameras, TrackingArea::clone(base.area()))
}

/// The first `n` cameras of hall16 (2 to 16), in an order that keeps the whole hall in
/// view: the four corners, then the middle of each wall, then the others a wall at a time.
pub fn hall16_subset(n: usize) -> Result<Rig, BenchError> {
    let hall = synth::hall16_rig();
    if !(2..=hall.cameras().len()).contains(&n) {
        return Err(BenchError::Setup(format!(
            "hall16 has 16 cameras: --cameras must be 2 to 16, not {n}"
        )));
    }
    // hall16 lists the corners, then (south, east, north, west) at -5, 0 and 5 m.
    let order = (0..4).chain(8..12).chain(4..8).chain(12..16);
    let cameras = order.take(n).map(|i| hall.cameras()[i].clone()).collect();
    Ok(Rig::new(cameras, TrackingArea::clone(hall.area())))
}

/// The people of a bench scene: `targets` walking in the room, or on the hall the mix of
/// the hall scenarios (pairs, threes, crossings, people standing), everyone inside from
/// the first frame set and staying.
fn bench_scenario(
    config: &BenchConfig,
    rig_path: &std::path::Path,
) -> Result<synth::Scenario, BenchError> {
    let n = config.targets as u32;
    let mut scenario = match config.rig {
        BenchRig::Ring => {
            let mut s = synth::resolve_scenario("four-people")?;
            s.people.start_inside = n;
            // A single person cannot stand side by side with anyone.
            s.people.side_by_side_pairs = s.people.side_by_side_pairs.min(n / 2);
            s
        }
        BenchRig::Hall16 => {
            let mut s = synth::hall_crowd("bench", n);
            let p = &mut s.people;
            p.start_inside = n;
            p.visitors = 0;
            p.residents_leave = false;
            s
        }
    };
    scenario.name = "bench".into();
    scenario.rig = rig_path.to_string_lossy().into_owned();
    scenario.background_frames = 10;
    Ok(scenario)
}

struct TempDir(PathBuf);
impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Renders the bench scene: `config.targets` people walking in the ceiling4 room or the
/// hall.
pub fn prepare(config: &BenchConfig) -> Result<BenchScene, BenchError> {
    if config.cameras < 2 {
        return Err(BenchError::Setup("needs at least 2 cameras".into()));
    }
    if config.targets == 0 || config.particles == 0 {
        return Err(BenchError::Setup(
            "needs at least one target and one particle".into(),
        ));
    }
    // Before the scene is rendered, what the tracker would refuse.
    tracker_config(config)
        .validate()
        .map_err(BenchError::Config)?;
    let dir = TempDir(std::env::temp_dir().join(format!(
        "cuetrack-bench-{}-{}",
        std::process::id(),
        config.seed
    )));
    let rig = match config.rig {
        BenchRig::Ring => ring_rig(config.cameras),
        BenchRig::Hall16 => hall16_subset(config.cameras)?,
    };
    std::fs::create_dir_all(&dir.0).map_err(crate::files::FileError::write(&dir.0))?;
    let rig_path = dir.0.join("bench-rig.toml");
    rig.save(&rig_path).map_err(synth::SynthError::from)?;
    let scenario = bench_scenario(config, &rig_path)?;
    let out = dir.0.join("scene");
    synth::generate(
        &scenario,
        config.seed,
        config.rendered_frames,
        &out,
        &|_| {},
    )?;
    let rig = Rig::load(&out.join("rig.toml")).map_err(synth::SynthError::from)?;
    let mut bg_source = ImageFolders::open(&out.join("background"), &rig, 25.0)?;
    let background = train(&mut bg_source, &rig, Method::MeanSpread, None)?;
    let mut source = ImageFolders::open(&out.join("frames"), &rig, 25.0)?;
    let mut frames = Vec::new();
    while let Some(set) = source.next_set()? {
        frames.push(set);
    }
    let gt = TrackTable::read(&out.join("gt.csv"))?;
    let start_m = gt
        .frames
        .get(&0)
        .map(|rows| rows.iter().map(|p| p.position_m).collect())
        .unwrap_or_default();
    Ok(BenchScene {
        rig,
        background,
        frames,
        start_m,
    })
}

/// Index of timed step `i` when playing `n` frames forwards and backwards.
fn ping_pong(i: usize, n: usize) -> usize {
    if n <= 1 {
        return 0;
    }
    let period = 2 * (n - 1);
    let k = i % period;
    if k < n { k } else { period - k }
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let rank = (q * (sorted.len() - 1) as f64).round() as usize;
    sorted[rank.min(sorted.len() - 1)]
}

/// The tracker parameters a bench runs with: the defaults, with its particles, cues and
/// fusion.
fn tracker_config(config: &BenchConfig) -> TrackerConfig {
    let mut tracker = TrackerConfig {
        particles: config.particles,
        ..TrackerConfig::default()
    };
    tracker.cue.enabled = config.cues.clone();
    tracker.rating.adaptive = config.adaptive;
    tracker
}

/// Runs the timed loop on a prepared scene.
pub fn run(scene: &BenchScene, config: &BenchConfig) -> Result<BenchResult, BenchError> {
    let mut tracker = Tracker::with_backend(
        scene.rig.clone(),
        scene.background.clone(),
        tracker_config(config),
        config.seed,
        config.backend,
    )?;
    let n = scene.frames.len();
    if let Some(first) = scene.frames.first() {
        tracker.segment_only(first);
        for p in &scene.start_m {
            tracker.register_at(p.truncate());
        }
    }
    let targets = tracker.targets().len();
    let mut totals = Vec::with_capacity(config.iterations);
    let mut stages: Vec<StageTimes> = Vec::with_capacity(config.iterations);
    let mut kernels: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut transfers_before = None;
    for i in 0..config.warmup + config.iterations {
        if i == config.warmup {
            transfers_before = tracker.gpu_transfers();
        }
        let set = &scene.frames[ping_pong(i + 1, n)];
        let started = Instant::now();
        let report = tracker.step(set);
        let elapsed_ms = started.elapsed().as_secs_f64() * 1e3;
        if i >= config.warmup {
            totals.push(elapsed_ms);
            stages.push(report.stage_ms);
            for (name, ms) in tracker.gpu_kernel_ms() {
                kernels.entry(name.to_string()).or_default().push(ms);
            }
        }
    }
    let mean_ms = totals.iter().sum::<f64>() / totals.len().max(1) as f64;
    let mut sorted = totals.clone();
    sorted.sort_by(f64::total_cmp);
    let stages_ms = stage_medians(&stages, config);
    let gpu_kernels_ms = kernels
        .into_iter()
        .map(|(name, mut values)| {
            values.sort_by(f64::total_cmp);
            (name, percentile(&values, 0.5))
        })
        .collect();
    let (gpu_transfer_bytes_per_frame_set, gpu_readbacks_per_frame_set) =
        transfers_per_frame_set(transfers_before, tracker.gpu_transfers(), config.iterations);
    let first = scene.rig.cameras().first();
    Ok(BenchResult {
        gpu_transfer_bytes_per_frame_set,
        gpu_readbacks_per_frame_set,
        backend: tracker.backend_name(),
        rig: config.rig,
        gpu_kernels_ms,
        cameras: scene.rig.cameras().len(),
        width: first.map_or(0, |c| c.width_px()),
        height: first.map_or(0, |c| c.height_px()),
        targets,
        particles: config.particles,
        cues: config.cues.iter().map(|c| c.to_string()).collect(),
        gpu_cues: tracker.gpu_cues().iter().map(|c| c.to_string()).collect(),
        iterations: totals.len(),
        threads: rayon::current_num_threads(),
        frame_sets_per_s: if mean_ms > 0.0 { 1e3 / mean_ms } else { 0.0 },
        p50_ms: percentile(&sorted, 0.5),
        p95_ms: percentile(&sorted, 0.95),
        mean_ms,
        stages_ms,
        targets_at_end: tracker.targets().len(),
    })
}

/// Each stage's median over the timed steps; a cue's stage only where the cue is in use.
fn stage_medians(stages: &[StageTimes], config: &BenchConfig) -> BTreeMap<String, f64> {
    let mut stages_ms = BTreeMap::new();
    for (k, name) in StageTimes::NAMES.iter().enumerate() {
        let mut values: Vec<f64> = stages.iter().map(|s| s.values()[k]).collect();
        values.sort_by(f64::total_cmp);
        // A cue's stage only where it is in use (colour's is `segment`); `features` where
        // any cue beyond colour is.
        let in_use = match name.parse::<crate::cue::CueName>() {
            Ok(cue) => config.cues.contains(&cue),
            Err(_) => config
                .cues
                .iter()
                .any(|&c| c != crate::cue::CueName::Colour),
        };
        if !StageTimes::CUE_STAGES.contains(name) || in_use {
            stages_ms.insert(name.to_string(), percentile(&values, 0.5));
        }
    }
    stages_ms
}

/// What crossed the bus per timed frame set, between the GPU's counts `before` and
/// `after` the `iterations` timed steps (empty on the CPU path): bytes up and down, and
/// readbacks.
fn transfers_per_frame_set(
    before: Option<crate::gpu::labels::Transfers>,
    after: Option<crate::gpu::labels::Transfers>,
    iterations: usize,
) -> (BTreeMap<String, f64>, Option<f64>) {
    let mut gpu_transfer_bytes_per_frame_set = BTreeMap::new();
    let mut gpu_readbacks_per_frame_set = None;
    if let (Some(a), Some(b)) = (before, after) {
        let per = |x: u64, y: u64| (y - x) as f64 / iterations.max(1) as f64;
        gpu_readbacks_per_frame_set = Some(per(a.readbacks, b.readbacks));
        for (name, bytes) in [
            ("frames_up", per(a.frame_upload_bytes, b.frame_upload_bytes)),
            (
                "labels_down",
                per(a.label_download_bytes, b.label_download_bytes),
            ),
        ] {
            gpu_transfer_bytes_per_frame_set.insert(name.to_string(), bytes);
        }
    }
    (
        gpu_transfer_bytes_per_frame_set,
        gpu_readbacks_per_frame_set,
    )
}

impl BenchResult {
    pub fn to_table(&self) -> String {
        let mut s = format!(
            "backend {}  rig {}  cues {}  {} cameras {}x{}  {} targets  {} particles  {} threads  {} frame sets\n",
            self.backend,
            self.rig.name(),
            self.cues.join(","),
            self.cameras,
            self.width,
            self.height,
            self.targets,
            self.particles,
            self.threads,
            self.iterations
        );
        s += &format!(
            "frame sets/s {:.1}   p50 {:.2} ms   p95 {:.2} ms   mean {:.2} ms\n",
            self.frame_sets_per_s, self.p50_ms, self.p95_ms, self.mean_ms
        );
        for (name, ms) in &self.stages_ms {
            s += &format!("  {name:<10} {ms:>8.3} ms (median)\n");
        }
        if !self.gpu_kernels_ms.is_empty() {
            s += "GPU timestamps (the GPU's own clock, median per frame set):\n";
            for (name, ms) in &self.gpu_kernels_ms {
                s += &format!("  {name:<14} {ms:>8.3} ms\n");
            }
        }
        if !self.gpu_transfer_bytes_per_frame_set.is_empty() {
            s += "Bytes across the bus per frame set:\n";
            for (name, bytes) in &self.gpu_transfer_bytes_per_frame_set {
                s += &format!("  {name:<14} {bytes:>12.0}\n");
            }
        }
        if let Some(n) = self.gpu_readbacks_per_frame_set {
            s += &format!("GPU readbacks (waits) per frame set: {n:.2}\n");
        }
        s += &format!("targets tracked at the end: {}\n", self.targets_at_end);
        s
    }
}
