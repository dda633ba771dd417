//! `serve` against hostile and broken clients, over real sockets: slow request bodies,
//! endless headers, bodies sent without the token, a foreign `Host`, too many or idle link
//! connections, a subscriber that never reads, and a source stuck for good. Whatever they
//! do, the GUI keeps answering, the link keeps its safety events first, and `serve` stops
//! when told.

mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use common::{Served, free_port, serve_config, synth};
use cuetrack::link::safety::SafetyConfig;
use cuetrack::link::{LinkServer, Snapshot, TargetSnapshot};
use cuetrack::source::{FrameSet, FrameSource, SourceError};
use serde_json::Value;

const TOKEN: &str = "h0stile";

fn serve(scene: &std::path::Path, edit: impl FnOnce(&mut cuetrack::serve::ServeConfig)) -> Served {
    let mut config = serve_config(scene, TOKEN);
    config.r#loop = true;
    config.robot.position_m = [100.0, 100.0];
    edit(&mut config);
    Served::start(config, None, Arc::new(AtomicBool::new(false)))
}

/// The status of one GET, or `None` when no reply came within `within`.
fn get_status(addr: SocketAddr, path: &str, host: &str, within: Duration) -> Option<u16> {
    let mut stream = TcpStream::connect(addr).ok()?;
    stream.set_read_timeout(Some(within)).ok()?;
    let head = format!("GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n");
    stream.write_all(head.as_bytes()).ok()?;
    let mut reply = Vec::new();
    let _ = stream.read_to_end(&mut reply);
    let text = String::from_utf8_lossy(&reply);
    text.split(' ').nth(1)?.parse().ok()
}

/// Opens a POST that announces `length` bytes of body and sends only a few of them.
fn slow_post(addr: SocketAddr, token: Option<&str>, length: usize) -> TcpStream {
    let mut stream = TcpStream::connect(addr).unwrap();
    let mut head = format!(
        "POST /api/select HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nContent-Length: {length}\r\n"
    );
    if let Some(t) = token {
        head.push_str(&format!("X-Cuetrack-Token: {t}\r\n"));
    }
    head.push_str("\r\n{\"ids\"");
    stream.write_all(head.as_bytes()).unwrap();
    stream
}

#[test]
fn slow_bodies_neither_freeze_the_gui_nor_keep_serve_from_stopping() {
    let (_dir, scene) = synth("single", 3, 20);
    // Bodies being read are being answered: only the global cap is tested here.
    let served = serve(&scene, |c| c.limits.gui_connections_per_peer = 64);
    let gui = served.gui;
    let held: Vec<TcpStream> = (0..16).map(|_| slow_post(gui, Some(TOKEN), 1000)).collect();
    let host = gui.to_string();
    for _ in 0..3 {
        let asked = Instant::now();
        assert_eq!(
            get_status(gui, "/api/state", &host, Duration::from_secs(5)),
            Some(200)
        );
        assert!(
            asked.elapsed() < Duration::from_secs(2),
            "{:?}",
            asked.elapsed()
        );
    }
    let stopping = Instant::now();
    served.finish();
    assert!(
        stopping.elapsed() < Duration::from_secs(3),
        "serve took {:?} to stop with slow clients held",
        stopping.elapsed()
    );
    drop(held);
}

/// A connection that sends the start of a request header and then nothing.
fn slowloris(addr: SocketAddr) -> Option<TcpStream> {
    let mut stream = TcpStream::connect(addr).ok()?;
    stream
        .write_all(format!("GET /api/state HTTP/1.1\r\nHost: {addr}\r\nX-a: ").as_bytes())
        .ok()?;
    Some(stream)
}

