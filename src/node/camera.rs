//! The camera side: a node captures its cameras, runs the per-camera half of a tracker
//! step on them and publishes one feed per camera and frame.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use zenoh::Wait;

use super::{NodeError, camera_key, check_chunk, open_session, unix_now_s, zenoh_error};
use crate::rig::Rig;
use crate::scene::ScenePaths;
use crate::source::{FrameSet, FrameSource, SourceError};

/// A paced frame due further ahead than this is warned of.
const FAR_AHEAD_S: f64 = 60.0;
/// How often a node waiting for a frame's time looks for a stop.
const STOP_POLL: Duration = Duration::from_millis(100);

/// Where a node's frames come from, and how fast they go out.
#[derive(Debug, Clone)]
pub struct NodeOptions {
    /// The rig the tracker runs (the node uses the calibration of its own cameras).
    pub rig: PathBuf,
    /// The node's cameras, by name (empty: every camera of the rig).
    pub cameras: Vec<String>,
    /// Live V4L2 devices of `cameras`, in the same order, instead of `input`.
    pub devices: Vec<String>,
    pub background: PathBuf,
    pub tracker: crate::track::TrackerConfig,
    pub input: PathBuf,
    pub connect: Vec<String>,
    pub site: String,
    /// Replay pacing: `None` as fast as the tracker takes the feeds; `Some(epoch)` frame
    /// `f` goes out at `epoch` (Unix seconds) plus its timestamp, as a live camera on a
    /// clock shared with the other nodes would capture it; a node started late (or
    /// restarted) skips the frames whose time has passed.
    pub epoch_unix_s: Option<f64>,
    /// Stop after this many frames (default: the input's end).
    pub frames: Option<u64>,
    /// The tracker's node key ([`super::key`]); without it the tracker refuses the node.
    pub key: Option<super::NodeKey>,
}

/// What a node did.
#[derive(Debug, Clone, Default)]
pub struct NodeSummary {
    pub frames: u64,
    pub skipped: u64,
    pub bytes: u64,
}
/// The rig of a node's cameras (in the rig's order), with the rig's tracking area.
pub fn node_rig(rig: &Rig, cameras: &[String]) -> Result<Rig, NodeError> {
    if cameras.is_empty() {
        return Ok(rig.clone());
    }
    for name in cameras {
        if rig.camera(name).is_none() {
            return Err(NodeError::NoCamera {
                name: name.clone(),
                names: rig.cameras().iter().map(|c| c.name().to_string()).collect(),
            });
        }
    }
    let picked = rig
        .cameras()
        .iter()
        .filter(|c| cameras.iter().any(|n| n == c.name()))
        .cloned()
        .collect();
    Ok(Rig::new(picked, rig.area().clone()))
}

/// Where each camera of `part` (a [`node_rig`] of `rig`) is in `rig`.
pub fn node_cameras(rig: &Rig, part: &Rig) -> Vec<usize> {
    part.cameras()
        .iter()
        .filter_map(|c| rig.cameras().iter().position(|r| r.name() == c.name()))
        .collect()
}

/// The frame set of the cameras at `at` (from [`node_cameras`]) of a whole rig's `set`.
pub fn part_of(set: &FrameSet, at: &[usize]) -> FrameSet {
    FrameSet::of_images(
        set.index,
        set.timestamp_s,
        at.iter()
            .map(|&c| set.images.get(c).cloned().flatten())
            .collect(),
        at.iter()
            .map(|&c| set.missing.get(c).cloned().flatten())
            .collect(),
    )
}

