//! The lighting timeline: what the light and the sensors do in each frame.

use glam::{DVec2, DVec3};

use super::noise::{hash_unit, value_noise};
use super::scenario::{LightEvent, Lighting};

/// The lighting of one frame, as written to `lighting.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct LightingFrame {
    pub frame: u32,
    pub time_s: f64,
    /// Overall light level (1 = the scenario's nominal light), flicker included.
    pub level: f64,
    pub flicker: f64,
    pub ambient: f64,
    pub directional: f64,
    pub colour_temperature_k: f64,
    /// White-balance gains from the colour temperature, green = 1.
    pub rgb_gain: [f64; 3],
    pub specular: f64,
    /// Per camera, in rig order.
    pub camera_gain: Vec<f64>,
    /// Sensor noise at gain 1 (8-bit levels); a camera at gain g gets sqrt(g) times it.
    pub noise_sigma: f64,
    /// The scene's nominal light (ambient plus directional at level 1): the unit of a
    /// local light's level.
    pub nominal: f64,
    /// The lamps and windows, in the order of the scenario's events, with the index of
    /// their event.
    pub local: Vec<(usize, LocalLight)>,
}

/// A lamp or a window in one frame; `level` is the light it adds now (0: off), in units
/// of the scene's nominal light.
#[derive(Clone, Debug, PartialEq)]
pub enum LocalLight {
    Lamp {
        position_m: DVec3,
        radius_m: f64,
        rgb: [f64; 3],
        level: f64,
    },
    /// The sun's patch on the floor now (convex, corners in order).
    Window { corners_m: [DVec2; 4], level: f64 },
}

impl LocalLight {
    pub fn level(&self) -> f64 {
        match self {
            LocalLight::Lamp { level, .. } | LocalLight::Window { level, .. } => *level,
        }
    }
}

/// How far a lamp is on at `t`: rising over `ramp_s` from `start_s`, falling over it from
/// `end_s`; a switch without a ramp.
fn lamp_on(t: f64, start_s: f64, end_s: Option<f64>, ramp_s: f64) -> f64 {
    let edge = |since: f64| {
        if since < 0.0 {
            0.0
        } else if ramp_s > 0.0 {
            (since / ramp_s).min(1.0)
        } else {
            1.0
        }
    };
    edge(t - start_s) * (1.0 - end_s.map_or(0.0, |end| edge(t - end)))
}

/// How much sun gets through the clouds at `t`: 1 without clouds, else fading smoothly
/// between about a fifth and all of it, about `clouds_hz` times a second.
fn through_clouds(seed: u64, index: usize, t: f64, clouds_hz: f64) -> f64 {
    if clouds_hz <= 0.0 {
        return 1.0;
    }
    let n = value_noise(seed ^ 0xC10D ^ index as u64, t * clouds_hz, 0.5);
    let x = ((n - 0.3) / 0.4).clamp(0.0, 1.0);
    0.2 + 0.8 * x * x * (3.0 - 2.0 * x)
}

/// The lamps and windows of `lighting` at `t`.
fn local_lights(lighting: &Lighting, seed: u64, t: f64) -> Vec<(usize, LocalLight)> {
    let mut local = Vec::new();
    for (index, event) in lighting.events.iter().enumerate() {
        match *event {
            LightEvent::Lamp {
                start_s,
                end_s,
                position_m,
                radius_m,
                level,
                rgb,
                ramp_s,
            } => local.push((
                index,
                LocalLight::Lamp {
                    position_m: DVec3::from(position_m),
                    radius_m,
                    rgb,
                    level: level * lamp_on(t, start_s, end_s, ramp_s),
                },
            )),
            LightEvent::Window {
                start_s,
                end_s,
                corners_m,
                drift_m_s,
                level,
                clouds_hz,
            } => {
                let on = t >= start_s && end_s.is_none_or(|end| t < end);
                let shift = DVec2::from(drift_m_s) * (t - start_s).max(0.0);
                local.push((
                    index,
                    LocalLight::Window {
                        corners_m: corners_m.map(|c| DVec2::from(c) + shift),
                        level: if on {
                            level * through_clouds(seed, index, t, clouds_hz)
                        } else {
                            0.0
                        },
                    },
                ))
            }
            _ => {}
        }
    }
    local
}

