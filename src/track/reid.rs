//! Part of step 5 of [`Tracker::step`]: a new registration that looks like a target lost
//! a moment ago, and could have walked from where it was lost, takes that target's ID back.
//!
//! A target is lost where its filter drifts off its person (a group in a corner, a camera
//! out of the scan) or where the person leaves the area; the person is registered again a
//! few frame sets later, or when they come back. What a lost, coasted-out, departed or
//! light-removed target looked like (its colour model per camera) is kept for
//! [`TrackerConfig::reid_s`]. A registration is compared with every kept one that it
//! could have walked to since ([`MAX_WALK_M_S`], plus [`REACH_SLACK_M`] for the lost
//! estimate's error): the score is the mean Bhattacharyya coefficient of the two colour
//! models over the cameras in which both have one (at least as many as a registration
//! needs models in). The best takes its ID back when it
//! scores at least [`TrackerConfig::reid_min_score`] and beats by
//! [`TrackerConfig::reid_margin`] every other kept target within reach and every target
//! tracked now: where two people look alike (colour alone cannot tell them apart), the
//! newcomer gets a new ID rather than perhaps the wrong old one. Only colour is compared:
//! the other cues' models are of a pose and a place, and every person has the same box.

use glam::DVec2;
use serde::Serialize;

use super::{Appearance, Tracker, TrackerConfig};
use crate::track::lifecycle::Removal;

/// The fastest a person walks, for where a lost target can have got to since.
pub const MAX_WALK_M_S: f64 = 2.5;
/// How far a lost target's last estimate may be from its person.
pub const REACH_SLACK_M: f64 = 1.0;
/// A target that lived less than this is not kept: a passing ghost, not a person.
pub const MIN_LIFE_S: f64 = 1.0;

/// A target that was removed and may come back.
#[derive(Debug, Clone)]
pub struct Departed {
    pub id: u64,
    pub position_m: DVec2,
    pub removed_s: f64,
    pub reason: Removal,
    /// Per rig camera, its colour model.
    pub models: Vec<Option<Appearance>>,
    /// Whether it had walked (a person, not an object put down).
    pub has_moved: bool,
}

/// A registration that took a departed target's ID back.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Reidentified {
    pub id: u64,
    /// The mean Bhattacharyya coefficient of its colour models against the departed one's.
    pub score: f64,
    /// Seconds since it was removed, and how far from there it came back.
    pub gap_s: f64,
    pub distance_m: f64,
}

/// Whether a target removed for `reason` may come back under its ID.
pub(super) fn may_return(reason: Removal) -> bool {
    // A target removed as light had slid off its person onto a pool of light: the person
    // may well be registered again.
    matches!(
        reason,
        Removal::Lost | Removal::Coasted | Removal::LeftArea | Removal::Light
    )
}

/// The mean Bhattacharyya coefficient of two per-camera colour models over the cameras
/// where both have one, with how many those are.
fn likeness(a: &[Option<Appearance>], b: &[Option<Appearance>]) -> (f64, usize) {
    let (mut sum, mut n) = (0.0, 0);
    for (x, y) in a.iter().zip(b) {
        if let (Some(x), Some(y)) = (x, y) {
            sum += x.coefficient(y);
            n += 1;
        }
    }
    (if n > 0 { sum / n as f64 } else { 0.0 }, n)
}

/// Of the `departed`, the one a registration at `position_m` at `now_s` with `models`
/// is (its index and the record), by the rule in the module's documentation; `live` are
/// the models of the targets tracked now.
pub(super) fn best_match(
    departed: &[Departed],
    live: &[&[Option<Appearance>]],
    models: &[Option<Appearance>],
    position_m: DVec2,
    now_s: f64,
    config: &TrackerConfig,
) -> Option<(usize, Reidentified)> {
    // As many cameras as a registration needs models in.
    let min_cameras = config.min_models.min(config.min_views).max(1);
    let mut scored: Vec<(usize, f64, f64)> = departed
        .iter()
        .enumerate()
        .filter_map(|(i, d)| {
            let distance_m = within_reach(d, position_m, now_s)?;
            let (score, shared) = likeness(&d.models, models);
            (shared >= min_cameras).then_some((i, score, distance_m))
        })
        .collect();
    // Best first; ties to the one lost last, then the lower ID.
    scored.sort_by(|a, b| {
        b.1.total_cmp(&a.1)
            .then(departed[b.0].removed_s.total_cmp(&departed[a.0].removed_s))
            .then(departed[a.0].id.cmp(&departed[b.0].id))
    });
    let &(i, score, distance_m) = scored.first()?;
    // A tracked target it looks as much like says that colour cannot tell these people
    // apart: it is someone else's look-alike as likely as the departed one.
    let runner_up = live
        .iter()
        .map(|m| likeness(m, models))
        .filter(|&(_, shared)| shared >= min_cameras)
        .map(|(l, _)| l)
        .chain(scored.get(1).map(|s| s.1))
        .fold(0.0, f64::max);
    tracing::debug!(
        "re-identification at ({:.2}, {:.2}): best {} ({score:.3}), runner-up {runner_up:.3}",
        position_m.x,
        position_m.y,
        departed[i].id
    );
    (score >= config.reid_min_score && score - runner_up >= config.reid_margin).then(|| {
        let d = &departed[i];
        (
            i,
            Reidentified {
                id: d.id,
                score,
                gap_s: (now_s - d.removed_s).max(0.0),
                distance_m,
            },
        )
    })
}

