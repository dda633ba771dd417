//! Troubles of one camera at a time: a knock that moves it for good, and defocus, glare
//! and a smudged lens for a while. The rig a synth output writes keeps the calibration
//! from before any knock, as a user's rig file would; `cameras.csv` records each camera's
//! state per frame.

use glam::{DMat3, DVec2, DVec3};
use serde::{Deserialize, Serialize};

use crate::geometry::Camera;

/// The `[cameras]` table of a scenario.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Cameras {
    /// What happens to single cameras, in any order.
    pub events: Vec<CameraEvent>,
}

impl Cameras {
    pub fn is_empty(&self) -> bool {
        self.events.is_empty()
    }
}

/// One camera's trouble. Times are seconds from the first frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum CameraEvent {
    /// The camera is knocked at `at_s` and stays so: `rotation_deg` (yaw, pitch, roll:
    /// about its image's vertical axis, its horizontal axis and its optical axis) is added
    /// to its true pose about its own centre, and `translation_m` to its position.
    Bump {
        camera: String,
        at_s: f64,
        #[serde(deserialize_with = "crate::params::exact")]
        rotation_deg: [f64; 3],
        #[serde(default, deserialize_with = "crate::params::exact")]
        translation_m: [f64; 3],
    },
    /// Defocus: a Gaussian blur of `sigma_px` over the image.
    Blur {
        camera: String,
        start_s: f64,
        end_s: f64,
        sigma_px: f64,
    },
    /// The sun in the lens: a bloom of `level` (in units of the scene's full light)
    /// centred on `centre_px`, fading to nothing at `radius_px`, that washes out colour
    /// where it lies.
    Glare {
        camera: String,
        start_s: f64,
        end_s: f64,
        #[serde(deserialize_with = "crate::params::exact")]
        centre_px: [f64; 2],
        radius_px: f64,
        level: f64,
    },
    /// A smudged lens: contrast pulled towards the image's mean by `amount` (0 clear, 1
    /// flat grey) over the whole image.
    Haze {
        camera: String,
        start_s: f64,
        end_s: f64,
        amount: f64,
    },
}

/// The largest blur, in pixels.
pub const MAX_BLUR_SIGMA_PX: f64 = 20.0;
/// The largest knock: degrees about any axis, metres along any.
pub const MAX_BUMP_DEG: f64 = 45.0;
pub const MAX_BUMP_M: f64 = 2.0;
/// The most camera events a scenario may hold.
pub const MAX_CAMERA_EVENTS: usize = 64;

impl CameraEvent {
    /// The camera it happens to.
    pub fn camera(&self) -> &str {
        match self {
            CameraEvent::Bump { camera, .. }
            | CameraEvent::Blur { camera, .. }
            | CameraEvent::Glare { camera, .. }
            | CameraEvent::Haze { camera, .. } => camera,
        }
    }

    /// When it starts and ends (a knock: from `at_s` on).
    pub fn span_s(&self) -> (f64, f64) {
        match *self {
            CameraEvent::Bump { at_s, .. } => (at_s, f64::INFINITY),
            CameraEvent::Blur { start_s, end_s, .. }
            | CameraEvent::Glare { start_s, end_s, .. }
            | CameraEvent::Haze { start_s, end_s, .. } => (start_s, end_s),
        }
    }