#[test]
fn a_slowloris_that_renews_its_connections_does_not_starve_the_gui() {
    let (_dir, scene) = synth("single", 3, 20);
    let served = serve(&scene, |_| {});
    let gui = served.gui;
    let caps = cuetrack::limits::Limits::default();
    // More half-sent headers than the GUI holds, renewed as soon as one is closed.
    let stop = Arc::new(AtomicBool::new(false));
    let attacker = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let mut held: Vec<TcpStream> = Vec::new();
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                held.retain(|s| {
                    let mut b = [0u8; 1];
                    s.set_nonblocking(true).ok();
                    !matches!((&*s).read(&mut b), Ok(0) | Ok(_))
                });
                while held.len() < caps.gui_connections + 8 {
                    match slowloris(gui) {
                        Some(s) => held.push(s),
                        None => break,
                    }
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        })
    };
    std::thread::sleep(Duration::from_millis(500));
    let host = gui.to_string();
    let answered = (0..40)
        .filter(|_| {
            let status = get_status(gui, "/api/state", &host, Duration::from_secs(2));
            std::thread::sleep(Duration::from_millis(50));
            status == Some(200)
        })
        .count();
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    attacker.join().unwrap();
    assert_eq!(answered, 40, "polls answered under a slowloris");
    served.finish();
}

#[test]
fn a_body_without_the_token_is_refused_before_it_is_read() {
    let (_dir, scene) = synth("single", 3, 20);
    let served = serve(&scene, |_| {});
    for token in [None, Some("wrong")] {
        // 10 MB announced, a few bytes sent: the refusal must come without the rest.
        let mut stream = slow_post(served.gui, token, 10_000_000);
        stream
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        let mut reply = String::new();
        let _ = stream.read_to_string(&mut reply);
        assert!(reply.starts_with("HTTP/1.1 403"), "{token:?}: {reply:?}");
        assert!(reply.contains("token"), "{reply}");
    }
    // With the token, a body over the limit is refused from its announced length.
    let mut stream = slow_post(served.gui, Some(TOKEN), 10_000_000);
    stream
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let mut reply = String::new();
    let _ = stream.read_to_string(&mut reply);
    assert!(reply.starts_with("HTTP/1.1 413"), "{reply:?}");
    served.finish();
}

#[test]
fn an_endless_header_is_cut_off_at_the_limit() {
    let (_dir, scene) = synth("single", 3, 20);
    let served = serve(&scene, |_| {});
    let mut stream = TcpStream::connect(served.gui).unwrap();
    stream
        .set_write_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    stream
        .write_all(b"GET /api/state HTTP/1.1\r\nX-Filler: ")
        .unwrap();
    let chunk = vec![b'a'; 64 * 1024];
    let mut sent = 0usize;
    let cut = loop {
        if stream.write_all(&chunk).is_err() {
            break true;
        }
        sent += chunk.len();
        if sent >= 64 << 20 {
            break false;
        }
    };
    // Kernel buffers take a few megabytes at most; the server must not take 64 MB.
    assert!(cut, "the server read {sent} bytes of one header line");
    let host = served.gui.to_string();
    assert_eq!(
        get_status(served.gui, "/api/state", &host, Duration::from_secs(5)),
        Some(200)
    );
    served.finish();
}

#[test]
fn a_host_that_is_not_this_machine_is_refused() {
    let (_dir, scene) = synth("single", 3, 20);
    let served = serve(&scene, |c| c.gui_hosts = vec!["tracker.lab".into()]);
    let within = Duration::from_secs(5);
    let port = served.gui.port();
    for (host, status) in [
        (format!("127.0.0.1:{port}"), 200),
        (format!("localhost:{port}"), 200),
        (format!("tracker.lab:{port}"), 200),
        (format!("rebound.example:{port}"), 421),
        (format!("127.0.0.1.rebound.example:{port}"), 421),
        // Two Host headers, even both this machine's, are malformed.
        (format!("127.0.0.1:{port}\r\nHost: rebound.example"), 400),
        (format!("127.0.0.1:{port}\r\nHost: 127.0.0.1:{port}"), 400),
    ] {
        assert_eq!(
            get_status(served.gui, "/api/state", &host, within),
            Some(status),
            "{host}"
        );
    }
    served.finish();
}

fn link(limits: cuetrack::limits::Limits) -> LinkServer {
    LinkServer::start_with(
        "127.0.0.1:0",
        SafetyConfig {
            robot_m: glam::DVec2::ZERO,
            radius_m: 2.0,
            watchdog_s: 10.0,
            token: TOKEN.into(),
        },
        limits,
    )
    .unwrap()
}

