//! Camera nodes: the per-camera half of the pipeline on other machines, over Zenoh.
//!
//! A node (`cuetrack node`) captures its cameras, runs the per-camera half of a tracker
//! step on them ([`crate::track::Tracker::front`]: light, segmentation, the cues' feature
//! images, the rating's thumb) and publishes one [`CameraFeed`] per camera and frame on
//! [`camera_key`]. The tracker (`cuetrack serve --nodes`) subscribes to every camera of
//! its rig, assembles frame sets by capture time ([`assemble`]) and steps on them; it
//! publishes the tracked targets on [`targets_key`] as JSON, the snapshot the robot link
//! serves. Key expressions:
//!
//! - `cuetrack/<site>/cameras/<camera>`: a camera's feeds (postcard + LZ4, see [`crate::track::feed`]);
//! - `cuetrack/<site>/targets`: the targets of every frame set, as the robot link's
//!   `targets` reply (JSON, safety state included).
//!
//! Zenoh runs in peer mode over TCP with multicast scouting off: the tracker listens on its
//! endpoint and the nodes connect to it. Feeds are published reliably and with
//! congestion control `Block`: a slow tracker slows its nodes rather than losing frames.
//!
//! The camera side is [`camera`] ([`run_node`]), the tracker's side [`tracker`]
//! ([`NodeSource`], [`TargetsPublisher`]); what they share (keys, the session) is here.

pub mod assemble;
pub mod camera;
pub mod join;
pub mod key;
pub mod refused;
pub mod tracker;

use zenoh::Wait;

pub use crate::track::feed::{CameraFeed, FEED_VERSION, FeedError};
pub use assemble::{Assembler, AssemblyParams, Pushed};
pub use camera::{NodeOptions, NodeSummary, node_cameras, node_rig, part_of, run_node};
pub use key::NodeKey;
pub use tracker::{NodeSource, TargetsPublisher};

use crate::source::SourceError;

/// The site a key expression names when none is given.
pub const DEFAULT_SITE: &str = "default";

#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("the rig has no camera \"{name}\" (it has {})", .names.join(", "))]
    NoCamera { name: String, names: Vec<String> },
    #[error("{what} \"{name}\" cannot be part of a key expression (empty, or has / * $ ? #)")]
    KeyChunk { what: String, name: String },
    #[error("zenoh config {key} = {value}: {message}")]
    ZenohConfig {
        key: String,
        value: String,
        message: String,
    },
    #[error("the tracker refused this node: {0}")]
    Refused(String),
    #[error(transparent)]
    Key(#[from] crate::files::FileError),
    #[error(transparent)]
    Scene(#[from] crate::scene::SceneError),
    #[error(transparent)]
    Source(#[from] SourceError),
}

pub(super) fn zenoh_error(e: impl std::fmt::Display) -> NodeError {
    NodeError::Zenoh(e.to_string())
}

/// Site and camera names become chunks of key expressions: no `/`, `*`, `$`, `?` or `#`.
pub fn check_chunk(what: &str, name: &str) -> Result<(), NodeError> {
    if name.is_empty() || name.contains(['/', '*', '$', '?', '#']) {
        return Err(NodeError::KeyChunk {
            what: what.into(),
            name: name.into(),
        });
    }
    Ok(())
}

pub fn camera_key(site: &str, camera: &str) -> String {
    format!("cuetrack/{site}/cameras/{camera}")
}

pub fn targets_key(site: &str) -> String {
    format!("cuetrack/{site}/targets")
}

/// How a session authenticates ([`key`]).
#[derive(Debug, Clone, Copy)]
pub enum Auth<'a> {
    /// The tracker's listener: every connection must present this key.
    Listener(&'a NodeKey),
    /// A node (or any client) presenting this key.
    Client(&'a NodeKey),
    /// Presenting none: a tracker refuses it.
    None,
}

/// A Zenoh session in peer mode without multicast scouting, listening on `listen` and
/// connecting to `connect` (endpoints such as `tcp/127.0.0.1:7447`), authenticated by
/// `auth`.
pub fn open_session(
    listen: &[String],
    connect: &[String],
    auth: Auth<'_>,
) -> Result<zenoh::Session, NodeError> {
    let mut config = zenoh::Config::default();
    let json = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    let text = |s: &str| serde_json::to_string(s).unwrap_or_default();
    let mut settings = vec![
        ("mode", "\"peer\"".to_string()),
        ("scouting/multicast/enabled", "false".to_string()),
        ("listen/endpoints", json(listen)),
        ("connect/endpoints", json(connect)),
    ];
    match auth {
        Auth::Listener(key) => settings.push((
            "transport/auth/usrpwd/dictionary_file",
            text(&key.file.display().to_string()),
        )),
        Auth::Client(key) => {
            settings.push(("transport/auth/usrpwd/user", text(key::KEY_USER)));
            settings.push(("transport/auth/usrpwd/password", text(key.secret())));
        }
        Auth::None => {}
    }
    for (key, value) in settings {
        config
            .insert_json5(key, &value)
            .map_err(|e| NodeError::ZenohConfig {
                key: key.into(),
                value: value.clone(),
                message: e.to_string(),
            })?;
    }
    zenoh::open(config).wait().map_err(zenoh_error)
}

pub(super) fn unix_now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}
