//! Camera health: whether each camera still sees the room where its calibration says,
//! and how well it agrees with the others about where the tracked people stand.
//!
//! - **Drift** ([`shift`]): five times a second each camera's frame is aligned to the
//!   background it was calibrated with, for the turn of the camera that carries one onto
//!   the other. A camera that has not moved finds none, whatever the light, the lens or
//!   the people do (under 0.2 px on every built-in scene); a knocked one finds its knock.
//!   A camera is left out of scoring and detection once two alignments in a row find it
//!   moved [`MOVED_PX`] or more; one that stays so for [`SUSTAIN_S`] is `drifted`, and
//!   counted as lost by the robot link until it has been back under half that for
//!   [`CLEAR_S`]. Once two alignments in a row find the same turn, its frames are turned
//!   back by it onto its calibrated view ([`Steady`]) and it scores again (with
//!   `steady_drifted`, the default; without, its background model is its calibrated
//!   background turned with it and it stays out).
//! - **Agreement** (reported, not acted on): per target that a camera sees whole, where
//!   its silhouette's centroid lies against the box, less what the other cameras' offsets
//!   explain by moving the target; over [`WINDOW_S`], per target the median, and per
//!   camera the smallest of those where they agree in sign.
//! - **State**: `lost` (no frame), `drifted`, `degraded` (adaptive fusion rates some of
//!   its cues down, or its lens features show a smudge or the sun in the lens: it still
//!   scores, each cue by its rating there, and one with a cue rated OK or worse, or with
//!   lens trouble, is left out of the detection scan), else `ok`; with the reason in
//!   words.

use std::collections::VecDeque;

use glam::{DMat3, DVec2, DVec3};
use image::RgbImage;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::Tracker;
use crate::cue::CueName;
use crate::geometry::Camera;
pub use shift::{Reference, Shift, Steady};

use crate::occlusion::{self, Region, Span};
use crate::segment::Segmentation;
use crate::source::FrameSet;

mod shift;

/// How far back a camera's residuals count, seconds.
pub const WINDOW_S: f64 = 2.0;
/// An image that has moved this far against its calibrated background (the most any of a
/// 3 x 3 grid of points over it moved, pixels) is taken for a knocked camera's.
pub const MOVED_PX: f64 = 4.0;
/// How often each camera's frame is aligned to its background, frame sets (five times a
/// second at 25 fps).
pub const ALIGN_EVERY_SETS: u32 = 5;
/// Residuals a target needs in the window before its median counts.
pub const MIN_SAMPLES: usize = 8;
/// Targets a camera's residual needs on an axis before it says anything.
pub const MIN_TARGETS: usize = 2;
/// How long a camera's image must stay moved before it is flagged, and back before the
/// flag is lifted, seconds.
pub const SUSTAIN_S: f64 = 0.5;
pub const CLEAR_S: f64 = 1.0;
/// A target seen with less of it uncovered is not measured.
const MIN_UNCOVERED: f64 = 0.95;
/// A target younger than this (frame sets) is not measured: its estimate is still settling.
const MIN_AGE_FRAMES: u64 = 10;

/// A camera's state, as every output names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HealthState {
    Ok,
    /// Its cues are rated down, but it still scores.
    Degraded,
    /// Its image has moved against its calibration: left out of scoring and detection
    /// until its frames are turned back by the turn it has taken
    /// ([`CameraHealth::steadied`]), and counted as lost by the robot link until it is
    /// back or recalibrated.
    Drifted,
    /// No frame in this frame set.
    Lost,
}

impl HealthState {
    pub fn as_str(self) -> &'static str {
        match self {
            HealthState::Ok => "ok",
            HealthState::Degraded => "degraded",
            HealthState::Drifted => "drifted",
            HealthState::Lost => "lost",
        }
    }
}

/// Where one camera saw one tracked person: the centroid of the person's silhouette, per
/// image axis (pixels; `None` on an axis where another person was in the way).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PersonObservation {
    pub camera: usize,
    /// The target's estimate (its box's ground point) and shape.
    pub position_m: DVec3,
    pub shape: crate::geometry::PersonBox,
    pub observed_px: [Option<f64>; 2],
}