fn lines(stream: &TcpStream) -> BufReader<TcpStream> {
    let stream = stream.try_clone().unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    BufReader::new(stream)
}

/// The next line that is not a safety event; `None` at the end of the stream.
fn next_reply(reader: &mut BufReader<TcpStream>) -> Option<Value> {
    loop {
        let mut line = String::new();
        match reader.read_line(&mut line) {
            Ok(0) | Err(_) => return None,
            Ok(_) => {}
        }
        let v: Value = serde_json::from_str(&line).unwrap();
        if v["reply"] != "safety_event" {
            return Some(v);
        }
    }
}

#[test]
fn link_connections_beyond_the_limit_are_told_and_closed() {
    let limits = cuetrack::limits::Limits {
        link_connections: 3,
        ..Default::default()
    };
    let server = link(limits);
    let held: Vec<TcpStream> = (0..3)
        .map(|_| TcpStream::connect(server.local_addr()).unwrap())
        .collect();
    // Each held connection has been greeted, so the server counts it, and has presented
    // the token, so that no newcomer takes its place.
    for c in &held {
        let mut r = lines(c);
        let mut line = String::new();
        r.read_line(&mut line).unwrap();
        (&*c)
            .write_all(format!("{{\"request\":\"auth\",\"token\":\"{TOKEN}\"}}\n").as_bytes())
            .unwrap();
        assert_eq!(next_reply(&mut r).unwrap()["reply"], "authenticated");
    }
    let extra = TcpStream::connect(server.local_addr()).unwrap();
    let reply = next_reply(&mut lines(&extra)).expect("a refusal");
    assert!(
        reply["message"]
            .as_str()
            .unwrap()
            .contains("connection limit (3)"),
        "{reply}"
    );
    assert!(next_reply(&mut lines(&extra)).is_none(), "then closed");
    drop(held);
    // Freed slots are given again.
    std::thread::sleep(Duration::from_millis(300));
    let again = TcpStream::connect(server.local_addr()).unwrap();
    (&again).write_all(b"{\"request\":\"safety\"}\n").unwrap();
    assert_eq!(next_reply(&mut lines(&again)).unwrap()["reply"], "safety");
    let counts = server.handle().limit_counts();
    assert!(
        counts
            .iter()
            .any(|(what, n)| what.contains("connections") && *n >= 1),
        "{counts:?}"
    );
}

#[test]
fn subscribers_without_the_token_cannot_lock_the_robot_out() {
    let limit = cuetrack::limits::Limits::default().link_connections;
    // As if from as many addresses: the share of one address is not what is tested here.
    let server = link(cuetrack::limits::Limits {
        link_connections_per_peer: limit,
        ..Default::default()
    });
    // Every slot held by a subscriber that never presents the token.
    let squatters: Vec<TcpStream> = (0..limit)
        .map(|_| {
            let c = TcpStream::connect(server.local_addr()).unwrap();
            (&c).write_all(b"{\"request\":\"subscribe\",\"interval_ms\":60000}\n")
                .unwrap();
            let mut r = lines(&c);
            assert_eq!(next_reply(&mut r).unwrap()["reply"], "subscribed");
            c
        })
        .collect();
    // The robot's controller still gets in, and keeps its place once it has the token.
    let robot = TcpStream::connect(server.local_addr()).unwrap();
    let mut replies = lines(&robot);
    (&robot)
        .write_all(format!("{{\"request\":\"auth\",\"token\":\"{TOKEN}\"}}\n").as_bytes())
        .unwrap();
    assert_eq!(next_reply(&mut replies).unwrap()["reply"], "authenticated");
    // The oldest squatter made room, and was told why.
    let evicted = next_reply(&mut lines(&squatters[0])).expect("told");
    assert!(
        evicted["message"]
            .as_str()
            .unwrap()
            .contains("control token"),
        "{evicted}"
    );
    // More newcomers without the token take the other squatters' places, not the robot's.
    let newcomers: Vec<TcpStream> = (0..8)
        .map(|_| TcpStream::connect(server.local_addr()).unwrap())
        .collect();
    for _ in 0..3 {
        (&robot).write_all(b"{\"request\":\"safety\"}\n").unwrap();
        assert_eq!(next_reply(&mut replies).unwrap()["reply"], "safety");
    }
    // A wrong token is refused and authenticates nothing.
    let stranger = &newcomers[0];
    (&*stranger)
        .write_all(b"{\"request\":\"auth\",\"token\":\"guess\"}\n")
        .unwrap();
    let mut r = lines(stranger);
    let refused = loop {
        let v = next_reply(&mut r).unwrap();
        if v["reply"] != "safety" {
            break v;
        }
    };
    assert!(
        refused["message"]
            .as_str()
            .unwrap()
            .contains("wrong control token"),
        "{refused}"
    );
    drop((squatters, newcomers));
}

