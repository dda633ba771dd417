//! Frame sets from camera feeds arriving one by one, by capture time.
//!
//! Feeds whose capture times lie within [`AssemblyParams::tolerance_s`] of each other form
//! one frame set. The oldest set being filled goes to the tracker once every camera has
//! either delivered into it, delivered a later frame (it skipped this one), or gone silent
//! for [`AssemblyParams::silent_s`] (its node is down: the camera is lost for that set).
//! So a replay split over nodes that loses no frame gives the same frame sets as one
//! process, however far one node runs ahead of another; a live node that drops a frame
//! holds nothing up. At the start every camera is waited for up to
//! [`AssemblyParams::startup_s`]. A feed older than the last set handed on is late and
//! dropped, and so is any feed beyond [`AssemblyParams::max_pending`] sets of backlog.

use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::track::{CameraFeed, FeedSet};

/// Why a camera is missing from a set when it delivered a later frame instead.
pub const SKIPPED: &str = "no frame at this capture time";

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AssemblyParams {
    /// Feeds within this many seconds of a set's capture time join it.
    pub tolerance_s: f64,
    /// A camera not heard from for this long is lost.
    pub silent_s: f64,
    /// How long the first set waits for cameras never heard from.
    pub startup_s: f64,
    /// The most sets held back waiting for a camera; past it the oldest goes on without it.
    pub max_pending: usize,
}

impl Default for AssemblyParams {
    fn default() -> Self {
        AssemblyParams {
            tolerance_s: 0.02,
            silent_s: 1.0,
            startup_s: 10.0,
            max_pending: 250,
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
}

pub struct Assembler {
    params: AssemblyParams,
    cameras: usize,
    started: Instant,
    /// Per camera: when it was last heard from, and the capture time of its latest feed.
    heard: Vec<Option<(Instant, f64)>>,
    pending: Vec<Pending>,
    last: Option<(u64, f64)>,
}

impl Assembler {
    pub fn new(cameras: usize, params: AssemblyParams, now: Instant) -> Assembler {
        Assembler {
            params,
            cameras,
            started: now,
            heard: vec![None; cameras],
            pending: Vec::new(),
            last: None,
        }
    }

    /// Takes camera `camera`'s feed (`camera` in rig order, `< cameras`).
    pub fn push(&mut self, camera: usize, feed: CameraFeed, now: Instant) -> Pushed {
        let t = feed.capture_s;
        if camera >= self.cameras {
            return Pushed::Late(format!("no camera {camera}"));
        }
        self.heard[camera] = Some((now, t));
        if let Some((_, last)) = self.last
            && t <= last + self.params.tolerance_s
        {
            return Pushed::Late(format!(
                "captured at {t:.3} s, not after the last frame set's {last:.3} s"
            ));
        }
        let tol = self.params.tolerance_s;
        let at = self
            .pending
            .iter()
            .position(|p| (p.capture_s - t).abs() <= tol);
        let set = match at {
            Some(i) => &mut self.pending[i],
            None => {
                let i = self.pending.partition_point(|p| p.capture_s < t);
                self.pending.insert(
                    i,
                    Pending {
                        capture_s: t,
                        frame: feed.frame,
                        feeds: vec![None; self.cameras],
                    },
                );
                &mut self.pending[i]
            }
        };
        if set.feeds[camera].is_some() {
            return Pushed::Late(format!(
                "a second frame within {:.0} ms of {:.3} s",
                tol * 1e3,
                set.capture_s
            ));
        }
        set.feeds[camera] = Some(Arc::new(feed));
        Pushed::Taken
    }

    /// Why camera `c` is not waited for in the oldest set (captured at `capture_s`), or
    /// `None` while it is.
    fn gone(&self, c: usize, capture_s: f64, now: Instant) -> Option<String> {
        let silent = Duration::from_secs_f64(self.params.silent_s);
        match self.heard[c] {
            None if now.duration_since(self.started)
                >= silent.max(Duration::from_secs_f64(self.params.startup_s)) =>
            {
                Some("its node has not been heard from".into())
            }
            None => None,
            Some((when, _)) if now.duration_since(when) >= silent => Some(format!(
                "its node has been silent for {:.1} s",
                now.duration_since(when).as_secs_f64()
            )),
            Some((_, latest)) if latest > capture_s + self.params.tolerance_s => {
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
        let mut missing = vec![None; self.cameras];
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
        let index = match self.last {
            Some((i, _)) => set.frame.max(i + 1),
            None => set.frame,
        };
        self.last = Some((index, set.capture_s));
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
}
