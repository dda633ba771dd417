//! The static room: a tiled floor, walls with panels, posters and a door, a ceiling,
//! furniture-like boxes, and ceiling lamps that make specular spots on the floor.

use glam::{DVec2, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::noise::{hash_unit, value_noise};
use super::scenario::{Scene, SceneChange, check_objects};
use crate::rig::Rig;

/// An axis-aligned box standing on the floor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Furniture {
    pub min_m: DVec3,
    pub max_m: DVec3,
    pub rgb: [f64; 3],
}

/// What a ray hit in the static room.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    pub t_m: f64,
    pub point_m: DVec3,
    pub normal: DVec3,
    pub albedo: [f64; 3],
    pub is_floor: bool,
}

pub struct Room {
    config: Scene,
    seed: u64,
    /// Wall planes: x = min.x, x = max.x, y = min.y, y = max.y.
    pub walls_min_m: DVec2,
    pub walls_max_m: DVec2,
    pub furniture: Vec<Furniture>,
    /// Ceiling lamps (specular spots).
    pub lamps_m: Vec<DVec3>,
}

const FURNITURE_COLOURS: [[f64; 3]; 6] = [
    [0.45, 0.30, 0.16],
    [0.30, 0.30, 0.32],
    [0.15, 0.25, 0.45],
    [0.60, 0.58, 0.52],
    [0.25, 0.15, 0.10],
    [0.50, 0.12, 0.10],
];

