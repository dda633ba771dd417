//! Identity measures (Ristani et al. 2016): IDTP from the global one-to-one assignment of
//! ground-truth identities to track identities that maximises the frames they agree on.
//!
//! py-motmetrics builds an (objects + hypotheses)-square cost matrix of IDFP + IDFN; its
//! minimum equals objects + predictions - 2 IDTP, so maximising the agreeing frames over a
//! plain objects x hypotheses assignment gives the same IDTP, IDFP and IDFN.

use std::collections::BTreeMap;

use super::assignment::min_cost_assignment;

/// The identity true positives: `pair_frames[(object, hypothesis)]` counts the frames in
/// which the two were within the matching threshold.
pub fn identity_true_positives(pair_frames: &BTreeMap<(u64, u64), u64>) -> u64 {
    let mut objects: Vec<u64> = pair_frames.keys().map(|k| k.0).collect();
    let mut hypotheses: Vec<u64> = pair_frames.keys().map(|k| k.1).collect();
    objects.sort_unstable();
    objects.dedup();
    hypotheses.sort_unstable();
    hypotheses.dedup();
    let costs: Vec<Vec<Option<f64>>> = objects
        .iter()
        .map(|o| {
            hypotheses
                .iter()
                .map(|h| Some(-(pair_frames.get(&(*o, *h)).copied().unwrap_or(0) as f64)))
                .collect()
        })
        .collect();
    min_cost_assignment(&costs)
        .iter()
        .map(|&(i, j)| {
            pair_frames
                .get(&(objects[i], hypotheses[j]))
                .copied()
                .unwrap_or(0)
        })
        .sum()
}
