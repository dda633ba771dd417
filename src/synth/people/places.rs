//! Where people start, wander to, come in and go out: random points of the tracking area,
//! and points just outside its bounding rectangle (doorways or anywhere along an edge).
//!
//! Floor coordinates in metres, in the rig's world frame.

use glam::DVec2;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::PERSONAL_SPACE_M;
use crate::rig::TrackingArea;

/// Residents start at least this far from each other where the area allows.
const START_APART_M: f64 = PERSONAL_SPACE_M;
/// A person who leaves is removed this far outside the area's bounds.
pub(super) const EXIT_MARGIN_M: f64 = 1.2;

/// How far people keep their centre from furniture: a body's half width and a little.
pub(super) const FURNITURE_CLEARANCE_M: f64 = 0.35;

/// A footprint on the floor people keep out of: a box's, grown by
/// [`FURNITURE_CLEARANCE_M`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obstacle {
    pub min_m: DVec2,
    pub max_m: DVec2,
}

impl Obstacle {
    /// The obstacle a box with footprint `min_m`..`max_m` makes.
    pub fn around((min_m, max_m): (DVec2, DVec2)) -> Obstacle {
        let grow = DVec2::splat(FURNITURE_CLEARANCE_M);
        Obstacle {
            min_m: min_m - grow,
            max_m: max_m + grow,
        }
    }

    pub fn contains(&self, p: DVec2) -> bool {
        p.x > self.min_m.x && p.y > self.min_m.y && p.x < self.max_m.x && p.y < self.max_m.y
    }
}

/// Whether `p` is outside every obstacle.
pub(super) fn clear_of(obstacles: &[Obstacle], p: DVec2) -> bool {
    !obstacles.iter().any(|o| o.contains(p))
}

/// A random point inside, clear of `obstacles`, at least [`START_APART_M`] from every point
/// of `placed` where one is found in a few hundred draws (else the farthest found).
pub(super) fn random_apart(
    rng: &mut ChaCha8Rng,
    area: &TrackingArea,
    (margin_m, obstacles): (f64, &[Obstacle]),
    placed: &[DVec2],
) -> DVec2 {
    let clearance = |p: DVec2| {
        placed
            .iter()
            .map(|q| q.distance(p))
            .fold(f64::INFINITY, f64::min)
    };
    let mut best = random_inside(rng, area, margin_m, obstacles);
    for _ in 0..300 {
        if clearance(best) >= START_APART_M {
            break;
        }
        let p = random_inside(rng, area, margin_m, obstacles);
        if clearance(p) > clearance(best) {
            best = p;
        }
    }
    best
}

/// A random point of the area at least `margin_m` inside its bounding rectangle and clear of
/// `obstacles`, where one is found in a thousand draws (else the centre).
pub(super) fn random_inside(
    rng: &mut ChaCha8Rng,
    area: &TrackingArea,
    margin_m: f64,
    obstacles: &[Obstacle],
) -> DVec2 {
    let (min, max) = area.bounds_m();
    let (lo, hi) = (min + DVec2::splat(margin_m), max - DVec2::splat(margin_m));
    for _ in 0..1000 {
        let p = DVec2::new(
            rng.random_range(lo.x..=hi.x.max(lo.x)),
            rng.random_range(lo.y..=hi.y.max(lo.y)),
        );
        if area.contains(p) && clear_of(obstacles, p) {
            return p;
        }
    }
    area.centre_m()
}

/// Where people come in and go out: `out_m` outside one of the `doors` doorways, or,
/// without doors, anywhere along an edge of the bounding rectangle.
pub(super) fn edge_or_door(
    rng: &mut ChaCha8Rng,
    doors: u32,
    min: DVec2,
    max: DVec2,
    out_m: f64,
) -> DVec2 {
    if doors > 0 {
        door_point(rng, doors, min, max, out_m)
    } else {
        edge_point(rng, min, max, out_m)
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

/// A point `out_m` outside a random edge of the bounding rectangle, away from its corners.
fn edge_point(rng: &mut ChaCha8Rng, min: DVec2, max: DVec2, out_m: f64) -> DVec2 {
    let along = rng.random_range(0.15..0.85);
    match rng.random_range(0..4) {
        0 => DVec2::new(min.x + along * (max.x - min.x), min.y - out_m),
        1 => DVec2::new(min.x + along * (max.x - min.x), max.y + out_m),
        2 => DVec2::new(min.x - out_m, min.y + along * (max.y - min.y)),
        _ => DVec2::new(max.x + out_m, min.y + along * (max.y - min.y)),
    }
}
