//! The judge: CLEAR-MOT and identity metrics of tracks against ground truth.
//!
//! Both inputs are `frame,id,x,y,z` tables ([`TrackTable`]); matching uses the ground-plane
//! distance (x, y) in metres with a threshold (default 1 m, the usual choice for
//! multi-camera pedestrian tracking on the ground plane). The numbers agree with
//! py-motmetrics 1.4.0 given the same distances, and HOTA agrees with TrackEval 1.3.0
//! (`tests/motmetrics_crosscheck.rs`).

mod assignment;
mod clear_mot;
mod hota;
mod identity;
mod objects_csv;
mod tracks_csv;

use serde::Serialize;

pub use assignment::min_cost_assignment;
pub use clear_mot::Accumulator;
pub use hota::{ALPHA_LEVELS, Hota, alphas, hota};
pub use objects_csv::{OBJECT_COLUMNS, OBJECTS_FILE, ObjectTable};
pub use tracks_csv::{COLUMNS, TrackFormat, TrackPoint, TrackTable};

/// A pair further apart than this on the floor is never matched (metres).
pub const DEFAULT_THRESHOLD_M: f64 = 1.0;

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    File(#[from] crate::files::FileError),
    #[error("threshold must be a positive number of metres, got {0}")]
    Threshold(f64),
}

/// Every number `cuetrack eval` reports. Ratios with a zero denominator are `None`
/// (printed as `null` in JSON).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Metrics {
    pub mota: Option<f64>,
    pub motp_m: Option<f64>,
    pub idf1: Option<f64>,
    pub idp: Option<f64>,
    pub idr: Option<f64>,
    pub precision: Option<f64>,
    pub recall: Option<f64>,
    pub id_switches: u64,
    pub fragmentations: u64,
    pub false_positives: u64,
    pub misses: u64,
    /// Matches that are not identity switches (motmetrics' `num_matches`).
    pub matches: u64,
    /// Matches including switches (motmetrics' `num_detections`).
    pub detections: u64,
    /// Ground-truth entries.
    pub objects: u64,
    /// Track entries.
    pub predictions: u64,
    pub unique_objects: u64,
    pub mostly_tracked: u64,
    pub partly_tracked: u64,
    pub mostly_lost: u64,
    pub idtp: u64,
    pub idfp: u64,
    pub idfn: u64,
    pub frames: u64,
    pub threshold_m: f64,
    /// HOTA, DetA, AssA, LocA and their recall and precision parts (TrackEval's
    /// definitions), at the top level of the JSON.
    #[serde(flatten)]
    pub hota: Hota,
}

fn ratio(num: f64, den: f64) -> Option<f64> {
    (den != 0.0).then(|| num / den)
}

/// Every frame that `truth` or `tracks` names, ascending.
pub fn frames_of(truth: &TrackTable, tracks: &TrackTable) -> Vec<u64> {
    let mut frames: Vec<u64> = truth
        .frames
        .keys()
        .chain(tracks.frames.keys())
        .copied()
        .collect();
    frames.sort_unstable();
    frames.dedup();
    frames
}

/// Scores `tracks` against `truth`, frame by frame over every frame either names.
///
/// The truth's ignored rows (MOT flag 0) are honoured as MOTChallenge's devkit does: per
/// frame, the tracks are assigned to all true rows, scored and ignored alike (minimum
/// total ground-plane distance within the threshold, as the matching itself); a track
/// assigned to an ignored row is taken out, and so are the ignored rows. An ignored
/// person thus counts neither as a miss nor, where a track sits on them, as a false
/// positive. A tracks file's own flagged rows count as tracks.
pub fn evaluate(
    truth: &TrackTable,
    tracks: &TrackTable,
    threshold_m: f64,
) -> Result<Metrics, EvalError> {
    if !(threshold_m.is_finite() && threshold_m > 0.0) {
        return Err(EvalError::Threshold(threshold_m));
    }
    let (truth, tracks) = without_ignored(truth, tracks, threshold_m);
    let (truth, tracks) = (&truth, &tracks);
    let mut acc = Accumulator::new(threshold_m);
    let frames = frames_of(truth, tracks);
    for frame in &frames {
        let objects = truth.frames.get(frame).map_or(&[][..], Vec::as_slice);
        let hypotheses = tracks.frames.get(frame).map_or(&[][..], Vec::as_slice);
        acc.update(objects, hypotheses);
    }
    let objects = acc.objects();
    let predictions = acc.predictions();
    let detections = acc.matches + acc.switches;
    let idtp = identity::identity_true_positives(&acc.pair_frames);
    let (idfp, idfn) = (predictions - idtp, objects - idtp);
    let (mostly_tracked, partly_tracked, mostly_lost) = acc.track_coverage();
    Ok(Metrics {
        mota: ratio(
            objects as f64 - (acc.misses + acc.switches + acc.false_positives) as f64,
            objects as f64,
        ),
        motp_m: ratio(acc.distance_sum_m, detections as f64),
        idf1: ratio(2.0 * idtp as f64, (objects + predictions) as f64),
        idp: ratio(idtp as f64, (idtp + idfp) as f64),
        idr: ratio(idtp as f64, (idtp + idfn) as f64),
        precision: ratio(detections as f64, (detections + acc.false_positives) as f64),
        recall: ratio(detections as f64, objects as f64),
        id_switches: acc.switches,
        fragmentations: acc.fragmentations(),
        false_positives: acc.false_positives,
        misses: acc.misses,
        matches: acc.matches,
        detections,
        objects,
        predictions,
        unique_objects: acc.object_history.len() as u64,
        mostly_tracked,
        partly_tracked,
        mostly_lost,
        idtp,
        idfp,
        idfn,
        hota: hota::hota(truth, tracks, &frames, threshold_m),
        frames: frames.len() as u64,
        threshold_m,
    })
}

