//! Rating the cues, the paper's section 5: per cue and camera, a five-class SVM
//! ([`svm::Classifier`]) reads the scene's features ([`features`]) and says how far the
//! cue can be trusted there now: Very Bad, Bad, OK, Good or Very Good. Every
//! [`RatingParams::every_frames`] frame sets, and at once when a camera's V histogram
//! jumps, each camera is rated; the classes become fusion weights ([`Class::weight`]),
//! with hysteresis ([`CueState`]): a Bad or Very Bad rating drops the cue in that camera,
//! and it comes back after a Good rating, or after two OK ones in a row.
//!
//! The default models are trained on synthetic scenes (`cuetrack cues label`, `cues
//! train`) and built into the binary from `fixtures/models/`; `[rating] models` points at
//! others.

pub mod features;
pub mod samples;
pub mod svm;

use std::path::PathBuf;

use image::RgbImage;

use crate::cue::CueName;
use crate::features::CameraFrames;
use crate::params::{InvalidParameter, Range};
use features::V_BINS;
pub use features::{Lens, Thumb};
pub use svm::{Classifier, ModelError};

/// The paper's five classes; the discriminants are the LIBSVM labels.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum Class {
    VeryBad = 1,
    Bad = 2,
    Ok = 3,
    Good = 4,
    VeryGood = 5,
}

impl Class {
    pub const ALL: [Class; 5] = [
        Class::VeryBad,
        Class::Bad,
        Class::Ok,
        Class::Good,
        Class::VeryGood,
    ];

    /// The class's label in a LIBSVM model.
    pub fn label(self) -> f64 {
        self as i32 as f64
    }

    pub fn from_label(label: f64) -> Option<Class> {
        Class::ALL.into_iter().find(|c| c.label() == label)
    }

    /// The fusion weight of a live cue rated so (a dropped cue weighs 0).
    ///
    /// | class | weight |
    /// |---|---|
    /// | Very Bad, Bad | 0 (dropped) |
    /// | OK | 0.5 |
    /// | Good | 0.75 |
    /// | Very Good | 1 |
    pub fn weight(self) -> f32 {
        match self {
            Class::VeryBad | Class::Bad => 0.0,
            Class::Ok => 0.5,
            Class::Good => 0.75,
            Class::VeryGood => 1.0,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Class::VeryBad => "very-bad",
            Class::Bad => "bad",
            Class::Ok => "ok",
            Class::Good => "good",
            Class::VeryGood => "very-good",
        }
    }
}

impl std::fmt::Display for Class {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Class {
    type Err = String;
    fn from_str(s: &str) -> Result<Class, String> {
        let key = s.trim().to_ascii_lowercase().replace([' ', '_'], "-");
        Class::ALL
            .into_iter()
            .find(|c| c.as_str() == key || (*c as i32).to_string() == key)
            .ok_or_else(|| {
                format!("class {s:?}: expected very-bad, bad, ok, good, very-good or 1 to 5")
            })
    }
}

/// Per camera name and cue name, a cue's rating there.
pub type CueWeights =
    std::collections::BTreeMap<String, std::collections::BTreeMap<String, CueWeight>>;

/// A cue's rating in a camera, as the link reports it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CueWeight {
    /// `null` before the first rating.
    pub class: Option<Class>,
    pub weight: f32,
}

/// `[rating]`: whether the cues are rated online, and how.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RatingParams {
    /// Adaptive fusion (the default): rate the cues and weigh them by their classes.
    /// Off: the fixed weights of `[cue.NAME]`.
    pub adaptive: bool,
    /// Every camera is rated every this many frame sets...
    pub every_frames: u32,
    /// ...and at once when its V histogram moved by more than this (half the L1
    /// distance, in [0, 1]) since its last rating.
    pub jump: f32,
    /// A folder with `NAME.model` files (LIBSVM format) to use instead of the built-in
    /// models; a cue without a file there keeps its built-in model.
    pub models: Option<PathBuf>,
    /// When every cue is dropped in every camera the targets coast: their particles move
    /// with this many times the usual process noise and are not scored.
    pub coast_noise: f64,
}

