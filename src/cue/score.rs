//! Particle scoring, the CPU path: for every hypothesis of a target, its region in each
//! scoring camera ([`occlusion::region`]), the sampled histogram's score against the
//! camera's model ([`colour::bhattacharyya`]: integers), and the weighted means of the
//! coefficient and the fill over the cameras, as 16-bit fractions packed in one u32
//! ([`Means`]). The GPU kernel (`shaders/score.wgsl`, [`crate::gpu::score::ScoreKernel`])
//! has the same two steps, `views` and `combine`, takes the same [`TargetJob`]s and
//! returns the same u32 per particle. The likelihood, the only float step, is computed
//! from it on the CPU for either backend ([`Means::likelihood`]), so that both give the
//! filters bit-identical weights wherever their regions agree.

use glam::DVec3;
use rayon::prelude::*;

use super::colour::{self, Appearance, Score};
use crate::geometry::{Camera, PersonBox};
use crate::occlusion::{self, Span};
use crate::segment::Segmentation;

/// Camera weights in fixed point: `round(weight * 1024)`.
pub const WEIGHT_SCALE: f32 = 1024.0;

/// A camera weight in (0, 1] as the means use it (at least 1).
pub fn weight_q10(weight: f32) -> u32 {
    ((weight.clamp(0.0, 1.0) * WEIGHT_SCALE).round() as u32).max(1)
}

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

impl<'a> TargetJob<'a> {
    /// Scored at full weight in every camera that has a model, nothing excluded (a target
    /// no one hides: what the benches and parity tests score).
    pub fn unoccluded(
        shape: PersonBox,
        particles: &'a [DVec3],
        models: &'a [Option<Appearance>],
    ) -> TargetJob<'a> {
        let views = models
            .iter()
            .map(|m| {
                Some(ViewJob {
                    weight: 1.0,
                    model: m.as_ref()?,
                    exclude: &[],
                })
            })
            .collect();
        TargetJob {
            shape,
            particles,
            views,
        }
    }
}

/// A hypothesis's weighted mean coefficient and fill over its scoring cameras, as 16-bit
/// fractions ([`Score::bc_q16`], [`Score::fill_q16`]): `sum(w * q) / sum(w)`, floor, with
/// the weights of [`weight_q10`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Means {
    pub bc_q16: u32,
    pub fill_q16: u32,
}

impl Means {
    /// Over `(weight_q10, score)` pairs, in camera order.
    pub fn of(views: impl IntoIterator<Item = (u32, Score)>) -> Means {
        let (mut bc, mut fill, mut total) = (0u64, 0u64, 0u64);
        for (w, s) in views {
            bc += w as u64 * s.bc_q16() as u64;
            fill += w as u64 * s.fill_q16() as u64;
            total += w as u64;
        }
        if total == 0 {
            return Means::default();
        }
        Means {
            bc_q16: (bc / total) as u32,
            fill_q16: (fill / total) as u32,
        }
    }

    /// One u32: the coefficient in the low 16 bits, the fill in the high.
    pub fn pack(self) -> u32 {
        self.bc_q16 | (self.fill_q16 << 16)
    }

    pub fn unpack(packed: u32) -> Means {
        Means {
            bc_q16: packed & 0xffff,
            fill_q16: packed >> 16,
        }
    }

    pub fn bc(&self) -> f32 {
        self.bc_q16 as f32 / colour::BC_SCALE
    }

    pub fn fill(&self) -> f32 {
        self.fill_q16 as f32 / colour::FILL_SCALE as f32
    }

    /// The colour likelihood ([`colour::likelihood`]): what the filter weighs by,
    /// before the repulsion between targets.
    pub fn likelihood(&self, lambda: f32, lambda_fill: f32) -> f32 {
        colour::likelihood(1.0 - self.bc(), 1.0 - self.fill(), lambda, lambda_fill)
    }
}

/// What one hypothesis scores over its cameras.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Hypothesis {
    pub means: Means,
    /// The least fill of any scoring camera.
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
        .map(|region| colour::bhattacharyya(seg, &region, view.model, view.exclude))
        .unwrap_or_default()
}

/// `combine`: one hypothesis over the job's cameras.
pub fn hypothesis(
    cameras: &[Camera],
    segs: &[Option<Segmentation>],
    job: &TargetJob<'_>,
    position_m: DVec3,
) -> Hypothesis {
    let mut min_fill = 1.0f32;
    let scores = job.views.iter().enumerate().filter_map(|(c, v)| {
        let (v, seg) = (v.as_ref()?, segs[c].as_ref()?);
        let score = view(&cameras[c], seg, &job.shape, position_m, v);
        min_fill = min_fill.min(score.fill());
        Some((weight_q10(v.weight), score))
    });
    let means = Means::of(scores);
    Hypothesis { means, min_fill }
}

/// Every particle's packed [`Means`], in particle order, into `out`.
pub fn score_cpu(
    cameras: &[Camera],
    segs: &[Option<Segmentation>],
    job: &TargetJob<'_>,
    out: &mut Vec<u32>,
) {
    job.particles
        .par_iter()
        .with_min_len(64)
        .map(|p| hypothesis(cameras, segs, job, *p).means.pack())
        .collect_into_vec(out);
}
