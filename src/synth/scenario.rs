//! Scenario description: every knob of the synthetic world, as TOML.
//!
//! A scenario plus a seed determines the output completely. The built-in scenarios are
//! listed in [`super::builtin::BUILTIN`]; `fixtures/scenario-example.toml` documents the file format.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::SynthError;

use crate::files::FileError;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    /// Seed used when the command line gives none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// `"builtin:ceiling4"` or a path to a rig file (relative to the scenario file).
    #[serde(default = "default_rig")]
    pub rig: String,
    #[serde(default = "default_fps")]
    pub fps: f64,
    /// Frames rendered when the command line does not say.
    #[serde(default = "default_frames")]
    pub frames: u32,
    /// Empty-scene frames for background training.
    #[serde(default = "default_background_frames")]
    pub background_frames: u32,
    pub people: People,
    #[serde(default)]
    pub scene: Scene,
    #[serde(default)]
    pub lighting: Lighting,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct People {
    /// People present in the area from the first frame.
    pub start_inside: u32,
    /// People who walk in through an edge later, and leave again.
    #[serde(default)]
    pub visitors: u32,
    /// Seconds between visitors' entries.
    #[serde(default = "default_visitor_interval")]
    pub visitor_interval_s: f64,
    /// Whether people who start inside eventually leave through an edge.
    #[serde(default)]
    pub residents_leave: bool,
    /// Pairs (of the people starting inside) that walk side by side.
    #[serde(default)]
    pub side_by_side_pairs: u32,
    /// Make the first two people cross the middle of the area at the same time.
    #[serde(default)]
    pub crossing: bool,
    /// Dress people in pairs of near-identical clothes.
    #[serde(default)]
    pub similar_clothes: bool,
    /// Dress one person in colours close to the floor's and walls'.
    #[serde(default)]
    pub camouflage: bool,
    #[serde(default = "default_speed")]
    #[serde(deserialize_with = "crate::params::exact")]
    pub speed_m_s: [f64; 2],
    #[serde(default = "default_height")]
    #[serde(deserialize_with = "crate::params::exact")]
    pub height_m: [f64; 2],
    /// Probability of pausing at a waypoint, and the pause length range.
    #[serde(default = "default_pause_probability")]
    pub pause_probability: f64,
    #[serde(default = "default_pause")]
    #[serde(deserialize_with = "crate::params::exact")]
    pub pause_s: [f64; 2],
    /// Doorways spread evenly around the area's edges: with any, visitors come in and
    /// leavers go out through them (within half a metre), not anywhere along an edge.
    #[serde(default)]
    pub doors: u32,
    /// Groups of three (of the people starting inside, after the pairs) that walk abreast.
    #[serde(default)]
    pub groups_of_three: u32,
    /// Pairs (of the people starting inside, after the groups) set on paths that cross
    /// at a random point at about the same time.
    #[serde(default)]
    pub crossing_pairs: u32,
    /// People (starting inside, after the crossing pairs) who stand still for long
    /// spells: at the start and at every waypoint, for `stand_s`.
    #[serde(default)]
    pub standers: u32,
    #[serde(default = "default_stand")]
    #[serde(deserialize_with = "crate::params::exact")]
    pub stand_s: [f64; 2],
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Scene {
    /// Floor tile edge, metres.
    pub tile_m: f64,
    /// Base floor and wall colours, linear RGB in [0, 1].
    #[serde(deserialize_with = "crate::params::exact")]
    pub floor_rgb: [f64; 3],
    #[serde(deserialize_with = "crate::params::exact")]
    pub wall_rgb: [f64; 3],
    /// Distance from the tracking area's bounds to the walls, metres.
    pub wall_margin_m: f64,
    pub wall_height_m: f64,
    /// Furniture-like boxes placed between the area and the walls.
    pub clutter_objects: u32,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Lighting {
    /// Ambient and directional intensities at level 1.
    pub ambient: f64,
    pub directional: f64,
    /// Direction towards the directional light: azimuth and elevation in degrees.
    pub sun_azimuth_deg: f64,
    pub sun_elevation_deg: f64,
    /// Colour temperature at the start, kelvin.
    pub colour_temperature_k: f64,
    /// Ceiling lamps that make bright specular spots on the floor, and their strength.
    pub specular_spots: u32,
    pub specular_strength: f64,
    /// Sensor noise standard deviation at gain 1, in 8-bit grey levels.
    pub noise_sigma: f64,
    /// Changes over time, applied in order.
    #[serde(default)]
    pub events: Vec<LightEvent>,
}

/// One change in the lighting timeline. Times are seconds from the first frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum LightEvent {
    /// The light level moves linearly from `from` to `to` between the two times.
    Ramp {
        start_s: f64,
        end_s: f64,
        from: f64,
        to: f64,
    },
    /// The light level jumps to `level` at `start_s` and back to 1 at `end_s`.
    Step {
        start_s: f64,
        end_s: f64,
        level: f64,
    },
    /// The level flickers randomly by up to `depth` (a fraction) at about `rate_hz`.
    Flicker {
        start_s: f64,
        end_s: f64,
        depth: f64,
        rate_hz: f64,
    },
    /// The colour temperature moves linearly to `to_k` between the two times.
    WhiteBalance { start_s: f64, end_s: f64, to_k: f64 },
    /// Camera gain moves linearly from `from` to `to` (all cameras unless one is named).
    Gain {
        start_s: f64,
        end_s: f64,
        from: f64,
        to: f64,
        #[serde(default)]
        camera: Option<String>,
    },
    /// A local light at `position_m`, on from `start_s` (until `end_s`, if given), taking
    /// `ramp_s` to go from off to full and back. Below it the floor gets `level` times the
    /// scene's nominal light (ambient plus directional) in addition, half that at
    /// `radius_m` from the point below it, and less further out, as a point source would.
    Lamp {
        start_s: f64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        end_s: Option<f64>,
        #[serde(deserialize_with = "crate::params::exact")]
        position_m: [f64; 3],
        radius_m: f64,
        level: f64,
        #[serde(default = "white", deserialize_with = "crate::params::exact")]
        rgb: [f64; 3],
        #[serde(default)]
        ramp_s: f64,
    },
    /// Sunlight through a window: a patch on the floor, `corners_m` at `start_s` (a convex
    /// quadrilateral), drifting at `drift_m_s`, adding `level` times the scene's nominal
    /// light inside it, and on whatever of people and furniture the beam reaches there. With
    /// `clouds_hz` above 0 it fades in and out about that often.
    Window {
        start_s: f64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        end_s: Option<f64>,
        #[serde(deserialize_with = "crate::params::exact_rows")]
        corners_m: [[f64; 2]; 4],
        #[serde(default, deserialize_with = "crate::params::exact")]
        drift_m_s: [f64; 2],
        level: f64,
        #[serde(default)]
        clouds_hz: f64,
    },
}

fn white() -> [f64; 3] {
    [1.0; 3]
}

pub(super) fn default_rig() -> String {
    "builtin:ceiling4".into()
}
pub(super) fn default_fps() -> f64 {
    25.0
}
pub(super) fn default_frames() -> u32 {
    300
}
pub(super) fn default_background_frames() -> u32 {
    30
}
pub(super) fn default_visitor_interval() -> f64 {
    3.0
}
pub(super) fn default_speed() -> [f64; 2] {
    [0.5, 1.5]
}
pub(super) fn default_height() -> [f64; 2] {
    [1.55, 1.95]
}
pub(super) fn default_pause_probability() -> f64 {
    0.3
}
pub(super) fn default_pause() -> [f64; 2] {
    [0.8, 2.5]
}
pub(super) fn default_stand() -> [f64; 2] {
    [6.0, 15.0]
}
/// The most people a scenario may hold.
pub const MAX_PEOPLE: u32 = 128;

impl Default for Scene {
    fn default() -> Self {
        Scene {
            tile_m: 0.6,
            floor_rgb: [0.55, 0.50, 0.44],
            wall_rgb: [0.72, 0.70, 0.64],
            wall_margin_m: 1.6,
            wall_height_m: 3.0,
            clutter_objects: 5,
        }
    }
}

impl Default for Lighting {
    fn default() -> Self {
        Lighting {
            ambient: 0.38,
            directional: 0.42,
            sun_azimuth_deg: 35.0,
            sun_elevation_deg: 58.0,
            colour_temperature_k: 5200.0,
            specular_spots: 3,
            specular_strength: 0.35,
            noise_sigma: 2.5,
            events: Vec::new(),
        }
    }
}

impl Scenario {
    /// A scenario file; `rig` paths inside it are resolved against the file's folder.
    pub fn load(path: &Path) -> Result<Scenario, SynthError> {
        let text = std::fs::read_to_string(path).map_err(FileError::read(path))?;
        Scenario::parse(&text, path)
    }

    /// [`Scenario::load`] on the text of the file at `path` (which resolves its rig).
    pub fn parse(text: &str, path: &Path) -> Result<Scenario, SynthError> {
        let mut scenario: Scenario = toml::from_str(text)
            .map_err(|e| SynthError::File(FileError::content(path.to_owned(), e.to_string())))?;
        if !scenario.rig.starts_with("builtin:") {
            let rig = PathBuf::from(&scenario.rig);
            if rig.is_relative() {
                let base = path.parent().unwrap_or(Path::new("."));
                scenario.rig = base.join(rig).to_string_lossy().into_owned();
            }
        }
        scenario.validate().map_err(|message| {
            let event = scenario.validate_events().err().map(|(i, _)| i);
            let file = match event.and_then(|i| table_line(text, "[[lighting.events]]", i)) {
                Some(line) => FileError::at_line(path.to_owned(), line, message),
                None => FileError::content(path.to_owned(), message),
            };
            SynthError::File(file)
        })?;
        Ok(scenario)
    }

    /// Checks ranges a hand-written file could get wrong.
    pub fn validate(&self) -> Result<(), String> {
        let p = &self.people;
        let range_ok = |r: [f64; 2], lo: f64, hi: f64| {
            r[0].is_finite() && r[1].is_finite() && lo <= r[0] && r[0] <= r[1] && r[1] <= hi
        };
        if !(self.fps.is_finite() && self.fps > 0.0 && self.fps <= 1000.0) {
            return Err(format!("fps must be in (0, 1000], got {}", self.fps));
        }
        if p.start_inside + p.visitors == 0 {
            return Err("people: at least one person is needed (start_inside + visitors)".into());
        }
        if p.start_inside.saturating_add(p.visitors) > MAX_PEOPLE {
            return Err(format!("people: at most {MAX_PEOPLE} people"));
        }
        if 2 * p.side_by_side_pairs > p.start_inside {
            return Err(
                "people.side_by_side_pairs needs two people starting inside per pair".into(),
            );
        }
        let crossing = if p.crossing { 2u64 } else { 0 };
        let roles = crossing
            + 2 * p.side_by_side_pairs as u64
            + 3 * p.groups_of_three as u64
            + 2 * p.crossing_pairs as u64
            + p.standers as u64;
        // Files from before the groups, crossing pairs and standers may name a pair the
        // crossing leaves no one for (it is skipped); the newer roles must fit.
        let newer = p.groups_of_three + p.crossing_pairs + p.standers;
        if newer > 0 && roles > p.start_inside as u64 {
            return Err(format!(
                "people: crossing ({crossing}) + 2 x side_by_side_pairs + 3 x groups_of_three \
                 + 2 x crossing_pairs + standers = {roles} people, more than start_inside ({})",
                p.start_inside
            ));
        }
        if !range_ok(p.stand_s, 0.0, 600.0) {
            return Err("people.stand_s must be [min, max] within [0, 600] s".into());
        }
        if p.doors > 64 {
            return Err("people.doors must be at most 64".into());
        }
        if !range_ok(p.speed_m_s, 0.05, 5.0) {
            return Err("people.speed_m_s must be [min, max] within [0.05, 5] m/s".into());
        }
        if !range_ok(p.height_m, 0.5, 2.5) {
            return Err("people.height_m must be [min, max] within [0.5, 2.5] m".into());
        }
        if !range_ok(p.pause_s, 0.0, 60.0) || !(0.0..=1.0).contains(&p.pause_probability) {
            return Err(
                "people.pause_s must be within [0, 60] s and pause_probability within [0, 1]"
                    .into(),
            );
        }
        if !(p.visitor_interval_s.is_finite() && p.visitor_interval_s >= 0.0) {
            return Err("people.visitor_interval_s must be a non-negative number".into());
        }
        let s = &self.scene;
        if !(s.tile_m > 0.01
            && s.wall_margin_m >= 0.2
            && s.wall_height_m > 0.5
            && s.clutter_objects <= 32)
        {
            return Err("scene: tile_m > 0.01, wall_margin_m >= 0.2, wall_height_m > 0.5, clutter_objects <= 32".into());
        }
        if s.floor_rgb
            .iter()
            .chain(&s.wall_rgb)
            .any(|c| !(0.0..=1.0).contains(c))
        {
            return Err("scene: colours must be within [0, 1]".into());
        }
        let l = &self.lighting;
        if !(l.ambient >= 0.0
            && l.directional >= 0.0
            && l.noise_sigma >= 0.0
            && l.specular_strength >= 0.0
            && l.specular_spots <= 32)
        {
            return Err("lighting: intensities, noise and specular strength must be non-negative, specular_spots <= 32".into());
        }
        if !(1000.0..=20000.0).contains(&l.colour_temperature_k)
            || !(5.0..=90.0).contains(&l.sun_elevation_deg)
        {
            return Err("lighting: colour_temperature_k within [1000, 20000], sun_elevation_deg within [5, 90]".into());
        }
        self.validate_events()
            .map_err(|(i, why)| format!("lighting.events[{i}]: {why}"))?;
        if l.events.iter().filter(|e| e.is_local()).count() > MAX_LOCAL_LIGHTS {
            return Err(format!(
                "lighting.events: at most {MAX_LOCAL_LIGHTS} lamps and windows"
            ));
        }
        Ok(())
    }
}

impl Scenario {
    /// The first lighting event that cannot be used: its index and why.
    fn validate_events(&self) -> Result<(), (usize, String)> {
        for (i, e) in self.lighting.events.iter().enumerate() {
            let (start, end) = e.span_s();
            let end_ok = end.is_finite() || (e.is_local() && end == f64::INFINITY);
            if !(start.is_finite() && end_ok && start <= end) {
                return Err((i, "start_s must not be after end_s".into()));
            }
            e.validate().map_err(|why| (i, why))?;
        }
        Ok(())
    }
}

/// The line (1-based) of the `index`-th `header` table (`[[lighting.events]]`) of `text`.
fn table_line(text: &str, header: &str, index: usize) -> Option<u64> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| l.trim_start().starts_with(header))
        .nth(index)
        .map(|(n, _)| n as u64 + 1)
}

