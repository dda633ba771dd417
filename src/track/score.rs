//! Step 3's scoring, planned once per frame set: which targets score and in which
//! cameras, the cues' references, the GPU's one submission where it runs, and the CPU's
//! share; [`super::weigh`] turns the scores into particle weights.

use glam::DVec2;
use rayon::prelude::*;

use std::time::Instant;

use super::backend::GpuCueMeans;
use super::{InputRef, StageTimes, Target, TargetJob, Tracker, ViewJob, ms};
use crate::cue::{CueName, Model, Reference, hypotheses, score};
use crate::gpu::cues::{CueJob, CueViewInput};
use crate::occlusion::{Region, Span};

use super::weigh::{
    CueMeans, CueScoring, Scored, Weighed, apply_weights, move_and_pick_views, nearer_spans,
    weights_of,
};
/// Which targets score this frame set and how: per target, the weight of each camera that
/// scores it (`None`: the target coasts); per target and camera, the spans of the nearer
/// targets its views skip; and the scoring targets, in order (`indices[k]` is the target of
/// the `k`-th job).
struct ScoringPlan {
    picked: Vec<Option<Vec<Option<f32>>>>,
    excludes: Vec<Vec<Vec<Span>>>,
    indices: Vec<usize>,
}

/// Per scoring target, the colour cue's packed means and each cue's means.
type PlanScores = (Vec<Vec<u32>>, Vec<CueMeans>);

impl Tracker {
    /// Step 3 without the resampling: every filter moves its particles, every particle is
    /// scored (on the CPU per target, or in one GPU submission for all of them), and the
    /// weights are set.
    pub(super) fn weigh_filters(&mut self, input: InputRef<'_>, times: &mut StageTimes) {
        // Without the GPU (or after it failed this frame set) the CPU scores on its labels.
        if self.gpu.is_none() {
            self.await_labels_timed(input, times);
        }
        let plan = self.plan_scoring();
        let (means, cue_means) = self.score_plan(&plan, input, times);
        self.apply_scores(&plan, &means, &cue_means);
    }

    /// Moves every filter's particles and picks the cameras that score each target.
    fn plan_scoring(&mut self) -> ScoringPlan {
        let config = &self.config;
        let in_set = &self.in_set;
        let coast = self.all_dropped;
        let picked: Vec<Option<Vec<Option<f32>>>> = self
            .targets
            .par_iter_mut()
            .map(|t| move_and_pick_views(t, in_set, config, coast))
            .collect();
        let excludes: Vec<Vec<Vec<Span>>> = (0..self.targets.len())
            .map(|i| nearer_spans(&self.regions, i))
            .collect();
        let indices: Vec<usize> = (0..picked.len()).filter(|&i| picked[i].is_some()).collect();
        ScoringPlan {
            picked,
            excludes,
            indices,
        }
    }

    /// Scores the planned hypotheses: the cues' references, then the GPU's one submission
    /// (where it runs), then the CPU's share.
    fn score_plan(
        &mut self,
        plan: &ScoringPlan,
        input: InputRef<'_>,
        times: &mut StageTimes,
    ) -> PlanScores {
        // On the CPU path with cues beyond colour, one pass scores them all, so that each
        // hypothesis is projected once.
        let one_pass = self.gpu.is_none()
            && !self.cues.is_empty()
            && self.rig.cameras().len() <= hypotheses::MAX_ONE_PASS_CAMERAS;
        let on_gpu = self.gpu.as_ref().map(|g| g.cue_names()).unwrap_or_default();
        // A cue the CPU scores may read the labels for its references (flow picks its
        // points on the foreground): they are needed before the scoring.
        if self.cues.iter().any(|c| !on_gpu.contains(&c.name())) {
            self.await_labels_timed(input, times);
        }
        let references = self.all_references(&plan.indices, &plan.picked, &on_gpu, times);
        let gpu_scored = self.score_on_gpu(plan, &on_gpu);
        self.await_labels_timed(input, times);
        if one_pass {
            self.score_one_pass(plan, &references)
        } else {
            self.merge_scores(plan, &references, gpu_scored, &on_gpu)
        }
    }

