//! Step 3 of [`Tracker::step`] without the resampling: every filter moves its particles,
//! picks the cameras that score its target, and weighs its hypotheses.

use glam::{DVec2, DVec3};
use rayon::prelude::*;

use std::time::Instant;

use super::{InputRef, StageTimes, Target, TargetJob, Tracker, TrackerConfig, ViewJob, ms};
use crate::cue::{
    Cue, CueConfig, CueName, Model, Reference, SCORE_SCALE, fusion, hypotheses, score,
};
use crate::features::CameraFrames;
use crate::gpu::cues::{CueJob, CueViewInput};
use crate::occlusion::{self, MIN_UNCOVERED_FRACTION, Region, Span};
use crate::segment::Segmentation;

impl Tracker {
    /// Step 3 without the resampling: every filter moves its particles, every particle is
    /// scored (on the CPU per target, or in one GPU submission for all of them), and the
    /// weights are set.
    pub(super) fn weigh_filters(&mut self, input: InputRef<'_>, times: &mut StageTimes) {
        // Without the GPU (or after it failed this frame set) the CPU scores on its labels.
        if self.gpu.is_none() {
            self.await_labels_timed(input, times);
        }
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
        // The scoring targets (`indices[k]` is the target of `jobs[k]`).
        let indices: Vec<usize> = (0..picked.len()).filter(|&i| picked[i].is_some()).collect();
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
        let references = self.all_references(&indices, &picked, &on_gpu, times);

        // The GPU scores everything it can in one submission; its wait also brings this
        // frame set's labels back.
        let mut gpu_scored = None;
        if self.gpu.is_some() && !indices.is_empty() {
            let cue_jobs = self.gpu_cue_jobs(&indices, &picked, &on_gpu);
            let jobs = jobs_of(&self.targets, &indices, &picked, &excludes);
            let scored = self.gpu.as_mut().map(|gpu| gpu.score(&jobs, &cue_jobs));
            drop(jobs);
            match scored {
                Some(Ok(scored)) => gpu_scored = Some(scored),
                // This frame set the GPU's cues stay silent; the CPU labels and scores
                // colour, and the next frame set everything.
                Some(Err(e)) => self.gpu_failed("scoring", e),
                None => {}
            }
        }
        self.await_labels_timed(input, times);

        let segs = &self.segmentations;
        let jobs = jobs_of(&self.targets, &indices, &picked, &excludes);
        let cameras = self.rig.cameras();
        let cpu = |jobs: &[TargetJob]| -> Vec<Vec<u32>> {
            jobs.par_iter()
                .map(|job| {
                    let mut out = Vec::new();
                    score::score_cpu(cameras, segs, job, &mut out);
                    out
                })
                .collect()
        };
        let (means, cue_means): (Vec<Vec<u32>>, Vec<CueMeans>) = if one_pass {
            jobs.par_iter()
                .zip(&indices)
                .zip(&references)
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
        } else {
            let (means, gpu_means) = gpu_scored.unwrap_or_else(|| (cpu(&jobs), Vec::new()));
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
            let mut cue_means: Vec<CueMeans> = indices
                .par_iter()
                .zip(&references)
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
        };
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
            .zip(&indices)
            .zip(means.par_iter().zip(&cue_means))
            .map(|((job, &i), (means, cue_means))| {
                let target = &self.targets[i];
                let scored = Scored { means, cue_means };
                weights_of(target, job, scored, &cues, &others, cameras, segs, config)
            })
            .collect();
        drop(jobs);
        let mut weighed: Vec<Option<Weighed>> = (0..self.targets.len()).map(|_| None).collect();
        for (i, w) in indices.into_iter().zip(results) {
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
                let (frames, region, model) = self.judges(q, i, c, weights)?;
                // The labels are in (`weigh_filters` waits for them before the CPU's cues).
                let seg = self.segmentations[c].as_ref()?;
                let reference = self.cues[q].reference(c, frames, region, seg, model)?;
                rated(reference, self.cue_weights[c][self.cues[q].name() as usize])
            })
            .collect()
    }

    /// Whether cue `q` judges target `i` in camera `c`: the camera scores it, is in the
    /// frame set and has its region, and the target has the cue's model
    /// where it needs one (which it returns).
    fn judges(
        &self,
        q: usize,
        i: usize,
        c: usize,
        weights: &[Option<f32>],
    ) -> Option<(Option<&CameraFrames>, &Region, Option<&Model>)> {
        let (cue, target) = (&self.cues[q], &self.targets[i]);
        let scores = target.visible[c] && weights.get(c).copied().flatten().is_some();
        // A camera in the set has its frame state here, unless its features came from a
        // camera node.
        let (Some(region), true) = (&self.regions[i][c], self.in_set[c]) else {
            return None;
        };
        let frames = self.frames[c].as_ref();
        let model = target.cue_models[q][c].as_ref();
        if !scores || (cue.needs_model() && model.is_none()) {
            return None;
        }
        Some((frames, region, model))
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
                                let (_, region, model) = self.judges(q, i, c, weights)?;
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

/// Per camera, the regions of targets nearer than target `i` (from an occlusion test's
/// `regions`) that its hypotheses can meet: their pixels hide it.
pub(super) fn nearer_spans(regions: &[Vec<Option<Region>>], i: usize) -> Vec<Vec<Span>> {
    (0..regions[i].len())
        .map(|c| {
            let Some(own) = regions[i][c] else {
                return Vec::new();
            };
            regions
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .filter_map(|(_, r)| r[c])
                .filter(|r| r.depth_m < own.depth_m && near_span(&own.span, &r.span))
                .map(|r| r.span)
                .collect()
        })
        .collect()
}

/// Unoccluded both ways: no other region, nearer or farther, covers more than
/// `1 - MIN_UNCOVERED_FRACTION` of `region`, so that neither hides it nor leaks into a
/// model sampled from it.
pub(super) fn overlap_free<'a>(
    region: &Region,
    others: impl IntoIterator<Item = &'a Region>,
) -> bool {
    let area = region.span.area_px().max(1) as f64;
    others.into_iter().all(|o| {
        let shared = occlusion::covered_px(&region.span, &[o.span]) as f64;
        shared / area <= 1.0 - MIN_UNCOVERED_FRACTION
    })
}

