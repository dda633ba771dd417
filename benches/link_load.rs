//! Load on the robot link: 100 clients on loopback, each polling `targets` every 100 ms (the
//! paper's rate) while a publisher feeds frame sets at 25 fps, for 60 s; reports the reply
//! latency (p50, p99, max) and any missed reply (a poll without its reply within 1 s).
//!
//!     cargo bench --bench link_load                 # 100 clients, 60 s
//!     cargo bench --bench link_load -- --tracker    # the same against `serve` tracking
//!     cargo bench --bench link_load -- --test       # CI smoke: 20 clients, 2 s
//!     cargo bench --bench link_load -- --soak       # 30 min against a `serve` process
//!     cargo bench --bench link_load -- --soak --test  # CI's short soak: 20 s
//!
//! `--soak` runs the `cuetrack serve` binary as a process of its own (the demo scene,
//! looped in real time, the robot link's 100 pollers and a browser's share of GUI polls)
//! and samples that process: its resident memory, threads and open descriptors after a
//! warm-up, every minute, and at the end, and the replies missed. `LINK_LOAD_SECS` sets the
//! duration.
//!
//! With `--tracker` the frame sets come from the real system instead of a publisher:
//! `serve` tracks the demo scene (`four-people`, rendered once into the demo cache) in real
//! time, with its GUI polled as a browser would (state every 150 ms, every camera's JPEG
//! per new frame set). `LINK_LOAD_CLIENTS` and `LINK_LOAD_SECS` override the size.

use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use cuetrack::link::safety::SafetyConfig;
use cuetrack::link::{LinkServer, Snapshot, TargetSnapshot};

fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn snapshot(frame: u64) -> Snapshot {
    Snapshot {
        frame,
        timestamp_s: frame as f64 / 25.0,
        cameras_live: 4,
        cameras_lost: Vec::new(),
        camera_faults: Vec::new(),
        targets: (1..=8)
            .map(|id| TargetSnapshot {
                id,
                position_m: [3.0 + id as f64 * 0.4, (frame as f64 * 0.01).sin(), 0.0],
                velocity_m_s: [0.1, 0.2, 0.0],
                visible_cameras: ["a", "b", "c", "d"].map(String::from).to_vec(),
            })
            .collect(),
        cues: Default::default(),
        background: Default::default(),
        camera_health: Default::default(),
    }
}

