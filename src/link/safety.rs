//! The safety stop: the robot must stand still while a tracked person is closer than the
//! safety radius to it, and it is fail-safe: a tracker that has produced no frame set for
//! longer than the watchdog period, or sees with fewer than two cameras, asserts the stop
//! too. A stop latches: it holds until its causes are gone *and* a `reset` with the control
//! token arrives. A fresh monitor starts stopped ("no frame set yet"). The state names both
//! what latched the stop (`reason`) and the hazards present now (`hazards`), which may be
//! different ones, and says what a reset needs.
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

/// One hazard present now: a key that names it across frame sets (a push goes out when
/// the set of keys changes, not when a distance does) and its description.
#[derive(Debug, Clone, PartialEq)]
struct Hazard {
    key: String,
    text: String,
}

#[derive(Debug, Clone)]
pub struct SafetyMonitor {
    config: SafetyConfig,
    stop: bool,
    /// What latched the stop (empty while clear).
    reason: String,
    /// The hazards of the latest frame set (too few cameras, people within the radius).
    frame_hazards: Vec<Hazard>,
    /// The watchdog's hazard, until the next frame set.
    silence: Option<Hazard>,
    last_frame_s: Option<f64>,
    /// The state as last reported by `observe`/`check_watchdog`, in its pushed form.
    reported: (bool, String, Vec<String>),
}

const START_HAZARD: &str = "no frame set yet";

impl SafetyMonitor {
    pub fn new(config: SafetyConfig) -> SafetyMonitor {
        let mut monitor = SafetyMonitor {
            config,
            stop: true,
            reason: START_HAZARD.into(),
            frame_hazards: Vec::new(),
            silence: None,
            last_frame_s: None,
            reported: (true, String::new(), Vec::new()),
        };
        monitor.reported = monitor.key();
        monitor
    }

    /// Every hazard present now, the watchdog's first, then the frame set's.
    fn hazards(&self) -> Vec<&Hazard> {
        self.silence.iter().chain(&self.frame_hazards).collect()
    }

    /// What a push is decided on: the stop, what latched it, and which hazards there are.
    fn key(&self) -> (bool, String, Vec<String>) {
        let mut keys: Vec<String> = self.hazards().iter().map(|h| h.key.clone()).collect();
        if self.last_frame_s.is_none() {
            keys.insert(0, "start".into());
        }
        (self.stop, self.reason.clone(), keys)
    }

    pub fn state(&self) -> SafetyState {
        let mut hazards: Vec<String> = self.hazards().iter().map(|h| h.text.clone()).collect();
        if self.last_frame_s.is_none() {
            hazards.insert(0, START_HAZARD.into());
        }
        let reset_needs = match (self.stop, hazards.is_empty()) {
            (false, _) => String::new(),
            (true, true) => "a reset with the control token".into(),
            (true, false) => "the hazards to clear, then a reset with the control token".into(),
        };
        SafetyState {
            stop: self.stop,
            reason: self.reason.clone(),
            latched: self.stop,
            hazards,
            reset_needs,
        }
    }

    /// A new frame set: returns the new state when it changed (a stop to push).
    pub fn observe(&mut self, observation: &Observation, now_s: f64) -> Option<SafetyState> {
        self.last_frame_s = Some(now_s);
        self.silence = None;
        let mut hazards = Vec::new();
        if observation.cameras_live < MIN_CAMERAS {
            hazards.push(Hazard {
                key: "cameras".into(),
                text: format!(
                    "only {} camera(s) delivering frames (tracking needs {MIN_CAMERAS})",
                    observation.cameras_live
                ),
            });
        }
        let mut near: Vec<(u64, f64)> = observation
            .targets_m
            .iter()
            .map(|(id, p)| (*id, p.distance(self.config.robot_m)))
            .filter(|(_, d)| *d < self.config.radius_m)
            .collect();
        near.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        hazards.extend(near.into_iter().map(|(id, d)| Hazard {
            key: format!("target {id}"),
            text: format!(
                "target {id} at {d:.2} m (safety radius {:.2} m)",
                self.config.radius_m
            ),
        }));
        self.frame_hazards = hazards;
        self.update()
    }

