//! Who walks where: appearance and motion of the synthetic people.
//!
//! Each person walks between random waypoints at a preferred speed in the scenario's
//! range, turns at a bounded rate, sometimes pauses, steers to keep a little distance from
//! others and never walks into anyone (bodies stay [`MIN_SEPARATION_M`] apart, centre to
//! centre; people who meet slide past each other), and (visitors, and residents when asked) enters and leaves through the area's edges.
//! Companions walk beside a leader. Everything is drawn from one seeded RNG.

use glam::DVec2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::scenario::People;
use crate::rig::TrackingArea;

/// Linear RGB clothing colours, a realistic everyday palette.
const SHIRTS: [[f64; 3]; 12] = [
    [0.06, 0.08, 0.20], // navy
    [0.04, 0.04, 0.04], // black
    [0.80, 0.80, 0.78], // white
    [0.35, 0.35, 0.36], // grey
    [0.55, 0.06, 0.05], // red
    [0.06, 0.22, 0.10], // dark green
    [0.55, 0.45, 0.30], // beige
    [0.35, 0.50, 0.70], // light blue
    [0.30, 0.05, 0.10], // maroon
    [0.65, 0.48, 0.08], // mustard
    [0.45, 0.20, 0.45], // purple
    [0.75, 0.35, 0.15], // orange
];
const TROUSERS: [[f64; 3]; 6] = [
    [0.10, 0.14, 0.28], // jeans
    [0.03, 0.03, 0.03], // black
    [0.45, 0.38, 0.24], // khaki
    [0.22, 0.22, 0.23], // grey
    [0.16, 0.10, 0.06], // brown
    [0.30, 0.36, 0.50], // light jeans
];
const SKIN: [[f64; 3]; 5] = [
    [0.78, 0.58, 0.46],
    [0.65, 0.45, 0.32],
    [0.48, 0.32, 0.22],
    [0.30, 0.19, 0.12],
    [0.85, 0.68, 0.58],
];
const HAIR: [[f64; 3]; 5] = [
    [0.03, 0.02, 0.02],
    [0.15, 0.08, 0.04],
    [0.55, 0.42, 0.20],
    [0.45, 0.44, 0.42],
    [0.30, 0.12, 0.05],
];

/// Horizontal stripes: every other band of `period_m` height is `rgb`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stripes {
    pub rgb: [f64; 3],
    pub period_m: f64,
}

/// How a person looks.
#[derive(Clone, Debug, PartialEq)]
pub struct Appearance {
    pub height_m: f64,
    /// Shoulder width relative to a nominal build.
    pub build: f64,
    pub shirt: [f64; 3],
    pub trousers: [f64; 3],
    pub skin: [f64; 3],
    pub hair: [f64; 3],
    pub shoes: [f64; 3],
    /// Short sleeves show skin on the forearms.
    pub short_sleeves: bool,
    /// Some shirts are striped in a second colour.
    pub shirt_stripes: Option<Stripes>,
}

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
}

/// The cast and their motion over time.
pub struct Crowd {
    walkers: Vec<Walker>,
    area: TrackingArea,
    config: People,
    rng: ChaCha8Rng,
}

const TURN_RATE_RAD_S: f64 = 2.5;
const ARRIVE_M: f64 = 0.25;
const PERSONAL_SPACE_M: f64 = 0.7;
/// Bodies never come closer than this, centre to centre (shoulder to shoulder, about two
/// shoulder half-widths): a step that would bring two people nearer than this is taken
/// only along the tangent, so that they slide past each other.
pub const MIN_SEPARATION_M: f64 = 0.4;
/// Residents start at least this far from each other where the area allows.
const START_APART_M: f64 = PERSONAL_SPACE_M;
/// A person who leaves is removed this far outside the area's bounds.
const EXIT_MARGIN_M: f64 = 1.2;

fn jitter(rng: &mut ChaCha8Rng, c: [f64; 3], amount: f64) -> [f64; 3] {
    c.map(|v| (v * (1.0 + rng.random_range(-amount..amount))).clamp(0.0, 1.0))
}

