//! The GUI's HTTP API end to end, on `serve` running a replayed synthetic scene: the page
//! and the state are served; camera frames decode at their camera's size; every control
//! needs the token and bad requests get clear errors; the per-target switch is the robot
//! link's selection; Stop pauses the tracker (and the watchdog stops the robot); training
//! the background from the GUI runs to the end and the tracker keeps its targets; a camera
//! that delivers nothing is named in the link's replies and marked in the GUI; training
//! with a person in view keeps them tracked (their pixels keep the previous model) and
//! revert brings the previous model back; the foreground masks, the per-target scores and
//! the ground truth with live metrics are served. The page in a real browser:
//! tests/gui_browser.rs.

mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use common::{Served, serve_config, synth};
use cuetrack::source::{FrameSet, FrameSource, SourceError};
use serde_json::{Value, json};

const TOKEN: &str = "gui-t0ken";

/// One HTTP/1.1 request; returns the status, the headers (lowercase names) and the body.
pub fn http(
    addr: SocketAddr,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: &[u8],
) -> (u16, Vec<(String, String)>, Vec<u8>) {
    let mut stream = TcpStream::connect(addr).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(20)))
        .unwrap();
    let mut head = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Length: {}\r\n",
        body.len()
    );
    if let Some(t) = token {
        head.push_str(&format!("X-Cuetrack-Token: {t}\r\n"));
    }
    head.push_str("\r\n");
    stream.write_all(head.as_bytes()).unwrap();
    stream.write_all(body).unwrap();
    let mut reply = Vec::new();
    stream.read_to_end(&mut reply).unwrap();
    let split = reply
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("a header block");
    let head = String::from_utf8_lossy(&reply[..split]).to_string();
    let mut lines = head.lines();
    let status = lines
        .next()
        .unwrap()
        .split(' ')
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    let headers = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_lowercase(), v.trim().to_string()))
        .collect();
    (status, headers, reply[split + 4..].to_vec())
}

fn get_json(addr: SocketAddr, path: &str) -> Value {
    let (status, _, body) = http(addr, "GET", path, None, b"");
    assert_eq!(status, 200, "{path}: {}", String::from_utf8_lossy(&body));
    serde_json::from_slice(&body).unwrap()
}

fn post(addr: SocketAddr, action: &str, token: Option<&str>, body: Value) -> (u16, Value) {
    let (status, _, reply) = http(
        addr,
        "POST",
        &format!("/api/{action}"),
        token,
        body.to_string().as_bytes(),
    );
    (status, serde_json::from_slice(&reply).unwrap())
}

/// One request on the robot link, skipping pushed safety events.
fn link_request(addr: SocketAddr, request: Value) -> Value {
    let stream = TcpStream::connect(addr).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let mut writer = stream.try_clone().unwrap();
    writer.write_all(format!("{request}\n").as_bytes()).unwrap();
    let mut reader = BufReader::new(stream);
    loop {
        let mut line = String::new();
        assert!(reader.read_line(&mut line).unwrap() > 0, "link closed");
        let v: Value = serde_json::from_str(&line).unwrap();
        if v["reply"] != "safety_event" {
            return v;
        }
    }
}