impl Default for RatingParams {
    fn default() -> Self {
        RatingParams {
            adaptive: true,
            every_frames: 10,
            jump: 0.15,
            models: None,
            coast_noise: 2.0,
        }
    }
}

impl RatingParams {
    /// Checks every number against [`RatingParams::RANGES`] (as a tracker config's
    /// `[rating]`; the tracker's config checks it with the rest).
    pub fn validate(&self) -> Result<(), InvalidParameter> {
        let mut table = toml::Table::new();
        let value = toml::Value::try_from(self)
            .map_err(|e| InvalidParameter::new("rating", e.to_string()))?;
        table.insert("rating".into(), value);
        crate::params::check_ranges(&toml::Value::Table(table), &[("rating", Self::RANGES)])
    }

    /// The range of each number (`[rating]`).
    pub const RANGES: &'static [(&'static str, Range)] = &[
        ("every_frames", Range::closed(1.0, 1e6)),
        ("jump", Range::FRACTION),
        ("coast_noise", Range::closed(1.0, 100.0)),
    ];
}

/// The built-in model of a cue (LIBSVM text).
pub fn builtin_model(cue: CueName) -> &'static str {
    match cue {
        CueName::Colour => include_str!("../../fixtures/models/colour.model"),
        CueName::Edges => include_str!("../../fixtures/models/edges.model"),
        CueName::Motion => include_str!("../../fixtures/models/motion.model"),
        CueName::Flow => include_str!("../../fixtures/models/flow.model"),
    }
}

/// The classifiers of `cues`: from `folder` where it has `NAME.model`, else built in.
pub fn load_models(
    cues: &[CueName],
    folder: Option<&std::path::Path>,
) -> Result<Vec<Option<Classifier>>, ModelError> {
    cues.iter()
        .map(|&cue| {
            let n = features::len(cue);
            if let Some(path) = folder.map(|f| f.join(format!("{cue}.model")))
                && path.exists()
            {
                return Classifier::load(&path, n).map(Some);
            }
            Classifier::read(builtin_model(cue).as_bytes(), &format!("built-in {cue}"), n).map(Some)
        })
        .collect()
}

/// A cue's rating in one camera.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CueState {
    /// The latest class (`None` before the first rating).
    pub class: Option<Class>,
    /// Whether the cue is in use in this camera.
    pub live: bool,
    /// OK ratings in a row while dropped.
    #[serde(skip)]
    ok_streak: u32,
    /// The class before the latest.
    #[serde(skip)]
    previous: Option<Class>,
}

impl Default for CueState {
    fn default() -> Self {
        CueState {
            class: None,
            live: true,
            ok_streak: 0,
            previous: None,
        }
    }
}

impl CueState {
    /// Takes a new rating: Bad or worse drops a live cue; a dropped one comes back after
    /// a Good rating or two OK ones in a row.
    pub fn rate(&mut self, class: Class) {
        self.previous = self.class.replace(class);
        if self.live {
            if class <= Class::Bad {
                self.live = false;
                self.ok_streak = 0;
            }
        } else if class >= Class::Good {
            self.live = true;
        } else if class == Class::Ok {
            self.ok_streak += 1;
            if self.ok_streak >= 2 {
                self.live = true;
            }
        } else {
            self.ok_streak = 0;
        }
        if self.live {
            self.ok_streak = 0;
        }
    }

    /// The weight the cue has in this camera: while live, the better of its last two
    /// classes' (1 before the first rating), so that one rating down at a passing moment
    /// (a lamp switched on, a jump of the light) does not re-weigh it; 0 while dropped.
    pub fn weight(&self) -> f32 {
        match (self.live, self.class) {
            (false, _) => 0.0,
            (true, None) => 1.0,
            (true, Some(c)) => self.previous.map_or(c, |p| p.max(c)).weight(),
        }
    }
}

