//! `cuetrack serve` end to end: a replayed synthetic scene, the robot link, the safety
//! stop. A person walks to within 2 m of the configured robot position: the stop reaches a
//! connected client in the frame set of the crossing (by the tracker's own estimate);
//! pausing the source asserts the stop within the watchdog period; a reset without the
//! token is refused. Also the example config parses.

mod common;

use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use common::{Served, serve_config, synth};
use serde_json::Value;

const TOKEN: &str = "t0ken";

/// These tests time a real-time replay against a 200 ms watchdog: one at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn connect(addr: &str) -> (TcpStream, BufReader<TcpStream>) {
    let stream = TcpStream::connect(addr).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    (stream.try_clone().unwrap(), BufReader::new(stream))
}

fn read(reader: &mut BufReader<TcpStream>) -> Value {
    let mut line = String::new();
    assert!(reader.read_line(&mut line).unwrap() > 0, "link closed");
    serde_json::from_str(&line).unwrap()
}

/// Starts `cuetrack serve` on a synth output with the link on a free port, writing tracks
/// to `tracks`; `extra` adds flags. Returns the process and its stdout.
fn spawn_serve(
    scene: &std::path::Path,
    tracks: &std::path::Path,
    extra: &[&str],
) -> (std::process::Child, BufReader<std::process::ChildStdout>) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_cuetrack"))
        .arg("serve")
        .arg("--input")
        .arg(scene)
        .arg("--rig")
        .arg(scene.join("rig.toml"))
        .arg("--background")
        .arg(scene.join("background"))
        .args(["--link", "127.0.0.1:0", "--gui", "127.0.0.1:0"])
        .args(extra)
        .arg("--out")
        .arg(tracks)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = BufReader::new(child.stdout.take().unwrap());
    (child, stdout)
}

/// The three lines `serve` prints at start: the GUI's URL, the link's address, the token.
fn read_ready(stdout: &mut BufReader<std::process::ChildStdout>) -> (String, String, String) {
    let mut field = |prefix: &str| {
        let mut line = String::new();
        stdout.read_line(&mut line).unwrap();
        line.trim()
            .strip_prefix(prefix)
            .unwrap_or_else(|| panic!("expected {prefix:?}, got {line:?}"))
            .to_string()
    };
    (
        field("GUI: "),
        field("robot link: "),
        field("control token: "),
    )
}

#[test]
fn the_stop_reaches_a_client_in_the_frame_set_of_the_crossing() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (_dir, scene) = synth("pair-crossing", 7, 60);
    // The robot stands beside the crossing: everyone starts more than 2.4 m away and one
    // person later passes within 1.8 m (checked on the ground truth).
    let robot = (1.9, 0.0);
    let gt = common::rows(&scene.join("gt.csv"));
    let distance =
        |g: &(u64, u64, f64, f64)| ((g.2 - robot.0).powi(2) + (g.3 - robot.1).powi(2)).sqrt();
    assert!(gt.iter().filter(|g| g.0 < 5).all(|g| distance(g) > 2.4));
    assert!(gt.iter().any(|g| distance(g) < 1.8));
    let tracks = scene.join("live.csv");
    let robot_arg = format!("{},{}", robot.0, robot.1);
    let (mut child, mut stdout) =
        spawn_serve(&scene, &tracks, &["--token", TOKEN, "--robot", &robot_arg]);
    let (_gui, addr, _token) = read_ready(&mut stdout);
    let (mut writer, mut reader) = connect(&addr);
    assert_eq!(read(&mut reader)["stop"], true, "starts stopped");
    // A reset without the right token is refused; with it, once frames flow, it clears.
    writer
        .write_all(b"{\"request\":\"reset\",\"token\":\"guess\"}\n")
        .unwrap();
    loop {
        let v = read(&mut reader);
        if v["reply"] == "error" {
            assert!(v["message"].as_str().unwrap().contains("token"), "{v}");
            break;
        }
    }
    let started = Instant::now();
    loop {
        writer
            .write_all(format!("{{\"request\":\"reset\",\"token\":\"{TOKEN}\"}}\n").as_bytes())
            .unwrap();
        let v = loop {
            let v = read(&mut reader);
            if v["reply"] == "reset" || v["reply"] == "error" {
                break v;
            }
        };
        if v["reply"] == "reset" {
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(5),
            "never clear: {v}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let stop = loop {
        let v = read(&mut reader);
        if v["reply"] == "safety_event" && v["stop"] == true {
            break v;
        }
    };
    assert!(
        stop["reason"].as_str().unwrap().contains("safety radius"),
        "{stop}"
    );
    let status = child.wait().unwrap();
    assert!(status.success());
    // The first frame set in which a tracked target is within 2 m of the robot.
    let crossing = std::fs::read_to_string(&tracks)
        .unwrap()
        .lines()
        .skip(1)
        .find_map(|l| {
            let f: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            let d = ((f[2] - robot.0).powi(2) + (f[3] - robot.1).powi(2)).sqrt();
            (d < 2.0).then_some(f[0] as u64)
        })
        .expect("someone crosses");
    assert_eq!(stop["frame"].as_u64(), Some(crossing), "{stop}");
}

/// A source that delivers `n` frame sets of an input, then hangs until stopped.
struct Stalling {
    inner: cuetrack::source::Replay,
    left: u32,
    stop: Arc<AtomicBool>,
}

