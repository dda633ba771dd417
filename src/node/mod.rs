//! Camera nodes: the per-camera half of the pipeline on other machines, over Zenoh.
//!
//! A node (`cuetrack node`) captures its cameras, runs the per-camera half of a tracker
//! step on them ([`crate::track::Tracker::front`]: light, segmentation, the cues' feature
//! images, the rating's thumb) and publishes one [`CameraFeed`] per camera and frame on
//! [`camera_key`]. The tracker (`cuetrack serve --nodes`) subscribes to every camera of
//! its rig, assembles frame sets by capture time ([`assemble`]) and steps on them; it
//! publishes the tracked targets on [`targets_key`] as JSON, the snapshot the robot link
//! serves. Key expressions:
//!
//! - `cuetrack/<site>/cameras/<camera>`: a camera's feeds (postcard + LZ4, see [`crate::track::feed`]);
//! - `cuetrack/<site>/targets`: the targets of every frame set, as the robot link's
//!   `targets` reply (JSON, safety state included).
//!
//! Zenoh runs in peer mode over TCP with multicast scouting off: the tracker listens on its
//! endpoint and the nodes connect to it. Feeds are published reliably and with
//! congestion control `Block`: a slow tracker slows its nodes rather than losing frames.

pub mod assemble;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use zenoh::Wait;

pub use crate::track::feed::{CameraFeed, FEED_VERSION, FeedError};
pub use assemble::{Assembler, AssemblyParams, Pushed};

use crate::rig::Rig;
use crate::source::{FrameSet, SourceError};
use crate::track::{Input, InputSource};

/// The site a key expression names when none is given.
pub const DEFAULT_SITE: &str = "default";

#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("{0}")]
    Setup(String),
}

fn zenoh_error(e: impl std::fmt::Display) -> NodeError {
    NodeError::Zenoh(e.to_string())
}

/// Site and camera names become chunks of key expressions: no `/`, `*`, `$`, `?` or `#`.
pub fn check_chunk(what: &str, name: &str) -> Result<(), NodeError> {
    if name.is_empty() || name.contains(['/', '*', '$', '?', '#']) {
        return Err(NodeError::Setup(format!(
            "{what} \"{name}\" cannot be part of a key expression (empty, or has / * $ ? #)"
        )));
    }
    Ok(())
}

pub fn camera_key(site: &str, camera: &str) -> String {
    format!("cuetrack/{site}/cameras/{camera}")
}

pub fn targets_key(site: &str) -> String {
    format!("cuetrack/{site}/targets")
}

/// A Zenoh session in peer mode without multicast scouting, listening on `listen` and
/// connecting to `connect` (endpoints such as `tcp/127.0.0.1:7447`).
pub fn open_session(listen: &[String], connect: &[String]) -> Result<zenoh::Session, NodeError> {
    let mut config = zenoh::Config::default();
    let json = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    let settings = [
        ("mode", "\"peer\"".to_string()),
        ("scouting/multicast/enabled", "false".to_string()),
        ("listen/endpoints", json(listen)),
        ("connect/endpoints", json(connect)),
    ];
    for (key, value) in settings {
        config
            .insert_json5(key, &value)
            .map_err(|e| NodeError::Setup(format!("zenoh config {key} = {value}: {e}")))?;
    }
    zenoh::open(config).wait().map_err(zenoh_error)
}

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
}

/// What a node did.
#[derive(Debug, Clone, Default)]
pub struct NodeSummary {
    pub frames: u64,
    pub skipped: u64,
    pub bytes: u64,
}

