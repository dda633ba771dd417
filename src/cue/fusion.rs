//! The fusion of the cues into one particle weight.
//!
//! Each cue gives a hypothesis a likelihood `p_k` from its weighted mean score over the
//! target's scoring cameras (the paper's "averaged over cameras", for every cue as for
//! colour). Likelihoods of different cues live on different scales, so each is first
//! divided by its largest value over the target's particles in this frame set: `p^_k` in
//! [0, 1], the best hypothesis of that cue at 1. The fused weight is
//!
//! ```text
//! log w = sum_k omega_k * log((1 - beta) * p^_k + beta)
//! ```
//!
//! with the cue weights `omega_k` and the floor `beta` ([`super::CueConfig::floor`]): a
//! cue that fails cuts a hypothesis's weight by at most `beta^omega_k` against its best,
//! and cannot veto a true hypothesis the other cues support. A cue with no likelihood for
//! a target (no camera had a reference) leaves its weights alone.
//!
//! With colour alone the weight is the colour likelihood itself, unnormalised and
//! unfloored: the paper's tracker, unchanged.

/// Fuses per-cue likelihoods of `n` particles into `out` (one weight per particle; all 1
/// where no cue speaks). `likelihoods[k][i]` is cue `k`'s likelihood of particle `i`,
/// `None` for a cue with nothing to say about this target; `weights[k]` its fusion weight.
pub fn fuse(
    n: usize,
    likelihoods: &[Option<Vec<f64>>],
    weights: &[f64],
    floor: f64,
    out: &mut Vec<f64>,
) {
    out.clear();
    out.resize(n, 0.0);
    let speaking: Vec<(&Vec<f64>, f64)> = likelihoods
        .iter()
        .zip(weights)
        .filter_map(|(l, &w)| Some((l.as_ref()?, w)))
        .filter(|(_, w)| *w > 0.0)
        .collect();
    for (l, _) in &speaking {
        assert_eq!(l.len(), n, "a cue's likelihoods are one per particle");
    }
    let maxima: Vec<f64> = speaking
        .iter()
        .map(|(l, _)| l.iter().copied().fold(0.0, f64::max))
        .collect();
    for (i, o) in out.iter_mut().enumerate() {
        let mut log_w = 0.0;
        for ((l, w), &max) in speaking.iter().zip(&maxima) {
            let p = if max > 0.0 { l[i] / max } else { 1.0 };
            log_w += w * ((1.0 - floor) * p + floor).ln();
        }
        *o = log_w.exp();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_failing_cue_cannot_veto_and_a_silent_cue_changes_nothing() {
        let colour = Some(vec![0.002, 0.004, 0.001]);
        let failing = Some(vec![0.0, 0.0, 1e-9]);
        let mut out = Vec::new();
        fuse(3, &[colour.clone(), failing], &[1.0, 1.0], 0.1, &mut out);
        // The true hypothesis (index 1) keeps at least beta of what colour alone gives it.
        assert!(out[1] >= 0.1 * 1.0 - 1e-12, "{out:?}");
        assert!(out[1] > out[0]);
        let mut alone = Vec::new();
        fuse(3, &[colour.clone(), None], &[1.0, 1.0], 0.1, &mut alone);
        let mut same = Vec::new();
        fuse(
            3,
            &[colour, Some(vec![0.3; 3])],
            &[1.0, 1.0],
            0.1,
            &mut same,
        );
        for (a, b) in alone.iter().zip(&same) {
            assert!((a - b).abs() < 1e-12);
        }
        // No cue speaks: every particle keeps weight 1.
        let mut silent = Vec::new();
        fuse(4, &[None, None], &[1.0, 1.0], 0.1, &mut silent);
        assert_eq!(silent, vec![1.0; 4]);
    }
}
