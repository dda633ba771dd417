//! Scenario description: every knob of the synthetic world, as TOML.
//!
//! A scenario plus a seed determines the output completely. The built-in scenarios are
//! listed in [`super::builtin::BUILTIN`]; `fixtures/scenario-example.toml` documents the file format.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::SynthError;
pub use super::camera_events::{CameraEvent, Cameras};
pub use super::changes::{SceneChange, check_objects};
pub use super::events::LightEvent;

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
    /// Troubles of single cameras: knocks, defocus, glare, haze.
    #[serde(default, skip_serializing_if = "Cameras::is_empty")]
    pub cameras: Cameras,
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
    /// Objects put down, taken away and carried elsewhere while the sequence runs.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub changes: Vec<SceneChange>,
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
            changes: Vec::new(),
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
        scenario.check().map_err(|(entry, message)| {
            let line = entry.and_then(|(header, i)| table_line(text, header, i));
            let file = match line {
                Some(line) => FileError::at_line(path.to_owned(), line, message),
                None => FileError::content(path.to_owned(), message),
            };
            SynthError::File(file)
        })?;
        Ok(scenario)
    }

    /// Checks ranges a hand-written file could get wrong.
    pub fn validate(&self) -> Result<(), String> {
        self.check().map_err(|(_, message)| message)
    }

    /// [`Self::validate`], with the list entry the message is about where it is one: the
    /// header of its table (`[[lighting.events]]`) and its index.
    fn check(&self) -> Result<(), (Option<ListEntry>, String)> {
        self.validate_tables().map_err(|message| (None, message))?;
        self.validate_events().map_err(|(i, why)| {
            let message = format!("lighting.events[{i}]: {why}");
            (Some(("[[lighting.events]]", i)), message)
        })?;
        self.validate_changes().map_err(|(i, why)| {
            let message = format!("scene.changes[{i}]: {why}");
            (Some(("[[scene.changes]]", i)), message)
        })?;
        self.validate_camera_events(None).map_err(|(i, why)| {
            let message = format!("cameras.events[{i}]: {why}");
            (Some(("[[cameras.events]]", i)), message)
        })?;
        let local = self.lighting.events.iter().filter(|e| e.is_local()).count();
        if local > MAX_LOCAL_LIGHTS {
            let message = format!("lighting.events: at most {MAX_LOCAL_LIGHTS} lamps and windows");
            return Err((None, message));
        }
        Ok(())
    }

    /// The people, scene and lighting tables' own values.
    fn validate_tables(&self) -> Result<(), String> {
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
        Ok(())
    }
}

impl Scenario {
    /// The first scene change that cannot be used: its index and why.
    fn validate_changes(&self) -> Result<(), (usize, String)> {
        let changes = &self.scene.changes;
        if changes.len() > 64 {
            return Err((64, "at most 64 scene changes".into()));
        }
        for (i, c) in changes.iter().enumerate() {
            c.validate().map_err(|why| (i, why))?;
        }
        check_objects(changes, self.scene.clutter_objects as usize)
    }