/// A detection within this many seconds of a target's loss, within its reach, may be
/// registered before it has been confirmed, if it is re-identified as it.
pub const QUICK_RETURN_S: f64 = 1.0;

/// How far `position_m` is from where the target `d` departed, if it is within reach at
/// `now_s`.
fn within_reach(d: &Departed, position_m: DVec2, now_s: f64) -> Option<f64> {
    let gap_s = (now_s - d.removed_s).max(0.0);
    let distance_m = d.position_m.distance(position_m);
    (distance_m <= MAX_WALK_M_S * gap_s + REACH_SLACK_M).then_some(distance_m)
}

impl Tracker {
    /// Whether a detection at `position_m` may be a target lost within
    /// [`QUICK_RETURN_S`], within reach.
    pub(super) fn may_be_returning(&self, position_m: DVec2, now_s: f64) -> bool {
        self.departed.iter().any(|d| {
            now_s - d.removed_s <= QUICK_RETURN_S && within_reach(d, position_m, now_s).is_some()
        })
    }

    /// Forgets the departed targets kept longer than [`TrackerConfig::reid_s`].
    pub(super) fn forget_departed(&mut self, now_s: f64) {
        let keep_s = self.config.reid_s;
        self.departed.retain(|d| now_s - d.removed_s < keep_s);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::segment::HS_BINS;

    fn model(bin: usize, spread: f32) -> Option<Appearance> {
        let mut bins = [0f32; HS_BINS];
        bins[bin] = 1.0 - spread;
        bins[(bin + 1) % HS_BINS] = spread;
        Some(Appearance::from_sqrt_bins(bins.map(f32::sqrt), 500))
    }

    fn departed(id: u64, at: [f64; 2], removed_s: f64, bin: usize) -> Departed {
        Departed {
            id,
            position_m: DVec2::from(at),
            removed_s,
            reason: Removal::Lost,
            models: vec![model(bin, 0.1), model(bin, 0.1), None],
            has_moved: true,
        }
    }

    #[test]
    fn a_registration_that_looks_like_a_target_lost_nearby_takes_its_id() {
        let config = TrackerConfig::default();
        let kept = [
            departed(3, [0.0, 0.0], 10.0, 20),
            departed(5, [0.5, 0.0], 10.0, 60),
        ];
        let now = vec![model(20, 0.15), model(20, 0.05), model(20, 0.1)];
        let (i, r) = best_match(&kept, &[], &now, DVec2::new(0.3, 0.2), 10.2, &config).unwrap();
        assert_eq!((i, r.id), (0, 3));
        assert!(r.score > 0.95 && (r.gap_s - 0.2).abs() < 1e-9, "{r:?}");
    }

    #[test]
    fn one_who_could_not_have_walked_there_or_looks_otherwise_gets_a_new_id() {
        let config = TrackerConfig::default();
        let kept = [departed(3, [0.0, 0.0], 10.0, 20)];
        let same = vec![model(20, 0.1), model(20, 0.1), None];
        // 3 m in 0.2 s.
        assert!(best_match(&kept, &[], &same, DVec2::new(3.0, 0.0), 10.2, &config).is_none());
        // ...but 3 m in 2 s is a walk.
        assert!(best_match(&kept, &[], &same, DVec2::new(3.0, 0.0), 12.0, &config).is_some());
        let other = vec![model(70, 0.1), model(70, 0.1), None];
        assert!(best_match(&kept, &[], &other, DVec2::new(0.2, 0.0), 10.2, &config).is_none());
        // Seen by one camera in common: too little to say.
        let one = vec![model(20, 0.1), None, model(20, 0.1)];
        assert!(best_match(&kept, &[], &one, DVec2::new(0.2, 0.0), 10.2, &config).is_none());
    }

    #[test]
    fn two_look_alikes_who_left_leave_a_newcomer_a_new_id() {
        let config = TrackerConfig::default();
        let kept = [
            departed(3, [0.0, 0.0], 10.0, 20),
            departed(4, [1.0, 0.0], 10.0, 20),
        ];
        let now = vec![model(20, 0.1), model(20, 0.1), None];
        assert!(best_match(&kept, &[], &now, DVec2::new(0.5, 0.0), 10.5, &config).is_none());
        // One left, and a look-alike of theirs is tracked: colour cannot say which.
        let one_left = [departed(3, [0.0, 0.0], 10.0, 20)];
        let tracked = vec![model(20, 0.12), model(20, 0.08), None];
        let live = [tracked.as_slice()];
        assert!(best_match(&one_left, &live, &now, DVec2::new(0.5, 0.0), 10.5, &config).is_none());
        assert!(best_match(&one_left, &[], &now, DVec2::new(0.5, 0.0), 10.5, &config).is_some());
    }
}
