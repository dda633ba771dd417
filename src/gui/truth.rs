//! The ground truth of a replayed scene as the GUI shows it: where the people really are,
//! and the tracking metrics (CLEAR-MOT MOTA and IDF1, [`crate::eval`]) over the frame sets
//! of the current pass so far.
//!
//! A looping replay counts its frame sets up without end (see [`crate::source::Replay`]);
//! frame set `i` shows the scene's frame `i % frames_per_loop`. When the scene starts over,
//! its people jump back to where they started, the tracker loses them and registers them
//! again under new IDs, so the metrics are per pass: those of the pass under way, and those
//! of the last complete one.
//!
//! Units: metres in the world frame.

use serde::Serialize;

use crate::eval::{DEFAULT_THRESHOLD_M, Metrics, TrackPoint, TrackTable, evaluate};
use crate::track::Tracker;

/// Scoring a pass goes over all of its frame sets; beyond this many, the score is renewed
/// every `frames / RESCORE_FRAMES` frame sets instead of every one, so that its cost per
/// frame set stays bounded on a long input.
const RESCORE_FRAMES: u64 = 250;

/// The scene's truth and the running score of the current pass.
#[derive(Debug)]
pub struct LiveScore {
    truth: TrackTable,
    frames_per_loop: u64,
    /// The pass (0 for the first) the tables below belong to.
    pass: u64,
    truth_pass: TrackTable,
    tracks_pass: TrackTable,
    /// Frame sets in the pass so far, and the latest score of the pass.
    frames_in_pass: u64,
    score: PassScore,
    last_pass: Option<PassScore>,
}

/// MOTA and IDF1 of some frame sets; `None` where the ratio is undefined (no truth yet).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PassScore {
    pub mota: Option<f64>,
    pub idf1: Option<f64>,
    pub id_switches: u64,
    pub false_positives: u64,
    pub misses: u64,
    /// Frame sets scored.
    pub frames: u64,
}

impl PassScore {
    const NONE: PassScore = PassScore {
        mota: None,
        idf1: None,
        id_switches: 0,
        false_positives: 0,
        misses: 0,
        frames: 0,
    };
}

impl From<&Metrics> for PassScore {
    fn from(m: &Metrics) -> Self {
        PassScore {
            mota: m.mota,
            idf1: m.idf1,
            id_switches: m.id_switches,
            false_positives: m.false_positives,
            misses: m.misses,
            frames: m.frames,
        }
    }
}

/// One true person on the floor.
#[derive(Debug, Clone, Serialize)]
pub struct TruePerson {
    pub id: u64,
    pub position_m: [f64; 2],
}

/// What the GUI shows of the truth for one frame set.
#[derive(Debug, Clone, Serialize)]
pub struct TruthView {
    /// The scene's frame this frame set shows, in `0..frames_per_loop`.
    pub frame_in_loop: u64,
    pub frames_per_loop: u64,
    /// The pass through the scene, from 1.
    pub pass: u64,
    pub people: Vec<TruePerson>,
    /// The pass under way, up to this frame set.
    pub score: PassScore,
    /// The last complete pass.
    pub last_pass: Option<PassScore>,
    /// Truth and track farther apart than this on the floor are not matched.
    pub threshold_m: f64,
}

impl LiveScore {
    /// `truth` is the scene's ground truth (frames numbered from 0), `frames_per_loop` the
    /// scene's length in frame sets (at least 1).
    pub fn new(truth: TrackTable, frames_per_loop: u64) -> LiveScore {
        LiveScore {
            truth,
            frames_per_loop: frames_per_loop.max(1),
            pass: 0,
            truth_pass: TrackTable::default(),
            tracks_pass: TrackTable::default(),
            frames_in_pass: 0,
            score: PassScore::NONE,
            last_pass: None,
        }
    }

    /// Scores frame set `index` with the targets `tracker` reports for it.
    pub fn update(&mut self, index: u64, tracker: &Tracker) -> TruthView {
        let pass = index / self.frames_per_loop;
        let frame = index % self.frames_per_loop;
        if pass != self.pass {
            if !self.truth_pass.is_empty() || !self.tracks_pass.is_empty() {
                self.last_pass = Some(self.score());
            }
            self.truth_pass = TrackTable::default();
            self.tracks_pass = TrackTable::default();
            self.frames_in_pass = 0;
            self.pass = pass;
        }
        self.frames_in_pass += 1;
        let people: Vec<TrackPoint> = self.truth.frames.get(&frame).cloned().unwrap_or_default();
        for p in &people {
            self.truth_pass.insert(frame, *p);
        }
        // An empty row keeps a frame set without truth or tracks in the frame count.
        self.truth_pass.frames.entry(frame).or_default();
        for t in tracker.reported_targets() {
            self.tracks_pass.insert(
                frame,
                TrackPoint {
                    id: t.id,
                    position_m: t.position_m,
                },
            );
        }
        if (self.frames_in_pass - 1).is_multiple_of(self.frames_in_pass / RESCORE_FRAMES + 1) {
            self.score = self.score();
        }
        TruthView {
            frame_in_loop: frame,
            frames_per_loop: self.frames_per_loop,
            pass: pass + 1,
            people: people
                .iter()
                .map(|p| TruePerson {
                    id: p.id,
                    position_m: [p.position_m.x, p.position_m.y],
                })
                .collect(),
            score: self.score,
            last_pass: self.last_pass,
            threshold_m: DEFAULT_THRESHOLD_M,
        }
    }

    fn score(&self) -> PassScore {
        match evaluate(&self.truth_pass, &self.tracks_pass, DEFAULT_THRESHOLD_M) {
            Ok(m) => PassScore::from(&m),
            // The threshold is a positive constant: evaluate cannot refuse it.
            Err(_) => PassScore::NONE,
        }
    }
}
