//! The robot link's wire format: newline-delimited JSON, one request per line, one reply
//! per request, plus events the server pushes (documented in docs/PROTOCOL.md).
//!
//! Units: metres and metres per second in the world frame (z up, floor at 0), seconds for
//! the capture timestamp, milliseconds for intervals.

use serde::{Deserialize, Serialize};

pub use crate::rating::{CueWeight, CueWeights};
pub use crate::track::{BackgroundState, CameraHealth, HealthState};

use std::collections::BTreeMap;

/// Which targets a connection is served: every one, or these IDs.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Selection {
    All(AllTag),
    Ids(Vec<u64>),
}

/// The literal string `"all"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AllTag {
    All,
}

impl Selection {
    pub fn all() -> Selection {
        Selection::All(AllTag::All)
    }

    pub fn contains(&self, id: u64) -> bool {
        match self {
            Selection::All(_) => true,
            Selection::Ids(ids) => ids.contains(&id),
        }
    }
}

/// A client's request. `seq`, when given, is echoed in the reply.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "request", rename_all = "snake_case", deny_unknown_fields)]
pub enum Request {
    /// The latest frame set's targets (`selected_only`: only the selected ones).
    Targets {
        #[serde(default)]
        seq: Option<u64>,
        #[serde(default)]
        selected_only: bool,
    },
    /// Which targets are selected for the robot (shared by every connection and the GUI);
    /// a change of the system, so it needs the control token.
    Select {
        #[serde(default)]
        seq: Option<u64>,
        ids: Selection,
        token: String,
    },
    /// Push a `targets` reply every `interval_ms` (0 stops).
    Subscribe {
        #[serde(default)]
        seq: Option<u64>,
        interval_ms: u64,
        #[serde(default)]
        selected_only: bool,
    },
    /// The safety state and its reason.
    Safety {
        #[serde(default)]
        seq: Option<u64>,
    },
    /// Clears a latched stop once the area is clear; needs the control token.
    Reset {
        #[serde(default)]
        seq: Option<u64>,
        token: String,
    },
    /// What the tracker watches: camera names, the tracking area, the robot.
    Scene {
        #[serde(default)]
        seq: Option<u64>,
    },
    /// Presents the control token: a full link closes connections that have not (oldest
    /// first) to make room for a newcomer, never one that has.
    Auth {
        #[serde(default)]
        seq: Option<u64>,
        token: String,
    },
}

/// The `scene` reply's content.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SceneInfo {
    /// The rig's cameras in rig order: the names `visible_cameras` and `cameras_lost` use.
    pub cameras: Vec<String>,
    /// The tracking area's corners on the floor, world metres, in order.
    pub area_m: Vec<[f64; 2]>,
    /// The robot's floor position, world metres, and the safety radius around it.
    pub robot_m: [f64; 2],
    pub radius_m: f64,
}

impl Request {
    pub fn seq(&self) -> Option<u64> {
        match self {
            Request::Targets { seq, .. }
            | Request::Select { seq, .. }
            | Request::Subscribe { seq, .. }
            | Request::Safety { seq }
            | Request::Scene { seq }
            | Request::Auth { seq, .. }
            | Request::Reset { seq, .. } => *seq,
        }
    }

    /// The control token it carries, if any.
    pub fn token(&self) -> Option<&str> {
        match self {
            Request::Select { token, .. }
            | Request::Reset { token, .. }
            | Request::Auth { token, .. } => Some(token),
            _ => None,
        }
    }
}

/// Shortest subscription interval served.
pub const MIN_INTERVAL_MS: u64 = 10;

/// Parses one request line (without its newline). The error says what was wrong, in words
/// a client's log can show.
pub fn parse_request(line: &str) -> Result<Request, String> {
    let request: Request = serde_json::from_str(line.trim()).map_err(|e| e.to_string())?;
    if let Request::Subscribe { interval_ms, .. } = &request
        && *interval_ms != 0
        && *interval_ms < MIN_INTERVAL_MS
    {
        return Err(format!(
            "interval_ms {interval_ms}: at least {MIN_INTERVAL_MS}, or 0 to stop"
        ));
    }
    Ok(request)
}

/// Serialises seconds rounded to the microsecond, so that a capture time of 104.72 s is
/// written `104.72`, not `104.72000000000001`.
pub fn microseconds<S: serde::Serializer>(seconds: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_f64((seconds * 1e6).round() / 1e6)
}

/// One target in a `targets` reply.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetState {
    pub id: u64,
    pub position_m: [f64; 3],
    pub velocity_m_s: [f64; 3],
    /// Names of the rig cameras where the target is visible (unoccluded), in rig order.
    pub visible_cameras: Vec<String>,
    pub selected: bool,
}

/// The safety state as replies and events carry it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SafetyState {
    /// True while the robot must stand still.
    pub stop: bool,
    /// The hazard that latched the stop (empty when clear); it may have gone since.
    pub reason: String,
    /// The stop holds until a `reset`, even if its cause has gone.
    pub latched: bool,
    /// The hazards present now (nearest target first), whether stopped or not.
    #[serde(default)]
    pub hazards: Vec<String>,
    /// What clearing the stop needs now, in words (empty when clear).
    #[serde(default)]
    pub reset_needs: String,
}

