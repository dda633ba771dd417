//! Who is in the cast and where they start: residents placed apart inside the area,
//! visitors waiting outside to come in on cue, and the scenario's formations (side-by-side
//! pairs, groups of three, crossing pairs, people who stand, the central crossing), taken
//! from the residents in that order.

use glam::DVec2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::appearance::{Appearance, dress_cast};
use super::places::{EXIT_MARGIN_M, Obstacle, edge_or_door, random_apart, random_inside};
use super::{Crowd, Walker};
use crate::rig::TrackingArea;
use crate::synth::scenario::People;

impl Crowd {
    pub fn new(
        config: &People,
        area: &TrackingArea,
        floor_rgb: [f64; 3],
        wall_rgb: [f64; 3],
        seed: u64,
        furniture: &[(DVec2, DVec2)],
    ) -> Crowd {
        let obstacles: Vec<Obstacle> = furniture.iter().copied().map(Obstacle::around).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_C0DE);
        let appearances = dress_cast(&mut rng, config, floor_rgb, wall_rgb);
        let mut walkers = place_cast(&mut rng, config, (area, &obstacles), appearances);
        let pair_start = if config.crossing { 2 } else { 0 };
        let trio_start = pair_up(&mut walkers, config, pair_start);
        let cross_start = group_in_threes(&mut walkers, config, trio_start);
        let stand_start = cross_in_pairs(
            &mut rng,
            &mut walkers,
            config,
            (area, &obstacles),
            cross_start,
        );
        make_standers(&mut rng, &mut walkers, config, stand_start);
        if config.crossing && config.start_inside >= 2 {
            cross_the_centre(&mut rng, &mut walkers, area);
        }
        Crowd {
            walkers,
            area: area.clone(),
            config: config.clone(),
            rng,
            obstacles,
        }
    }
}

/// One walker per appearance: residents placed apart inside, visitors outside an edge or
/// door with their time to enter and a first waypoint inside.
fn place_cast(
    rng: &mut ChaCha8Rng,
    config: &People,
    (area, obstacles): (&TrackingArea, &[Obstacle]),
    appearances: Vec<Appearance>,
) -> Vec<Walker> {
    let (min, max) = area.bounds_m();
    let mut walkers: Vec<Walker> = Vec::with_capacity(appearances.len());
    for (i, appearance) in appearances.into_iter().enumerate() {
        let resident = i < config.start_inside as usize;
        let speed_m_s = rng.random_range(config.speed_m_s[0]..=config.speed_m_s[1]);
        let (position_m, enter_in_s, leaves) = if resident {
            let placed: Vec<DVec2> = walkers.iter().map(|w| w.position_m).collect();
            (
                random_apart(rng, area, (0.6, obstacles), &placed),
                None,
                config.residents_leave,
            )
        } else {
            let k = (i - config.start_inside as usize) as f64;
            let start = edge_or_door(rng, config.doors, min, max, EXIT_MARGIN_M * 0.8);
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
                vec![random_inside(rng, area, 0.8, obstacles)]
            },
            pause_left_s: 0.0,
            enter_in_s,
            leaves,
            gone: false,
            companion_of: None,
            stands: false,
            waypoint_s: 0.0,
        });
    }
    walkers
}

/// Side-by-side pairs from resident `start` on: 2k+1 follows 2k, starting beside them.
/// Returns the first resident after the pairs.
fn pair_up(walkers: &mut [Walker], config: &People, start: usize) -> usize {
    for p in 0..config.side_by_side_pairs as usize {
        let (leader, follower) = (start + 2 * p, start + 2 * p + 1);
        if follower < config.start_inside as usize {
            walk_beside(walkers, follower, leader, 0.65);
        }
    }
    start + 2 * config.side_by_side_pairs as usize
}

/// Groups of three from resident `start` on: two companions, one on each side of the
/// leader. Returns the first resident after the groups.
fn group_in_threes(walkers: &mut [Walker], config: &People, start: usize) -> usize {
    for g in 0..config.groups_of_three as usize {
        let leader = start + 3 * g;
        for (follower, side_m) in [(leader + 1, 0.65), (leader + 2, -0.65)] {
            if follower < config.start_inside as usize {
                walk_beside(walkers, follower, leader, side_m);
            }
        }
    }
    start + 3 * config.groups_of_three as usize
}

/// Crossing pairs from resident `start` on: opposite ends of a 6 m path through a random
/// point, heading through it at the same speed. Returns the first resident after them.
fn cross_in_pairs(
    rng: &mut ChaCha8Rng,
    walkers: &mut [Walker],
    config: &People,
    (area, obstacles): (&TrackingArea, &[Obstacle]),
    start: usize,
) -> usize {
    for k in 0..config.crossing_pairs as usize {
        let (a, b) = (start + 2 * k, start + 2 * k + 1);
        if b >= config.start_inside as usize {
            break;
        }
        let c = random_inside(rng, area, 3.5, obstacles);
        let angle = rng.random_range(0.0..std::f64::consts::PI);
        cross_through(walkers, (a, b), c, DVec2::from_angle(angle) * 3.0);
    }
    start + 2 * config.crossing_pairs as usize
}

/// People who stand, from resident `start` on: they start standing.
fn make_standers(rng: &mut ChaCha8Rng, walkers: &mut [Walker], config: &People, start: usize) {
    for w in walkers
        .iter_mut()
        .take(config.start_inside as usize)
        .skip(start)
        .take(config.standers as usize)
    {
        w.stands = true;
        w.pause_left_s = rng.random_range(config.stand_s[0]..=config.stand_s[1]);
    }
}

/// Residents 0 and 1 on opposite sides of the centre, heading through it, so that their
/// paths cross in the middle at about the same time.
fn cross_the_centre(rng: &mut ChaCha8Rng, walkers: &mut [Walker], area: &TrackingArea) {
    let (min, max) = area.bounds_m();
    let c = area.centre_m();
    let half = (max - min).min_element() * 0.35;
    let angle = rng.random_range(0.0..std::f64::consts::PI);
    cross_through(walkers, (0, 1), c, DVec2::from_angle(angle) * half);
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
