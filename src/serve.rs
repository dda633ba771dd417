//! `cuetrack serve`: the tracker as a running system. A source (live cameras, or the
//! replay of an offline input at its real frame rate) feeds the tracker; every frame set is
//! published to the robot link, whose safety stop watches it, and to the web GUI; tracks
//! are written as they come. Runs until the source ends (a replay that does not loop), the
//! frame limit is reached or the stop flag is raised (Ctrl-C or SIGTERM in the binary),
//! then flushes its outputs.
//!
//! The GUI's controls act here, between frame sets: Stop pauses the tracker (no frame set
//! is taken, so the link's watchdog asserts the safety stop), Start resumes it, Train
//! collects the next N frame sets into a background trainer on its own thread while
//! tracking goes on with the old model, then swaps the new model in (targets kept); pixels
//! the targets covered meanwhile keep the old model ([`crate::gui::retrain`]), and the old
//! model is kept for the GUI's revert. With `ground_truth`, every frame set is scored
//! against it for the GUI ([`crate::gui::truth`]).
//!
//! The config file (TOML; `fixtures/serve.toml` is an example with every field) names the
//! rig, the input, the background, the link's and the GUI's addresses and control token,
//! the robot's position and safety radius, and the tracker's parameters; the command line
//! overrides it.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use image::RgbImage;
use serde::Deserialize;

use crate::background::BackgroundModel;
use crate::gui::retrain::{BackgroundState, TrainingRun, fingerprint};
use crate::gui::truth::LiveScore;
use crate::gui::{Controls, ForegroundMask, GuiServer, SceneView, Training, ViewBuilder};
use crate::link::safety::{DEFAULT_RADIUS_M, DEFAULT_WATCHDOG_S, SafetyConfig};
use crate::link::{LinkServer, Snapshot, TargetSnapshot};
use crate::output::TracksWriter;
use crate::rig::Rig;
use crate::source::{FrameSet, FrameSource, Replay};
use crate::track::{Backend, Tracker, TrackerConfig};

/// The robot's side of the link.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// The robot's position on the floor, world metres.
    #[serde(deserialize_with = "crate::params::exact")]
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
    /// The input's ground truth (a `frame,id,x,y,z` CSV such as a synth output's
    /// `gt.csv`): the GUI shows it on the floor map with live MOTA and IDF1.
    #[serde(default)]
    pub ground_truth: Option<PathBuf>,
    /// The robot link's address.
    #[serde(default = "default_link")]
    pub link: String,
    /// The web GUI's address.
    #[serde(default = "default_gui")]
    pub gui: String,
    /// Let the link and the GUI listen on addresses other machines can reach (refused
    /// otherwise; a warning when allowed).
    #[serde(default)]
    pub allow_remote: bool,
    /// Stop after this many frame sets.
    #[serde(default)]
    pub frames: Option<u64>,
    /// Replay at the input's frame rate (false: as fast as the tracker goes).
    #[serde(default = "default_realtime")]
    pub realtime: bool,
    /// The control token a `reset` must carry; a random one is made (and printed) if
    /// absent.
    #[serde(default)]
    pub token: Option<String>,
    /// A file holding the control token (its first line), instead of `token`: keeps the
    /// token out of the config and out of `ps`.
    #[serde(default)]
    pub token_file: Option<PathBuf>,
    /// Host names the GUI may be reached by besides IP addresses and `localhost` (the
    /// `Host` header is checked against them, against DNS rebinding).
    #[serde(default)]
    pub gui_hosts: Vec<String>,
    /// The resource budget of the link and the GUI.
    #[serde(default)]
    pub limits: crate::limits::Limits,
    /// Tracks CSV, written as the run goes.
    #[serde(default)]
    pub out: Option<PathBuf>,
    /// Record the run here (a new or empty folder): every frame set the tracker takes,
    /// with its capture time, and the tracker's output; `run --input` replays it.
    #[serde(default)]
    pub record: Option<PathBuf>,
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
    /// Camera nodes instead of an input: `cuetrack node` processes publish their cameras'
    /// feeds over Zenoh to this endpoint (docs/NODES.md).
    #[serde(default)]
    pub nodes: Option<NodesConfig>,
}