/// The truth without its ignored rows and the tracks without those that sit on them
/// (see [`evaluate`]); the tracks' own flagged rows join their frames.
fn without_ignored(
    truth: &TrackTable,
    tracks: &TrackTable,
    threshold_m: f64,
) -> (TrackTable, TrackTable) {
    let mut kept = TrackTable {
        frames: tracks.frames.clone(),
        ignored: Default::default(),
    };
    for (frame, rows) in &tracks.ignored {
        for p in rows {
            kept.insert(*frame, *p);
        }
    }
    let scored = TrackTable {
        frames: truth.frames.clone(),
        ignored: Default::default(),
    };
    let threshold2 = threshold_m * threshold_m;
    for (frame, ignored) in &truth.ignored {
        let Some(hypotheses) = kept.frames.get_mut(frame) else {
            continue;
        };
        let objects: Vec<&TrackPoint> = scored
            .frames
            .get(frame)
            .into_iter()
            .flatten()
            .chain(ignored)
            .collect();
        let costs = clear_mot::ground_distances(objects.iter().copied(), hypotheses, threshold2);
        let first_ignored = objects.len() - ignored.len();
        let mut drop: Vec<usize> = assignment::min_cost_assignment(&costs)
            .into_iter()
            .filter(|&(o, _)| o >= first_ignored)
            .map(|(_, h)| h)
            .collect();
        drop.sort_unstable();
        for h in drop.into_iter().rev() {
            hypotheses.remove(h);
        }
    }
    (scored, kept)
}

