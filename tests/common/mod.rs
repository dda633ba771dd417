//! Helpers shared by the integration tests: finding `../shared/data`, and skipping
//! visibly (or failing, under `CI=true`) when something a test needs is missing.

#![allow(dead_code)] // each test binary uses its own subset

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true")
}

/// Under `CI=true` a missing prerequisite is a failure; elsewhere the test skips and says
/// why. The message goes straight to stderr, past the test harness's output capture, so it
/// shows in a plain `cargo test` run.
pub fn skip_or_fail(reason: &str) {
    if in_ci() {
        panic!("{reason}, and CI=true requires it");
    }
    let _ = writeln!(std::io::stderr(), "SKIPPED: {reason}");
}

/// `../shared/data/<sub>` beside the repository, if it is there.
pub fn shared_data(sub: &str) -> Option<PathBuf> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(sub);
    if path.exists() {
        return Some(path);
    }
    skip_or_fail(&format!(
        "{} not found (a fresh clone without ../shared/data)",
        path.display()
    ));
    None
}

/// Runs the `cuetrack` binary.
pub fn cuetrack(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cuetrack"))
        .args(args)
        .output()
        .expect("cuetrack runs")
}

/// Runs `cuetrack` and returns its stdout; fails the test if it fails.
pub fn ok(args: &[&str]) -> String {
    let out = cuetrack(args);
    assert!(
        out.status.success(),
        "cuetrack {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// Runs `cuetrack`, expects a clean error exit (not a panic) and returns its stderr.
pub fn fails(args: &[&str]) -> String {
    let out = cuetrack(args);
    assert!(!out.status.success(), "cuetrack {args:?} should fail");
    assert_eq!(
        out.status.code(),
        Some(1),
        "a clean error exit, not a panic"
    );
    String::from_utf8(out.stderr).unwrap()
}

/// The GPU context for a GPU test: `None` (with a printed reason) when there is no usable
/// Vulkan adapter outside CI; under `CI=true` a missing adapter, or one that is not Vulkan
/// (wgpu falls back to GL when the Vulkan driver is missing), fails the test.
pub fn gpu() -> Option<cuetrack::gpu::GpuContext> {
    match cuetrack::gpu::GpuContext::new() {
        Ok(ctx) if ctx.adapter.backend == wgpu::Backend::Vulkan => {
            let _ = writeln!(std::io::stderr(), "GPU adapter: {}", ctx.adapter);
            Some(ctx)
        }
        Ok(ctx) => {
            skip_or_fail(&format!("the GPU adapter is {}, not Vulkan", ctx.adapter));
            None
        }
        Err(e) => {
            skip_or_fail(&format!("no GPU adapter ({e})"));
            None
        }
    }
}

// The tracker through the command line: render, run, score.

pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Renders a scenario into a fresh folder.
pub fn synth(scenario: &str, seed: u64, frames: u32) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("scene");
    ok(&[
        "synth",
        "--scenario",
        scenario,
        "--seed",
        &seed.to_string(),
        "--frames",
        &frames.to_string(),
        "--out",
        s(&out),
    ]);
    (dir, out)
}

/// `cuetrack run` with the given input, rig, background and output.
pub fn run_args(input: &Path, rig: &Path, background: &Path, out: &Path) -> Vec<String> {
    [
        "run",
        "--input",
        s(input),
        "--rig",
        s(rig),
        "--background",
        s(background),
        "--out",
        s(out),
    ]
    .map(String::from)
    .to_vec()
}

pub fn strs(args: &[String]) -> Vec<&str> {
    args.iter().map(String::as_str).collect()
}

/// Tracks a synth output with its own rig and background; `extra` adds options.
pub fn run(scene: &Path, tracks: &Path, extra: &[&str]) -> String {
    let mut args = run_args(
        scene,
        &scene.join("rig.toml"),
        &scene.join("background"),
        tracks,
    );
    args.extend(extra.iter().map(|a| a.to_string()));
    ok(&strs(&args))
}

pub fn metrics(scene: &Path, tracks: &Path) -> serde_json::Value {
    let json = ok(&[
        "eval",
        "--gt",
        s(&scene.join("gt.csv")),
        "--tracks",
        s(tracks),
        "--json",
    ]);
    serde_json::from_str(&json).unwrap()
}

pub fn assert_bar(name: &str, m: &serde_json::Value) {
    let (mota, idf1, motp) = (
        m["mota"].as_f64().unwrap(),
        m["idf1"].as_f64().unwrap(),
        m["motp_m"].as_f64().unwrap(),
    );
    eprintln!("{name}: MOTA {mota:.3} IDF1 {idf1:.3} MOTP {motp:.3} m");
    assert!(
        mota >= 0.9 && idf1 >= 0.9 && motp <= 0.15,
        "{name} misses the bar: {m}"
    );
}

/// A `serve` config for a rendered scene: the link and the GUI on free ports, `token` as
/// the control token, everything else at its default.
pub fn serve_config(scene: &Path, token: &str) -> cuetrack::serve::ServeConfig {
    let mut config = cuetrack::serve::ServeConfig::new(
        scene.join("rig.toml"),
        scene.to_path_buf(),
        scene.join("background"),
    );
    config.link = "127.0.0.1:0".into();
    config.gui = "127.0.0.1:0".into();
    config.token = Some(token.into());
    config
}

type ServeResult = Result<cuetrack::serve::ServeSummary, cuetrack::serve::ServeError>;

/// `serve` running in a thread, with the addresses it listens on.
pub struct Served {
    pub gui: std::net::SocketAddr,
    pub link: std::net::SocketAddr,
    pub stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: std::thread::JoinHandle<ServeResult>,
}

impl Served {
    /// Starts `serve::run` (on `source`, or the config's input) and waits until it listens.
    pub fn start(
        config: cuetrack::serve::ServeConfig,
        source: Option<Box<dyn cuetrack::source::FrameSource>>,
        stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    ) -> Served {
        let (tx, rx) = std::sync::mpsc::channel();
        let thread = {
            let stop = stop.clone();
            std::thread::spawn(move || {
                cuetrack::serve::run(&config, source, stop, |ready| {
                    let _ = tx.send((ready.gui, ready.link));
                })
            })
        };
        let (gui, link) = rx
            .recv_timeout(std::time::Duration::from_secs(60))
            .expect("serve listens");
        Served {
            gui,
            link,
            stop,
            thread,
        }
    }

    /// Waits for the run to end by itself (its input ran out).
    #[allow(dead_code)]
    pub fn join(self) -> cuetrack::serve::ServeSummary {
        self.thread.join().expect("serve thread").expect("serve")
    }

    /// Raises the stop flag and waits for the run's end.
    pub fn finish(self) -> cuetrack::serve::ServeSummary {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        self.thread.join().expect("serve thread").expect("serve")
    }
}
