//! `cuetrack serve` and `cuetrack demo`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use cuetrack::eval::{self, TrackTable};

use super::common::*;

#[derive(clap::Args)]
pub(crate) struct DemoArgs {
    /// A builtin scenario (cuetrack synth --list) or a scenario file.
    #[arg(long, default_value = cuetrack::demo::DEFAULT_SCENARIO)]
    scenario: String,
    /// The scene's random seed.
    #[arg(long, default_value_t = cuetrack::synth::DEFAULT_SEED)]
    seed: u64,
    /// Frame sets in the scene (rendered once per scenario, seed and length).
    #[arg(long, default_value_t = cuetrack::demo::DEFAULT_FRAMES,
          value_parser = clap::value_parser!(u32).range(1..))]
    frames: u32,
    /// Run the scene once as fast as the tracker goes, then print the tracking metrics
    /// against its ground truth and exit.
    #[arg(long)]
    headless: bool,
    /// With --headless: the metrics as one JSON object.
    #[arg(long)]
    json: bool,
    /// Where rendered scenes are kept (default $CUETRACK_CACHE, $XDG_CACHE_HOME/cuetrack
    /// or ~/.cache/cuetrack).
    #[arg(long)]
    cache: Option<PathBuf>,
    /// The web GUI's address (default 127.0.0.1:8080; --headless: a free port).
    #[arg(long)]
    gui: Option<String>,
    /// The robot link's address (default 127.0.0.1:7700; --headless: a free port).
    #[arg(long)]
    link: Option<String>,
    /// The control token (default: a random one, printed). On the command line it shows in
    /// `ps` to every user of the machine: prefer --token-file or CUETRACK_TOKEN.
    #[arg(long, env = "CUETRACK_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// A file whose first line is the control token (default: none).
    #[arg(long, conflicts_with = "token")]
    token_file: Option<PathBuf>,
    /// Where the image work runs (segmentation, HSV, particle scoring): cpu, gpu (any
    /// adapter, lavapipe included) or auto (the GPU when the adapter is a real GPU, else
    /// the CPU).
    #[arg(long, value_enum, default_value = "cpu")]
    backend: Backend,
    /// The cues, comma-separated: colour, edges, motion, flow (default: the config's
    /// `[cue] enabled`).
    #[arg(long, value_parser = parse_cues)]
    cues: Option<CueList>,
    /// How the cues are weighed: adaptive (rated online by the SVMs; the default) or
    /// fixed (the config's weights). Overrides `[rating] adaptive`.
    #[arg(long, value_enum)]
    fusion: Option<Fusion>,
}

#[derive(clap::Args)]
pub(crate) struct ServeArgs {
    /// Serve configuration (TOML; fixtures/serve.toml lists every field). The flags below
    /// override it; without it --rig, --input and --background are needed.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Rig file (TOML; default: the config's `rig`; needed without --config).
    #[arg(long)]
    rig: Option<PathBuf>,
    /// An offline input (synth output, image folders, videos), replayed at its frame rate
    /// (default: the config's `input`, unless cameras are given).
    #[arg(long)]
    input: Option<PathBuf>,
    /// Background: a model from `cuetrack background` or a folder of per-camera
    /// empty-scene frames (default: the config's `background`; needed without --config).
    #[arg(long)]
    background: Option<PathBuf>,
    /// A live V4L2 camera (repeat, in rig order) instead of --input; needs the `v4l`
    /// feature (default: the config's `cameras`, if any).
    #[arg(long = "camera")]
    cameras: Vec<String>,
    /// Take the cameras from camera nodes (`cuetrack node`) instead of --input: listen on
    /// this Zenoh endpoint, e.g. quic/0.0.0.0:7447, always over QUIC with the node key
    /// (default: the config's `[nodes]`).
    #[arg(long, value_name = "ENDPOINT")]
    nodes: Option<String>,
    /// With --nodes: the site in the key expressions (default "default").
    #[arg(long)]
    site: Option<String>,
    /// With --nodes: the node key file, made (mode 0600) where it does not exist; every
    /// node must present the key (default: the config's, else
    /// ~/.local/state/cuetrack/node.key).
    #[arg(long)]
    node_key_file: Option<PathBuf>,
    /// Replay the input again and again.
    #[arg(long = "loop")]
    looping: bool,
    /// The input's ground truth (frame,id,x,y,z CSV, such as a synth output's gt.csv):
    /// the GUI shows the true positions and live MOTA and IDF1. Default: the config's
    /// `ground_truth`, else none.
    #[arg(long)]
    ground_truth: Option<PathBuf>,
    /// The robot link's address (default 127.0.0.1:7700).
    #[arg(long)]
    link: Option<String>,
    /// The web GUI's address (default 127.0.0.1:8080).
    #[arg(long)]
    gui: Option<String>,
    /// Allow the link and the GUI to listen on addresses other machines can reach.
    #[arg(long)]
    allow_remote: bool,
    /// Stop after this many frame sets (default: no limit).
    #[arg(long)]
    frames: Option<u64>,
    /// The control token for `reset`, `select` and the GUI's controls (default: the
    /// config's, else a random one, printed at start). On the command line it shows in `ps`
    /// to every user of the machine: prefer --token-file or CUETRACK_TOKEN.
    #[arg(long, env = "CUETRACK_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// A file whose first line is the control token (default: none).
    #[arg(long, conflicts_with = "token")]
    token_file: Option<PathBuf>,
    /// The robot's floor position, "x,y" in metres (default: the config's `[robot]`).
    #[arg(long, value_parser = parse_xy)]
    robot: Option<[f64; 2]>,
    /// Safety radius around the robot, metres (default 2).
    #[arg(long)]
    radius_m: Option<f64>,
    /// Tracks CSV, written as the run goes (default: none written).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Record the run into this new folder: every frame set the tracker takes, with its
    /// capture time, and the tracker's output. `cuetrack run --input DIR` replays it.
    /// Default: no recording.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Where the image work runs (segmentation, HSV, particle scoring): cpu, gpu (any
    /// adapter, lavapipe included) or auto (the GPU when the adapter is a real GPU, else
    /// the CPU). Default: the
    /// config's `backend`, else cpu.
    #[arg(long, value_enum)]
    backend: Option<Backend>,
    /// The cues, comma-separated: colour, edges, motion, flow (default: the config's
    /// `[cue] enabled`).
    #[arg(long, value_parser = parse_cues)]
    cues: Option<CueList>,
    /// How the cues are weighed: adaptive (rated online by the SVMs; the default) or
    /// fixed (the config's weights). Overrides `[rating] adaptive`.
    #[arg(long, value_enum)]
    fusion: Option<Fusion>,
}

