//! The safety stop: the robot must stand still while a tracked person is closer than the
//! safety radius to it, and it is fail-safe: a tracker that has produced no frame set for
//! longer than the watchdog period, or sees with fewer than two cameras, asserts the stop
//! too. A stop latches: it holds until its causes are gone *and* a `reset` with the control
//! token arrives. A fresh monitor starts stopped ("no frame set yet").
//!
//! Time is passed in (`now_s`, any monotonic clock in seconds), so the logic is tested
//! without sleeping.

use glam::DVec2;

use super::protocol::SafetyState;

/// Paper: the robot stops when a person comes within 2 m.
pub const DEFAULT_RADIUS_M: f64 = 2.0;
/// A tracker silent for longer than this asserts the stop.
pub const DEFAULT_WATCHDOG_S: f64 = 0.2;
/// Tracking needs at least two cameras (a target is seen by at least 2).
pub const MIN_CAMERAS: usize = 2;

#[derive(Debug, Clone, PartialEq)]
pub struct SafetyConfig {
    /// The robot's position on the floor, world metres.
    pub robot_m: DVec2,
    pub radius_m: f64,
    pub watchdog_s: f64,
    /// The token a `reset` must carry.
    pub token: String,
}

/// Why a reset was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ResetError {
    #[error("reset refused: wrong control token")]
    Token,
    #[error("reset refused: {0}")]
    NotClear(String),
}

/// What one frame set tells the monitor.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Floor positions of the tracked targets, by ID.
    pub targets_m: Vec<(u64, DVec2)>,
    /// Cameras that delivered a frame to this frame set.
    pub cameras_live: usize,
}

#[derive(Debug, Clone)]
pub struct SafetyMonitor {
    config: SafetyConfig,
    stop: bool,
    reason: String,
    /// The current hazard, if any (empty: none), as of the last check.
    hazard: String,
    last_frame_s: Option<f64>,
}

impl SafetyMonitor {
    pub fn new(config: SafetyConfig) -> SafetyMonitor {
        SafetyMonitor {
            config,
            stop: true,
            reason: "no frame set yet".into(),
            hazard: "no frame set yet".into(),
            last_frame_s: None,
        }
    }

    pub fn state(&self) -> SafetyState {
        SafetyState {
            stop: self.stop,
            reason: if self.stop {
                self.reason.clone()
            } else {
                String::new()
            },
            latched: self.stop,
        }
    }

    /// A new frame set: returns the new state when it changed (a stop to push).
    pub fn observe(&mut self, observation: &Observation, now_s: f64) -> Option<SafetyState> {
        self.last_frame_s = Some(now_s);
        let mut hazard = String::new();
        if observation.cameras_live < MIN_CAMERAS {
            hazard = format!(
                "only {} camera(s) delivering frames",
                observation.cameras_live
            );
        } else if let Some((id, d)) = observation
            .targets_m
            .iter()
            .map(|(id, p)| (*id, p.distance(self.config.robot_m)))
            .filter(|(_, d)| *d < self.config.radius_m)
            .min_by(|a, b| a.1.total_cmp(&b.1))
        {
            hazard = format!(
                "target {id} at {d:.2} m (safety radius {:.2} m)",
                self.config.radius_m
            );
        }
        self.set_hazard(hazard)
    }

    /// The watchdog: call often; asserts the stop when no frame set came for too long.
    pub fn check_watchdog(&mut self, now_s: f64) -> Option<SafetyState> {
        let silent = match self.last_frame_s {
            None => return None,
            Some(t) => now_s - t,
        };
        if silent > self.config.watchdog_s {
            return self.set_hazard(format!(
                "no frame set for {:.0} ms (watchdog {:.0} ms)",
                silent * 1e3,
                self.config.watchdog_s * 1e3
            ));
        }
        None
    }

    fn set_hazard(&mut self, hazard: String) -> Option<SafetyState> {
        let was = self.state();
        if !hazard.is_empty() && !self.stop {
            self.stop = true;
            self.reason = hazard.clone();
        }
        self.hazard = hazard;
        let now = self.state();
        (now != was).then_some(now)
    }

    /// Whether `token` is the control token. Takes the same time wherever the first
    /// difference is, so the token cannot be found a byte at a time from reply timings.
    pub fn token_matches(&self, token: &str) -> bool {
        let (a, b) = (token.as_bytes(), self.config.token.as_bytes());
        a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
    }

    /// Clears a latched stop: needs the token and no current hazard.
    pub fn reset(&mut self, token: &str) -> Result<SafetyState, ResetError> {
        if !self.token_matches(token) {
            return Err(ResetError::Token);
        }
        if !self.hazard.is_empty() {
            return Err(ResetError::NotClear(self.hazard.clone()));
        }
        self.stop = false;
        self.reason.clear();
        Ok(self.state())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn monitor() -> SafetyMonitor {
        SafetyMonitor::new(SafetyConfig {
            robot_m: DVec2::ZERO,
            radius_m: 2.0,
            watchdog_s: 0.2,
            token: "secret".into(),
        })
    }

    fn at(x: f64) -> Observation {
        Observation {
            targets_m: vec![(7, DVec2::new(x, 0.0))],
            cameras_live: 4,
        }
    }

    #[test]
    fn starts_stopped_and_resets_only_with_the_token_once_clear() {
        let mut m = monitor();
        assert!(m.state().stop);
        assert_eq!(
            m.reset("secret"),
            Err(ResetError::NotClear("no frame set yet".into()))
        );
        assert_eq!(m.observe(&at(5.0), 0.0), None, "still latched");
        assert_eq!(m.reset("wrong"), Err(ResetError::Token));
        assert!(!m.reset("secret").unwrap().stop);
    }

    #[test]
    fn a_person_within_the_radius_stops_and_the_stop_latches() {
        let mut m = monitor();
        m.observe(&at(5.0), 0.0);
        m.reset("secret").unwrap();
        assert_eq!(m.observe(&at(2.5), 0.04), None);
        let stop = m.observe(&at(1.9), 0.08).expect("pushed at once");
        assert!(
            stop.stop && stop.reason.contains("target 7 at 1.90 m"),
            "{stop:?}"
        );
        // Leaving the radius does not clear it; a reset while inside is refused.
        assert!(matches!(m.reset("secret"), Err(ResetError::NotClear(_))));
        assert_eq!(m.observe(&at(3.0), 0.12), None);
        assert!(m.state().stop);
        assert!(!m.reset("secret").unwrap().stop);
    }

    #[test]
    fn a_silent_tracker_or_too_few_cameras_assert_the_stop() {
        let mut m = monitor();
        m.observe(&at(5.0), 0.0);
        m.reset("secret").unwrap();
        assert_eq!(m.check_watchdog(0.19), None);
        let stop = m.check_watchdog(0.25).expect("watchdog");
        assert!(stop.reason.contains("no frame set for 250 ms"), "{stop:?}");
        m.observe(&at(5.0), 0.3);
        m.reset("secret").unwrap();
        let few = Observation {
            targets_m: vec![],
            cameras_live: 1,
        };
        let stop = m.observe(&few, 0.34).expect("one camera");
        assert!(stop.reason.contains("only 1 camera"), "{stop:?}");
    }
}
