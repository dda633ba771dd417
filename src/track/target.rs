//! A tracked target: identity, shape, per-camera appearance and its particle filter.

use glam::DVec3;
use rand_chacha::ChaCha8Rng;

use super::filter::ParticleFilter;
use crate::cue::colour::Appearance;
use crate::cue::{CueName, Model};
use crate::geometry::PersonBox;

#[derive(Debug, Clone)]
pub struct Target {
    /// Unique over the run among the targets tracked at once; a target that was lost or
    /// left takes its ID back when it is re-identified ([`super::reid`]).
    pub id: u64,
    /// Smoothed estimate of the box's ground point.
    pub position_m: DVec3,
    pub velocity_m_s: DVec3,
    pub shape: PersonBox,
    /// Per rig camera; `None` until the target has been seen unoccluded there.
    pub models: Vec<Option<Appearance>>,
    /// Per cue beyond colour (in the tracker's cue order) and rig camera, the cue's model;
    /// `None` where the cue needs none or the target has not been seen unoccluded there.
    pub cue_models: Vec<Vec<Option<Model>>>,
    /// Per cue in use, the best particle's mean score over its cameras in [0, 1] (colour:
    /// its Bhattacharyya coefficient); a cue that could not judge the target is left out.
    pub cue_scores: Vec<(CueName, f32)>,
    /// Per rig camera, from this frame's occlusion test.
    pub visible: Vec<bool>,
    /// Per rig camera, the fraction of the region that nearer targets leave uncovered.
    pub uncovered: Vec<f64>,
    /// Cameras that scored this frame (with a model, and visible or, with
    /// [`super::TrackerConfig::partial_view_fraction`] below 0.7, partly visible).
    pub scored_cameras: usize,
    /// Best particle likelihood this frame (0 while coasting).
    pub likelihood: f64,
    /// The best particle's mean Bhattacharyya coefficient and foreground fraction.
    pub bhattacharyya: f32,
    pub fill: f32,
    /// Smoothed `bhattacharyya * fill` of the best particle, used to pick the weaker of
    /// two duplicates.
    pub quality: f64,
    /// Foreground only this target explains, in its best visible camera (see
    /// [`super::TrackerConfig::min_support`]).
    pub support: f64,
    pub(crate) unsupported_frames: u32,
    pub filter: ParticleFilter,
    pub(crate) rng: ChaCha8Rng,
    pub(crate) low_frames: u32,
    /// Frame sets in a row in which its box was light in every camera that sees it
    /// ([`super::TrackerConfig::lit_frames`]).
    pub(crate) lit_frames: u32,
    pub(crate) merging_frames: u32,
    pub(crate) coast_frames: u32,
    pub(crate) outside_frames: u32,
    /// Where it was registered, and whether it has since been farther than
    /// [`super::lifecycle::MOVED_M`] from there.
    pub(crate) registered_m: glam::DVec2,
    pub(crate) registered_s: f64,
    pub(crate) has_moved: bool,
    /// Frame sets in which it has not moved since its registration and its box's top band
    /// has been emptier than a person's, less those in which it has not (see
    /// [`super::TrackerConfig::object_frames`]).
    pub(crate) object_frames: u32,
    pub age_frames: u64,
    /// The last estimates on the floor, with their timestamps (for the walking velocity).
    pub(crate) history: std::collections::VecDeque<(f64, glam::DVec2)>,
    /// The close pass this target is in, if it is in one.
    pub(crate) encounter: Option<super::crossing::Encounter>,
}

impl Target {
    pub fn is_coasting(&self) -> bool {
        self.coast_frames > 0
    }
}
