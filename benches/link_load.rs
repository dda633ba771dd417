//! Load on the robot link: 100 clients on loopback, each polling `targets` every 100 ms (the
//! paper's rate) while a publisher feeds frame sets at 25 fps, for 60 s; reports the reply
//! latency (p50, p99, max) and any missed reply (a poll without its reply within 1 s).
//!
//!     cargo bench --bench link_load                 # 100 clients, 60 s
//!     cargo bench --bench link_load -- --test       # CI smoke: 20 clients, 2 s
//!
//! `LINK_LOAD_CLIENTS` and `LINK_LOAD_SECS` override the size.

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
        targets: (1..=8)
            .map(|id| TargetSnapshot {
                id,
                position_m: [3.0 + id as f64 * 0.4, (frame as f64 * 0.01).sin(), 0.0],
                velocity_m_s: [0.1, 0.2, 0.0],
                visible_cameras: vec![0, 1, 2, 3],
            })
            .collect(),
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

fn main() {
    let smoke = std::env::args().any(|a| a == "--test");
    let clients = env_or("LINK_LOAD_CLIENTS", if smoke { 20 } else { 100 }) as usize;
    let secs = env_or("LINK_LOAD_SECS", if smoke { 2 } else { 60 });
    let server = LinkServer::start(
        "127.0.0.1:0",
        SafetyConfig {
            robot_m: glam::DVec2::ZERO,
            radius_m: 2.0,
            watchdog_s: 0.2,
            token: "load".into(),
        },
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
    running.store(false, Ordering::Relaxed);
    let (frames, worst_publish) = publisher.join().expect("publisher");
    latencies.sort();
    let at = |q: f64| {
        latencies
            .get(((latencies.len() as f64 - 1.0) * q).round() as usize)
            .copied()
            .unwrap_or_default()
    };
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    println!(
        "link load: {clients} clients x {secs} s, polls every 100 ms, {frames} frame sets published at 25 fps"
    );
    println!(
        "replies {}  missed {missed}  latency p50 {:.3} ms  p99 {:.3} ms  max {:.3} ms  worst publish {:.3} ms  dropped lines {}",
        latencies.len(),
        ms(at(0.5)),
        ms(at(0.99)),
        ms(latencies.last().copied().unwrap_or_default()),
        ms(worst_publish),
        server.dropped_lines()
    );
    assert_eq!(missed, 0, "missed replies");
}