/// Whether `other` lies within one region size of `own`: only those can meet the
/// hypotheses of a filter.
fn near_span(own: &Span, other: &Span) -> bool {
    let (w, h) = (own.u1 - own.u0, own.v1 - own.v0);
    other.u0 < own.u1 + w && own.u0 < other.u1 + w && other.v0 < own.v1 + h && own.v0 < other.v1 + h
}

/// Moves a target's particles (Brownian) and picks the cameras that score it: per camera
/// its weight (1 where visible, the uncovered fraction for a partial view), `None` where it
/// does not score. With fewer than [`TrackerConfig::min_views`], or with every cue dropped (`coast`: the particles
/// then move with [`crate::rating::RatingParams::coast_noise`] times the noise), the
/// target coasts and `None` is returned.
fn move_and_pick_views(
    target: &mut Target,
    in_set: &[bool],
    config: &TrackerConfig,
    coast: bool,
) -> Option<Vec<Option<f32>>> {
    target.age_frames += 1;
    let mut sigma = DVec3::from(config.motion_sigma_m);
    if coast {
        sigma *= config.rating.coast_noise;
    }
    {
        let (filter, rng) = (&mut target.filter, &mut target.rng);
        filter.propagate(sigma, config.ground_range_m(), rng);
    }
    if coast {
        target.scored_cameras = 0;
        target.coast_frames += 1;
        target.likelihood = 0.0;
        return None;
    }
    let partial = config.partial_view_fraction.min(MIN_UNCOVERED_FRACTION);
    let weights: Vec<Option<f32>> = (0..in_set.len())
        .map(|c| {
            let scores = (target.visible[c] || target.uncovered[c] >= partial)
                && in_set[c]
                && target.models[c].is_some();
            scores.then(|| {
                if target.visible[c] {
                    1.0
                } else {
                    target.uncovered[c] as f32
                }
            })
        })
        .collect();
    target.scored_cameras = weights.iter().flatten().count();
    if target.scored_cameras < config.min_views {
        target.coast_frames += 1;
        target.likelihood = 0.0;
        return None;
    }
    target.coast_frames = 0;
    Some(weights)
}