/// Whether four floor points in order make a convex quadrilateral (either way round).
pub fn is_convex(corners: &[[f64; 2]; 4]) -> bool {
    let p = corners.map(DVec2::from);
    let turns: Vec<f64> = (0..4)
        .map(|i| (p[(i + 1) % 4] - p[i]).perp_dot(p[(i + 2) % 4] - p[(i + 1) % 4]))
        .collect();
    turns.iter().all(|t| *t > 1e-9) || turns.iter().all(|t| *t < -1e-9)
}

/// Whether `q` lies inside the convex quadrilateral `corners` (either way round).
pub fn inside_convex(corners: &[DVec2; 4], q: DVec2) -> bool {
    let side = |i: usize| (corners[(i + 1) % 4] - corners[i]).perp_dot(q - corners[i]);
    let s = [side(0), side(1), side(2), side(3)];
    s.iter().all(|v| *v >= 0.0) || s.iter().all(|v| *v <= 0.0)
}

/// Direction towards the directional light, unit vector.
pub fn sun_direction(lighting: &Lighting) -> DVec3 {
    let (az, el) = (
        lighting.sun_azimuth_deg.to_radians(),
        lighting.sun_elevation_deg.to_radians(),
    );
    DVec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin())
}

fn progress(t: f64, start: f64, end: f64) -> f64 {
    if end <= start {
        return if t >= start { 1.0 } else { 0.0 };
    }
    ((t - start) / (end - start)).clamp(0.0, 1.0)
}

/// The lighting at frame `frame`; flicker draws come from `seed`.
pub fn lighting_at(
    lighting: &Lighting,
    camera_names: &[&str],
    seed: u64,
    frame: u32,
    fps: f64,
) -> LightingFrame {
    let t = frame as f64 / fps;
    let mut level = 1.0;
    let mut flicker = 1.0;
    let mut temperature = lighting.colour_temperature_k;
    let mut gain = vec![1.0; camera_names.len()];
    for (index, event) in lighting.events.iter().enumerate() {
        match event {
            LightEvent::Ramp {
                start_s,
                end_s,
                from,
                to,
            } => {
                if t >= *start_s {
                    level = from + (to - from) * progress(t, *start_s, *end_s);
                }
            }
            LightEvent::Step {
                start_s,
                end_s,
                level: l,
            } => {
                if t >= *start_s && t < *end_s {
                    level = *l;
                }
            }
            LightEvent::Flicker {
                start_s,
                end_s,
                depth,
                rate_hz,
            } => {
                if t >= *start_s && t < *end_s {
                    // Piecewise-constant random dips at about rate_hz, plus a faint 50 Hz beat.
                    let slot = (t * rate_hz.max(0.1)).floor() as u64;
                    let dip = hash_unit(seed ^ 0xF11C, index as u64, slot, 0);
                    let on = hash_unit(seed ^ 0xF11C, index as u64, slot, 1) < 0.5;
                    let beat = 0.03 * (2.0 * std::f64::consts::PI * 2.0 * t).sin();
                    flicker *= 1.0 - if on { depth * dip } else { 0.0 } + beat;
                }
            }
            LightEvent::WhiteBalance {
                start_s,
                end_s,
                to_k,
            } => {
                if t >= *start_s {
                    let from = temperature;
                    temperature = from + (to_k - from) * progress(t, *start_s, *end_s);
                }
            }
            LightEvent::Gain {
                start_s,
                end_s,
                from,
                to,
                camera,
            } => {
                if t >= *start_s {
                    let g = from + (to - from) * progress(t, *start_s, *end_s);
                    for (slot, name) in gain.iter_mut().zip(camera_names) {
                        if camera.as_deref().is_none_or(|c| c == *name) {
                            *slot = g;
                        }
                    }
                }
            }
            LightEvent::Lamp { .. } | LightEvent::Window { .. } => {}
        }
    }
    let light = level * flicker;
    LightingFrame {
        frame,
        time_s: t,
        level: light,
        flicker,
        ambient: lighting.ambient * light,
        directional: lighting.directional * light,
        colour_temperature_k: temperature,
        rgb_gain: white_balance_gains(temperature, lighting.colour_temperature_k),
        specular: lighting.specular_strength * light,
        camera_gain: gain,
        noise_sigma: lighting.noise_sigma,
        nominal: lighting.ambient + lighting.directional,
        local: local_lights(lighting, seed, t),
    }
}