    /// The GPU scores everything it can in one submission; its wait also brings this frame
    /// set's labels back. `None` on the CPU path, or where the GPU failed (this frame set
    /// the GPU's cues stay silent; the CPU labels and scores colour, and the next frame set
    /// everything).
    fn score_on_gpu(
        &mut self,
        plan: &ScoringPlan,
        on_gpu: &[CueName],
    ) -> Option<(Vec<Vec<u32>>, GpuCueMeans)> {
        if self.gpu.is_none() || plan.indices.is_empty() {
            return None;
        }
        let cue_jobs = self.gpu_cue_jobs(&plan.indices, &plan.picked, on_gpu);
        let jobs = jobs_of(&self.targets, &plan.indices, &plan.picked, &plan.excludes);
        let scored = self.gpu.as_mut().map(|gpu| gpu.score(&jobs, &cue_jobs));
        drop(jobs);
        match scored {
            Some(Ok(scored)) => Some(scored),
            Some(Err(e)) => {
                self.gpu_failed("scoring", e);
                None
            }
            None => None,
        }
    }

    /// The CPU's one pass over every cue, each hypothesis projected once.
    fn score_one_pass(
        &self,
        plan: &ScoringPlan,
        references: &[Vec<Vec<Option<Reference>>>],
    ) -> PlanScores {
        let segs = &self.segmentations;
        let jobs = jobs_of(&self.targets, &plan.indices, &plan.picked, &plan.excludes);
        jobs.par_iter()
            .zip(&plan.indices)
            .zip(references)
            .map(|((job, &i), refs)| {
                let mut out = Vec::new();
                let pass = hypotheses::ColourPass {
                    job,
                    segs,
                    out: &mut out,
                };
                let cue_means = self.cue_means(i, refs, Some(pass));
                (out, cue_means)
            })
            .unzip()
    }

    /// Colour's means from the GPU (or the CPU where the GPU did not score), the cues the
    /// GPU scores from it, the others from the CPU.
    fn merge_scores(
        &self,
        plan: &ScoringPlan,
        references: &[Vec<Vec<Option<Reference>>>],
        gpu_scored: Option<(Vec<Vec<u32>>, GpuCueMeans)>,
        on_gpu: &[CueName],
    ) -> PlanScores {
        let (segs, cameras) = (&self.segmentations, self.rig.cameras());
        let cpu = || -> Vec<Vec<u32>> {
            let jobs = jobs_of(&self.targets, &plan.indices, &plan.picked, &plan.excludes);
            jobs.par_iter()
                .map(|job| {
                    let mut out = Vec::new();
                    score::score_cpu(cameras, segs, job, &mut out);
                    out
                })
                .collect()
        };
        let (means, gpu_means) = gpu_scored.unwrap_or_else(|| (cpu(), Vec::new()));
        // The CPU scores the cues the GPU does not.
        let cpu_only = |refs: &Vec<Vec<Option<Reference>>>| -> Vec<Vec<Option<Reference>>> {
            refs.iter()
                .zip(&self.cues)
                .map(|(r, cue)| {
                    if on_gpu.contains(&cue.name()) {
                        vec![None; r.len()]
                    } else {
                        r.clone()
                    }
                })
                .collect()
        };
        let mut cue_means: Vec<CueMeans> = plan
            .indices
            .par_iter()
            .zip(references)
            .map(|(&i, refs)| self.cue_means(i, &cpu_only(refs), None))
            .collect();
        for (name, per_job) in on_gpu.iter().zip(gpu_means) {
            let q = self.cues.iter().position(|c| c.name() == *name);
            for (m, gpu) in cue_means.iter_mut().zip(per_job) {
                if let Some(q) = q {
                    m[q] = gpu;
                }
            }
        }
        (means, cue_means)
    }
}

