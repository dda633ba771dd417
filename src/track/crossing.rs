//! Step 4 of [`Tracker::step`], before the lifecycle: identities through close passes.
//!
//! Two people who pass within a few decimetres of each other look the same to the filters
//! for a moment: their boxes cover each other's pixels, and with similar clothes the
//! appearance cannot say which is which. The filters are held apart by the repulsion and
//! each comes out of the pass on whichever person is on its side, so two people walking
//! through each other's place come out swapped.
//!
//! Motion tells them apart. When two targets come within
//! [`TrackerConfig::interaction_radius_m`] of each other and of no one else, each one's
//! walking velocity (over the last [`HISTORY_LEN`] frame sets) is noted. When they have
//! parted again and walked on for [`PARTED_S`], each one's velocity since parting is
//! compared with both noted velocities; where the crossed pairing explains the motion
//! clearly better (a bounce: both turned back, or the one who stood still walks on with
//! the other's velocity), the two targets trade places: each identity, with its appearance
//! models, goes on with the filter that followed its person.

use std::collections::VecDeque;

use glam::DVec2;

use super::{Target, Tracker, TrackerConfig};

/// How many past estimates each target keeps for its walking velocity.
pub const HISTORY_LEN: usize = 10;

/// How long after two targets parted their velocities are compared with those they met
/// with...
pub const PARTED_S: f64 = 0.3;
/// ...or, if a third target comes near them before that, this long at least (otherwise
/// the pass is not judged).
pub const MIN_PARTED_S: f64 = 0.1;

/// What was noted about a target when it met another.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Encounter {
    /// The other target.
    pub partner: u64,
    pub start_s: f64,
    /// The walking velocity it met the other with.
    pub velocity_m_s: DVec2,
    /// When and where it parted from the other, once it has.
    pub parted: Option<(f64, DVec2)>,
    /// The pass lasted longer than [`TrackerConfig::max_interaction_s`] (people walking
    /// together): it is not judged, only ended once they part.
    pub expired: bool,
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

/// A target's walking velocity over its kept history (zero with fewer than two entries).
pub fn walking_velocity(history: &VecDeque<(f64, DVec2)>) -> DVec2 {
    match (history.front(), history.back()) {
        (Some(&(t0, p0)), Some(&(t1, p1))) if t1 > t0 => (p1 - p0) / (t1 - t0),
        _ => DVec2::ZERO,
    }
}

impl Tracker {
    /// Notes and ends encounters, and swaps the identities of targets that came out of a
    /// pass on each other's person (see the module's documentation). Returns the pairs of
    /// IDs that were swapped.
    pub(super) fn resolve_crossings(&mut self, now_s: f64) -> Vec<(u64, u64)> {
        let radius2 = self.config.interaction_radius_m.powi(2);
        for t in &mut self.targets {
            t.history.push_back((now_s, t.position_m.truncate()));
            while t.history.len() > HISTORY_LEN {
                t.history.pop_front();
            }
        }
        let neighbours = neighbours(&self.targets, radius2);
        let index_of = |targets: &[Target], id: u64| targets.iter().position(|t| t.id == id);
        let mut swaps = Vec::new();
        for i in 0..self.targets.len() {
            let Some(e) = self.targets[i].encounter else {
                continue;
            };
            let Some(j) = index_of(&self.targets, e.partner).filter(|&j| {
                self.targets[j]
                    .encounter
                    .is_some_and(|f| f.partner == self.targets[i].id)
            }) else {
                // The partner is gone: nothing to judge.
                self.targets[i].encounter = None;
                continue;
            };
            if j < i {
                continue;
            }
            let crowded =
                neighbours[i].iter().any(|&k| k != j) || neighbours[j].iter().any(|&k| k != i);
            let positions = [i, j].map(|k| self.targets[k].position_m.truncate());
            let long = now_s - e.start_s > self.config.max_interaction_s;
            for (k, p) in [i, j].into_iter().zip(positions) {
                let Some(e) = self.targets[k].encounter.as_mut() else {
                    continue;
                };
                e.expired |= long;
                if crowded {
                    continue;
                }
                if neighbours[i].contains(&j) {
                    // Together (again).
                    e.parted = None;
                } else if e.parted.is_none() {
                    e.parted = Some((now_s, p));
                }
            }
            let (Some(e), Some(f)) = (self.targets[i].encounter, self.targets[j].encounter) else {
                continue;
            };
            let parted = match (e.parted, f.parted) {
                (Some((t0, p0)), Some((_, q0))) => Some((now_s - t0, p0, q0)),
                _ => None,
            };
            let judge = match parted {
                Some((since, ..)) => since >= PARTED_S || (crowded && since >= MIN_PARTED_S),
                None => false,
            };
            if crowded && !judge {
                // A third target came near: who is who is no longer a question of two.
                tracing::debug!(
                    "targets {} and {}: a third came near at {now_s:.2} s",
                    self.targets[i].id,
                    self.targets[j].id
                );
                self.targets[i].encounter = None;
                self.targets[j].encounter = None;
                continue;
            }
            let Some((since, p0, q0)) = parted.filter(|_| judge) else {
                continue;
            };
            let out = [(positions[0] - p0) / since, (positions[1] - q0) / since];
            let met = [e.velocity_m_s, f.velocity_m_s];
            tracing::debug!(
                "targets {} and {} parted (met {:.2} s, judged {now_s:.2} s): errors {:?}, expired {}",
                self.targets[i].id,
                self.targets[j].id,
                e.start_s,
                pairing_errors(met, out),
                e.expired || f.expired
            );
            if !(e.expired || f.expired) && crossed(met, out, &self.config) {
                swaps.push((self.targets[i].id, self.targets[j].id));
                swap_identities(&mut self.targets, i, j);
            }
            self.targets[i].encounter = None;
            self.targets[j].encounter = None;
        }
        // New encounters: two targets near each other and no one else (a swap above moved
        // targets: who is near whom is taken again).
        let neighbours = if swaps.is_empty() {
            neighbours
        } else {
            self::neighbours(&self.targets, radius2)
        };
        for i in 0..self.targets.len() {
            let [j] = neighbours[i][..] else { continue };
            if neighbours[j].len() != 1
                || self.targets[i].encounter.is_some()
                || self.targets[j].encounter.is_some()
            {
                continue;
            }
            let partner = self.targets[j].id;
            for (k, partner) in [(i, partner), (j, self.targets[i].id)] {
                let t = &mut self.targets[k];
                t.encounter = Some(Encounter {
                    partner,
                    start_s: now_s,
                    velocity_m_s: walking_velocity(&t.history),
                    parted: None,
                    expired: false,
                });
            }
        }
        swaps
    }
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
    std::mem::swap(&mut a.encounter, &mut b.encounter);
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
        assert_eq!(walking_velocity(&VecDeque::new()), DVec2::ZERO);
    }
}