pub(crate) fn serve_command(args: ServeArgs) -> Result<()> {
    use cuetrack::serve::{ServeConfig, run};
    let mut config = match &args.config {
        Some(path) => ServeConfig::load(path)?,
        None => {
            let need = |p: &Option<PathBuf>, flag: &str| {
                p.clone()
                    .ok_or_else(|| anyhow::anyhow!("serve: --{flag} is needed without --config"))
            };
            let input = if args.cameras.is_empty() && args.nodes.is_none() {
                need(&args.input, "input")?
            } else {
                PathBuf::new()
            };
            ServeConfig::new(
                need(&args.rig, "rig")?,
                input,
                need(&args.background, "background")?,
            )
        }
    };
    if let Some(p) = args.rig {
        config.rig = p;
    }
    if let Some(p) = args.input {
        config.input = p;
    }
    if let Some(p) = args.background {
        config.background = p;
    }
    if !args.cameras.is_empty() {
        config.cameras = args.cameras;
    }
    if let Some(listen) = args.nodes {
        config.nodes = Some(cuetrack::serve::NodesConfig::new(listen));
    }
    if let Some(site) = args.site {
        match config.nodes.as_mut() {
            Some(nodes) => nodes.site = site,
            None => anyhow::bail!("serve: --site needs --nodes (or a [nodes] table)"),
        }
    }
    if let Some(file) = args.node_key_file {
        match config.nodes.as_mut() {
            Some(nodes) => nodes.key_file = Some(file),
            None => anyhow::bail!("serve: --node-key-file needs --nodes (or a [nodes] table)"),
        }
    }
    config.r#loop |= args.looping;
    if let Some(l) = args.link {
        config.link = l;
    }
    if let Some(g) = args.gui {
        config.gui = g;
    }
    config.allow_remote |= args.allow_remote;
    if let Some(n) = args.frames {
        config.frames = Some(n);
    }
    if let Some(t) = args.token {
        config.token = Some(t);
        config.token_file = None;
    }
    if let Some(f) = args.token_file {
        config.token_file = Some(f);
        config.token = None;
    }
    if let Some(r) = args.robot {
        config.robot.position_m = r;
    }
    if let Some(r) = args.radius_m {
        config.robot.radius_m = r;
    }
    if let Some(r) = args.record {
        config.record = Some(r);
    }
    if let Some(g) = args.ground_truth {
        config.ground_truth = Some(g);
    }
    if let Some(o) = args.out {
        config.out = Some(o);
    }
    if let Some(b) = args.backend {
        config.backend = b.into();
    }
    if let Some(cues) = args.cues {
        config.tracker.cue.enabled = cues.0;
    }
    if let Some(f) = args.fusion {
        config.tracker.rating.adaptive = f.adaptive();
    }
    config
        .validate()
        .map_err(|e| anyhow::anyhow!("serve: {e}"))?;
    let summary = run(&config, None, stop_on_signal()?, print_ready)?;
    tracing::info!("served {} frame sets", summary.frame_sets);
    Ok(())
}

