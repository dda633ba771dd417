//! How people move from one frame to the next: entering on cue, companions keeping beside
//! their leader, walkers heading for their waypoint (pausing on arrival, stepping aside from
//! those too close in front), and nobody ever stepping into anyone.
//!
//! Headings are radians from +x; distances metres; `dt_s` seconds.

use glam::DVec2;
use rand::Rng;

use super::places::{EXIT_MARGIN_M, Obstacle, edge_or_door, random_inside};
use super::{Crowd, MIN_SEPARATION_M, PERSONAL_SPACE_M};
use crate::rig::TrackingArea;

const TURN_RATE_RAD_S: f64 = 2.5;
const ARRIVE_M: f64 = 0.25;
/// How far ahead a walker looks for furniture in its way.
const LOOK_AHEAD_M: f64 = 1.5;
/// Among furniture, a waypoint not reached in this long is given up.
const GIVE_UP_S: f64 = 30.0;

impl Crowd {
    /// Advances everyone by `dt_s`.
    pub fn step(&mut self, dt_s: f64) {
        let positions: Vec<(DVec2, bool)> = self
            .walkers
            .iter()
            .map(|w| (w.position_m, w.enter_in_s.is_none() && !w.gone))
            .collect();
        for i in 0..self.walkers.len() {
            if !self.count_down_entry(i, dt_s) || self.walkers[i].gone {
                continue;
            }
            let others = self.others_now(i);
            if self.keep_beside_leader(i, &others, dt_s) {
                continue;
            }
            self.draw_waypoint_if_needed(i);
            if self.pause(i, dt_s) || self.arrive(i) {
                continue;
            }
            self.walk_to_waypoint(i, &positions, &others, dt_s);
        }
    }

    /// Counts down walker `i`'s wait to enter; whether it is in the simulation now.
    fn count_down_entry(&mut self, i: usize, dt_s: f64) -> bool {
        if let Some(t) = self.walkers[i].enter_in_s {
            let t = t - dt_s;
            if t > 0.0 {
                self.walkers[i].enter_in_s = Some(t);
                return false;
            }
            self.walkers[i].enter_in_s = None;
        }
        true
    }

    /// Everyone else in the scene, where they are now (those already moved this frame,
    /// after their step).
    fn others_now(&self, i: usize) -> Vec<DVec2> {
        self.walkers
            .iter()
            .enumerate()
            .filter(|(j, o)| *j != i && o.enter_in_s.is_none() && !o.gone)
            .map(|(_, o)| o.position_m)
            .collect()
    }

    /// A companion's step towards its place beside the leader; false (and no longer a
    /// companion) once the leader is not in the scene, or for walkers on their own.
    fn keep_beside_leader(&mut self, i: usize, others: &[DVec2], dt_s: f64) -> bool {
        let Some((leader, side_m)) = self.walkers[i].companion_of else {
            return false;
        };
        let l = self.walkers[leader].clone();
        if l.gone || l.enter_in_s.is_some() {
            self.walkers[i].companion_of = None;
            return false;
        }
        let w = &mut self.walkers[i];
        let target = l.position_m + DVec2::from_angle(l.heading_rad).perp() * side_m;
        let to = target - w.position_m;
        let step = to.clamp_length_max(w.speed_m_s.max(l.speed_m_s) * 1.3 * dt_s);
        let step = keep_apart(w.position_m, step, others);
        let step = keep_out(w.position_m, step, &self.obstacles);
        let next = w.position_m + step;
        if may_step(&self.area, w.leaves, w.position_m, next) {
            w.position_m = next;
        }
        w.heading_rad = turn_towards(w.heading_rad, l.heading_rad, TURN_RATE_RAD_S * dt_s);
        w.stride = l.stride;
        w.gait_phase = l.gait_phase + std::f64::consts::PI * 0.7;
        w.leaves = l.leaves;
        true
    }

    /// Gives walker `i` a next waypoint when it has none: an exit for some of those who
    /// leave, else a point inside.
    fn draw_waypoint_if_needed(&mut self, i: usize) {
        if !self.walkers[i].waypoints.is_empty() {
            return;
        }
        let (min, max) = self.area.bounds_m();
        let next = if self.walkers[i].leaves && self.rng.random_bool(0.35) {
            edge_or_door(&mut self.rng, self.config.doors, min, max, EXIT_MARGIN_M)
        } else {
            random_inside(&mut self.rng, &self.area, 0.5, &self.obstacles)
        };
        self.walkers[i].waypoints.push(next);
        self.walkers[i].waypoint_s = 0.0;
    }

