//! What the GUI's buttons ask of the running tracker, shared between the HTTP threads
//! (which set it) and `serve`'s loop (which acts on it between frame sets).

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use serde::Serialize;

use super::retrain::BackgroundState;
use crate::background::Method;
use crate::sync::lock;

/// The most frame sets a background may be trained from at once (the median trainer keeps
/// at most 31 of them, spread over the run).
pub const MAX_TRAIN_FRAMES: usize = 1000;

/// A request to train the background from the next `frames` frame sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrainRequest {
    pub frames: usize,
    pub method: Method,
}

/// Where a background training stands.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum Training {
    Idle,
    Collecting { done: usize, total: usize },
    Fitting { total: usize },
    Done { frames: usize },
    Failed { message: String },
}

/// Why a training was not started.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TrainRefusal {
    #[error("frames {0}: must be 1 to {MAX_TRAIN_FRAMES}")]
    Frames(usize),
    #[error("a background training is already under way")]
    Busy,
}

/// Why a revert of the background was not started.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RevertRefusal {
    #[error(
        "no previous background is kept (nothing has been trained since the start or the last revert)"
    )]
    NothingKept,
    #[error("a background training is under way; revert once it has ended")]
    Training,
}

#[derive(Debug)]
pub struct Controls {
    running: AtomicBool,
    train_request: Mutex<Option<TrainRequest>>,
    training: Mutex<Training>,
    revert_request: AtomicBool,
    background: Mutex<Option<BackgroundState>>,
}

impl Default for Controls {
    fn default() -> Self {
        Controls {
            running: AtomicBool::new(true),
            train_request: Mutex::new(None),
            training: Mutex::new(Training::Idle),
            revert_request: AtomicBool::new(false),
            background: Mutex::new(None),
        }
    }
}

impl Controls {
    /// Whether the tracker takes frame sets (Stop pauses it; the link's watchdog then
    /// asserts the safety stop, as it must when nobody is watching the area).
    pub fn running(&self) -> bool {
        self.running.load(Ordering::Relaxed)
    }

    pub fn set_running(&self, running: bool) {
        self.running.store(running, Ordering::Relaxed);
    }

    /// Asks for a training; refused for a frame count out of range, or while one is under
    /// way.
    pub fn request_training(&self, request: TrainRequest) -> Result<(), TrainRefusal> {
        if request.frames == 0 || request.frames > MAX_TRAIN_FRAMES {
            return Err(TrainRefusal::Frames(request.frames));
        }
        let busy = matches!(
            *lock(&self.training),
            Training::Collecting { .. } | Training::Fitting { .. }
        );
        let mut pending = lock(&self.train_request);
        if busy || pending.is_some() {
            return Err(TrainRefusal::Busy);
        }
        *pending = Some(request);
        *lock(&self.training) = Training::Collecting {
            done: 0,
            total: request.frames,
        };
        Ok(())
    }

    /// The pending request, taken by the loop that acts on it.
    pub fn take_training_request(&self) -> Option<TrainRequest> {
        lock(&self.train_request).take()
    }

    pub fn training(&self) -> Training {
        lock(&self.training).clone()
    }

    pub fn set_training(&self, training: Training) {
        *lock(&self.training) = training;
    }

    /// Asks for the previous background back; refused when none is kept or while a
    /// training is under way (its result would replace the reverted model).
    pub fn request_revert(&self) -> Result<(), RevertRefusal> {
        let busy = matches!(
            *lock(&self.training),
            Training::Collecting { .. } | Training::Fitting { .. }
        );
        if busy || lock(&self.train_request).is_some() {
            return Err(RevertRefusal::Training);
        }
        if !lock(&self.background)
            .as_ref()
            .is_some_and(|b| b.can_revert)
        {
            return Err(RevertRefusal::NothingKept);
        }
        self.revert_request.store(true, Ordering::Relaxed);
        Ok(())
    }

    /// Whether a revert was asked for (and clears the request).
    pub fn take_revert_request(&self) -> bool {
        self.revert_request.swap(false, Ordering::Relaxed)
    }

    /// The background in use (`None` before `serve` has said).
    pub fn background(&self) -> Option<BackgroundState> {
        lock(&self.background).clone()
    }

    pub fn set_background(&self, state: BackgroundState) {
        *lock(&self.background) = Some(state);
    }
}