/// One camera's health in one frame set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraHealth {
    pub state: HealthState,
    /// Why it is not `ok`, in words (`null` when it is).
    pub reason: Option<String>,
    /// How far its image has moved against the background it was calibrated with, from
    /// the latest alignment of a frame to it: the most any of a 3 x 3 grid of points over
    /// the image moved, pixels (`null` before the first alignment, or where there was too
    /// little texture to say).
    pub moved_px: Option<f64>,
    /// The turn that alignment found, degrees about the camera's own axes: x (pitch, the
    /// image moving up positive), y (yaw), z (roll).
    pub turn_deg: Option<[f64; 3]>,
    /// Whether its frames are turned back onto its calibrated view by that turn, so that
    /// it scores again while drifted.
    #[serde(default)]
    pub steadied: bool,
    /// Its agreement with the other cameras about where the tracked people stand: the
    /// residual between where the others put each person and where its own silhouette
    /// does, over the last 2 s, pixels (`null` until it has seen enough).
    pub residual_px: Option<f64>,
    /// That residual per image axis, pixels right and down.
    pub offset_px: Option<[f64; 2]>,
    /// How many residuals the window holds.
    pub samples: usize,
}

/// One camera's residuals over the window, per image axis (right, down) and target, and
/// whether it is flagged.
#[derive(Debug, Clone, Default)]
pub(super) struct Drift {
    /// Per axis: (timestamp, target ID, residual in pixels).
    residuals: [VecDeque<(f64, u64, f64)>; 2],
    pub(super) drifted: bool,
    /// Since when the image's shift has said otherwise than the flag.
    contrary_since_s: Option<f64>,
    /// The latest alignment of its frame to its calibrated background.
    shift: Option<Shift>,
    /// The alignment before the latest.
    previous: Option<Shift>,
    /// The shift its background model has been moved by, while it is drifted (without
    /// `steady_drifted`).
    moved_by: Option<Shift>,
    /// What turns its frames back onto its calibrated view, while it is drifted and its
    /// turn holds still (with `steady_drifted`).
    pub(super) steady: Option<Steady>,
}

impl Drift {
    /// Whether its image is taken to have moved: it is drifted, or its last two alignments
    /// have both seen it move and it is not yet flagged. One alignment alone does not say
    /// so: glare, or a crowd before anyone is tracked, can hide the room from it once.
    fn moved(&self) -> bool {
        self.drifted
            || (self.contrary_since_s.is_some()
                && self.previous.is_some_and(|p| p.moved_px >= MOVED_PX))
    }

    /// Whether the camera scores and scans in this frame set: not while its image has
    /// moved (a knock is left out from the second alignment that sees it, 0.2 s after the
    /// first), unless its frames are turned back onto its calibration.
    fn scores(&self) -> bool {
        !self.moved() || self.steady.is_some()
    }

    fn push(&mut self, timestamp_s: f64, axis: usize, id: u64, residual_px: f64) {
        self.residuals[axis].push_back((timestamp_s, id, residual_px));
    }

    fn forget_before(&mut self, timestamp_s: f64) {
        for queue in &mut self.residuals {
            while queue.front().is_some_and(|(t, ..)| *t < timestamp_s) {
                queue.pop_front();
            }
        }
    }

    fn samples(&self) -> usize {
        self.residuals.iter().map(VecDeque::len).sum()
    }

    /// The camera's residual over the window, per axis. Each target's residuals give their
    /// median (a target needs [`MIN_SAMPLES`]); the camera's is the one of those nearest to
    /// zero where they all have one sign, and zero where they disagree: a knock shifts
    /// every person alike, a person's odd silhouette only its own. An axis with fewer than
    /// [`MIN_TARGETS`] such targets says nothing (0); `None` where neither says anything.
    fn median(&self) -> Option<DVec2> {
        let axis = |queue: &VecDeque<(f64, u64, f64)>| -> Option<f64> {
            let mut by_target: std::collections::BTreeMap<u64, Vec<f64>> = Default::default();
            for &(_, id, r) in queue {
                by_target.entry(id).or_default().push(r);
            }
            let medians: Vec<f64> = by_target
                .into_values()
                .filter(|v| v.len() >= MIN_SAMPLES)
                .map(|mut v| {
                    v.sort_by(f64::total_cmp);
                    v[v.len() / 2]
                })
                .collect();
            if medians.len() < MIN_TARGETS {
                return None;
            }
            if medians.iter().all(|&m| m > 0.0) {
                medians.into_iter().reduce(f64::min)
            } else if medians.iter().all(|&m| m < 0.0) {
                medians.into_iter().reduce(f64::max)
            } else {
                Some(0.0)
            }
        };
        match (axis(&self.residuals[0]), axis(&self.residuals[1])) {
            (None, None) => None,
            (u, v) => Some(DVec2::new(u.unwrap_or(0.0), v.unwrap_or(0.0))),
        }
    }
}

