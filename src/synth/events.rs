//! The lighting timeline's events: changes of the whole room's light and of the cameras'
//! gains, and local lights (lamps and windows), with the checks of their values.

use serde::{Deserialize, Serialize};

/// One change in the lighting timeline. Times are seconds from the first frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum LightEvent {
    /// The light level moves linearly from `from` to `to` between the two times.
    Ramp {
        start_s: f64,
        end_s: f64,
        from: f64,
        to: f64,
    },
    /// The light level jumps to `level` at `start_s` and back to 1 at `end_s`.
    Step {
        start_s: f64,
        end_s: f64,
        level: f64,
    },
    /// The level flickers randomly by up to `depth` (a fraction) at about `rate_hz`.
    Flicker {
        start_s: f64,
        end_s: f64,
        depth: f64,
        rate_hz: f64,
    },
    /// The colour temperature moves linearly to `to_k` between the two times.
    WhiteBalance { start_s: f64, end_s: f64, to_k: f64 },
    /// Camera gain moves linearly from `from` to `to` (all cameras unless one is named).
    Gain {
        start_s: f64,
        end_s: f64,
        from: f64,
        to: f64,
        #[serde(default)]
        camera: Option<String>,
    },
    /// A local light at `position_m`, on from `start_s` (until `end_s`, if given), taking
    /// `ramp_s` to go from off to full and back. Below it the floor gets `level` times the
    /// scene's nominal light (ambient plus directional) in addition, half that at
    /// `radius_m` from the point below it, and less further out, as a point source would.
    Lamp {
        start_s: f64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        end_s: Option<f64>,
        #[serde(deserialize_with = "crate::params::exact")]
        position_m: [f64; 3],
        radius_m: f64,
        level: f64,
        #[serde(default = "white", deserialize_with = "crate::params::exact")]
        rgb: [f64; 3],
        #[serde(default)]
        ramp_s: f64,
    },
    /// Sunlight through a window: a patch on the floor, `corners_m` at `start_s` (a convex
    /// quadrilateral), drifting at `drift_m_s`, adding `level` times the scene's nominal
    /// light inside it, and on whatever of people and furniture the beam reaches there. With
    /// `clouds_hz` above 0 it fades in and out about that often.
    Window {
        start_s: f64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        end_s: Option<f64>,
        #[serde(deserialize_with = "crate::params::exact_rows")]
        corners_m: [[f64; 2]; 4],
        #[serde(default, deserialize_with = "crate::params::exact")]
        drift_m_s: [f64; 2],
        level: f64,
        #[serde(default)]
        clouds_hz: f64,
    },
}

fn white() -> [f64; 3] {
    [1.0; 3]
}

impl LightEvent {
    /// When it starts and ends (a local light without an end: infinity).
    pub fn span_s(&self) -> (f64, f64) {
        match *self {
            LightEvent::Ramp { start_s, end_s, .. }
            | LightEvent::Step { start_s, end_s, .. }
            | LightEvent::Flicker { start_s, end_s, .. }
            | LightEvent::WhiteBalance { start_s, end_s, .. }
            | LightEvent::Gain { start_s, end_s, .. } => (start_s, end_s),
            LightEvent::Lamp { start_s, end_s, .. } | LightEvent::Window { start_s, end_s, .. } => {
                (start_s, end_s.unwrap_or(f64::INFINITY))
            }
        }
    }

    /// Whether it lights part of the room rather than all of it.
    pub fn is_local(&self) -> bool {
        matches!(self, LightEvent::Lamp { .. } | LightEvent::Window { .. })
    }

    /// The values a hand-written file could get wrong, beyond the span.
    pub(super) fn validate(&self) -> Result<(), String> {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        match self {
            LightEvent::WhiteBalance { to_k, .. } if !(1000.0..=20000.0).contains(to_k) => {
                Err("to_k within [1000, 20000]".into())
            }
            LightEvent::Lamp {
                position_m,
                radius_m,
                level,
                rgb,
                ramp_s,
                ..
            } => {
                if !finite(position_m) || position_m[2] <= 0.05 {
                    return Err(
                        "lamp: position_m must be finite, above the floor (z > 0.05)".into(),
                    );
                }
                if !(radius_m.is_finite() && *radius_m > 0.0) {
                    return Err(format!("lamp: radius_m must be positive, not {radius_m}"));
                }
                if !(level.is_finite() && (0.0..=10.0).contains(level)) {
                    return Err(format!("lamp: level must be within [0, 10], not {level}"));
                }
                if !rgb.iter().all(|c| (0.0..=1.0).contains(c)) {
                    return Err("lamp: rgb must be within [0, 1]".into());
                }
                if !(ramp_s.is_finite() && (0.0..=60.0).contains(ramp_s)) {
                    return Err(format!(
                        "lamp: ramp_s must be within [0, 60] s, not {ramp_s}"
                    ));
                }
                Ok(())
            }
            LightEvent::Window {
                corners_m,
                drift_m_s,
                level,
                clouds_hz,
                ..
            } => {
                if !corners_m.iter().all(|c| finite(c)) || !finite(drift_m_s) {
                    return Err("window: corners_m and drift_m_s must be finite".into());
                }
                if !super::lighting::is_convex(corners_m) {
                    return Err(
                        "window: corners_m must be a convex quadrilateral, corners in order".into(),
                    );
                }
                if drift_m_s.iter().any(|v| v.abs() > 5.0) {
                    return Err("window: drift_m_s must be within 5 m/s".into());
                }
                if !(level.is_finite() && (0.0..=10.0).contains(level)) {
                    return Err(format!("window: level must be within [0, 10], not {level}"));
                }
                if !(clouds_hz.is_finite() && (0.0..=10.0).contains(clouds_hz)) {
                    return Err(format!(
                        "window: clouds_hz must be within [0, 10], not {clouds_hz}"
                    ));
                }
                Ok(())
            }
            _ => Ok(()),
        }
    }
}
