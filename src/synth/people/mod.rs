//! Who walks where: appearance and motion of the synthetic people.
//!
//! Each person walks between random waypoints at a preferred speed in the scenario's
//! range, turns at a bounded rate, sometimes pauses, steers to keep a little distance from
//! others and never walks into anyone (bodies stay [`MIN_SEPARATION_M`] apart, centre to
//! centre; people who meet slide past each other), and (visitors, and residents when
//! asked) enters and leaves through the area's edges. Companions walk beside a leader.
//! Everything is drawn from one seeded RNG.
//!
//! `appearance` dresses the cast, `cast` places it and sets up its formations, `places`
//! draws the points people start at and head for, `walking` moves everyone each frame.

mod appearance;
mod cast;
mod places;
mod walking;

use glam::DVec2;
use rand_chacha::ChaCha8Rng;

pub use appearance::{Appearance, Stripes};

use super::scenario::People;
use crate::rig::TrackingArea;

/// A person's state in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub position_m: DVec2,
    /// Walking direction, radians from +x.
    pub heading_rad: f64,
    /// Gait phase, radians; legs swing with its sine.
    pub gait_phase: f64,
    /// 0 standing still to 1 at full stride.
    pub stride: f64,
}

#[derive(Clone, Debug)]
struct Walker {
    id: u64,
    appearance: Appearance,
    speed_m_s: f64,
    position_m: DVec2,
    heading_rad: f64,
    gait_phase: f64,
    stride: f64,
    waypoints: Vec<DVec2>,
    pause_left_s: f64,
    /// Seconds until the person enters; `None` once inside the simulation.
    enter_in_s: Option<f64>,
    leaves: bool,
    gone: bool,
    /// Walk beside this walker (index), on the given side (metres, + is left).
    companion_of: Option<(usize, f64)>,
    /// Stands still for `stand_s` at the start and at every waypoint.
    stands: bool,
    /// Seconds spent on the way to the current waypoint (counted only among furniture).
    waypoint_s: f64,
}

/// The cast and their motion over time.
pub struct Crowd {
    walkers: Vec<Walker>,
    area: TrackingArea,
    config: People,
    rng: ChaCha8Rng,
    /// Furniture that a scene change puts down, carries or takes away, where people keep
    /// out of at all times.
    obstacles: Vec<places::Obstacle>,
}

/// Walkers steer away from anyone nearer than this, centre to centre.
const PERSONAL_SPACE_M: f64 = 0.7;
/// Bodies never come closer than this, centre to centre (shoulder to shoulder, about two
/// shoulder half-widths): a step that would bring two people nearer than this is taken
/// only along the tangent, so that they slide past each other.
pub const MIN_SEPARATION_M: f64 = 0.4;

impl Crowd {
    /// Everyone in the cast, entered or not: id and appearance.
    pub fn appearances(&self) -> Vec<(u64, Appearance)> {
        self.walkers
            .iter()
            .map(|w| (w.id, w.appearance.clone()))
            .collect()
    }

