//! A stage of [`Tracker::step`], just before the lifecycle: identities through close passes.
//!
//! Two people who pass within a few decimetres of each other look the same to the filters
//! for a moment: their boxes cover each other's pixels, and with similar clothes the
//! appearance cannot say which is which. The filters are held apart by the repulsion and
//! each comes out of the pass on whichever person is on its side, so two people walking
//! through each other's place come out swapped.
//!
//! Motion tells them apart. When a target comes within
//! [`TrackerConfig::interaction_radius_m`] of another, its walking velocity (over the last
//! [`HISTORY_LEN`] frame sets) is noted, and so is everyone it meets until it is on its
//! own again. Once two targets that met have both been on their own for [`PARTED_S`],
//! each one's velocity since parting is compared with both noted velocities; where the
//! crossed pairing explains the motion clearly better (a bounce: both turned back, or the
//! one who stood still walks on with the other's velocity), the two targets trade places:
//! each identity, with its appearance models, goes on with the filter that followed its
//! person. Groups of three or more are judged pair by pair. Only filters that came within
//! [`TrackerConfig::swap_within_m`] of each other can have traded people: farther apart,
//! each one's hypotheses stay on its own person (and people who only steer around each
//! other, turning as they go, would otherwise look like a bounce).

use std::collections::VecDeque;

use glam::DVec2;

use super::{Appearance, Target, Tracker, TrackerConfig};
use crate::cue::score::{self, TargetJob};

/// How many past estimates each target keeps for its walking velocity...
pub const HISTORY_LEN: usize = 14;
/// ...of which the last few are left out of it: a filter slows down as it comes near
/// another, a few frame sets before the two are within the interaction radius.
pub const HISTORY_SKIP: usize = 4;

/// How long two targets that met must both have been on their own before their
/// velocities since parting are compared with those they met with.
pub const PARTED_S: f64 = 0.3;

/// How long a target that parted waits for the others it met to part too.
pub const MAX_WAIT_S: f64 = 1.0;

/// A target's close pass: from when it first came near another until it has been on its
/// own long enough to be judged.
#[derive(Debug, Clone, PartialEq)]
pub struct Encounter {
    pub start_s: f64,
    /// Everyone it came near during the pass and was not yet judged with.
    pub met: Vec<Met>,
    /// When and where it was last on its own again, once it is.
    pub parted: Option<(f64, DVec2)>,
}

/// Another target a target came near during a close pass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Met {
    pub id: u64,
    /// When it first came near them...
    pub at_s: f64,
    /// ...its own walking velocity then...
    pub velocity_m_s: DVec2,
    /// ...and how near they came.
    pub closest_m: f64,
}

impl Encounter {
    /// The velocity since parting, at `position_m` and `now_s`, once it is [`PARTED_S`]
    /// old.
    fn velocity_out(&self, position_m: DVec2, now_s: f64) -> Option<DVec2> {
        let (t0, p0) = self.parted?;
        (now_s - t0 >= PARTED_S - 1e-9).then(|| (position_m - p0) / (now_s - t0))
    }
}

/// How well each pairing explains the velocities two targets had after they parted
/// (`out`) by those they met with (`met`): the sums of squared velocity differences,
/// `(as they are, crossed)`.
fn pairing_errors(met: [DVec2; 2], out: [DVec2; 2]) -> (f64, f64) {
    let kept = met[0].distance_squared(out[0]) + met[1].distance_squared(out[1]);
    let crossed = met[0].distance_squared(out[1]) + met[1].distance_squared(out[0]);
    (kept, crossed)
}

/// Whether two targets that parted should trade identities: the crossed pairing's error
/// is at most [`TrackerConfig::swap_ratio`] of the error of the pairing as it is, and
/// smaller by at least [`TrackerConfig::swap_margin_m_s`] squared.
pub fn crossed(met: [DVec2; 2], out: [DVec2; 2], config: &TrackerConfig) -> bool {
    let (kept, crossed) = pairing_errors(met, out);
    crossed <= config.swap_ratio * kept && kept - crossed >= config.swap_margin_m_s.powi(2)
}