/// RGB of a black body at `kelvin` (Tanner Helland's fit), in [0, 1].
fn black_body_rgb(kelvin: f64) -> [f64; 3] {
    let t = kelvin / 100.0;
    let r = if t <= 66.0 {
        255.0
    } else {
        329.698_727_446 * (t - 60.0).powf(-0.133_204_759_2)
    };
    let g = if t <= 66.0 {
        99.470_802_586_1 * t.ln() - 161.119_568_166_1
    } else {
        288.122_169_528_3 * (t - 60.0).powf(-0.075_514_849_2)
    };
    let b = if t >= 66.0 {
        255.0
    } else if t <= 19.0 {
        0.0
    } else {
        138.517_731_223_1 * (t - 10.0).ln() - 305.044_792_730_7
    };
    [r, g, b].map(|c| (c / 255.0).clamp(0.0, 1.0))
}

/// Gains that tint a scene lit at `kelvin` as a camera white-balanced for `reference_k`
/// would see it; green stays 1.
pub fn white_balance_gains(kelvin: f64, reference_k: f64) -> [f64; 3] {
    let light = black_body_rgb(kelvin);
    let reference = black_body_rgb(reference_k);
    let raw = [0, 1, 2].map(|i| light[i] / reference[i].max(1e-3));
    raw.map(|c| c / raw[1].max(1e-3))
}

/// The header of `lighting.csv`: after the cameras' gains, per lamp its level and per
/// window its level and the centre of its patch, named by their event's index.
pub fn csv_header(camera_names: &[&str], lighting: &Lighting) -> String {
    let mut h = "frame,time_s,level,flicker,ambient,directional,colour_temperature_k,gain_r,gain_g,gain_b,specular,noise_sigma".to_owned();
    for name in camera_names {
        h.push_str(&format!(",camera_gain_{name}"));
    }
    for (i, event) in lighting.events.iter().enumerate() {
        match event {
            LightEvent::Lamp { .. } => h.push_str(&format!(",lamp{i}_level")),
            LightEvent::Window { .. } => {
                h.push_str(&format!(",window{i}_level,window{i}_x_m,window{i}_y_m"))
            }
            _ => {}
        }
    }
    h
}