    /// The people in the scene now (entered and not yet gone): id and pose.
    pub fn poses(&self) -> Vec<(u64, Pose)> {
        self.walkers
            .iter()
            .filter(|w| w.enter_in_s.is_none() && !w.gone)
            .map(|w| {
                (
                    w.id,
                    Pose {
                        position_m: w.position_m,
                        heading_rad: w.heading_rad,
                        gait_phase: w.gait_phase,
                        stride: w.stride,
                    },
                )
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::Scenario;

    fn area() -> TrackingArea {
        TrackingArea::rectangle(DVec2::splat(-3.0), DVec2::splat(3.0))
    }

    #[test]
    fn walkers_keep_speed_in_range_and_stay_near_the_area() {
        let s = Scenario::builtin("four-people").unwrap();
        let mut crowd = Crowd::new(&s.people, &area(), [0.5; 3], [0.7; 3], 3, &[]);
        let dt = 1.0 / 25.0;
        let mut last = crowd.poses();
        for _ in 0..500 {
            crowd.step(dt);
            let now = crowd.poses();
            for (id, pose) in &now {
                if let Some((_, before)) = last.iter().find(|(i, _)| i == id) {
                    let v = (pose.position_m - before.position_m).length() / dt;
                    assert!(v <= 1.5 * 1.3 + 1e-9, "person {id} at {v} m/s");
                }
                assert!(
                    pose.position_m.abs().max_element() < 3.0,
                    "person {id} left the area at {}",
                    pose.position_m
                );
            }
            last = now;
        }
        assert_eq!(last.len(), 4);
    }

    #[test]
    fn nobody_walks_into_anyone() {
        for (name, seed) in [
            ("crowd-8", 2002),
            ("crowd-8", 2004),
            ("similar-clothes", 1001),
        ] {
            let s = Scenario::builtin(name).unwrap();
            let mut crowd = Crowd::new(&s.people, &area(), [0.5; 3], [0.7; 3], seed, &[]);
            let mut closest = f64::INFINITY;
            for _ in 0..(40 * 25) {
                crowd.step(1.0 / 25.0);
                let poses = crowd.poses();
                for (k, (_, a)) in poses.iter().enumerate() {
                    for (_, b) in &poses[k + 1..] {
                        closest = closest.min(a.position_m.distance(b.position_m));
                    }
                }
            }
            // Two walkers stepping towards each other in the same frame may each take the
            // last few centimetres.
            assert!(
                closest > MIN_SEPARATION_M - 0.1,
                "{name} {seed}: {closest:.3} m"
            );
        }
    }

    #[test]
    fn people_walk_around_furniture_and_keep_moving() {
        let boxes = [
            (DVec2::new(-0.5, -0.4), DVec2::new(0.5, 0.4)),
            (DVec2::new(1.2, 1.0), DVec2::new(1.8, 2.2)),
            (DVec2::new(-2.2, -2.4), DVec2::new(-1.4, -1.6)),
        ];
        for (name, seed) in [("crowd-8", 5), ("four-people", 6), ("pair-crossing", 7)] {
            let s = Scenario::builtin(name).unwrap();
            let mut crowd = Crowd::new(&s.people, &area(), [0.5; 3], [0.7; 3], seed, &boxes);
            let start = crowd.poses();
            let mut travelled = [0.0; 16];
            let mut last = start.clone();
            for _ in 0..(60 * 25) {
                crowd.step(1.0 / 25.0);
                let now = crowd.poses();
                for (id, pose) in &now {
                    for (lo, hi) in boxes {
                        let inside = pose.position_m.cmpgt(lo - 0.2).all()
                            && pose.position_m.cmplt(hi + 0.2).all();
                        assert!(
                            !inside,
                            "{name}: person {id} at {} in a box",
                            pose.position_m
                        );
                    }
                    if let Some((_, before)) = last.iter().find(|(i, _)| i == id) {
                        travelled[*id as usize] += pose.position_m.distance(before.position_m);
                    }
                }
                last = now;
            }
            for (id, _) in &start {
                assert!(
                    travelled[*id as usize] > 8.0,
                    "{name}: person {id} walked only {:.1} m in a minute",
                    travelled[*id as usize]
                );
            }
        }
    }

    #[test]
    fn visitors_enter_and_leave() {
        let s = Scenario::builtin("enter-leave").unwrap();
        let mut crowd = Crowd::new(&s.people, &area(), [0.5; 3], [0.7; 3], 11, &[]);
        let mut seen = std::collections::BTreeSet::new();
        let mut max_count = 0;
        for _ in 0..(60 * 25) {
            crowd.step(1.0 / 25.0);
            let poses = crowd.poses();
            max_count = max_count.max(poses.len());
            seen.extend(
                poses
                    .iter()
                    .filter(|(_, p)| area().contains(p.position_m))
                    .map(|(id, _)| *id),
            );
        }
        assert_eq!(seen.len(), 5, "every visitor came in");
        assert!(crowd.poses().len() < max_count, "someone left");
    }
}
