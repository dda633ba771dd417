//! The robot link over real loopback sockets: polls, selection, subscriptions, the safety
//! stop pushed to every connection at once, the watchdog, a reset without the token, bad
//! input (an error reply and the connection stays; an over-long line closes it), and a
//! client that never reads, which must not hold up the others.

use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

use cuetrack::link::protocol::{BackgroundState, CameraHealth, CueWeight, HealthState, SceneInfo};
use cuetrack::link::safety::SafetyConfig;
use cuetrack::link::{LinkServer, Snapshot, TargetSnapshot};
use cuetrack::rating::Class;
use glam::DVec2;
use serde_json::Value;

const TOKEN: &str = "let-me-reset";

fn server() -> LinkServer {
    LinkServer::start(
        "127.0.0.1:0",
        SafetyConfig {
            robot_m: DVec2::ZERO,
            radius_m: 2.0,
            watchdog_s: 0.2,
            token: TOKEN.into(),
        },
    )
    .unwrap()
}

fn snapshot(frame: u64, people: &[(u64, f64)]) -> Snapshot {
    Snapshot {
        frame,
        timestamp_s: frame as f64 / 25.0,
        cameras_live: 4,
        cameras_lost: Vec::new(),
        camera_faults: Vec::new(),
        targets: people
            .iter()
            .map(|&(id, x)| TargetSnapshot {
                id,
                position_m: [x, 0.5, 0.0],
                velocity_m_s: [0.1, 0.0, 0.0],
                visible_cameras: ["north-west", "north-east", "south-east"]
                    .map(String::from)
                    .to_vec(),
            })
            .collect(),
        cues: [(
            "north-west".to_string(),
            [(
                "motion".to_string(),
                CueWeight {
                    class: Some(Class::Bad),
                    weight: 0.0,
                },
            )]
            .into(),
        )]
        .into(),
        background: [
            (
                "north-west".to_string(),
                Some(BackgroundState {
                    updated: 0.001,
                    waiting: 0.02,
                    local_light: 0.25,
                    local_light_px: Some([32, 64, 320, 256]),
                }),
            ),
            ("north-east".to_string(), None),
        ]
        .into(),
        camera_health: ["north-east", "north-west", "south-east", "south-west"]
            .map(|c| (c.to_string(), health(HealthState::Ok)))
            .into(),
    }
}

fn health(state: HealthState) -> CameraHealth {
    let drifted = state == HealthState::Drifted;
    CameraHealth {
        state,
        reason: drifted.then(|| "its image has moved 17.5 px".to_string()),
        moved_px: Some(if drifted { 17.5 } else { 0.1 }),
        turn_deg: Some(if drifted { [-1.0, 2.0, 0.0] } else { [0.0; 3] }),
        steadied: drifted,
        residual_px: None,
        offset_px: None,
        samples: 0,
    }
}

struct Client {
    writer: TcpStream,
    reader: BufReader<TcpStream>,
}

impl Client {
    fn connect(server: &LinkServer) -> Client {
        let stream = TcpStream::connect(server.local_addr()).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        let mut c = Client {
            writer: stream.try_clone().unwrap(),
            reader: BufReader::new(stream),
        };
        // Every connection is told the safety state first.
        let first = c.next();
        assert_eq!(first["reply"], "safety_event", "{first}");
        c
    }

    fn send(&mut self, line: &str) {
        self.writer.write_all(line.as_bytes()).unwrap();
        self.writer.write_all(b"\n").unwrap();
    }

    fn next(&mut self) -> Value {
        let mut line = String::new();
        let n = self.reader.read_line(&mut line).unwrap();
        assert!(n > 0, "connection closed");
        serde_json::from_str(&line).unwrap()
    }

    /// The next line whose `reply` is `kind`, skipping pushed events of other kinds.
    fn next_of(&mut self, kind: &str) -> Value {
        loop {
            let v = self.next();
            if v["reply"] == kind {
                return v;
            }
        }
    }

    fn ask(&mut self, line: &str, kind: &str) -> Value {
        self.send(line);
        self.next_of(kind)
    }
}

