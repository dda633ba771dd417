//! `serve`'s config file (TOML; `fixtures/serve.toml` is an example with every field):
//! the rig, the input, the background, the link's and the GUI's addresses and control
//! token, the robot's position and safety radius, the camera nodes, and the tracker's
//! parameters. The command line overrides it.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::ServeError;
use crate::files::FileError;
use crate::link::safety::{DEFAULT_RADIUS_M, DEFAULT_WATCHDOG_S};
use crate::params::InvalidParameter;
use crate::track::{Backend, TrackerConfig};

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
    /// With `loop`: start the tracker afresh (with the background model it began the pass
    /// with) each time the input starts over, so that each pass tracks as one run of the
    /// input does. The demo does, since its people jump back to where they started; off,
    /// the targets of the last pass linger as false positives for a moment.
    #[serde(default)]
    pub restart_each_pass: bool,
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
    /// The Zenoh endpoint the tracker listens on, e.g. `quic/0.0.0.0:7447` (QUIC, with TLS 1.3
    /// and the node key inside).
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
    /// The node key's file: every node must present the key (`cuetrack node
    /// --node-key-file`). Made (mode 0600) where it does not exist; default
    /// `$XDG_STATE_HOME/cuetrack/node.key` (`~/.local/state/cuetrack/node.key`).
    #[serde(default)]
    pub key_file: Option<PathBuf>,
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
            key_file: None,
        }
    }

    /// The node key: `key_file`'s, or the default file's, made now where it does not
    /// exist (and said so).
    pub fn node_key(&self) -> Result<crate::node::NodeKey, crate::files::FileError> {
        let file = self
            .key_file
            .clone()
            .unwrap_or_else(crate::node::key::default_key_file);
        let (key, made) = crate::node::NodeKey::load_or_create(&file)?;
        if made {
            tracing::info!("made a new node key in {}", file.display());
        }
        tracing::info!(
            "node key: {} (each node needs it: cuetrack node --node-key-file {})",
            file.display(),
            file.display()
        );
        Ok(key)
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

/// A serve config that cannot run: a setting out of range, or settings that do not go
/// together.
#[derive(Debug, thiserror::Error)]
pub enum InvalidServeConfig {
    #[error("{0}")]
    Setting(String),
    #[error("{0}")]
    Limits(InvalidParameter),
    #[error("{0}")]
    Tracker(InvalidParameter),
    #[error(transparent)]
    Models(#[from] crate::rating::ModelError),
    #[error(transparent)]
    Site(#[from] crate::node::NodeError),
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
            restart_each_pass: false,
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

impl ServeConfig {
    /// Reads a config file; relative paths in it become relative to its folder.
    pub fn load(path: &Path) -> Result<ServeConfig, ServeError> {
        let text = std::fs::read_to_string(path).map_err(FileError::read(path))?;
        let mut config: ServeConfig =
            toml::from_str(&text).map_err(|source| ServeError::Parse {
                path: path.to_owned(),
                source: Box::new(source),
            })?;
        let base = path.parent().unwrap_or(Path::new("."));
        for p in [&mut config.rig, &mut config.input, &mut config.background] {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
        let key_file = config.nodes.as_mut().and_then(|n| n.key_file.as_mut());
        for p in [
            &mut config.out,
            &mut config.token_file,
            &mut config.record,
            &mut config.ground_truth,
        ]
        .into_iter()
        .flatten()
        .chain(key_file)
        {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
        config.validate().map_err(|source| ServeError::Invalid {
            path: path.to_owned(),
            source: Box::new(source),
        })?;
        Ok(config)
    }

    /// Every setting in range, and the settings consistent with each other.
    pub fn validate(&self) -> Result<(), InvalidServeConfig> {
        let r = &self.robot;
        if !(r.radius_m.is_finite() && r.radius_m > 0.0) {
            return Err(InvalidServeConfig::Setting(format!(
                "robot.radius_m {}: must be positive",
                r.radius_m
            )));
        }
        if !(r.watchdog_ms.is_finite() && r.watchdog_ms > 0.0) {
            return Err(InvalidServeConfig::Setting(format!(
                "robot.watchdog_ms {}: must be positive",
                r.watchdog_ms
            )));
        }
        if !r.position_m.iter().all(|x| x.is_finite()) {
            return Err(InvalidServeConfig::Setting(
                "robot.position_m: must be finite".into(),
            ));
        }
        if self.token.as_deref().is_some_and(|t| t.trim().is_empty()) {
            return Err(InvalidServeConfig::Setting(
                "token: empty, which would let anyone control the tracker; leave it out for a \
                 random one"
                    .into(),
            ));
        }
        if self.token.is_some() && self.token_file.is_some() {
            return Err(InvalidServeConfig::Setting(
                "token and token_file: give one of them".into(),
            ));
        }
        if let Some(nodes) = &self.nodes {
            self.validate_nodes(nodes)?;
        }
        self.limits.validate().map_err(InvalidServeConfig::Limits)?;
        self.tracker
            .validate()
            .map_err(InvalidServeConfig::Tracker)?;
        crate::track::check_models(&self.tracker)?;
        Ok(())
    }

    fn validate_nodes(&self, nodes: &NodesConfig) -> Result<(), InvalidServeConfig> {
        for (key, v) in [
            ("tolerance_ms", nodes.tolerance_ms),
            ("silent_ms", nodes.silent_ms),
            ("startup_ms", nodes.startup_ms),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(InvalidServeConfig::Setting(format!(
                    "nodes.{key} {v}: must be positive"
                )));
            }
        }
        crate::node::check_chunk("nodes.site", &nodes.site)?;
        let address = nodes.listen.split_once('/').map(|(_, rest)| {
            // Zenoh endpoints may carry `?metadata` and `#config` after the address.
            rest.split(['?', '#']).next().unwrap_or(rest)
        });
        match address {
            None => {
                return Err(InvalidServeConfig::Setting(format!(
                    "nodes.listen {}: a Zenoh endpoint, PROTOCOL/ADDRESS (quic/127.0.0.1:7447)",
                    nodes.listen
                )));
            }
            Some(address) if !self.allow_remote && !crate::gui::is_loopback(address) => {
                return Err(InvalidServeConfig::Setting(format!(
                    "nodes.listen {}: reachable from other machines, and the camera feeds and the \
                     targets with it; pass --allow-remote (allow_remote = true) to listen there \
                     anyway",
                    nodes.listen
                )));
            }
            Some(_) => {}
        }
        if let Err(e) = crate::node::node_endpoint(&nodes.listen) {
            return Err(InvalidServeConfig::Setting(format!("nodes.listen: {e}")));
        }
        if !self.cameras.is_empty() {
            return Err(InvalidServeConfig::Setting(
                "nodes and cameras: the cameras are the nodes'; give one of them".into(),
            ));
        }
        if self.record.is_some() {
            return Err(InvalidServeConfig::Setting(
                "nodes and record: a recording keeps frames, which nodes do not send".into(),
            ));
        }
        if self.backend != Backend::Cpu {
            return Err(InvalidServeConfig::Setting(
                "nodes: the tracker runs on the CPU with camera nodes (the GPU path takes images)"
                    .into(),
            ));
        }
        if self
            .tracker
            .cue
            .enabled
            .contains(&crate::cue::CueName::Flow)
        {
            return Err(InvalidServeConfig::Setting(
                "nodes: the flow cue needs the frames, which nodes do not send".into(),
            ));
        }
        Ok(())
    }

    /// The control token: `token`, or the first line of `token_file`; `None` when neither
    /// is given (a random one is made).
    pub fn control_token(&self) -> Result<Option<String>, ServeError> {
        let Some(path) = &self.token_file else {
            return Ok(self.token.clone());
        };
        let text = std::fs::read_to_string(path).map_err(FileError::read(&path))?;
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

/// A token for `reset` when the config has none: not guessable from outside the machine.
pub fn random_token() -> String {
    use rand::Rng;
    let mut rng = rand::rng();
    (0..24)
        .map(|_| char::from(b"abcdefghijkmnpqrstuvwxyz23456789"[rng.random_range(0..32)]))
        .collect()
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
            assert!(e.to_string().contains("token"), "{e}");
        }
        config.token = Some("secret".into());
        assert!(config.validate().is_ok());
    }

    #[test]
    fn nodes_listening_beyond_this_machine_need_allow_remote() {
        let mut config = ServeConfig::new("rig.toml".into(), "in".into(), "bg".into());
        for (listen, remote) in [
            ("quic/127.0.0.1:7447", false),
            ("quic/[::1]:7447", false),
            ("quic/0.0.0.0:7447", true),
            ("quic/[::]:7447#iface=eth0", true),
        ] {
            config.nodes = Some(NodesConfig::new(listen.into()));
            config.allow_remote = false;
            match config.validate() {
                Ok(()) => assert!(!remote, "{listen} was allowed"),
                Err(e) => {
                    assert!(remote, "{listen}: {e}");
                    assert!(e.to_string().contains("--allow-remote"), "{e}");
                }
            }
            config.allow_remote = true;
            assert!(config.validate().is_ok(), "{listen} with allow_remote");
        }
        config.nodes = Some(NodesConfig::new("7447".into()));
        assert!(
            config
                .validate()
                .unwrap_err()
                .to_string()
                .contains("PROTOCOL/ADDRESS")
        );
        // Node traffic is QUIC: tcp/ and tls/ are taken as quic/, and the rest refused.
        for taken in ["tcp/127.0.0.1:7447", "tls/127.0.0.1:7447"] {
            config.nodes = Some(NodesConfig::new(taken.into()));
            assert!(config.validate().is_ok());
        }
        config.nodes = Some(NodesConfig::new("udp/127.0.0.1:7447".into()));
        let e = config.validate().unwrap_err().to_string();
        assert!(
            e.contains("udp/127.0.0.1:7447") && e.contains("quic/HOST:PORT"),
            "{e}"
        );
    }
}
