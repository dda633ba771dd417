//! The cue layer: what the tracker and the GPU kernels agree on when they score a
//! hypothesis. It sits below both `track` and `gpu`.
//!
//! - [`score`]: the scoring contract of the colour cue, hypothesis jobs
//!   ([`score::TargetJob`]), views, excluded spans and the integer means that come back per
//!   particle from the CPU ([`score::score_cpu`]) or the GPU kernel (`gpu::score`);
//! - [`colour`]: the paper's colour cue, 10x10 hue-saturation histograms compared by the
//!   Bhattacharyya coefficient;
//! - [`edges`], [`motion`], [`flow`]: the cues beyond colour, each a [`Cue`];
//! - [`hypotheses`]: the CPU pass that scores every particle with every cue;
//! - [`fusion`]: how the cues' likelihoods become one particle weight.
//!
//! Every cue's per-hypothesis score is an integer, a 16-bit fraction of "how well this
//! region agrees with the cue's reference" (`score_q16` in [0, 65535]); only the
//! likelihood and the fusion are floating point.

pub mod colour;
pub mod edges;
pub mod flow;
pub mod fusion;
pub mod hypotheses;
pub mod images;
pub mod motion;
pub mod score;

use std::sync::Arc;

use crate::features::CameraFrames;
use crate::occlusion::Region;
use crate::params::{InvalidParameter, Range, RangeTable};
use crate::segment::Segmentation;
use images::FeedStore;

/// 16-bit fractions: `score_q16 / 65535`.
pub const SCORE_SCALE: u32 = 65535;

/// The cues, in the order their stages run and their scores are reported.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum CueName {
    Colour,
    Edges,
    Motion,
    Flow,
}

impl CueName {
    pub const ALL: [CueName; 4] = [
        CueName::Colour,
        CueName::Edges,
        CueName::Motion,
        CueName::Flow,
    ];

    /// Its config table (`[cue.NAME]`), JSON key and stage name.
    pub fn as_str(self) -> &'static str {
        match self {
            CueName::Colour => "colour",
            CueName::Edges => "edges",
            CueName::Motion => "motion",
            CueName::Flow => "flow",
        }
    }
}

impl std::fmt::Display for CueName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for CueName {
    type Err = String;
    fn from_str(s: &str) -> Result<CueName, String> {
        CueName::ALL
            .into_iter()
            .find(|c| c.as_str() == s)
            .ok_or_else(|| format!("cue {s:?}: expected colour, edges, motion or flow"))
    }
}

/// A comma-separated cue list (`colour,edges`): each named once, colour first if at all.
pub fn parse_list(s: &str) -> Result<Vec<CueName>, String> {
    let mut cues: Vec<CueName> = s
        .split(',')
        .map(|c| c.trim().parse())
        .collect::<Result<_, _>>()?;
    cues.sort();
    if cues.windows(2).any(|w| w[0] == w[1]) {
        return Err(format!("cue list {s:?} names a cue twice"));
    }
    if cues.is_empty() {
        return Err("the cue list is empty".into());
    }
    Ok(cues)
}

/// A cue's reference model of a target in one camera, taken at registration: fixed-point
/// integers whose meaning the cue defines (a square-rooted histogram for edges).
pub type Model = Arc<[i32]>;

/// What a target's hypotheses in one camera are compared with in this frame set: built
/// from the model, or measured now (the flow of the target's region), with a weight in
/// (0, 1] as `weight_q10`, for a cue whose evidence varies by camera (every cue here
/// uses 1024, full weight; a camera without evidence gets no reference instead).
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    pub data: Vec<i32>,
    pub weight_q10: u32,
}

/// Where a cue's reference for a target is taken: camera `camera`, with its frame state
/// (`None` where the tracker has none: the camera's features came from a camera node), the
/// target's region at its current estimate (where it was in the previous frame), the
/// camera's labels, and the target's model there where the cue keeps one.
#[derive(Clone, Copy)]
pub struct ReferenceAt<'a> {
    pub camera: usize,
    pub frames: Option<&'a CameraFrames>,
    pub region: &'a Region,
    pub seg: &'a Segmentation,
    pub model: Option<&'a Model>,
}

/// A cue beyond colour: per-camera feature images, a model at registration, a reference
/// per frame set, an integer score per hypothesis and view, a likelihood, and features
/// describing how well it can work in the current scene.
pub trait Cue: Send + Sync {
    fn name(&self) -> CueName;

    /// Derives this cue's feature images of every camera from its frame state (`None`: the
    /// camera delivered no frame in this set), cameras in parallel.
    fn prepare(&mut self, frames: &[Option<CameraFrames>]);

