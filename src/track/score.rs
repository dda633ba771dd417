//! Particle scoring, the CPU path: for every hypothesis of a target, its region in each
//! scoring camera ([`occlusion::region`]), the sampled histogram's Bhattacharyya
//! coefficient and fill against the camera's model ([`appearance::bhattacharyya`]), the
//! weighted average over the cameras in camera order, and the colour likelihood
//! ([`appearance::likelihood`]). The GPU kernel (`shaders/score.wgsl`,
//! [`crate::gpu::score::ScoreKernel`]) has the same two steps, `views` and `combine`, and
//! takes the same [`TargetJob`]s.

use glam::DVec3;
use rayon::prelude::*;

use super::appearance::{self, Appearance, Score};
use crate::geometry::{Camera, PersonBox};
use crate::occlusion::{self, Span};
use crate::segment::Segmentation;

/// A target's camera that scores it.
#[derive(Debug, Clone, Copy)]
pub struct ViewJob<'a> {
    /// 1 where the target is visible, its uncovered fraction for a partial view.
    pub weight: f32,
    pub model: &'a Appearance,
    /// Nearer targets' spans: sample points inside them are skipped.
    pub exclude: &'a [Span],
}

/// One target's hypotheses and the cameras that score them (one entry per rig camera,
/// `None` where that camera does not score it).
#[derive(Debug, Clone)]
pub struct TargetJob<'a> {
    pub shape: PersonBox,
    pub particles: &'a [DVec3],
    pub views: Vec<Option<ViewJob<'a>>>,
}

impl TargetJob<'_> {
    /// 1 / the scoring cameras' weights summed in camera order (0 without any).
    pub fn inverse_weight(&self) -> f32 {
        let total: f32 = self.views.iter().flatten().map(|v| v.weight).sum();
        if total > 0.0 { 1.0 / total } else { 0.0 }
    }
}

/// What one hypothesis scores over its cameras.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Hypothesis {
    /// The colour likelihood (what the filter weighs by, before repulsion).
    pub likelihood: f32,
    /// Weighted mean coefficient and fill, and the least fill of any scoring camera.
    pub bc: f32,
    pub fill: f32,
    pub min_fill: f32,
}

/// `views`: one hypothesis in one camera.
pub fn view(
    camera: &Camera,
    seg: &Segmentation,
    shape: &PersonBox,
    position_m: DVec3,
    view: &ViewJob<'_>,
) -> Score {
    occlusion::region(camera, shape, position_m)
        .map(|region| appearance::bhattacharyya(seg, &region, view.model, view.exclude))
        .unwrap_or_default()
}

/// `combine`: one hypothesis over the job's cameras.
pub fn hypothesis(
    cameras: &[Camera],
    segs: &[Option<Segmentation>],
    job: &TargetJob<'_>,
    position_m: DVec3,
    lambda: f32,
    lambda_fill: f32,
) -> Hypothesis {
    let inv = job.inverse_weight();
    let (mut bc, mut fill, mut min_fill) = (0.0f32, 0.0f32, 1.0f32);
    for (c, v) in job.views.iter().enumerate() {
        let (Some(v), Some(seg)) = (v, &segs[c]) else {
            continue;
        };
        let score = view(&cameras[c], seg, &job.shape, position_m, v);
        bc += score.bc * v.weight;
        fill += score.fill * v.weight;
        min_fill = min_fill.min(score.fill);
    }
    let (bc, fill) = (bc * inv, fill * inv);
    Hypothesis {
        likelihood: appearance::likelihood(1.0 - bc, 1.0 - fill, lambda, lambda_fill),
        bc,
        fill,
        min_fill,
    }
}

/// Every particle's colour likelihood, in particle order, into `out`.
pub fn score_cpu(
    cameras: &[Camera],
    segs: &[Option<Segmentation>],
    job: &TargetJob<'_>,
    lambda: f32,
    lambda_fill: f32,
    out: &mut Vec<f32>,
) {
    job.particles
        .par_iter()
        .with_min_len(64)
        .map(|p| hypothesis(cameras, segs, job, *p, lambda, lambda_fill).likelihood)
        .collect_into_vec(out);
}
