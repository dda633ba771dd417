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
//! Zenoh runs in peer mode over QUIC (TLS 1.3 inside, on UDP) with mutual authentication
//! by the node key ([`key`]) and multicast scouting off: the tracker listens on its endpoint and the nodes
//! connect to it. Feeds are published reliably and with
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
    #[error(
        "Zenoh endpoint {0}: node traffic runs over QUIC (UDP, TLS 1.3 inside); give quic/HOST:PORT (tcp/ and tls/ are taken as quic/)"
    )]
    Endpoint(String),
    #[error("the node key's TLS identity: {0}")]
    Tls(String),
    #[error(
        "the tracker at {0} took this node without proving that it holds the node key: \
         no feed was sent to it"
    )]
    Unproven(String),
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
    /// The tracker's listener: every connection must show this key's certificate.
    Listener(&'a NodeKey),
    /// A node (or any client) showing this key's certificate.
    Client(&'a NodeKey),
    /// Showing none: a tracker refuses it.
    None,
}

/// The QUIC endpoint of `endpoint`: node traffic runs over Zenoh's QUIC link, with TLS
/// 1.3 and the node key inside, so `tcp/ADDRESS` and `tls/ADDRESS` are taken as
/// `quic/ADDRESS` (the same port number, on UDP; [`open_session`] says so once); other
/// protocols are refused. Zenoh's own `tls/` link is never used: it reads and writes one
/// rustls connection from two tasks at once, which corrupts memory under a two-way load
/// (eclipse-zenoh/zenoh#2557).
pub fn node_endpoint(endpoint: &str) -> Result<String, NodeError> {
    match endpoint.split_once('/') {
        Some(("quic" | "tcp" | "tls", address)) if !address.is_empty() => {
            Ok(format!("quic/{address}"))
        }
        _ => Err(NodeError::Endpoint(endpoint.to_string())),
    }
}

/// A Zenoh session in peer mode without multicast scouting, listening on `listen` and
/// connecting to `connect` (endpoints such as `quic/127.0.0.1:7447`: [`node_endpoint`]),
/// authenticated by `auth` through mutual TLS ([`key`]).
pub fn open_session(
    listen: &[String],
    connect: &[String],
    auth: Auth<'_>,
) -> Result<zenoh::Session, NodeError> {
    use base64::Engine;
    let mut config = zenoh::Config::default();
    let json = |v: &[String]| -> Result<String, NodeError> {
        let v = v
            .iter()
            .map(|e| {
                let quic = node_endpoint(e)?;
                if &quic != e {
                    tracing::info!(
                        "Zenoh endpoint {e} is taken as {quic}: node traffic runs over QUIC, on UDP"
                    );
                }
                Ok(quic)
            })
            .collect::<Result<Vec<_>, NodeError>>()?;
        Ok(serde_json::to_string(&v).unwrap_or_else(|_| "[]".into()))
    };
    let pem = |s: &str| {
        format!(
            "\"{}\"",
            base64::engine::general_purpose::STANDARD.encode(s)
        )
    };
    // (key, value, whether the value is a secret that an error must not show)
    let mut settings = vec![
        ("mode", "\"peer\"".to_string(), false),
        ("scouting/multicast/enabled", "false".to_string(), false),
        // Peers connect only where they are told to, and only over QUIC: no peer that
        // another announces, and never plain TCP.
        ("scouting/gossip/enabled", "false".to_string(), false),
        ("transport/link/protocols", "[\"quic\"]".to_string(), false),
        ("listen/endpoints", json(listen)?, false),
        ("connect/endpoints", json(connect)?, false),
        // Nodes reach the tracker by address; the certificate, not the name, is its proof.
        (
            "transport/link/tls/verify_name_on_connect",
            "false".to_string(),
            false,
        ),
    ];
    // The key, and where its private key and certificate go for this end.
    let identity = match auth {
        Auth::Listener(key) => Some((
            key,
            "transport/link/tls/listen_private_key_base64",
            "transport/link/tls/listen_certificate_base64",
        )),
        Auth::Client(key) => Some((
            key,
            "transport/link/tls/connect_private_key_base64",
            "transport/link/tls/connect_certificate_base64",
        )),
        Auth::None => None,
    };
    if let Some((key, private_key, certificate)) = identity {
        let tls = key.tls().map_err(NodeError::Tls)?;
        settings.extend([
            ("transport/link/tls/enable_mtls", "true".to_string(), false),
            (
                "transport/link/tls/root_ca_certificate_base64",
                pem(&tls.certificate),
                false,
            ),
            (private_key, pem(&tls.private_key), true),
            (certificate, pem(&tls.certificate), false),
            ("access_control", access_control(&tls.common_name), false),
        ]);
    }
    for (key, value, secret) in settings {
        config
            .insert_json5(key, &value)
            .map_err(|e| NodeError::ZenohConfig {
                key: key.into(),
                value: if secret {
                    "(secret)".into()
                } else {
                    value.clone()
                },
                message: e.to_string(),
            })?;
    }
    zenoh::open(config).wait().map_err(zenoh_error)
}

/// Zenoh's access control for a session of the node key whose certificate is named
/// `common_name`: nothing goes to or comes from a peer whose certificate has another name.
/// Zenoh's QUIC client also trusts the public web authorities; a listener with a publicly
/// issued certificate would pass its check, but no such certificate has this name.
fn access_control(common_name: &str) -> String {
    serde_json::json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": [{
            "id": "everything",
            "messages": [
                "put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
                "liveliness_token", "declare_liveliness_subscriber", "liveliness_query",
            ],
            "flows": ["egress", "ingress"],
            "permission": "allow",
            "key_exprs": ["**"],
        }],
        "subjects": [{ "id": "the-node-key", "cert_common_names": [common_name] }],
        "policies": [{ "rules": ["everything"], "subjects": ["the-node-key"] }],
    })
    .to_string()
}

/// `bytes` in lowercase hex.
pub(crate) fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

pub(super) fn unix_now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}