#[test]
fn one_address_holds_only_its_share_of_the_link() {
    let server = link(cuetrack::limits::Limits {
        link_connections_per_peer: 2,
        ..Default::default()
    });
    let greeted = |c: &TcpStream| {
        let mut line = String::new();
        lines(c).read_line(&mut line).unwrap();
    };
    let auth = |c: &TcpStream| {
        (&*c)
            .write_all(format!("{{\"request\":\"auth\",\"token\":\"{TOKEN}\"}}\n").as_bytes())
            .unwrap();
        assert_eq!(next_reply(&mut lines(c)).unwrap()["reply"], "authenticated");
    };
    // Two without the token: a third from the same address closes the oldest.
    let first = TcpStream::connect(server.local_addr()).unwrap();
    greeted(&first);
    let second = TcpStream::connect(server.local_addr()).unwrap();
    greeted(&second);
    let third = TcpStream::connect(server.local_addr()).unwrap();
    greeted(&third);
    let told = next_reply(&mut lines(&first)).expect("told");
    assert!(
        told["message"]
            .as_str()
            .unwrap()
            .contains("of this address"),
        "{told}"
    );
    assert!(next_reply(&mut lines(&first)).is_none(), "then closed");
    // Both left hold the token: one more from that address is refused.
    auth(&second);
    auth(&third);
    let fourth = TcpStream::connect(server.local_addr()).unwrap();
    let refused = next_reply(&mut lines(&fourth)).expect("a refusal");
    assert!(
        refused["message"]
            .as_str()
            .unwrap()
            .contains("connection limit per address (2)"),
        "{refused}"
    );
    (&second).write_all(b"{\"request\":\"safety\"}\n").unwrap();
    assert_eq!(next_reply(&mut lines(&second)).unwrap()["reply"], "safety");
}

#[test]
fn an_idle_link_connection_is_closed_and_a_subscriber_is_not() {
    let limits = cuetrack::limits::Limits {
        idle_timeout_s: 0.5,
        ..Default::default()
    };
    let server = link(limits);
    let idle = TcpStream::connect(server.local_addr()).unwrap();
    let subscriber = TcpStream::connect(server.local_addr()).unwrap();
    (&subscriber)
        .write_all(b"{\"request\":\"subscribe\",\"interval_ms\":100}\n")
        .unwrap();
    let started = Instant::now();
    let reply = next_reply(&mut lines(&idle)).expect("told why");
    assert!(
        reply["message"].as_str().unwrap().contains("no request"),
        "{reply}"
    );
    assert!(next_reply(&mut lines(&idle)).is_none(), "then closed");
    assert!(started.elapsed() < Duration::from_secs(3));
    std::thread::sleep(Duration::from_millis(1000));
    let mut sub = lines(&subscriber);
    assert_eq!(next_reply(&mut sub).unwrap()["reply"], "subscribed");
    for _ in 0..3 {
        assert_eq!(next_reply(&mut sub).unwrap()["reply"], "targets");
    }
}

fn crowd(frame: u64, near: bool) -> Snapshot {
    Snapshot {
        frame,
        timestamp_s: frame as f64 / 25.0,
        cameras_live: 4,
        cameras_lost: Vec::new(),
        camera_faults: Vec::new(),
        targets: (0..60)
            .map(|id| TargetSnapshot {
                id,
                position_m: [if near && id == 0 { 1.0 } else { 50.0 }, id as f64, 0.0],
                velocity_m_s: [0.0; 3],
                visible_cameras: vec!["a".into(), "b".into()],
            })
            .collect(),
        cues: Default::default(),
        background: Default::default(),
        camera_health: Default::default(),
    }
}