/// The scoring jobs of the targets `indices` (those `picked` has cameras for), each view
/// with its model and the spans of nearer targets (`excludes`) it skips.
fn jobs_of<'a>(
    targets: &'a [Target],
    indices: &[usize],
    picked: &[Option<Vec<Option<f32>>>],
    excludes: &'a [Vec<Vec<Span>>],
) -> Vec<TargetJob<'a>> {
    indices
        .iter()
        .filter_map(|&i| {
            let weights = picked[i].as_ref()?;
            let target = &targets[i];
            let views = weights
                .iter()
                .enumerate()
                .map(|(c, w)| {
                    Some(ViewJob {
                        weight: (*w)?,
                        model: target.models[c].as_ref()?,
                        exclude: &excludes[i][c],
                    })
                })
                .collect();
            Some(TargetJob {
                shape: target.shape,
                particles: &target.filter.particles,
                views,
            })
        })
        .collect()
}

impl Tracker {
    /// [`Tracker::await_labels`], its time counted as segmentation's.
    fn await_labels_timed(&mut self, input: InputRef<'_>, times: &mut StageTimes) {
        let t = Instant::now();
        // Feeds come labelled: nothing is on its way.
        if let InputRef::Images(set) = input {
            self.await_labels(set);
        }
        times.segment += ms(t);
    }

    /// Per cue beyond colour and camera, what target `i`'s hypotheses are compared with:
    /// in the cameras where it is visible, scores (`weights`) and the cue has a model if
    /// it needs one.
    fn cue_references(
        &self,
        q: usize,
        i: usize,
        weights: &[Option<f32>],
    ) -> Vec<Option<Reference>> {
        (0..self.rig.cameras().len())
            .map(|c| {
                let (region, model) = self.judges(q, i, c, weights)?;
                // The labels are in (`weigh_filters` waits for them before the CPU's cues).
                let reference = self.cue_reference(q, c, region, model)?;
                rated(reference, self.cue_weights[c][self.cues[q].name() as usize])
            })
            .collect()
    }

    /// Whether cue `q` judges target `i` in camera `c`: the camera scores it, is in the
    /// frame set and has its region, and the target has the cue's model
    /// where it needs one (the region and the model are returned).
    fn judges(
        &self,
        q: usize,
        i: usize,
        c: usize,
        weights: &[Option<f32>],
    ) -> Option<(&Region, Option<&Model>)> {
        let (cue, target) = (&self.cues[q], &self.targets[i]);
        let scores = target.visible[c] && weights.get(c).copied().flatten().is_some();
        // A camera in the set has its frame state here, unless its features came from a
        // camera node.
        let (Some(region), true) = (&self.regions[i][c], self.in_set[c]) else {
            return None;
        };
        let model = target.cue_models[q][c].as_ref();
        if !scores || (cue.needs_model() && model.is_none()) {
            return None;
        }
        Some((region, model))
    }

    /// Per cue the GPU scores (`on_gpu`) and scoring target, what each camera's view
    /// sends the kernel.
    fn gpu_cue_jobs(
        &self,
        indices: &[usize],
        picked: &[Option<Vec<Option<f32>>>],
        on_gpu: &[CueName],
    ) -> Vec<Vec<CueJob>> {
        let Some(gpu) = &self.gpu else {
            return Vec::new();
        };
        on_gpu
            .iter()
            .enumerate()
            .map(|(k, name)| {
                let Some(q) = self.cues.iter().position(|c| c.name() == *name) else {
                    return vec![vec![None; self.rig.cameras().len()]; indices.len()];
                };
                indices
                    .iter()
                    .map(|&i| {
                        let weights = picked[i].as_deref().unwrap_or_default();
                        (0..self.rig.cameras().len())
                            .map(|c| {
                                let (region, model) = self.judges(q, i, c, weights)?;
                                let rating = self.cue_weights[c][*name as usize];
                                let weight_q10 = rated_q10(1024, rating)?;
                                Some(CueViewInput {
                                    weight_q10,
                                    data: gpu.cue_view_data(k, region, model)?,
                                })
                            })
                            .collect()
                    })
                    .collect()
            })
            .collect()
    }

