//! Tracker parameters: [`TrackerConfig`], its defaults (the paper's where it gives them)
//! and the TOML file that overrides them.

use serde::Serialize;

use crate::cue::CueConfig;
use crate::detect::DetectParams;
use crate::geometry::PersonBox;
pub use crate::params::InvalidParameter;
use crate::params::{Range, RangeTable};
use crate::rating::RatingParams;
use crate::segment::{SegmentParams, UpkeepParams};

/// Paper default for the global particle budget N_p.
pub const DEFAULT_PARTICLES: usize = 2000;

/// The default cap on particles, in total and per target (24 MB of positions).
pub const MAX_PARTICLES: usize = 1_000_000;
/// The highest `max_particles` may be set (480 MB of positions).
pub const PARTICLE_CEILING: usize = 20_000_000;

#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    /// Global particle budget N_p, split N_p / N among the N targets: each filter gets
    /// N_p / N, raised to `min_particles_per_target` and capped at
    /// `max_particles_per_target` (docs/DESIGN.md, "The particle budget").
    pub particles: usize,
    /// A filter never gets fewer particles than this (so past N_p / min targets the
    /// total grows with N).
    pub min_particles_per_target: usize,
    /// A filter never gets more particles than this (default: no cap below
    /// `max_particles`).
    pub max_particles_per_target: usize,
    /// The resource budget's cap on `particles` and `min_particles_per_target` (at most
    /// 20,000,000): a larger count is refused, not allocated.
    pub max_particles: usize,
    /// Brownian motion: standard deviation per frame on x, y, z.
    #[serde(deserialize_with = "crate::params::exact")]
    pub motion_sigma_m: [f64; 3],
    /// The box's ground point may move this far from the floor (z).
    #[serde(deserialize_with = "crate::params::exact")]
    pub z_range_m: [f64; 2],
    /// Variance lambda of the Gaussian in the squared Bhattacharyya distance.
    pub lambda: f32,
    /// Variance of the Gaussian in a hypothesis's emptiness (1 - foreground fraction).
    pub lambda_fill: f32,
    /// Exponential smoothing: weight of the new weighted mean.
    pub smoothing: f64,
    /// A frame counts as lost when the best particle's mean Bhattacharyya coefficient is
    /// below this, its mean foreground fraction below [`TrackerConfig::lost_fill`], or its
    /// foreground fraction in one of the scoring cameras below
    /// [`TrackerConfig::lost_camera_fill`] (a filter that has slid off its person keeps
    /// part of the person in some views, but not in all).
    pub lost_bhattacharyya: f32,
    pub lost_fill: f32,
    pub lost_camera_fill: f32,
    /// A target lost this many frames in a row is removed.
    pub lost_frames: u32,
    /// A target whose box is light rather than a person in every camera that sees it (at
    /// least [`TrackerConfig::min_views`]; its lit share above
    /// [`crate::detect::DetectParams::max_lit_share`] in each, see
    /// [`crate::segment::light::lit_share`]) this many frame sets in a row is removed: its
    /// filter has slid onto a pool of light (0: never).
    pub lit_frames: u32,
    /// A target that cannot be scored this many frames in a row is removed.
    pub max_coast_frames: u32,
    /// A target outside the area this many frames in a row is removed.
    pub exit_frames: u32,
    /// Two targets closer than this (on the floor) for [`TrackerConfig::merge_frames`]
    /// frame sets in a row are one person: the weaker goes.
    pub merge_distance_m: f64,
    pub merge_frames: u32,
    /// A target whose own foreground (not overlapped by other targets' regions, as a
    /// fraction of its region, in its best visible camera) stays below this for
    /// [`TrackerConfig::unsupported_frames`] frames duplicates others and is removed.
    pub min_support: f64,
    /// Long enough that people walking close together for a while keep their targets.
    pub unsupported_frames: u32,
    /// A target is detected, and scored in a frame set, only where at least this many
    /// cameras see it unoccluded (the paper's 2). With 1, a person seen by one camera is
    /// detected and tracked there: the feet on the floor (`z_range_m`) fix the depth along
    /// the camera's ray. docs/DESIGN.md, "One view", says what else changes.
    pub min_views: usize,
    /// The bands just outside a box's ends, `end_band` times its height tall, should hold
    /// no foreground: their foreground fraction `e` multiplies a particle's weight by
    /// `exp(-e / (2 lambda_fill))`. It pins the box's bottom and top to the silhouette's,
    /// which in a single view is what fixes the depth along the ray; with two or more
    /// views the triangulation does that. 0 (the default) leaves the term out; 0.1 suits
    /// `min_views = 1`.
    pub end_band: f64,
    /// A new target needs appearance models from at least this many cameras where it
    /// overlaps no other target (at most `min_views`); models for the others follow as it
    /// becomes visible there.
    pub min_models: usize,
    /// A detection is registered once seen in this many consecutive frame sets...
    pub confirm_frames: u32,
    /// ...within this distance of where it was the frame set before.
    pub confirm_radius_m: f64,
    /// Partial views: a camera where nearer targets leave at least this fraction of a
    /// target's region uncovered scores it too, on the uncovered sample points only, with
    /// weight equal to that fraction. The paper scores only visible cameras (at least 70%
    /// uncovered): set 0.7 for that. Lower, an occluded view still says whether the
    /// visible part of the box holds the person, which is what tells a filter on a ghost
    /// (an intersection of two other people's rays) from one on its person.
    pub partial_view_fraction: f64,
    /// Radius of the exclusion around other targets' estimates: a particle at distance d
    /// from another target has its weight multiplied by `1 - exp(-d^2 / (2 r^2))`.
    pub repulsion_radius_m: f64,
    /// Two targets this close to each other are in a close pass: how each was walking is
    /// noted, and when they part it is judged whether their filters
    /// came out on each other's person (src/track/crossing.rs).
    pub interaction_radius_m: f64,
    /// Two targets together for longer than this (people walking together) are not
    /// judged.
    pub max_interaction_s: f64,
    /// Two targets that parted trade identities where the crossed pairing explains their
    /// velocities after parting by those they met with with at most this fraction of the
    /// error of the pairing as they are (sums of squared differences)...
    pub swap_ratio: f64,
    /// ...and with less by at least this speed, squared...
    pub swap_margin_m_s: f64,
    /// ...and only where their estimates came within this distance of each other (0: no
    /// identities are swapped, the tracker of the paper).
    pub swap_within_m: f64,
    /// ...and unless colour rules it out: each filter's box matching its own target's
    /// models better than the other's by more than this (the sum of the two mean
    /// Bhattacharyya coefficients; `inf`: colour never rules a trade out).
    pub swap_appearance_margin: f64,
    /// A target that has not moved since its registration and whose box's top band has
    /// been emptier than a person's (`[detect] min_top_occupancy`) in this many more frame
    /// sets than not is an object, not a person, and is removed (0: never).
    pub object_frames: u32,
    /// A target registered more than a second after tracking started that
    /// has not moved 0.5 m from where it was registered within this many seconds is an
    /// object put down, and is removed (people walk in; a person who is first seen
    /// standing still is not told from one: docs/DESIGN.md).
    pub still_object_s: f64,
    /// A camera flagged `drifted` (knocked) whose turn holds still has its frames turned
    /// back by that turn onto its calibrated view and scores again; `false`: it is left
    /// out until it is back or recalibrated.
    pub steady_drifted: bool,
    /// A target lost, coasted out or gone out of the area is kept this many seconds: a
    /// new registration that looks like it and could have walked there takes its ID back
    /// (0: never; [`super::reid`]).
    pub reid_s: f64,
    /// ...when its colour models' mean Bhattacharyya coefficient against the kept one's is
    /// at least this...
    pub reid_min_score: f64,
    /// ...and beats every other kept target within reach, and every target tracked now, by
    /// this.
    pub reid_margin: f64,
    pub shape: PersonBox,
    pub segment: SegmentParams,
    /// Keeping the background model up to date while tracking (`[background]`).
    pub background: UpkeepParams,
    pub detect: DetectParams,
    /// The cues and their fusion (`[cue]`, `[cue.NAME]`).
    pub cue: CueConfig,
    /// The online rating of the cues (`[rating]`): adaptive fusion.
    pub rating: RatingParams,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            particles: DEFAULT_PARTICLES,
            min_particles_per_target: 50,
            max_particles_per_target: PARTICLE_CEILING,
            max_particles: MAX_PARTICLES,
            motion_sigma_m: [0.11, 0.11, 0.01],
            z_range_m: [-0.2, 0.2],
            lambda: 0.01,
            lambda_fill: 0.05,
            smoothing: 0.8,
            lost_bhattacharyya: 0.6,
            lost_fill: 0.25,
            lost_camera_fill: 0.1,
            lost_frames: 10,
            lit_frames: 3,
            max_coast_frames: 25,
            exit_frames: 3,
            merge_distance_m: 0.15,
            merge_frames: 5,
            repulsion_radius_m: 0.25,
            interaction_radius_m: 0.6,
            max_interaction_s: 1.5,
            swap_ratio: 0.6,
            swap_margin_m_s: 1.0,
            swap_within_m: 0.4,
            swap_appearance_margin: 0.1,
            min_support: 0.3,
            unsupported_frames: 25,
            min_views: 2,
            end_band: 0.0,
            min_models: 2,
            confirm_frames: 3,
            confirm_radius_m: 0.25,
            partial_view_fraction: 0.15,
            object_frames: 25,
            still_object_s: 2.0,
            steady_drifted: true,
            reid_s: 30.0,
            reid_min_score: 0.75,
            reid_margin: 0.1,
            shape: PersonBox::default(),
            segment: SegmentParams::default(),
            background: UpkeepParams::default(),
            detect: DetectParams::default(),
            cue: CueConfig::default(),
            rating: RatingParams::default(),
        }
    }
}