/// One camera's rating state.
#[derive(Debug, Clone, Default)]
struct CameraRating {
    thumb: Option<Thumb>,
    previous: Option<Thumb>,
    /// The V histogram at the camera's last rating.
    rated_v: Option<[f32; V_BINS]>,
    /// The thumb of the camera's trained background, for the lens features.
    background: Option<Thumb>,
    /// What the lens showed at the camera's last rating.
    lens: Option<features::Lens>,
    cues: Vec<CueState>,
}

/// The online rating of a tracker's cues in every camera.
pub struct Rater {
    params: RatingParams,
    cues: Vec<CueName>,
    /// `None`: the cue's features are taken but it is not classified (labelling).
    models: Vec<Option<Classifier>>,
    cameras: Vec<CameraRating>,
}

/// The rating of a camera's cue, as reported.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Rating {
    pub cue: CueName,
    pub class: Option<Class>,
    pub weight: f32,
}

impl Rater {
    /// A rater of `cues` (each with its classifier, in the same order; `None` for one
    /// whose features are only taken) for `cameras`.
    pub fn new(
        params: RatingParams,
        cues: Vec<CueName>,
        models: Vec<Option<Classifier>>,
        cameras: usize,
    ) -> Rater {
        assert_eq!(cues.len(), models.len(), "one classifier per cue");
        let n = cues.len();
        Rater {
            params,
            cues,
            models,
            cameras: (0..cameras)
                .map(|_| CameraRating {
                    cues: vec![CueState::default(); n],
                    ..CameraRating::default()
                })
                .collect(),
        }
    }

    /// Sets the backgrounds the lens features compare each camera's frames with (a model
    /// per camera, in rig order; a camera without one keeps neutral lens features).
    pub fn set_backgrounds(&mut self, model: &crate::background::BackgroundModel) {
        for (camera, b) in self.cameras.iter_mut().zip(&model.cameras) {
            camera.background = Some(Thumb::of_raw(b.width_px, b.height_px, &b.mean));
        }
    }

    /// Takes frame set `index` (`images[c]`: `None` where camera `c` delivered nothing;
    /// `frames`: the tracker's frame state, where kept) and rates the cameras that are due:
    /// every `every_frames` frame sets, or whose V histogram jumped. Returns the cameras
    /// it rated, each with its cues' features.
    pub fn observe(
        &mut self,
        index: u64,
        images: &[Option<RgbImage>],
        frames: &[Option<CameraFrames>],
    ) -> Vec<(usize, Vec<Vec<f32>>)> {
        use rayon::prelude::*;
        let thumbs: Vec<Option<Thumb>> = images
            .par_iter()
            .map(|image| image.as_ref().map(Thumb::of))
            .collect();
        self.observe_thumbs(index, thumbs, frames)
    }

    /// [`Rater::observe`] on the cameras' thumbs (as camera nodes send them).
    pub fn observe_thumbs(
        &mut self,
        index: u64,
        thumbs: Vec<Option<Thumb>>,
        frames: &[Option<CameraFrames>],
    ) -> Vec<(usize, Vec<Vec<f32>>)> {
        use rayon::prelude::*;
        let due = index.is_multiple_of(self.params.every_frames as u64);
        let (cues, models, threshold) = (&self.cues, &self.models, self.params.jump);
        // Cameras in parallel: each one's thumb, and its rating where it is due.
        let mut thumbs = thumbs;
        thumbs.resize(self.cameras.len(), None);
        self.cameras
            .par_iter_mut()
            .zip(thumbs)
            .enumerate()
            .filter_map(|(c, (camera, thumb))| {
                let Some(thumb) = thumb else {
                    // No frame: nothing to compare the next one with.
                    camera.previous = None;
                    camera.thumb = None;
                    return None;
                };
                let v = thumb.v_histogram();
                camera.previous = camera.thumb.replace(thumb);
                let jump = camera
                    .rated_v
                    .map(|r| features::histogram_jump(&r, &v))
                    .unwrap_or(0.0);
                if !(due || jump > threshold || camera.rated_v.is_none()) {
                    return None;
                }
                let thumb = camera.thumb.as_ref()?;
                let lens = camera
                    .background
                    .as_ref()
                    .map(|b| features::Lens::of(thumb, Some(b)));
                let view = features::View {
                    thumb,
                    previous: camera.previous.as_ref(),
                    jump,
                    frames: frames.get(c).and_then(Option::as_ref),
                    lens: lens.unwrap_or(features::Lens::CLEAR),
                };
                let features: Vec<Vec<f32>> =
                    cues.iter().map(|&q| features::of(q, &view)).collect();
                for ((x, model), state) in features.iter().zip(models).zip(&mut camera.cues) {
                    if let Some(model) = model {
                        state.rate(model.classify(x));
                    }
                }
                camera.rated_v = Some(v);
                camera.lens = lens;
                Some((c, features))
            })
            .collect()
    }

