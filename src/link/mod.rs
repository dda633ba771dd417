//! The robot link: a TCP server from which a robot controller polls (or subscribes to) the
//! tracked targets, and which pushes the safety stop to every connection the moment it is
//! asserted. Wire format in [`protocol`] and docs/PROTOCOL.md; the stop's rules in
//! [`safety`].
//!
//! Threads: one accepts; per connection one reads requests and one writes (replies,
//! subscription pushes, safety events) from a bounded queue that drops its oldest line
//! other than a safety event when a client stops reading, so that a slow client never slows
//! the tracker or the others; the client is told how many lines it lost. One watchdog
//! thread checks the tracker's liveness. The tracker calls [`LinkServer::publish`] once per
//! frame set; it never blocks on a socket.
//!
//! The resource budget ([`crate::limits::Limits`]): at most `link_connections` at once, a
//! connection idle for `idle_timeout_s` is closed, request lines are at most
//! `max_line_bytes`, and a small kernel send buffer, so that a client that stops reading
//! has at most a few kilobytes of stale lines in flight ahead of a safety event and is
//! disconnected once its socket has accepted nothing for [`WRITE_TIMEOUT`].

mod connection;
pub mod protocol;
pub mod safety;

use std::collections::VecDeque;
use std::net::{SocketAddr, TcpListener};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use protocol::{Reply, Request, Selection, TargetState};
use safety::{Observation, SafetyConfig, SafetyMonitor};

use crate::limits::{LimitHits, Limits};
use crate::sync::lock;

/// Lines a connection may have waiting before the oldest is dropped.
pub const QUEUE_LINES: usize = 256;
/// How often the watchdog looks.
const WATCHDOG_TICK: Duration = Duration::from_millis(5);
/// A client whose socket accepts nothing for this long is disconnected.
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(2);
/// How often idle threads look for shutdown.
const POLL: Duration = Duration::from_millis(20);
/// The kernel's send buffer per connection (Linux doubles it): small, so that what a
/// client that stopped reading has in flight is a few lines, not megabytes.
const SEND_BUFFER_BYTES: usize = 16 * 1024;

#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("robot link: cannot listen on {addr}: {source}")]
    Bind {
        addr: String,
        source: std::io::Error,
    },
}

/// One frame set as the link serves it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Snapshot {
    pub frame: u64,
    /// Capture time of the frame set, seconds.
    pub timestamp_s: f64,
    pub cameras_live: usize,
    /// Names of the rig cameras that delivered no frame to this set, in rig order.
    pub cameras_lost: Vec<String>,
    /// For each of them whose source said why, "name: why".
    pub camera_faults: Vec<String>,
    pub targets: Vec<TargetSnapshot>,
    /// The cues' ratings per camera (empty without adaptive fusion).
    pub cues: protocol::CueWeights,
    /// Per camera name, its background in this frame set.
    pub background: std::collections::BTreeMap<String, Option<protocol::BackgroundState>>,
    /// Per camera name, its health in this frame set.
    pub camera_health: std::collections::BTreeMap<String, protocol::CameraHealth>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct TargetSnapshot {
    pub id: u64,
    pub position_m: [f64; 3],
    pub velocity_m_s: [f64; 3],
    /// Names of the rig cameras where the target is visible.
    pub visible_cameras: Vec<String>,
}

/// A connection's outgoing lines, and what the link knows of the connection.
struct Outbox {
    lines: Mutex<OutboxState>,
    ready: Condvar,
    /// When it was accepted, and from where.
    opened: Instant,
    peer: std::net::IpAddr,
    /// It has presented the control token (`auth`, or a `select` or `reset` with it): a
    /// full link never closes it to make room.
    authenticated: AtomicBool,
    /// Closed to make room for a newcomer.
    evicted: AtomicBool,
}

struct OutboxState {
    /// Lines to write, each marked whether it is a safety event (never dropped).
    queue: VecDeque<(String, bool)>,
    closed: bool,
    subscription: Option<(Duration, bool, Instant)>,
    /// Lines dropped since the client was last told.
    dropped: u64,
}

struct LinkHits {
    connections: LimitHits,
    per_peer: LimitHits,
    accept: LimitHits,
    idle: LimitHits,
    dropped: LimitHits,
    slow: LimitHits,
    line: LimitHits,
}

/// Whether `state` is a stop whose cause `logged` (the last one logged) does not hold yet;
/// keeps `logged` up to date, cleared by a state that is not a stop.
fn is_new_stop(logged: &mut Option<String>, state: &protocol::SafetyState) -> bool {
    if !state.stop {
        *logged = None;
        return false;
    }
    if logged.as_deref() == Some(state.reason.as_str()) {
        return false;
    }
    *logged = Some(state.reason.clone());
    true
}