/// Frame counts: at most a day at 12 frame sets a second.
const FRAMES: Range = Range::closed(1.0, 1e6);
/// Particle counts.
const PARTICLES: Range = Range::closed(1.0, PARTICLE_CEILING as f64);

impl TrackerConfig {
    /// The range of each top-level number; [`TrackerConfig::RANGE_TABLES`] has every
    /// table's. A config is checked against them before anything else, with the field,
    /// its value and its range in the error.
    pub const RANGES: &'static [(&'static str, Range)] = &[
        ("particles", PARTICLES),
        ("min_particles_per_target", PARTICLES),
        ("max_particles_per_target", PARTICLES),
        ("max_particles", PARTICLES),
        ("motion_sigma_m", Range::above(0.0, 1.0)),
        ("z_range_m", Range::closed(-2.0, 2.0)),
        ("lambda", Range::above(0.0, 100.0)),
        ("lambda_fill", Range::above(0.0, 100.0)),
        ("smoothing", Range::FRACTION),
        ("lost_bhattacharyya", Range::UNIT),
        ("lost_fill", Range::UNIT),
        ("lost_camera_fill", Range::UNIT),
        ("lost_frames", FRAMES),
        ("lit_frames", Range::closed(0.0, 1e6)),
        ("max_coast_frames", FRAMES),
        ("exit_frames", FRAMES),
        ("merge_distance_m", Range::closed(0.0, 1.0)),
        ("merge_frames", FRAMES),
        ("min_support", Range::UNIT),
        ("unsupported_frames", FRAMES),
        ("min_views", Range::closed(1.0, 64.0)),
        ("end_band", Range::UNIT),
        ("min_models", Range::closed(1.0, 64.0)),
        ("confirm_frames", FRAMES),
        ("confirm_radius_m", Range::above(0.0, 5.0)),
        ("partial_view_fraction", Range::FRACTION),
        ("repulsion_radius_m", Range::above(0.0, 5.0)),
        ("interaction_radius_m", Range::above(0.0, 10.0)),
        ("max_interaction_s", Range::above(0.0, 3600.0)),
        ("swap_ratio", Range::FRACTION),
        ("swap_margin_m_s", Range::above(0.0, 100.0)),
        ("swap_within_m", Range::closed(0.0, 10.0)),
        ("swap_appearance_margin", Range::closed(0.0, f64::INFINITY)),
        ("object_frames", Range::closed(0.0, 1e6)),
        // 1e9 (three decades) in effect turns the rule off.
        ("still_object_s", Range::above(0.0, 1e9)),
        ("reid_s", Range::closed(0.0, 86_400.0)),
        ("reid_min_score", Range::UNIT),
        ("reid_margin", Range::UNIT),
    ];

    /// Every table's ranges.
    pub const RANGE_TABLES: &'static [RangeTable] = &[
        ("", TrackerConfig::RANGES),
        ("shape", PersonBox::RANGES),
        ("segment", SegmentParams::RANGES),
        ("background", UpkeepParams::RANGES),
        ("detect", DetectParams::RANGES),
        ("rating", RatingParams::RANGES),
        CueConfig::RANGES[0],
        CueConfig::RANGES[1],
        CueConfig::RANGES[2],
        CueConfig::RANGES[3],
        CueConfig::RANGES[4],
    ];
}

