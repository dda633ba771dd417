//! Connections that the tracker's Zenoh listener refused for want of the node key. Zenoh
//! refuses them inside its handshake and says so only at debug level, from its accepting
//! task; [`RefusedNodes`], a layer of the process's log subscriber, counts those events,
//! and the tracker's node source logs them sparingly ([`crate::limits::LimitHits`]): the
//! first one at once, then at most once a minute with a count.

use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use tracing::field::{Field, Visit};
use tracing_subscriber::layer::Context;

/// Where Zenoh logs a handshake it gave up on.
pub const ACCEPT_TARGET: &str = "zenoh_transport::unicast::establishment::accept";

static REFUSED: AtomicU64 = AtomicU64::new(0);
static LAST: Mutex<Option<&'static str>> = Mutex::new(None);

/// How many connections have been refused so far, and why the latest was.
pub fn refused() -> (u64, Option<&'static str>) {
    (REFUSED.load(Ordering::Relaxed), *crate::sync::lock(&LAST))
}

/// Why a handshake message of Zenoh's user-password extension refused a connection.
pub fn reason(message: &str) -> Option<&'static str> {
    if !message.contains("UsrPwd extension") {
        return None;
    }
    Some(
        if message.contains("Invalid user") || message.contains("Invalid password") {
            "it presented another node key"
        } else {
            "it presented no node key"
        },
    )
}

/// The log layer that counts refusals; give it [`ACCEPT_TARGET`] at debug level.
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
        assert_eq!(
            reason("UsrPwd extension - Recv InitSyn. Expected extension."),
            Some("it presented no node key")
        );
        assert_eq!(
            reason("UsrPwd extension - Recv OpenSyn. Invalid password."),
            Some("it presented another node key")
        );
        assert_eq!(reason("Failed to accept link before deadline"), None);
    }
}
