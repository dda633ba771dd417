//! One robot link connection: the accepting loop hands each connection a reading thread
//! (this module's `serve`) and a writing thread (`write_loop`), within the limits of the
//! budget; a connection over the limit is told so and closed.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Write};
use std::net::{IpAddr, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::protocol::{self, Reply};
use super::{Outbox, OutboxState, POLL, SEND_BUFFER_BYTES, Shared, WRITE_TIMEOUT};
use crate::sync::lock;

pub(super) fn accept_loop(listener: TcpListener, shared: Arc<Shared>) {
    let mut connections: Vec<JoinHandle<()>> = Vec::new();
    while !shared.shutdown.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, peer)) => match admit(&shared, peer.ip()) {
                Ok(()) => {
                    shared.connections.fetch_add(1, Ordering::Relaxed);
                    *lock(&shared.per_peer).entry(peer.ip()).or_default() += 1;
                    let shared = shared.clone();
                    connections.push(std::thread::spawn(move || {
                        serve(stream, peer, &shared);
                        shared.connections.fetch_sub(1, Ordering::Relaxed);
                        let mut per_peer = lock(&shared.per_peer);
                        if let Some(n) = per_peer.get_mut(&peer.ip()) {
                            *n -= 1;
                            if *n == 0 {
                                per_peer.remove(&peer.ip());
                            }
                        }
                    }));
                }
                Err(message) => refuse(stream, message),
            },
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => std::thread::sleep(POLL / 10),
            Err(e) => {
                shared.hits.accept.hit(&e.to_string());
                std::thread::sleep(POLL);
            }
        }
        connections.retain(|c| !c.is_finished());
    }
    for c in connections {
        let _ = c.join();
    }
}

/// How many connections over `link_connections` (or over a peer's share) may be closing
/// to make room at once.
const EVICTING: usize = crate::limits::LINK_EVICTING;

/// Whether a connection from `peer` may be served: a peer at its share, or a full link,
/// makes room by closing the oldest connection (of that peer, or of all) without the
/// token; the ones closing still count, up to [`EVICTING`] over. The refusal's message
/// otherwise.
fn admit(shared: &Shared, peer: IpAddr) -> Result<(), String> {
    let held = shared.connections.load(Ordering::Relaxed);
    let limit = shared.limits.link_connections;
    let from_peer = lock(&shared.per_peer).get(&peer).copied().unwrap_or(0);
    let share = shared.limits.link_connections_per_peer;
    if from_peer >= share {
        // The closing ones count against the whole link's slack too.
        if from_peer < share + EVICTING && held < limit + EVICTING && evict_one(shared, Some(peer))
        {
            return Ok(());
        }
        shared
            .hits
            .per_peer
            .hit(&format!("{peer}: {share} connections held"));
        return Err(format!(
            "connection limit per address ({share}) reached for {peer}; closing"
        ));
    }
    if held >= limit {
        if held < limit + EVICTING && evict_one(shared, None) {
            return Ok(());
        }
        shared
            .hits
            .connections
            .hit(&format!("{peer}: {limit} connections held"));
        return Err(format!("connection limit ({limit}) reached; closing"));
    }
    Ok(())
}

/// Closes the oldest connection (from `peer`, where given) that has not presented the
/// control token, telling it why; `false` where every one has.
fn evict_one(shared: &Shared, peer: Option<IpAddr>) -> bool {
    let outboxes = lock(&shared.outboxes);
    let Some(oldest) = outboxes
        .iter()
        .filter(|o| peer.is_none_or(|p| o.peer == p))
        .filter(|o| !o.authenticated.load(Ordering::Relaxed) && !o.evicted.load(Ordering::Relaxed))
        .min_by_key(|o| o.opened)
    else {
        return false;
    };
    oldest.evicted.store(true, Ordering::Relaxed);
    let (limit, hits) = match peer {
        Some(_) => (
            shared.limits.link_connections_per_peer,
            &shared.hits.per_peer,
        ),
        None => (shared.limits.link_connections, &shared.hits.connections),
    };
    let whose = if peer.is_some() {
        " of this address"
    } else {
        ""
    };
    hits.hit(&format!(
        "{limit} connections{whose} held: closed the oldest without the token"
    ));
    let message = format!(
        "connection limit{whose} ({limit}) reached: closing this connection, which has not \
         presented the control token (auth), to make room"
    );
    let mut state = lock(&oldest.lines);
    state
        .queue
        .push_back((Reply::Error { seq: None, message }.to_line(), false));
    state.closed = true;
    oldest.ready.notify_all();
    true
}

/// One connection too many: told so and closed, from the accepting thread, without
/// waiting on it.
fn refuse(stream: TcpStream, message: String) {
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
        opened: Instant::now(),
        peer: peer.ip(),
        authenticated: std::sync::atomic::AtomicBool::new(false),
        evicted: std::sync::atomic::AtomicBool::new(false),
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