/// A tracker parameter file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: cannot read tracker config: {reason}")]
    Read {
        path: String,
        reason: std::io::Error,
    },
    #[error("{path}: invalid tracker config: {reason}")]
    Parse {
        path: String,
        reason: toml::de::Error,
    },
    #[error("{path}: invalid tracker config: {reason}")]
    Invalid {
        path: String,
        reason: InvalidParameter,
    },
}

/// Reads tracker parameters from a TOML file: any fields of [`TrackerConfig`] (nested
/// tables `[segment]`, `[detect]`, `[shape]`), the rest keep their defaults.
/// `fixtures/tracker.toml` lists every field with its default.
pub fn load_config(path: &std::path::Path) -> Result<TrackerConfig, ConfigError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|reason| ConfigError::Read {
        path: name.clone(),
        reason,
    })?;
    parse_config(&text, &name)
}

/// [`load_config`] on the text of a file; `name` is only used in error messages.
pub fn parse_config(text: &str, name: &str) -> Result<TrackerConfig, ConfigError> {
    let name = name.to_string();
    let config: TrackerConfig = toml::from_str(text).map_err(|reason| ConfigError::Parse {
        path: name.clone(),
        reason,
    })?;
    config
        .validate()
        .map_err(|reason| ConfigError::Invalid { path: name, reason })?;
    Ok(config)
}

