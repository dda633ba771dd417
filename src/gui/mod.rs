//! The web GUI: an HTTP server inside the tracker process (default `127.0.0.1:8080`) with
//! its page embedded in the binary. It shows every camera with the targets' projected
//! boxes, the floor from above (area, targets, trails, occupancy map), a 3D view of the
//! scene, the frame rate and stage timings and the safety state; its controls start and
//! stop the tracker, train the background (where no target stands) and revert it, reset a
//! latched safety stop and select targets for the robot (the link's selection). With the
//! scene's ground truth it also shows the true people and live tracking metrics.
//!
//! Viewing needs nothing; every request that changes the system needs the control token
//! (header `X-Cuetrack-Token`), the same one the robot link's `reset` takes.
//!
//! The server is [`http`]'s; the resource budget it enforces is [`crate::limits`].
//!
//! Endpoints: `GET /` (the page), `GET /api/scene` (fixed: cameras, area, robot),
//! `GET /api/state` (the latest frame set, the controls' state, the safety state, the
//! selection, the background in use and, for a replay with ground truth, the truth and the
//! live metrics), `GET /api/camera/<index>.jpg[?frame=N]` (that camera's image of frame set
//! N, one of the last few, or of the latest), `GET /api/mask/<index>.png[?frame=N]` (the
//! foreground mask of the same: magenta foreground, blue shadow, transparent background),
//! `GET /favicon.svg`,
//! `POST /api/{start,stop,train,revert-background,reset,select}` (JSON bodies, see
//! `actions::handle_control`).

mod actions;
pub mod controls;
pub mod http;
mod images;
pub mod retrain;
pub mod truth;
pub mod view;

use std::collections::VecDeque;
use std::net::{SocketAddr, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use image::RgbImage;
use serde_json::json;

use crate::limits::Limits;
use crate::link::LinkHandle;
use crate::sync::lock;
pub use controls::{Controls, RevertRefusal, TrainRefusal, TrainRequest, Training};
pub use view::{FrameView, SceneView, ViewBuilder};

use actions::handle_control;
use images::{camera, mask, query_u64};

/// The GUI's default address: this machine only.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8080";
/// JPEG quality of the camera views.
const JPEG_QUALITY: u8 = 80;
/// The header that carries the control token.
pub const TOKEN_HEADER: &str = "X-Cuetrack-Token";

const INDEX_HTML: &str = include_str!("web/index.html");
const APP_JS: &str = include_str!("web/app.js");
const STYLE_CSS: &str = include_str!("web/style.css");
const FAVICON_SVG: &str = include_str!("web/favicon.svg");

#[derive(Debug, thiserror::Error)]
pub enum GuiError {
    #[error("GUI: cannot listen on {addr}: {message}")]
    Bind { addr: String, message: String },
    #[error(
        "GUI: {addr} is reachable from other machines, and the GUI's controls with it; pass --allow-remote (allow_remote = true) to bind there anyway"
    )]
    Remote { addr: String },
}

/// Whether binding to `addr` keeps the server on this machine. An address that does not
/// resolve is left for the bind to report.
pub fn is_loopback(addr: &str) -> bool {
    match addr.to_socket_addrs() {
        Ok(addrs) => addrs.into_iter().all(|a| a.ip().is_loopback()),
        Err(_) => true,
    }
}

/// Refuses a non-loopback address unless `allow_remote`; warns when it is allowed.
pub fn check_bind(what: &str, addr: &str, allow_remote: bool) -> Result<(), GuiError> {
    if is_loopback(addr) {
        return Ok(());
    }
    if !allow_remote {
        return Err(GuiError::Remote {
            addr: addr.to_string(),
        });
    }
    tracing::warn!(
        "{what} listens on {addr}: reachable from other machines (anyone who has the control token can change the system)"
    );
    Ok(())
}

/// Frame sets whose images are kept, so that a page that asks for the frame set its state
/// named gets that one, boxes and image alike, though newer ones came meanwhile.
const KEPT_FRAME_SETS: usize = 4;

/// One frame set's images and their JPEG encodings (made on first request), and its
/// foreground masks.
struct Images {
    frame: u64,
    images: Vec<Option<Arc<RgbImage>>>,
    jpegs: Vec<Option<Arc<Vec<u8>>>>,
    masks: Vec<Option<Arc<ForegroundMask>>>,
    /// The masks' PNG encodings, made on first request: a flood of mask requests
    /// encodes each once.
    mask_pngs: Vec<Option<Arc<Vec<u8>>>>,
}

/// One camera's segmentation as the mask layer shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct ForegroundMask {
    pub width_px: u32,
    pub height_px: u32,
    /// Per pixel, row-major: the segmentation's label (a hue-saturation bin for
    /// foreground, [`crate::segment::LABEL_SHADOW`] or [`crate::segment::LABEL_BACKGROUND`]).
    pub labels: Vec<u8>,
    /// Per pixel, the background upkeep ([`crate::segment::Upkeep::marks`]); empty without.
    pub upkeep: Vec<u8>,
    /// The tiles where the light was followed locally, `[u0, v0, u1, v1]` in pixels.
    pub local_light_tiles: Vec<[u32; 4]>,
}

