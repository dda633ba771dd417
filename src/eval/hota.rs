//! HOTA (Luiten et al., IJCV 2021), computed as TrackEval computes it.
//!
//! Similarity of a truth-track pair is `max(0, 1 - d / threshold)` with `d` the
//! ground-plane distance in metres, so a pair at the threshold or beyond never matches.
//! For each localisation level alpha in 0.05, 0.10, ..., 0.95 a frame's pairs are chosen
//! by a maximum-score assignment on `alignment(gt, track) * similarity`, where the
//! alignment is the whole-sequence Jaccard overlap of the two identities; pairs with
//! similarity >= alpha count as true positives. DetA, AssA and LocA are computed per
//! alpha and averaged over the 19 levels; HOTA is the average of sqrt(DetA * AssA).
//! The formulas, including the guards against empty denominators, follow
//! `trackeval/metrics/hota.py` (TrackEval 1.3.0); `tests/motmetrics_crosscheck.rs`
//! checks the numbers against that package.

use std::collections::HashMap;

use serde::Serialize;

use super::{TrackPoint, TrackTable, assignment::min_cost_assignment};

/// Number of localisation levels alpha: 0.05 to 0.95 in steps of 0.05.
pub const ALPHA_LEVELS: usize = 19;

/// TrackEval compares against `alpha - eps` with numpy's float epsilon.
const EPS: f64 = f64::EPSILON;

/// The localisation levels, computed as `numpy.arange(0.05, 0.99, 0.05)` computes them.
pub fn alphas() -> [f64; ALPHA_LEVELS] {
    let (start, step) = (0.05_f64, 0.05_f64);
    let delta = (start + step) - start;
    std::array::from_fn(|i| start + i as f64 * delta)
}

/// HOTA and its parts, each averaged over the localisation levels.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Hota {
    pub hota: f64,
    pub deta: f64,
    pub assa: f64,
    pub loca: f64,
    pub detre: f64,
    pub detpr: f64,
    pub assre: f64,
    pub asspr: f64,
}

#[derive(Clone, Copy, Default)]
struct Level {
    tp: f64,
    fn_: f64,
    fp: f64,
    loc_sum: f64,
    assa: f64,
    assre: f64,
    asspr: f64,
}

/// Similarity of every truth-track pair of one frame, as a dense row-major matrix.
fn similarity(truth: &[TrackPoint], tracks: &[TrackPoint], threshold_m: f64) -> Vec<f64> {
    let mut s = Vec::with_capacity(truth.len() * tracks.len());
    for g in truth {
        for t in tracks {
            let d = (g.position_m.truncate() - t.position_m.truncate()).length();
            s.push((1.0 - d / threshold_m).max(0.0));
        }
    }
    s
}

/// HOTA of `tracks` against `truth` over the given frames.
pub fn hota(truth: &TrackTable, tracks: &TrackTable, frames: &[u64], threshold_m: f64) -> Hota {
    let mut levels = [Level::default(); ALPHA_LEVELS];
    let gt_dets: usize = frames.iter().map(|f| rows(truth, f).len()).sum();
    let tr_dets: usize = frames.iter().map(|f| rows(tracks, f).len()).sum();
    if tr_dets == 0 || gt_dets == 0 {
        // TrackEval's early exits: everything is a miss (or a false positive), LocA is 1.
        for l in &mut levels {
            l.fn_ = gt_dets as f64;
            l.fp = tr_dets as f64;
        }
        return summarise(&levels, true);
    }
    let overlap = Overlap::new(truth, tracks, frames, threshold_m);
    let matches = match_frames(truth, tracks, frames, threshold_m, &overlap, &mut levels);
    associate(&mut levels, &matches, &overlap);
    summarise(&levels, false)
}

/// The rows of `frame` in `table` (none where it has no such frame).
fn rows<'a>(table: &'a TrackTable, frame: &u64) -> &'a [TrackPoint] {
    table.frames.get(frame).map_or(&[], Vec::as_slice)
}

/// Pass 1: per identity pair, the similarity-weighted Jaccard overlap over the sequence.
struct Overlap {
    potential: HashMap<(u64, u64), f64>,
    /// Detections per truth identity.
    gt_count: HashMap<u64, f64>,
    /// Detections per track identity.
    tr_count: HashMap<u64, f64>,
}

