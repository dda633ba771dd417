//! A replay source: plays an offline input (a synth output, image folders or videos) at its
//! real frame rate, from its own timestamps, looping on request, so that the live parts
//! (`cuetrack serve`, the robot link, the GUI) run and are tested without cameras. When it
//! loops, frame indices and timestamps keep counting up, as a live source's would.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::{FrameSet, FrameSource, SourceError, open};
use crate::rig::Rig;

pub struct Replay {
    path: PathBuf,
    rig: Rig,
    inner: Box<dyn FrameSource>,
    looping: bool,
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
            started: None,
            offset_s: 0.0,
            last_s: 0.0,
            period_s: 1.0 / super::DEFAULT_FPS,
            emitted: 0,
        })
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
        let started = *self.started.get_or_insert_with(Instant::now);
        let due = started + Duration::from_secs_f64(set.timestamp_s.max(0.0));
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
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
