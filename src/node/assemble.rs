//! Frame sets from camera feeds arriving one by one, by capture time.
//!
//! Feeds whose capture times lie within [`AssemblyParams::tolerance_s`] of each other form
//! one frame set. The oldest set being filled goes to the tracker once every camera has
//! either delivered into it, delivered a later frame (it skipped this one), or gone silent
//! for [`AssemblyParams::silent_s`] (its node is down: the camera is lost for that set).
//! So a replay split over nodes that loses no frame gives the same frame sets as one
//! process, however far one node runs ahead of another; a live node that drops a frame
//! holds nothing up. At the start every camera is waited for up to
//! [`AssemblyParams::startup_s`].
//!
//! A feed is refused, counted and never queued where it cannot belong to the sets being
//! made: older than the last set handed on, a second frame of its camera in one set, a
//! frame number not after its camera's last, a capture time more than
//! [`AssemblyParams::max_ahead_s`] ahead of the sets (or, before the first set, of the
//! other cameras), or past its camera's share of the backlog
//! ([`AssemblyParams::max_pending`] feeds, [`AssemblyParams::max_pending_bytes`] over
//! all cameras). Only a feed taken counts as hearing from its camera: a camera whose
//! feeds are all refused goes silent and is lost, with the refusal as the reason.

use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::track::{CameraFeed, FeedSet};

/// Why a camera is missing from a set when it delivered a later frame instead.
pub const SKIPPED: &str = "no frame at this capture time";

/// The largest step in frame number between two feeds of a camera.
pub const MAX_FRAME_STEP: u64 = 1_000_000;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AssemblyParams {
    /// Feeds within this many seconds of a set's capture time join it.
    pub tolerance_s: f64,
    /// A camera not heard from for this long is lost.
    pub silent_s: f64,
    /// How long the first set waits for cameras never heard from.
    pub startup_s: f64,
    /// The most feeds of one camera waiting in sets; more are refused. Past this many
    /// sets waiting, the oldest goes on without the cameras it waits for.
    pub max_pending: usize,
    /// The most bytes of feeds waiting in sets, shared equally among the cameras; a
    /// camera past its share has its feeds refused.
    pub max_pending_bytes: usize,
    /// A feed captured further than this ahead of the sets being made is refused: ahead
    /// of the last set handed on plus the time since, or, before the first set, of the
    /// median of the other cameras' latest feeds.
    pub max_ahead_s: f64,
}

impl Default for AssemblyParams {
    fn default() -> Self {
        AssemblyParams {
            tolerance_s: 0.02,
            silent_s: 1.0,
            startup_s: 10.0,
            max_pending: 250,
            max_pending_bytes: 256 << 20,
            max_ahead_s: 30.0,
        }
    }
}

struct Pending {
    capture_s: f64,
    frame: u64,
    feeds: Vec<Option<Arc<CameraFeed>>>,
}

/// What became of a feed pushed into the assembler.
#[derive(Debug, Clone, PartialEq)]
pub enum Pushed {
    Taken,
    /// Older than the last set handed on, or a second frame of the camera in one set.
    Late(String),
    /// Cannot belong to the sets being made (see the module's rules).
    Refused(String),
}

/// One camera as the assembler knows it.
#[derive(Debug, Clone, Default)]
struct CameraState {
    /// When its latest feed was taken, and that feed's capture time and frame.
    heard: Option<(Instant, f64, u64)>,
    /// Why its latest feed was turned away, if it was.
    refused: Option<String>,
    /// Its feeds waiting in sets, and their bytes.
    waiting: usize,
    waiting_bytes: usize,
}

pub struct Assembler {
    params: AssemblyParams,
    started: Instant,
    cameras: Vec<CameraState>,
    pending: Vec<Pending>,
    /// The last set handed on: its index and capture time, and when.
    last: Option<(u64, f64, Instant)>,
}

impl Assembler {
    pub fn new(cameras: usize, params: AssemblyParams, now: Instant) -> Assembler {
        Assembler {
            params,
            started: now,
            cameras: vec![CameraState::default(); cameras],
            pending: Vec::new(),
            last: None,
        }
    }

    /// Whether camera `camera` has room for a feed of `bytes` bytes in the backlog: the
    /// check that can be made before the feed is decoded.
    pub fn admits(&mut self, camera: usize, bytes: usize) -> Result<(), String> {
        let share = self.params.max_pending_bytes / self.cameras.len().max(1);
        let Some(state) = self.cameras.get_mut(camera) else {
            return Err(format!("no camera {camera}"));
        };
        let why = if state.waiting >= self.params.max_pending {
            format!("{} of its feeds wait already", state.waiting)
        } else if state.waiting_bytes + bytes > share {
            format!(
                "its feeds waiting would pass its {:.0} MB of the backlog",
                share as f64 / 1e6
            )
        } else {
            return Ok(());
        };
        state.refused = Some(why.clone());
        Err(why)
    }

