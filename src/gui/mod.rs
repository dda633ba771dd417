//! The web GUI: an HTTP server inside the tracker process (default `127.0.0.1:8080`) with
//! its page embedded in the binary. It shows every camera with the targets' projected
//! boxes, the floor from above (area, targets, trails, occupancy map), a 3D view of the
//! scene, the frame rate and stage timings and the safety state; its controls start and
//! stop the tracker, train the background, reset a latched safety stop and select targets
//! for the robot (the link's selection).
//!
//! Viewing needs nothing; every request that changes the system needs the control token
//! (header `X-Cuetrack-Token`), the same one the robot link's `reset` takes.
//!
//! Endpoints: `GET /` (the page), `GET /api/scene` (fixed: cameras, area, robot),
//! `GET /api/state` (the latest frame set, the controls' state, the safety state and the
//! selection), `GET /api/camera/<index>.jpg[?frame=N]` (that camera's image of frame set
//! N, one of the last few, or of the latest),
//! `POST /api/{start,stop,train,reset,select}` (JSON bodies, see [`handle_control`]).

pub mod controls;
pub mod view;

use std::collections::VecDeque;
use std::io::Read;
use std::net::{SocketAddr, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use image::RgbImage;
use serde::Deserialize;
use serde_json::json;

use crate::background::Method;
use crate::link::LinkHandle;
use crate::link::protocol::Selection;
use crate::sync::lock;
pub use controls::{Controls, TrainRefusal, TrainRequest, Training};
pub use view::{FrameView, SceneView, ViewBuilder};

/// The GUI's default address: this machine only.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8080";
/// Threads answering HTTP requests.
const WORKERS: usize = 4;
/// Largest request body read.
const MAX_BODY_BYTES: usize = 64 * 1024;
/// JPEG quality of the camera views.
const JPEG_QUALITY: u8 = 80;
/// How often idle workers look for shutdown.
const POLL: Duration = Duration::from_millis(50);
/// The header that carries the control token.
pub const TOKEN_HEADER: &str = "X-Cuetrack-Token";

const INDEX_HTML: &str = include_str!("web/index.html");
const APP_JS: &str = include_str!("web/app.js");
const STYLE_CSS: &str = include_str!("web/style.css");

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

/// One frame set's images and their JPEG encodings (made on first request).
struct Images {
    frame: u64,
    images: Vec<Option<Arc<RgbImage>>>,
    jpegs: Vec<Option<Arc<Vec<u8>>>>,
}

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
}

/// The running GUI server. Dropping it (or [`GuiServer::shutdown`]) stops its threads.
pub struct GuiServer {
    shared: Arc<Shared>,
    server: Arc<tiny_http::Server>,
    addr: SocketAddr,
    threads: Vec<JoinHandle<()>>,
}