struct Shared {
    snapshot: Mutex<Snapshot>,
    scene: Mutex<Option<protocol::SceneInfo>>,
    selection: Mutex<Selection>,
    safety: Mutex<SafetyMonitor>,
    outboxes: Mutex<Vec<Arc<Outbox>>>,
    dropped: AtomicU64,
    shutdown: AtomicBool,
    clock: Instant,
    limits: Limits,
    connections: AtomicUsize,
    /// Connections held per peer address.
    per_peer: Mutex<std::collections::HashMap<std::net::IpAddr, usize>>,
    hits: LinkHits,
    /// The latched stop's cause as last logged: a stop is logged once, not at every change
    /// of the hazards under it.
    logged_stop: Mutex<Option<String>>,
}

impl Shared {
    /// Logs a stop once per cause; a clear state lets the next stop be logged again.
    fn log_stop(&self, state: &protocol::SafetyState) {
        if is_new_stop(&mut lock(&self.logged_stop), state) {
            tracing::warn!("safety stop: {}", state.reason);
        }
    }

    fn now_s(&self) -> f64 {
        self.clock.elapsed().as_secs_f64()
    }

    fn push(&self, outbox: &Outbox, line: String) {
        self.queue(outbox, line, false);
    }

    /// Queues a line; when the queue is full the oldest line that is not a safety event
    /// makes room (safety events are few: one per change of the state).
    fn queue(&self, outbox: &Outbox, line: String, event: bool) {
        let mut state = lock(&outbox.lines);
        if state.closed {
            return;
        }
        if state.queue.len() >= QUEUE_LINES {
            if let Some(i) = state.queue.iter().position(|(_, e)| !e) {
                state.queue.remove(i);
            } else {
                state.queue.pop_front();
            }
            state.dropped += 1;
            self.dropped.fetch_add(1, Ordering::Relaxed);
            if state.dropped == 1 {
                self.hits.dropped.hit("a client is not reading");
            }
        }
        state.queue.push_back((line, event));
        outbox.ready.notify_one();
    }

    fn event(&self, state: protocol::SafetyState) -> String {
        let frame = lock(&self.snapshot).frame;
        Reply::SafetyEvent { frame, state }.to_line()
    }

    fn broadcast(&self, line: &str) {
        let outboxes = lock(&self.outboxes).clone();
        for outbox in outboxes {
            self.queue(&outbox, line.to_string(), true);
        }
    }

    fn reset(&self, token: &str) -> Result<protocol::SafetyState, safety::ResetError> {
        let state = lock(&self.safety).reset(token)?;
        self.log_stop(&state);
        self.broadcast(&self.event(state.clone()));
        Ok(state)
    }

    fn targets_reply(&self, seq: Option<u64>, selected_only: bool) -> Reply {
        let snapshot = lock(&self.snapshot).clone();
        let selection = lock(&self.selection).clone();
        let targets = snapshot
            .targets
            .iter()
            .map(|t| TargetState {
                id: t.id,
                position_m: t.position_m,
                velocity_m_s: t.velocity_m_s,
                visible_cameras: t.visible_cameras.clone(),
                selected: selection.contains(t.id),
            })
            .filter(|t| !selected_only || t.selected)
            .collect();
        Reply::Targets {
            seq,
            frame: snapshot.frame,
            timestamp_s: snapshot.timestamp_s,
            cameras_live: snapshot.cameras_live,
            cameras_lost: snapshot.cameras_lost,
            camera_faults: snapshot.camera_faults,
            targets,
            safety: lock(&self.safety).state(),
            cues: snapshot.cues,
            background: snapshot.background,
            camera_health: snapshot.camera_health,
        }
    }

