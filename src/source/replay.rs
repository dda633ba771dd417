//! A replay source: plays an offline input (a synth output, image folders or videos) at its
//! real frame rate, from its own timestamps, looping on request, so that the live parts
//! (`cuetrack serve`, the robot link, the GUI) run and are tested without cameras. When it
//! loops, frame indices and timestamps keep counting up, as a live source's would. After a
//! stall (the consumer paused, or fell behind by more than [`STALL_S`]) it carries on from
//! the next frame in real time instead of rushing to catch up. Unpaced, it plays as fast as
//! it is read (`cuetrack demo --headless`).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::{FrameSet, FrameSource, SourceError, open};
use crate::rig::Rig;

/// Behind schedule by more than this, the replay takes the delay as a pause.
pub const STALL_S: f64 = 0.5;

pub struct Replay {
    path: PathBuf,
    rig: Rig,
    inner: Box<dyn FrameSource>,
    looping: bool,
    paced: bool,
    /// Wall-clock start, and the sequence time it corresponds to.
    started: Option<Instant>,
    /// Added to the inner source's timestamps (one whole sequence per loop).
    offset_s: f64,
    last_s: f64,
    period_s: f64,
    emitted: u64,
    cameras: Vec<String>,
}

impl Replay {
    pub fn open(path: &Path, rig: &Rig, looping: bool) -> Result<Replay, SourceError> {
        let inner = open(path, rig)?;
        Ok(Replay {
            cameras: inner.cameras().to_vec(),
            path: path.to_owned(),
            rig: rig.clone(),
            inner,
            looping,
            paced: true,
            started: None,
            offset_s: 0.0,
            last_s: 0.0,
            period_s: 1.0 / super::DEFAULT_FPS,
            emitted: 0,
        })
    }

    /// Plays as fast as it is read, without waiting for each frame's time.
    pub fn unpaced(mut self) -> Replay {
        self.paced = false;
        self
    }
}

impl FrameSource for Replay {
    fn cameras(&self) -> &[String] {
        &self.cameras
    }

    fn next_set(&mut self) -> Result<Option<FrameSet>, SourceError> {
        let mut set = match self.inner.next_set()? {
            Some(set) => set,
            None if self.looping && self.emitted > 0 => {
                self.offset_s += self.last_s + self.period_s;
                self.inner = open(&self.path, &self.rig)?;
                match self.inner.next_set()? {
                    Some(set) => set,
                    None => return Ok(None),
                }
            }
            None => return Ok(None),
        };
        if set.timestamp_s > self.last_s {
            self.period_s = (set.timestamp_s - self.last_s).min(1.0);
        }
        self.last_s = set.timestamp_s;
        set.timestamp_s += self.offset_s;
        set.index = self.emitted;
        self.emitted += 1;
        if self.paced {
            let now = Instant::now();
            // A time too large for a duration (a forged file) is paced as a stall.
            let offset =
                Duration::try_from_secs_f64(set.timestamp_s.max(0.0)).unwrap_or(Duration::ZERO);
            let mut started = *self.started.get_or_insert(now);
            let due = started.checked_add(offset).unwrap_or(now);
            if now.duration_since(due).as_secs_f64() > STALL_S {
                started = now.checked_sub(offset).unwrap_or(now);
                self.started = Some(started);
            }
            if let Some(wait) = started
                .checked_add(offset)
                .and_then(|due| due.checked_duration_since(now))
            {
                std::thread::sleep(wait);
            }
        }
        Ok(Some(set))
    }

    fn len_hint(&self) -> Option<u64> {
        if self.looping {
            None
        } else {
            self.inner.len_hint()
        }
    }
}