    /// Walker `i` stands still, slowing its stride, while a pause lasts; whether it does.
    fn pause(&mut self, i: usize, dt_s: f64) -> bool {
        let w = &mut self.walkers[i];
        if w.pause_left_s <= 0.0 {
            return false;
        }
        w.pause_left_s -= dt_s;
        w.stride = (w.stride - 3.0 * dt_s).max(0.0);
        true
    }

    /// Walker `i` at its waypoint: leaves the scene there, or stands or pauses a while;
    /// whether it arrived.
    fn arrive(&mut self, i: usize) -> bool {
        let w = &mut self.walkers[i];
        let target = w.waypoints[0];
        if !self.obstacles.is_empty() && w.waypoint_s > GIVE_UP_S {
            // Furniture put down on the way (or on the waypoint): choose another.
            w.waypoints.remove(0);
            return true;
        }
        if (target - w.position_m).length() >= ARRIVE_M {
            return false;
        }
        w.waypoints.remove(0);
        let outside = !self.area.contains(target);
        if outside && w.leaves {
            w.gone = true;
        } else if w.stands {
            w.pause_left_s = self
                .rng
                .random_range(self.config.stand_s[0]..=self.config.stand_s[1]);
        } else if self.rng.random_bool(self.config.pause_probability) {
            w.pause_left_s = self
                .rng
                .random_range(self.config.pause_s[0]..=self.config.pause_s[1]);
        }
        true
    }

    /// Walker `i`'s step towards its waypoint: turning (and slowing while it turns hard),
    /// advancing its gait, and gone once far outside the area.
    fn walk_to_waypoint(
        &mut self,
        i: usize,
        positions: &[(DVec2, bool)],
        others: &[DVec2],
        dt_s: f64,
    ) {
        let (min, max) = self.area.bounds_m();
        let w = &mut self.walkers[i];
        let target = w.waypoints[0];
        let mut straight = (target - w.position_m).to_angle();
        if !self.obstacles.is_empty() {
            w.waypoint_s += dt_s;
            straight = around_furniture(w.position_m, target, straight, &self.obstacles);
        }
        let desired = step_aside(i, w.position_m, straight, positions);
        w.heading_rad = turn_towards(w.heading_rad, desired, TURN_RATE_RAD_S * dt_s);
        // Slow down while turning hard.
        let misalignment = angle_diff(desired, w.heading_rad).abs();
        let speed = w.speed_m_s * (1.0 - 0.6 * (misalignment / std::f64::consts::PI));
        let step = keep_apart(
            w.position_m,
            DVec2::from_angle(w.heading_rad) * speed * dt_s,
            others,
        );
        let step = keep_out(w.position_m, step, &self.obstacles);
        let next = w.position_m + step;
        if may_step(&self.area, w.leaves, w.position_m, next) {
            w.position_m = next;
        }
        w.stride = (w.stride + 3.0 * dt_s).min(speed / 1.2).clamp(0.35, 1.0);
        // One gait cycle (two steps) covers about 0.8 of the height.
        w.gait_phase += std::f64::consts::TAU * speed * dt_s / (0.8 * w.appearance.height_m);
        let outside_far = w.position_m.x < min.x - EXIT_MARGIN_M - 1.0
            || w.position_m.y < min.y - EXIT_MARGIN_M - 1.0
            || w.position_m.x > max.x + EXIT_MARGIN_M + 1.0
            || w.position_m.y > max.y + EXIT_MARGIN_M + 1.0;
        if outside_far {
            w.gone = true;
        }
    }
}

/// The heading `desired`, bent away from anyone (of `positions` at the frame's start,
/// other than walker `i`) closer than [`PERSONAL_SPACE_M`] to `position_m`.
fn step_aside(i: usize, position_m: DVec2, mut desired: f64, positions: &[(DVec2, bool)]) -> f64 {
    for (j, (p, active)) in positions.iter().enumerate() {
        if j == i || !active {
            continue;
        }
        let away = position_m - *p;
        let d = away.length();
        if d < PERSONAL_SPACE_M && d > 1e-6 {
            let push = (PERSONAL_SPACE_M - d) / PERSONAL_SPACE_M;
            let blended = DVec2::from_angle(desired) + away / d * push * 1.5;
            desired = blended.to_angle();
        }
    }
    desired
}