/// The offset of the foreground's centroid from the centre of `span` along one image axis
/// (0: columns, 1: rows), pixels. The centroid is taken over the span's own extent across
/// the axis and, along it, over the span widened by `margin_px` each side. Lines (columns
/// or rows) that leave the image or that another target's span reaches into are left out,
/// each with its mirror image about the span's centre, so that leaving them out does not
/// move the centroid. `None` where too many of the span's own lines are left out or too
/// little of it is foreground for a person.
pub fn profile_offset(
    seg: &Segmentation,
    span: &Span,
    others: &[Span],
    axis: usize,
    margin_px: u32,
) -> Option<f64> {
    let (start, end, across0, across1, limit) = match axis {
        0 => (span.u0, span.u1, span.v0, span.v1, seg.width_px),
        _ => (span.v0, span.v1, span.u0, span.u1, seg.height_px),
    };
    if end <= start || across1 <= across0 {
        return None;
    }
    let (lo, hi) = (
        start as i64 - margin_px as i64,
        end as i64 + margin_px as i64,
    );
    let masked = |p: i64| {
        if p < 0 || p >= limit as i64 {
            return true;
        }
        let p = p as u32;
        others.iter().any(|o| {
            let (o0, o1, oa0, oa1) = match axis {
                0 => (o.u0, o.u1, o.v0, o.v1),
                _ => (o.v0, o.v1, o.u0, o.u1),
            };
            o0 <= p && p < o1 && oa0 < across1 && oa1 > across0
        })
    };
    let line = |p: i64| match axis {
        0 => seg.count(p as u32, p as u32 + 1, across0, across1),
        _ => seg.count(across0, across1, p as u32, p as u32 + 1),
    } as f64;
    let mirror = |p: i64| start as i64 + end as i64 - 1 - p;
    let own_kept = (start as i64..end as i64)
        .filter(|&p| !masked(p) && !masked(mirror(p)))
        .count();
    if (own_kept as f64) < 0.7 * (end - start) as f64 {
        return None;
    }
    let (mut total, mut moment, mut own) = (0.0, 0.0, 0.0);
    for p in lo..hi {
        if masked(p) || masked(mirror(p)) {
            continue;
        }
        let n = line(p);
        total += n;
        moment += (p as f64 + 0.5) * n;
        if (start as i64..end as i64).contains(&p) {
            own += n;
        }
    }
    if own < 0.3 * own_kept as f64 * (across1 - across0) as f64 {
        return None;
    }
    Some(moment / total - (start + end) as f64 / 2.0)
}

impl Tracker {
    /// Measures every camera's residuals in this frame set (after the filters moved the
    /// targets) and flags the cameras that disagree.
    /// Leaves the moved cameras out of this frame set's scoring and detection (they are
    /// still measured): a drifted camera whose frames are not turned back, and one whose
    /// latest alignment has seen it move before it is flagged.
    pub(super) fn leave_out_drifted(&mut self) {
        self.delivered.clone_from(&self.in_set);
        for (in_set, drift) in self.in_set.iter_mut().zip(&self.drift) {
            *in_set &= drift.scores();
        }
    }

    /// `set` with each steadied camera's frame turned back onto its calibrated view
    /// ([`Steady`]); `None` where no camera is steadied.
    pub(super) fn steadied(&self, set: &FrameSet) -> Option<FrameSet> {
        if self.drift.iter().all(|d| d.steady.is_none()) {
            return None;
        }
        let images = set
            .images
            .iter()
            .enumerate()
            .map(|(c, image)| {
                let steady = self.drift.get(c).and_then(|d| d.steady.as_ref());
                match (image, steady) {
                    (Some(frame), Some(steady)) => {
                        Some(steady.apply(frame).unwrap_or_else(|| frame.clone()))
                    }
                    (image, _) => image.clone(),
                }
            })
            .collect();
        Some(FrameSet {
            index: set.index,
            timestamp_s: set.timestamp_s,
            images,
            missing: set.missing.clone(),
        })
    }

