//! The running system's resource budget: how many connections the robot link and the GUI
//! hold, how long a slow or idle client may keep one, and how large a request may be. Each
//! limit is a field of `[limits]` in the serve config with a default that a robot cell
//! never reaches; hitting one is logged the first time and then at most once a minute,
//! with a count, never once per event (a flood of refused connections must not become a
//! flood of log lines).
//!
//! The tracker's own limits live with its config: `max_particles` caps the particle
//! counts and `detect.max_cells` the scan grid.

use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::params::InvalidParameter;
use crate::sync::lock;

/// hyper refuses a read buffer smaller than this.
pub const MIN_HEADER_BYTES: usize = 8192;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Limits {
    /// Robot link connections held at once; one more is told so and closed.
    pub link_connections: usize,
    /// GUI connections held at once (each serves one request); one more gets 503.
    pub gui_connections: usize,
    /// A link connection that sends no request and has no subscription for this long is
    /// closed (a robot polling every 100 ms never comes near it).
    pub idle_timeout_s: f64,
    /// A GUI request must arrive whole (header and body) and its reply be taken within
    /// this; a link client whose socket accepts nothing for this long is disconnected.
    pub slow_client_timeout_s: f64,
    /// Largest GUI request header (at least 8192).
    pub max_header_bytes: usize,
    /// Largest GUI request body.
    pub max_body_bytes: usize,
    /// Longest robot link request line; a longer one closes the connection.
    pub max_line_bytes: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            link_connections: 128,
            gui_connections: 64,
            idle_timeout_s: 60.0,
            slow_client_timeout_s: 10.0,
            max_header_bytes: 16 * 1024,
            max_body_bytes: 64 * 1024,
            max_line_bytes: 64 * 1024,
        }
    }
}

impl Limits {
    pub fn validate(&self) -> Result<(), InvalidParameter> {
        for (field, n) in [
            ("limits.link_connections", self.link_connections),
            ("limits.gui_connections", self.gui_connections),
            ("limits.max_body_bytes", self.max_body_bytes),
            ("limits.max_line_bytes", self.max_line_bytes),
        ] {
            if n == 0 {
                return Err(InvalidParameter::new(field, "must be at least 1"));
            }
        }
        if self.max_header_bytes < MIN_HEADER_BYTES {
            return Err(InvalidParameter::new(
                "limits.max_header_bytes",
                format!(
                    "must be at least {MIN_HEADER_BYTES}, not {}",
                    self.max_header_bytes
                ),
            ));
        }
        for (field, s) in [
            ("limits.idle_timeout_s", self.idle_timeout_s),
            ("limits.slow_client_timeout_s", self.slow_client_timeout_s),
        ] {
            // Duration::from_secs_f64 panics past about 1.8e19 s.
            if !(s.is_finite() && s > 0.0 && s < 1e9) {
                return Err(InvalidParameter::new(
                    field,
                    format!("must be a positive number of seconds, not {s}"),
                ));
            }
        }
        Ok(())
    }

    pub fn idle_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.idle_timeout_s)
    }

    pub fn slow_client_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.slow_client_timeout_s)
    }
}

/// How often a limit that keeps being hit is logged again.
const RELOG: Duration = Duration::from_secs(60);

/// Counts the times one limit was hit and logs them sparingly.
#[derive(Debug)]
pub struct LimitHits {
    what: &'static str,
    count: AtomicU64,
    /// When it was last logged, and the count then.
    logged: Mutex<Option<(Instant, u64)>>,
}

impl LimitHits {
    pub const fn new(what: &'static str) -> LimitHits {
        LimitHits {
            what,
            count: AtomicU64::new(0),
            logged: Mutex::new(None),
        }
    }

    /// One more hit; `detail` says of what (a peer, a size).
    pub fn hit(&self, detail: &str) {
        let count = self.count.fetch_add(1, Ordering::Relaxed) + 1;
        let mut logged = lock(&self.logged);
        let due = match *logged {
            None => true,
            Some((at, _)) => at.elapsed() >= RELOG,
        };
        if due {
            let since = count - logged.map_or(0, |(_, n)| n);
            tracing::warn!(
                "limit hit: {} ({detail}); {since} time(s) since last said, {count} in all",
                self.what
            );
            *logged = Some((Instant::now(), count));
        }
    }

    pub fn count(&self) -> u64 {
        self.count.load(Ordering::Relaxed)
    }

    pub fn what(&self) -> &'static str {
        self.what
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_nonsense_is_refused() {
        assert!(Limits::default().validate().is_ok());
        let bad = |f: fn(&mut Limits)| {
            let mut l = Limits::default();
            f(&mut l);
            l.validate().unwrap_err().field
        };
        assert_eq!(bad(|l| l.link_connections = 0), "limits.link_connections");
        assert_eq!(bad(|l| l.max_header_bytes = 100), "limits.max_header_bytes");
        assert_eq!(
            bad(|l| l.idle_timeout_s = f64::NAN),
            "limits.idle_timeout_s"
        );
        assert_eq!(
            bad(|l| l.slow_client_timeout_s = 1e300),
            "limits.slow_client_timeout_s"
        );
    }

    #[test]
    fn hits_are_counted_every_time() {
        let hits = LimitHits::new("test limit");
        for _ in 0..1000 {
            hits.hit("x");
        }
        assert_eq!(hits.count(), 1000);
    }
}
