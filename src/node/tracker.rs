//! The tracker's side: the nodes' feeds assembled into frame sets by capture time, as the
//! tracker's input, and the tracked targets published back.

use std::time::{Duration, Instant};

use zenoh::Wait;

use super::assemble::{self, Assembler, AssemblyParams, Pushed};
use super::join::{self, Hello, NODE_ID_BYTES, Welcome};
use super::{
    Auth, CameraFeed, NodeError, NodeKey, check_chunk, open_session, targets_key, unix_now_s,
    zenoh_error,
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
    /// Feeds turned away by the assembler's rules (capture time, frame number, backlog).
    refused: u64,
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
    joins: zenoh::query::Queryable<zenoh::handlers::FifoChannelHandler<zenoh::query::Query>>,
    /// The rig and the front settings a node must have to join.
    rig: Rig,
    front: String,
    /// The node key, for the proof a welcome carries.
    key: NodeKey,
    /// Per camera: the node that holds it, and when it joined.
    holders: Vec<Option<(String, Instant)>>,
    assembler: Assembler,
    prefix: String,
    traffic: Vec<Traffic>,
    reported: Instant,
    lost: Vec<bool>,
    /// Camera names fed that the rig does not have, each warned of once.
    unknown: std::collections::BTreeSet<String>,
    /// Connections refused for want of the node key: how many were logged.
    refused_seen: u64,
    refused: crate::limits::LimitHits,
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

/// The most unknown camera names remembered (each warned of once).
const MAX_UNKNOWN: usize = 64;

/// The most latencies kept per camera between reports.
const MAX_LATENCIES: usize = 10_000;

/// How often the tracker logs each node camera's traffic.
const REPORT_EVERY: Duration = Duration::from_secs(5);

impl NodeSource {
    /// Listens on `listen` for the nodes of `rig`'s cameras at `site`.
    pub fn open(
        rig: &Rig,
        tracker: &crate::track::TrackerConfig,
        listen: &str,
        site: &str,
        key: &NodeKey,
        params: AssemblyParams,
    ) -> Result<(NodeSource, TargetsPublisher), NodeError> {
        check_chunk("site", site)?;
        for c in rig.cameras() {
            check_chunk("camera", c.name())?;
        }
        let session = open_session(&[listen.to_string()], &[], Auth::Listener(key))?;
        let prefix = format!("cuetrack/{site}/cameras/");
        let subscriber = session
            .declare_subscriber(format!("{prefix}*"))
            .wait()
            .map_err(zenoh_error)?;
        let publisher = session
            .declare_publisher(targets_key(site))
            .wait()
            .map_err(zenoh_error)?;
        let joins = session
            .declare_queryable(join::join_key(site))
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
                joins,
                rig: rig.clone(),
                front: join::front_settings(tracker),
                key: key.clone(),
                holders: vec![None; n],
                assembler: Assembler::new(n, params, Instant::now()),
                prefix,
                traffic: vec![Traffic::default(); n],
                reported: Instant::now(),
                lost: vec![false; n],
                unknown: Default::default(),
                refused_seen: super::refused::refused().0,
                refused: crate::limits::LimitHits::new("camera node connection refused"),
                _session: session.clone(),
            },
            TargetsPublisher {
                publisher,
                _session: session,
            },
        ))
    }

    /// Answers the nodes asking to join.
    fn answer_joins(&mut self) {
        while let Ok(Some(query)) = self.joins.try_recv() {
            let hello = query
                .payload()
                .ok_or_else(|| "no hello".to_string())
                .and_then(|p| {
                    serde_json::from_slice::<Hello>(&p.to_bytes()).map_err(|e| e.to_string())
                });
            let now = Instant::now();
            let verdict = hello.and_then(|hello| {
                let at = join::judge(&hello, &self.rig, &self.front, |c| {
                    let (node, joined) = self.holders[c].as_ref()?;
                    // A holder whose camera has gone silent has gone: a restarted node
                    // takes over.
                    let alive = self.assembler.live_since(c, *joined, now);
                    (alive && *node != hello.node).then(|| node.clone())
                })
                .map_err(|why| format!("node {}: {why}", hello.node))?;
                Ok((hello, at))
            });
            let welcome = match verdict {
                Ok((hello, at)) => {
                    let names: Vec<&str> = at.iter().map(|&c| self.cameras[c].as_str()).collect();
                    tracing::info!(
                        "node {} joined with camera(s) {}",
                        hello.node,
                        names.join(", ")
                    );
                    for c in at {
                        self.holders[c] = Some((hello.node.clone(), now));
                    }
                    Welcome::Accepted {
                        proof: self.key.welcome_proof(&hello.node),
                    }
                }
                Err(why) => {
                    tracing::warn!("a node's join refused: {why}");
                    Welcome::Refused(why)
                }
            };
            let reply = serde_json::to_vec(&welcome).unwrap_or_default();
            if let Err(e) = query.reply(query.key_expr().clone(), reply).wait() {
                tracing::warn!("answering a node's join: {e}");
            }
        }
    }

    /// Takes one sample: decoded, checked against its camera and handed to the assembler.
    /// Each camera's first bad or refused feed since the last report is warned of; the
    /// rest are counted in the report.
    fn take(&mut self, sample: zenoh::sample::Sample) {
        let now = Instant::now();
        let key = sample.key_expr().as_str();
        let Some(name) = key.strip_prefix(&self.prefix) else {
            return;
        };
        let Some(c) = self.cameras.iter().position(|n| n == name) else {
            if self.unknown.len() < MAX_UNKNOWN && self.unknown.insert(name.to_string()) {
                tracing::warn!(
                    "feeds for camera \"{name}\", which the rig does not have: ignored (not warned of again)"
                );
            }
            return;
        };
        let payload = sample.payload().to_bytes();
        let traffic = &mut self.traffic[c];
        traffic.bytes += payload.len() as u64;
        let first = traffic.refused + traffic.bad == 0;
        // The attachment: the send time (8 bytes, f64 LE) and the node's ID.
        let attachment = sample.attachment().map(|a| a.to_bytes().to_vec());
        let (sent, node) = match attachment.as_deref() {
            Some(a) if a.len() == 8 + NODE_ID_BYTES => (
                <[u8; 8]>::try_from(&a[..8]).ok().map(f64::from_le_bytes),
                std::str::from_utf8(&a[8..]).ok(),
            ),
            _ => (None, None),
        };
        let holder = self.holders[c].as_ref().map(|(n, _)| n.as_str());
        if node.is_none() || node != holder {
            traffic.refused += 1;
            if first {
                let from = node.map_or("a sender that is no node".to_string(), |n| {
                    format!("node {n}")
                });
                match holder {
                    Some(h) => tracing::warn!(
                        "camera {name}: feed from {from} refused: the camera is held by node {h}"
                    ),
                    None => tracing::warn!(
                        "camera {name}: feed from {from} refused: no node has joined with it"
                    ),
                }
            }
            return;
        }
        if let Some(sent) = sent {
            let latency = unix_now_s() - sent;
            if latency.is_finite() && traffic.latency_s.len() < MAX_LATENCIES {
                traffic.latency_s.push(latency);
            }
        }
        if let Err(why) = self.assembler.admits(c, payload.len()) {
            traffic.refused += 1;
            if first {
                tracing::warn!("camera {name}: feed refused: {why}");
            }
            return;
        }
        let (w, h) = self.sizes[c];
        let feed = CameraFeed::decode(&payload).and_then(|f| f.check_camera(w, h).map(|()| f));
        let why = match feed {
            Ok(feed) if feed.camera == name => match self.assembler.push(c, feed, now) {
                Pushed::Taken => {
                    traffic.feeds += 1;
                    return;
                }
                Pushed::Late(why) => {
                    traffic.late += 1;
                    tracing::debug!("camera {name}: feed dropped: {why}");
                    return;
                }
                Pushed::Refused(why) => {
                    traffic.refused += 1;
                    format!("feed refused: {why}")
                }
            },
            Ok(feed) => {
                traffic.bad += 1;
                format!("a feed of camera \"{}\" on {key}: dropped", feed.camera)
            }
            Err(e) => {
                traffic.bad += 1;
                format!("on {key}: {e}: dropped")
            }
        };
        if first {
            tracing::warn!("camera {name}: {why} (more are counted in the traffic report)");
        }
    }

    /// Logs the connections the listener refused since last looked, sparingly.
    fn log_refusals(&mut self) {
        let (count, why) = super::refused::refused();
        while self.refused_seen < count {
            self.refused_seen += 1;
            self.refused.hit(why.unwrap_or("no node key"));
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
                    .map_or(0.0, |s| s * 1e3)
            };
            let latency = if latency.is_empty() {
                "no feed to time".to_string()
            } else {
                format!("latency median {:.1} ms, p95 {:.1} ms", at(0.5), at(0.95))
            };
            tracing::info!(
                "node camera {name}: {:.1} feeds/s, {:.0} kB/s, {latency}; {} sets skipped, {} late, {} refused, {} bad",
                t.feeds as f64 / seconds,
                t.bytes as f64 / seconds / 1e3,
                t.skipped,
                t.late,
                t.refused,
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
                // A set of too few cameras whose others have later frames already (a
                // camera sending faster than the rest, or out of step with them) is not
                // a loss of cameras: its feeds are dropped and counted as skipped.
                let others_ahead = set
                    .missing
                    .iter()
                    .flatten()
                    .all(|why| why == assemble::SKIPPED);
                if set.available() < needed && others_ahead {
                    for (c, feed) in set.feeds.iter().enumerate() {
                        if feed.is_some() {
                            self.traffic[c].skipped += 1;
                        }
                    }
                    continue;
                }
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
            self.log_refusals();
            self.answer_joins();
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
