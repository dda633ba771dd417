//! Where a step's image work runs, chosen once when the tracker is built: the CPU
//! ([`CpuScorer`], the reference) or the GPU kernels ([`super::backend::GpuStages`]). Both
//! label a frame set's pixels and score a planned frame set's hypotheses
//! ([`ScoringWork`]); the GPU also prepares the feature images of the cues it scores. The
//! tracker keeps the rest of the step: the integral images, the occlusion ordering,
//! resampling, the lifecycle and the detection scan. A GPU that fails mid-run is replaced
//! by the CPU, and the step carries on.

use rayon::prelude::*;

use super::weigh::CueMeans;
use super::{BackendError, TargetJob};
use crate::background::CameraBackground;
use crate::cue::{Cue, CueName, Model, Reference, hypotheses, score};
use crate::geometry::Camera;
use crate::gpu::GpuError;
use crate::gpu::cues::CueJob;
use crate::gpu::labels::Transfers;
use crate::occlusion::Region;
use crate::segment::{Light, LocalLight, Segmentation};

use image::RgbImage;

/// Per scoring target, the colour cue's packed means, and per cue beyond colour (in the
/// tracker's cue order) every particle's mean (`None`: no camera judged the target).
pub(super) type PlanScores = (Vec<Vec<u32>>, Vec<CueMeans>);

/// A frame set's scoring as the tracker planned it, handed to a [`Scorer`].
pub(super) struct ScoringWork<'a> {
    pub cameras: &'a [Camera],
    /// This frame set's labels (in on the CPU; on the GPU they are still on the device).
    pub segs: &'a [Option<Segmentation>],
    /// The cues beyond colour in use, their features prepared.
    pub cues: &'a [Box<dyn Cue>],
    /// Per scoring target, its particles and the views that score it.
    pub jobs: &'a [TargetJob<'a>],
    /// Per scoring target, cue and camera, what the CPU compares the cue's hypotheses
    /// with (`None` for the cues the scorer runs itself: [`Scorer::cue_names`]).
    pub references: &'a [Vec<Vec<Option<Reference>>>],
    /// Per cue the scorer runs itself and scoring target, what each view sends it.
    pub cue_jobs: &'a [Vec<CueJob>],
}

/// The backend of a tracker's image work.
pub(crate) trait Scorer: Send + Sync {
    /// "cpu", or "gpu: " and the adapter.
    fn name(&self) -> String;

    /// The cues beyond colour that this scorer scores itself (the CPU scores the others
    /// from [`ScoringWork::references`]).
    fn cue_names(&self) -> Vec<CueName>;

    /// Whether a frame set's labels come back with its scoring (so that the tracker waits
    /// for them after handing the scoring over, not before).
    fn labels_with_scores(&self) -> bool;

    /// Whether the labels it returns have their shadows confirmed across views already.
    fn confirms_shadows(&self) -> bool;

    /// Whether it can step on camera nodes' feeds (labels made elsewhere).
    fn takes_feeds(&self) -> bool;

    /// Starts labelling a frame set (a camera missing from it: `None`). `Ok(false)`: this
    /// scorer does not label, and the tracker labels on the CPU now.
    fn submit_labels(
        &mut self,
        images: &[Option<RgbImage>],
        lights: &[Light],
        locals: &[Option<LocalLight>],
    ) -> Result<bool, GpuError>;

    /// The labels of the last [`Scorer::submit_labels`] into `segs`. `Ok(false)`: none
    /// came, and the tracker labels on the CPU.
    fn collect_labels(&mut self, segs: &mut [Option<Segmentation>]) -> Result<bool, GpuError>;

    /// The feature images of the cues it scores, for a frame set (`delivered[c]`: camera
    /// `c` is in it).
    fn prepare_features(&mut self, delivered: &[bool]) -> Result<(), GpuError>;

    /// What a target's view sends cue `k` (of [`Scorer::cue_names`]) as its reference.
    fn cue_view_data(&self, k: usize, region: &Region, model: Option<&Model>) -> Option<Vec<i32>>;