impl Crowd {
    pub fn new(
        config: &People,
        area: &TrackingArea,
        floor_rgb: [f64; 3],
        wall_rgb: [f64; 3],
        seed: u64,
    ) -> Crowd {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_C0DE);
        let total = (config.start_inside + config.visitors) as usize;
        let mut appearances: Vec<Appearance> = Vec::with_capacity(total);
        for i in 0..total {
            let shirt = SHIRTS[rng.random_range(0..SHIRTS.len())];
            let trousers = TROUSERS[rng.random_range(0..TROUSERS.len())];
            let mut a = Appearance {
                height_m: rng.random_range(config.height_m[0]..=config.height_m[1]),
                build: rng.random_range(0.9..1.12),
                shirt: jitter(&mut rng, shirt, 0.1),
                trousers: jitter(&mut rng, trousers, 0.1),
                skin: SKIN[rng.random_range(0..SKIN.len())],
                hair: HAIR[rng.random_range(0..HAIR.len())],
                shoes: jitter(&mut rng, [0.08, 0.07, 0.07], 0.5),
                short_sleeves: rng.random_bool(0.4),
                shirt_stripes: None,
            };
            if rng.random_bool(0.3) {
                let second = SHIRTS[rng.random_range(0..SHIRTS.len())];
                a.shirt_stripes = Some(Stripes {
                    rgb: jitter(&mut rng, second, 0.1),
                    period_m: rng.random_range(0.03..0.12),
                });
            }
            if config.similar_clothes && i % 2 == 1 {
                // Dressed like the previous person, up to a few percent.
                let twin = appearances[i - 1].clone();
                a.shirt = jitter(&mut rng, twin.shirt, 0.04);
                a.trousers = jitter(&mut rng, twin.trousers, 0.04);
                a.short_sleeves = twin.short_sleeves;
                a.shirt_stripes = twin.shirt_stripes;
            }
            if config.camouflage && i == 0 {
                a.trousers = jitter(&mut rng, floor_rgb, 0.05);
                a.shirt = jitter(&mut rng, wall_rgb, 0.05);
                a.shirt_stripes = None;
            }
            appearances.push(a);
        }
        let (min, max) = area.bounds_m();
        let mut walkers: Vec<Walker> = Vec::with_capacity(total);
        for (i, appearance) in appearances.into_iter().enumerate() {
            let resident = i < config.start_inside as usize;
            let speed_m_s = rng.random_range(config.speed_m_s[0]..=config.speed_m_s[1]);
            let (position_m, enter_in_s, leaves) = if resident {
                let placed: Vec<DVec2> = walkers.iter().map(|w| w.position_m).collect();
                (
                    random_apart(&mut rng, area, 0.6, &placed),
                    None,
                    config.residents_leave,
                )
            } else {
                let k = (i - config.start_inside as usize) as f64;
                let start = edge_or_door(&mut rng, config.doors, min, max, EXIT_MARGIN_M * 0.8);
                (start, Some(1.0 + k * config.visitor_interval_s), true)
            };
            walkers.push(Walker {
                id: i as u64 + 1,
                appearance,
                speed_m_s,
                position_m,
                heading_rad: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
                gait_phase: rng.random_range(0.0..std::f64::consts::TAU),
                stride: 0.0,
                // Visitors first walk in; everyone else draws waypoints as they go.
                waypoints: if resident {
                    Vec::new()
                } else {
                    vec![random_inside(&mut rng, area, 0.8)]
                },
                pause_left_s: 0.0,
                enter_in_s,
                leaves,
                gone: false,
                companion_of: None,
                stands: false,
            });
        }
        // Side-by-side pairs: residents 2k+1 follow 2k, starting beside them.
        let pair_start = if config.crossing { 2 } else { 0 };
        for p in 0..config.side_by_side_pairs as usize {
            let (leader, follower) = (pair_start + 2 * p, pair_start + 2 * p + 1);
            if follower < config.start_inside as usize {
                walk_beside(&mut walkers, follower, leader, 0.65);
            }
        }
        // Groups of three after the pairs: two companions, one on each side of the leader.
        let trio_start = pair_start + 2 * config.side_by_side_pairs as usize;
        for g in 0..config.groups_of_three as usize {
            let leader = trio_start + 3 * g;
            for (follower, side_m) in [(leader + 1, 0.65), (leader + 2, -0.65)] {
                if follower < config.start_inside as usize {
                    walk_beside(&mut walkers, follower, leader, side_m);
                }
            }
        }
        // Crossing pairs after the groups: opposite ends of a 6 m path through a random
        // point, heading through it at the same speed.
        let cross_start = trio_start + 3 * config.groups_of_three as usize;
        for k in 0..config.crossing_pairs as usize {
            let (a, b) = (cross_start + 2 * k, cross_start + 2 * k + 1);
            if b >= config.start_inside as usize {
                break;
            }
            let c = random_inside(&mut rng, area, 3.5);
            let angle = rng.random_range(0.0..std::f64::consts::PI);
            cross_through(&mut walkers, (a, b), c, DVec2::from_angle(angle) * 3.0);
        }
        // People who stand, after the crossing pairs: they start standing.
        let stand_start = cross_start + 2 * config.crossing_pairs as usize;
        for w in walkers
            .iter_mut()
            .take(config.start_inside as usize)
            .skip(stand_start)
            .take(config.standers as usize)
        {
            w.stands = true;
            w.pause_left_s = rng.random_range(config.stand_s[0]..=config.stand_s[1]);
        }
        if config.crossing && config.start_inside >= 2 {
            // Two people on opposite sides of the centre, heading through it, so that their
            // paths cross in the middle at about the same time.
            let c = area.centre_m();
            let half = (max - min).min_element() * 0.35;
            let angle = rng.random_range(0.0..std::f64::consts::PI);
            cross_through(&mut walkers, (0, 1), c, DVec2::from_angle(angle) * half);
        }
        Crowd {
            walkers,
            area: area.clone(),
            config: config.clone(),
            rng,
        }
    }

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

    /// Advances everyone by `dt_s`.
    pub fn step(&mut self, dt_s: f64) {
        let (min, max) = self.area.bounds_m();
        let positions: Vec<(DVec2, bool)> = self
            .walkers
            .iter()
            .map(|w| (w.position_m, w.enter_in_s.is_none() && !w.gone))
            .collect();
        for i in 0..self.walkers.len() {
            if let Some(t) = self.walkers[i].enter_in_s {
                let t = t - dt_s;
                if t > 0.0 {
                    self.walkers[i].enter_in_s = Some(t);
                    continue;
                }
                self.walkers[i].enter_in_s = None;
            }
            if self.walkers[i].gone {
                continue;
            }
            // Everyone else in the scene, where they are now (those already moved this
            // frame, after their step).
            let others: Vec<DVec2> = self
                .walkers
                .iter()
                .enumerate()
                .filter(|(j, o)| *j != i && o.enter_in_s.is_none() && !o.gone)
                .map(|(_, o)| o.position_m)
                .collect();
            if let Some((leader, side_m)) = self.walkers[i].companion_of {
                let l = self.walkers[leader].clone();
                if l.gone || l.enter_in_s.is_some() {
                    self.walkers[i].companion_of = None;
                } else {
                    let w = &mut self.walkers[i];
                    let target = l.position_m + DVec2::from_angle(l.heading_rad).perp() * side_m;
                    let to = target - w.position_m;
                    let step = to.clamp_length_max(w.speed_m_s.max(l.speed_m_s) * 1.3 * dt_s);
                    let step = keep_apart(w.position_m, step, &others);
                    let next = w.position_m + step;
                    if may_step(&self.area, w.leaves, w.position_m, next) {
                        w.position_m = next;
                    }
                    w.heading_rad =
                        turn_towards(w.heading_rad, l.heading_rad, TURN_RATE_RAD_S * dt_s);
                    w.stride = l.stride;
                    w.gait_phase = l.gait_phase + std::f64::consts::PI * 0.7;
                    w.leaves = l.leaves;
                    continue;
                }
            }
            // Next waypoint, drawn when needed.
            if self.walkers[i].waypoints.is_empty() {
                let next = if self.walkers[i].leaves && self.rng.random_bool(0.35) {
                    edge_or_door(&mut self.rng, self.config.doors, min, max, EXIT_MARGIN_M)
                } else {
                    random_inside(&mut self.rng, &self.area, 0.5)
                };
                self.walkers[i].waypoints.push(next);
            }
            let w = &mut self.walkers[i];
            if w.pause_left_s > 0.0 {
                w.pause_left_s -= dt_s;
                w.stride = (w.stride - 3.0 * dt_s).max(0.0);
                continue;
            }
            let target = w.waypoints[0];
            let to = target - w.position_m;
            if to.length() < ARRIVE_M {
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
                continue;
            }
            let mut desired = to.to_angle();
            // Step aside from anyone too close in front.
            for (j, (p, active)) in positions.iter().enumerate() {
                if j == i || !active {
                    continue;
                }
                let away = w.position_m - *p;
                let d = away.length();
                if d < PERSONAL_SPACE_M && d > 1e-6 {
                    let push = (PERSONAL_SPACE_M - d) / PERSONAL_SPACE_M;
                    let blended = DVec2::from_angle(desired) + away / d * push * 1.5;
                    desired = blended.to_angle();
                }
            }
            w.heading_rad = turn_towards(w.heading_rad, desired, TURN_RATE_RAD_S * dt_s);
            // Slow down while turning hard.
            let misalignment = angle_diff(desired, w.heading_rad).abs();
            let speed = w.speed_m_s * (1.0 - 0.6 * (misalignment / std::f64::consts::PI));
            let step = keep_apart(
                w.position_m,
                DVec2::from_angle(w.heading_rad) * speed * dt_s,
                &others,
            );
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

/// A random point inside, at least [`START_APART_M`] from every point of `placed` where one
/// is found in a few hundred draws (else the farthest found).
fn random_apart(
    rng: &mut ChaCha8Rng,
    area: &TrackingArea,
    margin_m: f64,
    placed: &[DVec2],
) -> DVec2 {
    let clearance = |p: DVec2| {
        placed
            .iter()
            .map(|q| q.distance(p))
            .fold(f64::INFINITY, f64::min)
    };
    let mut best = random_inside(rng, area, margin_m);
    for _ in 0..300 {
        if clearance(best) >= START_APART_M {
            break;
        }
        let p = random_inside(rng, area, margin_m);
        if clearance(p) > clearance(best) {
            best = p;
        }
    }
    best
}

/// Distance residents keep from the area's edge, metres.
const EDGE_KEEP_OUT_M: f64 = 0.2;

/// People who do not leave stay inside: a step that would take them over the edge is not
/// taken (the next frame steers back towards the waypoint). Someone already outside, a
/// visitor or a companion placed beside a leader, may always step.
fn may_step(area: &TrackingArea, leaves: bool, from: DVec2, to: DVec2) -> bool {
    leaves || stays_inside(area, to) || !stays_inside(area, from)
}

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

fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::TAU);
    if d > std::f64::consts::PI {
        d - std::f64::consts::TAU
    } else {
        d
    }
}