impl LightingFrame {
    pub fn csv_row(&self) -> String {
        let mut row = format!(
            "{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.1},{:.4},{:.4},{:.4},{:.4},{:.4}",
            self.frame,
            self.time_s,
            self.level,
            self.flicker,
            self.ambient,
            self.directional,
            self.colour_temperature_k,
            self.rgb_gain[0],
            self.rgb_gain[1],
            self.rgb_gain[2],
            self.specular,
            self.noise_sigma
        );
        for g in &self.camera_gain {
            row.push_str(&format!(",{g:.4}"));
        }
        for (_, light) in &self.local {
            row.push_str(&format!(",{:.4}", light.level()));
            if let LocalLight::Window { corners_m, .. } = light {
                let centre = corners_m.iter().sum::<DVec2>() / 4.0;
                row.push_str(&format!(",{:.4},{:.4}", centre.x, centre.y));
            }
        }
        row
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::Scenario;

    #[test]
    fn lights_out_drops_to_a_fifth_and_gain_reacts() {
        let s = Scenario::builtin("lights-out").unwrap();
        let names = ["a", "b"];
        let before = lighting_at(&s.lighting, &names, 1, 10, s.fps);
        let during = lighting_at(&s.lighting, &names, 1, 200, s.fps);
        let after = lighting_at(&s.lighting, &names, 1, 299, s.fps);
        assert_eq!(before.level, 1.0);
        assert!((during.level - 0.2).abs() < 1e-12);
        assert!(during.camera_gain[0] > 2.0);
        assert_eq!(after.level, 1.0);
        assert!((after.camera_gain[1] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_lamp_ramps_on_and_off_and_a_window_drifts_and_fades_with_clouds() {
        let lighting = Lighting {
            events: vec![
                LightEvent::Lamp {
                    start_s: 1.0,
                    end_s: Some(3.0),
                    position_m: [0.0, 0.0, 2.0],
                    radius_m: 1.0,
                    level: 0.8,
                    rgb: [1.0; 3],
                    ramp_s: 0.4,
                },
                LightEvent::Window {
                    start_s: 1.0,
                    end_s: Some(20.0),
                    corners_m: [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
                    drift_m_s: [0.1, -0.2],
                    level: 1.0,
                    clouds_hz: 0.5,
                },
            ],
            ..Lighting::default()
        };
        let at = |t: f64| lighting_at(&lighting, &[], 3, (t * 25.0).round() as u32, 25.0).local;
        let lamp = |t: f64| at(t)[0].1.level();
        assert_eq!(lamp(0.96), 0.0);
        assert!((lamp(1.2) - 0.4).abs() < 1e-9, "half way up the ramp");
        assert!((lamp(2.0) - 0.8).abs() < 1e-9);
        assert!((lamp(3.2) - 0.4).abs() < 1e-9, "half way down");
        assert!(lamp(3.4).abs() < 1e-9, "off");
        let LocalLight::Window { corners_m, .. } = at(11.0)[1].1 else {
            panic!("a window");
        };
        assert!((corners_m[0] - DVec2::new(1.0, -2.0)).length() < 1e-9);
        let levels: Vec<f64> = (40..500)
            .map(|f| at(f as f64 / 25.0)[1].1.level())
            .collect();
        let (lo, hi) = levels
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(a, b), l| (a.min(*l), b.max(*l)));
        assert!(
            lo < 0.5 && hi > 0.9 && lo >= 0.2 - 1e-9,
            "clouds: {lo}..{hi}"
        );
        assert_eq!(at(0.5)[1].1.level(), 0.0, "before start_s");
        let header = csv_header(&[], &lighting);
        assert!(header.ends_with(",lamp0_level,window1_level,window1_x_m,window1_y_m"));
        let row = lighting_at(&lighting, &[], 3, 50, 25.0).csv_row();
        assert_eq!(row.split(',').count(), header.split(',').count());
    }

    #[test]
    fn convexity() {
        assert!(is_convex(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]));
        assert!(is_convex(&[[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]]));
        assert!(!is_convex(&[
            [0.0, 0.0],
            [1.0, 1.0],
            [1.0, 0.0],
            [0.0, 1.0]
        ]));
        let square = [DVec2::ZERO, DVec2::X, DVec2::ONE, DVec2::Y];
        assert!(inside_convex(&square, DVec2::splat(0.5)));
        assert!(!inside_convex(&square, DVec2::new(1.5, 0.5)));
    }

    #[test]
    fn warmer_light_is_redder() {
        let g = white_balance_gains(3200.0, 5200.0);
        assert!(g[0] > 1.0 && g[2] < 1.0 && (g[1] - 1.0).abs() < 1e-12);
        let same = white_balance_gains(5200.0, 5200.0);
        assert!(same.iter().all(|c| (c - 1.0).abs() < 1e-9));
    }
}
