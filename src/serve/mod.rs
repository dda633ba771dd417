//! `cuetrack serve`: the tracker as a running system. A source (live cameras, camera
//! nodes, or the replay of an offline input at its real frame rate) feeds the tracker;
//! every frame set is published to the robot link, whose safety stop watches it, and to the
//! web GUI; tracks are written as they come. Runs until the source ends (a replay that does
//! not loop), the frame limit is reached or the stop flag is raised (Ctrl-C or SIGTERM in
//! the binary), then flushes its outputs.
//!
//! The GUI's controls act here, between frame sets: Stop pauses the tracker (no frame set
//! is taken, so the link's watchdog asserts the safety stop), Start resumes it, Train and
//! Revert swap the background model ([`background`]). With `ground_truth`, every frame set
//! is scored against it for the GUI ([`crate::gui::truth`]).
//!
//! With `restart_each_pass`, a looping replay starts the tracker afresh each time the
//! input starts over (with the background model it began the pass with): a synthetic
//! scene's people jump back to where they started, which nobody does in a real room, and
//! the targets of the last pass would linger as false positives. Each pass then tracks as
//! a single run of the input does.
//!
//! - [`config`]: the config file;
//! - [`input`]: choosing and opening the source, read on a thread of its own;
//! - [`sinks`]: the outputs of every step;
//! - [`background`]: the background swap.

pub mod background;
pub mod config;
pub mod input;
pub mod sinks;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

pub use config::{InvalidServeConfig, NodesConfig, RobotConfig, ServeConfig, random_token};
pub use sinks::snapshot;

use crate::background::BackgroundModel;
use crate::gui::Controls;
use crate::gui::retrain::BackgroundState;
use crate::scene::ScenePaths;
use crate::source::{FrameSource, SourceError};
use crate::track::Tracker;
use background::BackgroundSwap;
use input::{FEED_POLL, Feed, Next};
use sinks::Sinks;

