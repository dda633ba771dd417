//! Connections that the tracker's Zenoh listener refused in the QUIC handshake (TLS 1.3
//! inside), for want of the node key's certificate. Zenoh logs each one as a warning of its accepting task,
//! with a hint about descriptors that does not apply; [`RefusedNodes`], a layer of the
//! process's log subscriber, counts those events (the process's own log leaves them out),
//! and the tracker's node source logs them sparingly ([`crate::limits::LimitHits`]): the
//! first one at once, then at most once a minute with a count.

use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use tracing::field::{Field, Visit};
use tracing_subscriber::layer::Context;

/// Where Zenoh logs a QUIC connection it could not accept.
pub const ACCEPT_TARGET: &str = "zenoh_link_commons::quic::unicast";

/// The words by which Zenoh's accepting task ends those warnings.
const ACCEPT_HINT: &str = "Hint: increase the system open file limit";

static REFUSED: AtomicU64 = AtomicU64::new(0);
static LAST: Mutex<Option<&'static str>> = Mutex::new(None);

/// How many connections have been refused so far, and why the latest was.
pub fn refused() -> (u64, Option<&'static str>) {
    (REFUSED.load(Ordering::Relaxed), *crate::sync::lock(&LAST))
}

/// Why the QUIC listener refused a connection, from the warning it logged. A connection
/// that the peer closed (`ConnectionClosed`) over a certificate is the peer refusing the
/// tracker's; one that the tracker's own TLS ended names the peer's certificate.
pub fn reason(message: &str) -> Option<&'static str> {
    if !message.contains(ACCEPT_HINT) {
        return None;
    }
    let by_peer = message.contains("ConnectionClosed");
    let m = message.to_ascii_lowercase();
    Some(if m.contains("no certificates") {
        "it showed no certificate: it has no node key"
    } else if by_peer && (m.contains("certificate") || m.contains("alert")) {
        "it refused the tracker's certificate: it has no node key, or another"
    } else if m.contains("invalid peer certificate") {
        "its certificate is of another node key"
    } else if m.contains("timeout") || m.contains("timed out") || m.contains("timedout") {
        "its QUIC handshake did not finish in time"
    } else if m.contains("os error") {
        "the listener could not accept it: out of descriptors?"
    } else {
        "its QUIC handshake failed: not a node of this key, or not QUIC"
    })
}

/// The log layer that counts refusals; give it [`ACCEPT_TARGET`] at warning level.
pub struct RefusedNodes;

struct Message(String);

impl Visit for Message {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            self.0 = format!("{value:?}");
        }
    }
}

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for RefusedNodes {
    fn on_event(&self, event: &tracing::Event<'_>, _: Context<'_, S>) {
        if !event.metadata().target().starts_with(ACCEPT_TARGET) {
            return;
        }
        let mut message = Message(String::new());
        event.record(&mut message);
        if let Some(why) = reason(&message.0) {
            REFUSED.fetch_add(1, Ordering::Relaxed);
            *crate::sync::lock(&LAST) = Some(why);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zenohs_refusals_are_told_apart() {
        // As Zenoh's QUIC acceptor words them (quinn's errors, then the hint).
        let hint = |e: &str| format!("QUIC acceptor failed: {e} at unicast.rs:686. {ACCEPT_HINT}.");
        let closed = |why: &str| {
            hint(&format!(
                "ConnectionClosed(ConnectionClose {{ error_code: Code::crypto(30), frame_type: None, reason: b\"{why}\" }})"
            ))
        };
        let ended = |why: &str| {
            hint(&format!(
                "TransportError(Error {{ code: Code::crypto(2a), frame: None, reason: \"{why}\" }})"
            ))
        };
        assert_eq!(
            reason(&closed("invalid peer certificate: UnknownIssuer")),
            Some("it refused the tracker's certificate: it has no node key, or another")
        );
        assert_eq!(
            reason(&ended("peer sent no certificates")),
            Some("it showed no certificate: it has no node key")
        );
        assert_eq!(
            reason(&ended("invalid peer certificate: BadSignature")),
            Some("its certificate is of another node key")
        );
        assert_eq!(
            reason(&hint("TimedOut")),
            Some("its QUIC handshake did not finish in time")
        );
        assert_eq!(reason("Skipping name verification of QUIC server"), None);
    }
}