pub(crate) fn demo_command(args: DemoArgs) -> Result<()> {
    use cuetrack::demo;
    let cache = args.cache.clone().unwrap_or_else(demo::cache_dir);
    let bar = indicatif::ProgressBar::new(args.frames as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} rendering the demo scene once (cached) [{bar:30}] {pos}/{len}, {eta} left",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    // Without a terminal the bar is hidden: a line every tenth of the frames instead.
    let tenth = (args.frames / 10).max(1);
    let on_frame = |f: u32| {
        bar.inc(1);
        if bar.is_hidden() && (f + 1).is_multiple_of(tenth) {
            tracing::info!("rendered {} of {} frame sets", f + 1, args.frames);
        }
    };
    let (scene, rendered) = demo::scene(&cache, &args.scenario, args.seed, args.frames, &on_frame)
        .with_context(|| format!("preparing the demo scene in {}", cache.display()))?;
    bar.finish_and_clear();
    tracing::info!(
        "demo scene {} ({})",
        scene.display(),
        if rendered { "rendered now" } else { "cached" }
    );
    let mut config = demo::serve_config(&scene)?;
    config.backend = args.backend.into();
    if let Some(cues) = args.cues.clone() {
        config.tracker.cue.enabled = cues.0;
    }
    if let Some(f) = args.fusion {
        config.tracker.rating.adaptive = f.adaptive();
    }
    config.token = args.token.clone();
    config.token_file = args.token_file.clone();
    // Headless runs serve on free ports unless told otherwise, so that it never collides
    // with a running demo or serve.
    let any_port = || "127.0.0.1:0".to_string();
    if let Some(g) = args.gui.clone().or_else(|| args.headless.then(any_port)) {
        config.gui = g;
    }
    if let Some(l) = args.link.clone().or_else(|| args.headless.then(any_port)) {
        config.link = l;
    }
    if !args.headless {
        config.r#loop = true;
        let robot = config.robot.position_m;
        let radius = config.robot.radius_m;
        let ready = |ready: &cuetrack::serve::Ready| {
            print_ready(ready);
            // A closed stdout does not stop the demo: the GUI and the link serve on.
            let _ = outln!(
                "the robot (at {:.2}, {:.2} m, safety radius {radius} m) starts stopped, as a real \
                 cell must: press Reset in the GUI, with the control token, to arm it",
                robot[0],
                robot[1]
            );
        };
        let summary = cuetrack::serve::run(&config, None, stop_on_signal()?, ready)?;
        tracing::info!("served {} frame sets", summary.frame_sets);
        return Ok(());
    }
    // Headless: the same system without waiting, once through, then the metrics.
    config.realtime = false;
    let tracks = tempfile_path(&cache, "demo-tracks.csv");
    config.out = Some(tracks.clone());
    let started = std::time::Instant::now();
    let summary = cuetrack::serve::run(&config, None, stop_on_signal()?, |_| {})?;
    let seconds = started.elapsed().as_secs_f64();
    let gt = TrackTable::read(&scene.join("gt.csv"))?;
    let table = TrackTable::read(&tracks)?;
    let _ = std::fs::remove_file(&tracks);
    let metrics = eval::evaluate(&gt, &table, eval::DEFAULT_THRESHOLD_M)?;
    if args.json {
        let mut value = serde_json::to_value(&metrics)?;
        value["frame_sets"] = summary.frame_sets.into();
        value["seconds"] = seconds.into();
        outln!("{value}")?;
    } else {
        outln!(
            "demo: {} frame sets of {} (seed {}) in {seconds:.1} s",
            summary.frame_sets,
            args.scenario,
            args.seed
        )?;
        out!("{}", metrics.to_table())?;
    }
    Ok(())
}

/// A file name in `dir` no other process uses.
pub(crate) fn tempfile_path(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!("{}-{name}", std::process::id()))
}

/// A flag raised by Ctrl-C or SIGTERM.
pub(crate) fn stop_on_signal() -> Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.store(true, std::sync::atomic::Ordering::Relaxed))
        .context("installing the Ctrl-C / SIGTERM handler")?;
    Ok(stop)
}

/// Where the servers listen, on stdout; a closed stdout does not stop them.
pub(crate) fn print_ready(ready: &cuetrack::serve::Ready) {
    // The token is not put in the address: a browser would keep it in its history.
    let _ = outln!(
        "GUI: http://{}/\nrobot link: {}\ncontrol token: {}",
        ready.gui,
        ready.link,
        ready.token
    );
}
