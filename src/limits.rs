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
    /// Of them, held from one address: a newcomer past it closes that address's oldest
    /// connection without the control token, or is refused where all have it.
    pub link_connections_per_peer: usize,
    /// GUI connections held at once (each serves one request); one more gets 503.
    pub gui_connections: usize,
    /// Of them, held from one address; one more gets 503.
    pub gui_connections_per_peer: usize,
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
            link_connections_per_peer: 32,
            gui_connections: 64,
            gui_connections_per_peer: 16,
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
            (
                "limits.link_connections_per_peer",
                self.link_connections_per_peer,
            ),
            (
                "limits.gui_connections_per_peer",
                self.gui_connections_per_peer,
            ),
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

/// Descriptors that serve holds apart from its connections: its own files and logs, the
/// GPU driver, Zenoh sessions, the recording and a margin for what opens transiently.
pub const BASE_DESCRIPTORS: u64 = 64;
/// And per camera of the rig: its device or video file, its recording and its decoder.
pub const CAMERA_DESCRIPTORS: u64 = 8;
/// A robot link connection holds its socket and a second handle to it for writing.
pub const LINK_DESCRIPTORS: u64 = 2;
/// Link connections that may be closing to make room beyond `link_connections`.
pub const LINK_EVICTING: usize = 16;
/// GUI connections that may be closing to make room, or being told 503, at once.
pub const GUI_CLOSING: usize = 16;
pub const GUI_REFUSING: usize = 16;
/// The fewest connections that a descriptor limit must leave room for.
pub const MIN_LINK_CONNECTIONS: usize = 8;
pub const MIN_GUI_CONNECTIONS: usize = 4;

/// The descriptor limit leaves too little room for the connections.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "the descriptor limit ({limit}) leaves room for {link} robot link and {gui} GUI \
     connections after the {reserve} that {cameras} camera(s) and serve itself need; at \
     least {MIN_LINK_CONNECTIONS} and {MIN_GUI_CONNECTIONS} are needed: raise it (ulimit \
     -n {wanted})"
)]
pub struct DescriptorShortage {
    pub limit: u64,
    pub reserve: u64,
    pub cameras: usize,
    pub link: usize,
    pub gui: usize,
    /// A limit at which the configured caps fit whole.
    pub wanted: u64,
}

impl Limits {
    /// Descriptors that serve with `cameras` cameras holds at most under these limits.
    pub fn descriptors_needed(&self, cameras: usize) -> u64 {
        reserve(cameras) + connection_descriptors(self.link_connections, self.gui_connections)
    }

    /// These limits with the link and GUI caps lowered, in proportion, until serve with
    /// `cameras` cameras fits in `limit` descriptors; refused where the caps would fall
    /// below [`MIN_LINK_CONNECTIONS`] or [`MIN_GUI_CONNECTIONS`].
    pub fn fit_descriptors(
        &self,
        cameras: usize,
        limit: u64,
    ) -> Result<Limits, DescriptorShortage> {
        let mut fitted = self.clone();
        let reserve = reserve(cameras);
        let room = limit.saturating_sub(reserve);
        if connection_descriptors(self.link_connections, self.gui_connections) > room {
            // Binary search on the share of the configured caps that fits.
            let (mut lo, mut hi) = (0u64, 1u64 << 20);
            let caps = |share: u64| {
                let scale = |n: usize| ((n as u64 * share) >> 20) as usize;
                (scale(self.link_connections), scale(self.gui_connections))
            };
            while lo < hi {
                let mid = (lo + hi).div_ceil(2);
                let (link, gui) = caps(mid);
                if connection_descriptors(link, gui) <= room {
                    lo = mid;
                } else {
                    hi = mid - 1;
                }
            }
            (fitted.link_connections, fitted.gui_connections) = caps(lo);
        }
        if fitted.link_connections < MIN_LINK_CONNECTIONS.min(self.link_connections)
            || fitted.gui_connections < MIN_GUI_CONNECTIONS.min(self.gui_connections)
        {
            return Err(DescriptorShortage {
                limit,
                reserve,
                cameras,
                link: fitted.link_connections,
                gui: fitted.gui_connections,
                wanted: self.descriptors_needed(cameras),
            });
        }
        Ok(fitted)
    }
}

fn reserve(cameras: usize) -> u64 {
    BASE_DESCRIPTORS + CAMERA_DESCRIPTORS * cameras as u64
}

/// What `link` link and `gui` GUI connections hold at most: the link's closing ones and one
/// being refused by each listener included.
fn connection_descriptors(link: usize, gui: usize) -> u64 {
    LINK_DESCRIPTORS * (link + LINK_EVICTING) as u64 + (gui + GUI_CLOSING + GUI_REFUSING) as u64 + 2
}

/// The process's descriptor limit, its soft limit first raised to the hard one where the
/// system allows; with the soft limit before, where it was raised.
pub fn raise_descriptor_limit() -> (u64, Option<u64>) {
    use rustix::process::{Resource, getrlimit, setrlimit};
    let before = getrlimit(Resource::Nofile);
    let soft = before.current.unwrap_or(u64::MAX);
    let hard = before.maximum;
    if hard.is_none_or(|h| h > soft) {
        let raised = rustix::process::Rlimit {
            current: hard,
            maximum: hard,
        };
        if setrlimit(Resource::Nofile, raised).is_ok() {
            return (hard.unwrap_or(u64::MAX), Some(soft));
        }
    }
    (soft, None)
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
    fn caps_shrink_in_proportion_to_fit_the_descriptor_limit() {
        let limits = Limits::default();
        // Enough: the caps stay.
        let roomy = limits.descriptors_needed(4);
        assert_eq!(limits.fit_descriptors(4, roomy).unwrap(), limits);
        // 256 descriptors and 4 cameras: both caps shrink, in proportion, and fit.
        let fitted = limits.fit_descriptors(4, 256).unwrap();
        assert!(fitted.link_connections < limits.link_connections);
        assert!(fitted.gui_connections < limits.gui_connections);
        assert!(fitted.descriptors_needed(4) <= 256);
        assert!(fitted.link_connections >= MIN_LINK_CONNECTIONS);
        let ratio = |l: &Limits| l.link_connections as f64 / l.gui_connections as f64;
        assert!((ratio(&fitted) - ratio(&limits)).abs() < 0.2);
        // Too few to leave room for the minimum: refused, with the limit that would do.
        let short = limits.fit_descriptors(16, 200).unwrap_err();
        assert_eq!(short.wanted, roomy + 12 * CAMERA_DESCRIPTORS);
        assert!(short.to_string().contains("ulimit -n"), "{short}");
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
