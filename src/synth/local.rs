//! Local light in the renderer: lamps (point sources with a floor falloff, shadowed by
//! furniture and people) and windows (a sun patch on the floor and the beam above it,
//! lighting whatever it reaches). Both add light, in units of the scene's nominal light,
//! on top of what [`super::render`] computes for the room as a whole.

use glam::{DVec2, DVec3};

use super::body::Capsule;
use super::lighting::{LightingFrame, LocalLight, inside_convex};
use super::render::FloorShadow;
use super::scenario::{LightEvent, Lighting};
use super::scene::Room;

/// `c` in a lamp's floor falloff `(1 + c (d / r)^2)^(-3/2)`: a point source's shape, half
/// at `d = r`.
const FALLOFF_C: f64 = 0.587_401_051_968_199_5; // 2^(2/3) - 1
/// A surface that faces a source more squarely than the floor there gets at most this
/// many times the floor's light (walls beside a lamp, a body in a low sun).
const MAX_FACING: f64 = 2.0;
/// A person's shadow from a lamp darkens the lamp's light by this much at its core.
const LAMP_SHADOW: f64 = 0.85;

/// The six axis directions the static room's surfaces face.
const AXES: [DVec3; 6] = [
    DVec3::X,
    DVec3::NEG_X,
    DVec3::Y,
    DVec3::NEG_Y,
    DVec3::Z,
    DVec3::NEG_Z,
];

/// What the renderer keeps per pixel of the static room for local light: the surface
/// point, the axis it faces, and which lamps reach it past the furniture.
pub struct LocalView {
    point_m: Vec<[f32; 3]>,
    axis: Vec<u8>,
    /// Bit `k`: the `k`-th lamp of the scenario reaches the point.
    lamps_seen: Vec<u8>,
}

impl LocalView {
    pub fn with_capacity(n: usize) -> LocalView {
        LocalView {
            point_m: Vec::with_capacity(n),
            axis: Vec::with_capacity(n),
            lamps_seen: Vec::with_capacity(n),
        }
    }

    /// Records a traced pixel: where it hit, facing `normal`, and which of `lamps_m` see it.
    pub fn push(&mut self, room: &Room, point_m: DVec3, normal: DVec3, lamps_m: &[DVec3]) {
        let axis = AXES.iter().position(|a| a.dot(normal) > 0.5).unwrap_or(4);
        let mut seen = 0u8;
        for (k, lamp) in lamps_m.iter().enumerate() {
            if room.reaches(point_m, *lamp) {
                seen |= 1 << k;
            }
        }
        self.point_m.push(point_m.as_vec3().to_array());
        self.axis.push(axis as u8);
        self.lamps_seen.push(seen);
    }
}

/// Where the lamps of a lighting timeline stand (they do not move), in event order; `None`
/// where it has neither lamps nor windows (the renderer then keeps nothing for them).
pub fn lamp_positions(lighting: &Lighting) -> Option<Vec<DVec3>> {
    lighting.events.iter().any(LightEvent::is_local).then(|| {
        lighting
            .events
            .iter()
            .filter_map(|e| match e {
                LightEvent::Lamp { position_m, .. } => Some(DVec3::from(*position_m)),
                _ => None,
            })
            .collect()
    })
}

/// A person's shadow on the floor from one lamp: the body's capsules projected from the
/// lamp, darkening its light by [`LAMP_SHADOW`] at the core.
struct LampShadow(FloorShadow);

impl LampShadow {
    fn new(lamp: DVec3, capsules: &[Capsule]) -> LampShadow {
        // A point below the lamp lands on the floor along the ray from the lamp; points
        // higher than two thirds of the lamp's height are taken at that height, which keeps
        // a shadow within three times its distance from below the lamp (and the renderer
        // from shading the whole floor with every body).
        let project = |p: DVec3| {
            let z = p.z.min(lamp.z * (2.0 / 3.0));
            let scale = lamp.z / (lamp.z - z);
            ((lamp + (p.with_z(z) - lamp) * scale).truncate(), scale)
        };
        let segments: Vec<(DVec2, DVec2, f64)> = capsules
            .iter()
            .map(|c| {
                let ((a, sa), (b, sb)) = (project(c.a), project(c.b));
                (a, b, c.radius_m * 0.5 * (sa + sb))
            })
            .collect();
        let (a, _, _) = segments.first().copied().unwrap_or_default();
        LampShadow(FloorShadow::new(segments, a, a))
    }