/// One client: polls every 100 ms; returns its reply latencies and missed replies.
fn client(addr: std::net::SocketAddr, until: Instant) -> (Vec<Duration>, u64) {
    let stream = TcpStream::connect(addr).expect("connect");
    stream
        .set_read_timeout(Some(Duration::from_secs(1)))
        .expect("timeout");
    let mut writer = stream.try_clone().expect("clone");
    let mut reader = BufReader::new(stream);
    let (mut latencies, mut missed) = (Vec::new(), 0);
    let mut next = Instant::now();
    let mut seq = 0u64;
    let mut line = String::new();
    while Instant::now() < until {
        seq += 1;
        let sent = Instant::now();
        let request = format!("{{\"request\":\"targets\",\"seq\":{seq}}}\n");
        if writer.write_all(request.as_bytes()).is_err() {
            missed += 1;
            break;
        }
        // Read until this poll's reply (pushed safety events may come in between).
        loop {
            line.clear();
            match reader.read_line(&mut line) {
                Ok(n) if n > 0 => {
                    let v: serde_json::Value = serde_json::from_str(&line).unwrap_or_default();
                    if v["reply"] == "targets" && v["seq"] == seq {
                        latencies.push(sent.elapsed());
                        break;
                    }
                }
                _ => {
                    missed += 1;
                    break;
                }
            }
        }
        next += Duration::from_millis(100);
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    (latencies, missed)
}

/// A browser's share of the load: the GUI's state every 150 ms and each camera's frame
/// when the frame set changes. Returns the requests made.
fn gui_poller(gui: std::net::SocketAddr, cameras: usize, until: Instant) -> u64 {
    let get = |path: &str| -> Option<Vec<u8>> {
        use std::io::Read;
        let mut s = TcpStream::connect(gui).ok()?;
        s.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
        let request = format!("GET {path} HTTP/1.1\r\nHost: {gui}\r\nConnection: close\r\n\r\n");
        s.write_all(request.as_bytes()).ok()?;
        let mut reply = Vec::new();
        s.read_to_end(&mut reply).ok()?;
        Some(reply)
    };
    let (mut requests, mut last) = (0, String::new());
    while Instant::now() < until {
        if let Some(reply) = get("/api/state") {
            requests += 1;
            let text = String::from_utf8_lossy(&reply);
            let frame = text
                .split("\"frame\":")
                .nth(1)
                .and_then(|t| t.split(',').next())
                .unwrap_or("")
                .to_string();
            if frame != last {
                for c in 0..cameras {
                    get(&format!("/api/camera/{c}.jpg"));
                    requests += 1;
                }
                last = frame;
            }
        }
        std::thread::sleep(Duration::from_millis(150));
    }
    requests
}

/// Runs `clients` pollers against `addr` for `secs`; returns sorted latencies and misses.
fn measure(addr: std::net::SocketAddr, clients: usize, secs: u64) -> (Vec<Duration>, u64) {
    let until = Instant::now() + Duration::from_secs(secs);
    let handles: Vec<_> = (0..clients)
        .map(|_| std::thread::spawn(move || client(addr, until)))
        .collect();
    let mut latencies = Vec::new();
    let mut missed = 0;
    for h in handles {
        let (l, m) = h.join().expect("client thread");
        latencies.extend(l);
        missed += m;
    }
    latencies.sort();
    (latencies, missed)
}

fn report(latencies: &[Duration], missed: u64) -> String {
    let at = |q: f64| {
        latencies
            .get(((latencies.len() as f64 - 1.0) * q).round() as usize)
            .copied()
            .unwrap_or_default()
    };
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    format!(
        "replies {}  missed {missed}  latency p50 {:.3} ms  p99 {:.3} ms  max {:.3} ms",
        latencies.len(),
        ms(at(0.5)),
        ms(at(0.99)),
        ms(latencies.last().copied().unwrap_or_default()),
    )
}

/// The link of a running `serve` tracking the demo scene in real time, its GUI polled.
fn with_tracker(clients: usize, secs: u64) {
    let cache = cuetrack::demo::cache_dir();
    let (scene, _) = cuetrack::demo::scene(
        &cache,
        cuetrack::demo::DEFAULT_SCENARIO,
        cuetrack::synth::DEFAULT_SEED,
        cuetrack::demo::DEFAULT_FRAMES,
        &|_| {},
    )
    .expect("demo scene");
    let mut config = cuetrack::demo::serve_config(&scene).expect("serve config");
    config.r#loop = true;
    // The clients stand for robots on as many hosts: one address may hold them all.
    config.limits.link_connections_per_peer = clients.max(1);
    config.link = "127.0.0.1:0".into();
    config.gui = "127.0.0.1:0".into();
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, rx) = std::sync::mpsc::channel();
    let server = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            cuetrack::serve::run(&config, None, stop, |ready| {
                let _ = tx.send((ready.link, ready.gui));
            })
        })
    };
    let (link, gui) = rx
        .recv_timeout(Duration::from_secs(120))
        .expect("serve starts");
    let until = Instant::now() + Duration::from_secs(secs);
    let browser = std::thread::spawn(move || gui_poller(gui, 4, until));
    let started = Instant::now();
    let (latencies, missed) = measure(link, clients, secs);
    let elapsed = started.elapsed().as_secs_f64();
    let gui_requests = browser.join().expect("GUI poller");
    stop.store(true, Ordering::Relaxed);
    let summary = server.join().expect("serve thread").expect("serve");
    println!(
        "link load with the tracker: {clients} clients x {secs} s, polls every 100 ms; serve tracked {} frame sets ({:.1} per s) of four-people; GUI polled ({gui_requests} requests)",
        summary.frame_sets,
        summary.frame_sets as f64 / elapsed
    );
    println!("{}", report(&latencies, missed));
    assert_eq!(missed, 0, "missed replies");
}