impl Room {
    pub fn new(config: &Scene, rig: &Rig, lamps: u32, seed: u64) -> Room {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x800F);
        let (area_min, area_max) = rig.area().bounds_m();
        let mut walls_min_m = area_min - DVec2::splat(config.wall_margin_m);
        let mut walls_max_m = area_max + DVec2::splat(config.wall_margin_m);
        for c in rig.cameras() {
            let p = c.centre_m().truncate();
            walls_min_m = walls_min_m.min(p - DVec2::splat(0.4));
            walls_max_m = walls_max_m.max(p + DVec2::splat(0.4));
        }
        // Furniture in the band between the area and the walls, clear of the area.
        let mut furniture = Vec::new();
        let mut attempts = 0;
        while furniture.len() < config.clutter_objects as usize && attempts < 500 {
            attempts += 1;
            let size = DVec3::new(
                rng.random_range(0.4..1.3),
                rng.random_range(0.4..0.9),
                rng.random_range(0.4..1.2),
            );
            let centre = DVec2::new(
                rng.random_range(walls_min_m.x + 0.1..walls_max_m.x - 0.1),
                rng.random_range(walls_min_m.y + 0.1..walls_max_m.y - 0.1),
            );
            let (lo, hi) = (
                centre - size.truncate() / 2.0,
                centre + size.truncate() / 2.0,
            );
            let clear_of_area = hi.x < area_min.x - 0.3
                || lo.x > area_max.x + 0.3
                || hi.y < area_min.y - 0.3
                || lo.y > area_max.y + 0.3;
            let inside_walls = lo.x > walls_min_m.x
                && lo.y > walls_min_m.y
                && hi.x < walls_max_m.x
                && hi.y < walls_max_m.y;
            let clear_of_cameras = rig.cameras().iter().all(|c| {
                let p = c.centre_m().truncate();
                p.x < lo.x - 0.5 || p.x > hi.x + 0.5 || p.y < lo.y - 0.5 || p.y > hi.y + 0.5
            });
            if clear_of_area && inside_walls && clear_of_cameras {
                let rgb = FURNITURE_COLOURS[rng.random_range(0..FURNITURE_COLOURS.len())];
                furniture.push(Furniture {
                    min_m: lo.extend(0.0),
                    max_m: hi.extend(size.z),
                    rgb,
                });
            }
        }
        let lamps_m = (0..lamps)
            .map(|_| {
                DVec3::new(
                    rng.random_range(area_min.x..area_max.x),
                    rng.random_range(area_min.y..area_max.y),
                    config.wall_height_m - 0.05,
                )
            })
            .collect();
        Room {
            config: config.clone(),
            seed,
            walls_min_m,
            walls_max_m,
            furniture,
            lamps_m,
        }
    }

    fn floor_albedo(&self, p: DVec2) -> [f64; 3] {
        let tile = self.config.tile_m;
        let (tx, ty) = ((p.x / tile).floor(), (p.y / tile).floor());
        let (fx, fy) = (p.x / tile - tx, p.y / tile - ty);
        let grout_w = 0.012 / tile;
        let grout = fx < grout_w || fy < grout_w || fx > 1.0 - grout_w || fy > 1.0 - grout_w;
        let tile_var = 0.88 + 0.24 * hash_unit(self.seed, tx as i64 as u64, ty as i64 as u64, 1);
        let speckle = 0.92 + 0.16 * value_noise(self.seed ^ 3, p.x * 25.0, p.y * 25.0);
        let stain = 0.93 + 0.14 * value_noise(self.seed ^ 5, p.x * 0.7, p.y * 0.7);
        let checker = if (tx + ty) as i64 % 2 == 0 { 1.0 } else { 0.9 };
        let k = if grout {
            0.55
        } else {
            tile_var * speckle * stain * checker
        };
        self.config.floor_rgb.map(|c| (c * k).clamp(0.0, 1.0))
    }

    fn wall_albedo(&self, along_m: f64, z: f64, wall: u64) -> [f64; 3] {
        let base = self.config.wall_rgb;
        if z < 0.12 {
            return [0.18, 0.16, 0.14];
        }
        let panel_w = 1.2;
        let panel = (along_m / panel_w).floor();
        let f = along_m / panel_w - panel;
        if !(0.01..=0.99).contains(&f) {
            return base.map(|c| c * 0.7);
        }
        let pick = hash_unit(self.seed, wall, panel as i64 as u64, 11);
        // A door on some panels, a poster on others.
        if pick < 0.12 && z < 2.1 && (0.15..0.85).contains(&f) {
            return [0.40, 0.27, 0.15]
                .map(|c| c * (0.95 + 0.1 * value_noise(self.seed, along_m * 12.0, z * 1.5)));
        }
        if pick > 0.72 && (1.15..1.85).contains(&z) && (0.2..0.8).contains(&f) {
            let hue = hash_unit(self.seed, wall, panel as i64 as u64, 12);
            let stripes = ((z * 9.0).floor() as i64 % 2) as f64;
            let colour = [0.2 + 0.7 * hue, 0.7 - 0.5 * hue, 0.3 + 0.4 * (1.0 - hue)];
            return colour.map(|c| c * (0.75 + 0.25 * stripes));
        }
        let k = 0.94 + 0.1 * value_noise(self.seed ^ wall, along_m * 3.0, z * 3.0);
        base.map(|c| (c * k).clamp(0.0, 1.0))
    }

    /// The nearest static surface along a ray (origin inside the room).
    pub fn trace(&self, origin: DVec3, dir: DVec3) -> Hit {
        let h = self.config.wall_height_m;
        let mut best = Hit {
            t_m: f64::INFINITY,
            point_m: origin,
            normal: DVec3::Z,
            albedo: [0.5; 3],
            is_floor: false,
        };
        if dir.z < -1e-12 {
            let t = -origin.z / dir.z;
            let p = origin + dir * t;
            best = Hit {
                t_m: t,
                point_m: p,
                normal: DVec3::Z,
                albedo: self.floor_albedo(p.truncate()),
                is_floor: true,
            };
        } else if dir.z > 1e-12 {
            let t = (h - origin.z) / dir.z;
            let p = origin + dir * t;
            let lamp = self
                .lamps_m
                .iter()
                .any(|l| (l.truncate() - p.truncate()).length() < 0.25);
            let albedo = if lamp {
                [1.0, 1.0, 0.97]
            } else {
                [0.78, 0.78, 0.76]
            };
            best = Hit {
                t_m: t,
                point_m: p,
                normal: DVec3::NEG_Z,
                albedo,
                is_floor: false,
            };
        }
        let walls = [
            (0usize, self.walls_min_m.x, DVec3::X, 0u64),
            (0, self.walls_max_m.x, DVec3::NEG_X, 1),
            (1, self.walls_min_m.y, DVec3::Y, 2),
            (1, self.walls_max_m.y, DVec3::NEG_Y, 3),
        ];
        for (axis, plane, normal, id) in walls {
            let d = dir[axis];
            if d.abs() < 1e-12 {
                continue;
            }
            let t = (plane - origin[axis]) / d;
            if t > 0.0 && t < best.t_m {
                let p = origin + dir * t;
                if (0.0..=h).contains(&p.z) {
                    let along = if axis == 0 { p.y } else { p.x };
                    best = Hit {
                        t_m: t,
                        point_m: p,
                        normal,
                        albedo: self.wall_albedo(along, p.z, id),
                        is_floor: false,
                    };
                }
            }
        }
        for f in &self.furniture {
            if let Some((t, normal)) = intersect_box(origin, dir, f.min_m, f.max_m)
                && t < best.t_m
            {
                let p = origin + dir * t;
                let grain = 0.9
                    + 0.2
                        * value_noise(self.seed ^ 9, p.x * 8.0 + p.z * 2.0, p.y * 8.0 + p.z * 30.0);
                best = Hit {
                    t_m: t,
                    point_m: p,
                    normal,
                    albedo: f.rgb.map(|c| (c * grain).clamp(0.0, 1.0)),
                    is_floor: false,
                };
            }
        }
        best
    }

    /// Whether the directional light reaches a point (only furniture casts static shadows).
    pub fn sunlit(&self, point: DVec3, to_sun: DVec3) -> bool {
        !self.blocked(point, to_sun, f64::INFINITY)
    }

    /// Whether furniture stands on the ray from `point` along unit `dir` within
    /// `distance_m` (the ray starts just off the surface at `point`).
    fn blocked(&self, point: DVec3, dir: DVec3, distance_m: f64) -> bool {
        let start = point + dir * 1e-4;
        self.furniture.iter().any(|f| {
            intersect_box(start, dir, f.min_m, f.max_m).is_some_and(|(t, _)| t < distance_m)
        })
    }
}

