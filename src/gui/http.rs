//! The GUI's HTTP/1.1 server: hyper on a single-threaded tokio runtime of its own thread,
//! so that every limit of the resource budget is one setting or one timer, and a slow
//! client costs a parked task, never a thread.
//!
//! - At most `limits.gui_connections` connections at once, `gui_connections_per_peer` of
//!   them from one address. A newcomer past either closes the oldest connection (of that
//!   address) whose request header has not arrived yet, which is what a slowloris holds;
//!   where all are being answered it gets a 503 and is closed (a flood of them closed
//!   unanswered, so that refusing holds few descriptors).
//! - Each connection serves one request (`Connection: close`), and the whole exchange
//!   (header, body, reply) must finish within `limits.slow_client_timeout_s`; hyper also
//!   closes a connection whose header has not arrived by then.
//! - Headers over `limits.max_header_bytes` are refused by hyper (431) before more is read.
//! - The `Host` header must name this machine by an IP address or `localhost`, or one of
//!   the configured host names: a page of another site that a DNS name rebinds to this
//!   address cannot reach the API.
//! - A control's token is checked before its body is read, and the body is read only up
//!   to `limits.max_body_bytes`.
//!
//! The routes themselves are plain functions of a [`Request`] (in the parent module), run
//! on the blocking pool since a camera view may need a JPEG encoding.

use std::convert::Infallible;
use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use bytes::Bytes;
use http_body_util::{BodyExt, Full, Limited};
use hyper::body::Incoming;
use hyper::header::{CONTENT_LENGTH, HOST};
use hyper_util::rt::{TokioIo, TokioTimer};
use tokio::io::AsyncWriteExt;
use tokio::sync::{Notify, Semaphore};

use super::{GuiError, Reply, Request, Shared, TOKEN_HEADER};
use crate::limits::{LimitHits, Limits};

/// Threads that run the routes (JPEG encoding, JSON).
const ROUTE_THREADS: usize = 2;

pub(super) struct HttpHits {
    pub connections: LimitHits,
    pub per_peer: LimitHits,
    pub evicted: LimitHits,
    pub accept: LimitHits,
    pub slow: LimitHits,
    pub body: LimitHits,
    pub host: LimitHits,
}

impl HttpHits {
    pub fn new() -> HttpHits {
        HttpHits {
            connections: LimitHits::new("GUI connections (limits.gui_connections)"),
            per_peer: LimitHits::new(
                "GUI connections from one address (limits.gui_connections_per_peer)",
            ),
            evicted: LimitHits::new("GUI connection still sending its header, closed to make room"),
            accept: LimitHits::new("GUI accept failed (out of descriptors?)"),
            slow: LimitHits::new("GUI slow client (limits.slow_client_timeout_s)"),
            body: LimitHits::new("GUI request body (limits.max_body_bytes)"),
            host: LimitHits::new("GUI Host header not this machine"),
        }
    }

    pub fn counts(&self) -> Vec<(&'static str, u64)> {
        [
            &self.connections,
            &self.per_peer,
            &self.evicted,
            &self.accept,
            &self.slow,
            &self.body,
            &self.host,
        ]
        .iter()
        .map(|h| (h.what(), h.count()))
        .collect()
    }
}

/// The server thread; [`Http::stop`] ends it at once, whatever its clients are doing.
pub(super) struct Http {
    stop: Arc<Notify>,
    thread: Option<JoinHandle<()>>,
}