fn unix_now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// The rig of a node's cameras (in the rig's order), with the rig's tracking area.
pub fn node_rig(rig: &Rig, cameras: &[String]) -> Result<Rig, NodeError> {
    if cameras.is_empty() {
        return Ok(rig.clone());
    }
    for name in cameras {
        if rig.camera(name).is_none() {
            let names: Vec<&str> = rig.cameras().iter().map(|c| c.name()).collect();
            return Err(NodeError::Setup(format!(
                "the rig has no camera \"{name}\" (it has {})",
                names.join(", ")
            )));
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
    let full = Rig::load(&options.rig).map_err(|e| NodeError::Setup(e.to_string()))?;
    let rig = node_rig(&full, &options.cameras)?;
    for c in rig.cameras() {
        check_chunk("camera", c.name())?;
    }
    // The input and the background are the whole rig's (a replay of every camera); the
    // node keeps its own cameras' (so a replayed node decodes every camera's frames, a
    // live one opens only its devices).
    let background =
        crate::background::BackgroundModel::open(&options.background, &full).map_err(|e| {
            NodeError::Setup(format!("background {}: {e}", options.background.display()))
        })?;
    let at = node_cameras(&full, &rig);
    let background = background.of_cameras(&at);
    // A live node's source is its own cameras', in the order of its devices.
    let (mut source, at_source) = if options.devices.is_empty() {
        let mut source = crate::source::open(&options.input, &full)
            .map_err(|e| NodeError::Setup(format!("input: {e}")))?;
        let names: Vec<String> = rig.cameras().iter().map(|c| c.name().into()).collect();
        // Image folders decode only this node's cameras; other sources decode them all.
        let at_source = if source.keep_only(&names) {
            (0..names.len()).collect()
        } else {
            at.clone()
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
        let source = crate::source::open_cameras(&ordered, &rig)
            .map_err(|e| NodeError::Setup(e.to_string()))?;
        (source, (0..names.len()).collect())
    };
    let mut tracker =
        crate::track::Tracker::new(rig.clone(), background, options.tracker.clone(), 0);
    let session = open_session(&[], &options.connect)?;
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
    // Nothing goes out before the tracker listens: a replay would lose its first frames.
    let mut waited = Instant::now();
    tracing::info!(
        "node of {} camera(s) waiting for the tracker at {}",
        rig.cameras().len(),
        options.connect.join(", ")
    );
    while !publishers.iter().all(|p| {
        p.matching_status()
            .wait()
            .map(|m| m.matching())
            .unwrap_or(false)
    }) {
        if stop.load(Ordering::Relaxed) {
            return Ok(NodeSummary::default());
        }
        if waited.elapsed() > Duration::from_secs(10) {
            tracing::info!("still waiting for the tracker");
            waited = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut summary = NodeSummary::default();
    let live = !options.devices.is_empty();
    let mut wall_offset: Option<f64> = None;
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
            Err(e) => return Err(NodeError::Setup(e.to_string())),
        };
        if let Some(epoch) = options.epoch_unix_s {
            let due = epoch + set.timestamp_s;
            let ahead = due - unix_now_s();
            // More than a frame late: a live camera would not have this frame now.
            if ahead < -0.04 {
                summary.skipped += 1;
                continue;
            }
            if ahead > 0.0 {
                std::thread::sleep(Duration::from_secs_f64(ahead));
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
            let mut sent = Vec::with_capacity(8);
            sent.extend_from_slice(&unix_now_s().to_le_bytes());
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

/// Per camera, what arrived from its node since the last report.
#[derive(Debug, Clone, Default)]
struct Traffic {
    feeds: u64,
    bytes: u64,
    late: u64,
    bad: u64,
    /// Frame sets the camera missed while it delivered later frames.
    skipped: u64,
    latency_s: Vec<f64>,
}

/// The tracker's side: frame sets assembled from the nodes' feeds, as a frame source.
pub struct NodeSource {
    cameras: Vec<String>,
    sizes: Vec<(u32, u32)>,
    subscriber:
        zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    assembler: Assembler,
    prefix: String,
    traffic: Vec<Traffic>,
    reported: Instant,
    lost: Vec<bool>,
    /// The session lives as long as its subscriber (dropping it closes both).
    _session: zenoh::Session,
}

/// Publishes the tracked targets on [`targets_key`].
pub struct TargetsPublisher {
    publisher: zenoh::pubsub::Publisher<'static>,
    _session: zenoh::Session,
}

impl TargetsPublisher {
    /// Publishes a `targets` reply of the robot link (docs/PROTOCOL.md) as JSON.
    pub fn publish(&self, reply: &crate::link::protocol::Reply) {
        let Ok(json) = serde_json::to_vec(reply) else {
            return;
        };
        if let Err(e) = self.publisher.put(json).wait() {
            tracing::warn!("publishing the targets: {e}");
        }
    }
}

/// How long the tracker waits for a feed before it looks again whether a camera has gone
/// silent (so silence is noticed within this of `silent_ms`).
const POLL: Duration = Duration::from_millis(20);

/// How often the tracker logs each node camera's traffic.
const REPORT_EVERY: Duration = Duration::from_secs(5);

impl NodeSource {
    /// Listens on `listen` for the nodes of `rig`'s cameras at `site`.
    pub fn open(
        rig: &Rig,
        listen: &str,
        site: &str,
        params: AssemblyParams,
    ) -> Result<(NodeSource, TargetsPublisher), NodeError> {
        check_chunk("site", site)?;
        for c in rig.cameras() {
            check_chunk("camera", c.name())?;
        }
        let session = open_session(&[listen.to_string()], &[])?;
        let prefix = format!("cuetrack/{site}/cameras/");
        let subscriber = session
            .declare_subscriber(format!("{prefix}*"))
            .wait()
            .map_err(zenoh_error)?;
        let publisher = session
            .declare_publisher(targets_key(site))
            .wait()
            .map_err(zenoh_error)?;
        let n = rig.cameras().len();
        tracing::info!("waiting for camera nodes on {listen} (site \"{site}\")");
        Ok((
            NodeSource {
                cameras: rig.cameras().iter().map(|c| c.name().to_string()).collect(),
                sizes: rig
                    .cameras()
                    .iter()
                    .map(|c| (c.width_px(), c.height_px()))
                    .collect(),
                subscriber,
                assembler: Assembler::new(n, params, Instant::now()),
                prefix,
                traffic: vec![Traffic::default(); n],
                reported: Instant::now(),
                lost: vec![false; n],
                _session: session.clone(),
            },
            TargetsPublisher {
                publisher,
                _session: session,
            },
        ))
    }

    /// Takes one sample: decoded, checked against its camera and handed to the assembler.
    fn take(&mut self, sample: zenoh::sample::Sample) {
        let now = Instant::now();
        let key = sample.key_expr().as_str();
        let Some(name) = key.strip_prefix(&self.prefix) else {
            return;
        };
        let Some(c) = self.cameras.iter().position(|n| n == name) else {
            tracing::warn!("a feed for camera \"{name}\", which the rig does not have: ignored");
            return;
        };
        let payload = sample.payload().to_bytes();
        let traffic = &mut self.traffic[c];
        traffic.bytes += payload.len() as u64;
        if let Some(sent) = sample
            .attachment()
            .and_then(|a| <[u8; 8]>::try_from(&a.to_bytes()[..]).ok())
        {
            traffic
                .latency_s
                .push(unix_now_s() - f64::from_le_bytes(sent));
        }
        let (w, h) = self.sizes[c];
        let feed = CameraFeed::decode(&payload).and_then(|f| f.check_camera(w, h).map(|()| f));
        match feed {
            Ok(feed) if feed.camera == name => match self.assembler.push(c, feed, now) {
                Pushed::Taken => traffic.feeds += 1,
                Pushed::Late(why) => {
                    traffic.late += 1;
                    tracing::debug!("camera {name}: feed dropped: {why}");
                }
            },
            Ok(feed) => {
                traffic.bad += 1;
                tracing::warn!("on {key}: a feed of camera \"{}\": dropped", feed.camera);
            }
            Err(e) => {
                traffic.bad += 1;
                tracing::warn!("on {key}: {e}: dropped");
            }
        }
    }

    fn report(&mut self) {
        let seconds = self.reported.elapsed().as_secs_f64();
        if seconds < REPORT_EVERY.as_secs_f64() {
            return;
        }
        for (name, t) in self.cameras.iter().zip(&mut self.traffic) {
            let mut latency = std::mem::take(&mut t.latency_s);
            latency.sort_by(f64::total_cmp);
            let at = |q: f64| {
                latency
                    .get(((latency.len() as f64 - 1.0) * q).round().max(0.0) as usize)
                    .map_or(f64::NAN, |s| s * 1e3)
            };
            tracing::info!(
                "node camera {name}: {:.1} feeds/s, {:.0} kB/s, latency median {:.1} ms, p95 {:.1} ms; {} sets skipped, {} late, {} bad",
                t.feeds as f64 / seconds,
                t.bytes as f64 / seconds / 1e3,
                at(0.5),
                at(0.95),
                t.skipped,
                t.late,
                t.bad
            );
            *t = Traffic::default();
        }
        self.reported = Instant::now();
    }
}

impl InputSource for NodeSource {
    fn next_input(&mut self) -> Result<Option<Input>, SourceError> {
        loop {
            let now = Instant::now();
            if let Some(set) = self.assembler.pop(now) {
                for (c, why) in set.missing.iter().enumerate() {
                    // A skipped frame is counted, not reported: only a node going silent
                    // and coming back is.
                    if why.as_deref() == Some(assemble::SKIPPED) {
                        self.traffic[c].skipped += 1;
                        continue;
                    }
                    let lost = why.is_some();
                    if lost != self.lost[c] {
                        match why {
                            Some(why) => tracing::warn!(
                                "frame set {}: camera {} lost: {why}",
                                set.index,
                                self.cameras[c]
                            ),
                            None => tracing::info!(
                                "frame set {}: camera {} back",
                                set.index,
                                self.cameras[c]
                            ),
                        }
                        self.lost[c] = lost;
                    }
                }
                let needed = crate::source::min_cameras(self.cameras.len());
                if set.available() < needed {
                    return Err(SourceError::TooFewCameras {
                        index: set.index,
                        available: set.available(),
                        cameras: self.cameras.len(),
                        reasons: set
                            .missing
                            .iter()
                            .zip(&self.cameras)
                            .filter_map(|(w, n)| w.as_ref().map(|w| format!("{n}: {w}")))
                            .collect::<Vec<_>>()
                            .join("; "),
                    });
                }
                return Ok(Some(Input::Feeds(set)));
            }
            self.report();
            match self.subscriber.recv_timeout(POLL) {
                Ok(Some(sample)) => {
                    self.take(sample);
                    // Drain what else is there before assembling.
                    while let Ok(Some(sample)) = self.subscriber.try_recv() {
                        self.take(sample);
                    }
                }
                Ok(None) => {}
                Err(e) => {
                    return Err(SourceError::Layout {
                        path: PathBuf::from("zenoh"),
                        message: format!("the subscription ended: {e}"),
                    });
                }
            }
        }
    }
}