    fn handle(&self, request: Request, outbox: &Outbox) -> Reply {
        let token_ok = request
            .token()
            .is_some_and(|token| lock(&self.safety).token_matches(token));
        if token_ok {
            outbox.authenticated.store(true, Ordering::Relaxed);
        }
        match request {
            Request::Auth { seq, .. } => match outbox.authenticated.load(Ordering::Relaxed) {
                true => Reply::Authenticated { seq },
                false => Reply::Error {
                    seq,
                    message: "auth refused: wrong control token".into(),
                },
            },
            Request::Targets { seq, selected_only } => self.targets_reply(seq, selected_only),
            Request::Select { seq, ids, .. } => {
                if !token_ok {
                    return Reply::Error {
                        seq,
                        message: "select refused: wrong control token".into(),
                    };
                }
                *lock(&self.selection) = ids.clone();
                Reply::Selected { seq, ids }
            }
            Request::Subscribe {
                seq,
                interval_ms,
                selected_only,
            } => {
                let mut state = lock(&outbox.lines);
                state.subscription = (interval_ms > 0).then(|| {
                    let every = Duration::from_millis(interval_ms);
                    (every, selected_only, Instant::now() + every)
                });
                outbox.ready.notify_one();
                Reply::Subscribed { seq, interval_ms }
            }
            Request::Safety { seq } => Reply::Safety {
                seq,
                state: lock(&self.safety).state(),
            },
            Request::Scene { seq } => match lock(&self.scene).clone() {
                Some(scene) => Reply::Scene { seq, scene },
                None => Reply::Error {
                    seq,
                    message: "scene: not known yet (the tracker is starting)".into(),
                },
            },
            Request::Reset { seq, token } => match self.reset(&token) {
                Ok(state) => Reply::Reset { seq, state },
                Err(e) => Reply::Error {
                    seq,
                    message: e.to_string(),
                },
            },
        }
    }
}

/// What the GUI may see and change of a running link; cheap to clone.
#[derive(Clone)]
pub struct LinkHandle {
    shared: Arc<Shared>,
}

impl LinkHandle {
    /// What a `targets` request (all targets) would get now, safety state included.
    pub fn targets_reply(&self) -> Reply {
        self.shared.targets_reply(None, false)
    }

    pub fn selection(&self) -> Selection {
        lock(&self.shared.selection).clone()
    }

    /// Sets the selection, as a `select` request does.
    pub fn set_selection(&self, selection: Selection) {
        *lock(&self.shared.selection) = selection;
    }

    pub fn safety(&self) -> protocol::SafetyState {
        lock(&self.shared.safety).state()
    }

    /// Clears a latched stop, as a `reset` request does (pushing the new state to every
    /// connection).
    pub fn reset(&self, token: &str) -> Result<protocol::SafetyState, safety::ResetError> {
        self.shared.reset(token)
    }

    /// Whether `token` is the control token (the GUI's controls need it too).
    pub fn token_matches(&self, token: &str) -> bool {
        lock(&self.shared.safety).token_matches(token)
    }

    /// Per limit of the link's budget, how often it was hit.
    pub fn limit_counts(&self) -> Vec<(&'static str, u64)> {
        let h = &self.shared.hits;
        [
            &h.connections,
            &h.per_peer,
            &h.accept,
            &h.idle,
            &h.dropped,
            &h.slow,
            &h.line,
        ]
        .iter()
        .map(|h| (h.what(), h.count()))
        .collect()
    }
}

/// The running server. Dropping it (or [`LinkServer::shutdown`]) stops every thread.
pub struct LinkServer {
    shared: Arc<Shared>,
    addr: SocketAddr,
    threads: Vec<JoinHandle<()>>,
}

impl LinkServer {
    /// Listens on `addr` (such as `127.0.0.1:7700`; port 0 picks a free one), with the
    /// default limits.
    pub fn start(addr: &str, safety: SafetyConfig) -> Result<LinkServer, LinkError> {
        LinkServer::start_with(addr, safety, Limits::default())
    }

