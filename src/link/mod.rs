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

pub mod protocol;
pub mod safety;

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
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
}

#[derive(Debug, Clone, PartialEq)]
pub struct TargetSnapshot {
    pub id: u64,
    pub position_m: [f64; 3],
    pub velocity_m_s: [f64; 3],
    pub visible_cameras: Vec<usize>,
}

/// A connection's outgoing lines.
struct Outbox {
    lines: Mutex<OutboxState>,
    ready: Condvar,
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
    idle: LimitHits,
    dropped: LimitHits,
    slow: LimitHits,
    line: LimitHits,
}

struct Shared {
    snapshot: Mutex<Snapshot>,
    selection: Mutex<Selection>,
    safety: Mutex<SafetyMonitor>,
    outboxes: Mutex<Vec<Arc<Outbox>>>,
    dropped: AtomicU64,
    shutdown: AtomicBool,
    clock: Instant,
    limits: Limits,
    connections: AtomicUsize,
    hits: LinkHits,
}

impl Shared {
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
        }
    }

    fn handle(&self, request: Request, outbox: &Outbox) -> Reply {
        match request {
            Request::Targets { seq, selected_only } => self.targets_reply(seq, selected_only),
            Request::Select { seq, ids, token } => {
                if !lock(&self.safety).token_matches(&token) {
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
        [&h.connections, &h.idle, &h.dropped, &h.slow, &h.line]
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
            selection: Mutex::new(Selection::all()),
            safety: Mutex::new(SafetyMonitor::new(safety)),
            outboxes: Mutex::new(Vec::new()),
            dropped: AtomicU64::new(0),
            shutdown: AtomicBool::new(false),
            clock: Instant::now(),
            limits,
            connections: AtomicUsize::new(0),
            hits: LinkHits {
                connections: LimitHits::new("robot link connections (limits.link_connections)"),
                idle: LimitHits::new("robot link idle connection (limits.idle_timeout_s)"),
                dropped: LimitHits::new("robot link lines dropped for a client not reading"),
                slow: LimitHits::new("robot link client not reading, disconnected"),
                line: LimitHits::new("robot link request line (limits.max_line_bytes)"),
            },
        });
        let accept = {
            let shared = shared.clone();
            std::thread::spawn(move || accept_loop(listener, shared))
        };
        let watchdog = {
            let shared = shared.clone();
            std::thread::spawn(move || {
                while !shared.shutdown.load(Ordering::Relaxed) {
                    let event = lock(&shared.safety).check_watchdog(shared.now_s());
                    if let Some(state) = event {
                        tracing::warn!("safety stop: {}", state.reason);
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
    pub fn publish(&self, snapshot: Snapshot) {
        let observation = Observation {
            targets_m: snapshot
                .targets
                .iter()
                .map(|t| (t.id, glam::DVec2::new(t.position_m[0], t.position_m[1])))
                .collect(),
            cameras_live: snapshot.cameras_live,
        };
        *lock(&self.shared.snapshot) = snapshot;
        let event = lock(&self.shared.safety).observe(&observation, self.shared.now_s());
        if let Some(state) = event {
            if state.stop {
                tracing::warn!("safety stop: {}", state.reason);
            }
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

fn accept_loop(listener: TcpListener, shared: Arc<Shared>) {
    let mut connections: Vec<JoinHandle<()>> = Vec::new();
    while !shared.shutdown.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, peer)) => {
                if shared.connections.load(Ordering::Relaxed) >= shared.limits.link_connections {
                    refuse(stream, peer, &shared);
                } else {
                    shared.connections.fetch_add(1, Ordering::Relaxed);
                    let shared = shared.clone();
                    connections.push(std::thread::spawn(move || {
                        serve(stream, peer, &shared);
                        shared.connections.fetch_sub(1, Ordering::Relaxed);
                    }));
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => std::thread::sleep(POLL / 10),
            Err(e) => {
                tracing::warn!("robot link: accept failed: {e}");
                std::thread::sleep(POLL);
            }
        }
        connections.retain(|c| !c.is_finished());
    }
    for c in connections {
        let _ = c.join();
    }
}

/// One connection too many: told so and closed, from the accepting thread, without
/// waiting on it.
fn refuse(stream: TcpStream, peer: SocketAddr, shared: &Shared) {
    let limit = shared.limits.link_connections;
    shared
        .hits
        .connections
        .hit(&format!("{peer}: {limit} connections held"));
    let message = format!("connection limit ({limit}) reached; closing");
    let _ = stream.set_nonblocking(true);
    let _ = (&stream).write_all(Reply::Error { seq: None, message }.to_line().as_bytes());
    let _ = stream.shutdown(std::net::Shutdown::Both);
}

/// One connection: this thread reads requests, a second one writes.
fn serve(stream: TcpStream, peer: SocketAddr, shared: &Arc<Shared>) {
    let _ = stream.set_nodelay(true);
    let _ = stream.set_nonblocking(false);
    let _ = stream.set_read_timeout(Some(POLL));
    let _ = socket2::SockRef::from(&stream).set_send_buffer_size(SEND_BUFFER_BYTES);
    let Ok(write_half) = stream.try_clone() else {
        return;
    };
    // A client that has not read for this long is disconnected (until then its oldest
    // lines are dropped): nothing waits on it for longer, shutdown included.
    let _ = write_half.set_write_timeout(Some(WRITE_TIMEOUT));
    let outbox = Arc::new(Outbox {
        lines: Mutex::new(OutboxState {
            queue: VecDeque::new(),
            closed: false,
            subscription: None,
            dropped: 0,
        }),
        ready: Condvar::new(),
    });
    lock(&shared.outboxes).push(outbox.clone());
    // A fresh connection learns the safety state at once.
    let state = lock(&shared.safety).state();
    shared.push(&outbox, shared.event(state));
    let writer = {
        let (shared, outbox) = (shared.clone(), outbox.clone());
        std::thread::spawn(move || write_loop(write_half, &shared, &outbox, peer))
    };
    let mut reader = BufReader::new(stream);
    let mut line = Vec::new();
    let max_line = shared.limits.max_line_bytes;
    let idle = shared.limits.idle_timeout();
    let mut last_request = Instant::now();
    while !shared.shutdown.load(Ordering::Relaxed) && !lock(&outbox.lines).closed {
        match read_line(&mut reader, &mut line, max_line) {
            Ok(LineRead::Pending) => {
                let subscribed = lock(&outbox.lines).subscription.is_some();
                if !subscribed && last_request.elapsed() >= idle {
                    shared.hits.idle.hit(&format!("{peer}"));
                    let message = format!(
                        "no request and no subscription for {:.0} s; closing",
                        idle.as_secs_f64()
                    );
                    shared.push(&outbox, Reply::Error { seq: None, message }.to_line());
                    break;
                }
            }
            Ok(LineRead::Line) => {
                last_request = Instant::now();
                let reply = match std::str::from_utf8(&line) {
                    Ok(text) if text.trim().is_empty() => None,
                    Ok(text) => Some(match protocol::parse_request(text) {
                        Ok(request) => shared.handle(request, &outbox),
                        Err(message) => Reply::Error { seq: None, message },
                    }),
                    Err(_) => Some(Reply::Error {
                        seq: None,
                        message: "request is not UTF-8".into(),
                    }),
                };
                if let Some(reply) = reply {
                    shared.push(&outbox, reply.to_line());
                }
                line.clear();
            }
            Ok(LineRead::TooLong) => {
                shared.hits.line.hit(&format!("{peer}"));
                let message = format!("line over {max_line} bytes; closing");
                shared.push(&outbox, Reply::Error { seq: None, message }.to_line());
                // Read past the rest of the line (for at most a second) so that closing
                // does not reset the connection before the client has read the error.
                discard_line(&mut reader, Instant::now() + Duration::from_secs(1));
                break;
            }
            Ok(LineRead::Closed) | Err(_) => break,
        }
    }
    {
        let mut state = lock(&outbox.lines);
        state.closed = true;
        outbox.ready.notify_all();
    }
    let _ = writer.join();
    lock(&shared.outboxes).retain(|o| !Arc::ptr_eq(o, &outbox));
}

enum LineRead {
    Line,
    /// No full line yet (read timeout); what was read stays in the buffer.
    Pending,
    TooLong,
    Closed,
}

/// Reads up to a newline into `line` (without it), never holding more than `max_bytes`.
fn read_line(
    reader: &mut BufReader<TcpStream>,
    line: &mut Vec<u8>,
    max_bytes: usize,
) -> std::io::Result<LineRead> {
    loop {
        let available = match reader.fill_buf() {
            Ok(b) => b,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                return Ok(LineRead::Pending);
            }
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        };
        if available.is_empty() {
            return Ok(LineRead::Closed);
        }
        let (chunk, found) = match available.iter().position(|&b| b == b'\n') {
            Some(i) => (&available[..i], Some(i + 1)),
            None => (available, None),
        };
        if line.len() + chunk.len() > max_bytes {
            return Ok(LineRead::TooLong);
        }
        line.extend_from_slice(chunk);
        let used = found.unwrap_or(available.len());
        reader.consume(used);
        if found.is_some() {
            return Ok(LineRead::Line);
        }
    }
}

fn discard_line(reader: &mut BufReader<TcpStream>, until: Instant) {
    while Instant::now() < until {
        let available = match reader.fill_buf() {
            Ok(b) => b,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                continue;
            }
            Err(_) => return,
        };
        if available.is_empty() {
            return;
        }
        let (used, done) = match available.iter().position(|&b| b == b'\n') {
            Some(i) => (i + 1, true),
            None => (available.len(), false),
        };
        reader.consume(used);
        if done {
            return;
        }
    }
}

/// Writes the outbox's lines, and the subscription's pushes when they are due; once the
/// connection is closing, what is queued still goes out. Lines dropped since the last write
/// are announced first, with their count.
fn write_loop(mut stream: TcpStream, shared: &Shared, outbox: &Outbox, peer: SocketAddr) {
    let dropped_line = |state: &mut OutboxState| {
        let lines = std::mem::take(&mut state.dropped);
        if lines > 0 {
            Reply::Dropped { lines }.to_line()
        } else {
            String::new()
        }
    };
    loop {
        let (lines, due) = {
            let mut state = lock(&outbox.lines);
            loop {
                if state.closed {
                    let mut rest = dropped_line(&mut state);
                    rest.extend(state.queue.drain(..).map(|(l, _)| l));
                    drop(state);
                    let _ = stream.write_all(rest.as_bytes());
                    let _ = stream.shutdown(std::net::Shutdown::Write);
                    return;
                }
                let now = Instant::now();
                let mut missed = 0;
                let due = match &mut state.subscription {
                    Some((every, selected_only, next)) if *next <= now => {
                        *next += *every;
                        if *next < now {
                            // Pushes that fell due while the client was not taking lines
                            // are skipped, and counted as lost.
                            missed = ((now - *next).as_secs_f64() / every.as_secs_f64()) as u64 + 1;
                            *next = now + *every;
                        }
                        Some(*selected_only)
                    }
                    _ => None,
                };
                if missed > 0 {
                    state.dropped += missed;
                    shared.dropped.fetch_add(missed, Ordering::Relaxed);
                }
                if !state.queue.is_empty() || due.is_some() {
                    let mut lines = vec![dropped_line(&mut state)];
                    lines.extend(state.queue.drain(..).map(|(l, _)| l));
                    break (lines, due);
                }
                let wait = state.subscription.map_or(POLL, |(_, _, next)| {
                    next.saturating_duration_since(now).min(POLL)
                });
                state = outbox
                    .ready
                    .wait_timeout(state, wait)
                    .map(|(s, _)| s)
                    .unwrap_or_else(|e| e.into_inner().0);
            }
        };
        let mut text = lines.concat();
        if let Some(selected_only) = due {
            text.push_str(&shared.targets_reply(None, selected_only).to_line());
        }
        if let Err(e) = stream.write_all(text.as_bytes()) {
            if matches!(
                e.kind(),
                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
            ) {
                shared.hits.slow.hit(&format!("{peer}"));
            }
            let mut state = lock(&outbox.lines);
            state.closed = true;
            return;
        }
    }
}
