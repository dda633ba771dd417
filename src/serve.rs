//! `cuetrack serve`: the tracker as a running system. A source (the replay of an offline
//! input, at its real frame rate) feeds the tracker; every frame set is published to the
//! robot link, whose safety stop watches it; tracks are written as they come. Runs until
//! the source ends (a replay that does not loop) or the stop flag is raised (Ctrl-C or
//! SIGTERM in the binary), then flushes its outputs.
//!
//! The config file (TOML; `fixtures/serve.toml` is an example with every field) names the
//! rig, the input, the background, the link's address and control token, the robot's
//! position and safety radius, and the tracker's parameters; the command line overrides it.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use serde::Deserialize;

use crate::background::BackgroundModel;
use crate::link::safety::{DEFAULT_RADIUS_M, DEFAULT_WATCHDOG_S, SafetyConfig};
use crate::link::{LinkServer, Snapshot, TargetSnapshot};
use crate::output::TracksWriter;
use crate::rig::Rig;
use crate::source::{FrameSource, Replay};
use crate::track::{Backend, Tracker, TrackerConfig};

/// The robot's side of the link.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// The robot's position on the floor, world metres.
    pub position_m: [f64; 2],
    pub radius_m: f64,
    pub watchdog_ms: f64,
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            position_m: [0.0, 0.0],
            radius_m: DEFAULT_RADIUS_M,
            watchdog_ms: DEFAULT_WATCHDOG_S * 1e3,
        }
    }
}

/// Everything `serve` needs. Relative paths are relative to the config file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServeConfig {
    pub rig: PathBuf,
    /// An offline input replayed at its frame rate (ignored when `cameras` is given).
    pub input: PathBuf,
    /// Live USB cameras instead: V4L2 device paths in rig order (feature `v4l`), each
    /// opened at its rig camera's image size.
    #[serde(default)]
    pub cameras: Vec<String>,
    /// A background model, or a folder of empty-scene frames.
    pub background: PathBuf,
    /// Replay the input again and again.
    #[serde(default)]
    pub r#loop: bool,
    /// The robot link's address.
    #[serde(default = "default_link")]
    pub link: String,
    /// The control token a `reset` must carry; a random one is made (and printed) if
    /// absent.
    #[serde(default)]
    pub token: Option<String>,
    /// Tracks CSV, written as the run goes.
    #[serde(default)]
    pub out: Option<PathBuf>,
    /// cpu (default), gpu or auto.
    #[serde(default)]
    pub backend: Backend,
    /// The tracker's seed (as `run --seed`).
    #[serde(default = "default_seed")]
    pub seed: u64,
    #[serde(default)]
    pub robot: RobotConfig,
    #[serde(default)]
    pub tracker: TrackerConfig,
}

fn default_seed() -> u64 {
    1
}

fn default_link() -> String {
    "127.0.0.1:7700".into()
}

