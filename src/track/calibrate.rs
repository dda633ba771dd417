//! Calibrating the cues on a scene with ground truth: how each cue scores the true box of
//! every person against boxes displaced from it, and the likelihood variance that fits.
//!
//! Every cue beyond colour turns its weighted mean score `g` into a likelihood
//! `exp(-(1 - g) / (2 lambda))`: an exponential model of the disagreement `d = 1 - g` at
//! the true hypothesis, whose maximum-likelihood `lambda` is `mean(d) / 2` over the true
//! hypotheses. This module measures that mean per cue (and, for comparison, the mean
//! disagreement of boxes displaced by [`DISPLACEMENTS_M`]) the way the tracker scores: in
//! the cameras where the person is visible (70% uncovered by the other people and by the
//! scene's solid objects, where the truth lists them), with the
//! reference at the person's previous true position and, for the cues that keep a model,
//! the model taken where the person was first seen at least 70% uncovered in that camera
//! (the tracker's registration asks more: no overlap with anyone beyond 30% either way).

use std::collections::BTreeMap;

use glam::{DVec2, DVec3};

use super::Tracker;
use crate::cue::{CueName, Model, SCORE_SCALE, hypotheses};
use crate::eval::{ObjectTable, TrackPoint, TrackTable};
use crate::occlusion::{self, MIN_UNCOVERED_FRACTION, Region, Solid};
use crate::source::{FrameSet, FrameSource};

/// How far the displaced boxes are moved (eight directions each).
pub const DISPLACEMENTS_M: [f64; 3] = [0.1, 0.2, 0.3];

/// One cue's figures over a scene.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CueCalibration {
    pub cue: CueName,
    /// Person-frames in which the cue judged the true box.
    pub samples: usize,
    /// Mean disagreement `1 - g` at the true box...
    pub true_disagreement: f64,
    /// ...and at boxes displaced by each of [`DISPLACEMENTS_M`].
    pub displaced_disagreement: Vec<f64>,
    /// The maximum-likelihood lambda: `true_disagreement / 2`.
    pub lambda: f64,
}

/// Runs the scene through the tracker's preparation stages (no tracking) and scores every
/// person's true and displaced boxes with every cue beyond colour in `tracker`.
pub fn calibrate(
    tracker: &mut Tracker,
    source: &mut dyn FrameSource,
    truth: &TrackTable,
    objects: &ObjectTable,
    frames: Option<u64>,
) -> Result<Vec<CueCalibration>, crate::source::SourceError> {
    let cues = tracker.cues.len();
    let cameras = tracker.rig.cameras().len();
    let mut models: BTreeMap<(u64, usize, usize), Model> = BTreeMap::new();
    let mut previous: BTreeMap<u64, DVec3> = BTreeMap::new();
    let mut sums: Sums = vec![(0.0, 0, vec![(0.0, 0); DISPLACEMENTS_M.len()]); cues];
    prepare_with_truth(
        tracker,
        source,
        truth,
        objects,
        frames,
        |tracker, _, people, solids| {
            let (regions, visible) = truth_views(tracker, people, solids);
            for (i, person) in people.iter().enumerate() {
                let before = previous.get(&person.id).copied();
                for c in 0..cameras {
                    let (Some(seg), Some(region), true) =
                        (&tracker.segmentations[c], &regions[i][c], visible[i][c])
                    else {
                        continue;
                    };
                    take_models(tracker, person.id, c, region, seg, &mut models);
                }
                let Some(before) = before else { continue };
                let means = displaced_means(tracker, &models, person, before, &visible[i]);
                let disagreement = |g: u32| 1.0 - g as f64 / SCORE_SCALE as f64;
                for (means, sums) in means.iter().zip(sums.iter_mut()) {
                    // `None`: the cue could judge this person in no camera.
                    let Some(means) = means else { continue };
                    sums.0 += disagreement(means[0]);
                    sums.1 += 1;
                    for (k, displaced) in means[1..].chunks(8).enumerate() {
                        for &g in displaced {
                            sums.2[k].0 += disagreement(g);
                            sums.2[k].1 += 1;
                        }
                    }
                }
            }
            previous = people.iter().map(|p| (p.id, p.position_m)).collect();
        },
    )?;
    Ok(summarise(tracker, sums))
}

/// Runs up to `frames` frame sets of `source` through the tracker's preparation stages
/// (no tracking), each then handed to `f` with the people `truth` has in it.
pub(super) fn prepare_with_truth(
    tracker: &mut Tracker,
    source: &mut dyn FrameSource,
    truth: &TrackTable,
    objects: &ObjectTable,
    frames: Option<u64>,
    mut f: impl FnMut(&mut Tracker, &FrameSet, &[TrackPoint], &[Solid]),
) -> Result<(), crate::source::SourceError> {
    let mut done = 0u64;
    while let Some(set) = source.next_set()? {
        if frames.is_some_and(|n| done >= n) {
            break;
        }
        done += 1;
        tracker.prepare(&set);
        let people = truth.frames.get(&set.index).cloned().unwrap_or_default();
        f(tracker, &set, &people, objects.at(set.index));
    }
    Ok(())
}