    /// [`LinkServer::start`] within `limits`.
    pub fn start_with(
        addr: &str,
        safety: SafetyConfig,
        limits: Limits,
    ) -> Result<LinkServer, LinkError> {
        let listener = TcpListener::bind(addr).map_err(|source| LinkError::Bind {
            addr: addr.to_string(),
            source,
        })?;
        let bind_error = |source| LinkError::Bind {
            addr: addr.to_string(),
            source,
        };
        let local = listener.local_addr().map_err(bind_error)?;
        listener.set_nonblocking(true).map_err(bind_error)?;
        let shared = Arc::new(Shared {
            snapshot: Mutex::new(Snapshot::default()),
            scene: Mutex::new(None),
            selection: Mutex::new(Selection::all()),
            safety: Mutex::new(SafetyMonitor::new(safety)),
            outboxes: Mutex::new(Vec::new()),
            dropped: AtomicU64::new(0),
            shutdown: AtomicBool::new(false),
            clock: Instant::now(),
            limits,
            connections: AtomicUsize::new(0),
            per_peer: Mutex::new(Default::default()),
            logged_stop: Mutex::new(None),
            hits: LinkHits {
                connections: LimitHits::new("robot link connections (limits.link_connections)"),
                per_peer: LimitHits::new(
                    "robot link connections from one address (limits.link_connections_per_peer)",
                ),
                accept: LimitHits::new("robot link accept failed (out of descriptors?)"),
                idle: LimitHits::new("robot link idle connection (limits.idle_timeout_s)"),
                dropped: LimitHits::new("robot link lines dropped for a client not reading"),
                slow: LimitHits::new("robot link client not reading, disconnected"),
                line: LimitHits::new("robot link request line (limits.max_line_bytes)"),
            },
        });
        let accept = {
            let shared = shared.clone();
            std::thread::spawn(move || connection::accept_loop(listener, shared))
        };
        let watchdog = {
            let shared = shared.clone();
            std::thread::spawn(move || {
                while !shared.shutdown.load(Ordering::Relaxed) {
                    let event = lock(&shared.safety).check_watchdog(shared.now_s());
                    if let Some(state) = event {
                        shared.log_stop(&state);
                        shared.broadcast(&shared.event(state));
                    }
                    std::thread::sleep(WATCHDOG_TICK);
                }
            })
        };
        tracing::info!("robot link on {local}");
        Ok(LinkServer {
            shared,
            addr: local,
            threads: vec![accept, watchdog],
        })
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// A new frame set: served to polls and subscriptions from now on, and checked by the
    /// safety monitor; a stop it asserts is pushed to every connection before this returns.
    /// What `scene` replies: set once the tracker knows its rig.
    pub fn set_scene(&self, scene: protocol::SceneInfo) {
        *lock(&self.shared.scene) = Some(scene);
    }

    pub fn publish(&self, snapshot: Snapshot) {
        let observation = Observation {
            targets_m: snapshot
                .targets
                .iter()
                .map(|t| (t.id, glam::DVec2::new(t.position_m[0], t.position_m[1])))
                .collect(),
            cameras_live: snapshot.cameras_live,
        };
        let changed: Vec<String> = {
            let before = lock(&self.shared.snapshot);
            snapshot
                .camera_health
                .iter()
                .filter_map(|(camera, health)| {
                    // The first frame set tells of the cameras that start other than ok.
                    let was = before
                        .camera_health
                        .get(camera)
                        .map_or(protocol::HealthState::Ok, |h| h.state);
                    (was != health.state).then(|| {
                        Reply::CameraEvent {
                            frame: snapshot.frame,
                            camera: camera.clone(),
                            state: health.state,
                            was,
                            reason: health.reason.clone(),
                        }
                        .to_line()
                    })
                })
                .collect()
        };
        *lock(&self.shared.snapshot) = snapshot;
        for line in &changed {
            self.shared.broadcast(line);
        }
        let event = lock(&self.shared.safety).observe(&observation, self.shared.now_s());
        if let Some(state) = event {
            self.shared.log_stop(&state);
            self.shared.broadcast(&self.shared.event(state));
        }
    }

    /// A handle for the GUI: the selection, the safety state and `reset`, shared with
    /// every connection.
    pub fn handle(&self) -> LinkHandle {
        LinkHandle {
            shared: self.shared.clone(),
        }
    }

    /// The selection (what `select` and the GUI's switches set).
    pub fn selection(&self) -> Selection {
        self.handle().selection()
    }

    pub fn safety(&self) -> protocol::SafetyState {
        self.handle().safety()
    }

    /// Lines dropped because a client did not read them.
    pub fn dropped_lines(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }

    pub fn shutdown(mut self) {
        self.stop();
    }

    fn stop(&mut self) {
        self.shared.shutdown.store(true, Ordering::Relaxed);
        for outbox in lock(&self.shared.outboxes).iter() {
            lock(&outbox.lines).closed = true;
            outbox.ready.notify_all();
        }
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

impl Drop for LinkServer {
    fn drop(&mut self) {
        self.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stop_is_logged_once_per_cause_however_its_hazards_change() {
        let state = |stop: bool, reason: &str, hazards: &[&str]| protocol::SafetyState {
            stop,
            reason: reason.into(),
            latched: stop,
            hazards: hazards.iter().map(|h| h.to_string()).collect(),
            reset_needs: String::new(),
        };
        let mut logged = None;
        assert!(is_new_stop(
            &mut logged,
            &state(true, "no frame set yet", &[])
        ));
        for hazards in [&["target 3 at 1.2 m"][..], &[], &["target 4 at 0.9 m"]] {
            assert!(!is_new_stop(
                &mut logged,
                &state(true, "no frame set yet", hazards)
            ));
        }
        assert!(is_new_stop(
            &mut logged,
            &state(true, "target 4 at 0.9 m", &[])
        ));
        assert!(!is_new_stop(&mut logged, &state(false, "", &[])));
        assert!(is_new_stop(
            &mut logged,
            &state(true, "target 4 at 0.9 m", &[])
        ));
    }
}
