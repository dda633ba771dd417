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

/// Renders a scenario into a fresh folder. Under `CUETRACK_SCENE_CACHE=<folder>` (CI sets
/// it, one per run) a built-in scenario is rendered once per seed, for the longest run
/// asked so far, and each test gets its own copy: a shorter scene is the longer one's
/// prefix (a render is causal), cut to its first frames, truth and lighting rows, with
/// its frame count in `scenario.toml`. `synth_geometry::a_cut_scene_is_a_shorter_render`
/// checks that a cut is byte for byte the shorter render.
pub fn synth(scenario: &str, seed: u64, frames: u32) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("scene");
    let builtin = !scenario.contains('/') && !scenario.ends_with(".toml");
    match std::env::var_os("CUETRACK_SCENE_CACHE") {
        Some(cache) if builtin => {
            let full = cached_scene(Path::new(&cache), scenario, seed, frames);
            cut_scene(&full, frames, &out);
        }
        _ => render(scenario, seed, frames, &out),
    }
    (dir, out)
}

/// `cuetrack synth` of `frames` frames into `out`.
pub fn render(scenario: &str, seed: u64, frames: u32, out: &Path) {
    ok(&[
        "synth",
        "--scenario",
        scenario,
        "--seed",
        &seed.to_string(),
        "--frames",
        &frames.to_string(),
        "--out",
        s(out),
    ]);
}

/// The cache's render of `scenario` with `seed` of at least `frames` frames
/// (`<cache>/<scenario>-<seed>/<frames>`), rendered now if there is none. A render goes
/// to a private folder first and is renamed into place, so that tests (and test binaries)
/// asking at once never see half a scene.
fn cached_scene(cache: &Path, scenario: &str, seed: u64, frames: u32) -> PathBuf {
    let root = cache.join(format!("{scenario}-{seed}"));
    let longest = || -> Option<(u32, PathBuf)> {
        std::fs::read_dir(&root)
            .ok()?
            .flatten()
            .filter_map(|e| Some((e.file_name().to_str()?.parse::<u32>().ok()?, e.path())))
            .max_by_key(|(n, _)| *n)
    };
    if let Some((n, path)) = longest()
        && n >= frames
    {
        return path;
    }
    std::fs::create_dir_all(&root).unwrap();
    let private = tempfile::tempdir_in(&root).unwrap();
    let rendered = private.path().join("scene");
    render(scenario, seed, frames, &rendered);
    let target = root.join(frames.to_string());
    // Another test may have put the same render there first: theirs is as good.
    let _ = std::fs::rename(&rendered, &target);
    target
}

/// Copies the first `frames` frames of the scene `full` to `out`, as a render of
/// `frames` frames would have written them.
pub fn cut_scene(full: &Path, frames: u32, out: &Path) {
    copy_tree(&full.join("background"), &out.join("background"), u32::MAX);
    copy_tree(&full.join("frames"), &out.join("frames"), frames);
    std::fs::copy(full.join("rig.toml"), out.join("rig.toml")).unwrap();
    // The furniture's states do not depend on the length.
    std::fs::copy(full.join("objects.csv"), out.join("objects.csv")).unwrap();
    for table in ["gt.csv", "lighting.csv", "cameras.csv"] {
        let text = std::fs::read_to_string(full.join(table)).unwrap();
        let kept: String = text
            .split_inclusive('\n')
            .enumerate()
            .filter(|(i, line)| {
                *i == 0
                    || line
                        .split(',')
                        .next()
                        .and_then(|f| f.parse::<u32>().ok())
                        .is_some_and(|f| f < frames)
            })
            .map(|(_, line)| line)
            .collect();
        std::fs::write(out.join(table), kept).unwrap();
    }
    let scenario = std::fs::read_to_string(full.join("scenario.toml")).unwrap();
    let mut top_level = true;
    let cut: String = scenario
        .split_inclusive('\n')
        .map(|line| {
            top_level &= !line.starts_with('[');
            if top_level && line.starts_with("frames = ") {
                format!("frames = {frames}\n")
            } else {
                line.to_string()
            }
        })
        .collect();
    std::fs::write(out.join("scenario.toml"), cut).unwrap();
}

/// Copies the camera folders of `from` (each of `NNNNNN.png` frames) into `to`, the
/// frames numbered below `frames`.
fn copy_tree(from: &Path, to: &Path, frames: u32) {
    for camera in std::fs::read_dir(from).unwrap().flatten() {
        let dest = to.join(camera.file_name());
        std::fs::create_dir_all(&dest).unwrap();
        for frame in std::fs::read_dir(camera.path()).unwrap().flatten() {
            let name = frame.file_name();
            let index = name
                .to_str()
                .and_then(|n| n.strip_suffix(".png"))
                .and_then(|n| n.parse::<u32>().ok());
            if index.is_some_and(|i| i < frames) {
                std::fs::copy(frame.path(), dest.join(&name)).unwrap();
            }
        }
    }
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

/// A loopback port free at the moment of asking.
/// A loopback port that is free for TCP (the link, the GUI) and UDP (Zenoh's QUIC) alike.
pub fn free_port() -> u16 {
    loop {
        let tcp = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let port = tcp.local_addr().unwrap().port();
        if std::net::UdpSocket::bind(("127.0.0.1", port)).is_ok() {
            return port;
        }
    }
}

/// The `(frame, id, x, y)` rows of a tracks or ground-truth CSV (`frame,id,x,y,z`).
pub fn rows(path: &Path) -> Vec<(u64, u64, f64, f64)> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[0].parse().unwrap(),
                f[1].parse().unwrap(),
                f[2].parse().unwrap(),
                f[3].parse().unwrap(),
            )
        })
        .collect()
}