/// A box's floor footprint: its lower and upper corners.
pub type Footprint = (DVec2, DVec2);

/// The room's furniture from a frame on.
pub struct FurnitureState {
    pub first_frame: u32,
    pub furniture: Vec<Furniture>,
    /// Each piece's number as the scenario's changes name it (clutter first, then placed
    /// objects in order).
    pub numbers: Vec<usize>,
}

impl Furniture {
    /// Its footprint on the floor: the lower and upper corners.
    pub fn footprint_m(&self) -> Footprint {
        (self.min_m.truncate(), self.max_m.truncate())
    }

    /// The same box with its footprint centred on `centre_m`.
    fn moved_to(&self, centre_m: DVec2) -> Furniture {
        let half = (self.max_m - self.min_m).truncate() / 2.0;
        Furniture {
            min_m: (centre_m - half).extend(self.min_m.z),
            max_m: (centre_m + half).extend(self.max_m.z),
            rgb: self.rgb,
        }
    }
}

impl Room {
    /// The same room with other furniture.
    pub fn with_furniture(&self, furniture: Vec<Furniture>) -> Room {
        Room {
            config: self.config.clone(),
            seed: self.seed,
            walls_min_m: self.walls_min_m,
            walls_max_m: self.walls_max_m,
            furniture,
            lamps_m: self.lamps_m.clone(),
        }
    }