/// Where the camera nodes publish and how their feeds become frame sets.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodesConfig {
    /// The Zenoh endpoint the tracker listens on, e.g. `tcp/0.0.0.0:7447`.
    pub listen: String,
    /// The site, the second chunk of every key expression.
    #[serde(default = "default_site")]
    pub site: String,
    /// Feeds captured within this many milliseconds form one frame set.
    #[serde(default = "default_tolerance_ms")]
    pub tolerance_ms: f64,
    /// A camera whose node has sent nothing for this long is lost.
    #[serde(default = "default_silent_ms")]
    pub silent_ms: f64,
    /// How long the first frame set waits for cameras never heard from.
    #[serde(default = "default_startup_ms")]
    pub startup_ms: f64,
}

fn default_site() -> String {
    crate::node::DEFAULT_SITE.into()
}

fn default_tolerance_ms() -> f64 {
    crate::node::AssemblyParams::default().tolerance_s * 1e3
}

fn default_silent_ms() -> f64 {
    crate::node::AssemblyParams::default().silent_s * 1e3
}

fn default_startup_ms() -> f64 {
    crate::node::AssemblyParams::default().startup_s * 1e3
}

impl NodesConfig {
    pub fn new(listen: String) -> NodesConfig {
        NodesConfig {
            listen,
            site: default_site(),
            tolerance_ms: default_tolerance_ms(),
            silent_ms: default_silent_ms(),
            startup_ms: default_startup_ms(),
        }
    }

    pub fn params(&self) -> crate::node::AssemblyParams {
        crate::node::AssemblyParams {
            tolerance_s: self.tolerance_ms / 1e3,
            silent_s: self.silent_ms / 1e3,
            startup_s: self.startup_ms / 1e3,
            ..crate::node::AssemblyParams::default()
        }
    }
}

fn default_seed() -> u64 {
    1
}

fn default_link() -> String {
    "127.0.0.1:7700".into()
}

fn default_gui() -> String {
    crate::gui::DEFAULT_ADDR.into()
}

fn default_realtime() -> bool {
    true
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
            ground_truth: None,
            link: default_link(),
            gui: default_gui(),
            allow_remote: false,
            frames: None,
            realtime: true,
            token: None,
            token_file: None,
            gui_hosts: Vec::new(),
            limits: crate::limits::Limits::default(),
            out: None,
            record: None,
            backend: Backend::default(),
            seed: default_seed(),
            robot: RobotConfig::default(),
            tracker: TrackerConfig::default(),
            nodes: None,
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
    #[error(transparent)]
    Gui(#[from] crate::gui::GuiError),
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
        for p in [
            &mut config.out,
            &mut config.token_file,
            &mut config.record,
            &mut config.ground_truth,
        ]
        .into_iter()
        .flatten()
        {
            if p.is_relative() {
                *p = base.join(&*p);
            }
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
        if self.token.as_deref().is_some_and(|t| t.trim().is_empty()) {
            return Err(
                "token: empty, which would let anyone control the tracker; leave it out for a \
                 random one"
                    .into(),
            );
        }
        if self.token.is_some() && self.token_file.is_some() {
            return Err("token and token_file: give one of them".into());
        }
        if let Some(nodes) = &self.nodes {
            self.validate_nodes(nodes)?;
        }
        self.limits.validate().map_err(|e| e.to_string())?;
        self.tracker.validate().map_err(|e| e.to_string())?;
        crate::track::check_models(&self.tracker).map_err(|e| e.to_string())
    }

    fn validate_nodes(&self, nodes: &NodesConfig) -> Result<(), String> {
        for (key, v) in [
            ("tolerance_ms", nodes.tolerance_ms),
            ("silent_ms", nodes.silent_ms),
            ("startup_ms", nodes.startup_ms),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("nodes.{key} {v}: must be positive"));
            }
        }
        crate::node::check_chunk("nodes.site", &nodes.site).map_err(|e| e.to_string())?;
        if !self.cameras.is_empty() {
            return Err("nodes and cameras: the cameras are the nodes'; give one of them".into());
        }
        if self.record.is_some() {
            return Err(
                "nodes and record: a recording keeps frames, which nodes do not send".into(),
            );
        }
        if self.backend != Backend::Cpu {
            return Err(
                "nodes: the tracker runs on the CPU with camera nodes (the GPU path takes images)"
                    .into(),
            );
        }
        if self
            .tracker
            .cue
            .enabled
            .contains(&crate::cue::CueName::Flow)
        {
            return Err("nodes: the flow cue needs the frames, which nodes do not send".into());
        }
        Ok(())
    }

    /// The control token: `token`, or the first line of `token_file`; `None` when neither
    /// is given (a random one is made).
    pub fn control_token(&self) -> Result<Option<String>, ServeError> {
        let Some(path) = &self.token_file else {
            return Ok(self.token.clone());
        };
        let text = std::fs::read_to_string(path).map_err(|source| ServeError::Read {
            path: path.clone(),
            source,
        })?;
        let token = text.lines().next().unwrap_or("").trim().to_string();
        if token.is_empty() {
            return Err(ServeError::Config {
                path: path.clone(),
                message: "token_file: the first line is empty; it must hold the control token"
                    .into(),
            });
        }
        Ok(Some(token))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_token_is_refused() {
        let mut config = ServeConfig::new("rig.toml".into(), "in".into(), "bg".into());
        assert!(config.validate().is_ok());
        for empty in ["", "  "] {
            config.token = Some(empty.into());
            let e = config.validate().unwrap_err();
            assert!(e.contains("token"), "{e}");
        }
        config.token = Some("secret".into());
        assert!(config.validate().is_ok());
    }
}