    pub(super) fn check_cameras(&mut self, timestamp_s: f64, images: Option<&[Option<RgbImage>]>) {
        let cameras = self.rig.cameras().len();
        let mut observations = Vec::new();
        // Per camera, each target's uncovered fraction at its new estimate, drifted
        // cameras included.
        let uncovered: Vec<Vec<f64>> = (0..cameras)
            .map(|c| {
                let regions: Vec<Option<Region>> = self
                    .projected
                    .iter()
                    .map(|r| r.get(c).copied().flatten())
                    .collect();
                occlusion::uncovered_fractions(&regions)
            })
            .collect();
        for (i, target) in self.targets.iter().enumerate() {
            if target.is_coasting() || target.age_frames < MIN_AGE_FRAMES {
                continue;
            }
            let Some(spans) = self.projected.get(i) else {
                continue;
            };
            let centre_m = target.position_m + DVec3::new(0.0, 0.0, target.shape.height_m / 2.0);
            // (camera, axis, offset, how the offset moves per metre of world x, y, z)
            let id = target.id;
            let mut seen: Vec<(usize, usize, f64, DVec3)> = Vec::new();
            for (c, uncovered) in uncovered.iter().enumerate() {
                let Some(seg) = self.segmentations[c].as_ref().filter(|_| self.delivered[c]) else {
                    continue;
                };
                if uncovered[i] < MIN_UNCOVERED {
                    continue;
                }
                let Some(span) = spans.get(c).copied().flatten().map(|r| r.span) else {
                    continue;
                };
                let Some(jacobian) = jacobian(&self.rig.cameras()[c], centre_m) else {
                    continue;
                };
                let others: Vec<Span> = self
                    .projected
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != i)
                    .filter_map(|(_, r)| r.get(c).copied().flatten().map(|r| r.span))
                    .collect();
                let (w, h) = (span.u1 - span.u0, span.v1 - span.v0);
                let margins = [(2 * w).max(30), (h / 4).max(20)];
                let mut observed = [None, None];
                for (axis, margin) in margins.into_iter().enumerate() {
                    if let Some(offset) = profile_offset(seg, &span, &others, axis, margin) {
                        let centre = match axis {
                            0 => (span.u0 + span.u1) as f64 / 2.0,
                            _ => (span.v0 + span.v1) as f64 / 2.0,
                        };
                        observed[axis] = Some(centre + offset);
                        let row =
                            DVec3::new(jacobian[0][axis], jacobian[1][axis], jacobian[2][axis]);
                        seen.push((c, axis, offset, row));
                    }
                }
                if observed.iter().any(Option::is_some) {
                    observations.push(PersonObservation {
                        camera: c,
                        position_m: target.position_m,
                        shape: target.shape,
                        observed_px: observed,
                    });
                }
            }
            for &(c, axis, offset, row) in &seen {
                let others: Vec<(f64, DVec3)> = seen
                    .iter()
                    .filter(|&&(o, ..)| o != c && !self.drift[o].drifted)
                    .map(|&(_, _, o, r)| (o, r))
                    .collect();
                if others.len() < 3 {
                    continue;
                }
                let shift = consensus_shift(&others);
                self.drift[c].push(timestamp_s, axis, id, offset - row.dot(shift));
            }
        }
        for drift in &mut self.drift {
            drift.forget_before(timestamp_s - WINDOW_S);
        }
        self.observations = observations;
        if let Some(images) = images {
            self.align_cameras(images, timestamp_s);
        }
    }

    /// Where the cameras saw the tracked people in the last frame set: each silhouette's
    /// centroid, for the targets a camera sees whole and alone.
    pub fn person_observations(&self) -> &[PersonObservation] {
        &self.observations
    }

    /// Per rig camera, the latest alignment of its frame to its calibrated background.
    pub fn camera_shifts(&self) -> Vec<Option<Shift>> {
        self.drift.iter().map(|d| d.shift).collect()
    }

    /// Aligns each delivered camera's frame to its calibrated background (every
    /// [`ALIGN_EVERY_SETS`] frame sets) and flags the cameras whose image has moved.
    fn align_cameras(&mut self, images: &[Option<RgbImage>], timestamp_s: f64) {
        if self.sets_since_aligned + 1 < ALIGN_EVERY_SETS {
            self.sets_since_aligned += 1;
            return;
        }
        self.sets_since_aligned = 0;
        let cameras = self.rig.cameras().len();
        let boxes: Vec<Vec<Span>> = (0..cameras)
            .map(|c| {
                self.projected
                    .iter()
                    .filter_map(|r| r.get(c).copied().flatten().map(|r| r.span))
                    .collect()
            })
            .collect();
        let shifts: Vec<Option<Shift>> = (0..cameras)
            .into_par_iter()
            .map(|c| {
                let frame = images.get(c)?.as_ref()?;
                self.references.get(c)?.as_ref()?.align(frame, &boxes[c])
            })
            .collect();
        for (c, shift) in shifts.into_iter().enumerate() {
            let Some(shift) = shift else { continue };
            let moved = shift.moved_px;
            let drift = &mut self.drift[c];
            drift.previous = drift.shift.replace(shift);
            let (contrary, hold_s) = if drift.drifted {
                (moved < MOVED_PX / 2.0, CLEAR_S)
            } else {
                (moved >= MOVED_PX, SUSTAIN_S)
            };
            if !contrary {
                drift.contrary_since_s = None;
            } else if timestamp_s - *drift.contrary_since_s.get_or_insert(timestamp_s) >= hold_s {
                drift.drifted = !drift.drifted;
                drift.contrary_since_s = None;
            }
        }
        if self.config.steady_drifted {
            self.steady_drifted();
        } else {
            self.move_backgrounds();
        }
    }

    /// A moved camera whose last two alignments found the same turn has its frames turned
    /// back by it from the next frame set on, and scores again (before it is flagged, if
    /// the turn holds still sooner); one whose turn is still changing is left out until it
    /// holds still; one back in place is itself again.
    fn steady_drifted(&mut self) {
        for c in 0..self.drift.len() {
            let focal = focal_px(&self.rig, c);
            let Some(reference) = self.references.get(c).and_then(Option::as_ref) else {
                continue;
            };
            let drift = &mut self.drift[c];
            let holding = match (drift.shift, drift.previous) {
                (Some(now), Some(before)) if drift.moved() && !now.differs(&before, focal) => {
                    Some(now)
                }
                _ => None,
            };
            match holding {
                None => drift.steady = None,
                Some(now) => {
                    if drift
                        .steady
                        .as_ref()
                        .is_none_or(|s| s.shift.differs(&now, focal))
                    {
                        drift.steady = Some(reference.steady(&now));
                    }
                }
            }
        }
    }

    /// A drifted camera's background model is its calibrated background moved as its
    /// image has, so that its segmentation (and the people it sees, which health
    /// measures) holds while it is left out; one that is back in place gets its calibrated
    /// background back.
    fn move_backgrounds(&mut self) {
        let mut model = None;
        for c in 0..self.drift.len() {
            let Some(reference) = self.references.get(c).and_then(Option::as_ref) else {
                continue;
            };
            let drift = &self.drift[c];
            let moved = match (drift.drifted, drift.shift, drift.moved_by) {
                (true, Some(now), by)
                    if by.is_none_or(|b| b.differs(&now, focal_px(&self.rig, c))) =>
                {
                    Some((reference.moved_background(&now), Some(now)))
                }
                (false, _, Some(_)) => Some((reference.background().clone(), None)),
                _ => None,
            };
            if let Some((background, by)) = moved {
                model.get_or_insert_with(|| self.background.clone()).cameras[c] = background;
                self.drift[c].moved_by = by;
            }
        }
        if let Some(model) = model
            && let Err(e) = self.set_background(model)
        {
            tracing::warn!("moving a drifted camera's background: {e}");
        }
    }

    /// Per camera, whether its segmentation takes part in the detection scan: it is in
    /// the frame set (not drifted), its lens shows no trouble at the latest rating
    /// ([`crate::rating::Lens::trouble`]), and adaptive fusion's latest rating puts none
    /// of its cues at OK or worse (a blurred, glared or hazed lens turns the background
    /// test's foreground into noise; the scan leaves such a camera out at its first
    /// rating down). A cue weighing OK or less has such a latest rating too: a live cue
    /// weighs the better of its last two classes, and a dropped one was last rated OK or
    /// worse.
    pub(super) fn scanning_cameras(&self) -> Vec<bool> {
        (0..self.in_set.len())
            .map(|c| self.in_set[c] && !self.rated_down[c] && self.lens_trouble[c].is_none())
            .collect()
    }

    /// Every rig camera's health in the last frame set, in rig order.
    pub fn camera_health(&self) -> Vec<CameraHealth> {
        (0..self.rig.cameras().len())
            .map(|c| {
                let drift = &self.drift[c];
                let median = drift.median();
                let rated_down: Vec<String> = CueName::ALL
                    .iter()
                    .filter(|&&q| self.config.cue.enabled.contains(&q))
                    .filter_map(|&q| {
                        let w = self.cue_weights[c][q as usize];
                        (w < 1.0).then(|| match w {
                            0.0 => format!("{} dropped", q.as_str()),
                            w => format!("{} weighted {w:.2}", q.as_str()),
                        })
                    })
                    .collect();
                let moved = drift.shift.map(|s| s.moved_px);
                let moved_by = || {
                    format!(
                        "its image has moved {:.1} px against the background it was \
                         calibrated with",
                        moved.unwrap_or(0.0)
                    )
                };
                let (state, reason) = if !self.delivered[c] {
                    (
                        HealthState::Lost,
                        Some("no frame in this frame set".to_string()),
                    )
                } else if drift.drifted {
                    let then = if drift.steady.is_some() {
                        "its frames are turned back by that turn and it scores again; \
                         recalibrate it"
                    } else {
                        "left out until its turn holds still, it is back, or it is recalibrated"
                    };
                    let why = format!("{}: knocked? {then}", moved_by());
                    (HealthState::Drifted, Some(why))
                } else if drift.moved() {
                    let then = if drift.steady.is_some() {
                        "its frames are turned back by that turn and it scores"
                    } else {
                        "left out until its turn holds still"
                    };
                    let why = format!(
                        "{}, drifted if it stays so for {SUSTAIN_S} s: {then}",
                        moved_by()
                    );
                    (HealthState::Degraded, Some(why))
                } else if let Some(lens) = &self.lens_trouble[c] {
                    let mut why = format!("{lens} Left out of the detection scan");
                    if !rated_down.is_empty() {
                        why += &format!("; cues rated down: {}", rated_down.join(", "));
                    }
                    (HealthState::Degraded, Some(why))
                } else if !rated_down.is_empty() {
                    let why = format!("cues rated down: {}", rated_down.join(", "));
                    (HealthState::Degraded, Some(why))
                } else {
                    (HealthState::Ok, None)
                };
                CameraHealth {
                    state,
                    reason,
                    moved_px: moved.map(round1),
                    turn_deg: drift.shift.map(|s| {
                        s.rotation_rad
                            .to_array()
                            .map(|a| (a.to_degrees() * 100.0).round() / 100.0)
                    }),
                    steadied: drift.steady.is_some(),
                    residual_px: median.map(|m| round1(m.length())),
                    offset_px: median.map(|m| [round1(m.x), round1(m.y)]),
                    samples: drift.samples(),
                }
            })
            .collect()
    }
}