    /// The values a hand-written file could get wrong; `cameras` are the rig's names.
    pub(super) fn validate(&self, cameras: Option<&[&str]>) -> Result<(), String> {
        let (start, end) = self.span_s();
        if !(start.is_finite() && start >= 0.0 && (end == f64::INFINITY || end.is_finite())) {
            return Err("times must be finite and not negative".into());
        }
        if start > end {
            return Err("start_s must not be after end_s".into());
        }
        if let Some(names) = cameras
            && !names.contains(&self.camera())
        {
            return Err(format!(
                "the rig has no camera \"{}\" (it has {})",
                self.camera(),
                names.join(", ")
            ));
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        match self {
            CameraEvent::Bump {
                rotation_deg,
                translation_m,
                ..
            } => {
                if !finite(rotation_deg) || rotation_deg.iter().any(|d| d.abs() > MAX_BUMP_DEG) {
                    return Err(format!(
                        "bump: rotation_deg must be within {MAX_BUMP_DEG} degrees about each axis"
                    ));
                }
                if !finite(translation_m) || translation_m.iter().any(|m| m.abs() > MAX_BUMP_M) {
                    return Err(format!(
                        "bump: translation_m must be within {MAX_BUMP_M} m along each axis"
                    ));
                }
            }
            CameraEvent::Blur { sigma_px, .. } => {
                if !(sigma_px.is_finite() && *sigma_px > 0.0 && *sigma_px <= MAX_BLUR_SIGMA_PX) {
                    return Err(format!(
                        "blur: sigma_px must be within (0, {MAX_BLUR_SIGMA_PX}], not {sigma_px}"
                    ));
                }
            }
            CameraEvent::Glare {
                centre_px,
                radius_px,
                level,
                ..
            } => {
                if !finite(centre_px) || centre_px.iter().any(|c| c.abs() > 1e5) {
                    return Err("glare: centre_px must be finite (within 100000 px)".into());
                }
                if !(radius_px.is_finite() && *radius_px >= 1.0 && *radius_px <= 1e5) {
                    return Err(format!(
                        "glare: radius_px must be within [1, 100000], not {radius_px}"
                    ));
                }
                if !(level.is_finite() && *level > 0.0 && *level <= 10.0) {
                    return Err(format!("glare: level must be within (0, 10], not {level}"));
                }
            }
            CameraEvent::Haze { amount, .. } => {
                if !(amount.is_finite() && (0.0..=1.0).contains(amount)) {
                    return Err(format!("haze: amount must be within [0, 1], not {amount}"));
                }
            }
        }
        Ok(())
    }
}

/// A bloom on the image ([`CameraEvent::Glare`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Glare {
    pub centre_px: DVec2,
    pub radius_px: f64,
    pub level: f64,
}

/// What is wrong with one camera's lens at one frame: nothing by default.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Lens {
    pub blur_sigma_px: f64,
    pub glares: Vec<Glare>,
    pub haze: f64,
}

impl Lens {
    pub fn is_clear(&self) -> bool {
        self.blur_sigma_px == 0.0 && self.glares.is_empty() && self.haze == 0.0
    }
}

/// One camera's state at one frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CameraState {
    /// The knocks so far, summed: yaw, pitch, roll in degrees, and metres.
    pub bump_deg: [f64; 3],
    pub bump_m: [f64; 3],
    /// How many knocks so far (a new one moves the camera again).
    pub bumps: usize,
    pub lens: Lens,
}

impl CameraState {
    /// The state of `camera` at `time_s` under `events`. Blurs and hazes that overlap
    /// take the strongest; glares add up.
    pub fn at(events: &[CameraEvent], camera: &str, time_s: f64) -> CameraState {
        let mut state = CameraState::default();
        for e in events.iter().filter(|e| e.camera() == camera) {
            let (start, end) = e.span_s();
            let on = start <= time_s && time_s < end;
            match e {
                CameraEvent::Bump {
                    rotation_deg,
                    translation_m,
                    ..
                } if on => {
                    for k in 0..3 {
                        state.bump_deg[k] += rotation_deg[k];
                        state.bump_m[k] += translation_m[k];
                    }
                    state.bumps += 1;
                }
                CameraEvent::Blur { sigma_px, .. } if on => {
                    state.lens.blur_sigma_px = state.lens.blur_sigma_px.max(*sigma_px);
                }
                CameraEvent::Glare {
                    centre_px,
                    radius_px,
                    level,
                    ..
                } if on => state.lens.glares.push(Glare {
                    centre_px: DVec2::from(*centre_px),
                    radius_px: *radius_px,
                    level: *level,
                }),
                CameraEvent::Haze { amount, .. } if on => {
                    state.lens.haze = state.lens.haze.max(*amount);
                }
                _ => {}
            }
        }
        state
    }