impl GuiServer {
    pub fn start(
        addr: &str,
        scene: &SceneView,
        controls: Arc<Controls>,
        link: LinkHandle,
        backend: String,
    ) -> Result<GuiServer, GuiError> {
        let server = tiny_http::Server::http(addr).map_err(|e| GuiError::Bind {
            addr: addr.to_string(),
            message: e.to_string(),
        })?;
        let local = server.server_addr().to_ip().ok_or_else(|| GuiError::Bind {
            addr: addr.to_string(),
            message: "not an IP address".into(),
        })?;
        let server = Arc::new(server);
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
        });
        let threads = (0..WORKERS)
            .map(|_| {
                let (server, shared) = (server.clone(), shared.clone());
                std::thread::spawn(move || {
                    while !shared.shutdown.load(Ordering::Relaxed) {
                        match server.recv_timeout(POLL) {
                            Ok(Some(request)) => answer(&shared, request),
                            Ok(None) => {}
                            Err(e) => {
                                tracing::warn!("GUI: {e}");
                                std::thread::sleep(POLL);
                            }
                        }
                    }
                })
            })
            .collect();
        tracing::info!("GUI on http://{local}/");
        Ok(GuiServer {
            shared,
            server,
            addr: local,
            threads,
        })
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// A new frame set: its view and its images (one per rig camera, `None` where lost).
    pub fn publish(&self, view: FrameView, images: Vec<Option<Arc<RgbImage>>>) {
        let frame = view.frame;
        *lock(&self.shared.view) = Arc::new(view);
        let mut kept = lock(&self.shared.images);
        if kept.len() >= KEPT_FRAME_SETS {
            kept.pop_front();
        }
        kept.push_back(Images {
            frame,
            jpegs: vec![None; images.len()],
            images,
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
        self.server.unblock();
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

impl Drop for GuiServer {
    fn drop(&mut self) {
        self.stop();
    }
}

type Reply = tiny_http::Response<std::io::Cursor<Vec<u8>>>;

/// Adds a header (names and values here are ASCII constants or numbers, always valid).
fn with_header(reply: Reply, name: &str, value: &str) -> Reply {
    match tiny_http::Header::from_bytes(name.as_bytes(), value.as_bytes()) {
        Ok(h) => reply.with_header(h),
        Err(()) => reply,
    }
}

fn body(status: u16, content_type: &str, data: Vec<u8>) -> Reply {
    // Whole bodies with a Content-Length (tiny_http would chunk those over 32 KiB).
    let reply = tiny_http::Response::from_data(data)
        .with_status_code(status)
        .with_chunked_threshold(usize::MAX);
    with_header(
        with_header(reply, "Content-Type", content_type),
        "Cache-Control",
        "no-store",
    )
}

fn json_reply(status: u16, value: &serde_json::Value) -> Reply {
    body(status, "application/json", value.to_string().into_bytes())
}

fn error(status: u16, message: impl Into<String>) -> Reply {
    json_reply(status, &json!({ "error": message.into() }))
}

fn answer(shared: &Shared, mut request: tiny_http::Request) {
    let url = request.url().to_string();
    let path = url.split('?').next().unwrap_or("").to_string();
    let reply = match (request.method(), path.as_str()) {
        (tiny_http::Method::Get, "/" | "/index.html") => {
            body(200, "text/html; charset=utf-8", INDEX_HTML.into())
        }
        (tiny_http::Method::Get, "/app.js") => {
            body(200, "text/javascript; charset=utf-8", APP_JS.into())
        }
        (tiny_http::Method::Get, "/style.css") => {
            body(200, "text/css; charset=utf-8", STYLE_CSS.into())
        }
        (tiny_http::Method::Get, "/api/scene") => body(
            200,
            "application/json",
            shared.scene_json.clone().into_bytes(),
        ),
        (tiny_http::Method::Get, "/api/state") => state(shared),
        (tiny_http::Method::Get, p) if p.starts_with("/api/camera/") => {
            camera(shared, p, query_u64(&url, "frame"))
        }
        (tiny_http::Method::Post, p) if p.starts_with("/api/") => {
            let token = request
                .headers()
                .iter()
                .find(|h| h.field.equiv(TOKEN_HEADER))
                .map(|h| h.value.as_str().to_string());
            let mut text = String::new();
            let read = request
                .as_reader()
                .take(MAX_BODY_BYTES as u64 + 1)
                .read_to_string(&mut text);
            match (read, token) {
                (Err(e), _) => error(400, format!("{path}: cannot read the body: {e}")),
                _ if text.len() > MAX_BODY_BYTES => {
                    error(413, format!("{path}: body over {MAX_BODY_BYTES} bytes"))
                }
                (_, None) => error(
                    403,
                    format!(
                        "{path}: changing the system needs the control token (header {TOKEN_HEADER})"
                    ),
                ),
                (_, Some(t)) if !shared.link.token_matches(&t) => {
                    error(403, format!("{path}: wrong control token"))
                }
                (Ok(_), Some(t)) => handle_control(shared, &p["/api/".len()..], &text, &t),
            }
        }
        (tiny_http::Method::Get, _) => error(404, format!("{path}: no such page")),
        (method, _) => error(405, format!("{method} {path}: not allowed")),
    };
    if let Err(e) = request.respond(reply) {
        tracing::debug!("GUI: {path}: reply not sent: {e}");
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
        "notice": *lock(&shared.notice),
        "safety": shared.link.safety(),
        "selection": selection,
        "selected": selected,
        "backend": shared.backend,
    });
    json_reply(200, &value)
}

/// The value of `key=<u64>` in the URL's query, if present and a number.
fn query_u64(url: &str, key: &str) -> Option<u64> {
    let (_, query) = url.split_once('?')?;
    query
        .split('&')
        .find_map(|kv| kv.strip_prefix(key)?.strip_prefix('='))
        .and_then(|v| v.parse().ok())
}

/// Camera `index`'s image of frame set `frame` (default: the latest).
fn camera(shared: &Shared, path: &str, frame: Option<u64>) -> Reply {
    let name = &path["/api/camera/".len()..];
    let Some(index) = name
        .strip_suffix(".jpg")
        .and_then(|i| i.parse::<usize>().ok())
    else {
        return error(404, format!("{path}: expected /api/camera/<index>.jpg"));
    };
    if index >= shared.cameras {
        return error(
            404,
            format!("{path}: no camera {index} (the rig has {})", shared.cameras),
        );
    }
    let found = {
        let kept = lock(&shared.images);
        let set = match frame {
            Some(f) => kept.iter().find(|s| s.frame == f),
            None => kept.back(),
        };
        set.map(|s| {
            (
                s.images.get(index).cloned().flatten(),
                s.jpegs.get(index).cloned().flatten(),
                s.frame,
            )
        })
    };
    let Some((image, cached, frame)) = found else {
        return match frame {
            Some(f) => error(410, format!("{path}: frame set {f} is no longer kept")),
            None => error(503, format!("camera {index}: no frame set yet")),
        };
    };
    let jpeg = match (cached, image) {
        (Some(jpeg), _) => jpeg,
        (None, Some(image)) => {
            let mut data = Vec::new();
            let encoder =
                image::codecs::jpeg::JpegEncoder::new_with_quality(&mut data, JPEG_QUALITY);
            if let Err(e) = image.write_with_encoder(encoder) {
                return error(500, format!("{path}: cannot encode: {e}"));
            }
            let data = Arc::new(data);
            let mut kept = lock(&shared.images);
            if let Some(entry) = kept
                .iter_mut()
                .find(|s| s.frame == frame)
                .and_then(|s| s.jpegs.get_mut(index))
            {
                *entry = Some(data.clone());
            }
            data
        }
        (None, None) => {
            return error(
                503,
                format!("camera {index}: no frame in frame set {frame} (camera lost)"),
            );
        }
    };
    with_header(
        body(200, "image/jpeg", jpeg.as_ref().clone()),
        "X-Cuetrack-Frame",
        &frame.to_string(),
    )
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TrainBody {
    frames: usize,
    /// "median" (default: people may pass through) or "mean-spread".
    #[serde(default)]
    method: Option<Method>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SelectBody {
    /// Select or deselect one target...
    #[serde(default)]
    id: Option<u64>,
    #[serde(default)]
    selected: Option<bool>,
    /// ...or set the whole selection ("all" or a list of IDs).
    #[serde(default)]
    ids: Option<Selection>,
}

/// The controls. `start`, `stop`, `reset`: no body needed. `train`:
/// `{"frames": N, "method": "median"|"mean-spread"}` (median by default: people may pass
/// through). `select`: `{"id": 3, "selected": false}` or `{"ids": "all"}` /
/// `{"ids": [1, 4]}`; switching one target off while all are selected selects every
/// other current target explicitly (new targets are then not selected until chosen).
fn handle_control(shared: &Shared, action: &str, text: &str, token: &str) -> Reply {
    let parse = |text: &str| -> Result<serde_json::Value, String> {
        if text.trim().is_empty() {
            Ok(json!({}))
        } else {
            serde_json::from_str(text).map_err(|e| format!("{action}: bad JSON body: {e}"))
        }
    };
    let value = match parse(text) {
        Ok(v) => v,
        Err(e) => return error(400, e),
    };
    match action {
        "start" => {
            shared.controls.set_running(true);
            json_reply(200, &json!({ "running": true }))
        }
        "stop" => {
            shared.controls.set_running(false);
            json_reply(200, &json!({ "running": false }))
        }
        "reset" => match shared.link.reset(token) {
            Ok(state) => json_reply(200, &json!({ "safety": state })),
            Err(e) => error(409, e.to_string()),
        },
        "train" => {
            let train: TrainBody = match serde_json::from_value(value) {
                Ok(t) => t,
                Err(e) => return error(400, format!("train: {e}")),
            };
            match shared.controls.request_training(TrainRequest {
                frames: train.frames,
                method: train.method.unwrap_or(Method::Median),
            }) {
                Ok(()) => json_reply(200, &json!({ "training": shared.controls.training() })),
                Err(e @ TrainRefusal::Frames(_)) => error(400, format!("train: {e}")),
                Err(e @ TrainRefusal::Busy) => error(409, format!("train: {e}")),
            }
        }
        "select" => {
            let select: SelectBody = match serde_json::from_value(value) {
                Ok(s) => s,
                Err(e) => return error(400, format!("select: {e}")),
            };
            let selection = match (select.id, select.selected, select.ids) {
                (None, None, Some(ids)) => ids,
                (Some(id), Some(on), None) => {
                    let current: Vec<u64> =
                        lock(&shared.view).targets.iter().map(|t| t.id).collect();
                    let mut ids: Vec<u64> = match shared.link.selection() {
                        Selection::All(_) => current,
                        Selection::Ids(ids) => ids,
                    };
                    ids.retain(|&i| i != id);
                    if on {
                        ids.push(id);
                    }
                    ids.sort_unstable();
                    Selection::Ids(ids)
                }
                _ => {
                    return error(
                        400,
                        "select: give {\"id\": N, \"selected\": true|false} or {\"ids\": \"all\"|[...]}",
                    );
                }
            };
            shared.link.set_selection(selection.clone());
            json_reply(200, &json!({ "selection": selection }))
        }
        other => error(404, format!("/api/{other}: no such control")),
    }
}