    /// A reference model from a target's region, or `None` where the cue needs none or the
    /// region holds too little to build one.
    fn model(&self, camera: usize, region: &Region, seg: &Segmentation) -> Option<Model>;

    /// The store of the feature images a camera node sends of this cue (`None`: the cue
    /// takes none, it needs the frames).
    fn feed_images(&self) -> Option<&dyn FeedStore> {
        None
    }

    /// [`Cue::feed_images`], to install a node's.
    fn feed_images_mut(&mut self) -> Option<&mut dyn FeedStore> {
        None
    }

    /// Camera `camera`'s feature images from the last [`Cue::prepare`], encoded for a
    /// camera node to send (`None`: there are none, or the cue keeps none).
    fn export(&self, camera: usize) -> Option<Vec<u8>> {
        self.feed_images()?.export(camera)
    }

    /// Installs feature images a camera node prepared ([`Cue::export`]'s encoding) in
    /// place of [`Cue::prepare`]'s; `None` clears the camera's. An encoding that does not
    /// fit (or is larger than the camera's `image_px`) is refused and leaves the camera
    /// without features.
    fn import(
        &mut self,
        camera: usize,
        data: Option<&[u8]>,
        image_px: (u32, u32),
    ) -> Result<(), String> {
        let name = self.name();
        match (self.feed_images_mut(), data) {
            (Some(store), _) => store.import_feed(camera, data, name, image_px),
            (None, None) => Ok(()),
            (None, Some(_)) => Err(format!(
                "{name} takes no feature images: it needs the frames"
            )),
        }
    }

    /// Whether [`Cue::reference`] needs a model from [`Cue::model`].
    fn needs_model(&self) -> bool;

    /// The reference this frame set's hypotheses of a target are compared with in one
    /// camera (`at`), or `None` where the cue cannot say anything there now.
    fn reference(&self, at: &ReferenceAt<'_>) -> Option<Reference>;

    /// One hypothesis's region in one camera against the reference, in [0, 65535].
    fn score(&self, camera: usize, region: &Region, reference: &Reference) -> u32;

    /// The likelihood of a hypothesis whose weighted mean score over its cameras is
    /// `mean_q16`, in (0, 1].
    fn likelihood(&self, mean_q16: u32) -> f64;

    /// Features that describe the cue's quality in the current scene in camera `camera`,
    /// computed when asked (for a rating of the cues; nothing calls it yet).
    fn quality(&self, camera: usize, frames: &CameraFrames) -> Vec<f32>;
}

/// Everything about the cues a tracker is configured with: `[cue]` and `[cue.NAME]`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CueConfig {
    /// The cues in use.
    pub enabled: Vec<CueName>,
    /// The fusion's floor beta (see [`fusion`]): one failing cue of weight `omega` can cut
    /// a hypothesis's weight against the best by at most `beta^omega`.
    pub floor: f64,
    pub colour: ColourParams,
    pub edges: edges::EdgesParams,
    pub motion: motion::MotionParams,
    pub flow: flow::FlowParams,
}

impl Default for CueConfig {
    fn default() -> Self {
        CueConfig {
            enabled: vec![CueName::Colour, CueName::Edges],
            floor: 0.03,
            colour: ColourParams::default(),
            edges: edges::EdgesParams::default(),
            motion: motion::MotionParams::default(),
            flow: flow::FlowParams::default(),
        }
    }
}

impl CueConfig {
    /// The range of each number of `[cue]` and `[cue.NAME]`.
    pub const RANGES: &'static [RangeTable] = &[
        ("cue", &[("floor", Range::open(0.0, 1.0))]),
        ("cue.colour", &[WEIGHT]),
        ("cue.edges", &[WEIGHT, LAMBDA]),
        (
            "cue.motion",
            &[
                WEIGHT,
                LAMBDA,
                ("diff_levels", Range::closed(1.0, 255.0)),
                ("duration_frames", Range::closed(1.0, 255.0)),
                ("min_evidence", Range::UNIT),
            ],
        ),
        (
            "cue.flow",
            &[
                WEIGHT,
                LAMBDA,
                ("tolerance_px", Range::above(0.0, 10_000.0)),
                ("max_fb_error_px", Range::above(0.0, 1_000.0)),
                ("min_points", Range::closed(1.0, 10_000.0)),
            ],
        ),
    ];
}

/// Every cue's fusion weight.
const WEIGHT: (&str, Range) = ("weight", Range::closed(0.0, 100.0));
/// Every cue's variance (beside colour's, which is the tracker's `lambda`).
const LAMBDA: (&str, Range) = ("lambda", Range::above(0.0, 100.0));

/// The colour cue's fusion weight (its likelihood's parameters are the tracker's
/// `lambda` and `lambda_fill`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ColourParams {
    pub weight: f64,
}