/// The most lamps and windows a scenario may hold.
pub const MAX_LOCAL_LIGHTS: usize = 8;

impl LightEvent {
    /// When it starts and ends (a local light without an end: infinity).
    pub fn span_s(&self) -> (f64, f64) {
        match *self {
            LightEvent::Ramp { start_s, end_s, .. }
            | LightEvent::Step { start_s, end_s, .. }
            | LightEvent::Flicker { start_s, end_s, .. }
            | LightEvent::WhiteBalance { start_s, end_s, .. }
            | LightEvent::Gain { start_s, end_s, .. } => (start_s, end_s),
            LightEvent::Lamp { start_s, end_s, .. } | LightEvent::Window { start_s, end_s, .. } => {
                (start_s, end_s.unwrap_or(f64::INFINITY))
            }
        }
    }

    /// Whether it lights part of the room rather than all of it.
    pub fn is_local(&self) -> bool {
        matches!(self, LightEvent::Lamp { .. } | LightEvent::Window { .. })
    }

    /// The values a hand-written file could get wrong, beyond the span.
    fn validate(&self) -> Result<(), String> {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        match self {
            LightEvent::WhiteBalance { to_k, .. } if !(1000.0..=20000.0).contains(to_k) => {
                Err("to_k within [1000, 20000]".into())
            }
            LightEvent::Lamp {
                position_m,
                radius_m,
                level,
                rgb,
                ramp_s,
                ..
            } => {
                if !finite(position_m) || position_m[2] <= 0.05 {
                    return Err(
                        "lamp: position_m must be finite, above the floor (z > 0.05)".into(),
                    );
                }
                if !(radius_m.is_finite() && *radius_m > 0.0) {
                    return Err(format!("lamp: radius_m must be positive, not {radius_m}"));
                }
                if !(level.is_finite() && (0.0..=10.0).contains(level)) {
                    return Err(format!("lamp: level must be within [0, 10], not {level}"));
                }
                if !rgb.iter().all(|c| (0.0..=1.0).contains(c)) {
                    return Err("lamp: rgb must be within [0, 1]".into());
                }
                if !(ramp_s.is_finite() && (0.0..=60.0).contains(ramp_s)) {
                    return Err(format!(
                        "lamp: ramp_s must be within [0, 60] s, not {ramp_s}"
                    ));
                }
                Ok(())
            }
            LightEvent::Window {
                corners_m,
                drift_m_s,
                level,
                clouds_hz,
                ..
            } => {
                if !corners_m.iter().all(|c| finite(c)) || !finite(drift_m_s) {
                    return Err("window: corners_m and drift_m_s must be finite".into());
                }
                if !super::lighting::is_convex(corners_m) {
                    return Err(
                        "window: corners_m must be a convex quadrilateral, corners in order".into(),
                    );
                }
                if drift_m_s.iter().any(|v| v.abs() > 5.0) {
                    return Err("window: drift_m_s must be within 5 m/s".into());
                }
                if !(level.is_finite() && (0.0..=10.0).contains(level)) {
                    return Err(format!("window: level must be within [0, 10], not {level}"));
                }
                if !(clouds_hz.is_finite() && (0.0..=10.0).contains(clouds_hz)) {
                    return Err(format!(
                        "window: clouds_hz must be within [0, 10], not {clouds_hz}"
                    ));
                }
                Ok(())
            }
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn example_file_loads() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/scenario-example.toml");
        let s = Scenario::load(&path).unwrap();
        assert_eq!(s.people.start_inside, 3);
    }

    #[test]
    fn bad_files_name_the_problem() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.toml");
        std::fs::write(
            &path,
            "name = \"x\"\n[people]\nstart_inside = 2\nspeed_m_s = [2.0, 1.0]\n",
        )
        .unwrap();
        let err = Scenario::load(&path).unwrap_err().to_string();
        assert!(err.contains("s.toml") && err.contains("speed_m_s"), "{err}");
        std::fs::write(&path, "name = \"x\"\n[people]\nstart_inside = \"two\"\n").unwrap();
        let err = Scenario::load(&path).unwrap_err().to_string();
        assert!(err.contains("line 3"), "{err}");
    }