impl cuetrack::source::FrameSource for Stalling {
    fn cameras(&self) -> &[String] {
        self.inner.cameras()
    }
    fn next_set(
        &mut self,
    ) -> Result<Option<cuetrack::source::FrameSet>, cuetrack::source::SourceError> {
        if self.left == 0 {
            while !self.stop.load(std::sync::atomic::Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(5));
            }
            return Ok(None);
        }
        self.left -= 1;
        self.inner.next_set()
    }
    fn len_hint(&self) -> Option<u64> {
        None
    }
}

#[test]
fn a_paused_source_asserts_the_stop_within_the_watchdog_period() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (_dir, scene) = synth("single", 3, 40);
    let mut config = serve_config(&scene, TOKEN);
    config.robot.position_m = [100.0, 100.0];
    let rig = cuetrack::rig::Rig::load(&config.rig).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let source = Stalling {
        inner: cuetrack::source::Replay::open(&scene, &rig, false).unwrap(),
        left: 25,
        stop: stop.clone(),
    };
    let served = Served::start(config, Some(Box::new(source)), stop);
    let addr = served.link;
    let (mut writer, mut reader) = connect(&addr.to_string());
    // Clear the initial stop, then watch the frames until they stop coming.
    let mut last_frame_at = Instant::now();
    let mut cleared = false;
    writer
        .write_all(b"{\"request\":\"subscribe\",\"interval_ms\":10}\n")
        .unwrap();
    let mut last_frame = None;
    let event = loop {
        let v = read(&mut reader);
        if v["reply"] == "targets" {
            if !cleared && v["frame"].as_u64() > Some(0) {
                writer
                    .write_all(
                        format!("{{\"request\":\"reset\",\"token\":\"{TOKEN}\"}}\n").as_bytes(),
                    )
                    .unwrap();
            }
            if last_frame != v["frame"].as_u64() {
                last_frame = v["frame"].as_u64();
                last_frame_at = Instant::now();
            }
        }
        if v["reply"] == "reset" {
            cleared = true;
        }
        if cleared && v["reply"] == "safety_event" && v["stop"] == true {
            break v;
        }
    };
    let waited = last_frame_at.elapsed();
    assert!(
        event["reason"].as_str().unwrap().contains("no frame set"),
        "{event}"
    );
    // 200 ms watchdog; the last frame is seen by the 10 ms subscription up to 10 ms late.
    assert!(
        waited >= Duration::from_millis(150) && waited <= Duration::from_millis(300),
        "{waited:?}"
    );
    let summary = served.finish();
    assert_eq!(summary.frame_sets, 25);
}

#[test]
fn the_example_config_parses_and_bad_ones_name_the_file() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/serve.toml");
    let config = cuetrack::serve::ServeConfig::load(&path).unwrap();
    assert_eq!(config.link, "127.0.0.1:7700");
    assert_eq!(config.robot.radius_m, 2.0);
    assert!(config.rig.ends_with("target/demo/rig.toml"));
    assert_eq!(
        config.limits,
        cuetrack::limits::Limits::default(),
        "lists the defaults"
    );
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "rig = \"r\"\ninput = \"i\"\nbackground = \"b\"\n[robot]\nradius_m = -1\n",
    )
    .unwrap();
    let e = cuetrack::serve::ServeConfig::load(&bad)
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad.toml") && e.contains("radius_m"), "{e}");
    std::fs::write(
        &bad,
        "rig = \"r\"\ninput = \"i\"\nbackground = \"b\"\ncolour = 1\n",
    )
    .unwrap();
    let e = cuetrack::serve::ServeConfig::load(&bad)
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad.toml") && e.contains("colour"), "{e}");
    std::fs::write(
        &bad,
        "rig = \"r\"\ninput = \"i\"\nbackground = \"b\"\n[limits]\nmax_header_bytes = 10\n",
    )
    .unwrap();
    let e = cuetrack::serve::ServeConfig::load(&bad)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("bad.toml") && e.contains("limits.max_header_bytes"),
        "{e}"
    );
    // A token file: its first line; an empty one is refused.
    let token = dir.path().join("token");
    std::fs::write(&token, "s3cret\n").unwrap();
    let mut config = config;
    config.token_file = Some(token.clone());
    assert_eq!(config.control_token().unwrap().as_deref(), Some("s3cret"));
    std::fs::write(&token, "\n").unwrap();
    let e = config.control_token().unwrap_err().to_string();
    assert!(e.contains("token") && e.contains("empty"), "{e}");
}

/// SIGTERM (as Ctrl-C) stops a looping replay cleanly: exit status 0, tracks flushed.
#[test]
fn sigterm_is_a_clean_shutdown() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (_dir, scene) = synth("single", 5, 10);
    let tracks = scene.join("live.csv");
    let (mut child, mut stdout) = spawn_serve(&scene, &tracks, &["--loop"]);
    let (gui, _link, token) = read_ready(&mut stdout);
    assert!(gui.starts_with("http://127.0.0.1:"), "{gui}");
    assert!(
        gui.ends_with('/') && !gui.contains(&token),
        "no token in the address: {gui}"
    );
    assert_eq!(token.len(), 24, "a random token");
    // Past one loop of the 10 frame sets (0.4 s at 25 fps).
    std::thread::sleep(Duration::from_millis(900));
    let killed = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let status = child.wait().unwrap();
    assert!(status.success(), "{status:?}");
    let rows: Vec<u64> = std::fs::read_to_string(&tracks)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert!(
        rows.iter().any(|&f| f >= 10),
        "looped past the input's end: {rows:?}"
    );
}