/// Everything the server sends: replies to requests and pushed events.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "reply", rename_all = "snake_case")]
pub enum Reply {
    Targets {
        #[serde(skip_serializing_if = "Option::is_none", default)]
        seq: Option<u64>,
        frame: u64,
        #[serde(serialize_with = "microseconds")]
        timestamp_s: f64,
        cameras_live: usize,
        /// Rig cameras that delivered no frame to this set (device gone, decode errors).
        #[serde(default)]
        cameras_lost: Vec<String>,
        /// Why, where the source said: "name: why" (stalled, a frame that did not
        /// decode, the wrong size, out-of-order timestamps, the device gone).
        #[serde(default)]
        camera_faults: Vec<String>,
        targets: Vec<TargetState>,
        safety: SafetyState,
        /// With adaptive fusion, per camera name and cue: the class of its latest rating
        /// and the weight it has now (0: dropped there); empty without.
        #[serde(default)]
        cues: CueWeights,
        /// Per camera name: how much of its background model was updated in this frame
        /// set and where its light was followed locally (`null`: no frame, or a camera
        /// node segments it).
        #[serde(default)]
        background: BTreeMap<String, Option<BackgroundState>>,
        /// Per camera name: its state (`ok`, `degraded`, `drifted`, `lost`), why, and the
        /// figures it was judged by.
        #[serde(default)]
        camera_health: BTreeMap<String, CameraHealth>,
    },
    Selected {
        #[serde(skip_serializing_if = "Option::is_none", default)]
        seq: Option<u64>,
        ids: Selection,
    },
    Subscribed {
        #[serde(skip_serializing_if = "Option::is_none", default)]
        seq: Option<u64>,
        interval_ms: u64,
    },
    /// The connection presented the control token.
    Authenticated {
        #[serde(skip_serializing_if = "Option::is_none", default)]
        seq: Option<u64>,
    },
    Safety {
        #[serde(skip_serializing_if = "Option::is_none", default)]
        seq: Option<u64>,
        #[serde(flatten)]
        state: SafetyState,
    },
    Reset {
        #[serde(skip_serializing_if = "Option::is_none", default)]
        seq: Option<u64>,
        #[serde(flatten)]
        state: SafetyState,
    },
    Scene {
        #[serde(skip_serializing_if = "Option::is_none", default)]
        seq: Option<u64>,
        #[serde(flatten)]
        scene: SceneInfo,
    },
    /// Pushed to every connection the moment the safety state changes: `frame` is the
    /// frame set that changed it (for the watchdog, the last one seen).
    SafetyEvent {
        frame: u64,
        #[serde(flatten)]
        state: SafetyState,
    },
    /// Pushed to every connection the moment a camera's state changes (never dropped):
    /// `frame` is the frame set that changed it.
    CameraEvent {
        frame: u64,
        camera: String,
        state: HealthState,
        was: HealthState,
        reason: Option<String>,
    },
    Error {
        #[serde(skip_serializing_if = "Option::is_none", default)]
        seq: Option<u64>,
        message: String,
    },
    /// Sent ahead of the next line once lines were dropped because the client did not read
    /// them (never a safety event): how many since the last such notice.
    Dropped { lines: u64 },
}

impl Reply {
    /// The reply as one line, newline included.
    pub fn to_line(&self) -> String {
        let mut s = serde_json::to_string(self)
            .unwrap_or_else(|e| format!("{{\"reply\":\"error\",\"message\":\"{e}\"}}"));
        s.push('\n');
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_parse_and_bad_ones_say_why() {
        assert_eq!(
            parse_request(r#"{"request":"targets"}"#),
            Ok(Request::Targets {
                seq: None,
                selected_only: false
            })
        );
        assert_eq!(
            parse_request(r#"{"request":"select","ids":"all","seq":4,"token":"t"}"#),
            Ok(Request::Select {
                seq: Some(4),
                ids: Selection::all(),
                token: "t".into()
            })
        );
        assert_eq!(
            parse_request(r#" {"request":"select","ids":[3,1],"token":"t"} "#),
            Ok(Request::Select {
                seq: None,
                ids: Selection::Ids(vec![3, 1]),
                token: "t".into()
            })
        );
        for (line, why) in [
            ("", "EOF"),
            ("{", "EOF"),
            (r#"{"request":"fly"}"#, "unknown variant"),
            (r#"{"request":"select"}"#, "missing field `ids`"),
            (
                r#"{"request":"select","ids":"some","token":"t"}"#,
                "did not match",
            ),
            (
                r#"{"request":"select","ids":"all"}"#,
                "missing field `token`",
            ),
            (r#"{"request":"targets","colour":1}"#, "unknown field"),
            (r#"{"request":"subscribe","interval_ms":1}"#, "at least 10"),
            (r#"{"request":"reset"}"#, "missing field `token`"),
        ] {
            let e = parse_request(line).unwrap_err();
            assert!(e.contains(why), "{line:?}: {e}");
        }
    }

    #[test]
    fn replies_are_one_line_of_tagged_json() {
        let line = Reply::Safety {
            seq: Some(2),
            state: SafetyState {
                stop: true,
                reason: "target 3 at 1.50 m".into(),
                latched: true,
                hazards: vec!["target 3 at 1.50 m".into()],
                reset_needs: "the hazards to clear".into(),
            },
        }
        .to_line();
        assert!(line.ends_with('\n') && line.matches('\n').count() == 1);
        let v: serde_json::Value = serde_json::from_str(&line).unwrap();
        assert_eq!(v["reply"], "safety");
        assert_eq!(v["stop"], true);
        assert_eq!(v["seq"], 2);
    }
}