fn turn_towards(current: f64, target: f64, max_step: f64) -> f64 {
    current + angle_diff(target, current).clamp(-max_step, max_step)
}

fn random_inside(rng: &mut ChaCha8Rng, area: &TrackingArea, margin_m: f64) -> DVec2 {
    let (min, max) = area.bounds_m();
    let (lo, hi) = (min + DVec2::splat(margin_m), max - DVec2::splat(margin_m));
    for _ in 0..1000 {
        let p = DVec2::new(
            rng.random_range(lo.x..=hi.x.max(lo.x)),
            rng.random_range(lo.y..=hi.y.max(lo.y)),
        );
        if area.contains(p) {
            return p;
        }
    }
    area.centre_m()
}

/// Where people come in and go out: `out_m` outside one of the `doors` doorways, or,
/// without doors, anywhere along an edge of the bounding rectangle.
fn edge_or_door(rng: &mut ChaCha8Rng, doors: u32, min: DVec2, max: DVec2, out_m: f64) -> DVec2 {
    if doors > 0 {
        door_point(rng, doors, min, max, out_m)
    } else {
        edge_point(rng, min, max, out_m)
    }
}

/// `follower` walks beside `leader`, `side_m` to its left (negative: right), starting
/// there at its speed and heading.
fn walk_beside(walkers: &mut [Walker], follower: usize, leader: usize, side_m: f64) {
    let beside = DVec2::from_angle(walkers[leader].heading_rad).perp() * side_m;
    walkers[follower].companion_of = Some((leader, side_m));
    walkers[follower].speed_m_s = walkers[leader].speed_m_s;
    walkers[follower].position_m = walkers[leader].position_m + beside;
    walkers[follower].heading_rad = walkers[leader].heading_rad;
}