#[test]
fn polls_selection_and_subscriptions() {
    let s = server();
    s.publish(snapshot(1, &[(1, 4.0), (2, 6.0)]));
    let mut a = Client::connect(&s);
    let v = a.ask(r#"{"request":"targets","seq":9}"#, "targets");
    assert_eq!(v["seq"], 9);
    assert_eq!(v["frame"], 1);
    assert_eq!(v["targets"].as_array().unwrap().len(), 2);
    assert_eq!(v["targets"][0]["position_m"][0], 4.0);
    assert_eq!(v["targets"][0]["visible_cameras"][2], "south-east");
    assert_eq!(v["timestamp_s"], 0.04, "capture times to the microsecond");
    assert_eq!(v["targets"][1]["selected"], true);
    // The cues' ratings per camera: a dropped cue has weight 0.
    assert_eq!(v["cues"]["north-west"]["motion"]["class"], "bad");
    assert_eq!(v["cues"]["north-west"]["motion"]["weight"], 0.0);
    assert_eq!(v["background"]["north-west"]["local_light"], 0.25);
    assert_eq!(
        v["background"]["north-west"]["local_light_px"],
        serde_json::json!([32, 64, 320, 256])
    );
    assert!(v["background"]["north-east"].is_null());
    // Selection is shared: another connection sees it.
    let mut b = Client::connect(&s);
    // Changing the selection changes the system: it needs the token.
    let refused = b.ask(r#"{"request":"select","ids":[1]}"#, "error");
    assert!(
        refused["message"].as_str().unwrap().contains("token"),
        "{refused}"
    );
    let refused = b.ask(r#"{"request":"select","ids":[1],"token":"guess"}"#, "error");
    assert!(
        refused["message"]
            .as_str()
            .unwrap()
            .contains("wrong control token"),
        "{refused}"
    );
    assert_eq!(s.selection(), cuetrack::link::protocol::Selection::all());
    b.ask(
        &format!(r#"{{"request":"select","ids":[2],"token":"{TOKEN}"}}"#),
        "selected",
    );
    let v = a.ask(r#"{"request":"targets","selected_only":true}"#, "targets");
    let ids: Vec<u64> = v["targets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["id"].as_u64().unwrap())
        .collect();
    assert_eq!(ids, vec![2]);
    assert_eq!(
        s.selection(),
        cuetrack::link::protocol::Selection::Ids(vec![2])
    );
    // A subscription at 20 ms pushes about 50 per second.
    a.ask(r#"{"request":"subscribe","interval_ms":20}"#, "subscribed");
    let started = Instant::now();
    for _ in 0..10 {
        let v = a.next_of("targets");
        assert_eq!(v["frame"], 1);
    }
    let took = started.elapsed();
    assert!(
        took >= Duration::from_millis(150) && took < Duration::from_millis(1500),
        "{took:?}"
    );
}

#[test]
fn the_stop_reaches_every_connection_at_once_and_latches() {
    let s = server();
    s.publish(snapshot(1, &[(5, 6.0)]));
    let mut a = Client::connect(&s);
    let mut b = Client::connect(&s);
    // Starts stopped ("no frame set yet"); the area is clear, so a reset with the token
    // clears it, and every connection hears of it.
    let v = a.ask(r#"{"request":"reset","token":"nope"}"#, "error");
    assert!(v["message"].as_str().unwrap().contains("token"), "{v}");
    let v = a.ask(
        &format!(r#"{{"request":"reset","token":"{TOKEN}"}}"#),
        "reset",
    );
    assert_eq!(v["stop"], false, "{v}");
    assert_eq!(b.next_of("safety_event")["stop"], false);
    // Keep the watchdog fed while the person walks in.
    let mut frame = 2;
    for x in [4.0, 3.0, 2.2] {
        s.publish(snapshot(frame, &[(5, x)]));
        frame += 1;
    }
    let crossed = Instant::now();
    s.publish(snapshot(frame, &[(5, 1.8)]));
    for c in [&mut a, &mut b] {
        let v = c.next_of("safety_event");
        assert_eq!(v["stop"], true, "{v}");
        assert!(v["reason"].as_str().unwrap().contains("target 5"), "{v}");
    }
    // Pushed at once: well within one frame set (40 ms at 25 fps).
    assert!(
        crossed.elapsed() < Duration::from_millis(40),
        "{:?}",
        crossed.elapsed()
    );
    // It latches: walking out does not clear it, and a reset inside is refused.
    s.publish(snapshot(frame + 1, &[(5, 1.5)]));
    let v = a.ask(
        &format!(r#"{{"request":"reset","token":"{TOKEN}"}}"#),
        "error",
    );
    assert!(v["message"].as_str().unwrap().contains("target 5"), "{v}");
    s.publish(snapshot(frame + 2, &[(5, 5.0)]));
    assert_eq!(a.ask(r#"{"request":"safety"}"#, "safety")["stop"], true);
    let v = a.ask(
        &format!(r#"{{"request":"reset","token":"{TOKEN}"}}"#),
        "reset",
    );
    assert_eq!(v["stop"], false);
}

#[test]
fn a_silent_tracker_asserts_the_stop_within_the_watchdog_period() {
    let s = server();
    s.publish(snapshot(1, &[]));
    let mut a = Client::connect(&s);
    a.ask(
        &format!(r#"{{"request":"reset","token":"{TOKEN}"}}"#),
        "reset",
    );
    let paused = Instant::now();
    let v = a.next_of("safety_event");
    let waited = paused.elapsed();
    eprintln!("stop asserted {waited:?} after the last frame set (watchdog 200 ms)");
    assert_eq!(v["stop"], true);
    assert!(
        v["reason"].as_str().unwrap().contains("no frame set"),
        "{v}"
    );
    assert!(
        waited >= Duration::from_millis(150) && waited < Duration::from_millis(400),
        "{waited:?}"
    );
}

#[test]
fn bad_requests_get_errors_and_over_long_lines_close() {
    let s = server();
    s.publish(snapshot(1, &[(1, 5.0)]));
    let mut a = Client::connect(&s);
    for bad in [
        "not json",
        r#"{"request":"fly"}"#,
        r#"{"request":"subscribe","interval_ms":-5}"#,
    ] {
        let v = a.ask(bad, "error");
        assert!(!v["message"].as_str().unwrap().is_empty());
    }
    // Still served after the errors.
    assert_eq!(a.ask(r#"{"request":"targets"}"#, "targets")["frame"], 1);
    let long = format!(r#"{{"request":"targets","pad":"{}"}}"#, "x".repeat(70_000));
    a.send(&long);
    let v = a.next_of("error");
    assert!(v["message"].as_str().unwrap().contains("65536"), "{v}");
    let mut rest = String::new();
    assert_eq!(a.reader.read_line(&mut rest).unwrap_or(0), 0, "closed");
}

#[test]
fn a_client_that_never_reads_holds_up_no_one() {
    let s = server();
    s.publish(snapshot(1, &[(1, 5.0)]));
    // Subscribes fast and never reads.
    let mut idle = Client::connect(&s);
    idle.send(r#"{"request":"subscribe","interval_ms":10}"#);
    let mut a = Client::connect(&s);
    let started = Instant::now();
    let mut worst = Duration::ZERO;
    for frame in 2..200 {
        let t = Instant::now();
        s.publish(snapshot(frame, &[(1, 5.0)]));
        worst = worst.max(t.elapsed());
        if frame % 20 == 0 {
            let v = a.ask(r#"{"request":"targets"}"#, "targets");
            assert_eq!(v["frame"], frame);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(worst < Duration::from_millis(20), "publish took {worst:?}");
    assert!(started.elapsed() < Duration::from_secs(10));
    drop(idle);
}

/// The example client a robot integrator copies (examples/robot_client.py) talks to the
/// server: it subscribes, prints frames and hears the stop.
#[test]
fn the_python_example_client_works() {
    let s = server();
    s.publish(snapshot(1, &[(4, 5.0)]));
    let mut operator = Client::connect(&s);
    operator.ask(
        &format!(r#"{{"request":"reset","token":"{TOKEN}"}}"#),
        "reset",
    );
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/robot_client.py");
    let child = match std::process::Command::new("python3")
        .arg("-u")
        .arg(&script)
        .args([
            "--port",
            &s.local_addr().port().to_string(),
            "--interval-ms",
            "20",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
    {
        Ok(c) => c,
        Err(e) => {
            assert!(
                std::env::var("CI").as_deref() != Ok("true"),
                "python3 missing under CI=true: {e}"
            );
            eprintln!("SKIPPED: python3 not found ({e})");
            return;
        }
    };
    // Frame sets every 10 ms (the watchdog stays fed); the area is clear, the operator
    // resets the initial stop, then the person walks within the radius.
    let mut operator = Client::connect(&s);
    operator.ask(
        &format!(r#"{{"request":"reset","token":"{TOKEN}"}}"#),
        "reset",
    );
    for frame in 2..60 {
        let x = if frame < 40 { 5.0 } else { 1.0 };
        s.publish(snapshot(frame, &[(4, x)]));
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(100));
    // Ctrl-C ends it with a word, not a traceback.
    let interrupted = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(interrupted.success());
    let out = child.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("frame ") && text.contains("4@(5.00,0.50)"),
        "{text}"
    );
    assert!(text.contains("STOP target 4 at 1.12 m"), "{text}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(text.contains("stopped by Ctrl-C: STOP"), "{text}");
    assert!(!stderr.contains("Traceback"), "{stderr}");
    assert!(out.status.success(), "{:?}", out.status);
}

proptest::proptest! {
    /// The request parser never panics, and every rejection says why.
    #[test]
    fn the_parser_survives_any_line(line in ".{0,200}") {
        if let Err(e) = cuetrack::link::protocol::parse_request(&line) {
            proptest::prop_assert!(!e.is_empty());
        }
    }

    /// Nor does JSON that is almost a request: known and unknown kinds, wrong field types.
    #[test]
    fn the_parser_survives_near_requests(
        kind in proptest::prop_oneof!["targets", "select", "subscribe", "safety", "reset", "[a-z]{1,8}"],
        field in "[a-z_]{1,12}",
        value in proptest::prop_oneof!["-?[0-9]{1,25}", "\"[a-z]{0,6}\"", "\\[[0-9, ]{0,12}\\]", "null", "true"],
    ) {
        let line = format!(r#"{{"request":"{kind}","{field}":{value}}}"#);
        match cuetrack::link::protocol::parse_request(&line) {
            Ok(request) => proptest::prop_assert!(request.seq().is_none() || field == "seq"),
            Err(e) => proptest::prop_assert!(!e.is_empty()),
        }
    }
}

#[test]
fn scene_names_the_cameras_the_area_and_the_robot() {
    let s = server();
    let mut c = Client::connect(&s);
    let v = c.ask(r#"{"request":"scene","seq":1}"#, "error");
    assert!(
        v["message"].as_str().unwrap().contains("not known yet"),
        "{v}"
    );
    s.set_scene(SceneInfo {
        cameras: vec!["north-west".into(), "north-east".into()],
        area_m: vec![[-3.0, -3.0], [3.0, -3.0], [3.0, 3.0], [-3.0, 3.0]],
        robot_m: [0.5, 0.0],
        radius_m: 2.0,
    });
    let v = c.ask(r#"{"request":"scene","seq":2}"#, "scene");
    assert_eq!(v["seq"], 2);
    assert_eq!(v["cameras"][1], "north-east");
    assert_eq!(v["area_m"][2][0], 3.0);
    assert_eq!(v["robot_m"][0], 0.5);
    assert_eq!(v["radius_m"], 2.0);
}

#[test]
fn a_camera_that_changes_state_is_pushed_to_every_connection_once() {
    let s = server();
    s.publish(snapshot(1, &[(5, 6.0)]));
    let mut a = Client::connect(&s);
    let mut b = Client::connect(&s);
    let mut knocked = snapshot(2, &[(5, 6.0)]);
    knocked
        .camera_health
        .insert("south-east".into(), health(HealthState::Drifted));
    knocked.cameras_live = 3;
    knocked.cameras_lost = vec!["south-east".into()];
    s.publish(knocked.clone());
    for c in [&mut a, &mut b] {
        let v = c.next_of("camera_event");
        assert_eq!(v["camera"], "south-east", "{v}");
        assert_eq!(v["state"], "drifted", "{v}");
        assert_eq!(v["was"], "ok", "{v}");
        assert_eq!(v["frame"], 2, "{v}");
        assert!(v["reason"].as_str().unwrap().contains("moved"), "{v}");
    }
    // The same state again is no news; the targets reply carries it.
    knocked.frame = 3;
    s.publish(knocked);
    let v = a.ask(r#"{"request":"targets"}"#, "targets");
    assert_eq!(v["camera_health"]["south-east"]["state"], "drifted", "{v}");
    assert_eq!(v["camera_health"]["south-east"]["moved_px"], 17.5, "{v}");
    assert_eq!(v["camera_health"]["north-east"]["state"], "ok", "{v}");
    assert_eq!(v["cameras_lost"], serde_json::json!(["south-east"]), "{v}");
    // Back in place: one event, to ok.
    s.publish(snapshot(4, &[(5, 6.0)]));
    let v = a.next_of("camera_event");
    assert_eq!(
        (v["state"].as_str(), v["was"].as_str()),
        (Some("ok"), Some("drifted")),
        "{v}"
    );
    assert_eq!(v["frame"], 4, "{v}");
}