    /// Every scoring target's references (`[job][cue][camera]`), cue by cue so that each
    /// cue's time goes to its stage.
    fn all_references(
        &self,
        indices: &[usize],
        picked: &[Option<Vec<Option<f32>>>],
        on_gpu: &[CueName],
        times: &mut StageTimes,
    ) -> Vec<Vec<Vec<Option<Reference>>>> {
        let mut out: Vec<Vec<Vec<Option<Reference>>>> = vec![Vec::new(); indices.len()];
        for q in 0..self.cues.len() {
            if on_gpu.contains(&self.cues[q].name()) {
                for o in &mut out {
                    o.push(vec![None; self.rig.cameras().len()]);
                }
                continue;
            }
            let t = Instant::now();
            let refs: Vec<Vec<Option<Reference>>> = indices
                .par_iter()
                .map(|&i| self.cue_references(q, i, picked[i].as_deref().unwrap_or_default()))
                .collect();
            for (o, r) in out.iter_mut().zip(refs) {
                o.push(r);
            }
            times.add_cue(self.cues[q].name(), ms(t));
        }
        out
    }

    /// Per cue beyond colour, every particle of target `i` scored against `references`.
    fn cue_means(
        &self,
        i: usize,
        references: &[Vec<Option<Reference>>],
        colour: Option<hypotheses::ColourPass<'_, '_>>,
    ) -> Vec<Option<Vec<u32>>> {
        let target = &self.targets[i];
        hypotheses::cue_means(
            self.rig.cameras(),
            &self.cues,
            &target.shape,
            &target.filter.particles,
            references,
            colour,
        )
    }
}

/// A reference weighed by the rating of its cue in its camera (`None`: dropped there).
fn rated(reference: Reference, rating: f32) -> Option<Reference> {
    Some(Reference {
        weight_q10: rated_q10(reference.weight_q10, rating)?,
        ..reference
    })
}

/// A view weight in 1/1024 times a rating weight in [0, 1], `None` where that is 0.
fn rated_q10(weight_q10: u32, rating: f32) -> Option<u32> {
    if rating >= 1.0 {
        return Some(weight_q10);
    }
    let w = (weight_q10 as f32 * rating.max(0.0)).round() as u32;
    (w > 0).then_some(w)
}

impl Tracker {
    /// Every scoring target's particle weights from its scores, applied to its filter.
    fn apply_scores(&mut self, plan: &ScoringPlan, means: &[Vec<u32>], cue_means: &[CueMeans]) {
        let (segs, cameras) = (&self.segmentations, self.rig.cameras());
        let jobs = jobs_of(&self.targets, &plan.indices, &plan.picked, &plan.excludes);
        let others: Vec<(u64, DVec2)> = self
            .targets
            .iter()
            .map(|t| (t.id, t.position_m.truncate()))
            .collect();
        let config = &self.config;
        let cues = CueScoring {
            cues: &self.cues,
            config: &config.cue,
            ratings: &self.cue_weights,
        };
        let results: Vec<Weighed> = jobs
            .par_iter()
            .zip(&plan.indices)
            .zip(means.par_iter().zip(cue_means))
            .map(|((job, &i), (means, cue_means))| {
                let target = &self.targets[i];
                let scored = Scored { means, cue_means };
                weights_of(target, job, scored, &cues, &others, cameras, segs, config)
            })
            .collect();
        drop(jobs);
        let mut weighed: Vec<Option<Weighed>> = (0..self.targets.len()).map(|_| None).collect();
        for (&i, w) in plan.indices.iter().zip(results) {
            weighed[i] = Some(w);
        }
        self.targets
            .par_iter_mut()
            .zip(weighed)
            .for_each(|(target, w)| {
                if let Some(w) = w {
                    apply_weights(target, w, config);
                }
            });
    }
}