impl Default for ColourParams {
    fn default() -> Self {
        ColourParams { weight: 1.0 }
    }
}

impl CueConfig {
    /// The fusion weight of a cue.
    pub fn weight(&self, cue: CueName) -> f64 {
        match cue {
            CueName::Colour => self.colour.weight,
            CueName::Edges => self.edges.weight,
            CueName::Motion => self.motion.weight,
            CueName::Flow => self.flow.weight,
        }
    }

    /// Checks the list of cues (the numbers are checked against [`CueConfig::RANGES`] with
    /// the tracker's); the error names the field.
    pub fn validate(&self) -> Result<(), InvalidParameter> {
        if self.enabled.is_empty() {
            return Err(InvalidParameter::new(
                "cue.enabled",
                "must name at least one cue",
            ));
        }
        let mut sorted = self.enabled.clone();
        sorted.sort();
        if sorted.windows(2).any(|w| w[0] == w[1]) {
            return Err(InvalidParameter::new("cue.enabled", "names a cue twice"));
        }
        Ok(())
    }

    /// The cues beyond colour that are enabled, built for `cameras` cameras, in
    /// [`CueName`] order, each once: the registry.
    pub fn build(&self, cameras: usize) -> Vec<Box<dyn Cue>> {
        let mut cues: Vec<Box<dyn Cue>> = Vec::new();
        for name in &self.enabled {
            match name {
                CueName::Colour => {}
                CueName::Edges => cues.push(Box::new(edges::Edges::new(self.edges, cameras))),
                CueName::Motion => cues.push(Box::new(motion::Motion::new(self.motion, cameras))),
                CueName::Flow => cues.push(Box::new(flow::Flow::new(self.flow, cameras))),
            }
        }
        cues.sort_by_key(|c| c.name());
        cues.dedup_by_key(|c| c.name());
        cues
    }
}

/// Whether a feature image of `width_px` x `height_px` fits a camera of `image_px`.
pub fn check_image_size(width_px: u32, height_px: u32, image_px: (u32, u32)) -> Result<(), String> {
    if width_px > image_px.0 || height_px > image_px.1 {
        return Err(format!(
            "a {width_px}x{height_px} image for a {}x{} camera",
            image_px.0, image_px.1
        ));
    }
    Ok(())
}

/// A 16-bit fraction `num / den` (floor), 0 where `den` is 0.
#[inline]
pub fn fraction_q16(num: u64, den: u64) -> u32 {
    if den == 0 {
        return 0;
    }
    ((num.min(den) * SCORE_SCALE as u64) / den) as u32
}

/// The weighted mean of `(weight_q10, score_q16)` pairs (floor), `None` without weight.
pub fn mean_q16(views: impl IntoIterator<Item = (u32, u32)>) -> Option<u32> {
    let (mut sum, mut total) = (0u64, 0u64);
    for (w, s) in views {
        sum += w as u64 * s as u64;
        total += w as u64;
    }
    (total > 0).then(|| (sum / total) as u32)
}

/// The likelihood shared by the cues beyond colour, `exp(-(1 - g) / (2 lambda))` for the
/// mean score `g`: as the colour cue's, a Gaussian with variance `lambda` in the distance
/// `d = sqrt(1 - g)`, that is an exponential in the disagreement `1 - g` (the model that
/// `cuetrack cues calibrate` fits).
#[inline]
pub fn gaussian_likelihood(mean_q16: u32, lambda: f64) -> f64 {
    let disagreement = 1.0 - mean_q16 as f64 / SCORE_SCALE as f64;
    (-disagreement.max(0.0) / (2.0 * lambda)).exp()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cue_lists_parse_and_bad_ones_are_named() {
        assert_eq!(
            parse_list("flow,colour").unwrap(),
            vec![CueName::Colour, CueName::Flow]
        );
        assert!(parse_list("colour,colour").unwrap_err().contains("twice"));
        assert!(
            parse_list("colour,sound")
                .unwrap_err()
                .contains("\"sound\"")
        );
        assert!(CueConfig::default().validate().is_ok());
        let twice = CueConfig {
            enabled: vec![CueName::Colour, CueName::Edges, CueName::Colour],
            ..CueConfig::default()
        };
        assert_eq!(twice.validate().unwrap_err().field, "cue.enabled");
    }

    #[test]
    fn means_and_fractions_are_floors() {
        assert_eq!(fraction_q16(1, 3), 21845);
        assert_eq!(fraction_q16(5, 0), 0);
        assert_eq!(mean_q16([(1024, 100), (512, 200)]), Some(133));
        assert_eq!(mean_q16([]), None);
        assert_eq!(gaussian_likelihood(SCORE_SCALE, 0.1), 1.0);
    }
}