/// A target's walking velocity over its kept history, without the last [`HISTORY_SKIP`]
/// entries where there are enough (zero with fewer than two entries).
pub fn walking_velocity(history: &VecDeque<(f64, DVec2)>) -> DVec2 {
    let last = if history.len() > HISTORY_SKIP + 1 {
        history.get(history.len() - 1 - HISTORY_SKIP)
    } else {
        history.back()
    };
    match (history.front(), last) {
        (Some(&(t0, p0)), Some(&(t1, p1))) if t1 > t0 => (p1 - p0) / (t1 - t0),
        _ => DVec2::ZERO,
    }
}

/// A pair of targets (by index) that crossed, with how clearly: the crossed pairing's
/// error over the kept one's (smaller is clearer).
type Candidate = (f64, usize, usize);

impl Tracker {
    /// Notes close passes, judges those that ended, and swaps the identities of targets
    /// that came out of one on each other's person (see the module's documentation).
    /// Returns the pairs of IDs that were swapped.
    pub(super) fn resolve_crossings(&mut self, now_s: f64) -> Vec<(u64, u64)> {
        self.note_encounters(now_s);
        let (candidates, done) = self.judge_parted(now_s);
        let mut swaps = Vec::new();
        let mut judged = vec![false; self.targets.len()];
        for (_, i, j) in candidates {
            if judged[i] || judged[j] {
                continue;
            }
            judged[i] = true;
            judged[j] = true;
            swaps.push((self.targets[i].id, self.targets[j].id));
            swap_identities(&mut self.targets, i, j);
        }
        // Judged pairs are not judged again.
        for (i, j) in done {
            let (a, b) = (self.targets[i].id, self.targets[j].id);
            for (k, other) in [(i, b), (j, a)] {
                if let Some(e) = &mut self.targets[k].encounter {
                    e.met.retain(|m| m.id != other);
                }
            }
        }
        self.end_passes(now_s, &judged);
        swaps
    }

    /// Extends each target's history and notes whom it is passing close to (or that it
    /// has parted from everyone).
    fn note_encounters(&mut self, now_s: f64) {
        let radius2 = self.config.interaction_radius_m.powi(2);
        let near = neighbours(&self.targets, radius2);
        let ids: Vec<u64> = self.targets.iter().map(|t| t.id).collect();
        let positions: Vec<DVec2> = self
            .targets
            .iter()
            .map(|t| t.position_m.truncate())
            .collect();
        for (t, near) in self.targets.iter_mut().zip(&near) {
            t.history.push_back((now_s, t.position_m.truncate()));
            while t.history.len() > HISTORY_LEN {
                t.history.pop_front();
            }
            let position = t.position_m.truncate();
            if near.is_empty() {
                if let Some(e) = &mut t.encounter
                    && e.parted.is_none()
                {
                    e.parted = Some((now_s, position));
                }
                continue;
            }
            let velocity = walking_velocity(&t.history);
            let e = t.encounter.get_or_insert_with(|| Encounter {
                start_s: now_s,
                met: Vec::new(),
                parted: None,
            });
            e.parted = None;
            for &k in near {
                let d = positions[k].distance(position);
                match e.met.iter_mut().find(|m| m.id == ids[k]) {
                    Some(m) => m.closest_m = m.closest_m.min(d),
                    None => e.met.push(Met {
                        id: ids[k],
                        at_s: now_s,
                        velocity_m_s: velocity,
                        closest_m: d,
                    }),
                }
            }
        }
    }