    /// Whether a node that took camera `camera` at `since` is still there: its feeds
    /// have come within [`AssemblyParams::silent_s`], or, before its first, the start's
    /// grace ([`AssemblyParams::startup_s`], at least the silence) has not run out.
    pub fn live_since(&self, camera: usize, since: Instant, now: Instant) -> bool {
        let heard = self
            .cameras
            .get(camera)
            .and_then(|s| s.heard)
            .map(|(when, _, _)| when)
            .filter(|&when| when >= since);
        match heard {
            Some(when) => now.duration_since(when).as_secs_f64() < self.params.silent_s,
            None => {
                now.duration_since(since).as_secs_f64()
                    < self.params.silent_s.max(self.params.startup_s)
            }
        }
    }

    /// Takes camera `camera`'s feed (`camera` in rig order, `< cameras`).
    pub fn push(&mut self, camera: usize, feed: CameraFeed, now: Instant) -> Pushed {
        let bytes = feed.heap_bytes();
        if let Err(why) = self.admits(camera, bytes) {
            return Pushed::Refused(why);
        }
        if let Err(why) = self.check(camera, &feed, now) {
            self.cameras[camera].refused = Some(why.clone());
            return Pushed::Refused(why);
        }
        let t = feed.capture_s;
        if let Some((_, last, _)) = self.last
            && t <= last + self.params.tolerance_s
        {
            let why = format!("captured at {t:.3} s, not after the last frame set's {last:.3} s");
            self.cameras[camera].refused = Some(why.clone());
            return Pushed::Late(why);
        }
        let tol = self.params.tolerance_s;
        let at = self
            .pending
            .iter()
            .position(|p| (p.capture_s - t).abs() <= tol);
        if let Some(i) = at
            && self.pending[i].feeds[camera].is_some()
        {
            return Pushed::Late(format!(
                "a second frame within {:.0} ms of {:.3} s",
                tol * 1e3,
                self.pending[i].capture_s
            ));
        }
        let set = match at {
            Some(i) => &mut self.pending[i],
            None => {
                let i = self.pending.partition_point(|p| p.capture_s < t);
                self.pending.insert(
                    i,
                    Pending {
                        capture_s: t,
                        frame: feed.frame,
                        feeds: vec![None; self.cameras.len()],
                    },
                );
                &mut self.pending[i]
            }
        };
        let state = &mut self.cameras[camera];
        state.heard = Some((now, t, feed.frame));
        state.refused = None;
        state.waiting += 1;
        state.waiting_bytes += bytes;
        set.feeds[camera] = Some(Arc::new(feed));
        Pushed::Taken
    }

    /// The rules of capture time and frame number (see the module's).
    fn check(&self, camera: usize, feed: &CameraFeed, now: Instant) -> Result<(), String> {
        let t = feed.capture_s;
        if !t.is_finite() {
            return Err(format!("capture time {t}"));
        }
        // A camera back from silence (its node restarted) may start its count afresh.
        let silent = Duration::from_secs_f64(self.params.silent_s);
        if let Some((when, _, last)) = self.cameras[camera].heard
            && now.duration_since(when) < silent
            && (feed.frame <= last || feed.frame - last > MAX_FRAME_STEP)
        {
            return Err(format!("frame {} after its frame {last}", feed.frame));
        }
        let reference = match self.last {
            Some((_, capture_s, when)) => Some(capture_s + now.duration_since(when).as_secs_f64()),
            None => {
                let mut others: Vec<f64> = self
                    .cameras
                    .iter()
                    .enumerate()
                    .filter(|(c, _)| *c != camera)
                    .filter_map(|(_, s)| {
                        s.heard
                            .map(|(when, t, _)| t + now.duration_since(when).as_secs_f64())
                    })
                    .collect();
                others.sort_by(f64::total_cmp);
                // With fewer than two others, one camera's word against another's.
                (others.len() >= 2).then(|| others[others.len() / 2])
            }
        };
        if let Some(reference) = reference
            && t > reference + self.params.max_ahead_s
        {
            return Err(format!(
                "captured at {t:.3} s, {:.1} s ahead of the others",
                t - reference
            ));
        }
        Ok(())
    }