    /// Every planned hypothesis scored, by colour and by every cue.
    fn score(&mut self, work: &ScoringWork<'_>) -> Result<PlanScores, GpuError>;

    /// What crossed the bus between the CPU and the device so far (`None` on the CPU).
    fn transfers(&self) -> Option<Transfers>;

    /// The device's own milliseconds per kernel pass in the last step (empty on the CPU
    /// or without timestamp queries).
    fn kernel_ms(&self) -> Vec<(&'static str, f64)>;

    /// Rewrites camera `c`'s background model where the labelling reads it (the CPU
    /// reads the tracker's own).
    fn write_background(&mut self, c: usize, background: &CameraBackground)
    -> Result<(), GpuError>;

    /// The same kind of scorer for a new background model (the GPU uploads it again).
    fn rebuilt(&self, setup: ScorerSetup<'_>) -> Result<Box<dyn Scorer>, BackendError>;
}

/// What a scorer is built from: the tracker's rig, background and segmentation state.
#[derive(Clone, Copy)]
pub(super) struct ScorerSetup<'a> {
    pub rig: &'a crate::rig::Rig,
    pub background: &'a crate::background::BackgroundModel,
    pub floor: &'a crate::segment::FloorViews,
    pub rows: &'a [Vec<(u32, u32)>],
    pub params: &'a crate::segment::SegmentParams,
    pub cue: &'a crate::cue::CueConfig,
}

/// The CPU's image work: the reference that the GPU's matches.
pub(crate) struct CpuScorer;

impl Scorer for CpuScorer {
    fn name(&self) -> String {
        "cpu".into()
    }
    fn cue_names(&self) -> Vec<CueName> {
        Vec::new()
    }
    fn labels_with_scores(&self) -> bool {
        false
    }
    fn confirms_shadows(&self) -> bool {
        false
    }
    fn takes_feeds(&self) -> bool {
        true
    }
    fn submit_labels(
        &mut self,
        _: &[Option<RgbImage>],
        _: &[Light],
        _: &[Option<LocalLight>],
    ) -> Result<bool, GpuError> {
        Ok(false)
    }
    fn collect_labels(&mut self, _: &mut [Option<Segmentation>]) -> Result<bool, GpuError> {
        Ok(false)
    }
    fn prepare_features(&mut self, _: &[bool]) -> Result<(), GpuError> {
        Ok(())
    }
    fn cue_view_data(&self, _: usize, _: &Region, _: Option<&Model>) -> Option<Vec<i32>> {
        None
    }

    /// With cues beyond colour on a rig small enough, one pass scores them all, so that
    /// each hypothesis is projected once.
    fn score(&mut self, work: &ScoringWork<'_>) -> Result<PlanScores, GpuError> {
        let one_pass =
            !work.cues.is_empty() && work.cameras.len() <= hypotheses::MAX_ONE_PASS_CAMERAS;
        Ok(cpu_scores(work, one_pass))
    }

    fn transfers(&self) -> Option<Transfers> {
        None
    }
    fn kernel_ms(&self) -> Vec<(&'static str, f64)> {
        Vec::new()
    }
    fn write_background(&mut self, _: usize, _: &CameraBackground) -> Result<(), GpuError> {
        Ok(())
    }
    fn rebuilt(&self, _: ScorerSetup<'_>) -> Result<Box<dyn Scorer>, BackendError> {
        Ok(Box::new(CpuScorer))
    }
}

/// The CPU's scores of `work`: colour and the cues in `one_pass`, or colour first and then
/// the cues (what a GPU that failed this frame set leaves to the CPU).
pub(super) fn cpu_scores(work: &ScoringWork<'_>, one_pass: bool) -> PlanScores {
    if one_pass {
        return work
            .jobs
            .par_iter()
            .zip(work.references)
            .map(|(job, refs)| {
                let mut out = Vec::new();
                let pass = hypotheses::ColourPass {
                    job,
                    segs: work.segs,
                    out: &mut out,
                };
                let cue_means = cue_means(work, job, refs, Some(pass));
                (out, cue_means)
            })
            .unzip();
    }
    let means = work
        .jobs
        .par_iter()
        .map(|job| {
            let mut out = Vec::new();
            score::score_cpu(work.cameras, work.segs, job, &mut out);
            out
        })
        .collect();
    (means, cpu_cue_means(work))
}

/// Per scoring target, every cue's means from [`ScoringWork::references`] (a cue without
/// references there comes out `None`).
pub(super) fn cpu_cue_means(work: &ScoringWork<'_>) -> Vec<CueMeans> {
    work.jobs
        .par_iter()
        .zip(work.references)
        .map(|(job, refs)| cue_means(work, job, refs, None))
        .collect()
}

/// Per cue beyond colour, every particle of `job` scored against `references`.
fn cue_means(
    work: &ScoringWork<'_>,
    job: &TargetJob<'_>,
    references: &[Vec<Option<Reference>>],
    colour: Option<hypotheses::ColourPass<'_, '_>>,
) -> CueMeans {
    hypotheses::cue_means(
        work.cameras,
        work.cues,
        &job.shape,
        job.particles,
        references,
        colour,
    )
}