/// What a finished run did.
#[derive(Debug, Clone, Default)]
pub struct ServeSummary {
    pub frame_sets: u64,
    pub link: Option<std::net::SocketAddr>,
    pub gui: Option<std::net::SocketAddr>,
}

/// Where a starting run listens, handed to `run`'s `on_ready`.
#[derive(Debug, Clone)]
pub struct Ready {
    pub link: std::net::SocketAddr,
    pub gui: std::net::SocketAddr,
    pub token: String,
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
pub fn snapshot(tracker: &Tracker, set: &FrameSet) -> Snapshot {
    Snapshot {
        frame: set.index,
        timestamp_s: set.timestamp_s,
        cameras_live: set.available(),
        cameras_lost: tracker
            .rig()
            .cameras()
            .iter()
            .zip(set.delivered())
            .filter(|(_, delivered)| !delivered)
            .map(|(c, _)| c.name().to_string())
            .collect(),
        camera_faults: tracker
            .rig()
            .cameras()
            .iter()
            .zip(&set.missing)
            .filter_map(|(c, why)| why.as_ref().map(|w| format!("{}: {w}", c.name())))
            .collect(),
        targets: tracker
            .reported_targets()
            .map(|t| TargetSnapshot {
                id: t.id,
                position_m: t.position_m.to_array(),
                velocity_m_s: t.velocity_m_s.to_array(),
                visible_cameras: tracker
                    .rig()
                    .cameras()
                    .iter()
                    .zip(&t.visible)
                    .filter(|(_, v)| **v)
                    .map(|(c, _)| c.name().to_owned())
                    .collect(),
            })
            .collect(),
        cues: tracker.ratings_by_camera(),
    }
}

/// The rig's cameras as V4L2 devices, streaming into latest-frame slots.
#[cfg(feature = "v4l")]
pub fn live_source(paths: &[String], rig: &Rig) -> Result<Box<dyn FrameSource>, ServeError> {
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
    let sizes = rig
        .cameras()
        .iter()
        .map(|c| (c.width_px(), c.height_px()))
        .collect();
    Ok(Box::new(
        crate::source::live::LiveSource::start(devices).expect_sizes(sizes),
    ))
}

#[cfg(not(feature = "v4l"))]
pub fn live_source(_paths: &[String], _rig: &Rig) -> Result<Box<dyn FrameSource>, ServeError> {
    Err(ServeError::Setup(
        "live cameras need the `v4l` feature (cargo build --release --features v4l)".into(),
    ))
}

/// Runs until the source ends, `config.frames` frame sets are done, or `stop` is raised.
/// `on_ready` is called once the link and the GUI listen, before the first frame set.
pub fn run(
    config: &ServeConfig,
    source: Option<Box<dyn FrameSource>>,
    stop: Arc<AtomicBool>,
    on_ready: impl FnOnce(&Ready),
) -> Result<ServeSummary, ServeError> {
    crate::gui::check_bind("robot link", &config.link, config.allow_remote)?;
    crate::gui::check_bind("GUI", &config.gui, config.allow_remote)?;
    let rig = Rig::load(&config.rig).map_err(|e| ServeError::Setup(e.to_string()))?;
    let background = BackgroundModel::open(&config.background, &rig).map_err(|e| {
        ServeError::Setup(format!("background {}: {e}", config.background.display()))
    })?;
    let mut targets_out = None;
    let source = match (source, &config.nodes) {
        (Some(s), _) => s,
        (None, Some(nodes)) => {
            let (source, publisher) =
                crate::node::NodeSource::open(&rig, &nodes.listen, &nodes.site, nodes.params())
                    .map_err(|e| ServeError::Setup(format!("nodes: {e}")))?;
            targets_out = Some(publisher);
            Box::new(source)
        }
        (None, None) if !config.cameras.is_empty() => live_source(&config.cameras, &rig)?,
        (None, None) => {
            let replay = Replay::open(&config.input, &rig, config.r#loop)?;
            Box::new(if config.realtime {
                replay
            } else {
                replay.unpaced()
            })
        }
    };
    let mut tracker = Tracker::with_backend(
        rig.clone(),
        background,
        config.tracker.clone(),
        config.seed,
        config.backend,
    )?;
    let mut recorder = match &config.record {
        Some(dir) => {
            let recorder = crate::output::recording::Recorder::create(
                dir,
                &rig,
                tracker.background(),
                &config.tracker,
                config.seed,
                &tracker.backend_name(),
            )
            .map_err(|e| ServeError::Setup(format!("--record: {e}")))?;
            tracing::info!("recording to {}", dir.display());
            Some(recorder)
        }
        None => None,
    };
    let token = config.control_token()?.unwrap_or_else(random_token);
    let link = LinkServer::start_with(
        &config.link,
        SafetyConfig {
            robot_m: glam::DVec2::from(config.robot.position_m),
            radius_m: config.robot.radius_m,
            watchdog_s: config.robot.watchdog_ms / 1e3,
            token: token.clone(),
        },
        config.limits.clone(),
    )?;
    link.set_scene(crate::link::protocol::SceneInfo {
        cameras: tracker
            .rig()
            .cameras()
            .iter()
            .map(|c| c.name().to_owned())
            .collect(),
        area_m: tracker
            .rig()
            .area()
            .vertices_m()
            .iter()
            .map(|v| v.to_array())
            .collect(),
        robot_m: config.robot.position_m,
        radius_m: config.robot.radius_m,
    });
    let controls = Arc::new(Controls::default());
    controls.set_background(BackgroundState::initial(tracker.background()));
    let shape = &config.tracker.shape;
    let scene = SceneView::new(
        &rig,
        tracker.grid(),
        [shape.size_x_m, shape.size_y_m, shape.height_m],
        glam::DVec2::from(config.robot.position_m),
        config.robot.radius_m,
    );
    let gui = GuiServer::start(
        &config.gui,
        &scene,
        controls.clone(),
        link.handle(),
        tracker.backend_name(),
        crate::gui::GuiOptions {
            limits: config.limits.clone(),
            hosts: config.gui_hosts.clone(),
        },
    )?;
    on_ready(&Ready {
        link: link.local_addr(),
        gui: gui.local_addr(),
        token,
    });
    let mut tracks = match &config.out {
        Some(path) => {
            Some(TracksWriter::create(path).map_err(|e| ServeError::Setup(e.to_string()))?)
        }
        None => None,
    };
    let mut summary = ServeSummary {
        frame_sets: 0,
        link: Some(link.local_addr()),
        gui: Some(gui.local_addr()),
    };
    let mut views = ViewBuilder::default();
    let mut training: Option<TrainingRun> = None;
    // The model the last training replaced, for the GUI's revert.
    let mut previous: Option<BackgroundModel> = None;
    let mut score = match &config.ground_truth {
        Some(path) => Some(live_score(path, config, &rig)?),
        None => None,
    };
    let mut noticed = false;
    let clock = Instant::now();
    let feed = Feed::start(source);
    while !stop.load(Ordering::Relaxed) && config.frames.is_none_or(|n| summary.frame_sets < n) {
        if controls.take_revert_request()
            && let Some(model) = previous.take()
        {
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
                }
                Err(e) => tracing::error!("background revert failed: {e}"),
            }
        }
        if !controls.running() {
            std::thread::sleep(Duration::from_millis(20));
            continue;
        }
        if config.nodes.is_some() && controls.take_training_request().is_some() {
            controls.set_training(Training::Failed {
                message: "with camera nodes the background is trained at the nodes".into(),
            });
        }
        if training.is_none()
            && let Some(request) = controls.take_training_request()
        {
            tracing::info!(
                "training the background from the next {} frame sets",
                request.frames
            );
            training = Some(TrainingRun::start(request, &rig));
        }
        let set = match feed.next(FEED_POLL) {
            Next::Waiting => continue,
            Next::Set(Ok(Some(set))) => set,
            Next::Set(Ok(None)) | Next::Ended => break,
            // Too few cameras: the link's watchdog asserts the stop; keep trying.
            // Logged once per spell (the GUI shows the latest reason throughout).
            Next::Set(Err(e @ crate::source::SourceError::TooFewCameras { .. })) => {
                if !noticed {
                    tracing::warn!("{e}");
                }
                gui.set_notice(Some(e.to_string()));
                noticed = true;
                continue;
            }
            Next::Set(Err(e)) => return Err(e.into()),
        };
        if std::mem::take(&mut noticed) {
            tracing::info!("frame set {}: enough cameras again", set.index);
            gui.set_notice(None);
        }
        if let Some(run) = training.as_mut() {
            run.feed(&set, &tracker, &controls);
        }
        if let Some(run) = training.take_if(|r| r.is_finished()) {
            let outcome = match run.finish(tracker.background()) {
                Ok(trained) => {
                    let state = BackgroundState {
                        source: "trained",
                        frames: trained.frames,
                        kept_percent: trained.kept_percent,
                        fingerprint: fingerprint(&trained.model),
                        can_revert: true,
                    };
                    let old = tracker.background().clone();
                    match tracker.set_background(trained.model) {
                        Ok(()) => {
                            tracing::info!(
                                "background trained from {} frame sets and in use (pixels covered by targets kept the previous model: {:.1?} %)",
                                trained.frames,
                                state.kept_percent
                            );
                            previous = Some(old);
                            controls.set_background(state);
                            Training::Done {
                                frames: trained.frames,
                            }
                        }
                        Err(e) => Training::Failed {
                            message: e.to_string(),
                        },
                    }
                }
                Err(message) => Training::Failed { message },
            };
            if matches!(outcome, Training::Done { .. })
                && let Some(r) = recorder.as_mut()
                && let Err(e) = r.retrained(set.index)
            {
                tracing::error!("recording: {e}; recording stops, tracking goes on");
                recorder = None;
            }
            controls.set_training(outcome);
        }
        let report = tracker.step(&set);
        if let Some(tracks) = tracks.as_mut() {
            tracks
                .write(set.index, &tracker)
                .map_err(|e| ServeError::Setup(e.to_string()))?;
        }
        link.publish(snapshot(&tracker, &set));
        if let Some(out) = &targets_out {
            out.publish(&link.handle().targets_reply());
        }
        let mut view = views.build(&tracker, &set, &report, clock.elapsed().as_secs_f64());
        view.truth = score.as_mut().map(|s| s.update(set.index, &tracker));
        let masks = foreground_masks(&tracker);
        let images: Vec<Option<Arc<RgbImage>>> =
            set.images.into_iter().map(|i| i.map(Arc::new)).collect();
        if let Some(r) = recorder.as_mut()
            && let Err(e) = r.record(set.index, set.timestamp_s, &images, &tracker)
        {
            // The robot's safety does not depend on the recording: tracking goes on.
            tracing::error!("recording: {e}; recording stops, tracking goes on");
            recorder = None;
        }
        gui.publish(view, images, masks);
        summary.frame_sets += 1;
    }
    gui.shutdown();
    link.shutdown();
    if let Some(r) = recorder {
        match r.finish() {
            Ok(n) => tracing::info!("recorded {n} frame sets"),
            Err(e) => tracing::error!("recording: {e}"),
        }
    }
    Ok(summary)
}