fn wait_for(what: &str, timeout: Duration, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A replay whose camera `lost` delivers nothing from frame set `from` on, and all but one
/// camera from frame set `all_but_one` on (the source then reports too few cameras, as
/// the live source does).
struct LosingCamera {
    inner: cuetrack::source::Replay,
    lost: usize,
    from: u64,
    all_but_one: u64,
}

impl FrameSource for LosingCamera {
    fn cameras(&self) -> &[String] {
        self.inner.cameras()
    }
    fn next_set(&mut self) -> Result<Option<FrameSet>, SourceError> {
        let mut set = self.inner.next_set()?;
        if let Some(set) = set.as_mut() {
            if set.index >= self.all_but_one {
                return Err(SourceError::TooFewCameras {
                    index: set.index,
                    available: 1,
                    cameras: set.images.len(),
                    reasons: "3 cameras unplugged".into(),
                });
            }
            if set.index >= self.from {
                set.images[self.lost] = None;
                set.missing[self.lost] = Some("stalled: no new frame for 0.6 s".into());
            }
        }
        Ok(set)
    }
    fn len_hint(&self) -> Option<u64> {
        None
    }
}

/// `serve` looping over `scene` (or `source`), the robot far away.
fn start(scene: &std::path::Path, source: Option<Box<dyn FrameSource>>) -> Served {
    let mut config = serve_config(scene, TOKEN);
    config.r#loop = true;
    config.robot.position_m = [100.0, 100.0];
    Served::start(config, source, Arc::new(AtomicBool::new(false)))
}

#[test]
fn the_gui_serves_views_and_guards_its_controls() {
    let (_dir, scene) = synth("pair-crossing", 7, 40);
    let run = start(&scene, None);
    let gui = run.gui;

    let (status, headers, page) = http(gui, "GET", "/", None, b"");
    assert_eq!(status, 200);
    assert!(headers.contains(&("content-type".into(), "text/html; charset=utf-8".into())));
    assert!(String::from_utf8_lossy(&page).contains("<script src=\"/app.js\">"));
    for asset in ["/app.js", "/style.css"] {
        assert_eq!(http(gui, "GET", asset, None, b"").0, 200, "{asset}");
    }
    let (status, headers, icon) = http(gui, "GET", "/favicon.svg", None, b"");
    assert_eq!(status, 200);
    assert!(headers.contains(&("content-type".into(), "image/svg+xml".into())));
    assert!(String::from_utf8_lossy(&icon).starts_with("<svg"));
    let scene_json = get_json(gui, "/api/scene");
    let cameras = scene_json["cameras"].as_array().unwrap().clone();
    assert_eq!(cameras.len(), 4);

    // Frame sets flow and someone is tracked.
    wait_for("a tracked target", Duration::from_secs(30), || {
        get_json(gui, "/api/state")["view"]["targets"]
            .as_array()
            .is_some_and(|t| !t.is_empty())
    });
    // Every camera's frame is a JPEG of that camera's size.
    for (i, camera) in cameras.iter().enumerate() {
        let (status, headers, jpeg) = http(gui, "GET", &format!("/api/camera/{i}.jpg"), None, b"");
        assert_eq!(status, 200);
        assert!(headers.iter().any(|(k, _)| k == "x-cuetrack-frame"));
        let image = image::load_from_memory_with_format(&jpeg, image::ImageFormat::Jpeg).unwrap();
        assert_eq!(image.width() as u64, camera["width_px"].as_u64().unwrap());
        assert_eq!(image.height() as u64, camera["height_px"].as_u64().unwrap());
    }
    // The image of the frame set the state names (one of the last few), or 410 once gone.
    let frame = get_json(gui, "/api/state")["view"]["frame"]
        .as_u64()
        .unwrap();
    let (status, headers, _) = http(
        gui,
        "GET",
        &format!("/api/camera/1.jpg?frame={frame}"),
        None,
        b"",
    );
    assert_eq!(status, 200);
    assert!(
        headers.contains(&("x-cuetrack-frame".into(), frame.to_string())),
        "{headers:?}"
    );
    wait_for("frame set 8", Duration::from_secs(30), || {
        get_json(gui, "/api/state")["view"]["frame"].as_u64() > Some(8)
    });
    assert_eq!(
        http(gui, "GET", "/api/camera/1.jpg?frame=0", None, b"").0,
        410
    );
    let (status, _, body) = http(gui, "GET", "/api/camera/4.jpg", None, b"");
    assert_eq!(status, 404, "{}", String::from_utf8_lossy(&body));
    // The foreground mask layer: a PNG of the camera's size with some foreground.
    for (i, camera) in cameras.iter().enumerate() {
        let (status, headers, png) = http(gui, "GET", &format!("/api/mask/{i}.png"), None, b"");
        assert_eq!(status, 200, "{}", String::from_utf8_lossy(&png));
        assert!(headers.contains(&("content-type".into(), "image/png".into())));
        let mask = image::load_from_memory_with_format(&png, image::ImageFormat::Png)
            .unwrap()
            .to_rgba8();
        assert_eq!(mask.width() as u64, camera["width_px"].as_u64().unwrap());
        assert_eq!(mask.height() as u64, camera["height_px"].as_u64().unwrap());
        assert!(mask.pixels().any(|p| p.0[3] > 0), "camera {i}: empty mask");
    }
    assert_eq!(http(gui, "GET", "/api/mask/4.png", None, b"").0, 404);
    assert_eq!(
        http(gui, "GET", "/api/mask/1.png?frame=0", None, b"").0,
        410
    );
    assert_eq!(http(gui, "GET", "/api/camera/x.png", None, b"").0, 404);
    assert_eq!(http(gui, "GET", "/nothing", None, b"").0, 404);
    assert_eq!(http(gui, "DELETE", "/api/state", None, b"").0, 405);

    // Controls need the token.
    let (status, reply) = post(gui, "stop", None, json!({}));
    assert_eq!(status, 403);
    assert!(
        reply["error"].as_str().unwrap().contains("control token"),
        "{reply}"
    );
    // An empty token field is no token, not a wrong one.
    let (status, reply) = post(gui, "stop", Some(""), json!({}));
    assert_eq!(status, 403);
    let message = reply["error"].as_str().unwrap();
    assert!(
        message.contains("needs the control token") && !message.contains("wrong"),
        "{reply}"
    );
    let (status, reply) = post(gui, "stop", Some("guess"), json!({}));
    assert_eq!(status, 403);
    assert!(
        reply["error"].as_str().unwrap().contains("wrong"),
        "{reply}"
    );
    assert_eq!(get_json(gui, "/api/state")["running"], true);
    // Bad bodies are named.
    let (status, _, body) = http(gui, "POST", "/api/train", Some(TOKEN), b"{not json");
    assert_eq!(status, 400);
    assert!(String::from_utf8_lossy(&body).contains("bad JSON"));
    let (status, reply) = post(gui, "train", Some(TOKEN), json!({"frames": 0}));
    assert_eq!(status, 400, "{reply}");
    assert!(
        reply["error"].as_str().unwrap().contains("frames 0"),
        "{reply}"
    );
    let (status, reply) = post(
        gui,
        "train",
        Some(TOKEN),
        json!({"frames": 5, "method": "mode"}),
    );
    assert_eq!(status, 400, "{reply}");
    let (status, reply) = post(gui, "select", Some(TOKEN), json!({"id": 1}));
    assert_eq!(status, 400, "{reply}");
    let big = vec![b' '; 70 * 1024];
    assert_eq!(http(gui, "POST", "/api/select", Some(TOKEN), &big).0, 413);
    assert_eq!(post(gui, "fly", Some(TOKEN), json!({})).0, 404);

    // The per-target switch is the link's selection.
    let id = get_json(gui, "/api/state")["view"]["targets"][0]["id"]
        .as_u64()
        .unwrap();
    let (status, reply) = post(
        gui,
        "select",
        Some(TOKEN),
        json!({"id": id, "selected": false}),
    );
    assert_eq!(status, 200, "{reply}");
    let targets = link_request(run.link, json!({"request": "targets"}));
    for t in targets["targets"].as_array().unwrap() {
        assert_eq!(t["selected"], t["id"].as_u64() != Some(id), "{targets}");
    }
    assert!(
        !get_json(gui, "/api/state")["selected"]
            .as_array()
            .unwrap()
            .contains(&json!(id))
    );
    // ... and the link's select is the GUI's.
    link_request(
        run.link,
        json!({"request": "select", "ids": "all", "token": TOKEN}),
    );
    assert!(
        get_json(gui, "/api/state")["selected"]
            .as_array()
            .unwrap()
            .contains(&json!(id))
    );

    // Stop pauses the tracker; the watchdog stops the robot; Start resumes.
    assert_eq!(post(gui, "stop", Some(TOKEN), json!({})).0, 200);
    std::thread::sleep(Duration::from_millis(400));
    let paused = get_json(gui, "/api/state");
    assert_eq!(paused["running"], false);
    assert_eq!(paused["safety"]["stop"], true, "{}", paused["safety"]);
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(
        get_json(gui, "/api/state")["view"]["frame"],
        paused["view"]["frame"],
        "no frame set while stopped"
    );
    assert_eq!(post(gui, "start", Some(TOKEN), json!({})).0, 200);
    wait_for("frames after Start", Duration::from_secs(10), || {
        get_json(gui, "/api/state")["view"]["frame"].as_u64() > paused["view"]["frame"].as_u64()
    });
    // With the area clear, the GUI's reset clears the latched stop.
    wait_for("a reset that clears", Duration::from_secs(10), || {
        post(gui, "reset", Some(TOKEN), json!({})).0 == 200
    });
    assert_eq!(get_json(gui, "/api/state")["safety"]["stop"], false);

    // Train the background from the next 8 frame sets; tracking goes on with its IDs.
    let before: Vec<u64> = ids(&get_json(gui, "/api/state"));
    let (status, reply) = post(gui, "train", Some(TOKEN), json!({"frames": 8}));
    assert_eq!(status, 200, "{reply}");
    let (status, reply) = post(gui, "train", Some(TOKEN), json!({"frames": 8}));
    assert_eq!(status, 409, "one training at a time: {reply}");
    wait_for("the training to finish", Duration::from_secs(60), || {
        let t = &get_json(gui, "/api/state")["training"];
        assert_ne!(t["state"], "failed", "{t}");
        t["state"] == "done"
    });
    assert_eq!(get_json(gui, "/api/state")["training"]["frames"], 8);
    let after = ids(&get_json(gui, "/api/state"));
    assert!(
        before.iter().any(|id| after.contains(id)),
        "targets kept across the new background: {before:?} -> {after:?}"
    );
    let summary = run.finish();
    assert!(summary.frame_sets > 10);
}

fn ids(state: &Value) -> Vec<u64> {
    state["view"]["targets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["id"].as_u64().unwrap())
        .collect()
}

#[test]
fn a_lost_camera_is_named_in_the_link_and_marked_in_the_gui() {
    let (_dir, scene) = synth("single", 3, 20);
    let rig = cuetrack::rig::Rig::load(&scene.join("rig.toml")).unwrap();
    let lost_name = rig.cameras()[2].name().to_string();
    let source = LosingCamera {
        inner: cuetrack::source::Replay::open(&scene, &rig, true).unwrap(),
        lost: 2,
        from: 5,
        all_but_one: 15,
    };
    let run = start(&scene, Some(Box::new(source)));
    wait_for("frame set 6", Duration::from_secs(30), || {
        get_json(run.gui, "/api/state")["view"]["frame"].as_u64() >= Some(6)
    });
    let targets = link_request(run.link, json!({"request": "targets"}));
    assert_eq!(targets["cameras_live"], 3, "{targets}");
    assert_eq!(targets["cameras_lost"], json!([lost_name]), "{targets}");
    assert_eq!(
        targets["camera_faults"],
        json!([format!("{lost_name}: stalled: no new frame for 0.6 s")]),
        "the link says why"
    );
    let state = get_json(run.gui, "/api/state");
    assert_eq!(
        state["view"]["cameras_live"],
        json!([true, true, false, true])
    );
    assert_eq!(
        state["view"]["cameras_missing"][2], "stalled: no new frame for 0.6 s",
        "the GUI says why"
    );
    let (status, _, body) = http(run.gui, "GET", "/api/camera/2.jpg", None, b"");
    assert_eq!(status, 503, "{}", String::from_utf8_lossy(&body));
    assert_eq!(http(run.gui, "GET", "/api/camera/1.jpg", None, b"").0, 200);
    assert_eq!(state["notice"], Value::Null);
    // All but one lost: no frame set, the GUI says why, the watchdog stops the robot.
    wait_for(
        "the too-few-cameras notice",
        Duration::from_secs(30),
        || get_json(run.gui, "/api/state")["notice"].is_string(),
    );
    let state = get_json(run.gui, "/api/state");
    let notice = state["notice"].as_str().unwrap();
    assert!(notice.contains("only 1 of 4 cameras"), "{notice}");
    assert!(notice.contains("unplugged"), "{notice}");
    std::thread::sleep(Duration::from_millis(300));
    let safety = link_request(run.link, json!({"request": "safety"}));
    assert_eq!(safety["stop"], true, "{safety}");
    run.finish();
}

#[test]
fn binding_beyond_this_machine_needs_allow_remote() {
    let (_dir, scene) = synth("single", 3, 2);
    let mut config = serve_config(&scene, TOKEN);
    config.gui = "0.0.0.0:0".into();
    let stop = Arc::new(AtomicBool::new(false));
    let err = cuetrack::serve::run(&config, None, stop, |_| {}).unwrap_err();
    assert!(err.to_string().contains("--allow-remote"), "{err}");
    assert!(cuetrack::gui::is_loopback("127.0.0.1:8080"));
    assert!(cuetrack::gui::is_loopback("[::1]:8080"));
    assert!(!cuetrack::gui::is_loopback("0.0.0.0:8080"));
}

/// Random requests (seeded): odd paths, methods, tokens and bodies, and raw garbage on the
/// socket. Every HTTP reply is a status the API documents, never a server error; the
/// server answers normally afterwards and the system is unchanged where no valid token was
/// given.
#[test]
fn random_requests_get_clear_replies_and_change_nothing_without_the_token() {
    use rand::{Rng, SeedableRng};
    let (_dir, scene) = synth("single", 3, 10);
    let run = start(&scene, None);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2026);
    let paths = [
        "/",
        "/api/state",
        "/api/scene",
        "/api/camera/0.jpg",
        "/api/camera/",
        "/api/camera/99.jpg",
        "/api/camera/-1.jpg",
        "/api/start",
        "/api/stop",
        "/api/train",
        "/api/reset",
        "/api/select",
        "/api/revert-background",
        "/api/mask/0.png",
        "/api/mask/7.png",
        "/favicon.svg",
        "/api/../etc/passwd",
        "/api/state?x=%00",
        "/app.js",
    ];
    let bodies: [&[u8]; 8] = [
        b"",
        b"{}",
        b"{\"frames\": -3}",
        b"{\"frames\": 1e40}",
        b"{\"id\": 18446744073709551615, \"selected\": true}",
        b"{\"ids\": \"none\"}",
        b"[1,2,3]",
        b"\xff\xfe\x00garbage",
    ];
    for _ in 0..300 {
        let method = ["GET", "POST", "PUT", "HEAD"][rng.random_range(0..4)];
        let mut path = paths[rng.random_range(0..paths.len())].to_string();
        if rng.random_bool(0.3) {
            path.push_str(&format!("{}", rng.random::<u32>()));
        }
        let token = match rng.random_range(0..3) {
            0 => None,
            1 => Some("wrong"),
            _ => Some("also-wrong-but-longer-than-the-real-one"),
        };
        let body = bodies[rng.random_range(0..bodies.len())];
        let (status, _, _) = http(run.gui, method, &path, token, body);
        assert!(
            [200, 400, 403, 404, 405, 410, 503].contains(&status),
            "{method} {path}: {status}"
        );
    }
    for garbage in [
        &b"\x00\x01\x02\r\n\r\n"[..],
        b"GET\r\n\r\n",
        b"POST /api/stop HTTP/9.9\r\n\r\n",
    ] {
        let mut s = TcpStream::connect(run.gui).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let _ = s.write_all(garbage);
        let mut reply = Vec::new();
        let _ = s.read_to_end(&mut reply);
    }
    let state = get_json(run.gui, "/api/state");
    assert_eq!(
        state["running"], true,
        "no control went through without the token"
    );
    assert_eq!(state["selection"], "all");
    assert_eq!(state["training"]["state"], "idle");
    assert_eq!(state["background"]["source"], "initial");
    run.finish();
}

/// A scene of one person who stands (nearly) still: the case in which a background trained
/// from the frames absorbs the person, unless their pixels are masked.
/// Returns the scenario's folder, the render's folder and the rendered scene.
fn standing_scene(frames: u32) -> (tempfile::TempDir, tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("standing.toml");
    std::fs::write(
        &scenario,
        "name = \"standing\"\n[people]\nstart_inside = 1\nspeed_m_s = [0.05, 0.05]\npause_probability = 1.0\npause_s = [60.0, 60.0]\n",
    )
    .unwrap();
    let (render_dir, scene) = synth(scenario.to_str().unwrap(), 5, frames);
    (dir, render_dir, scene)
}

fn background(state: &Value) -> Value {
    state["background"].clone()
}

/// Training from the GUI while a person stands in view: the pixels the person covers keep
/// the previous model, so the person stays tracked under the same ID and no ghost appears;
/// revert brings back the previous model (same fingerprint) and is refused when there is
/// nothing to revert. With the scene's ground truth, the state carries the truth and the
/// live metrics.
#[test]
fn training_with_a_person_in_view_keeps_them_tracked_and_revert_restores_the_model() {
    let (_scenario, _render, scene) = standing_scene(60);
    let mut config = serve_config(&scene, TOKEN);
    config.r#loop = true;
    config.robot.position_m = [100.0, 100.0];
    config.ground_truth = Some(scene.join("gt.csv"));
    let run = Served::start(config, None, Arc::new(AtomicBool::new(false)));
    let gui = run.gui;

    let initial = background(&get_json(gui, "/api/state"));
    assert_eq!(initial["source"], "initial", "{initial}");
    assert_eq!(initial["can_revert"], false);
    // Nothing to revert yet; and revert is a control like any other.
    let (status, reply) = post(gui, "revert-background", Some(TOKEN), json!({}));
    assert_eq!(status, 409, "{reply}");
    assert!(
        reply["error"]
            .as_str()
            .unwrap()
            .contains("no previous background"),
        "{reply}"
    );
    assert_eq!(post(gui, "revert-background", None, json!({})).0, 403);
    assert_eq!(
        post(gui, "revert-background", Some("guess"), json!({})).0,
        403
    );

    wait_for(
        "the person tracked for a while",
        Duration::from_secs(30),
        || {
            let state = get_json(gui, "/api/state");
            ids(&state).len() == 1 && state["view"]["frame"].as_u64() >= Some(20)
        },
    );
    let state = get_json(gui, "/api/state");
    let id = ids(&state)[0];
    // The truth and the live metrics.
    let truth = &state["view"]["truth"];
    assert_eq!(truth["frames_per_loop"], 60, "{truth}");
    assert_eq!(
        truth["frame_in_loop"].as_u64().unwrap(),
        state["view"]["frame"].as_u64().unwrap() % 60
    );
    assert_eq!(truth["people"].as_array().unwrap().len(), 1, "{truth}");
    assert!(truth["score"]["mota"].as_f64().unwrap() > 0.5, "{truth}");
    assert!(truth["score"]["idf1"].as_f64().unwrap() > 0.5, "{truth}");
    // The per-target scores of `run --json-out`.
    let target = &state["view"]["targets"][0];
    for key in ["likelihood", "bhattacharyya", "fill", "support"] {
        assert!(target[key].as_f64().is_some(), "{key}: {target}");
    }
    assert!(
        target["cue_scores"]["colour"].as_f64().unwrap() > 0.5,
        "{target}"
    );

    // Train from 20 frame sets with the person standing there.
    let (status, reply) = post(gui, "train", Some(TOKEN), json!({"frames": 20}));
    assert_eq!(status, 200, "{reply}");
    let (status, reply) = post(gui, "revert-background", Some(TOKEN), json!({}));
    assert_eq!(status, 409, "no revert while training: {reply}");
    wait_for("the training to finish", Duration::from_secs(60), || {
        let t = &get_json(gui, "/api/state")["training"];
        assert_ne!(t["state"], "failed", "{t}");
        t["state"] == "done"
    });
    let trained = background(&get_json(gui, "/api/state"));
    assert_eq!(trained["source"], "trained", "{trained}");
    assert_eq!(trained["frames"], 20);
    assert_eq!(trained["can_revert"], true);
    assert_ne!(trained["fingerprint"], initial["fingerprint"]);
    // The person is in every camera's view: each kept part of the previous model.
    let kept = trained["kept_percent"].as_array().unwrap();
    assert_eq!(kept.len(), 4);
    for k in kept {
        let k = k.as_f64().unwrap();
        assert!(k > 0.5 && k < 50.0, "kept {kept:?}");
    }
    // 50 frame sets (2 s) on: the same person, the same ID, nobody else.
    let done_at = get_json(gui, "/api/state")["view"]["frame"]
        .as_u64()
        .unwrap();
    wait_for("50 frame sets", Duration::from_secs(30), || {
        let state = get_json(gui, "/api/state");
        assert_eq!(ids(&state), vec![id], "after training: {}", state["view"]);
        state["view"]["frame"].as_u64().unwrap() > done_at + 50
    });

    // Revert: the previous model is back.
    let (status, reply) = post(gui, "revert-background", Some(TOKEN), json!({}));
    assert_eq!(status, 200, "{reply}");
    wait_for("the revert", Duration::from_secs(10), || {
        background(&get_json(gui, "/api/state"))["source"] == "reverted"
    });
    let reverted = background(&get_json(gui, "/api/state"));
    assert_eq!(
        reverted["fingerprint"], initial["fingerprint"],
        "{reverted}"
    );
    assert_eq!(reverted["frames"], initial["frames"]);
    assert_eq!(reverted["can_revert"], false);
    assert_eq!(
        post(gui, "revert-background", Some(TOKEN), json!({})).0,
        409,
        "one level of revert"
    );
    assert_eq!(ids(&get_json(gui, "/api/state")), vec![id]);
    run.finish();
}

/// With `restart_each_pass` (the demo's choice), every pass of a looping replay tracks as
/// one run of the input does: the live score of a finished pass is that of `run` and
/// `eval` on the scene. Without it, the targets of the pass before linger into the next.
#[test]
fn each_pass_of_a_restarting_loop_scores_as_one_run_of_the_input() {
    let (_dir, scene) = synth("pair-crossing", 21, 40);
    let tracks = scene.join("once.csv");
    common::run(&scene, &tracks, &[]);
    let once = common::metrics(&scene, &tracks);
    let last_pass = |restart: bool| {
        let mut config = serve_config(&scene, TOKEN);
        config.r#loop = true;
        config.restart_each_pass = restart;
        config.realtime = false;
        config.robot.position_m = [100.0, 100.0];
        config.ground_truth = Some(scene.join("gt.csv"));
        let run = Served::start(config, None, Arc::new(AtomicBool::new(false)));
        let mut pass = Value::Null;
        wait_for("the second pass scored", Duration::from_secs(120), || {
            let truth = get_json(run.gui, "/api/state")["view"]["truth"].clone();
            pass = truth["last_pass"].clone();
            truth["pass"].as_u64() >= Some(3)
        });
        run.finish();
        pass
    };
    let restarting = last_pass(true);
    let mota = |v: &Value| v["mota"].as_f64().unwrap();
    assert!(
        (mota(&restarting) - once["mota"].as_f64().unwrap()).abs() <= 0.02,
        "a pass {restarting} against one run {once}"
    );
    assert_eq!(restarting["false_positives"], once["false_positives"]);
    let lingering = last_pass(false);
    eprintln!("one run: {once}\na pass, restarting: {restarting}\na pass, lingering: {lingering}");
    assert!(
        lingering["false_positives"].as_u64() > restarting["false_positives"].as_u64(),
        "without restarts the last pass's targets linger: {lingering}"
    );
}
