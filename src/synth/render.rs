//! Ray-cast rendering of one camera's view: the static room is traced once per camera,
//! then each frame relights it, adds people's soft shadows and their bodies, applies
//! white balance, camera gain and sensor noise, and quantises to 8-bit sRGB.

use glam::{DVec2, DVec3};

use super::body::{Capsule, intersect_capsule};
use super::camera_events::Lens;
use super::lighting::LightingFrame;
use super::local::{LocalFrame, LocalView};
use super::noise::{gaussian3, hash4, value_noise};
use super::scene::Room;
use crate::geometry::{BoxRegion, Camera, PersonBox};

/// Darkening of the directional light inside a person's shadow.
const SHADOW_STRENGTH: f64 = 0.8;
/// Soft-shadow edge width relative to the limb radius.
const PENUMBRA: f64 = 0.6;
/// Strength and radius of the ambient contact shadow under a person.
const CONTACT_SHADOW: f64 = 0.35;
const CONTACT_RADIUS_M: f64 = 0.35;
/// Phong exponent of the lamps' reflections on the floor.
const SPECULAR_EXPONENT: f64 = 40.0;

/// Entries of the linear-to-sRGB-ish (gamma 2.2) lookup table over [0, 1].
const GAMMA_LUT_SIZE: usize = 1 << 16;

/// Gamma 2.2 encoding scaled to [0, 255], tabulated: `powf` per channel per pixel was most
/// of the renderer's time.
fn gamma_lut() -> &'static [f32] {
    static LUT: std::sync::OnceLock<Vec<f32>> = std::sync::OnceLock::new();
    LUT.get_or_init(|| {
        (0..GAMMA_LUT_SIZE)
            .map(|i| (i as f64 / (GAMMA_LUT_SIZE - 1) as f64).powf(1.0 / 2.2) as f32 * 255.0)
            .collect()
    })
}

/// Brightness variation of cloth at a surface point: broad folds and a fine weave, in
/// body coordinates (angle around the vertical relative to the heading, and height).
fn cloth_texture(person: &PersonRender, normal: DVec3, z_m: f64) -> f64 {
    let around = normal.y.atan2(normal.x) - person.heading_rad;
    let folds = value_noise(person.texture_seed, around * 2.0, z_m * 9.0);
    let weave = value_noise(person.texture_seed ^ 0x5EA7, around * 14.0, z_m * 70.0);
    0.8 + 0.25 * folds + 0.1 * weave
}

/// The per-pixel static scene of one camera, traced once.
pub struct CameraView {
    pub width: usize,
    pub height: usize,
    centre_m: DVec3,
    to_sun: DVec3,
    dirs: Vec<DVec3>,
    albedo: Vec<[f32; 3]>,
    /// max(0, n.L) where the directional light reaches the surface, else 0.
    sun: Vec<f32>,
    depth_m: Vec<f32>,
    /// The floor point seen by the pixel, if it sees the floor.
    floor: Vec<Option<DVec2>>,
    /// Geometric specular term of the lamps (times the frame's specular strength).
    specular: Vec<f32>,
    /// Per pixel, what local light needs (only where the scenario has lamps or windows).
    local: Option<LocalView>,
}

/// The buffers a troubled lens needs ([`CameraView::render_through`]), kept between
/// frames.
#[derive(Default)]
pub struct LensBuffers {
    linear: Vec<[f64; 3]>,
    scratch: Vec<[f64; 3]>,
}

/// One person in one frame, as the renderer needs it.
pub struct PersonRender {
    pub position_m: DVec2,
    pub height_m: f64,
    /// Walking direction, radians: cloth texture is fixed to the body, not to the world.
    pub heading_rad: f64,
    /// Seeds the person's cloth texture.
    pub texture_seed: u64,
    pub capsules: Vec<Capsule>,
    /// Floor shadows of the capsules from the sun, bounded to include the contact shadow.
    shadow: FloorShadow,
}

/// Soft shadows of capsules on the floor: 2D segments with radii, and bounds outside of
/// which nothing is shaded.
pub(super) struct FloorShadow {
    pub segments: Vec<(DVec2, DVec2, f64)>,
    pub min: DVec2,
    pub max: DVec2,
}