impl Http {
    pub fn start(
        addr: &str,
        shared: Arc<Shared>,
        limits: Limits,
    ) -> Result<(Http, SocketAddr), GuiError> {
        let bind = |message: String| GuiError::Bind {
            addr: addr.to_string(),
            message,
        };
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .max_blocking_threads(ROUTE_THREADS)
            .build()
            .map_err(|e| bind(format!("cannot start the HTTP runtime: {e}")))?;
        let listener = std::net::TcpListener::bind(addr).map_err(|e| bind(e.to_string()))?;
        let local = listener.local_addr().map_err(|e| bind(e.to_string()))?;
        listener
            .set_nonblocking(true)
            .map_err(|e| bind(e.to_string()))?;
        let listener = {
            let _entered = runtime.enter();
            tokio::net::TcpListener::from_std(listener).map_err(|e| bind(e.to_string()))?
        };
        let stop = Arc::new(Notify::new());
        let thread = {
            let stop = stop.clone();
            std::thread::Builder::new()
                .name("gui-http".into())
                .spawn(move || {
                    runtime.block_on(async {
                        tokio::select! {
                            () = accept_loop(listener, shared, limits) => {}
                            () = stop.notified() => {}
                        }
                    });
                    // Whatever requests are still open are dropped here.
                    runtime.shutdown_timeout(Duration::from_millis(200));
                })
                .map_err(|e| bind(format!("cannot start the HTTP thread: {e}")))?
        };
        Ok((
            Http {
                stop,
                thread: Some(thread),
            },
            local,
        ))
    }

