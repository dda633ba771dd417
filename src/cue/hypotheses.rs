//! Scoring the hypotheses of a target with the cues beyond colour, the CPU path: per
//! particle, its region in each camera where some cue has a reference (projected once for
//! all cues, and for the colour cue too where it is scored here), each cue's integer score
//! there, and per cue the weighted mean over the cameras ([`super::mean_q16`]).

use glam::DVec3;
use rayon::prelude::*;

use super::score::{Means, TargetJob, weight_q10};
use super::{Cue, CueName, Reference, colour};
use crate::geometry::{Camera, PersonBox};
use crate::occlusion;
use crate::segment::Segmentation;

/// The one pass holds a hypothesis's colour scores on the stack: rigs with more cameras
/// score colour separately.
pub const MAX_ONE_PASS_CAMERAS: usize = 32;

/// At most this many cues beyond colour ([`super::CueConfig::build`] makes each once).
const MAX_CUES: usize = CueName::ALL.len();

/// The colour cue's part when it is scored in the same pass: its job and the
/// segmentations; its packed [`Means`] per particle go to `out` (the same numbers as
/// [`super::score::score_cpu`]).
pub struct ColourPass<'a, 'j> {
    pub job: &'a TargetJob<'j>,
    pub segs: &'a [Option<Segmentation>],
    pub out: &'a mut Vec<u32>,
}

/// Per cue (in `cues` order) and particle, the weighted mean score over the cameras where
/// the cue has a reference (`references[cue][camera]`); `None` for a cue with none.
pub fn cue_means(
    cameras: &[Camera],
    cues: &[Box<dyn Cue>],
    shape: &PersonBox,
    particles: &[DVec3],
    references: &[Vec<Option<Reference>>],
    colour: Option<ColourPass<'_, '_>>,
) -> Vec<Option<Vec<u32>>> {
    assert!(
        cues.len() <= MAX_CUES,
        "{} cues: each cue is built once",
        cues.len()
    );
    let speaks: Vec<bool> = references
        .iter()
        .map(|r| r.iter().any(Option::is_some))
        .collect();
    let colour_views = |c: usize| {
        let pass = colour.as_ref()?;
        Some((pass.job.views[c].as_ref()?, pass.segs[c].as_ref()?))
    };
    let used: Vec<usize> = (0..cameras.len())
        .filter(|&c| references.iter().any(|r| r[c].is_some()) || colour_views(c).is_some())
        .collect();
    // Per particle: the colour cue's packed means (0 when not scored here), then per cue
    // the mean (u32::MAX where the cue does not speak).
    let per_particle: Vec<(u32, [u32; MAX_CUES])> = particles
        .par_iter()
        .with_min_len(32)
        .map(|p| {
            let mut sums = [(0u64, 0u64); MAX_CUES];
            let mut colour_scores = [(0u32, colour::Score::default()); MAX_ONE_PASS_CAMERAS];
            let mut n_colour = 0;
            for &c in &used {
                let region = occlusion::region(&cameras[c], shape, *p);
                if let Some((view, seg)) = colour_views(c) {
                    let score = region
                        .map(|r| colour::bhattacharyya(seg, &r, view.model, view.exclude))
                        .unwrap_or_default();
                    if n_colour < colour_scores.len() {
                        colour_scores[n_colour] = (weight_q10(view.weight), score);
                        n_colour += 1;
                    }
                }
                let Some(region) = region else {
                    // Out of view: every cue that has a reference here scores 0.
                    for (q, r) in references.iter().enumerate() {
                        if let Some(r) = &r[c] {
                            sums[q].1 += r.weight_q10 as u64;
                        }
                    }
                    continue;
                };
                for (q, cue) in cues.iter().enumerate() {
                    if let Some(r) = &references[q][c] {
                        let s = cue.score(c, &region, r);
                        sums[q].0 += r.weight_q10 as u64 * s as u64;
                        sums[q].1 += r.weight_q10 as u64;
                    }
                }
            }
            let means = sums.map(|(s, w)| s.checked_div(w).map_or(u32::MAX, |m| m as u32));
            (
                Means::of(colour_scores[..n_colour].iter().copied()).pack(),
                means,
            )
        })
        .collect();
    if let Some(pass) = colour {
        pass.out.clear();
        pass.out.extend(per_particle.iter().map(|(m, _)| *m));
    }
    (0..cues.len())
        .map(|q| speaks[q].then(|| per_particle.iter().map(|(_, m)| m[q]).collect()))
        .collect()
}