#[test]
fn a_subscriber_that_stops_reading_gets_the_stop_first_and_hears_what_it_lost() {
    let server = link(cuetrack::limits::Limits::default());
    server.publish(crowd(0, false));
    server.handle().reset(TOKEN).unwrap();
    let client = TcpStream::connect(server.local_addr()).unwrap();
    (&client)
        .write_all(b"{\"request\":\"subscribe\",\"interval_ms\":10}\n")
        .unwrap();
    // The client reads nothing for a second while frame sets come...
    for frame in 1..=40 {
        server.publish(crowd(frame, false));
        std::thread::sleep(Duration::from_millis(25));
    }
    // ... then someone steps within the radius.
    server.publish(crowd(41, true));
    let mut reader = lines(&client);
    let (mut bytes, mut dropped) = (0usize, 0u64);
    let stop_after = loop {
        let mut line = String::new();
        assert!(
            reader.read_line(&mut line).unwrap() > 0,
            "closed before the stop"
        );
        bytes += line.len();
        let v: Value = serde_json::from_str(&line).unwrap();
        if v["reply"] == "dropped" {
            dropped += v["lines"].as_u64().unwrap();
        }
        if v["reply"] == "safety_event" && v["stop"] == true {
            break bytes;
        }
    };
    assert!(
        stop_after < 1 << 20,
        "{stop_after} bytes of stale lines came ahead of the stop"
    );
    assert!(dropped > 0, "the client is told how many lines it lost");
    assert!(server.dropped_lines() >= dropped);
    // A subscriber that never reads at all is disconnected.
    let deaf = TcpStream::connect(server.local_addr()).unwrap();
    (&deaf)
        .write_all(b"{\"request\":\"subscribe\",\"interval_ms\":10}\n")
        .unwrap();
    let slow_hits = |server: &LinkServer| {
        let counts = server.handle().limit_counts();
        counts
            .iter()
            .find(|(what, _)| what.contains("not reading, disconnected"))
            .map_or(0, |(_, n)| *n)
    };
    let before = slow_hits(&server);
    let deadline = Instant::now() + Duration::from_secs(15);
    let mut frame = 42;
    while slow_hits(&server) == before {
        assert!(
            Instant::now() < deadline,
            "a deaf subscriber is never dropped"
        );
        server.publish(crowd(frame, true));
        frame += 1;
        std::thread::sleep(Duration::from_millis(20));
    }
    drop(deaf);
}

/// A source that delivers `left` frame sets, then blocks in its read for good, as a
/// stalled decoder does.
struct StuckForGood {
    inner: cuetrack::source::Replay,
    left: u32,
}

impl FrameSource for StuckForGood {
    fn cameras(&self) -> &[String] {
        self.inner.cameras()
    }
    fn next_set(&mut self) -> Result<Option<FrameSet>, SourceError> {
        if self.left == 0 {
            loop {
                std::thread::sleep(Duration::from_secs(3600));
            }
        }
        self.left -= 1;
        self.inner.next_set()
    }
    fn len_hint(&self) -> Option<u64> {
        None
    }
}

#[test]
fn a_source_stuck_for_good_asserts_the_stop_and_does_not_keep_serve_from_stopping() {
    let (_dir, scene) = synth("single", 3, 20);
    let mut config = serve_config(&scene, TOKEN);
    config.robot.position_m = [100.0, 100.0];
    let rig = cuetrack::rig::Rig::load(&config.rig).unwrap();
    let source = StuckForGood {
        inner: cuetrack::source::Replay::open(&scene, &rig, false).unwrap(),
        left: 10,
    };
    let served = Served::start(
        config,
        Some(Box::new(source)),
        Arc::new(AtomicBool::new(false)),
    );
    let stream = TcpStream::connect(served.link).unwrap();
    let mut reader = lines(&stream);
    let mut hazard = None;
    let deadline = Instant::now() + Duration::from_secs(20);
    while hazard.is_none() && Instant::now() < deadline {
        let mut line = String::new();
        if reader.read_line(&mut line).unwrap_or(0) == 0 {
            break;
        }
        let v: Value = serde_json::from_str(&line).unwrap();
        // The stall after the source's last set (frame 9): a loaded machine may stall the
        // watchdog earlier too, and that one clears with the next set.
        if v["reply"] == "safety_event"
            && v["frame"] == 9
            && v["hazards"].as_array().is_some_and(|h| {
                h.iter()
                    .any(|h| h.as_str().unwrap().contains("no frame set for"))
            })
        {
            hazard = Some(v);
        }
    }
    let event = hazard.expect("the watchdog names the stall");
    assert_eq!(event["stop"], true, "{event}");
    let stopping = Instant::now();
    let summary = served.finish();
    assert_eq!(summary.frame_sets, 10);
    assert!(
        stopping.elapsed() < Duration::from_secs(2),
        "{:?}",
        stopping.elapsed()
    );
}