/// A filter's particle weights for this frame set and what its best particle scored.
pub(super) struct Weighed {
    weights: Vec<f64>,
    best: f64,
    hypothesis: score::Hypothesis,
    /// Per cue in use, the best particle's mean score in [0, 1].
    cue_scores: Vec<(CueName, f32)>,
    /// Colour's mean rating weight over the cameras that score this target (1 without
    /// adaptive fusion): the loss test's Bhattacharyya threshold is scaled by it, so a
    /// colour rated down counts less towards losing a target and one rated out not at all.
    colour_trust: f32,
}

/// Per cue beyond colour, every particle's mean score (`None`: the cue had no reference).
type CueMeans = Vec<Option<Vec<u32>>>;

/// What a target's particles scored: the colour cue's packed [`score::Means`] (one u32 per
/// particle, from either backend) and, per cue beyond colour, the means of
/// [`hypotheses::cue_means`].
struct Scored<'a> {
    means: &'a [u32],
    cue_means: &'a [Option<Vec<u32>>],
}

/// The cues beyond colour and how they are fused.
struct CueScoring<'a> {
    cues: &'a [Box<dyn Cue>],
    config: &'a CueConfig,
    /// Per camera and cue (by [`CueName`]), the rating's weight.
    ratings: &'a [[f32; 4]],
}

impl CueScoring<'_> {
    /// A cue's fusion weight for a target scored in `job`'s cameras: its configured
    /// weight times [`CueScoring::rating`].
    fn weight(&self, cue: CueName, job: &TargetJob<'_>) -> f64 {
        let (configured, rating) = (self.config.weight(cue), self.rating(cue, job));
        if rating == 1.0 {
            configured
        } else {
            configured * rating
        }
    }

    /// The mean of a cue's rating weights over the cameras that score a target (1
    /// without adaptive fusion).
    fn rating(&self, cue: CueName, job: &TargetJob<'_>) -> f64 {
        let (mut sum, mut n) = (0.0f64, 0usize);
        for (c, view) in job.views.iter().enumerate() {
            if view.is_some() {
                sum += self.ratings.get(c).map(|r| r[cue as usize]).unwrap_or(1.0) as f64;
                n += 1;
            }
        }
        if n == 0 { 1.0 } else { sum / n as f64 }
    }
}

/// Weights from the cues' likelihoods, fused ([`fusion::fuse`]; colour alone: the colour
/// likelihood itself), times the repulsion from other targets; the best particle is
/// scored again on the CPU for its least fill (one hypothesis, so that only one u32 per
/// particle has to come back from the GPU).
#[allow(clippy::too_many_arguments)]
fn weights_of(
    target: &Target,
    job: &TargetJob<'_>,
    scored: Scored<'_>,
    cues: &CueScoring<'_>,
    others: &[(u64, DVec2)],
    cameras: &[crate::geometry::Camera],
    segs: &[Option<Segmentation>],
    config: &TrackerConfig,
) -> Weighed {
    let near: Vec<DVec2> = others
        .iter()
        .filter(|(other, p)| {
            *other != target.id
                && p.distance(target.position_m.truncate()) < 4.0 * config.repulsion_radius_m + 1.0
        })
        .map(|(_, p)| *p)
        .collect();
    let repulsion = -0.5 / (config.repulsion_radius_m * config.repulsion_radius_m);
    let colour: Vec<f64> = scored
        .means
        .iter()
        .map(|&m| score::Means::unpack(m).likelihood(config.lambda, config.lambda_fill) as f64)
        .collect();
    let with_colour = cues.config.enabled.contains(&CueName::Colour);
    let colour_weight = cues.weight(CueName::Colour, job);
    // Rated, not configured: a colour weight of 0 in the config still judges losses.
    let colour_trust = if with_colour {
        cues.rating(CueName::Colour, job) as f32
    } else {
        1.0
    };
    let colour_rated_out = colour_trust == 0.0;
    let likelihood = if cues.cues.is_empty() && with_colour && !colour_rated_out {
        colour
    } else {
        // Without colour among the cues its scores still judge whether a target is lost
        // (`apply_weights`), but do not weigh its particles.
        let mut likelihoods = vec![with_colour.then_some(colour)];
        let mut weights = vec![colour_weight];
        for (cue, means) in cues.cues.iter().zip(scored.cue_means) {
            likelihoods.push(
                means
                    .as_ref()
                    .map(|m| m.iter().map(|&q| cue.likelihood(q)).collect()),
            );
            weights.push(cues.weight(cue.name(), job));
        }
        let mut fused = Vec::new();
        fusion::fuse(
            job.particles.len(),
            &likelihoods,
            &weights,
            cues.config.floor,
            &mut fused,
        );
        fused
    };
    let weights: Vec<f64> = job
        .particles
        .iter()
        .zip(likelihood)
        .map(|(p, l)| {
            // Two people cannot stand in one place: a hypothesis on another target's
            // estimate is suppressed, so two filters do not settle on one person.
            let apart: f64 = near
                .iter()
                .map(|q| 1.0 - (p.truncate().distance_squared(*q) * repulsion).exp())
                .product();
            let ends = if config.end_band > 0.0 {
                let fill = end_band_fill(job, *p, cameras, segs, config.end_band);
                (-fill / (2.0 * config.lambda_fill as f64)).exp()
            } else {
                1.0
            };
            l * apart * ends
        })
        .collect();
    let (best, best_index) =
        weights.iter().enumerate().fold(
            (0.0, None),
            |a, (i, &w)| if w > a.0 { (w, Some(i)) } else { a },
        );
    let hypothesis = best_index
        .map(|i| score::hypothesis(cameras, segs, job, job.particles[i]))
        .unwrap_or_default();
    let mut cue_scores = vec![(CueName::Colour, hypothesis.means.bc())];
    if let Some(i) = best_index {
        for (cue, means) in cues.cues.iter().zip(scored.cue_means) {
            if let Some(m) = means {
                cue_scores.push((cue.name(), m[i] as f32 / SCORE_SCALE as f32));
            }
        }
    }
    Weighed {
        weights,
        best,
        hypothesis,
        cue_scores,
        colour_trust,
    }
}