    /// The first camera event that cannot be used, its index and why; with `cameras`
    /// (the rig's names), also one that names no camera of the rig.
    pub fn validate_camera_events(&self, cameras: Option<&[&str]>) -> Result<(), (usize, String)> {
        let events = &self.cameras.events;
        if events.len() > super::camera_events::MAX_CAMERA_EVENTS {
            return Err((
                super::camera_events::MAX_CAMERA_EVENTS,
                format!(
                    "at most {} camera events",
                    super::camera_events::MAX_CAMERA_EVENTS
                ),
            ));
        }
        for (i, e) in events.iter().enumerate() {
            e.validate(cameras).map_err(|why| (i, why))?;
        }
        Ok(())
    }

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

/// An entry of a list of tables: its header (`[[lighting.events]]`) and its index.
type ListEntry = (&'static str, usize);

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

#[cfg(test)]
pub(crate) mod tests {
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

    /// `text` loaded from a scenario file.
    pub(crate) fn load_text(text: &str) -> Result<Scenario, String> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.toml");
        std::fs::write(&path, text).unwrap();
        Scenario::load(&path).map_err(|e| e.to_string())
    }

    /// A scenario file whose `header` table comes twice, first with `first` (lines 5 to
    /// 10), then with `second` (from line 12 on).
    pub(crate) fn two_tables(header: &str, first: &str, second: &str) -> String {
        format!("name = \"x\"\n[people]\nstart_inside = 2\n\n{header}\n{first}\n{header}\n{second}")
    }

    const LAMP: &str = "kind = \"lamp\"\nstart_s = 1.0\nposition_m = [0.0, 0.0, 2.0]\nradius_m = 1.0\nlevel = 0.5\n";
    const WINDOW: &str = "kind = \"window\"\nstart_s = 0.0\ncorners_m = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]\nlevel = 1.0\n";

    #[test]
    fn a_bad_lamp_or_window_names_its_line() {
        let events = |first: &str, second: &str| {
            load_text(&two_tables("[[lighting.events]]", first, second))
        };
        assert_eq!(events(LAMP, WINDOW).unwrap().lighting.events.len(), 2);
        for (bad, why) in [
            (WINDOW.replace("level = 1.0", "level = -1.0"), "level"),
            (
                WINDOW.replace("[1.0, 1.0], [0.0, 1.0]", "[0.0, 1.0], [1.0, 1.0]"),
                "convex",
            ),
            (
                WINDOW.replace("level = 1.0", "level = 1.0\nclouds_hz = -2"),
                "clouds_hz",
            ),
        ] {
            let err = events(LAMP, &bad).unwrap_err();
            assert!(err.contains("line 12") && err.contains(why), "{err}");
        }
        for (good, bad) in [
            ("radius_m = 1.0", "radius_m = 0.0"),
            ("level = 0.5", "level = 0.5\nramp_s = -1"),
            ("level = 0.5", "level = 0.5\nrgb = [1.0, 2.0, 0.0]"),
            ("level = 0.5", "level = 0.5\ncolour = [1.0, 1.0, 1.0]"),
        ] {
            let err = events(&LAMP.replacen(good, bad, 1), WINDOW).unwrap_err();
            assert!(err.contains("line 5"), "{bad}: {err}");
        }
    }

    #[test]
    fn a_bad_camera_event_names_its_line() {
        const BLUR: &str = "kind = \"blur\"\ncamera = \"north-west\"\nstart_s = 1.0\nend_s = 2.0\nsigma_px = 3.0\n";
        const BUMP: &str = "kind = \"bump\"\ncamera = \"south-east\"\nat_s = 1.0\nrotation_deg = [2.0, 0.0, 0.0]\n";
        let events =
            |first: &str, second: &str| load_text(&two_tables("[[cameras.events]]", first, second));
        assert_eq!(events(BLUR, BUMP).unwrap().cameras.events.len(), 2);
        for (bad, why) in [
            (
                BUMP.replace("[2.0, 0.0, 0.0]", "[90.0, 0.0, 0.0]"),
                "rotation_deg",
            ),
            (BUMP.replace("at_s = 1.0", "at_s = -1.0"), "negative"),
            (BUMP.replace("at_s = 1.0", "at_s = nan"), "finite"),
            (
                BUMP.replace("at_s = 1.0", "at_s = 1.0\ntranslation_m = [0.0, 9.0, 0.0]"),
                "translation_m",
            ),
        ] {
            let err = events(BLUR, &bad).unwrap_err();
            assert!(err.contains("line 12") && err.contains(why), "{err}");
        }
        for (good, bad) in [
            ("sigma_px = 3.0", "sigma_px = 0.0"),
            ("end_s = 2.0", "end_s = 0.5"),
            ("sigma_px = 3.0", "sigma_px = 3.0\nlevel = 1.0"),
        ] {
            let err = events(&BLUR.replacen(good, bad, 1), BUMP).unwrap_err();
            assert!(err.contains("line 5"), "{bad}: {err}");
        }
        let haze = "kind = \"haze\"\ncamera = \"x\"\nstart_s = 0.0\nend_s = 1.0\namount = 1.5\n";
        assert!(events(BLUR, haze).unwrap_err().contains("amount"));
        let glare = "kind = \"glare\"\ncamera = \"x\"\nstart_s = 0.0\nend_s = 1.0\ncentre_px = [1.0, 2.0]\nradius_px = 0.5\nlevel = 1.0\n";
        assert!(events(BLUR, glare).unwrap_err().contains("radius_px"));
    }
}