    pub fn stop(&mut self) {
        self.stop.notify_one();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Refusals (503) being written at once; past that, a connection is closed unanswered.
pub const REFUSING: usize = crate::limits::GUI_REFUSING;
/// Connections closed to make room that may still be ending at once.
pub const CLOSING: usize = crate::limits::GUI_CLOSING;

/// One connection held.
struct Held {
    id: u64,
    peer: IpAddr,
    opened: std::time::Instant,
    /// Its request's header has arrived (hyper called the service).
    answering: AtomicBool,
    /// Raised to close it to make room.
    close: Notify,
}

/// The connections held, so that a full server can make room: a newcomer past the cap
/// (or its address's share) closes the oldest connection whose request header has not
/// arrived yet, which is what a slowloris holds; where every one is being answered, the
/// newcomer gets 503.
#[derive(Default)]
struct Registry {
    held: std::sync::Mutex<(u64, Vec<Arc<Held>>)>,
    closing: std::sync::atomic::AtomicUsize,
}

enum Crowded {
    Peer,
    All,
    /// There is one to close, but [`CLOSING`] are closing already.
    Closing,
}

impl Registry {
    fn admit(&self, peer: IpAddr, limits: &Limits) -> Result<Arc<Held>, Crowded> {
        let mut guard = crate::sync::lock(&self.held);
        let (next, held) = &mut *guard;
        let from_peer = held.iter().filter(|h| h.peer == peer).count();
        let full = if from_peer >= limits.gui_connections_per_peer {
            Some(Crowded::Peer)
        } else if held.len() >= limits.gui_connections {
            Some(Crowded::All)
        } else {
            None
        };
        if let Some(full) = full {
            let oldest = held
                .iter()
                .enumerate()
                .filter(|(_, h)| matches!(full, Crowded::All) || h.peer == peer)
                .filter(|(_, h)| !h.answering.load(Ordering::Relaxed))
                .min_by_key(|(_, h)| h.opened)
                .map(|(i, _)| i);
            match oldest {
                Some(_) if self.closing.load(Ordering::Relaxed) >= CLOSING => {
                    return Err(Crowded::Closing);
                }
                Some(i) => {
                    let evicted = held.swap_remove(i);
                    self.closing.fetch_add(1, Ordering::Relaxed);
                    evicted.close.notify_one();
                }
                None => return Err(full),
            }
        }
        *next += 1;
        let h = Arc::new(Held {
            id: *next,
            peer,
            opened: std::time::Instant::now(),
            answering: AtomicBool::new(false),
            close: Notify::new(),
        });
        held.push(h.clone());
        Ok(h)
    }

    /// `h` has ended; `closed` where it was closed to make room.
    fn ended(&self, h: &Held, closed: bool) {
        if closed {
            self.closing.fetch_sub(1, Ordering::Relaxed);
        } else {
            crate::sync::lock(&self.held).1.retain(|o| o.id != h.id);
        }
    }
}

async fn accept_loop(listener: tokio::net::TcpListener, shared: Arc<Shared>, limits: Limits) {
    let refusing = Arc::new(Semaphore::new(REFUSING));
    let registry = Arc::new(Registry::default());
    let limits = Arc::new(limits);
    loop {
        let (mut stream, peer) = match listener.accept().await {
            Ok(c) => c,
            Err(e) => {
                // Out of descriptors, most likely: wait instead of spinning.
                shared.http_hits.accept.hit(&e.to_string());
                tokio::time::sleep(Duration::from_millis(100)).await;
                continue;
            }
        };
        if shared.shutdown.load(Ordering::Relaxed) {
            return;
        }
        // Connections closing to make room end within a turn of the runtime: let them.
        let mut admitted = registry.admit(peer.ip(), &limits);
        for _ in 0..CLOSING {
            if !matches!(admitted, Err(Crowded::Closing)) {
                break;
            }
            tokio::task::yield_now().await;
            admitted = registry.admit(peer.ip(), &limits);
        }
        let held = match admitted {
            Ok(held) => held,
            Err(full) => {
                let (hits, cap) = match full {
                    Crowded::Peer => (&shared.http_hits.per_peer, limits.gui_connections_per_peer),
                    Crowded::All | Crowded::Closing => {
                        (&shared.http_hits.connections, limits.gui_connections)
                    }
                };
                hits.hit(&format!("{peer}: {cap} connections held"));
                // Told so, within bounds: a flood of refusals must not hold descriptors.
                let Ok(refusal) = refusing.clone().try_acquire_owned() else {
                    continue;
                };
                tokio::spawn(async move {
                    let text = "HTTP/1.1 503 Service Unavailable\r\nConnection: close\r\nContent-Length: 0\r\nRetry-After: 1\r\n\r\n";
                    let write = stream.write_all(text.as_bytes());
                    let _ = tokio::time::timeout(Duration::from_secs(1), write).await;
                    drop(refusal);
                });
                continue;
            }
        };
        let (shared, limits, registry) = (shared.clone(), limits.clone(), registry.clone());
        tokio::spawn(async move {
            let deadline = limits.slow_client_timeout();
            let service = {
                let (shared, limits, held) = (shared.clone(), limits.clone(), held.clone());
                hyper::service::service_fn(move |request| {
                    held.answering.store(true, Ordering::Relaxed);
                    let (shared, limits) = (shared.clone(), limits.clone());
                    async move { Ok::<_, Infallible>(respond(&shared, &limits, request).await) }
                })
            };
            let connection = hyper::server::conn::http1::Builder::new()
                .timer(TokioTimer::new())
                .header_read_timeout(deadline)
                .max_buf_size(limits.max_header_bytes)
                .keep_alive(false)
                .serve_connection(TokioIo::new(stream), service);
            let closed = tokio::select! {
                served = tokio::time::timeout(deadline, connection) => {
                    match served {
                        Ok(Ok(())) => {}
                        Ok(Err(e)) if e.is_timeout() => shared.http_hits.slow.hit(&format!("{peer}")),
                        Ok(Err(e)) => tracing::debug!("GUI: {peer}: {e}"),
                        Err(_) => shared.http_hits.slow.hit(&format!("{peer}")),
                    }
                    false
                }
                _ = held.close.notified() => {
                    shared.http_hits.evicted.hit(&format!("{peer}"));
                    true
                }
            };
            registry.ended(&held, closed);
        });
    }
}

/// Whether a `Host` header names this machine: an IP address (which no DNS rebinding can
/// stand behind), `localhost`, or one of the configured names; any port.
pub fn host_allowed(host: &str, allowed: &[String]) -> bool {
    let name = match host.strip_prefix('[') {
        // [v6]:port
        Some(rest) => match rest.split_once(']') {
            Some((v6, _)) => return v6.parse::<std::net::Ipv6Addr>().is_ok(),
            None => return false,
        },
        None => host.rsplit_once(':').map_or(host, |(name, port)| {
            if port.chars().all(|c| c.is_ascii_digit()) {
                name
            } else {
                host
            }
        }),
    };
    name.parse::<std::net::Ipv4Addr>().is_ok()
        || name.eq_ignore_ascii_case("localhost")
        || allowed.iter().any(|a| a.eq_ignore_ascii_case(name))
}

async fn respond(
    shared: &Arc<Shared>,
    limits: &Limits,
    request: hyper::Request<Incoming>,
) -> hyper::Response<Full<Bytes>> {
    let (parts, body) = request.into_parts();
    let path = parts.uri.path().to_string();
    // A request with two Host headers is malformed (RFC 9112, 3.2): which one a proxy
    // in front went by cannot be known.
    if parts.headers.get_all(HOST).iter().nth(1).is_some() {
        shared.http_hits.host.hit("two Host headers");
        return to_hyper(super::error(400, "two Host headers".to_string()));
    }
    let host = parts.headers.get(HOST).and_then(|h| h.to_str().ok());
    match host {
        Some(h) if host_allowed(h, &shared.allowed_hosts) => {}
        other => {
            shared
                .http_hits
                .host
                .hit(&format!("Host {:?}", other.unwrap_or("(none)")));
            return to_hyper(super::error(
                421,
                format!(
                    "Host {:?} does not name this machine: use its IP address or localhost, or add the name to gui_hosts",
                    other.unwrap_or("(none)")
                ),
            ));
        }
    }
    let token = parts
        .headers
        .get(TOKEN_HEADER)
        .and_then(|t| t.to_str().ok())
        .map(str::to_owned);
    let method = parts.method.as_str().to_string();
    let mut text = String::new();
    if parts.method == hyper::Method::POST {
        // The token first: a body is read only for someone who may change the system.
        if let Err(reply) = super::check_token(shared, &path, token.as_deref()) {
            return to_hyper(reply);
        }
        let announced = parts
            .headers
            .get(CONTENT_LENGTH)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.parse::<u64>().ok());
        let too_large = || {
            shared.http_hits.body.hit(&path);
            to_hyper(super::error(
                413,
                format!("{path}: body over {} bytes", limits.max_body_bytes),
            ))
        };
        if announced.is_some_and(|n| n > limits.max_body_bytes as u64) {
            return too_large();
        }
        match Limited::new(body, limits.max_body_bytes).collect().await {
            Ok(collected) => match String::from_utf8(collected.to_bytes().to_vec()) {
                Ok(t) => text = t,
                Err(_) => {
                    return to_hyper(super::error(400, format!("{path}: body is not UTF-8")));
                }
            },
            Err(e) if e.is::<http_body_util::LengthLimitError>() => return too_large(),
            Err(e) => {
                return to_hyper(super::error(
                    400,
                    format!("{path}: cannot read the body: {e}"),
                ));
            }
        }
    }
    let request = Request {
        method,
        path,
        query: parts.uri.query().unwrap_or("").to_string(),
        token,
        body: text,
    };
    let shared = shared.clone();
    match tokio::task::spawn_blocking(move || super::answer(&shared, &request)).await {
        Ok(reply) => to_hyper(reply),
        Err(e) => to_hyper(super::error(500, format!("request failed: {e}"))),
    }
}

fn to_hyper(reply: Reply) -> hyper::Response<Full<Bytes>> {
    let mut builder = hyper::Response::builder()
        .status(reply.status)
        .header("Content-Type", reply.content_type)
        .header("Cache-Control", "no-store")
        .header("Connection", "close");
    for (name, value) in &reply.headers {
        builder = builder.header(*name, value.as_str());
    }
    builder
        .body(Full::new(Bytes::from(reply.body)))
        .unwrap_or_else(|_| hyper::Response::new(Full::new(Bytes::new())))
}

#[cfg(test)]
mod tests {
    use super::host_allowed;

    #[test]
    fn only_addresses_localhost_and_named_hosts_are_this_machine() {
        let named = vec!["tracker.lab".to_string()];
        for host in [
            "127.0.0.1:8080",
            "127.0.0.1",
            "10.0.0.5:80",
            "localhost:8080",
            "LOCALHOST",
            "[::1]:8080",
            "tracker.lab:8080",
        ] {
            assert!(host_allowed(host, &named), "{host}");
        }
        for host in [
            "evil.example:8080",
            "127.0.0.1.nip.io:8080",
            "[::1",
            "",
            "tracker.lab.evil:80",
        ] {
            assert!(!host_allowed(host, &named), "{host}");
        }
    }
}