    /// The watchdog: call often; asserts the stop when no frame set came for too long.
    pub fn check_watchdog(&mut self, now_s: f64) -> Option<SafetyState> {
        let silent = match self.last_frame_s {
            None => return None,
            Some(t) => now_s - t,
        };
        if silent > self.config.watchdog_s {
            self.silence = Some(Hazard {
                key: "watchdog".into(),
                text: format!(
                    "no frame set for {:.0} ms (watchdog {:.0} ms)",
                    silent * 1e3,
                    self.config.watchdog_s * 1e3
                ),
            });
            return self.update();
        }
        None
    }

    /// Latches the stop on the first hazard; returns the state when what a push reports
    /// changed.
    fn update(&mut self) -> Option<SafetyState> {
        if !self.stop
            && let Some(first) = self.hazards().first()
        {
            self.reason = first.text.clone();
            self.stop = true;
        }
        let key = self.key();
        if key == self.reported {
            return None;
        }
        self.reported = key;
        Some(self.state())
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
        let hazards = self.state().hazards;
        if !hazards.is_empty() {
            return Err(ResetError::NotClear(hazards.join("; ")));
        }
        self.stop = false;
        self.reason.clear();
        self.reported = self.key();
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

    /// A monitor whose start stop has been reset, with nobody near.
    fn clear_monitor() -> SafetyMonitor {
        let mut m = monitor();
        m.observe(&at(5.0), 0.0);
        m.reset("secret").unwrap();
        m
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
        let first = m.observe(&at(5.0), 0.0).expect("the start hazard went");
        assert!(first.stop && first.hazards.is_empty(), "still latched");
        assert_eq!(m.reset("wrong"), Err(ResetError::Token));
        assert!(!m.reset("secret").unwrap().stop);
    }

    #[test]
    fn a_person_within_the_radius_stops_and_the_stop_latches() {
        let mut m = clear_monitor();
        assert_eq!(m.observe(&at(2.5), 0.04), None);
        let stop = m.observe(&at(1.9), 0.08).expect("pushed at once");
        assert!(
            stop.stop && stop.reason.contains("target 7 at 1.90 m"),
            "{stop:?}"
        );
        // Leaving the radius does not clear it; a reset while inside is refused.
        assert!(matches!(m.reset("secret"), Err(ResetError::NotClear(_))));
        let gone = m.observe(&at(3.0), 0.12).expect("the hazard went");
        assert!(gone.stop && gone.hazards.is_empty());
        assert!(!m.reset("secret").unwrap().stop);
    }

    #[test]
    fn a_silent_tracker_or_too_few_cameras_assert_the_stop() {
        let mut m = clear_monitor();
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

    #[test]
    fn the_state_shows_the_hazards_now_apart_from_the_cause_that_latched() {
        let mut m = monitor();
        let first = m.observe(&at(1.5), 0.0).expect("a hazard came");
        assert_eq!(first.reason, "no frame set yet", "the latch's cause");
        assert_eq!(first.hazards, ["target 7 at 1.50 m (safety radius 2.00 m)"]);
        assert!(
            first.reset_needs.starts_with("the hazards to clear"),
            "{first:?}"
        );
        // The distance changes: the state says so, but nothing new is pushed.
        assert_eq!(m.observe(&at(1.2), 0.04), None);
        assert!(m.state().hazards[0].contains("1.20 m"));
        let two = Observation {
            targets_m: vec![(9, DVec2::new(0.0, 1.9)), (7, DVec2::new(1.0, 0.0))],
            cameras_live: 1,
        };
        let pushed = m.observe(&two, 0.08).expect("the set of hazards changed");
        assert_eq!(pushed.hazards.len(), 3, "{pushed:?}");
        assert!(pushed.hazards[0].starts_with("only 1 camera"));
        assert!(
            pushed.hazards[1].starts_with("target 7 at 1.00"),
            "nearest first"
        );
        let clear = m.observe(&at(5.0), 0.12).expect("hazards gone");
        assert!(clear.stop && clear.hazards.is_empty());
        assert_eq!(clear.reset_needs, "a reset with the control token");
        assert_eq!(m.reset("secret").unwrap().reason, "");
    }

    #[test]
    fn a_reset_refused_names_every_hazard_present() {
        let mut m = monitor();
        m.observe(&at(1.0), 0.0);
        let stale = m.check_watchdog(0.5).expect("silent");
        assert_eq!(stale.hazards.len(), 2);
        match m.reset("secret") {
            Err(ResetError::NotClear(why)) => {
                assert!(why.contains("no frame set for 500 ms") && why.contains("target 7"));
            }
            other => panic!("{other:?}"),
        }
    }
}
