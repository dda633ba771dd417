//! Step 3 of [`Tracker::step`] without the resampling: every filter moves its particles and
//! picks the cameras that score its target ([`move_and_pick_views`]), and once they are
//! scored ([`super::score`]) its hypotheses are weighed and the weights set.

use glam::{DVec2, DVec3};

use super::{Target, TargetJob, TrackerConfig};
use crate::cue::{Cue, CueConfig, CueName, SCORE_SCALE, fusion, score};
use crate::occlusion::{self, MIN_UNCOVERED_FRACTION, Region, Span};
use crate::segment::Segmentation;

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
pub(super) fn move_and_pick_views(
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
pub(super) type CueMeans = Vec<Option<Vec<u32>>>;

/// What a target's particles scored: the colour cue's packed [`score::Means`] (one u32 per
/// particle, from either backend) and, per cue beyond colour, the means of
/// [`hypotheses::cue_means`].
pub(super) struct Scored<'a> {
    pub(super) means: &'a [u32],
    pub(super) cue_means: &'a [Option<Vec<u32>>],
}

/// The cues beyond colour and how they are fused.
pub(super) struct CueScoring<'a> {
    pub(super) cues: &'a [Box<dyn Cue>],
    pub(super) config: &'a CueConfig,
    /// Per camera and cue (by [`CueName`]), the rating's weight.
    pub(super) ratings: &'a [[f32; 4]],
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
pub(super) fn weights_of(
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
    let (likelihood, colour_trust) = fused_likelihood(job, &scored, cues, config);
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

/// Every particle's likelihood, the cues' fused by their weights (colour's alone where it
/// is the only cue), and colour's rating weight (1 where colour is not in use).
fn fused_likelihood(
    job: &TargetJob<'_>,
    scored: &Scored<'_>,
    cues: &CueScoring<'_>,
    config: &TrackerConfig,
) -> (Vec<f64>, f32) {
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
    (likelihood, colour_trust)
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
pub(super) fn apply_weights(target: &mut Target, weighed: Weighed, config: &TrackerConfig) {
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