/// The foreground fraction, over a target's scoring cameras (weighted as they score), of
/// the two bands just outside its box's ends: as wide as the box's image and `band` times
/// its height tall, one under the bottom edge and one over the top. A box that sits on
/// its person's silhouette has little there; one slid along a camera's ray has the
/// person's feet or head in a band (see [`TrackerConfig::end_band`]).
fn end_band_fill(
    job: &TargetJob<'_>,
    base_m: DVec3,
    cameras: &[crate::geometry::Camera],
    segs: &[Option<Segmentation>],
    band: f64,
) -> f64 {
    let (mut sum, mut total) = (0.0, 0.0);
    for ((view, camera), seg) in job.views.iter().zip(cameras).zip(segs) {
        let (Some(view), Some(seg)) = (view, seg) else {
            continue;
        };
        let crate::geometry::BoxRegion::InImage { full, .. } = job.shape.project(camera, base_m)
        else {
            continue;
        };
        let tall = ((full.v1 - full.v0) * band).max(1.0);
        let at = |x: f64| x.round().max(0.0) as u32;
        let (u0, u1) = (at(full.u0), at(full.u1));
        let below = seg.count(u0, u1, at(full.v1), at(full.v1 + tall));
        let above = seg.count(u0, u1, at(full.v0 - tall), at(full.v0));
        let area = (u1.saturating_sub(u0) as f64 * tall * 2.0).max(1.0);
        let w = view.weight as f64;
        sum += w * ((below + above) as f64 / area).min(1.0);
        total += w;
    }
    if total > 0.0 { sum / total } else { 0.0 }
}

/// Sets a filter's weights and its target's scores (step 3, without the resampling).
fn apply_weights(target: &mut Target, weighed: Weighed, config: &TrackerConfig) {
    let score::Hypothesis { means, min_fill } = weighed.hypothesis;
    let (bc, fill) = (means.bc(), means.fill());
    target.filter.weights = weighed.weights;
    target.cue_scores = weighed.cue_scores;
    target.likelihood = weighed.best;
    target.bhattacharyya = bc;
    target.fill = fill;
    target.quality += ((bc * fill) as f64 - target.quality) * 0.2;
    if bc < config.lost_bhattacharyya * weighed.colour_trust
        || fill < config.lost_fill
        || min_fill < config.lost_camera_fill
    {
        target.low_frames += 1;
    } else {
        target.low_frames = 0;
    }
    target.filter.normalise();
}