    /// `camera` (as calibrated) where the knocks have put it.
    pub fn true_camera(&self, camera: &Camera) -> Camera {
        if self.bumps == 0 {
            return camera.clone();
        }
        let [yaw, pitch, roll] = self.bump_deg.map(f64::to_radians);
        // About the camera's own axes: x right, y down the image, z along the view.
        let delta = DMat3::from_rotation_z(roll)
            * DMat3::from_rotation_x(pitch)
            * DMat3::from_rotation_y(yaw);
        let rotation = delta * camera.rotation();
        camera.with_pose(rotation, camera.centre_m() + DVec3::from(self.bump_m))
    }
}

/// The file of a synth output that records each camera's state per frame.
pub const CSV_FILE: &str = "cameras.csv";

/// The header of `cameras.csv`.
pub const CSV_HEADER: &str = "frame,camera,bump_yaw_deg,bump_pitch_deg,bump_roll_deg,bump_x_m,bump_y_m,bump_z_m,blur_sigma_px,glare_level,haze";

/// The rows of `cameras.csv` for frame `frame`: one per camera, in rig order.
pub fn csv_rows(frame: u32, names: &[&str], states: &[CameraState], out: &mut String) {
    use std::fmt::Write;
    for (name, s) in names.iter().zip(states) {
        let glare = s.lens.glares.iter().fold(0.0, |sum, g| sum + g.level);
        let _ = writeln!(
            out,
            "{frame},{name},{},{},{},{},{},{},{},{},{}",
            s.bump_deg[0],
            s.bump_deg[1],
            s.bump_deg[2],
            s.bump_m[0],
            s.bump_m[1],
            s.bump_m[2],
            s.lens.blur_sigma_px,
            glare,
            s.lens.haze
        );
    }
}

/// Applies `lens` to an image of linear colours, `width` pixels a row: defocus first (it
/// blurs the scene), then the glare and the haze that the lens adds over it.
pub fn apply(lens: &Lens, width: usize, linear: &mut [[f64; 3]], scratch: &mut Vec<[f64; 3]>) {
    if lens.blur_sigma_px > 0.0 {
        blur(linear, width, lens.blur_sigma_px, scratch);
    }
    let height = linear.len() / width.max(1);
    for g in &lens.glares {
        let r = g.radius_px.ceil() as i64;
        let (cx, cy) = (g.centre_px.x, g.centre_px.y);
        let rows = (cy.floor() as i64 - r).max(0)..=(cy.ceil() as i64 + r).min(height as i64 - 1);
        for j in rows {
            let cols =
                (cx.floor() as i64 - r).max(0)..=(cx.ceil() as i64 + r).min(width as i64 - 1);
            for i in cols {
                let d2 = ((i as f64 + 0.5 - cx).powi(2) + (j as f64 + 0.5 - cy).powi(2))
                    / (g.radius_px * g.radius_px);
                if d2 >= 1.0 {
                    continue;
                }
                let w = (1.0 - d2) * (1.0 - d2);
                let c = &mut linear[j as usize * width + i as usize];
                let luma = 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2];
                for v in c.iter_mut() {
                    *v = (1.0 - w) * *v + w * luma + w * g.level;
                }
            }
        }
    }
    if lens.haze > 0.0 && !linear.is_empty() {
        let mut mean = [0.0; 3];
        for c in linear.iter() {
            for k in 0..3 {
                mean[k] += c[k];
            }
        }
        let n = linear.len() as f64;
        let a = lens.haze;
        for c in linear.iter_mut() {
            for k in 0..3 {
                c[k] = (1.0 - a) * c[k] + a * mean[k] / n;
            }
        }
    }
}