/// How often the loop looks at the stop flag while the source has nothing.
const FEED_POLL: Duration = Duration::from_millis(20);

/// The source read on a thread of its own, one frame set ahead, so that a source stuck in
/// a read (a stalled decoder, a camera that hangs) never keeps `serve` from stopping: the
/// loop waits for the next set with a timeout and looks at its stop flag in between. A
/// thread stuck for good is left behind when `serve` ends.
struct Feed {
    sets: mpsc::Receiver<Result<Option<FrameSet>, crate::source::SourceError>>,
}

enum Next {
    Set(Result<Option<FrameSet>, crate::source::SourceError>),
    /// Nothing within the wait.
    Waiting,
    /// The source has ended (or its thread is gone).
    Ended,
}

impl Feed {
    fn start(mut source: Box<dyn FrameSource>) -> Feed {
        let (tx, sets) = mpsc::sync_channel(1);
        std::thread::Builder::new()
            .name("source".into())
            .spawn(move || {
                loop {
                    let next = source.next_set();
                    // Too few cameras passes; the end or any other error ends the feed.
                    let last = match &next {
                        Ok(Some(_)) | Err(crate::source::SourceError::TooFewCameras { .. }) => {
                            false
                        }
                        Ok(None) | Err(_) => true,
                    };
                    if tx.send(next).is_err() || last {
                        return;
                    }
                }
            })
            .ok();
        Feed { sets }
    }

