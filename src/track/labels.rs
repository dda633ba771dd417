//! Labels for the rating classifiers from a scene's ground truth. The paper tags scenes
//! by hand; here, over each window of [`RatingParams::every_frames`] frame sets and per
//! camera, every cue *alone* is asked to tell every visible person's true box from boxes
//! displaced from it ([`DISPLACEMENTS_M`], in eight directions). Its grade is the fraction of those comparisons in which the true box
//! scores higher (ties count half): 0.5 is chance, 1 never wrong. [`class_of`] quantises it
//! into the five classes. The features are the rater's at the window's first frame set,
//! the moment the rating that governs the window is taken.
//!
//! Each cue scores as the tracker scores it: colour by its likelihood (the histogram's
//! Bhattacharyya coefficient and the fill) against the model taken where the person was
//! first seen at least 70% uncovered in that camera; the cues beyond colour against their
//! references at the person's previous true position.

use std::collections::BTreeMap;

use glam::DVec3;

use super::Tracker;
use super::calibrate::{displaced, prepare_with_truth, take_models, truth_views};
use crate::cue::colour::{self, Appearance};
use crate::cue::score::{self, ViewJob};
use crate::cue::{CueName, Model, hypotheses};
use crate::eval::{ObjectTable, TrackTable};
use crate::occlusion::Solid;
use crate::rating::samples::Sample;
use crate::rating::{Class, Rater, RatingParams};
use crate::source::FrameSource;

/// How far the displaced boxes are moved (eight directions each): far enough that in
/// good light every cue tells them from the true box nearly always.
pub const DISPLACEMENTS_M: [f64; 2] = [0.25, 0.4];

/// The grades that separate the classes: below the first Very Bad, then Bad, OK, Good;
/// at or above the last Very Good.
pub const CLASS_EDGES: [f64; 4] = [0.6, 0.75, 0.85, 0.95];

/// A window needs this many comparisons in a camera (one person-frame gives 16) to be
/// labelled.
pub const MIN_COMPARISONS: u64 = 48;

/// The class of a grade.
pub fn class_of(grade: f64) -> Class {
    Class::ALL[CLASS_EDGES.iter().filter(|&&e| grade >= e).count()]
}

/// Runs the scene through the tracker's preparation stages (no tracking) and labels every
/// window of every camera for colour and the cues beyond colour in `tracker`.
pub fn label(
    tracker: &mut Tracker,
    source: &mut dyn FrameSource,
    truth: &TrackTable,
    objects: &ObjectTable,
    params: &RatingParams,
    frames: Option<u64>,
) -> Result<Vec<Sample>, crate::source::SourceError> {
    let mut labels = Labels::new(tracker, params);
    prepare_with_truth(
        tracker,
        source,
        truth,
        objects,
        frames,
        |tracker, set, people, solids| {
            labels.open_windows(tracker, set);
            labels.tally(tracker, people, solids);
            labels.previous = people.iter().map(|p| (p.id, p.position_m)).collect();
        },
    )?;
    Ok(labels.finish())
}

/// The labelling under way: the rater whose features the windows take, the people's
/// models, and per camera the open window and its tally.
struct Labels {
    names: Vec<CueName>,
    every_frames: u32,
    rater: Rater,
    colour_models: BTreeMap<(u64, usize), Appearance>,
    models: BTreeMap<(u64, usize, usize), Model>,
    /// Each person's true position in the frame set before.
    previous: BTreeMap<u64, DVec3>,
    /// Per camera: the open window's first frame set and features.
    open: Vec<Option<(u64, Vec<Vec<f32>>)>>,
    /// Per camera and cue: (wins x 2, comparisons).
    tally: Vec<Vec<(u64, u64)>>,
    out: Vec<Sample>,
}

impl Labels {
    fn new(tracker: &Tracker, params: &RatingParams) -> Labels {
        let cameras = tracker.rig.cameras().len();
        let mut names = vec![CueName::Colour];
        names.extend(tracker.cues.iter().map(|c| c.name()));
        let mut rater = Rater::new(
            params.clone(),
            names.clone(),
            vec![None; names.len()],
            cameras,
        );
        rater.set_backgrounds(&tracker.background);
        Labels {
            tally: vec![vec![(0u64, 0u64); names.len()]; cameras],
            names,
            every_frames: params.every_frames,
            rater,
            colour_models: BTreeMap::new(),
            models: BTreeMap::new(),
            previous: BTreeMap::new(),
            open: vec![None; cameras],
            out: Vec::new(),
        }
    }

    /// Rates the frame set; where a window is due, closes every camera's open one and
    /// opens the next with the rater's features.
    fn open_windows(&mut self, tracker: &Tracker, set: &crate::source::FrameSet) {
        let due = set.index.is_multiple_of(self.every_frames as u64);
        let rated = self.rater.observe(set.index, &set.images, &tracker.frames);
        if !due {
            return;
        }
        for c in 0..self.open.len() {
            if let Some(window) = self.open[c].take() {
                self.close(c, window);
            }
            self.tally[c].iter_mut().for_each(|t| *t = (0, 0));
        }
        for (c, features) in rated {
            self.open[c] = Some((set.index, features));
        }
    }