/// Per cue beyond colour, its weighted means at `person`'s true box and at the displaced
/// ones (`None` where it could judge in no camera), against references at the person's
/// previous true position `before`, in the cameras where it is `visible`.
fn displaced_means(
    tracker: &Tracker,
    models: &BTreeMap<(u64, usize, usize), Model>,
    person: &TrackPoint,
    before: DVec3,
    visible: &[bool],
) -> Vec<Option<Vec<u32>>> {
    let (shape, cameras) = (tracker.config.shape, tracker.rig.cameras().len());
    let reference_regions = tracker.delivered(&tracker.project(&shape, before));
    let references: Vec<Vec<_>> = (0..tracker.cues.len())
        .map(|q| {
            (0..cameras)
                .map(|c| {
                    let (Some(_), Some(region), true) =
                        (&tracker.frames[c], &reference_regions[c], visible[c])
                    else {
                        return None;
                    };
                    tracker.cue_reference(q, c, region, models.get(&(person.id, c, q)))
                })
                .collect()
        })
        .collect();
    let positions = displaced(person.position_m, &DISPLACEMENTS_M);
    hypotheses::cue_means(
        tracker.rig.cameras(),
        &tracker.cues,
        &shape,
        &positions,
        &references,
        None,
    )
}

/// Per cue, (sum of true disagreement, count), and per displacement the same.
type Sums = Vec<(f64, usize, Vec<(f64, usize)>)>;

/// Each cue's mean disagreements and the lambda that fits them.
fn summarise(tracker: &Tracker, sums: Sums) -> Vec<CueCalibration> {
    tracker
        .cues
        .iter()
        .zip(sums)
        .map(|(cue, (sum, n, displaced))| {
            let mean = |s: f64, n: usize| if n > 0 { s / n as f64 } else { f64::NAN };
            let true_disagreement = mean(sum, n);
            CueCalibration {
                cue: cue.name(),
                samples: n,
                true_disagreement,
                displaced_disagreement: displaced.iter().map(|&(s, n)| mean(s, n)).collect(),
                lambda: true_disagreement / 2.0,
            }
        })
        .collect()
}

/// Every person's region per camera now (where the camera delivered a frame), and whether
/// it is visible there: at least 70% uncovered by the others and by the scene's `solids`.
pub(super) fn truth_views(
    tracker: &Tracker,
    people: &[crate::eval::TrackPoint],
    solids: &[Solid],
) -> (Vec<Vec<Option<Region>>>, Vec<Vec<bool>>) {
    let shape = tracker.config.shape;
    let cameras = tracker.rig.cameras().len();
    let regions: Vec<Vec<Option<Region>>> = people
        .iter()
        .map(|p| tracker.delivered(&tracker.project(&shape, p.position_m)))
        .collect();
    let mut visible = vec![vec![false; cameras]; people.len()];
    for c in 0..cameras {
        let in_camera: Vec<Option<Region>> = regions.iter().map(|r| r[c]).collect();
        let fractions = if solids.is_empty() {
            occlusion::uncovered_fractions(&in_camera)
        } else {
            let bases: Vec<DVec3> = people.iter().map(|p| p.position_m).collect();
            let camera = &tracker.rig.cameras()[c];
            occlusion::uncovered_fractions_with_solids(camera, &in_camera, &bases, solids)
        };
        for (i, f) in fractions.into_iter().enumerate() {
            visible[i][c] = f >= MIN_UNCOVERED_FRACTION;
        }
    }
    (regions, visible)
}

/// Takes the models of the cues beyond colour that need one and have none yet for
/// `person` in camera `c`, from its region there (`models[(person, camera, cue)]`).
pub(super) fn take_models(
    tracker: &Tracker,
    person: u64,
    c: usize,
    region: &Region,
    seg: &crate::segment::Segmentation,
    models: &mut BTreeMap<(u64, usize, usize), Model>,
) {
    for (q, cue) in tracker.cues.iter().enumerate() {
        if cue.needs_model()
            && !models.contains_key(&(person, c, q))
            && let Some(m) = cue.model(c, region, seg)
        {
            models.insert((person, c, q), m);
        }
    }
}

/// The true position first, then eight directions (every 45 degrees) per distance.
pub(super) fn displaced(position_m: DVec3, distances_m: &[f64]) -> Vec<DVec3> {
    let mut positions = vec![position_m];
    for &d in distances_m {
        for j in 0..8 {
            let a = j as f64 * std::f64::consts::FRAC_PI_4;
            positions.push(position_m + (DVec2::from_angle(a) * d).extend(0.0));
        }
    }
    positions
}