impl Metrics {
    /// A human-readable table.
    pub fn to_table(&self) -> String {
        let r = |v: Option<f64>| v.map_or("n/a".to_owned(), |v| format!("{:.4}", v));
        let mut s = String::new();
        s.push_str(&format!(
            "frames {}  ground-truth entries {}  track entries {}  threshold {} m\n",
            self.frames, self.objects, self.predictions, self.threshold_m
        ));
        s.push_str(&format!(
            "{:<16}{:>10}    {:<16}{:>10}\n",
            "MOTA",
            r(self.mota),
            "IDF1",
            r(self.idf1)
        ));
        s.push_str(&format!(
            "{:<16}{:>10}    {:<16}{:>10}\n",
            "MOTP (m)",
            r(self.motp_m),
            "IDP",
            r(self.idp)
        ));
        s.push_str(&format!(
            "{:<16}{:>10}    {:<16}{:>10}\n",
            "precision",
            r(self.precision),
            "IDR",
            r(self.idr)
        ));
        s.push_str(&format!(
            "{:<16}{:>10}    {:<16}{:>10}\n",
            "recall",
            r(self.recall),
            "ID switches",
            self.id_switches
        ));
        s.push_str(&format!(
            "{:<16}{:>10}    {:<16}{:>10}\n",
            "false positives", self.false_positives, "fragmentations", self.fragmentations
        ));
        s.push_str(&format!(
            "{:<16}{:>10}    {:<16}{:>10}\n",
            "misses", self.misses, "matches", self.matches
        ));
        s.push_str(&format!(
            "{:<16}{:>10.4}    {:<16}{:>10.4}\n",
            "HOTA", self.hota.hota, "LocA", self.hota.loca
        ));
        s.push_str(&format!(
            "{:<16}{:>10.4}    {:<16}{:>10.4}\n",
            "DetA", self.hota.deta, "AssA", self.hota.assa
        ));
        s.push_str(&format!(
            "{:<16}{:>10}    {:<16}{:>10}\n",
            "people",
            self.unique_objects,
            "MT / PT / ML",
            format!(
                "{}/{}/{}",
                self.mostly_tracked, self.partly_tracked, self.mostly_lost
            )
        ));
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    #[test]
    fn ignored_truth_is_neither_a_miss_nor_under_a_false_positive() {
        // Frame 1: person 1 scored at x = 0, person 2 ignored at x = 3. Track 7 sits on
        // 1, track 8 on 2, track 9 is far from both. Frame 2: 2 alone, no track.
        let text = "1,1,0,0,1,1,1,0,0,0\n1,2,0,0,1,1,0,3,0,0\n2,2,0,0,1,1,0,3,0,0\n";
        let truth = TrackTable::from_reader(text.as_bytes(), std::path::Path::new("gt")).unwrap();
        assert_eq!((truth.len(), truth.ignored.len()), (1, 2));
        let tracks = table(&[(0, 7, 0.1, 0.0), (0, 8, 3.2, 0.0), (0, 9, 10.0, 0.0)]);
        let m = evaluate(&truth, &tracks, 1.0).unwrap();
        assert_eq!((m.objects, m.misses, m.false_positives), (1, 0, 1));
        assert_eq!((m.matches, m.predictions), (1, 2));
        // A track between a scored and an ignored person goes to the scored one.
        let tracks = table(&[(0, 7, 1.4, 0.0)]);
        let m = evaluate(&truth, &tracks, 1.5).unwrap();
        assert_eq!((m.matches, m.false_positives, m.misses), (1, 0, 0));
        // Without the flag the same rows are scored: a miss in each frame and a false
        // positive beside.
        let plain = text.replace(",0,3,0,0", ",1,3,0,0");
        let truth = TrackTable::from_reader(plain.as_bytes(), std::path::Path::new("gt")).unwrap();
        let tracks = table(&[(0, 7, 0.1, 0.0), (0, 9, 10.0, 0.0)]);
        let m = evaluate(&truth, &tracks, 1.0).unwrap();
        assert_eq!((m.objects, m.misses, m.false_positives), (3, 2, 1));
    }

    fn table(rows: &[(u64, u64, f64, f64)]) -> TrackTable {
        let mut t = TrackTable::default();
        for &(frame, id, x, y) in rows {
            assert!(t.insert(
                frame,
                TrackPoint {
                    id,
                    position_m: DVec3::new(x, y, 0.0)
                }
            ));
        }
        t
    }

    #[test]
    fn truth_against_itself_is_perfect() {
        let gt = table(&[
            (0, 1, 0.0, 0.0),
            (0, 2, 0.5, 0.0),
            (1, 1, 0.1, 0.0),
            (1, 2, 0.6, 0.1),
            (2, 2, 0.7, 0.1),
        ]);
        let m = evaluate(&gt, &gt, 1.0).unwrap();
        assert_eq!(m.mota, Some(1.0));
        assert_eq!(m.idf1, Some(1.0));
        assert_eq!(m.motp_m, Some(0.0));
        assert_eq!(
            (m.id_switches, m.false_positives, m.misses, m.mostly_tracked),
            (0, 0, 0, 2)
        );
    }

    #[test]
    fn a_swap_is_one_switch_per_person_and_halves_idf1() {
        let gt = table(&[
            (0, 1, 0.0, 0.0),
            (0, 2, 5.0, 0.0),
            (1, 1, 0.0, 0.0),
            (1, 2, 5.0, 0.0),
        ]);
        let tr = table(&[
            (0, 10, 0.1, 0.0),
            (0, 20, 5.1, 0.0),
            (1, 20, 0.1, 0.0),
            (1, 10, 5.1, 0.0),
        ]);
        let m = evaluate(&gt, &tr, 1.0).unwrap();
        assert_eq!(m.id_switches, 2);
        assert_eq!(m.matches, 2);
        assert!((m.mota.unwrap() - 0.5).abs() < 1e-12);
        assert!((m.idf1.unwrap() - 0.5).abs() < 1e-12);
        assert!((m.motp_m.unwrap() - 0.1).abs() < 1e-12);
    }

    #[test]
    fn misses_false_positives_and_fragmentations() {
        // Person 1 tracked, lost for a frame, tracked again; one far-away false track.
        let gt = table(&[
            (0, 1, 0.0, 0.0),
            (1, 1, 0.0, 0.0),
            (2, 1, 0.0, 0.0),
            (3, 1, 0.0, 0.0),
        ]);
        let tr = table(&[
            (0, 7, 0.0, 0.2),
            (1, 8, 9.0, 9.0),
            (2, 7, 0.0, 0.2),
            (3, 7, 0.0, 0.2),
        ]);
        let m = evaluate(&gt, &tr, 1.0).unwrap();
        assert_eq!(
            (m.misses, m.false_positives, m.fragmentations, m.id_switches),
            (1, 1, 1, 0)
        );
        assert_eq!(m.mostly_tracked, 0);
        assert_eq!(m.partly_tracked, 1);
        assert!((m.mota.unwrap() - 0.5).abs() < 1e-12);
        assert_eq!(m.idtp, 3);
    }

    #[test]
    fn threshold_is_inclusive_and_validated() {
        let gt = table(&[(0, 1, 0.0, 0.0)]);
        let tr = table(&[(0, 1, 1.0, 0.0)]);
        assert_eq!(evaluate(&gt, &tr, 1.0).unwrap().matches, 1);
        assert_eq!(evaluate(&gt, &tr, 0.99).unwrap().matches, 0);
        assert!(evaluate(&gt, &tr, -1.0).is_err());
        assert!(evaluate(&gt, &tr, f64::NAN).is_err());
    }
}