/// The mask layer's colours (RGBA): foreground and shadow; background is transparent.
const MASK_FOREGROUND_RGBA: [u8; 4] = [255, 0, 255, 150];
const MASK_SHADOW_RGBA: [u8; 4] = [0, 150, 255, 110];
/// Foreground no box guards, counting towards absorption into the background...
const MASK_WAITING_RGBA: [u8; 4] = [255, 140, 0, 150];
/// ...and what was absorbed in the last second.
const MASK_ABSORBED_RGBA: [u8; 4] = [0, 220, 60, 170];
/// The outline of a tile where the light is followed locally.
const MASK_LOCAL_LIGHT_RGBA: [u8; 4] = [255, 230, 0, 220];

struct Shared {
    scene_json: String,
    cameras: usize,
    view: Mutex<Arc<FrameView>>,
    /// The latest frame sets' images, oldest first.
    images: Mutex<VecDeque<Images>>,
    /// Why no frame set is coming, while that lasts (too few cameras).
    notice: Mutex<Option<String>>,
    controls: Arc<Controls>,
    link: LinkHandle,
    backend: String,
    shutdown: AtomicBool,
    /// Host names besides IP addresses and `localhost` that requests may name.
    allowed_hosts: Vec<String>,
    http_hits: http::HttpHits,
}

/// The running GUI server. Dropping it (or [`GuiServer::shutdown`]) stops its thread, at
/// once, whatever its clients are doing.
pub struct GuiServer {
    shared: Arc<Shared>,
    http: http::Http,
    addr: SocketAddr,
}

/// How the GUI server is reached and what it allows.
#[derive(Debug, Clone, Default)]
pub struct GuiOptions {
    pub limits: Limits,
    /// Host names (besides IP addresses and `localhost`) that the `Host` header may carry.
    pub hosts: Vec<String>,
}