    /// Why camera `c` is not waited for in the oldest set (captured at `capture_s`), or
    /// `None` while it is.
    fn gone(&self, c: usize, capture_s: f64, now: Instant) -> Option<String> {
        let silent = Duration::from_secs_f64(self.params.silent_s);
        let state = &self.cameras[c];
        let refused = || match &state.refused {
            Some(why) => format!("; its feeds are refused ({why})"),
            None => String::new(),
        };
        match state.heard {
            None if now.duration_since(self.started)
                >= silent.max(Duration::from_secs_f64(self.params.startup_s)) =>
            {
                Some(format!("its node has not been heard from{}", refused()))
            }
            None => None,
            Some((when, _, _)) if now.duration_since(when) >= silent => Some(format!(
                "its node has been silent for {:.1} s{}",
                now.duration_since(when).as_secs_f64(),
                refused()
            )),
            Some((_, latest, _)) if latest > capture_s + self.params.tolerance_s => {
                Some(SKIPPED.into())
            }
            Some(_) => None,
        }
    }

    /// The oldest set, once it is complete (see the module's rule); `None` while it
    /// waits.
    pub fn pop(&mut self, now: Instant) -> Option<FeedSet> {
        let first = self.pending.first()?;
        let overflow = self.pending.len() > self.params.max_pending;
        let mut missing = vec![None; self.cameras.len()];
        for (c, why) in missing.iter_mut().enumerate() {
            if first.feeds[c].is_some() {
                continue;
            }
            match self.gone(c, first.capture_s, now) {
                Some(reason) => *why = Some(reason),
                None if overflow => *why = Some("too far behind the other cameras".into()),
                None => return None,
            }
        }
        let set = self.pending.remove(0);
        for (state, feed) in self.cameras.iter_mut().zip(&set.feeds) {
            if let Some(feed) = feed {
                state.waiting -= 1;
                state.waiting_bytes -= feed.heap_bytes();
            }
        }
        let index = match self.last {
            Some((i, _, _)) => set.frame.max(i.saturating_add(1)),
            None => set.frame,
        };
        self.last = Some((index, set.capture_s, now));
        Some(FeedSet {
            index,
            timestamp_s: set.capture_s,
            feeds: set.feeds,
            missing,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::track::FEED_VERSION;

    /// An assembler for `cameras` cameras that cameras 0 and 1 gave their frame 0 at `t0`.
    fn first_frames(cameras: usize, t0: Instant) -> Assembler {
        let mut a = Assembler::new(cameras, AssemblyParams::default(), t0);
        a.push(0, feed(0, 0), t0);
        a.push(1, feed(1, 0), t0);
        a
    }

    fn feed(camera: usize, frame: u64) -> CameraFeed {
        CameraFeed {
            version: FEED_VERSION,
            camera: format!("c{camera}"),
            frame,
            capture_s: frame as f64 * 0.04,
            light: [256; 3],
            width_px: 0,
            height_px: 0,
            labels: Vec::new(),
            shadow_px: Vec::new(),
            shadow_bins: Vec::new(),
            cues: Vec::new(),
            thumb_width_px: 0,
            thumb_height_px: 0,
            thumb_rgb: Vec::new(),
        }
    }

    #[test]
    fn a_node_running_ahead_holds_its_sets_until_the_other_delivers() {
        let t0 = Instant::now();
        let mut a = Assembler::new(2, AssemblyParams::default(), t0);
        for f in 0..5 {
            assert_eq!(a.push(0, feed(0, f), t0), Pushed::Taken);
        }
        assert!(a.pop(t0 + Duration::from_millis(500)).is_none());
        for f in 0..5 {
            a.push(1, feed(1, f), t0 + Duration::from_millis(600));
            let set = a.pop(t0 + Duration::from_millis(600)).expect("complete");
            assert_eq!(set.index, f);
            assert_eq!(set.available(), 2);
        }
        assert!(a.pop(t0 + Duration::from_millis(600)).is_none());
    }

    #[test]
    fn a_silent_node_loses_its_cameras_and_a_skipped_frame_holds_nothing_up() {
        let t0 = Instant::now();
        let mut a = first_frames(2, t0);
        assert_eq!(a.pop(t0).map(|s| s.available()), Some(2));
        // Camera 1 skips frame 1 and delivers frame 2: set 1 goes on without it.
        a.push(0, feed(0, 1), t0);
        a.push(1, feed(1, 2), t0);
        let set = a.pop(t0).expect("camera 1 moved on");
        assert_eq!((set.index, set.delivered()), (1, vec![true, false]));
        assert_eq!(
            set.missing[1].as_deref(),
            Some("no frame at this capture time")
        );
        // Camera 1 falls silent: after a second, sets go on with camera 0 alone.
        a.push(0, feed(0, 2), t0);
        assert_eq!(a.pop(t0).map(|s| s.available()), Some(2));
        a.push(0, feed(0, 3), t0 + Duration::from_millis(100));
        assert!(a.pop(t0 + Duration::from_millis(900)).is_none());
        let set = a.pop(t0 + Duration::from_millis(1100)).expect("silent");
        assert!(set.missing[1].as_deref().unwrap().contains("silent"));
        // Frames older than the last set are late.
        assert!(matches!(a.push(1, feed(1, 3), t0), Pushed::Late(_)));
    }

    #[test]
    fn at_the_start_every_camera_is_waited_for() {
        let t0 = Instant::now();
        let mut a = first_frames(3, t0);
        assert!(a.pop(t0 + Duration::from_secs(9)).is_none());
        let set = a.pop(t0 + Duration::from_secs(10)).expect("startup over");
        assert_eq!(set.delivered(), vec![true, true, false]);
    }

    #[test]
    fn a_forged_feed_far_ahead_cannot_take_over_the_sets() {
        let t0 = Instant::now();
        let mut a = Assembler::new(4, AssemblyParams::default(), t0);
        // Before any set: three cameras heard, a fourth claims a time far ahead.
        for c in 0..3 {
            assert_eq!(a.push(c, feed(c, 0), t0), Pushed::Taken);
        }
        let mut forged = feed(3, u64::MAX);
        forged.capture_s = 1e9;
        assert!(
            matches!(a.push(3, forged.clone(), t0), Pushed::Refused(why) if why.contains("ahead"))
        );
        a.push(3, feed(3, 0), t0);
        assert_eq!(a.pop(t0).map(|s| s.available()), Some(4));
        // Once sets flow, every camera's forgery is refused, and the honest feeds go on.
        for c in 0..4 {
            let mut forged = forged.clone();
            forged.camera = format!("c{c}");
            assert!(matches!(a.push(c, forged, t0), Pushed::Refused(_)));
        }
        for c in 0..4 {
            assert_eq!(a.push(c, feed(c, 1), t0), Pushed::Taken);
        }
        let set = a.pop(t0).expect("the honest set");
        assert_eq!((set.index, set.available()), (1, 4));
        // Not finite, or not after the camera's last frame: refused too.
        let mut nan = feed(0, 2);
        nan.capture_s = f64::NAN;
        assert!(matches!(a.push(0, nan, t0), Pushed::Refused(_)));
        assert!(
            matches!(a.push(0, feed(0, 1), t0), Pushed::Refused(why) if why.contains("frame 1 after"))
        );
    }

    #[test]
    fn a_camera_whose_feeds_are_all_refused_is_lost_and_says_why() {
        let t0 = Instant::now();
        let mut a = first_frames(3, t0);
        a.push(2, feed(2, 0), t0);
        assert!(a.pop(t0).is_some());
        // Camera 2's clock runs a million seconds ahead from now on.
        for f in 1..30 {
            let at = t0 + Duration::from_millis(40 * f);
            a.push(0, feed(0, f), at);
            a.push(1, feed(1, f), at);
            let mut ahead = feed(2, f);
            ahead.capture_s += 1e6;
            assert!(matches!(a.push(2, ahead, at), Pushed::Refused(_)));
        }
        let later = t0 + Duration::from_millis(1200);
        let set = a.pop(later).expect("camera 2 silent");
        let why = set.missing[2].as_deref().unwrap();
        assert!(why.contains("silent") && why.contains("ahead"), "{why}");
    }

    #[test]
    fn a_flooding_camera_is_held_to_its_share_of_the_backlog() {
        let t0 = Instant::now();
        let params = AssemblyParams {
            max_pending: 10,
            ..AssemblyParams::default()
        };
        let mut a = Assembler::new(2, params, t0);
        // Camera 0 runs ahead, far faster than camera 1 delivers.
        let taken = (0..1000)
            .filter(|&f| a.push(0, feed(0, f), t0) == Pushed::Taken)
            .count();
        assert_eq!(taken, 10);
        assert!(a.admits(0, 1).is_err());
        // Camera 1 still gets its feeds in, and the sets go on.
        assert_eq!(a.push(1, feed(1, 0), t0), Pushed::Taken);
        assert_eq!(a.pop(t0).map(|s| s.available()), Some(2));
        assert!(a.admits(0, 1).is_ok());
        let bytes = Assembler::new(
            2,
            AssemblyParams {
                max_pending_bytes: 100,
                ..params
            },
            t0,
        )
        .admits(0, 51);
        assert!(bytes.unwrap_err().contains("MB of the backlog"));
    }
}