impl Overlap {
    /// Sums the overlaps over `frames`.
    fn new(truth: &TrackTable, tracks: &TrackTable, frames: &[u64], threshold_m: f64) -> Overlap {
        let mut potential: HashMap<(u64, u64), f64> = HashMap::new();
        let mut gt_count: HashMap<u64, f64> = HashMap::new();
        let mut tr_count: HashMap<u64, f64> = HashMap::new();
        for f in frames {
            let (g, t) = (rows(truth, f), rows(tracks, f));
            let sim = similarity(g, t, threshold_m);
            let col_sum: Vec<f64> = (0..t.len())
                .map(|j| (0..g.len()).map(|i| sim[i * t.len() + j]).sum())
                .collect();
            for (i, gp) in g.iter().enumerate() {
                let row = &sim[i * t.len()..(i + 1) * t.len()];
                let row_sum: f64 = row.iter().sum();
                for (j, tp) in t.iter().enumerate() {
                    let denom = col_sum[j] + row_sum - row[j];
                    if denom > EPS && row[j] > 0.0 {
                        *potential.entry((gp.id, tp.id)).or_default() += row[j] / denom;
                    }
                }
                *gt_count.entry(gp.id).or_default() += 1.0;
            }
            for tp in t {
                *tr_count.entry(tp.id).or_default() += 1.0;
            }
        }
        Overlap {
            potential,
            gt_count,
            tr_count,
        }
    }

    /// The whole-sequence alignment of truth identity `g` and track identity `t`.
    fn alignment(&self, g: u64, t: u64) -> f64 {
        self.potential.get(&(g, t)).map_or(0.0, |p| {
            p / (self.gt_count.get(&g).copied().unwrap_or(0.0)
                + self.tr_count.get(&t).copied().unwrap_or(0.0)
                - p)
        })
    }
}

/// Pass 2: per frame, the assignment that maximises alignment * similarity; adds each
/// level's detection counts to `levels` and returns, per identity pair, its matches at
/// each level.
fn match_frames(
    truth: &TrackTable,
    tracks: &TrackTable,
    frames: &[u64],
    threshold_m: f64,
    overlap: &Overlap,
    levels: &mut [Level; ALPHA_LEVELS],
) -> HashMap<(u64, u64), [f64; ALPHA_LEVELS]> {
    let alphas = alphas();
    let mut matches: HashMap<(u64, u64), [f64; ALPHA_LEVELS]> = HashMap::new();
    for f in frames {
        let (g, t) = (rows(truth, f), rows(tracks, f));
        if g.is_empty() || t.is_empty() {
            for l in levels.iter_mut() {
                l.fp += t.len() as f64;
                l.fn_ += g.len() as f64;
            }
            continue;
        }
        let sim = similarity(g, t, threshold_m);
        let costs: Vec<Vec<Option<f64>>> = g
            .iter()
            .enumerate()
            .map(|(i, gp)| {
                t.iter()
                    .enumerate()
                    .map(|(j, tp)| Some(-(overlap.alignment(gp.id, tp.id) * sim[i * t.len() + j])))
                    .collect()
            })
            .collect();
        let pairs = min_cost_assignment(&costs);
        for (a, l) in levels.iter_mut().enumerate() {
            let mut n = 0usize;
            for &(i, j) in &pairs {
                let s = sim[i * t.len() + j];
                if s >= alphas[a] - EPS {
                    n += 1;
                    l.loc_sum += s;
                    matches.entry((g[i].id, t[j].id)).or_default()[a] += 1.0;
                }
            }
            l.tp += n as f64;
            l.fn_ += (g.len() - n) as f64;
            l.fp += (t.len() - n) as f64;
        }
    }
    matches
}