/// `step` from `from`, without its component towards anyone in `others` it would bring
/// nearer than [`MIN_SEPARATION_M`].
fn keep_apart(from: DVec2, mut step: DVec2, others: &[DVec2]) -> DVec2 {
    for p in others {
        let to = *p - from;
        let d = to.length();
        if d < 1e-9 || (from + step).distance(*p) >= MIN_SEPARATION_M {
            continue;
        }
        let u = to / d;
        let towards = step.dot(u);
        if towards > 0.0 {
            step -= u * towards;
        }
    }
    step
}

/// The heading `desired` towards `target`, or, where furniture stands in the way within
/// [`LOOK_AHEAD_M`], towards the corner around the nearest such piece that turns least.
fn around_furniture(from: DVec2, target: DVec2, desired: f64, obstacles: &[Obstacle]) -> f64 {
    let ahead = from + DVec2::from_angle(desired) * LOOK_AHEAD_M.min(from.distance(target));
    let centre_distance = |o: &&Obstacle| from.distance((o.min_m + o.max_m) / 2.0);
    let Some(o) = obstacles
        .iter()
        .filter(|o| crosses(o, from, ahead))
        .min_by(|a, b| centre_distance(a).total_cmp(&centre_distance(b)))
    else {
        return desired;
    };
    let pad = 0.15;
    let corners = [
        DVec2::new(o.min_m.x - pad, o.min_m.y - pad),
        DVec2::new(o.max_m.x + pad, o.min_m.y - pad),
        DVec2::new(o.max_m.x + pad, o.max_m.y + pad),
        DVec2::new(o.min_m.x - pad, o.max_m.y + pad),
    ];
    corners
        .iter()
        .filter(|c| !crosses(o, from, **c))
        .map(|c| (*c - from).to_angle())
        .min_by(|a, b| {
            angle_diff(*a, desired)
                .abs()
                .total_cmp(&angle_diff(*b, desired).abs())
        })
        .unwrap_or(desired)
}

/// Whether the segment `a`-`b` passes through the inside of `o`.
fn crosses(o: &Obstacle, a: DVec2, b: DVec2) -> bool {
    let d = b - a;
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for axis in 0..2 {
        let (lo, hi) = (o.min_m[axis], o.max_m[axis]);
        if d[axis].abs() < 1e-12 {
            if a[axis] <= lo || a[axis] >= hi {
                return false;
            }
            continue;
        }
        let (mut u, mut v) = ((lo - a[axis]) / d[axis], (hi - a[axis]) / d[axis]);
        if u > v {
            std::mem::swap(&mut u, &mut v);
        }
        t0 = t0.max(u);
        t1 = t1.min(v);
    }
    t0 < t1 - 1e-9
}

/// `step` from `from`, without its component across the face of any obstacle it would
/// enter: people slide along furniture, never into it (one already inside may leave).
fn keep_out(from: DVec2, mut step: DVec2, obstacles: &[Obstacle]) -> DVec2 {
    for o in obstacles {
        if o.contains(from) || !o.contains(from + step) {
            continue;
        }
        if from.x <= o.min_m.x || from.x >= o.max_m.x {
            step.x = 0.0;
        }
        if from.y <= o.min_m.y || from.y >= o.max_m.y {
            step.y = 0.0;
        }
    }
    step
}

/// Distance residents keep from the area's edge, metres.
const EDGE_KEEP_OUT_M: f64 = 0.2;

/// People who do not leave stay inside: a step that would take them over the edge is not
/// taken (the next frame steers back towards the waypoint). Someone already outside, a
/// visitor or a companion placed beside a leader, may always step.
fn may_step(area: &TrackingArea, leaves: bool, from: DVec2, to: DVec2) -> bool {
    leaves || stays_inside(area, to) || !stays_inside(area, from)
}

/// `p` and the points [`EDGE_KEEP_OUT_M`] from it along both axes are all inside the area.
fn stays_inside(area: &TrackingArea, p: DVec2) -> bool {
    let d = EDGE_KEEP_OUT_M;
    [
        DVec2::ZERO,
        DVec2::new(d, 0.0),
        DVec2::new(-d, 0.0),
        DVec2::new(0.0, d),
        DVec2::new(0.0, -d),
    ]
    .iter()
    .all(|o| area.contains(p + *o))
}

/// `a - b`, wrapped into (-π, π].
fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::TAU);
    if d > std::f64::consts::PI {
        d - std::f64::consts::TAU
    } else {
        d
    }
}

/// `current` turned towards `target` the shorter way, by at most `max_step` radians.
fn turn_towards(current: f64, target: f64, max_step: f64) -> f64 {
    current + angle_diff(target, current).clamp(-max_step, max_step)
}