/// A separable Gaussian blur of `sigma` pixels, edges clamped.
fn blur(image: &mut [[f64; 3]], width: usize, sigma: f64, scratch: &mut Vec<[f64; 3]>) {
    let height = image.len() / width.max(1);
    let radius = (3.0 * sigma).ceil() as i64;
    let mut kernel: Vec<f64> = (-radius..=radius)
        .map(|d| (-(d * d) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let total: f64 = kernel.iter().sum();
    kernel.iter_mut().for_each(|k| *k /= total);
    scratch.clear();
    scratch.resize(image.len(), [0.0; 3]);
    let pass = |from: &[[f64; 3]], to: &mut [[f64; 3]], along_rows: bool| {
        for j in 0..height {
            for i in 0..width {
                let mut sum = [0.0; 3];
                for (t, k) in kernel.iter().enumerate() {
                    let d = t as i64 - radius;
                    let (x, y) = if along_rows {
                        ((i as i64 + d).clamp(0, width as i64 - 1) as usize, j)
                    } else {
                        (i, (j as i64 + d).clamp(0, height as i64 - 1) as usize)
                    };
                    let c = from[y * width + x];
                    for ch in 0..3 {
                        sum[ch] += k * c[ch];
                    }
                }
                to[j * width + i] = sum;
            }
        }
    };
    pass(image, scratch, true);
    pass(scratch, image, false);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_knock_turns_the_camera_about_its_own_centre_and_stays() {
        let rig = crate::synth::ceiling4_rig();
        let camera = &rig.cameras()[0];
        let events = vec![CameraEvent::Bump {
            camera: camera.name().into(),
            at_s: 1.0,
            rotation_deg: [2.0, -1.0, 0.0],
            translation_m: [0.0; 3],
        }];
        assert_eq!(CameraState::at(&events, camera.name(), 0.5).bumps, 0);
        let knocked = CameraState::at(&events, camera.name(), 9.0);
        assert_eq!(knocked.bumps, 1);
        let moved = knocked.true_camera(camera);
        assert!((moved.centre_m() - camera.centre_m()).length() < 1e-9);
        let angle = moved
            .forward_world()
            .angle_between(camera.forward_world())
            .to_degrees();
        assert!((angle - 5f64.sqrt()).abs() < 0.01, "{angle}");
        // Yaw moves the image sideways, pitch up and down.
        let target = camera.floor_point_of_view().unwrap();
        let (before, after) = (
            camera.project(target).unwrap(),
            moved.project(target).unwrap(),
        );
        assert!((after - before).x.abs() > 10.0 && (after - before).y.abs() > 5.0);
        assert_eq!(CameraState::at(&events, "another", 9.0).bumps, 0);
    }

    #[test]
    fn blur_glare_and_haze_do_what_they_say() {
        let (w, h) = (40, 30);
        let mut image: Vec<[f64; 3]> = (0..w * h)
            .map(|i| {
                if i % w < w / 2 {
                    [0.8, 0.2, 0.1]
                } else {
                    [0.1, 0.2, 0.8]
                }
            })
            .collect();
        let original = image.clone();
        let mut scratch = Vec::new();
        apply(&Lens::default(), w, &mut image, &mut scratch);
        assert_eq!(image, original, "a clear lens changes nothing");
        let blurred = Lens {
            blur_sigma_px: 2.0,
            ..Lens::default()
        };
        apply(&blurred, w, &mut image, &mut scratch);
        let edge = |im: &[[f64; 3]]| (im[10 * w + w / 2 - 1][0] - im[10 * w + w / 2][0]).abs();
        assert!(edge(&image) < 0.5 * edge(&original), "the edge softens");
        let total = |im: &[[f64; 3]]| im.iter().map(|c| c[0] + c[1] + c[2]).sum::<f64>();
        assert!((total(&image) - total(&original)).abs() < 1e-6 * total(&original));
        let mut hazed = original.clone();
        apply(
            &Lens {
                haze: 1.0,
                ..Lens::default()
            },
            w,
            &mut hazed,
            &mut scratch,
        );
        assert!(
            hazed.iter().all(|c| (c[0] - hazed[0][0]).abs() < 1e-12),
            "flat grey"
        );
        let mut glared = original.clone();
        apply(
            &Lens {
                glares: vec![Glare {
                    centre_px: DVec2::new(5.0, 5.0),
                    radius_px: 4.0,
                    level: 1.5,
                }],
                ..Lens::default()
            },
            w,
            &mut glared,
            &mut scratch,
        );
        let c = glared[5 * w + 5];
        assert!(
            c.iter().all(|v| *v > 1.4),
            "washed out to white at the centre: {c:?}"
        );
        assert_eq!(
            glared[20 * w + 30],
            original[20 * w + 30],
            "nothing far away"
        );
    }
}