/// Association: per matched identity pair, its Jaccard, recall and precision, weighted
/// by the number of its matches.
fn associate(
    levels: &mut [Level; ALPHA_LEVELS],
    matches: &HashMap<(u64, u64), [f64; ALPHA_LEVELS]>,
    overlap: &Overlap,
) {
    let mut pairs: Vec<(&(u64, u64), &[f64; ALPHA_LEVELS])> = matches.iter().collect();
    pairs.sort_unstable_by_key(|(k, _)| **k);
    for (a, l) in levels.iter_mut().enumerate() {
        let (mut assa, mut assre, mut asspr) = (0.0, 0.0, 0.0);
        for ((gid, tid), counts) in &pairs {
            let m = counts[a];
            let (gc, tc) = (overlap.gt_count[gid], overlap.tr_count[tid]);
            assa += m * (m / (gc + tc - m).max(1.0));
            assre += m * (m / gc.max(1.0));
            asspr += m * (m / tc.max(1.0));
        }
        l.assa = assa / l.tp.max(1.0);
        l.assre = assre / l.tp.max(1.0);
        l.asspr = asspr / l.tp.max(1.0);
    }
}

fn summarise(levels: &[Level; ALPHA_LEVELS], loca_is_one: bool) -> Hota {
    let mean = |f: &dyn Fn(&Level) -> f64| levels.iter().map(f).sum::<f64>() / levels.len() as f64;
    let deta = |l: &Level| l.tp / (l.tp + l.fn_ + l.fp).max(1.0);
    Hota {
        hota: mean(&|l| (deta(l) * l.assa).sqrt()),
        deta: mean(&deta),
        assa: mean(&|l| l.assa),
        loca: if loca_is_one {
            1.0
        } else {
            mean(&|l| l.loc_sum.max(1e-10) / l.tp.max(1e-10))
        },
        detre: mean(&|l| l.tp / (l.tp + l.fn_).max(1.0)),
        detpr: mean(&|l| l.tp / (l.tp + l.fp).max(1.0)),
        assre: mean(&|l| l.assre),
        asspr: mean(&|l| l.asspr),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    fn table(rows: &[(u64, u64, f64)]) -> TrackTable {
        let mut t = TrackTable::default();
        for &(frame, id, x) in rows {
            assert!(t.insert(
                frame,
                TrackPoint {
                    id,
                    position_m: DVec3::new(x, 0.0, 0.0)
                }
            ));
        }
        t
    }

    #[test]
    fn levels_match_numpy_arange() {
        let a = alphas();
        assert_eq!(a[0], 0.05);
        assert_eq!(a[2], 0.15000000000000002);
        assert!((a[18] - 0.95).abs() < 1e-12);
    }

    #[test]
    fn truth_against_itself_scores_one() {
        let gt = table(&[(0, 1, 0.0), (0, 2, 3.0), (1, 1, 0.1), (1, 2, 3.1)]);
        let h = hota(&gt, &gt, &[0, 1], 1.0);
        assert_eq!((h.hota, h.deta, h.assa, h.loca), (1.0, 1.0, 1.0, 1.0));
    }

    #[test]
    fn an_identity_swap_halves_association_not_detection() {
        let gt = table(&[(0, 1, 0.0), (0, 2, 5.0), (1, 1, 0.0), (1, 2, 5.0)]);
        let tr = table(&[(0, 10, 0.0), (0, 20, 5.0), (1, 20, 0.0), (1, 10, 5.0)]);
        let h = hota(&gt, &tr, &[0, 1], 1.0);
        assert_eq!(h.deta, 1.0);
        // Each of the 4 matched pairs has 1 match over a union of 2 + 2 - 1 = 3 entries.
        assert!((h.assa - 1.0 / 3.0).abs() < 1e-12, "{}", h.assa);
        assert!((h.hota - (1.0f64 / 3.0).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn localisation_error_lowers_deta_level_by_level() {
        // Off by 0.47 of the threshold: similarity 0.53 matches at alpha <= 0.50 only; the
        // 9 levels without a match count LocA as 1, as TrackEval does.
        let gt = table(&[(0, 1, 0.0)]);
        let tr = table(&[(0, 1, 0.47)]);
        let h = hota(&gt, &tr, &[0], 1.0);
        assert!((h.deta - 10.0 / 19.0).abs() < 1e-12, "{}", h.deta);
        assert!(
            (h.loca - (10.0 * 0.53 + 9.0) / 19.0).abs() < 1e-12,
            "{}",
            h.loca
        );
    }

    #[test]
    fn no_tracks_scores_zero() {
        let gt = table(&[(0, 1, 0.0)]);
        let h = hota(&gt, &TrackTable::default(), &[0], 1.0);
        assert_eq!((h.hota, h.deta, h.loca), (0.0, 0.0, 1.0));
    }
}
