//! CLEAR-MOT frame-by-frame matching (Bernardin & Stiefelhagen 2008), event for event as
//! py-motmetrics 1.4.0's `MOTAccumulator.update` produces them.

use std::collections::{BTreeMap, HashMap, HashSet};

use super::assignment::min_cost_assignment;
use super::tracks_csv::TrackPoint;

/// Ground-plane distances, one row per object and a column per hypothesis; `None` for
/// pairs farther apart than the threshold (given squared), which cannot be matched.
pub fn ground_distances<'a>(
    objects: impl IntoIterator<Item = &'a TrackPoint>,
    hypotheses: &[TrackPoint],
    threshold2_m2: f64,
) -> Vec<Vec<Option<f64>>> {
    objects
        .into_iter()
        .map(|o| {
            hypotheses
                .iter()
                .map(|h| {
                    let d2 = (o.position_m.truncate() - h.position_m.truncate()).length_squared();
                    (d2 <= threshold2_m2).then(|| d2.sqrt())
                })
                .collect()
        })
        .collect()
}

/// Counts gathered over a sequence; [`super::Metrics`] derives the ratios.
#[derive(Debug, Default)]
pub struct Accumulator {
    threshold2_m2: f64,
    /// Object -> the hypothesis it was last matched to (never cleared, as in motmetrics).
    matched_hyp: HashMap<u64, u64>,
    pub matches: u64,
    pub switches: u64,
    pub false_positives: u64,
    pub misses: u64,
    pub distance_sum_m: f64,
    /// Per object, in frame order: whether it was matched (true) or missed (false).
    pub object_history: BTreeMap<u64, Vec<bool>>,
    /// Frames in which each hypothesis appears.
    pub hypothesis_frames: BTreeMap<u64, u64>,
    /// Frames in which object and hypothesis were within the threshold (for IDF1).
    pub pair_frames: BTreeMap<(u64, u64), u64>,
}

impl Accumulator {
    pub fn new(threshold_m: f64) -> Self {
        Accumulator {
            threshold2_m2: threshold_m * threshold_m,
            ..Default::default()
        }
    }

    /// Adds one frame: `objects` (ground truth) and `hypotheses`, each sorted by id.
    pub fn update(&mut self, objects: &[TrackPoint], hypotheses: &[TrackPoint]) {
        let mut dist = ground_distances(objects, hypotheses, self.threshold2_m2);
        for (o, row) in objects.iter().zip(&dist) {
            for (h, d) in hypotheses.iter().zip(row) {
                if d.is_some() {
                    *self.pair_frames.entry((o.id, h.id)).or_default() += 1;
                }
            }
        }
        for h in hypotheses {
            *self.hypothesis_frames.entry(h.id).or_default() += 1;
        }

        let mut object_done = vec![false; objects.len()];
        let mut hyp_done = vec![false; hypotheses.len()];
        let mut matched_this_frame: HashSet<u64> = HashSet::new();
        if !objects.is_empty() && !hypotheses.is_empty() {
            // 1. Keep last correspondences that are still within the threshold.
            for (i, o) in objects.iter().enumerate() {
                let Some(&previous) = self.matched_hyp.get(&o.id) else {
                    continue;
                };
                let Some(j) = hypotheses
                    .iter()
                    .enumerate()
                    .position(|(j, h)| !hyp_done[j] && h.id == previous)
                else {
                    continue;
                };
                if let Some(d) = dist[i][j] {
                    object_done[i] = true;
                    hyp_done[j] = true;
                    self.record_match(o.id, d, &mut matched_this_frame);
                }
            }
            // 2. Assign the rest by minimum total distance.
            for (i, row) in dist.iter_mut().enumerate() {
                for (j, d) in row.iter_mut().enumerate() {
                    if object_done[i] || hyp_done[j] {
                        *d = None;
                    }
                }
            }
            for (i, j) in min_cost_assignment(&dist) {
                let (o, h) = (objects[i].id, hypotheses[j].id);
                let d = dist[i][j].unwrap_or_default();
                let is_switch = self.matched_hyp.get(&o).is_some_and(|&prev| prev != h);
                if is_switch {
                    self.switches += 1;
                    self.distance_sum_m += d;
                    matched_this_frame.insert(o);
                } else {
                    self.record_match(o, d, &mut matched_this_frame);
                }
                object_done[i] = true;
                hyp_done[j] = true;
                self.matched_hyp.insert(o, h);
            }
        }
        // 3. and 4. What is left is missed or false.
        self.misses += object_done.iter().filter(|d| !**d).count() as u64;
        self.false_positives += hyp_done.iter().filter(|d| !**d).count() as u64;
        for o in objects {
            self.object_history
                .entry(o.id)
                .or_default()
                .push(matched_this_frame.contains(&o.id));
        }
    }

    fn record_match(&mut self, object: u64, d: f64, matched: &mut HashSet<u64>) {
        self.matches += 1;
        self.distance_sum_m += d;
        matched.insert(object);
    }

    /// Ground-truth entries.
    pub fn objects(&self) -> u64 {
        self.object_history.values().map(|h| h.len() as u64).sum()
    }

    /// Hypothesis entries.
    pub fn predictions(&self) -> u64 {
        self.hypothesis_frames.values().sum()
    }

    /// Times a tracked object became missed between its first and last tracked frame.
    pub fn fragmentations(&self) -> u64 {
        let mut total = 0;
        for history in self.object_history.values() {
            let (Some(first), Some(last)) = (
                history.iter().position(|t| *t),
                history.iter().rposition(|t| *t),
            ) else {
                continue;
            };
            total += history[first..=last]
                .windows(2)
                .filter(|w| w[0] && !w[1])
                .count() as u64;
        }
        total
    }

    /// (mostly tracked, partly tracked, mostly lost): share of frames matched >= 0.8,
    /// in [0.2, 0.8), < 0.2.
    pub fn track_coverage(&self) -> (u64, u64, u64) {
        let (mut mt, mut pt, mut ml) = (0, 0, 0);
        for history in self.object_history.values() {
            let ratio = history.iter().filter(|t| **t).count() as f64 / history.len() as f64;
            if ratio >= 0.8 {
                mt += 1;
            } else if ratio >= 0.2 {
                pt += 1;
            } else {
                ml += 1;
            }
        }
        (mt, pt, ml)
    }
}