    /// How much of the lamp's light the person keeps from floor point `p` (0..1).
    fn shade_at(&self, p: DVec2) -> f64 {
        self.0.shade_at(p) * LAMP_SHADOW
    }
}

/// A lamp that is on in this frame, as [`LocalFrame`] shades with it.
struct LitLamp {
    position_m: DVec3,
    radius_m: f64,
    rgb: [f64; 3],
    level: f64,
    /// Its bit in [`LocalView`]'s mask.
    bit: u8,
    /// Every person's shadow from it.
    shadows: Vec<LampShadow>,
}

/// A lamp or a window that is on, in the order of the scenario's events.
enum Lit<'a> {
    Lamp(LitLamp),
    Window {
        corners_m: &'a [DVec2; 4],
        level: f64,
    },
}

/// One frame's local light, ready to shade pixels: the lamps and windows that are on, and
/// per lamp the people's shadows from it.
pub struct LocalFrame<'a> {
    lights: Vec<Lit<'a>>,
    to_sun: DVec3,
    nominal: f64,
}

impl<'a> LocalFrame<'a> {
    /// The lights of `light` that are on, with the shadows of the people's `bodies`.
    pub fn new(light: &'a LightingFrame, bodies: &[&[Capsule]], to_sun: DVec3) -> LocalFrame<'a> {
        let mut lights = Vec::new();
        let mut bit = 0u8;
        for (_, l) in &light.local {
            match *l {
                LocalLight::Lamp {
                    position_m,
                    radius_m,
                    rgb,
                    level,
                } => {
                    if level > 0.0 {
                        lights.push(Lit::Lamp(LitLamp {
                            position_m,
                            radius_m,
                            rgb,
                            level,
                            bit,
                            shadows: bodies
                                .iter()
                                .map(|capsules| LampShadow::new(position_m, capsules))
                                .collect(),
                        }));
                    }
                    bit += 1;
                }
                LocalLight::Window {
                    ref corners_m,
                    level,
                } => {
                    if level > 0.0 {
                        lights.push(Lit::Window { corners_m, level });
                    }
                }
            }
        }
        LocalFrame {
            lights,
            to_sun,
            nominal: light.nominal,
        }
    }

    pub fn is_dark(&self) -> bool {
        self.lights.is_empty()
    }

    /// The light added at static pixel `idx`, per channel: `sun` is the pixel's sun term
    /// (its facing times whether furniture leaves it in the sun), `people_sun_shade` how
    /// much of the sun the people's shadows take from it there (floor only).
    pub fn on_room(
        &self,
        view: &LocalView,
        idx: usize,
        sun: f64,
        people_sun_shade: f64,
    ) -> [f64; 3] {
        let point = DVec3::from(view.point_m[idx].map(f64::from));
        let normal = AXES[view.axis[idx] as usize];
        let mut added = [0.0; 3];
        for light in &self.lights {
            match light {
                Lit::Lamp(lamp) => {
                    if view.lamps_seen[idx] & (1 << lamp.bit) == 0 {
                        continue;
                    }
                    let Some(v) = self.lamp_light(lamp, point, normal) else {
                        continue;
                    };
                    // Shadows are looked for only where the lamp adds a visible amount.
                    let mut keep = 1.0;
                    if point.z.abs() < 1e-3 && v > 1e-3 {
                        for shadow in &lamp.shadows {
                            keep *= 1.0 - shadow.shade_at(point.truncate());
                        }
                    }
                    for (a, c) in added.iter_mut().zip(lamp.rgb) {
                        *a += v * keep * c;
                    }
                }
                Lit::Window { corners_m, level } => {
                    if sun <= 0.0 || !inside_convex(corners_m, self.beam_foot(point)) {
                        continue;
                    }
                    let facing = (sun / self.to_sun.z).min(MAX_FACING);
                    let v = level * self.nominal * facing * (1.0 - people_sun_shade);
                    added.iter_mut().for_each(|a| *a += v);
                }
            }
        }
        added
    }

    /// The light added at a body point facing `normal`.
    pub fn on_body(&self, point: DVec3, normal: DVec3) -> [f64; 3] {
        let mut added = [0.0; 3];
        for light in &self.lights {
            match light {
                Lit::Lamp(lamp) => {
                    if let Some(v) = self.lamp_light(lamp, point, normal) {
                        for (a, c) in added.iter_mut().zip(lamp.rgb) {
                            *a += v * c;
                        }
                    }
                }
                Lit::Window { corners_m, level } => {
                    let facing = normal.dot(self.to_sun).max(0.0) / self.to_sun.z;
                    if facing > 0.0 && inside_convex(corners_m, self.beam_foot(point)) {
                        let v = level * self.nominal * facing.min(MAX_FACING);
                        added.iter_mut().for_each(|a| *a += v);
                    }
                }
            }
        }
        added
    }

    /// Where the sun's ray through `point` meets the floor.
    fn beam_foot(&self, point: DVec3) -> DVec2 {
        (point - self.to_sun * (point.z / self.to_sun.z)).truncate()
    }

    /// `lamp`'s light at `point` facing `normal` (none where it faces away), before its
    /// colour.
    fn lamp_light(&self, lamp: &LitLamp, point: DVec3, normal: DVec3) -> Option<f64> {
        let to_lamp = lamp.position_m - point;
        let distance = to_lamp.length().max(1e-6);
        let facing = normal.dot(to_lamp) / distance;
        if facing <= 0.0 {
            return None;
        }
        // The floor below gets the falloff exactly; other surfaces as they face the lamp
        // compared with the floor there.
        let floor_cos = (to_lamp.z / distance).max(1.0 / MAX_FACING);
        let d = to_lamp.truncate().length() / lamp.radius_m;
        let y = 1.0 + FALLOFF_C * d * d;
        let falloff = 1.0 / (y * y.sqrt());
        Some(lamp.level * self.nominal * falloff * (facing / floor_cos).min(MAX_FACING))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::lighting::lighting_at;
    use crate::synth::render::CameraView;
    use crate::synth::{Scenario, ceiling4_rig, sun_direction};

    #[test]
    fn the_falloff_halves_at_the_radius() {
        let f = |d: f64| {
            let y = 1.0 + FALLOFF_C * d * d;
            1.0 / (y * y.sqrt())
        };
        assert!((f(1.0) - 0.5).abs() < 1e-12);
        assert_eq!(f(0.0), 1.0);
    }

    /// Camera 0's empty-room frame at `t_s` under `events`, and the camera.
    fn render_at(events: Vec<LightEvent>, t_s: f64) -> (Vec<u8>, crate::geometry::Camera) {
        let rig = ceiling4_rig();
        let mut scenario = Scenario::builtin("single").unwrap();
        scenario.lighting.events = events;
        let room = Room::new(&scenario.scene, &rig, 2, 1);
        let to_sun = sun_direction(&scenario.lighting);
        let frame = (t_s * scenario.fps).round() as u32;
        let light = lighting_at(&scenario.lighting, &["a"; 4], 1, frame, scenario.fps);
        let lamps = lamp_positions(&scenario.lighting).unwrap_or_default();
        let camera = rig.cameras()[0].clone();
        let view = CameraView::new(&camera, &room, to_sun, Some(&lamps));
        let mut rgb = Vec::new();
        view.render(&camera, &[], &light, 1.0, 7, &mut rgb);
        (rgb, camera)
    }

    /// The mean of the 5x5 pixels around floor point `p`, per channel.
    fn floor_mean(rgb: &[u8], camera: &crate::geometry::Camera, p: DVec2) -> [f64; 3] {
        let px = camera.project(p.extend(0.0)).expect("in view");
        let w = camera.width_px() as i64;
        let mut sum = [0.0; 3];
        for dy in -2..=2 {
            for dx in -2..=2 {
                let (x, y) = (px.x as i64 + dx, px.y as i64 + dy);
                let i = ((y * w + x) * 3) as usize;
                for c in 0..3 {
                    sum[c] += rgb[i + c] as f64 / 25.0;
                }
            }
        }
        sum
    }

    fn lamp(level: f64, rgb: [f64; 3]) -> LightEvent {
        LightEvent::Lamp {
            start_s: 1.0,
            end_s: Some(3.0),
            position_m: [1.0, 1.0, 2.4],
            radius_m: 1.0,
            level,
            rgb,
            ramp_s: 0.0,
        }
    }

    #[test]
    fn a_lamp_lights_the_floor_below_it_and_not_far_away_in_its_colour_while_on() {
        let (dark, camera) = render_at(vec![], 2.0);
        let (lit, _) = render_at(vec![lamp(0.5, [1.0, 0.8, 0.5])], 2.0);
        let (before, _) = render_at(vec![lamp(0.5, [1.0, 0.8, 0.5])], 0.5);
        let below = DVec2::new(1.0, 1.0);
        let far = DVec2::new(-2.5, -2.5);
        let (d, l) = (
            floor_mean(&dark, &camera, below),
            floor_mean(&lit, &camera, below),
        );
        assert!(l[1] > d[1] + 15.0, "below the lamp: {d:?} -> {l:?}");
        assert!(l[0] - d[0] > l[2] - d[2] + 5.0, "warm: {d:?} -> {l:?}");
        let (d, l) = (
            floor_mean(&dark, &camera, far),
            floor_mean(&lit, &camera, far),
        );
        assert!((l[1] - d[1]).abs() < 4.0, "far away: {d:?} -> {l:?}");
        assert_eq!(before, dark, "off before start_s");
    }

    #[test]
    fn a_window_lights_its_drifting_patch_only() {
        let window = LightEvent::Window {
            start_s: 0.0,
            end_s: None,
            corners_m: [[-1.0, -1.0], [0.0, -1.0], [0.0, 0.0], [-1.0, 0.0]],
            drift_m_s: [0.5, 0.0],
            level: 0.6,
            clouds_hz: 0.0,
        };
        let (dark, camera) = render_at(vec![], 2.0);
        let (lit, _) = render_at(vec![window], 2.0);
        // After 2 s the patch spans x in [0, 1].
        let (inside, left_behind) = (DVec2::new(0.5, -0.5), DVec2::new(-0.5, -0.5));
        let (d, l) = (
            floor_mean(&dark, &camera, inside),
            floor_mean(&lit, &camera, inside),
        );
        assert!(l[1] > d[1] + 15.0, "inside the patch: {d:?} -> {l:?}");
        let (d, l) = (
            floor_mean(&dark, &camera, left_behind),
            floor_mean(&lit, &camera, left_behind),
        );
        assert!((l[1] - d[1]).abs() < 1.0, "where it was: {d:?} -> {l:?}");
    }

    #[test]
    fn a_person_in_the_lamps_light_casts_a_shadow_from_it() {
        use crate::synth::body::Capsule;
        let body = [Capsule {
            a: DVec3::new(0.0, 0.0, 0.1),
            b: DVec3::new(0.0, 0.0, 1.7),
            radius_m: 0.2,
            rgb: [0.5; 3],
            stripes: None,
            cloth: true,
        }];
        let shadow = LampShadow::new(DVec3::new(1.0, 0.0, 2.4), &body);
        // Away from the lamp, behind the person: shaded; towards the lamp: not.
        assert!(shadow.shade_at(DVec2::new(-1.0, 0.0)) > 0.5);
        assert_eq!(shadow.shade_at(DVec2::new(1.0, 0.0)), 0.0);
    }
}