/// Runs a camera node until its input ends, `frames` are done or `stop` is raised.
pub fn run_node(options: &NodeOptions, stop: Arc<AtomicBool>) -> Result<NodeSummary, NodeError> {
    check_chunk("site", &options.site)?;
    let paths = ScenePaths {
        input: options.input.clone(),
        rig: options.rig.clone(),
        background: options.background.clone(),
    };
    let full = paths.load_rig()?;
    let rig = node_rig(&full, &options.cameras)?;
    for c in rig.cameras() {
        check_chunk("camera", c.name())?;
    }
    // The input and the background are the whole rig's (a replay of every camera); the
    // node keeps its own cameras' (so a replayed node decodes every camera's frames, a
    // live one opens only its devices).
    let background = paths.load_background(&full)?;
    let at = node_cameras(&full, &rig);
    let background = background.of_cameras(&at);
    let (mut source, at_source) = node_source(options, &paths, &full, &rig, &at)?;
    let mut tracker =
        crate::track::Tracker::new(rig.clone(), background, options.tracker.clone(), 0);
    let auth = match &options.key {
        Some(key) => super::Auth::Client(key),
        None => {
            tracing::warn!(
                "no node key (--node-key-file): a tracker with one, as every cuetrack serve has, refuses this node"
            );
            super::Auth::None
        }
    };
    let session = open_session(&[], &options.connect, auth)?;
    let publishers = rig
        .cameras()
        .iter()
        .map(|c| {
            session
                .declare_publisher(camera_key(&options.site, c.name()))
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .wait()
                .map_err(zenoh_error)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let hello = super::join::Hello {
        version: super::join::JOIN_VERSION,
        node: super::join::new_node_id(),
        cameras: rig.cameras().iter().map(|c| c.name().to_string()).collect(),
        rig: crate::rig::rig_to_toml(&full),
        front: super::join::front_settings(&options.tracker),
    };
    if !join(
        &session,
        &options.site,
        &hello,
        options.key.as_ref(),
        &stop,
        &options.connect,
    )? {
        return Ok(NodeSummary::default());
    }
    // Nothing goes out before the tracker listens: a replay would lose its first frames.
    if !wait_for_tracker(&publishers, &stop, &options.connect) {
        return Ok(NodeSummary::default());
    }
    let mut summary = NodeSummary::default();
    let live = !options.devices.is_empty();
    let mut wall_offset: Option<f64> = None;
    let mut warned_ahead = false;
    while !stop.load(Ordering::Relaxed) && options.frames.is_none_or(|n| summary.frames < n) {
        // A node started late (or restarted) joins at the frame due now.
        if let Some(epoch) = options.epoch_unix_s {
            summary.skipped += source.skip_until(unix_now_s() - epoch - 0.04);
        }
        let set = match source.next_set() {
            Ok(Some(set)) => set,
            Ok(None) => break,
            Err(e @ SourceError::TooFewCameras { .. }) => {
                tracing::warn!("{e}");
                continue;
            }
            Err(e) => return Err(e.into()),
        };
        if let Some(epoch) = options.epoch_unix_s {
            let due = epoch + set.timestamp_s;
            let ahead = due - unix_now_s();
            // More than a frame late: a live camera would not have this frame now.
            if ahead < -0.04 {
                summary.skipped += 1;
                continue;
            }
            if ahead > FAR_AHEAD_S && !warned_ahead {
                tracing::warn!(
                    "frame {} is due {ahead:.0} s from now (--epoch is ahead of this clock); \
                     the tracker counts these cameras lost until then",
                    set.index
                );
                warned_ahead = true;
            }
            // In slices, so that a stop is heard however far ahead the frame is.
            let due_at = Instant::now() + Duration::from_secs_f64(ahead.clamp(0.0, 1e9));
            while !stop.load(Ordering::Relaxed) && Instant::now() < due_at {
                std::thread::sleep(
                    due_at
                        .saturating_duration_since(Instant::now())
                        .min(STOP_POLL),
                );
            }
            if stop.load(Ordering::Relaxed) {
                break;
            }
        }
        let mut feeds = tracker.front(&part_of(&set, &at_source));
        // Live cameras' times count from the node's first capture: put them on the wall
        // clock, which the nodes share (NTP or PTP), so that the tracker can match them.
        if live {
            let offset = *wall_offset.get_or_insert_with(|| unix_now_s() - set.timestamp_s);
            for feed in feeds.iter_mut().flatten() {
                feed.capture_s += offset;
            }
        }
        for (feed, publisher) in feeds.iter().zip(&publishers) {
            let Some(feed) = feed else { continue };
            let bytes = feed.encode();
            summary.bytes += bytes.len() as u64;
            let mut sent = Vec::with_capacity(8 + super::join::NODE_ID_BYTES);
            sent.extend_from_slice(&unix_now_s().to_le_bytes());
            sent.extend_from_slice(hello.node.as_bytes());
            publisher
                .put(bytes)
                .attachment(sent)
                .wait()
                .map_err(zenoh_error)?;
        }
        summary.frames += 1;
    }
    // Give the last feeds time to leave before the session closes.
    std::thread::sleep(Duration::from_millis(200));
    session.close().wait().map_err(zenoh_error)?;
    Ok(summary)
}

/// The node's frame source, and where its cameras are in each frame set it yields: a
/// replay of the whole rig's input (image folders decode only this node's cameras), or a
/// live node's own cameras, in the order of its devices.
fn node_source(
    options: &NodeOptions,
    paths: &ScenePaths,
    full: &Rig,
    rig: &Rig,
    at: &[usize],
) -> Result<(Box<dyn FrameSource>, Vec<usize>), NodeError> {
    Ok(if options.devices.is_empty() {
        let mut source = paths.open_source(full)?;
        let names: Vec<String> = rig.cameras().iter().map(|c| c.name().into()).collect();
        // Image folders decode only this node's cameras; other sources decode them all.
        let at_source = if source.keep_only(&names) {
            (0..names.len()).collect()
        } else {
            at.to_vec()
        };
        (source, at_source)
    } else {
        let names: Vec<&str> = rig.cameras().iter().map(|c| c.name()).collect();
        let ordered: Vec<String> = names
            .iter()
            .map(|n| {
                options
                    .cameras
                    .iter()
                    .position(|c| c == n)
                    .and_then(|i| options.devices.get(i).cloned())
                    .unwrap_or_default()
            })
            .collect();
        let source = crate::source::open_cameras(&ordered, rig)?;
        (source, (0..names.len()).collect())
    })
}

/// Asks the tracker at `connect` to take `hello`, until it answers: `Ok(true)` once taken,
/// `Ok(false)` where `stop` was raised first, the tracker's reason where it refused, or
/// where it could not prove that it holds `key`.
fn join(
    session: &zenoh::Session,
    site: &str,
    hello: &super::join::Hello,
    key: Option<&super::NodeKey>,
    stop: &AtomicBool,
    connect: &[String],
) -> Result<bool, NodeError> {
    let payload = serde_json::to_vec(hello).map_err(zenoh_error)?;
    let mut waited = Instant::now();
    tracing::info!(
        "node {} of camera(s) {} joining the tracker at {}",
        hello.node,
        hello.cameras.join(", "),
        connect.join(", ")
    );
    while !stop.load(Ordering::Relaxed) {
        let replies = session
            .get(super::join::join_key(site))
            .payload(payload.clone())
            .timeout(Duration::from_secs(1))
            .wait()
            .map_err(zenoh_error)?;
        while let Ok(reply) = replies.recv() {
            let Ok(sample) = reply.result() else { continue };
            match serde_json::from_slice(&sample.payload().to_bytes()) {
                Ok(super::join::Welcome::Accepted { proof }) => {
                    if !key.is_some_and(|key| key.proves(&hello.node, &proof)) {
                        return Err(NodeError::Unproven(connect.join(", ")));
                    }
                    tracing::info!("the tracker took node {}", hello.node);
                    return Ok(true);
                }
                Ok(super::join::Welcome::Refused(why)) => return Err(NodeError::Refused(why)),
                Err(e) => tracing::warn!("the tracker's answer to the join: {e}"),
            }
        }
        if waited.elapsed() > Duration::from_secs(10) {
            tracing::info!(
                "still waiting for the tracker (one that is up refuses a node without its node key, or with another)"
            );
            waited = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    Ok(false)
}

/// Waits until the tracker at `connect` listens to every publisher; `false` where `stop`
/// was raised first.
fn wait_for_tracker(
    publishers: &[zenoh::pubsub::Publisher<'_>],
    stop: &AtomicBool,
    connect: &[String],
) -> bool {
    let mut waited = Instant::now();
    tracing::info!(
        "node of {} camera(s) waiting for the tracker at {}",
        publishers.len(),
        connect.join(", ")
    );
    while !publishers.iter().all(|p| {
        p.matching_status()
            .wait()
            .map(|m| m.matching())
            .unwrap_or(false)
    }) {
        if stop.load(Ordering::Relaxed) {
            return false;
        }
        if waited.elapsed() > Duration::from_secs(10) {
            tracing::info!("still waiting for the tracker");
            waited = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    true
}