    /// A window's samples: per cue with enough comparisons, its grade and class.
    fn close(&mut self, c: usize, window: (u64, Vec<Vec<f32>>)) {
        for ((&cue, features), &(wins2, n)) in self.names.iter().zip(window.1).zip(&self.tally[c]) {
            if n < MIN_COMPARISONS {
                continue;
            }
            let grade = wins2 as f64 / (2 * n) as f64;
            self.out.push(Sample {
                cue,
                camera: c,
                frame: window.0,
                grade,
                comparisons: n,
                class: class_of(grade),
                features,
            });
        }
    }

    /// Every visible person's models where it has none yet, then every cue's comparisons
    /// of its true box with the displaced ones, in the cameras with an open window.
    fn tally(&mut self, tracker: &Tracker, people: &[crate::eval::TrackPoint], solids: &[Solid]) {
        let cameras = tracker.rig.cameras().len();
        let shape = tracker.config.shape;
        let (regions, visible) = truth_views(tracker, people, solids);
        for (i, person) in people.iter().enumerate() {
            for c in 0..cameras {
                let (Some(seg), Some(region), true) =
                    (&tracker.segmentations[c], &regions[i][c], visible[i][c])
                else {
                    continue;
                };
                if !self.colour_models.contains_key(&(person.id, c))
                    && let Some(m) = Appearance::from_region(seg, region)
                {
                    self.colour_models.insert((person.id, c), m);
                }
                take_models(tracker, person.id, c, region, seg, &mut self.models);
            }
            let Some(before) = self.previous.get(&person.id).copied() else {
                continue;
            };
            let positions = displaced(person.position_m, &DISPLACEMENTS_M);
            let reference_regions = tracker.delivered(&tracker.project(&shape, before));
            for c in 0..cameras {
                if self.open[c].is_none() || !visible[i][c] {
                    continue;
                }
                let Some(seg) = &tracker.segmentations[c] else {
                    continue;
                };
                if let Some(model) = self.colour_models.get(&(person.id, c)) {
                    let scores = colour_scores(tracker, c, seg, model, &positions);
                    add(&mut self.tally[c][0], &scores);
                }
                let (Some(_), Some(region)) = (&tracker.frames[c], &reference_regions[c]) else {
                    continue;
                };
                self.tally_cues(tracker, person.id, c, region, &positions);
            }
        }
    }

    /// The cues beyond colour's comparisons for one person in camera `c`, against their
    /// references at the person's previous true position (`region`).
    fn tally_cues(
        &mut self,
        tracker: &Tracker,
        id: u64,
        c: usize,
        region: &crate::occlusion::Region,
        positions: &[DVec3],
    ) {
        let cameras = tracker.rig.cameras().len();
        let references: Vec<Vec<_>> = (0..tracker.cues.len())
            .map(|q| {
                (0..cameras)
                    .map(|k| {
                        if k != c {
                            return None;
                        }
                        tracker.cue_reference(q, c, region, self.models.get(&(id, c, q)))
                    })
                    .collect()
            })
            .collect();
        let means = hypotheses::cue_means(
            tracker.rig.cameras(),
            &tracker.cues,
            &tracker.config.shape,
            positions,
            &references,
            None,
        );
        for (q, means) in means.iter().enumerate() {
            if let Some(means) = means {
                let scores: Vec<f64> = means.iter().map(|&m| m as f64).collect();
                add(&mut self.tally[c][q + 1], &scores);
            }
        }
    }

    /// Closes the windows still open and returns every sample.
    fn finish(mut self) -> Vec<Sample> {
        for c in 0..self.open.len() {
            if let Some(window) = self.open[c].take() {
                self.close(c, window);
            }
        }
        self.out
    }
}

/// The colour cue's likelihood of each position in camera `c` against `model`.
fn colour_scores(
    tracker: &Tracker,
    c: usize,
    seg: &crate::segment::Segmentation,
    model: &Appearance,
    positions: &[DVec3],
) -> Vec<f64> {
    let view = ViewJob {
        weight: 1.0,
        model,
        exclude: &[],
    };
    let config = &tracker.config;
    positions
        .iter()
        .map(|&p| {
            let s = score::view(&tracker.rig.cameras()[c], seg, &config.shape, p, &view);
            colour::likelihood(
                1.0 - s.bc(),
                1.0 - s.fill(),
                config.lambda,
                config.lambda_fill,
            ) as f64
        })
        .collect()
}

/// Adds the comparisons of the true box (`scores[0]`) with the displaced ones.
fn add(tally: &mut (u64, u64), scores: &[f64]) {
    let Some((&truth, displaced)) = scores.split_first() else {
        return;
    };
    for &d in displaced {
        tally.0 += if truth > d {
            2
        } else if truth == d {
            1
        } else {
            0
        };
        tally.1 += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grades_quantise_into_the_five_classes() {
        assert_eq!(class_of(0.5), Class::VeryBad);
        assert_eq!(class_of(0.6), Class::Bad);
        assert_eq!(class_of(0.8), Class::Ok);
        assert_eq!(class_of(0.9), Class::Good);
        assert_eq!(class_of(0.95), Class::VeryGood);
        assert_eq!(class_of(1.0), Class::VeryGood);
        let mut t = (0, 0);
        add(&mut t, &[0.5, 0.4, 0.5, 0.6]);
        assert_eq!(t, (3, 3), "one win, one tie, one loss");
    }
}