impl FloorShadow {
    /// Bounds around `segments` wide enough for their penumbra, and at least `min`..`max`.
    pub fn new(segments: Vec<(DVec2, DVec2, f64)>, mut min: DVec2, mut max: DVec2) -> FloorShadow {
        for (a, b, r) in &segments {
            let margin = DVec2::splat(r * (1.0 + PENUMBRA));
            min = min.min(a.min(*b) - margin);
            max = max.max(a.max(*b) + margin);
        }
        FloorShadow { segments, min, max }
    }

    /// Whether floor point `p` is outside the bounds.
    fn clear_at(&self, p: DVec2) -> bool {
        p.x < self.min.x || p.y < self.min.y || p.x > self.max.x || p.y > self.max.y
    }

    /// How dark the shadow is at floor point `p` inside the bounds (0..1).
    fn shade_within(&self, p: DVec2) -> f64 {
        let mut shade: f64 = 0.0;
        for (a, b, r) in &self.segments {
            let ab = *b - *a;
            let s = if ab.length_squared() > 1e-12 {
                ((p - *a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let d = (p - (*a + ab * s)).length();
            let (inner, outer) = (r * (1.0 - PENUMBRA * 0.5), r * (1.0 + PENUMBRA));
            let x = ((outer - d) / (outer - inner)).clamp(0.0, 1.0);
            shade = shade.max(x * x * (3.0 - 2.0 * x));
        }
        shade
    }

    /// How dark the shadow is at floor point `p` (0..1).
    pub fn shade_at(&self, p: DVec2) -> f64 {
        if self.clear_at(p) {
            0.0
        } else {
            self.shade_within(p)
        }
    }
}

impl PersonRender {
    pub fn new(
        position_m: DVec2,
        height_m: f64,
        heading_rad: f64,
        texture_seed: u64,
        capsules: Vec<Capsule>,
        to_sun: DVec3,
    ) -> Self {
        let project = |p: DVec3| (p - to_sun * (p.z / to_sun.z)).truncate();
        let shadow_segments: Vec<(DVec2, DVec2, f64)> = capsules
            .iter()
            .map(|c| (project(c.a), project(c.b), c.radius_m))
            .collect();
        let contact = DVec2::splat(CONTACT_RADIUS_M * 2.5);
        let shadow = FloorShadow::new(shadow_segments, position_m - contact, position_m + contact);
        PersonRender {
            position_m,
            height_m,
            heading_rad,
            texture_seed,
            capsules,
            shadow,
        }
    }

    /// Shadow darkening at a floor point: directional (0..1) and ambient contact (0..1).
    fn shadow_at(&self, p: DVec2) -> (f64, f64) {
        if self.shadow.clear_at(p) {
            return (0.0, 0.0);
        }
        let shade = self.shadow.shade_within(p);
        let d2 = (p - self.position_m).length_squared();
        let contact = CONTACT_SHADOW * (-d2 / (2.0 * CONTACT_RADIUS_M * CONTACT_RADIUS_M)).exp();
        (shade, contact)
    }
}

impl CameraView {
    /// The static room as `camera` sees it; with `lamps_m` (the scenario has lamps or
    /// windows) also what their light needs.
    pub fn new(
        camera: &Camera,
        room: &Room,
        to_sun: DVec3,
        lamps_m: Option<&[DVec3]>,
    ) -> CameraView {
        let (width, height) = (camera.width_px() as usize, camera.height_px() as usize);
        let n = width * height;
        let centre_m = camera.centre_m();
        let mut view = CameraView {
            width,
            height,
            centre_m,
            to_sun,
            dirs: Vec::with_capacity(n),
            albedo: Vec::with_capacity(n),
            sun: Vec::with_capacity(n),
            depth_m: Vec::with_capacity(n),
            floor: Vec::with_capacity(n),
            specular: Vec::with_capacity(n),
            local: lamps_m.map(|_| LocalView::with_capacity(n)),
        };
        for j in 0..height {
            for i in 0..width {
                let (_, dir) = camera.ray(DVec2::new(i as f64, j as f64));
                let hit = room.trace(centre_m, dir);
                let lambert = hit.normal.dot(to_sun).max(0.0);
                let sun = if lambert > 0.0 && room.sunlit(hit.point_m, to_sun) {
                    lambert
                } else {
                    0.0
                };
                let mut spec = 0.0;
                if hit.is_floor {
                    let to_eye = -dir;
                    for lamp in &room.lamps_m {
                        let to_lamp = (*lamp - hit.point_m).normalize();
                        let half = (to_lamp + to_eye).normalize();
                        spec += half.z.max(0.0).powf(SPECULAR_EXPONENT);
                    }
                }
                view.dirs.push(dir);
                view.albedo.push(hit.albedo.map(|c| c as f32));
                view.sun.push(sun as f32);
                view.depth_m.push(hit.t_m as f32);
                view.floor
                    .push(hit.is_floor.then(|| hit.point_m.truncate()));
                view.specular.push(spec as f32);
                if let (Some(local), Some(lamps)) = (&mut view.local, lamps_m) {
                    local.push(room, hit.point_m, hit.normal, lamps);
                }
            }
        }
        view
    }

    /// Renders one frame into `rgb` (8-bit sRGB, row-major, 3 bytes per pixel).
    /// `noise_key` seeds the sensor noise for this camera and frame.
    #[cfg(test)]
    pub fn render(
        &self,
        camera: &Camera,
        people: &[PersonRender],
        light: &LightingFrame,
        camera_gain: f64,
        noise_key: u64,
        rgb: &mut Vec<u8>,
    ) {
        self.render_through(
            camera,
            (people, light, camera_gain, noise_key),
            (&Lens::default(), &mut LensBuffers::default()),
            rgb,
        )
    }

    /// [`Self::render`] through `lens`: the scene's light in linear colour, then what the
    /// lens does to it, then the sensor's gain and noise.
    pub fn render_through(
        &self,
        camera: &Camera,
        (people, light, camera_gain, noise_key): (&[PersonRender], &LightingFrame, f64, u64),
        (lens, buffers): (&Lens, &mut LensBuffers),
        rgb: &mut Vec<u8>,
    ) {
        rgb.clear();
        rgb.resize(self.width * self.height * 3, 0);
        let rects = person_rects(camera, people);
        let frame = self.local.as_ref().map(|view| {
            let bodies: Vec<&[Capsule]> = people.iter().map(|p| p.capsules.as_slice()).collect();
            (LocalFrame::new(light, &bodies, self.to_sun), view)
        });
        let local = frame
            .as_ref()
            .filter(|(frame, _)| !frame.is_dark())
            .map(|(frame, view)| (frame, *view));
        // Gain amplifies the sensor's noise along with its signal.
        let sigma = (light.noise_sigma * camera_gain.max(0.0).sqrt()) as f32;
        let shade = |i: usize, j: usize| {
            let idx = j * self.width + i;
            let mut colour = self.room_colour(idx, people, light, local);
            self.shade_people(
                (i as u32, j as u32),
                idx,
                (people, &rects),
                (light, local.map(|(f, _)| f)),
                &mut colour,
            );
            colour
        };
        let sensor = |idx: usize, colour: [f64; 3], rgb: &mut [u8]| {
            let noise = gaussian3(hash4(noise_key, idx as u64, 0, 0));
            encode(
                colour,
                camera_gain,
                sigma,
                noise,
                &mut rgb[idx * 3..idx * 3 + 3],
            );
        };
        if lens.is_clear() {
            for j in 0..self.height {
                for i in 0..self.width {
                    sensor(j * self.width + i, shade(i, j), rgb);
                }
            }
            return;
        }
        let linear = &mut buffers.linear;
        linear.clear();
        for j in 0..self.height {
            for i in 0..self.width {
                linear.push(shade(i, j));
            }
        }
        super::camera_events::apply(lens, self.width, linear, &mut buffers.scratch);
        for (idx, colour) in linear.iter().enumerate() {
            sensor(idx, *colour, rgb);
        }
    }

    /// The room's linear colour at pixel `idx`: ambient, sun and lamp highlights, the
    /// floor darkened by the people's shadows.
    fn room_colour(
        &self,
        idx: usize,
        people: &[PersonRender],
        light: &LightingFrame,
        local: Option<(&LocalFrame, &LocalView)>,
    ) -> [f64; 3] {
        let albedo = self.albedo[idx];
        let wb = light.rgb_gain;
        let mut ambient = light.ambient;
        let mut direct = light.directional * self.sun[idx] as f64;
        let mut specular = light.specular * self.specular[idx] as f64;
        let mut sun_shade = 0.0;
        if let Some(p) = self.floor[idx] {
            let (mut shade, mut contact): (f64, f64) = (0.0, 0.0);
            for person in people {
                let (s, c) = person.shadow_at(p);
                shade = shade.max(s);
                contact = contact.max(c);
            }
            direct *= 1.0 - SHADOW_STRENGTH * shade;
            ambient *= 1.0 - contact;
            specular *= 1.0 - shade;
            sun_shade = shade;
        }
        let mut colour = [0.0f64; 3];
        for c in 0..3 {
            colour[c] = albedo[c] as f64 * (ambient + direct) * wb[c] + specular;
        }
        if let Some((frame, view)) = local {
            let added = frame.on_room(view, idx, self.sun[idx] as f64, sun_shade);
            for c in 0..3 {
                colour[c] += albedo[c] as f64 * added[c] * wb[c];
            }
        }
        colour
    }

    /// Replaces `colour` at pixel `(iu, jv)` (index `idx`) with the nearest body part in
    /// front of the room, if any: people whose screen rectangle misses the pixel are
    /// skipped.
    fn shade_people(
        &self,
        (iu, jv): (u32, u32),
        idx: usize,
        (people, rects): (&[PersonRender], &[Option<ScreenRect>]),
        (light, local): (&LightingFrame, Option<&LocalFrame>),
        colour: &mut [f64; 3],
    ) {
        let (to_sun, wb) = (self.to_sun, light.rgb_gain);
        let mut nearest = self.depth_m[idx] as f64;
        for (person, rect) in people.iter().zip(rects) {
            let Some((u0, v0, u1, v1)) = *rect else {
                continue;
            };
            if iu < u0 || iu >= u1 || jv < v0 || jv >= v1 {
                continue;
            }
            for capsule in &person.capsules {
                if let Some((t, normal)) = intersect_capsule(self.centre_m, self.dirs[idx], capsule)
                    && t < nearest
                {
                    nearest = t;
                    let lambert = normal.dot(to_sun).max(0.0);
                    // A little light from below and behind (wrap) keeps bodies from going flat.
                    let wrap = 0.25 * (1.0 - normal.dot(-self.dirs[idx]).abs());
                    let shading = light.ambient * (0.85 + 0.15 * normal.z)
                        + light.directional * (lambert + wrap);
                    let hit = self.centre_m + self.dirs[idx] * t;
                    let base = capsule.albedo_at(hit.z);
                    let weave = if capsule.cloth {
                        cloth_texture(person, normal, hit.z)
                    } else {
                        1.0
                    };
                    let added = local.map_or([0.0; 3], |f| f.on_body(hit, normal));
                    for c in 0..3 {
                        colour[c] = base[c] * weave * (shading + added[c]) * wb[c];
                    }
                }
            }
        }
    }
}

/// Columns and rows on screen: start inclusive, end exclusive.
type ScreenRect = (u32, u32, u32, u32);

/// Each person's screen rectangle (columns and rows, start inclusive, end exclusive),
/// from a generous box around the body; `None` where it is out of view.
fn person_rects(camera: &Camera, people: &[PersonRender]) -> Vec<Option<ScreenRect>> {
    let body_box = |h: f64| PersonBox {
        size_x_m: 1.3,
        size_y_m: 1.3,
        height_m: h + 0.05,
    };
    people
        .iter()
        .map(
            |p| match body_box(p.height_m).project(camera, p.position_m.extend(0.0)) {
                BoxRegion::InImage { clipped, .. } => {
                    let (cols, rows) = clipped.pixel_ranges();
                    let pad = 3;
                    Some((
                        cols.start.saturating_sub(pad),
                        rows.start.saturating_sub(pad),
                        cols.end + pad,
                        rows.end + pad,
                    ))
                }
                _ => None,
            },
        )
        .collect()
}

/// One pixel's linear `colour` through the camera's gain, gamma and sensor noise (`noise`
/// standard normal, scaled by `sigma` grey levels) into 8-bit sRGB.
fn encode(colour: [f64; 3], camera_gain: f64, sigma: f32, noise: [f32; 3], out: &mut [u8]) {
    let lut = gamma_lut();
    for c in 0..3 {
        let linear = (colour[c] * camera_gain).clamp(0.0, 1.0);
        let encoded = lut[(linear * (GAMMA_LUT_SIZE - 1) as f64 + 0.5) as usize];
        // Shot noise grows with the signal, read noise does not.
        let s = sigma * (0.6 + 0.4 * (encoded / 128.0).sqrt());
        // Non-negative after the clamp, so adding 0.5 and truncating rounds.
        out[c] = ((encoded + s * noise[c]).clamp(0.0, 255.0) + 0.5) as u8;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::body::Capsule;
    use crate::synth::{Scenario, ceiling4_rig, sun_direction};

    /// The ceiling rig, the `single` scenario and its room.
    fn single_room() -> (crate::rig::Rig, Scenario, Room) {
        let rig = ceiling4_rig();
        let scenario = Scenario::builtin("single").unwrap();
        let room = Room::new(&scenario.scene, &rig, 2, 1);
        (rig, scenario, room)
    }

    #[test]
    fn furniture_hides_the_person_behind_it() {
        let (rig, scenario, room) = single_room();
        let camera = &rig.cameras()[0];
        let to_sun = sun_direction(&scenario.lighting);
        let light = crate::synth::lighting_at(&scenario.lighting, &["a"; 4], 1, 0, 25.0);
        // A red person 1.5 m beyond a tall blue box, on the line from the camera.
        let eye = camera.centre_m().truncate();
        let towards = (DVec2::ZERO - eye).normalize();
        let (box_at, person_at) = (eye + towards * 2.5, eye + towards * 4.0);
        let body = Capsule {
            a: person_at.extend(0.3),
            b: person_at.extend(1.6),
            radius_m: 0.25,
            rgb: [0.8, 0.05, 0.05],
            stripes: None,
            cloth: false,
        };
        let person = PersonRender::new(person_at, 1.7, 0.0, 1, vec![body], to_sun);
        let pixel = camera.project(person_at.extend(1.0)).unwrap();
        let colour = |room: &Room| {
            let view = CameraView::new(camera, room, to_sun, None);
            let mut rgb = Vec::new();
            view.render(
                camera,
                std::slice::from_ref(&person),
                &light,
                1.0,
                3,
                &mut rgb,
            );
            let i = (pixel.y as usize * view.width + pixel.x as usize) * 3;
            [rgb[i], rgb[i + 1], rgb[i + 2]]
        };
        let open = colour(&room);
        assert!(open[0] > open[2] + 40, "the person is seen: {open:?}");
        let mut furniture = room.furniture.clone();
        furniture.push(crate::synth::scene::Furniture {
            min_m: (box_at - DVec2::splat(0.3)).extend(0.0),
            max_m: (box_at + DVec2::splat(0.3)).extend(2.2),
            rgb: [0.1, 0.2, 0.8],
        });
        let hidden = colour(&room.with_furniture(furniture));
        assert!(
            hidden[2] > hidden[0] + 40,
            "the box hides the person: {hidden:?}"
        );
    }

    #[test]
    fn traced_surfaces_project_back_to_their_pixels() {
        // The renderer sees through the same lens model the tracker projects with: the
        // surface a pixel's ray hits must project to that pixel, corners included, where
        // the distortion is strongest.
        let (rig, scenario, room) = single_room();
        let camera = &rig.cameras()[0];
        let view = CameraView::new(camera, &room, sun_direction(&scenario.lighting), None);
        let mut worst: f64 = 0.0;
        for j in (0..view.height).step_by(53).chain([view.height - 1]) {
            for i in (0..view.width).step_by(47).chain([view.width - 1]) {
                let idx = j * view.width + i;
                let hit = view.centre_m + view.dirs[idx] * view.depth_m[idx] as f64;
                let back = camera.project(hit).unwrap();
                worst = worst.max((back - DVec2::new(i as f64, j as f64)).length());
            }
        }
        assert!(
            worst < 0.05,
            "a traced point lands {worst} px from its pixel"
        );
    }
}