    /// The pairs that met and have both been on their own long enough, judged: those that
    /// crossed, with how clearly (the crossed pairing's error over the kept one's, most
    /// clearly crossed first), and every pair judged.
    fn judge_parted(&self, now_s: f64) -> (Vec<Candidate>, Vec<(usize, usize)>) {
        let mut candidates: Vec<Candidate> = Vec::new();
        let mut done: Vec<(usize, usize)> = Vec::new();
        for i in 0..self.targets.len() {
            let Some(e) = &self.targets[i].encounter else {
                continue;
            };
            let Some(out_i) = e.velocity_out(self.targets[i].position_m.truncate(), now_s) else {
                continue;
            };
            for j in i + 1..self.targets.len() {
                let Some(f) = &self.targets[j].encounter else {
                    continue;
                };
                let met_j = e.met.iter().find(|m| m.id == self.targets[j].id);
                let met_i = f.met.iter().find(|m| m.id == self.targets[i].id);
                let (Some(met_j), Some(met_i)) = (met_j, met_i) else {
                    continue;
                };
                let (since, v_i, v_j) = (met_j.at_s, met_j.velocity_m_s, met_i.velocity_m_s);
                let Some(out_j) = f.velocity_out(self.targets[j].position_m.truncate(), now_s)
                else {
                    continue;
                };
                done.push((i, j));
                // How long they were together: people who walk together are not judged.
                let parted_s = [e.parted, f.parted].map(|p| p.map_or(now_s, |(t, _)| t));
                if parted_s[0].max(parted_s[1]) - since > self.config.max_interaction_s {
                    continue;
                }
                // Filters that stayed farther apart than this each kept to their own
                // person: their hypotheses never covered both.
                let within = self.config.swap_within_m;
                if within == 0.0 || met_j.closest_m > within {
                    continue;
                }
                let (met, out) = ([v_i, v_j], [out_i, out_j]);
                let (kept, crossed_error) = pairing_errors(met, out);
                tracing::debug!(
                    "targets {} and {} parted (met {:.2} s, judged {now_s:.2} s): velocities {met:?} then {out:?}, errors {kept:.3} kept, {crossed_error:.3} crossed",
                    self.targets[i].id,
                    self.targets[j].id,
                    e.start_s,
                );
                if crossed(met, out, &self.config) && !self.appearance_forbids(i, j) {
                    candidates.push((crossed_error / kept.max(1e-12), i, j));
                }
            }
        }
        candidates.sort_by(|a, b| a.0.total_cmp(&b.0).then((a.1, a.2).cmp(&(b.1, b.2))));
        (candidates, done)
    }

    /// A pass ends once its target has been on its own for `PARTED_S` and everyone it met
    /// and was not judged with is on their own too (or gone), or it waited `MAX_WAIT_S`
    /// for them; or once it was `judged`.
    fn end_passes(&mut self, now_s: f64, judged: &[bool]) {
        let alone_long: Vec<(u64, bool)> = self
            .targets
            .iter()
            .map(|t| {
                let parted = t.encounter.as_ref().and_then(|e| e.parted);
                (
                    t.id,
                    parted.is_some_and(|(t0, _)| now_s - t0 >= PARTED_S - 1e-9),
                )
            })
            .collect();
        for (k, t) in self.targets.iter_mut().enumerate() {
            let Some(e) = &t.encounter else { continue };
            let Some((t0, _)) = e.parted else { continue };
            let others_done = e.met.iter().all(|m| {
                alone_long
                    .iter()
                    .find(|(other, _)| *other == m.id)
                    .is_none_or(|(_, done)| *done)
            });
            if judged[k] || now_s - t0 >= MAX_WAIT_S || (alone_long[k].1 && others_done) {
                t.encounter = None;
            }
        }
    }

    /// Whether colour rules a trade of identities out: each filter's box now, in the
    /// cameras where both targets have a model, matches its own target's models better
    /// than the other's, by more than [`TrackerConfig::swap_appearance_margin`] (the sum
    /// of the two mean Bhattacharyya coefficients). People in similar clothes match both
    /// alike, so motion decides for them; people in different clothes whose filters kept
    /// to their own person are not traded on a look-alike motion.
    fn appearance_forbids(&self, i: usize, j: usize) -> bool {
        let margin = self.config.swap_appearance_margin;
        if !margin.is_finite() {
            return false;
        }
        let (a, b) = (&self.targets[i], &self.targets[j]);
        let (models_a, models_b) = (shared_models(a, b), shared_models(b, a));
        let cameras = self.rig.cameras();
        let bc = |t: &Target, models: &[Option<Appearance>]| {
            let at = [t.position_m];
            let job = TargetJob::unoccluded(t.shape, &at, models);
            score::hypothesis(cameras, &self.segmentations, &job, t.position_m)
                .means
                .bc() as f64
        };
        let kept = bc(a, &models_a) + bc(b, &models_b);
        let crossed = bc(a, &models_b) + bc(b, &models_a);
        tracing::debug!(
            "targets {} and {}: appearance {kept:.3} kept, {crossed:.3} crossed",
            a.id,
            b.id
        );
        kept - crossed > margin
    }
}