    #[test]
    fn a_bad_lamp_or_window_names_its_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.toml");
        let file = |second: &str| {
            format!(
                "name = \"x\"\n[people]\nstart_inside = 2\n\n[[lighting.events]]\nkind = \"lamp\"\n\
                 start_s = 1.0\nposition_m = [0.0, 0.0, 2.0]\nradius_m = 1.0\nlevel = 0.5\n\n\
                 [[lighting.events]]\n{second}"
            )
        };
        let window = "kind = \"window\"\nstart_s = 0.0\ncorners_m = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]\nlevel = 1.0\n";
        std::fs::write(&path, file(window)).unwrap();
        let s = Scenario::load(&path).unwrap();
        assert_eq!(s.lighting.events.len(), 2);
        for (bad, why) in [
            (window.replace("level = 1.0", "level = -1.0"), "level"),
            (
                window.replace("[1.0, 1.0], [0.0, 1.0]", "[0.0, 1.0], [1.0, 1.0]"),
                "convex",
            ),
            (
                window.replace("level = 1.0", "level = 1.0\nclouds_hz = -2"),
                "clouds_hz",
            ),
        ] {
            std::fs::write(&path, file(&bad)).unwrap();
            let err = Scenario::load(&path).unwrap_err().to_string();
            assert!(err.contains("line 12") && err.contains(why), "{err}");
        }
        for (bad, why) in [
            ("radius_m = 1.0", "radius_m = 0.0"),
            ("level = 0.5", "level = 0.5\nramp_s = -1"),
            ("level = 0.5", "level = 0.5\nrgb = [1.0, 2.0, 0.0]"),
            ("level = 0.5", "level = 0.5\ncolour = [1.0, 1.0, 1.0]"),
        ] {
            std::fs::write(&path, file(window).replacen(bad, why, 1)).unwrap();
            let err = Scenario::load(&path).unwrap_err().to_string();
            assert!(err.contains("line 5"), "{why}: {err}");
        }
    }
}