/// A process's resident memory (MiB), threads and open descriptors, from /proc.
fn sample(pid: u32) -> (f64, u64, usize) {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse::<u64>().ok())
            .unwrap_or(0)
    };
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).map_or(0, |d| d.count());
    (field("VmRSS:") as f64 / 1024.0, field("Threads:"), fds)
}

/// `cuetrack serve` as its own process under the link's and the GUI's load for `secs`.
fn soak(clients: usize, secs: u64) {
    use std::process::{Command, Stdio};
    let cache = cuetrack::demo::cache_dir();
    let (scene, _) = cuetrack::demo::scene(
        &cache,
        cuetrack::demo::DEFAULT_SCENARIO,
        cuetrack::synth::DEFAULT_SEED,
        cuetrack::demo::DEFAULT_FRAMES,
        &|_| {},
    )
    .expect("demo scene");
    let config = cuetrack::demo::serve_config(&scene).expect("serve config");
    let robot = format!(
        "{},{}",
        config.robot.position_m[0], config.robot.position_m[1]
    );
    // The clients stand for robots on as many hosts: one address may hold them all.
    let config_file =
        std::env::temp_dir().join(format!("cuetrack-soak-{}.toml", std::process::id()));
    std::fs::write(
        &config_file,
        format!(
            "rig = {:?}\ninput = {:?}\nbackground = {:?}\n[limits]\nlink_connections_per_peer = {}\n",
            scene.join("rig.toml").display().to_string(),
            scene.display().to_string(),
            scene.join("background").display().to_string(),
            clients.max(1)
        ),
    )
    .expect("soak serve config");
    let mut child = Command::new(env!("CARGO_BIN_EXE_cuetrack"))
        .arg("serve")
        .arg("--config")
        .arg(&config_file)
        .args(["--loop", "--link", "127.0.0.1:0", "--gui", "127.0.0.1:0"])
        .arg("--input")
        .arg(&scene)
        .arg("--rig")
        .arg(scene.join("rig.toml"))
        .arg("--background")
        .arg(scene.join("background"))
        .args(["--robot", &robot])
        .env("CUETRACK_TOKEN", "soak")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("cuetrack serve");
    let pid = child.id();
    let mut stdout = BufReader::new(child.stdout.take().expect("stdout"));
    let mut field = |prefix: &str| {
        let mut line = String::new();
        stdout
            .read_line(&mut line)
            .expect("serve prints its addresses");
        line.trim()
            .strip_prefix(prefix)
            .unwrap_or_else(|| panic!("expected {prefix:?}, got {line:?}"))
            .to_string()
    };
    let gui: std::net::SocketAddr = field("GUI: http://")
        .split('/')
        .next()
        .and_then(|a| a.parse().ok())
        .expect("GUI address");
    let link: std::net::SocketAddr = field("robot link: ").parse().expect("link address");
    let until = Instant::now() + Duration::from_secs(secs);
    let browser = std::thread::spawn(move || gui_poller(gui, 4, until));
    let pollers = std::thread::spawn(move || measure(link, clients, secs));
    let warm_up = Duration::from_secs((secs / 10).clamp(5, 60));
    std::thread::sleep(warm_up);
    let start = sample(pid);
    let mut peak = start;
    let started = Instant::now();
    println!(
        "soak start (after {} s): RSS {:.1} MiB, {} threads, {} descriptors",
        warm_up.as_secs(),
        start.0,
        start.1,
        start.2
    );
    // The last sample is taken 2 s before the end, with every client still connected.
    let last = until - Duration::from_secs(2);
    let mut end = start;
    while Instant::now() < last {
        std::thread::sleep(
            Duration::from_secs(60).min(last.saturating_duration_since(Instant::now())),
        );
        let now = sample(pid);
        end = now;
        peak = (peak.0.max(now.0), peak.1.max(now.1), peak.2.max(now.2));
        println!(
            "soak at {:>5.0} s: RSS {:.1} MiB, {} threads, {} descriptors",
            warm_up.as_secs_f64() + started.elapsed().as_secs_f64(),
            now.0,
            now.1,
            now.2
        );
    }
    let (latencies, missed) = pollers.join().expect("pollers");
    let gui_requests = browser.join().expect("GUI poller");
    let _ = Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status();
    let exited = child.wait().expect("serve exits");
    println!(
        "soak: {secs} s, {clients} link clients polling every 100 ms, GUI polled ({gui_requests} requests); serve exited on SIGTERM with {exited}"
    );
    println!(
        "soak end: RSS {:.1} MiB (start {:.1}, peak {:.1}), {} threads (start {}, peak {}), {} descriptors (start {}, peak {})",
        end.0, start.0, peak.0, end.1, start.1, peak.1, end.2, start.2, peak.2
    );
    println!("{}", report(&latencies, missed));
    assert!(exited.success(), "serve must exit cleanly on SIGTERM");
    assert_eq!(missed, 0, "missed replies");
}