#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error(transparent)]
    File(#[from] crate::files::FileError),
    #[error("{path}: {source}")]
    Parse {
        path: PathBuf,
        source: Box<toml::de::Error>,
    },
    #[error("{path}: {source}")]
    Invalid {
        path: PathBuf,
        source: Box<config::InvalidServeConfig>,
    },
    #[error("{path}: {message}")]
    Config { path: PathBuf, message: String },
    #[error("serve: {0}")]
    Scene(#[from] crate::scene::SceneError),
    #[error("serve: nodes: {0}")]
    Nodes(crate::node::NodeError),
    #[error("serve: --record: {0}")]
    Record(crate::output::OutputError),
    #[error("serve: writing the tracks: {0}")]
    Tracks(crate::output::OutputError),
    #[error("serve: ground truth: {0}")]
    Truth(crate::eval::EvalError),
    #[error("serve: {0}")]
    Restart(&'static str),
    #[error(transparent)]
    Source(#[from] SourceError),
    #[error(transparent)]
    Link(#[from] crate::link::LinkError),
    #[error(transparent)]
    Backend(#[from] crate::track::BackendError),
    #[error(transparent)]
    Gui(#[from] crate::gui::GuiError),
    #[error("serve: {0}")]
    Descriptors(#[from] crate::limits::DescriptorShortage),
}

impl From<crate::node::NodeError> for ServeError {
    fn from(e: crate::node::NodeError) -> Self {
        ServeError::Nodes(e)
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

/// `config` with its connection caps fitted to the process's descriptor limit (raised to
/// the hard limit first), so that clients can never take the descriptors that cameras,
/// files and the recording need.
fn fit_descriptors(config: &ServeConfig, cameras: usize) -> Result<ServeConfig, ServeError> {
    let (limit, raised_from) = crate::limits::raise_descriptor_limit();
    if let Some(soft) = raised_from {
        tracing::debug!("descriptor limit raised from {soft} to {limit}");
    }
    let limits = config.limits.fit_descriptors(cameras, limit)?;
    if limits != config.limits {
        tracing::warn!(
            "the descriptor limit ({limit}) holds {} robot link and {} GUI connections, not \
             the {} and {} configured (raise it to {} for those)",
            limits.link_connections,
            limits.gui_connections,
            config.limits.link_connections,
            config.limits.gui_connections,
            config.limits.descriptors_needed(cameras)
        );
    }
    Ok(ServeConfig {
        limits,
        ..config.clone()
    })
}

/// Runs until the source ends, `config.frames` frame sets are done, or `stop` is raised.
/// `on_ready` is called once the link and the GUI listen, before the first frame set.
/// `source` replaces the one the config names.
pub fn run(
    config: &ServeConfig,
    source: Option<Box<dyn FrameSource>>,
    stop: Arc<AtomicBool>,
    on_ready: impl FnOnce(&Ready),
) -> Result<ServeSummary, ServeError> {
    crate::gui::check_bind("robot link", &config.link, config.allow_remote)?;
    crate::gui::check_bind("GUI", &config.gui, config.allow_remote)?;
    let paths = ScenePaths {
        input: config.input.clone(),
        rig: config.rig.clone(),
        background: config.background.clone(),
    };
    let rig = paths.load_rig()?;
    let config = &fit_descriptors(config, rig.cameras().len())?;
    let background = paths.load_background(&rig)?;
    // A looping replay of an input of known length starts over every `pass_len` sets.
    let pass_len = (source.is_none() && config.r#loop && config.restart_each_pass)
        .then(|| input::replay_length(config, &rig))
        .flatten();
    let (source, targets_out) = input::open(config, &rig, source)?;
    // The tracker for the next pass is built on a thread of its own while this one runs:
    // building one takes longer than the link's watchdog allows between frame sets. Its
    // parallel parts run in a pool of one thread, not in the pool the tracking uses, whose
    // frame sets would wait behind them.
    let next_tracker = |background: BackgroundModel| {
        let (rig, tracker, seed, backend) = (
            rig.clone(),
            config.tracker.clone(),
            config.seed,
            config.backend,
        );
        std::thread::spawn(move || {
            let build = || Tracker::with_backend(rig, background, tracker, seed, backend);
            match rayon::ThreadPoolBuilder::new().num_threads(1).build() {
                Ok(pool) => pool.install(build),
                Err(_) => build(),
            }
        })
    };
    let mut spare = pass_len.map(|_| next_tracker(background.clone()));
    let mut tracker = Tracker::with_backend(
        rig.clone(),
        background,
        config.tracker.clone(),
        config.seed,
        config.backend,
    )?;
    let controls = Arc::new(Controls::default());
    controls.set_background(BackgroundState::initial(tracker.background()));
    let mut sinks = Sinks::open(config, &tracker, targets_out, controls.clone())?;
    let ready = sinks.ready();
    on_ready(&ready);
    let mut summary = ServeSummary {
        frame_sets: 0,
        link: Some(ready.link),
        gui: Some(ready.gui),
    };
    let mut swap = BackgroundSwap::new(config.nodes.is_some());
    let mut noticed = false;
    let clock = Instant::now();
    let feed = Feed::start(source);
    while !stop.load(Ordering::Relaxed) && config.frames.is_none_or(|n| summary.frame_sets < n) {
        if swap.revert_if_asked(&mut tracker, &controls) && spare.is_some() {
            spare = Some(next_tracker(tracker.background().clone()));
        }
        if !controls.running() {
            std::thread::sleep(Duration::from_millis(20));
            continue;
        }
        swap.start_if_asked(&controls, &rig);
        let set = match feed.next(FEED_POLL) {
            Next::Waiting => continue,
            Next::Set(Ok(Some(set))) => set,
            Next::Set(Ok(None)) | Next::Ended => break,
            // Too few cameras: the link's watchdog asserts the stop; keep trying.
            // Logged once per spell (the GUI shows the latest reason throughout).
            Next::Set(Err(e @ SourceError::TooFewCameras { .. })) => {
                if !noticed {
                    tracing::warn!("{e}");
                }
                sinks.set_notice(Some(e.to_string()));
                noticed = true;
                continue;
            }
            Next::Set(Err(e)) => return Err(e.into()),
        };
        if std::mem::take(&mut noticed) {
            tracing::info!("frame set {}: enough cameras again", set.index());
            sinks.set_notice(None);
        }
        if let Some(n) = pass_len
            && set.index() > 0
            && set.index().is_multiple_of(n)
        {
            tracing::info!(
                "frame set {}: the input starts over, and the tracker with it",
                set.index()
            );
            if let Some(next) = spare.take() {
                tracker = next.join().map_err(|_| {
                    ServeError::Restart("building the next pass's tracker panicked")
                })??;
            }
            spare = Some(next_tracker(tracker.background().clone()));
            sinks.restarted(set.index());
        }
        if let Some(outcome) = swap.take(&set, &mut tracker, &controls) {
            if matches!(outcome, crate::gui::Training::Done { .. }) {
                sinks.retrained(set.index());
                if spare.is_some() {
                    spare = Some(next_tracker(tracker.background().clone()));
                }
            }
            controls.set_training(outcome);
        }
        let report = tracker.step(&set);
        sinks.publish(&tracker, set, &report, clock.elapsed().as_secs_f64())?;
        summary.frame_sets += 1;
    }
    sinks.shutdown();
    Ok(summary)
}
