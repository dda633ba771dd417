//! The lighting timeline: what the light and the sensors do in each frame.

use glam::DVec3;

use super::noise::hash_unit;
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

/// The header of `lighting.csv`.
pub fn csv_header(camera_names: &[&str]) -> String {
    let mut h = "frame,time_s,level,flicker,ambient,directional,colour_temperature_k,gain_r,gain_g,gain_b,specular,noise_sigma".to_owned();
    for name in camera_names {
        h.push_str(&format!(",camera_gain_{name}"));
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
    fn warmer_light_is_redder() {
        let g = white_balance_gains(3200.0, 5200.0);
        assert!(g[0] > 1.0 && g[2] < 1.0 && (g[1] - 1.0).abs() < 1e-12);
        let same = white_balance_gains(5200.0, 5200.0);
        assert!(same.iter().all(|c| (c - 1.0).abs() < 1e-9));
    }
}