/// The config as TOML that [`parse_config`] reads back to the same config. Single-precision
/// fields are written in their shortest form (`0.01`, not `0.009999999776482582`).
pub fn config_to_toml(config: &TrackerConfig) -> Result<String, toml::ser::Error> {
    fn shorten(value: &mut toml::Value) {
        match value {
            toml::Value::Float(f) => {
                let single = *f as f32;
                if single as f64 == *f
                    && let Ok(short) = single.to_string().parse::<f64>()
                {
                    *f = short;
                }
            }
            toml::Value::Array(items) => items.iter_mut().for_each(shorten),
            toml::Value::Table(table) => table.iter_mut().for_each(|(_, v)| shorten(v)),
            _ => {}
        }
    }
    let mut value = toml::Value::try_from(config)?;
    shorten(&mut value);
    toml::to_string(&value)
}

/// With adaptive fusion and `[rating] models`, loads the models there, so that a bad
/// model file is reported before tracking starts (the built-in ones are tested).
pub fn check_models(config: &TrackerConfig) -> Result<(), crate::rating::ModelError> {
    if config.rating.adaptive && config.rating.models.is_some() {
        crate::rating::load_models(&crate::cue::CueName::ALL, config.rating.models.as_deref())?;
    }
    Ok(())
}

impl TrackerConfig {
    /// The range of a particle's ground point height. A single view cannot tell the
    /// height of the feet from the distance along its ray, so with `min_views = 1` the
    /// feet stand on the floor (z = 0) and the box's bottom edge fixes the depth;
    /// otherwise `z_range_m`.
    pub fn ground_range_m(&self) -> [f64; 2] {
        if self.min_views < 2 {
            [0.0, 0.0]
        } else {
            self.z_range_m
        }
    }

    /// Checks the values a tracker cannot run with: every number in its range
    /// ([`TrackerConfig::RANGE_TABLES`]), then what the fields ask of each other.
    pub fn validate(&self) -> Result<(), InvalidParameter> {
        let settings = toml::Value::try_from(self)
            .map_err(|e| InvalidParameter::new("(the whole config)", e.to_string()))?;
        crate::params::check_ranges(&settings, Self::RANGE_TABLES)?;
        self.check_particles()?;
        if self.z_range_m[0] > self.z_range_m[1] {
            return Err(InvalidParameter::new(
                "z_range_m",
                "must be [low, high] with low <= high",
            ));
        }
        self.cue.validate()
    }

    /// The particle budget and its split.
    fn check_particles(&self) -> Result<(), InvalidParameter> {
        let cap = self.max_particles;
        if self.particles > cap || self.min_particles_per_target > cap {
            return Err(InvalidParameter::new(
                "particles and min_particles_per_target",
                format!(
                    "must be at most max_particles ({cap}), not {} and {}",
                    self.particles, self.min_particles_per_target
                ),
            ));
        }
        if self.max_particles_per_target < self.min_particles_per_target {
            return Err(InvalidParameter::new(
                "max_particles_per_target",
                format!(
                    "must be at least min_particles_per_target ({}), not {}",
                    self.min_particles_per_target, self.max_particles_per_target
                ),
            ));
        }
        Ok(())
    }