/// `target`'s appearance models in the cameras where `other` has one too.
fn shared_models(target: &Target, other: &Target) -> Vec<Option<Appearance>> {
    target
        .models
        .iter()
        .zip(&other.models)
        .map(|(m, o)| m.as_ref().filter(|_| o.is_some()).cloned())
        .collect()
}

/// Per target, the indices of the targets within the interaction radius (`radius2`
/// squared).
fn neighbours(targets: &[Target], radius2: f64) -> Vec<Vec<usize>> {
    (0..targets.len())
        .map(|i| {
            let p = targets[i].position_m.truncate();
            (0..targets.len())
                .filter(|&j| {
                    j != i && targets[j].position_m.truncate().distance_squared(p) < radius2
                })
                .collect()
        })
        .collect()
}

/// Targets `i` and `j` trade identities: each keeps its filter, place and scores, and takes
/// the other's ID, appearance models, RNG and age. The list stays sorted by ID.
fn swap_identities(targets: &mut [Target], i: usize, j: usize) {
    targets.swap(i, j);
    let (lo, hi) = (i.min(j), i.max(j));
    let (head, tail) = targets.split_at_mut(hi);
    let (a, b) = (&mut head[lo], &mut tail[0]);
    std::mem::swap(&mut a.id, &mut b.id);
    std::mem::swap(&mut a.models, &mut b.models);
    std::mem::swap(&mut a.cue_models, &mut b.cue_models);
    std::mem::swap(&mut a.rng, &mut b.rng);
    std::mem::swap(&mut a.age_frames, &mut b.age_frames);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64) -> DVec2 {
        DVec2::new(x, y)
    }

    #[test]
    fn two_walkers_that_bounced_are_crossed_and_two_that_passed_are_not() {
        let config = TrackerConfig::default();
        // They met walking towards each other at 1.2 m/s.
        let met = [v(0.0, 1.2), v(0.1, -1.2)];
        assert!(!crossed(met, [v(0.1, 1.1), v(0.0, -1.0)], &config));
        assert!(crossed(met, [v(0.1, -1.1), v(0.0, 1.0)], &config));
        // One stood while the other passed; after the pass the filter of the one standing
        // walks on and the walker's filter stands.
        let met = [v(0.0, 0.0), v(1.0, 0.2)];
        assert!(crossed(met, [v(0.9, 0.3), v(0.05, 0.0)], &config));
        assert!(!crossed(met, [v(0.05, 0.0), v(0.9, 0.3)], &config));
    }

    #[test]
    fn people_standing_still_are_never_crossed_by_noise() {
        let config = TrackerConfig::default();
        let met = [v(0.1, 0.0), v(-0.1, 0.05)];
        assert!(!crossed(met, [v(-0.1, 0.05), v(0.1, 0.0)], &config));
    }

    #[test]
    fn the_walking_velocity_spans_the_history() {
        let history: VecDeque<(f64, DVec2)> = (0..5)
            .map(|k| (k as f64 * 0.1, DVec2::new(k as f64 * 0.1, 0.0)))
            .collect();
        assert!((walking_velocity(&history) - DVec2::new(1.0, 0.0)).length() < 1e-12);
        // A walker who stopped in the last few frame sets still walked.
        let mut stopped: VecDeque<(f64, DVec2)> = (0..10)
            .map(|k| (k as f64 * 0.1, DVec2::new(k as f64 * 0.1, 0.0)))
            .collect();
        for k in 10..10 + HISTORY_SKIP {
            stopped.push_back((k as f64 * 0.1, DVec2::new(0.9, 0.0)));
        }
        assert!((walking_velocity(&stopped) - DVec2::new(1.0, 0.0)).length() < 1e-9);
        assert_eq!(walking_velocity(&VecDeque::new()), DVec2::ZERO);
    }
}
