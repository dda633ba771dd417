//! The tracker's side: the nodes' feeds assembled into frame sets by capture time, as the
//! tracker's input, and the tracked targets published back.

use std::time::{Duration, Instant};

use zenoh::Wait;

use super::assemble::{self, Assembler, AssemblyParams, Pushed};
use super::{
    CameraFeed, NodeError, check_chunk, open_session, targets_key, unix_now_s, zenoh_error,
};
use crate::rig::Rig;
use crate::source::SourceError;
use crate::track::{Input, InputSource};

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
                    return Err(SourceError::SubscriptionEnded(e.to_string()));
                }
            }
        }
    }
}