    /// The weight of `cue` in camera `camera` (1 for a cue not rated).
    pub fn weight(&self, camera: usize, cue: CueName) -> f32 {
        let Some(q) = self.cues.iter().position(|&c| c == cue) else {
            return 1.0;
        };
        self.cameras
            .get(camera)
            .map(|c| c.cues[q].weight())
            .unwrap_or(1.0)
    }

    /// Whether camera `camera`'s latest rating put some cue at [`Class::Ok`] or worse
    /// (whatever its weight: one such rating does not yet re-weigh a live cue).
    pub fn rated_down(&self, camera: usize) -> bool {
        self.cameras.get(camera).is_some_and(|c| {
            c.thumb.is_some()
                && c.cues
                    .iter()
                    .any(|s| s.class.is_some_and(|k| k <= Class::Ok))
        })
    }

    /// What is wrong with camera `camera`'s lens at its latest rating, in words
    /// ([`features::Lens::trouble`]; `None` where nothing is, or no background is known).
    pub fn lens_trouble(&self, camera: usize) -> Option<String> {
        let c = self.cameras.get(camera)?;
        c.thumb.as_ref()?;
        c.lens.as_ref()?.trouble()
    }

    /// Whether every cue is dropped in every camera that delivered a frame.
    pub fn all_dropped(&self) -> bool {
        let mut any = false;
        for camera in self.cameras.iter().filter(|c| c.thumb.is_some()) {
            any = true;
            if camera.cues.iter().any(|s| s.weight() > 0.0) {
                return false;
            }
        }
        any
    }

    /// Per camera, every rated cue's class and weight.
    pub fn ratings(&self) -> Vec<Vec<Rating>> {
        self.cameras
            .iter()
            .map(|camera| {
                self.cues
                    .iter()
                    .zip(&camera.cues)
                    .map(|(&cue, s)| Rating {
                        cue,
                        class: s.class,
                        weight: s.weight(),
                    })
                    .collect()
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_drops_a_cue_and_it_comes_back_only_when_it_stays_ok() {
        let mut s = CueState::default();
        assert_eq!(s.weight(), 1.0);
        s.rate(Class::Good);
        assert_eq!(s.weight(), 0.75);
        s.rate(Class::Bad);
        assert_eq!(s.weight(), 0.0);
        s.rate(Class::Ok);
        assert_eq!(s.weight(), 0.0, "one OK rating is not enough");
        s.rate(Class::Bad);
        s.rate(Class::Ok);
        assert_eq!(s.weight(), 0.0, "the streak starts again after a Bad one");
        s.rate(Class::Ok);
        assert_eq!(s.weight(), 0.5);
        s.rate(Class::VeryBad);
        s.rate(Class::VeryGood);
        assert_eq!(s.weight(), 1.0, "Good or better brings it back at once");
    }

    #[test]
    fn classes_parse_by_name_and_number() {
        for c in Class::ALL {
            assert_eq!(c.as_str().parse::<Class>(), Ok(c));
            assert_eq!(Class::from_label(c.label()), Some(c));
        }
        assert_eq!("Very Bad".parse::<Class>(), Ok(Class::VeryBad));
        assert_eq!("4".parse::<Class>(), Ok(Class::Good));
        assert!("so-so".parse::<Class>().is_err());
    }
}
