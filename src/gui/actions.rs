//! The GUI's controls (`POST /api/...`): start, stop, train and revert the background,
//! reset a latched safety stop, select targets for the robot. Each needs the control
//! token, checked before it gets here.

use serde::Deserialize;
use serde_json::json;

use super::*;
use crate::background::Method;
use crate::link::protocol::Selection;
use crate::sync::lock;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TrainBody {
    frames: usize,
    /// "median" (default: people may pass through) or "mean-spread".
    #[serde(default)]
    method: Option<Method>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SelectBody {
    /// Select or deselect one target...
    #[serde(default)]
    id: Option<u64>,
    #[serde(default)]
    selected: Option<bool>,
    /// ...or set the whole selection ("all" or a list of IDs).
    #[serde(default)]
    ids: Option<Selection>,
}

/// The controls. `start`, `stop`, `reset`: no body needed. `train`:
/// `{"frames": N, "method": "median"|"mean-spread"}` (median by default: people may pass
/// through; pixels a target covers meanwhile keep the previous model, see [`retrain`]).
/// `revert-background`: no body; brings back the model the last training replaced (409
/// when none is kept or a training is under way). `select`: `{"id": 3, "selected": false}` or `{"ids": "all"}` /
/// `{"ids": [1, 4]}`; switching one target off while all are selected selects every
/// other current target explicitly (new targets are then not selected until chosen).
pub(super) fn handle_control(shared: &Shared, action: &str, text: &str, token: &str) -> Reply {
    let parse = |text: &str| -> Result<serde_json::Value, String> {
        if text.trim().is_empty() {
            Ok(json!({}))
        } else {
            serde_json::from_str(text).map_err(|e| format!("{action}: bad JSON body: {e}"))
        }
    };
    let value = match parse(text) {
        Ok(v) => v,
        Err(e) => return error(400, e),
    };
    match action {
        "start" => {
            shared.controls.set_running(true);
            json_reply(200, &json!({ "running": true }))
        }
        "stop" => {
            shared.controls.set_running(false);
            json_reply(200, &json!({ "running": false }))
        }
        "reset" => match shared.link.reset(token) {
            Ok(state) => json_reply(200, &json!({ "safety": state })),
            Err(e) => error(409, e.to_string()),
        },
        "train" => {
            let train: TrainBody = match serde_json::from_value(value) {
                Ok(t) => t,
                Err(e) => return error(400, format!("train: {e}")),
            };
            match shared.controls.request_training(TrainRequest {
                frames: train.frames,
                method: train.method.unwrap_or(Method::Median),
            }) {
                Ok(()) => json_reply(200, &json!({ "training": shared.controls.training() })),
                Err(e @ TrainRefusal::Frames(_)) => error(400, format!("train: {e}")),
                Err(e @ TrainRefusal::Busy) => error(409, format!("train: {e}")),
            }
        }
        "revert-background" => match shared.controls.request_revert() {
            Ok(()) => json_reply(200, &json!({ "reverting": true })),
            Err(e) => error(409, format!("revert-background: {e}")),
        },
        "select" => {
            let select: SelectBody = match serde_json::from_value(value) {
                Ok(s) => s,
                Err(e) => return error(400, format!("select: {e}")),
            };
            let selection = match (select.id, select.selected, select.ids) {
                (None, None, Some(ids)) => ids,
                (Some(id), Some(on), None) => {
                    let current: Vec<u64> =
                        lock(&shared.view).targets.iter().map(|t| t.id).collect();
                    let mut ids: Vec<u64> = match shared.link.selection() {
                        Selection::All(_) => current,
                        Selection::Ids(ids) => ids,
                    };
                    ids.retain(|&i| i != id);
                    if on {
                        ids.push(id);
                    }
                    ids.sort_unstable();
                    Selection::Ids(ids)
                }
                _ => {
                    return error(
                        400,
                        "select: give {\"id\": N, \"selected\": true|false} or {\"ids\": \"all\"|[...]}",
                    );
                }
            };
            shared.link.set_selection(selection.clone());
            json_reply(200, &json!({ "selection": selection }))
        }
        other => error(404, format!("/api/{other}: no such control")),
    }
}