    /// The furniture over a sequence at `fps` as `changes` make it: the state at frame 0
    /// (changes at 0 s included), then one from the first frame after each later change.
    /// Also the footprints of every object a change puts down, carries or takes away, at
    /// every place it stands: where people must not walk. An error names the change.
    pub fn furniture_states(
        &self,
        changes: &[SceneChange],
        fps: f64,
    ) -> Result<(Vec<FurnitureState>, Vec<Footprint>), (usize, String)> {
        check_objects(changes, self.furniture.len())?;
        let clutter = self.furniture.len();
        let mut objects: Vec<Option<Furniture>> =
            self.furniture.iter().copied().map(Some).collect();
        let placed: Vec<Furniture> = changes
            .iter()
            .filter_map(|c| match *c {
                SceneChange::Place {
                    position_m,
                    size_m,
                    rgb,
                    ..
                } => {
                    let (centre, size) = (DVec2::from(position_m), DVec3::from(size_m));
                    Some(Furniture {
                        min_m: (centre - size.truncate() / 2.0).extend(0.0),
                        max_m: (centre + size.truncate() / 2.0).extend(size.z),
                        rgb,
                    })
                }
                _ => None,
            })
            .collect();
        objects.extend(placed.iter().map(|_| None));
        let mut order: Vec<usize> = (0..changes.len()).collect();
        order.sort_by(|a, b| changes[*a].at_s().total_cmp(&changes[*b].at_s()));
        let place_index = |i: usize| {
            clutter
                + changes[..i]
                    .iter()
                    .filter(|c| matches!(c, SceneChange::Place { .. }))
                    .count()
        };
        let mut touched = Vec::new();
        let mut states: Vec<FurnitureState> = Vec::new();
        let present = |objects: &[Option<Furniture>]| -> (Vec<Furniture>, Vec<usize>) {
            let standing = objects
                .iter()
                .enumerate()
                .filter_map(|(k, o)| o.map(|o| (o, k)));
            standing.unzip()
        };
        let (furniture, numbers) = present(&objects);
        states.push(FurnitureState {
            first_frame: 0,
            furniture,
            numbers,
        });
        for i in order {
            match changes[i] {
                SceneChange::Place { .. } => {
                    let id = place_index(i);
                    objects[id] = Some(placed[id - clutter]);
                    touched.push(placed[id - clutter].footprint_m());
                }
                SceneChange::Remove { object, .. } => {
                    if let Some(f) = objects[object].take() {
                        touched.push(f.footprint_m());
                    }
                }
                SceneChange::Move { object, to_m, .. } => {
                    if let Some(f) = objects[object] {
                        let moved = f.moved_to(DVec2::from(to_m));
                        touched.extend([f.footprint_m(), moved.footprint_m()]);
                        objects[object] = Some(moved);
                    }
                }
            }
            let frame = (changes[i].at_s() * fps - 1e-9).ceil().max(0.0) as u32;
            let (furniture, numbers) = present(&objects);
            match states.last_mut() {
                Some(last) if last.first_frame == frame => {
                    (last.furniture, last.numbers) = (furniture, numbers)
                }
                _ => states.push(FurnitureState {
                    first_frame: frame,
                    furniture,
                    numbers,
                }),
            }
        }
        Ok((states, touched))
    }

    /// Whether nothing of the furniture stands between `point` and a light at `light_m`.
    pub fn reaches(&self, point: DVec3, light_m: DVec3) -> bool {
        let to = light_m - point;
        let distance = to.length();
        if distance < 1e-9 {
            return true;
        }
        !self.blocked(point, to / distance, distance)
    }
}

/// Slab test; the entry distance and the face normal, for rays starting outside.
fn intersect_box(origin: DVec3, dir: DVec3, min: DVec3, max: DVec3) -> Option<(f64, DVec3)> {
    let mut t_near = f64::NEG_INFINITY;
    let mut t_far = f64::INFINITY;
    let mut normal = DVec3::ZERO;
    for axis in 0..3 {
        let d = dir[axis];
        if d.abs() < 1e-12 {
            if origin[axis] < min[axis] || origin[axis] > max[axis] {
                return None;
            }
            continue;
        }
        let (mut t0, mut t1) = (
            (min[axis] - origin[axis]) / d,
            (max[axis] - origin[axis]) / d,
        );
        let mut n = DVec3::ZERO;
        n[axis] = -d.signum();
        if t0 > t1 {
            std::mem::swap(&mut t0, &mut t1);
        }
        if t0 > t_near {
            t_near = t0;
            normal = n;
        }
        t_far = t_far.min(t1);
    }
    (t_near <= t_far && t_near > 0.0).then_some((t_near, normal))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_intersection_returns_the_entry_face() {
        let (t, n) = intersect_box(
            DVec3::new(-2.0, 0.5, 0.5),
            DVec3::X,
            DVec3::ZERO,
            DVec3::ONE,
        )
        .unwrap();
        assert!((t - 2.0).abs() < 1e-12 && n == DVec3::NEG_X);
        assert!(
            intersect_box(
                DVec3::new(-2.0, 1.5, 0.5),
                DVec3::X,
                DVec3::ZERO,
                DVec3::ONE
            )
            .is_none()
        );
    }
}
