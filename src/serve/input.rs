//! Where `serve`'s frame sets come from: a source handed in, camera nodes, live cameras or
//! the replay of an offline input; read on a thread of its own.

use std::sync::mpsc;
use std::time::Duration;

use super::{ServeConfig, ServeError};
use crate::node::{NodeSource, TargetsPublisher};
use crate::rig::Rig;
use crate::source::{FrameSource, Replay, SourceError};
use crate::track::{ImageInput, Input, InputSource};

/// The run's input: `given` where the caller has one, else the camera nodes of
/// `config.nodes`, the live cameras of `config.cameras`, or the replay of `config.input`.
/// With camera nodes, also the publisher of the tracked targets.
pub fn open(
    config: &ServeConfig,
    rig: &Rig,
    given: Option<Box<dyn FrameSource>>,
) -> Result<(Box<dyn InputSource>, Option<TargetsPublisher>), ServeError> {
    Ok(match (given, &config.nodes) {
        (Some(s), _) => (Box::new(ImageInput(s)), None),
        (None, Some(nodes)) => {
            let key = nodes.node_key().map_err(crate::node::NodeError::from)?;
            let (source, publisher) = NodeSource::open(
                rig,
                &config.tracker,
                &nodes.listen,
                &nodes.site,
                &key,
                nodes.params(),
            )?;
            (Box::new(source), Some(publisher))
        }
        (None, None) if !config.cameras.is_empty() => {
            let cameras = crate::source::open_cameras(&config.cameras, rig)?;
            (Box::new(ImageInput(cameras)), None)
        }
        (None, None) => {
            let replay = Replay::open(&config.input, rig, config.r#loop)?;
            let replay = if config.realtime {
                replay
            } else {
                replay.unpaced()
            };
            (Box::new(ImageInput(Box::new(replay))), None)
        }
    })
}

/// The length in frame sets of the offline input that `config` replays, where it says.
pub fn replay_length(config: &ServeConfig, rig: &Rig) -> Option<u64> {
    if config.nodes.is_some() || !config.cameras.is_empty() {
        return None;
    }
    crate::source::open(&config.input, rig)
        .ok()
        .and_then(|s| s.len_hint())
}

/// How often the loop looks at the stop flag while the source has nothing.
pub const FEED_POLL: Duration = Duration::from_millis(20);

/// The source read on a thread of its own, one frame set ahead, so that a source stuck in
/// a read (a stalled decoder, a camera that hangs) never keeps `serve` from stopping: the
/// loop waits for the next set with a timeout and looks at its stop flag in between. A
/// thread stuck for good is left behind when `serve` ends.
pub struct Feed {
    sets: mpsc::Receiver<Result<Option<Input>, SourceError>>,
}

pub enum Next {
    Set(Result<Option<Input>, SourceError>),
    /// Nothing within the wait.
    Waiting,
    /// The source has ended (or its thread is gone).
    Ended,
}

impl Feed {
    pub fn start(mut source: Box<dyn InputSource>) -> Feed {
        let (tx, sets) = mpsc::sync_channel(1);
        std::thread::Builder::new()
            .name("source".into())
            .spawn(move || {
                loop {
                    let next = source.next_input();
                    // Too few cameras passes; the end or any other error ends the feed.
                    let last = match &next {
                        Ok(Some(_)) | Err(SourceError::TooFewCameras { .. }) => false,
                        Ok(None) | Err(_) => true,
                    };
                    if tx.send(next).is_err() || last {
                        return;
                    }
                }
            })
            .ok();
        Feed { sets }
    }

    pub fn next(&self, wait: Duration) -> Next {
        match self.sets.recv_timeout(wait) {
            Ok(set) => Next::Set(set),
            Err(mpsc::RecvTimeoutError::Timeout) => Next::Waiting,
            Err(mpsc::RecvTimeoutError::Disconnected) => Next::Ended,
        }
    }
}