/// How a target's box centre moves in `camera`'s image per metre along world x, y and z,
/// pixels (`None` behind the camera).
fn jacobian(camera: &Camera, centre_m: DVec3) -> Option<[DVec2; 3]> {
    const STEP_M: f64 = 0.05;
    let at = camera.project(centre_m)?;
    let mut j = [DVec2::ZERO; 3];
    for (axis, column) in j.iter_mut().enumerate() {
        let mut moved = centre_m;
        moved[axis] += STEP_M;
        *column = (camera.project(moved)? - at) / STEP_M;
    }
    Some(j)
}

/// The shift of a target (metres, world x, y, z) that best explains the offsets other
/// cameras measured, each with its Jacobian: least squares with a prior that keeps the
/// shift to the tracker's usual error.
fn consensus_shift(seen: &[(f64, DVec3)]) -> DVec3 {
    /// The offsets' noise over the shift's prior spread, squared (3 px over 0.2 m).
    const PRIOR: f64 = 225.0;
    let mut a = DMat3::from_diagonal(DVec3::splat(PRIOR));
    let mut b = DVec3::ZERO;
    for &(offset, row) in seen {
        a += DMat3::from_cols(row * row.x, row * row.y, row * row.z);
        b += row * offset;
    }
    a.inverse() * b
}

fn round1(x: f64) -> f64 {
    (x * 10.0).round() / 10.0
}

/// A camera's focal length, pixels.
fn focal_px(rig: &crate::rig::Rig, c: usize) -> f64 {
    rig.cameras()[c].intrinsics().fx_px
}