/// The JSON body of one GET, or `None` when no whole reply came within `within`.
fn get_json(addr: SocketAddr, path: &str, within: Duration) -> Option<Value> {
    let mut stream = TcpStream::connect(addr).ok()?;
    stream.set_read_timeout(Some(within)).ok()?;
    let head = format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n");
    stream.write_all(head.as_bytes()).ok()?;
    let mut reply = Vec::new();
    let _ = stream.read_to_end(&mut reply);
    let text = String::from_utf8_lossy(&reply);
    serde_json::from_str(text.split_once("\r\n\r\n")?.1).ok()
}

#[test]
fn idle_link_connections_cannot_take_the_descriptors_that_cameras_need() {
    let (_dir, scene) = synth("single", 4, 20);
    let (link, gui) = (free_port(), free_port());
    let link_addr: SocketAddr = format!("127.0.0.1:{link}").parse().unwrap();
    let gui_addr: SocketAddr = format!("127.0.0.1:{gui}").parse().unwrap();
    let mut serve = std::process::Command::new("prlimit")
        .arg("--nofile=256:256")
        .arg(env!("CARGO_BIN_EXE_cuetrack"))
        .args(["serve", "--loop", "--token", TOKEN])
        .arg("--rig")
        .arg(scene.join("rig.toml"))
        .arg("--background")
        .arg(scene.join("background"))
        .arg("--input")
        .arg(&scene)
        .args([
            "--link",
            &link_addr.to_string(),
            "--gui",
            &gui_addr.to_string(),
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("prlimit and cuetrack start");
    let state = |within| get_json(gui_addr, "/api/state", within);
    let started = Instant::now();
    let first = loop {
        if let Some(s) =
            state(Duration::from_secs(5)).filter(|s| s["view"]["frame"].as_u64() > Some(0))
        {
            break s;
        }
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "serve never tracked"
        );
        assert!(serve.try_wait().unwrap().is_none(), "serve exited");
        std::thread::sleep(Duration::from_millis(100));
    };
    // 300 connections that never send a request: more than the descriptors left.
    let idle: Vec<TcpStream> = (0..300)
        .filter_map(|_| TcpStream::connect(link_addr).ok())
        .collect();
    std::thread::sleep(Duration::from_secs(3));
    let frame = |s: &Value| s["view"]["frame"].as_u64().unwrap_or(0);
    let mut last = first;
    for _ in 0..5 {
        let now = state(Duration::from_secs(10)).expect("the GUI answers");
        assert!(serve.try_wait().unwrap().is_none(), "serve stays up");
        assert!(frame(&now) > frame(&last), "frame sets keep coming: {now}");
        let live = now["view"]["cameras_live"].as_array().unwrap();
        assert!(
            live.iter().all(|l| l.as_bool() == Some(true)),
            "every camera reads: {now}"
        );
        last = now;
        std::thread::sleep(Duration::from_millis(500));
    }
    drop(idle);
    serve.kill().unwrap();
    let mut log = String::new();
    serve.stderr.take().unwrap().read_to_string(&mut log).ok();
    assert!(
        !log.contains("dropped") && !log.contains("Too many open files"),
        "{log}"
    );
    assert!(
        log.contains("descriptor limit (256)"),
        "the caps were fitted: {log}"
    );
}
