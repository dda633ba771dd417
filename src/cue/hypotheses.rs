//! Scoring the hypotheses of a target with the cues beyond colour, the CPU path: per
//! particle, its region in each camera where some cue has a reference (projected once for
//! all cues), each cue's integer score there, and per cue the weighted mean over the
//! cameras ([`super::mean_q16`]).

use glam::DVec3;
use rayon::prelude::*;

use super::{Cue, Reference};
use crate::geometry::{Camera, PersonBox};
use crate::occlusion;

/// Per cue (in `cues` order) and particle, the weighted mean score over the cameras where
/// the cue has a reference (`references[cue][camera]`); `None` for a cue with none.
pub fn cue_means(
    cameras: &[Camera],
    cues: &[Box<dyn Cue>],
    shape: &PersonBox,
    particles: &[DVec3],
    references: &[Vec<Option<Reference>>],
) -> Vec<Option<Vec<u32>>> {
    let speaks: Vec<bool> = references
        .iter()
        .map(|r| r.iter().any(Option::is_some))
        .collect();
    let used: Vec<usize> = (0..cameras.len())
        .filter(|&c| references.iter().any(|r| r[c].is_some()))
        .collect();
    // Per particle, per cue: the mean (u32::MAX where the cue does not speak).
    let per_particle: Vec<Vec<u32>> = particles
        .par_iter()
        .with_min_len(32)
        .map(|p| {
            let mut sums = vec![(0u64, 0u64); cues.len()];
            for &c in &used {
                let Some(region) = occlusion::region(&cameras[c], shape, *p) else {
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
            sums.iter()
                .map(|&(s, w)| if w > 0 { (s / w) as u32 } else { u32::MAX })
                .collect()
        })
        .collect();
    (0..cues.len())
        .map(|q| speaks[q].then(|| per_particle.iter().map(|m| m[q]).collect()))
        .collect()
}
