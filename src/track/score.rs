//! Step 3's scoring, planned once per frame set: which targets score and in which
//! cameras, the cues' references, and the work handed to the tracker's
//! [`super::scorer::Scorer`] (the CPU, or the GPU's one submission); [`super::weigh`]
//! turns the scores into particle weights.

use glam::DVec2;
use rayon::prelude::*;

use std::time::Instant;

use super::scorer::{PlanScores, Scorer, ScoringWork, cpu_scores};
use super::weigh::{
    CueMeans, CueScoring, Scored, Weighed, apply_weights, move_and_pick_views, nearer_spans,
    weights_of,
};
use super::{InputRef, StageTimes, Target, TargetJob, Tracker, ViewJob, ms};
use crate::cue::{CueName, Model, Reference};
use crate::gpu::cues::{CueJob, CueViewInput};
use crate::occlusion::{Region, Span};

/// Which targets score this frame set and how: per target, the weight of each camera that
/// scores it (`None`: the target coasts); per target and camera, the spans of the nearer
/// targets its views skip; and the scoring targets, in order (`indices[k]` is the target of
/// the `k`-th job).
struct ScoringPlan {
    picked: Vec<Option<Vec<Option<f32>>>>,
    excludes: Vec<Vec<Vec<Span>>>,
    indices: Vec<usize>,
}

impl Tracker {
    /// Step 3 without the resampling: every filter moves its particles, every particle is
    /// scored (by the tracker's [`super::scorer::Scorer`]: on the CPU per target, or in one
    /// GPU submission for all of them), and the weights are set.
    pub(super) fn weigh_filters(&mut self, input: InputRef<'_>, times: &mut StageTimes) {
        // A scorer that does not bring the labels back with its scores (the CPU, or the
        // CPU after the GPU failed this frame set) scores on labels that are in.
        if !self.scorer.labels_with_scores() {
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

    /// Scores the planned hypotheses: the cues' references on the CPU, then the scorer's
    /// work (whose wait, on the GPU, also brings this frame set's labels back). A GPU that
    /// fails here is given up: this frame set its cues stay silent, the CPU labels and
    /// scores colour and the other cues, and the next frame set everything.
    fn score_plan(
        &mut self,
        plan: &ScoringPlan,
        input: InputRef<'_>,
        times: &mut StageTimes,
    ) -> PlanScores {
        let on_device = self.scorer.cue_names();
        // A cue the CPU scores may read the labels for its references (flow picks its
        // points on the foreground): they are needed before the scoring.
        if self.cues.iter().any(|c| !on_device.contains(&c.name())) {
            self.await_labels_timed(input, times);
        }
        let references = self.all_references(&plan.indices, &plan.picked, &on_device, times);
        let cue_jobs = self.device_cue_jobs(&plan.indices, &plan.picked, &on_device);
        let scored = self.with_work(plan, &references, &cue_jobs, |scorer, work| {
            scorer.score(work)
        });
        let failed = match scored {
            Ok(scores) => {
                self.await_labels_timed(input, times);
                return scores;
            }
            Err(e) => e,
        };
        self.gpu_failed("scoring", failed);
        self.await_labels_timed(input, times);
        self.with_work(plan, &references, &[], |_, work| cpu_scores(work, false))
    }

    /// Calls `f` with the scorer and the work of `plan`: its jobs, the CPU's `references`
    /// and the scorer's own `cue_jobs`.
    fn with_work<T>(
        &mut self,
        plan: &ScoringPlan,
        references: &[Vec<Vec<Option<Reference>>>],
        cue_jobs: &[Vec<CueJob>],
        f: impl FnOnce(&mut dyn Scorer, &ScoringWork<'_>) -> T,
    ) -> T {
        let jobs = jobs_of(
            &self.targets,
            &plan.indices,
            &plan.picked,
            &plan.excludes,
            &self.cue_weights,
        );
        let work = ScoringWork {
            cameras: self.rig.cameras(),
            segs: &self.segmentations,
            cues: &self.cues,
            jobs: &jobs,
            references,
            cue_jobs,
        };
        f(&mut *self.scorer, &work)
    }
}

/// The least factor colour's rating puts on a camera's view weight: a camera where colour
/// is dropped still holds a little of a target's colour mean and fill, so a target that
/// only such cameras see keeps a likelihood.
const MIN_COLOUR_RATING: f32 = 1.0 / 64.0;

/// The scoring jobs of the targets `indices` (those `picked` has cameras for), each view
/// with its model and the spans of nearer targets (`excludes`) it skips. A view's weight
/// is its picked weight times colour's rating weight in its camera (`ratings`, per camera
/// and cue; at least [`MIN_COLOUR_RATING`]): the colour cue, like the others, enters its
/// mean over the cameras by its rating there.
fn jobs_of<'a>(
    targets: &'a [Target],
    indices: &[usize],
    picked: &[Option<Vec<Option<f32>>>],
    excludes: &'a [Vec<Vec<Span>>],
    ratings: &[[f32; 4]],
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
                    let rating = ratings.get(c).map_or(1.0, |r| r[CueName::Colour as usize]);
                    let weight = if rating >= 1.0 {
                        (*w)?
                    } else {
                        (*w)? * rating.max(MIN_COLOUR_RATING)
                    };
                    Some(ViewJob {
                        weight,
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

    /// Per cue the scorer runs itself (`on_device`) and scoring target, what each camera's
    /// view sends it.
    fn device_cue_jobs(
        &self,
        indices: &[usize],
        picked: &[Option<Vec<Option<f32>>>],
        on_device: &[CueName],
    ) -> Vec<Vec<CueJob>> {
        on_device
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
                                    data: self.scorer.cue_view_data(k, region, model)?,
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
        on_device: &[CueName],
        times: &mut StageTimes,
    ) -> Vec<Vec<Vec<Option<Reference>>>> {
        let mut out: Vec<Vec<Vec<Option<Reference>>>> = vec![Vec::new(); indices.len()];
        for q in 0..self.cues.len() {
            if on_device.contains(&self.cues[q].name()) {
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
        let jobs = jobs_of(
            &self.targets,
            &plan.indices,
            &plan.picked,
            &plan.excludes,
            &self.cue_weights,
        );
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