impl ServeConfig {
    /// A config for `rig`, `input` and `background` with every other field at its default.
    pub fn new(rig: PathBuf, input: PathBuf, background: PathBuf) -> ServeConfig {
        ServeConfig {
            rig,
            input,
            cameras: Vec::new(),
            background,
            r#loop: false,
            link: default_link(),
            token: None,
            out: None,
            backend: Backend::default(),
            seed: default_seed(),
            robot: RobotConfig::default(),
            tracker: TrackerConfig::default(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("{path}: cannot read: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Config { path: PathBuf, message: String },
    #[error("serve: {0}")]
    Setup(String),
    #[error(transparent)]
    Source(#[from] crate::source::SourceError),
    #[error(transparent)]
    Link(#[from] crate::link::LinkError),
    #[error(transparent)]
    Backend(#[from] crate::track::BackendError),
}

impl ServeConfig {
    /// Reads a config file; relative paths in it become relative to its folder.
    pub fn load(path: &Path) -> Result<ServeConfig, ServeError> {
        let text = std::fs::read_to_string(path).map_err(|source| ServeError::Read {
            path: path.to_owned(),
            source,
        })?;
        let mut config: ServeConfig = toml::from_str(&text).map_err(|e| ServeError::Config {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        for p in [&mut config.rig, &mut config.input, &mut config.background] {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
        if let Some(out) = &mut config.out
            && out.is_relative()
        {
            *out = base.join(&*out);
        }
        config.validate().map_err(|message| ServeError::Config {
            path: path.to_owned(),
            message,
        })?;
        Ok(config)
    }

    pub fn validate(&self) -> Result<(), String> {
        let r = &self.robot;
        if !(r.radius_m.is_finite() && r.radius_m > 0.0) {
            return Err(format!("robot.radius_m {}: must be positive", r.radius_m));
        }
        if !(r.watchdog_ms.is_finite() && r.watchdog_ms > 0.0) {
            return Err(format!(
                "robot.watchdog_ms {}: must be positive",
                r.watchdog_ms
            ));
        }
        if !r.position_m.iter().all(|x| x.is_finite()) {
            return Err("robot.position_m: must be finite".into());
        }
        self.tracker.validate()
    }
}

/// What a finished run did.
#[derive(Debug, Clone, Default)]
pub struct ServeSummary {
    pub frame_sets: u64,
    pub link: Option<std::net::SocketAddr>,
}

/// A token for `reset` when the config has none: not guessable from outside the machine.
pub fn random_token() -> String {
    use rand::Rng;
    let mut rng = rand::rng();
    (0..24)
        .map(|_| char::from(b"abcdefghijkmnpqrstuvwxyz23456789"[rng.random_range(0..32)]))
        .collect()
}

/// The frame set as the link serves it.
pub fn snapshot(tracker: &Tracker, index: u64, timestamp_s: f64, cameras_live: usize) -> Snapshot {
    Snapshot {
        frame: index,
        timestamp_s,
        cameras_live,
        targets: tracker
            .reported_targets()
            .map(|t| TargetSnapshot {
                id: t.id,
                position_m: t.position_m.to_array(),
                velocity_m_s: t.velocity_m_s.to_array(),
                visible_cameras: (0..t.visible.len()).filter(|&c| t.visible[c]).collect(),
            })
            .collect(),
    }
}

/// The rig's cameras as V4L2 devices, streaming into latest-frame slots.
#[cfg(feature = "v4l")]
fn live_source(paths: &[String], rig: &Rig) -> Result<Box<dyn FrameSource>, ServeError> {
    if paths.len() != rig.cameras().len() {
        return Err(ServeError::Setup(format!(
            "{} camera devices for a rig of {} cameras",
            paths.len(),
            rig.cameras().len()
        )));
    }
    let mut devices: Vec<Box<dyn crate::source::live::CameraDevice>> = Vec::new();
    for (path, camera) in paths.iter().zip(rig.cameras()) {
        let device =
            crate::source::v4l_camera::V4lCamera::open(path, camera.width_px(), camera.height_px())
                .map_err(|e| ServeError::Setup(format!("camera {}: {e}", camera.name())))?;
        devices.push(Box::new(device));
    }
    Ok(Box::new(crate::source::live::LiveSource::start(devices)))
}

#[cfg(not(feature = "v4l"))]
fn live_source(_paths: &[String], _rig: &Rig) -> Result<Box<dyn FrameSource>, ServeError> {
    Err(ServeError::Setup(
        "live cameras need the `v4l` feature (cargo build --release --features v4l)".into(),
    ))
}

/// Runs until the source ends or `stop` is raised. `on_link` is called once the link
/// listens (with its address), before the first frame set.
pub fn run(
    config: &ServeConfig,
    source: Option<Box<dyn FrameSource>>,
    stop: Arc<AtomicBool>,
    on_link: impl FnOnce(std::net::SocketAddr),
) -> Result<ServeSummary, ServeError> {
    let rig = Rig::load(&config.rig).map_err(|e| ServeError::Setup(e.to_string()))?;
    let background = BackgroundModel::open(&config.background, &rig).map_err(|e| {
        ServeError::Setup(format!("background {}: {e}", config.background.display()))
    })?;
    let mut source = match source {
        Some(s) => s,
        None if !config.cameras.is_empty() => live_source(&config.cameras, &rig)?,
        None => Box::new(Replay::open(&config.input, &rig, config.r#loop)?),
    };
    let mut tracker = Tracker::with_backend(
        rig.clone(),
        background,
        config.tracker.clone(),
        config.seed,
        config.backend,
    )?;
    let token = config.token.clone().unwrap_or_else(random_token);
    let link = LinkServer::start(
        &config.link,
        SafetyConfig {
            robot_m: glam::DVec2::from(config.robot.position_m),
            radius_m: config.robot.radius_m,
            watchdog_s: config.robot.watchdog_ms / 1e3,
            token,
        },
    )?;
    on_link(link.local_addr());
    let mut tracks = match &config.out {
        Some(path) => {
            Some(TracksWriter::create(path).map_err(|e| ServeError::Setup(e.to_string()))?)
        }
        None => None,
    };
    let mut summary = ServeSummary {
        frame_sets: 0,
        link: Some(link.local_addr()),
    };
    while !stop.load(Ordering::Relaxed) {
        let set = match source.next_set() {
            Ok(Some(set)) => set,
            Ok(None) => break,
            // Too few cameras: the link's watchdog asserts the stop; keep trying.
            Err(e @ crate::source::SourceError::TooFewCameras { .. }) => {
                tracing::warn!("{e}");
                continue;
            }
            Err(e) => return Err(e.into()),
        };
        tracker.step(&set);
        if let Some(tracks) = tracks.as_mut() {
            tracks
                .write(set.index, &tracker)
                .map_err(|e| ServeError::Setup(e.to_string()))?;
        }
        link.publish(snapshot(
            &tracker,
            set.index,
            set.timestamp_s,
            set.available(),
        ));
        summary.frame_sets += 1;
    }
    link.shutdown();
    Ok(summary)
}