fn main() {
    let smoke = std::env::args().any(|a| a == "--test");
    if std::env::args().any(|a| a == "--soak") {
        let clients = env_or("LINK_LOAD_CLIENTS", 100) as usize;
        soak(
            clients,
            env_or("LINK_LOAD_SECS", if smoke { 20 } else { 1800 }),
        );
        return;
    }
    let clients = env_or("LINK_LOAD_CLIENTS", if smoke { 20 } else { 100 }) as usize;
    let secs = env_or("LINK_LOAD_SECS", if smoke { 2 } else { 60 });
    if std::env::args().any(|a| a == "--tracker") {
        with_tracker(clients, secs);
        return;
    }
    // The clients stand for robots on as many hosts: one address may hold them all.
    let limits = cuetrack::limits::Limits {
        link_connections_per_peer: clients.max(1),
        link_connections: clients.max(cuetrack::limits::Limits::default().link_connections),
        ..Default::default()
    };
    let server = LinkServer::start_with(
        "127.0.0.1:0",
        SafetyConfig {
            robot_m: glam::DVec2::ZERO,
            radius_m: 2.0,
            watchdog_s: 0.2,
            token: "load".into(),
        },
        limits,
    )
    .expect("link server");
    let addr = server.local_addr();
    let server = Arc::new(server);
    let running = Arc::new(AtomicBool::new(true));
    let publisher = {
        let (server, running) = (server.clone(), running.clone());
        std::thread::spawn(move || {
            let mut frame = 0;
            let mut worst = Duration::ZERO;
            while running.load(Ordering::Relaxed) {
                let t = Instant::now();
                server.publish(snapshot(frame));
                worst = worst.max(t.elapsed());
                frame += 1;
                std::thread::sleep(Duration::from_millis(40));
            }
            (frame, worst)
        })
    };
    let (latencies, missed) = measure(addr, clients, secs);
    running.store(false, Ordering::Relaxed);
    let (frames, worst_publish) = publisher.join().expect("publisher");
    println!(
        "link load: {clients} clients x {secs} s, polls every 100 ms, {frames} frame sets published at 25 fps"
    );
    println!(
        "{}  worst publish {:.3} ms  dropped lines {}",
        report(&latencies, missed),
        worst_publish.as_secs_f64() * 1e3,
        server.dropped_lines()
    );
    assert_eq!(missed, 0, "missed replies");
}