/// Two walkers at opposite ends of the path `centre - half .. centre + half` (0.1 m to
/// either side of it), each heading for the other's end at the slower one's speed, so
/// that they cross at `centre` at about the same time.
fn cross_through(walkers: &mut [Walker], (a, b): (usize, usize), centre: DVec2, half: DVec2) {
    let normal = half.perp().normalize() * 0.1;
    let speed = walkers[a].speed_m_s.min(walkers[b].speed_m_s);
    for (w, start, end) in [
        (a, centre - half + normal, centre + half),
        (b, centre + half - normal, centre - half),
    ] {
        walkers[w].position_m = start;
        walkers[w].speed_m_s = speed;
        walkers[w].waypoints = vec![end];
        walkers[w].heading_rad = (end - start).to_angle();
    }
}

/// A point `out_m` outside one of `doors` doorways, spread evenly around the bounding
/// rectangle's perimeter (four doors on a square: the middle of each wall), within half a
/// metre of the doorway's centre.
fn door_point(rng: &mut ChaCha8Rng, doors: u32, min: DVec2, max: DVec2, out_m: f64) -> DVec2 {
    let size = max - min;
    let perimeter = 2.0 * (size.x + size.y);
    let door = rng.random_range(0..doors.max(1));
    let mut t = perimeter * (door as f64 + 0.5) / doors.max(1) as f64 + rng.random_range(-0.5..0.5);
    t = t.rem_euclid(perimeter);
    if t < size.x {
        return DVec2::new(min.x + t, min.y - out_m);
    }
    t -= size.x;
    if t < size.y {
        return DVec2::new(max.x + out_m, min.y + t);
    }
    t -= size.y;
    if t < size.x {
        return DVec2::new(max.x - t, max.y + out_m);
    }
    t -= size.x;
    DVec2::new(min.x - out_m, max.y - t)
}

fn edge_point(rng: &mut ChaCha8Rng, min: DVec2, max: DVec2, out_m: f64) -> DVec2 {
    let along = rng.random_range(0.15..0.85);
    match rng.random_range(0..4) {
        0 => DVec2::new(min.x + along * (max.x - min.x), min.y - out_m),
        1 => DVec2::new(min.x + along * (max.x - min.x), max.y + out_m),
        2 => DVec2::new(min.x - out_m, min.y + along * (max.y - min.y)),
        _ => DVec2::new(max.x + out_m, min.y + along * (max.y - min.y)),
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
        let mut crowd = Crowd::new(&s.people, &area(), [0.5; 3], [0.7; 3], 3);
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
            let mut crowd = Crowd::new(&s.people, &area(), [0.5; 3], [0.7; 3], seed);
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
    fn visitors_enter_and_leave() {
        let s = Scenario::builtin("enter-leave").unwrap();
        let mut crowd = Crowd::new(&s.people, &area(), [0.5; 3], [0.7; 3], 11);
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
