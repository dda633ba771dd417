//! How a node joins the tracker: before any feed, it asks on [`join_key`] to hold its
//! cameras, saying which rig and which per-camera settings it runs with. The tracker
//! takes it only where both are its own and no other live node holds one of the cameras;
//! either way both sides say why. A tracker that takes a node proves it holds the node key
//! ([`crate::node::NodeKey::welcome_proof`] of the node's fresh ID), and the node sends
//! no feed to one that cannot. Each feed then carries its node's ID, and the tracker
//! takes a camera's feeds only from the node that holds the camera.

use serde::{Deserialize, Serialize};

use crate::rig::Rig;
use crate::track::TrackerConfig;

/// The version of [`Hello`]: a node and a tracker of other versions do not join.
pub const JOIN_VERSION: u16 = 2;

/// Bytes of a node ID.
pub const NODE_ID_BYTES: usize = 16;

/// What a node asks with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hello {
    pub version: u16,
    /// The node's ID, fresh at each start: hex, [`NODE_ID_BYTES`] of it.
    pub node: String,
    /// The cameras it publishes.
    pub cameras: Vec<String>,
    /// The whole rig it was given, as a rig file writes it.
    pub rig: String,
    /// The settings its half of each step runs with ([`front_settings`]).
    pub front: String,
}

/// The tracker's answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Welcome {
    /// Taken; `proof` is the node key's [`crate::node::NodeKey::welcome_proof`] of the
    /// node's ID.
    Accepted {
        proof: String,
    },
    Refused(String),
}

pub fn join_key(site: &str) -> String {
    format!("cuetrack/{site}/join")
}

/// A fresh node ID.
pub fn new_node_id() -> String {
    super::hex(&rand::random::<[u8; NODE_ID_BYTES / 2]>())
}

/// The settings a node's half of a step reads, as TOML: the segmentation, the
/// background's upkeep and the cues. A node whose settings differ would send feeds the
/// tracker did not compute.
pub fn front_settings(config: &TrackerConfig) -> String {
    #[derive(Serialize)]
    struct Front<'a> {
        segment: &'a crate::segment::SegmentParams,
        background: &'a crate::segment::UpkeepParams,
        cue: &'a crate::cue::CueConfig,
    }
    toml::to_string(&Front {
        segment: &config.segment,
        background: &config.background,
        cue: &config.cue,
    })
    .unwrap_or_default()
}

/// The first line where `theirs` and `ours` differ, with the table it is in, for the
/// message of a refusal.
fn first_difference(theirs: &str, ours: &str) -> String {
    let mut ours_lines = ours.lines();
    let mut table = String::new();
    for line in theirs.lines() {
        let o = ours_lines.next();
        if o == Some(line) {
            if line.starts_with('[') {
                table = format!("{line} ");
            }
            continue;
        }
        return format!(
            "{table}the node's {line:?}, the tracker's {}",
            o.map_or("none".to_string(), |o| format!("{o:?}"))
        );
    }
    match ours_lines.next() {
        Some(o) => format!("{table}the tracker's {o:?}, the node's none"),
        None => "none".into(),
    }
}

/// Whether the tracker of `rig` with `front` (its [`front_settings`]) takes `hello`;
/// `held` says which node holds each camera and whether it is alive. `Ok` gives the
/// cameras' places in the rig.
pub fn judge(
    hello: &Hello,
    rig: &Rig,
    front: &str,
    held: impl Fn(usize) -> Option<String>,
) -> Result<Vec<usize>, String> {
    if hello.version != JOIN_VERSION {
        return Err(format!(
            "join version {}, the tracker's is {JOIN_VERSION}",
            hello.version
        ));
    }
    let ours = crate::rig::rig_to_toml(rig);
    if hello.rig != ours {
        return Err(format!(
            "its rig is not the tracker's ({})",
            first_difference(&hello.rig, &ours)
        ));
    }
    if hello.front != front {
        return Err(format!(
            "its segmentation, background or cue settings are not the tracker's ({})",
            first_difference(&hello.front, front)
        ));
    }
    if hello.cameras.is_empty() {
        return Err("it names no camera".into());
    }
    let mut at = Vec::new();
    for name in &hello.cameras {
        let Some(c) = rig.cameras().iter().position(|c| c.name() == name) else {
            return Err(format!("the rig has no camera \"{name}\""));
        };
        if at.contains(&c) {
            return Err(format!("it names camera \"{name}\" twice"));
        }
        if let Some(holder) = held(c) {
            return Err(format!("camera \"{name}\" is held by node {holder}"));
        }
        at.push(c);
    }
    Ok(at)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig() -> Rig {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calibration/ceiling4.toml");
        Rig::load(&path).unwrap()
    }

    fn hello(rig: &Rig, config: &TrackerConfig, cameras: &[&str]) -> Hello {
        Hello {
            version: JOIN_VERSION,
            node: new_node_id(),
            cameras: cameras.iter().map(|c| c.to_string()).collect(),
            rig: crate::rig::rig_to_toml(rig),
            front: front_settings(config),
        }
    }

    #[test]
    fn a_node_joins_only_with_the_trackers_rig_settings_and_free_cameras() {
        let rig = rig();
        let config = TrackerConfig::default();
        let front = front_settings(&config);
        let name = rig.cameras()[1].name().to_string();
        let free = |_| None;
        let ok = judge(&hello(&rig, &config, &[&name]), &rig, &front, free);
        assert_eq!(ok, Ok(vec![1]));
        // Another node holds the camera.
        let e = judge(&hello(&rig, &config, &[&name]), &rig, &front, |c| {
            (c == 1).then(|| "ab12".to_string())
        })
        .unwrap_err();
        assert!(e.contains("held by node ab12"), "{e}");
        // Other settings: a threshold, the cue list.
        let mut other = config.clone();
        other.segment.sigmas = 6.0;
        let e = judge(&hello(&rig, &other, &[&name]), &rig, &front, free).unwrap_err();
        assert!(e.contains("sigmas = 6"), "{e}");
        let mut other = config.clone();
        other.cue.enabled.push(crate::cue::CueName::Motion);
        let e = judge(&hello(&rig, &other, &[&name]), &rig, &front, free).unwrap_err();
        assert!(e.contains("enabled"), "{e}");
        // Another rig, a camera it does not have.
        let mut moved = hello(&rig, &config, &[&name]);
        moved.rig = moved
            .rig
            .replacen("translation_m = [", "translation_m = [0.5, ", 1);
        assert!(
            judge(&moved, &rig, &front, free)
                .unwrap_err()
                .contains("rig")
        );
        let e = judge(&hello(&rig, &config, &["nowhere"]), &rig, &front, free).unwrap_err();
        assert!(e.contains("no camera \"nowhere\""), "{e}");
    }
}