    fn next(&self, wait: Duration) -> Next {
        match self.sets.recv_timeout(wait) {
            Ok(set) => Next::Set(set),
            Err(mpsc::RecvTimeoutError::Timeout) => Next::Waiting,
            Err(mpsc::RecvTimeoutError::Disconnected) => Next::Ended,
        }
    }
}

/// The ground truth at `path` and the scene's length (its frame sets per pass: the input's
/// own count where it says, else one past the truth's last frame).
fn live_score(path: &Path, config: &ServeConfig, rig: &Rig) -> Result<LiveScore, ServeError> {
    let truth = crate::eval::TrackTable::read(path)
        .map_err(|e| ServeError::Setup(format!("ground truth: {e}")))?;
    let from_truth = truth.frames.keys().next_back().map_or(1, |f| f + 1);
    let frames = if config.cameras.is_empty() {
        crate::source::open(&config.input, rig)
            .ok()
            .and_then(|s| s.len_hint())
            .unwrap_or(from_truth)
    } else {
        from_truth
    };
    Ok(LiveScore::new(truth, frames))
}

/// The latest segmentation of every camera, for the GUI's mask layer (`None` where the
/// camera was lost or the labels stayed on the GPU).
fn foreground_masks(tracker: &Tracker) -> Vec<Option<Arc<ForegroundMask>>> {
    let mut masks: Vec<Option<Arc<ForegroundMask>>> = tracker
        .segmentations()
        .iter()
        .map(|s| {
            s.as_ref().map(|s| {
                Arc::new(ForegroundMask {
                    width_px: s.width_px,
                    height_px: s.height_px,
                    labels: s.labels.clone(),
                })
            })
        })
        .collect();
    masks.resize(tracker.rig().cameras().len(), None);
    masks
}