impl GuiServer {
    pub fn start(
        addr: &str,
        scene: &SceneView,
        controls: Arc<Controls>,
        link: LinkHandle,
        backend: String,
        options: GuiOptions,
    ) -> Result<GuiServer, GuiError> {
        options.limits.validate().map_err(|e| GuiError::Bind {
            addr: addr.to_string(),
            message: e.to_string(),
        })?;
        let shared = Arc::new(Shared {
            scene_json: serde_json::to_string(scene).unwrap_or_else(|_| "{}".into()),
            cameras: scene.cameras.len(),
            view: Mutex::new(Arc::new(FrameView::default())),
            images: Mutex::new(VecDeque::new()),
            notice: Mutex::new(None),
            controls,
            link,
            backend,
            shutdown: AtomicBool::new(false),
            allowed_hosts: options.hosts,
            http_hits: http::HttpHits::new(),
        });
        let (http, local) = http::Http::start(addr, shared.clone(), options.limits)?;
        tracing::info!("GUI on http://{local}/");
        Ok(GuiServer {
            shared,
            http,
            addr: local,
        })
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// A new frame set: its view, its images and its foreground masks (one per rig camera,
    /// `None` where lost or not segmented on the CPU).
    pub fn publish(
        &self,
        view: FrameView,
        images: Vec<Option<Arc<RgbImage>>>,
        masks: Vec<Option<Arc<ForegroundMask>>>,
    ) {
        let frame = view.frame;
        *lock(&self.shared.view) = Arc::new(view);
        let mut kept = lock(&self.shared.images);
        if kept.len() >= KEPT_FRAME_SETS {
            kept.pop_front();
        }
        kept.push_back(Images {
            frame,
            jpegs: vec![None; images.len()],
            mask_pngs: vec![None; masks.len()],
            images,
            masks,
        });
    }

    /// Shows why frame sets are not coming (`None` once they come again).
    pub fn set_notice(&self, notice: Option<String>) {
        *lock(&self.shared.notice) = notice;
    }

    pub fn shutdown(mut self) {
        self.stop();
    }

    fn stop(&mut self) {
        self.shared.shutdown.store(true, Ordering::Relaxed);
        self.http.stop();
    }
}

impl Drop for GuiServer {
    fn drop(&mut self) {
        self.stop();
    }
}

/// One request as the routes see it: the server has checked its `Host`, read its body
/// (within the limits) and, for a control, its token.
#[derive(Debug, Clone, Default)]
pub struct Request {
    pub method: String,
    pub path: String,
    /// The query string, without the `?`.
    pub query: String,
    pub token: Option<String>,
    pub body: String,
}

/// A reply: always a whole body with its length.
#[derive(Debug, Clone, PartialEq)]
pub struct Reply {
    pub status: u16,
    pub content_type: &'static str,
    pub headers: Vec<(&'static str, String)>,
    pub body: Vec<u8>,
}

fn body(status: u16, content_type: &'static str, data: Vec<u8>) -> Reply {
    Reply {
        status,
        content_type,
        headers: Vec::new(),
        body: data,
    }
}

fn json_reply(status: u16, value: &serde_json::Value) -> Reply {
    body(status, "application/json", value.to_string().into_bytes())
}

fn error(status: u16, message: impl Into<String>) -> Reply {
    json_reply(status, &json!({ "error": message.into() }))
}

/// A control needs the token; `Err` is the refusal.
fn check_token(shared: &Shared, path: &str, token: Option<&str>) -> Result<(), Reply> {
    match token.filter(|t| !t.trim().is_empty()) {
        None => Err(error(
            403,
            format!("{path}: changing the system needs the control token (header {TOKEN_HEADER})"),
        )),
        Some(t) if !shared.link.token_matches(t) => {
            Err(error(403, format!("{path}: wrong control token")))
        }
        Some(_) => Ok(()),
    }
}

fn answer(shared: &Shared, request: &Request) -> Reply {
    let path = request.path.as_str();
    match (request.method.as_str(), path) {
        ("GET", "/" | "/index.html") => body(200, "text/html; charset=utf-8", INDEX_HTML.into()),
        ("GET", "/app.js") => body(200, "text/javascript; charset=utf-8", APP_JS.into()),
        ("GET", "/style.css") => body(200, "text/css; charset=utf-8", STYLE_CSS.into()),
        ("GET", "/favicon.svg" | "/favicon.ico") => body(200, "image/svg+xml", FAVICON_SVG.into()),
        ("GET", "/api/scene") => body(
            200,
            "application/json",
            shared.scene_json.clone().into_bytes(),
        ),
        ("GET", "/api/state") => state(shared),
        ("GET", p) if p.starts_with("/api/camera/") => {
            camera(shared, p, query_u64(&request.query, "frame"))
        }
        ("GET", p) if p.starts_with("/api/mask/") => {
            mask(shared, p, query_u64(&request.query, "frame"))
        }
        ("POST", p) if p.starts_with("/api/") => {
            match check_token(shared, p, request.token.as_deref()) {
                Err(refusal) => refusal,
                Ok(()) => handle_control(
                    shared,
                    &p["/api/".len()..],
                    &request.body,
                    request.token.as_deref().unwrap_or(""),
                ),
            }
        }
        ("GET", _) => error(404, format!("{path}: no such page")),
        (method, _) => error(405, format!("{method} {path}: not allowed")),
    }
}

impl Shared {
    /// Per limit of the budget, how often it was hit (the link's and the GUI's).
    fn limit_counts(&self) -> std::collections::BTreeMap<&'static str, u64> {
        self.http_hits
            .counts()
            .into_iter()
            .chain(self.link.limit_counts())
            .collect()
    }
}

fn state(shared: &Shared) -> Reply {
    let view = lock(&shared.view).clone();
    let selection = shared.link.selection();
    let selected: Vec<u64> = view
        .targets
        .iter()
        .filter(|t| selection.contains(t.id))
        .map(|t| t.id)
        .collect();
    let value = json!({
        "view": &*view,
        "running": shared.controls.running(),
        "training": shared.controls.training(),
        "background": shared.controls.background(),
        "notice": *lock(&shared.notice),
        "safety": shared.link.safety(),
        "selection": selection,
        "selected": selected,
        "backend": shared.backend,
        "limits_hit": shared.limit_counts(),
    });
    json_reply(200, &value)
}

/// The GUI's request handling without its server: the `Host` check, the token check and
/// the routes, on an empty scene of `cameras` cameras, with a link of its own on a free
/// loopback port. For fuzzing the handling of whatever a client may send.
#[doc(hidden)]
pub struct Routes {
    shared: Arc<Shared>,
    _link: crate::link::LinkServer,
}

impl Routes {
    pub fn new(token: &str, cameras: usize) -> Result<Routes, crate::link::LinkError> {
        let link = crate::link::LinkServer::start(
            "127.0.0.1:0",
            crate::link::safety::SafetyConfig {
                robot_m: glam::DVec2::ZERO,
                radius_m: crate::link::safety::DEFAULT_RADIUS_M,
                watchdog_s: crate::link::safety::DEFAULT_WATCHDOG_S,
                token: token.into(),
            },
        )?;
        let shared = Arc::new(Shared {
            scene_json: "{}".into(),
            cameras,
            view: Mutex::new(Arc::new(FrameView::default())),
            images: Mutex::new(VecDeque::new()),
            notice: Mutex::new(None),
            controls: Arc::new(Controls::default()),
            link: link.handle(),
            backend: "cpu".into(),
            shutdown: AtomicBool::new(false),
            allowed_hosts: Vec::new(),
            http_hits: http::HttpHits::new(),
        });
        Ok(Routes {
            shared,
            _link: link,
        })
    }

    /// What the server answers to `request` arriving with `host`.
    pub fn answer(&self, host: Option<&str>, request: &Request) -> Reply {
        if !host.is_some_and(|h| http::host_allowed(h, &self.shared.allowed_hosts)) {
            return error(421, "Host does not name this machine");
        }
        if request.method == "POST"
            && let Err(refusal) = check_token(&self.shared, &request.path, request.token.as_deref())
        {
            return refusal;
        }
        answer(&self.shared, request)
    }
}