    /// Checks what depends on the rig: the scan grid over its tracking area must stay
    /// within `detect.max_cells`.
    pub fn validate_for(&self, rig: &crate::rig::Rig) -> Result<(), InvalidParameter> {
        let cells = crate::detect::DetectionGrid::cell_count(rig, self.detect.cell_m);
        if cells.is_nan() || cells > self.detect.max_cells as f64 {
            let (min, max) = rig.area().bounds_m();
            return Err(InvalidParameter::new(
                "detect.max_cells",
                format!(
                    "is {}, but the tracking area ({:.1} x {:.1} m) at detect.cell_m {} m needs {cells:.3e} cells",
                    self.detect.max_cells,
                    max.x - min.x,
                    max.y - min.y,
                    self.detect.cell_m
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn printed_config_reads_back_the_same() {
        let mut config = TrackerConfig {
            particles: 1234,
            ..TrackerConfig::default()
        };
        config.detect.min_occupancy = 0.45;
        let text = config_to_toml(&config).unwrap();
        assert!(text.contains("lambda = 0.01\n"), "{text}");
        assert_eq!(parse_config(&text, "printed").unwrap(), config);
    }

    #[test]
    fn the_fixture_lists_every_default() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/tracker.toml");
        assert_eq!(load_config(&path).unwrap(), TrackerConfig::default());
        // Every field is written out: the file re-serialised has the same keys.
        let text = std::fs::read_to_string(&path).unwrap();
        let written: toml::Table = toml::from_str(&text).unwrap();
        let defaults = toml::Table::try_from(TrackerConfig::default()).unwrap();
        let keys = |t: &toml::Table| -> Vec<String> {
            let mut k: Vec<String> = t
                .iter()
                .flat_map(|(name, v)| match v.as_table() {
                    Some(sub) => sub.keys().map(|s| format!("{name}.{s}")).collect(),
                    None => vec![name.clone()],
                })
                .collect();
            k.sort();
            k
        };
        assert_eq!(keys(&written), keys(&defaults));
    }

    #[test]
    fn configs_a_tracker_cannot_run_with_are_refused() {
        let bad = [
            TrackerConfig {
                smoothing: 0.0,
                ..TrackerConfig::default()
            },
            TrackerConfig {
                z_range_m: [0.2, -0.2],
                ..TrackerConfig::default()
            },
            TrackerConfig {
                particles: 0,
                ..TrackerConfig::default()
            },
            TrackerConfig {
                min_views: 0,
                ..TrackerConfig::default()
            },
            TrackerConfig {
                end_band: 1.5,
                ..TrackerConfig::default()
            },
            TrackerConfig {
                partial_view_fraction: 0.0,
                ..TrackerConfig::default()
            },
            TrackerConfig {
                particles: 4_000_000_000,
                ..TrackerConfig::default()
            },
            TrackerConfig {
                min_particles_per_target: MAX_PARTICLES + 1,
                ..TrackerConfig::default()
            },
            TrackerConfig {
                swap_appearance_margin: f64::NAN,
                ..TrackerConfig::default()
            },
            TrackerConfig {
                max_particles: 1000,
                ..TrackerConfig::default()
            },
            TrackerConfig {
                max_particles: usize::MAX,
                particles: 4_000_000_000,
                ..TrackerConfig::default()
            },
        ];
        for config in bad {
            assert!(config.validate().is_err(), "{config:?}");
        }
        // Every table is checked, and the error gives the field, the value and the range.
        let mut floor = TrackerConfig::default();
        floor.cue.floor = 1.0;
        let mut sigmas = TrackerConfig::default();
        sigmas.segment.sigmas = f32::INFINITY;
        let mut jump = TrackerConfig::default();
        jump.rating.jump = f32::NAN;
        for (config, says) in [
            (floor, "cue.floor is 1, outside its range (0, 1)"),
            (sigmas, "segment.sigmas is inf, outside its range (0, 10]"),
            (jump, "rating.jump is NaN, outside its range (0, 1]"),
        ] {
            assert_eq!(config.validate().unwrap_err().to_string(), says);
        }
        assert!(TrackerConfig::default().validate().is_ok());
        let raised = TrackerConfig {
            max_particles: 5_000_000,
            particles: 3_000_000,
            ..TrackerConfig::default()
        };
        assert!(
            raised.validate().is_ok(),
            "the cap is the config's to raise"
        );
    }
}
