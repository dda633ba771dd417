//! The `cuetrack` command line.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use glam::DVec3;

use cuetrack::background::{self, BackgroundModel};
use cuetrack::cue::CueName;
use cuetrack::eval::{self, TrackTable};
use cuetrack::output::{FrameRecord, JsonWriter, TracksWriter};
use cuetrack::rig::{self, Rig};
use cuetrack::synth;
use cuetrack::track::{self, Tracker, TrackerConfig};

#[derive(Parser)]
#[command(
    name = "cuetrack",
    version,
    about = "Tracks people in 3D from several calibrated cameras, live (GUI, robot link) or in batch"
)]
#[command(
    long_about = "cuetrack finds and tracks people in 3D from several calibrated, overlapping cameras.\n\
It segments each camera's frames against a trained background, detects people by scanning\n\
the floor with a 3D person box, and follows each with a particle filter that fuses colour,\n\
edges, motion and optical flow, weighted online by how well each cue suits the scene.\n\n\
Quick start:\n  \
cuetrack demo                         the whole system on a synthetic scene: open the GUI\n  \
cuetrack demo --headless              the same, once through, printing MOTA, IDF1, HOTA\n\n\
The batch path:\n  \
cuetrack synth --scenario four-people --seed 3 --frames 120 --out s\n  \
cuetrack run --input s --out s/tracks.csv\n  \
cuetrack eval --gt s/gt.csv --tracks s/tracks.csv\n\n\
Live: cuetrack serve --config serve.toml (fixtures/serve.toml lists every field).\n\
Set RUST_LOG=debug for more detail."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Import, inspect and check camera rigs.
    #[command(subcommand)]
    Rig(RigCommand),
    /// Render a synthetic multi-camera scene with ground truth.
    #[command(
        long_about = "Render a synthetic multi-camera scene with ground truth.\n\n\
Writes into --out: rig.toml, background/<camera>/NNNNNN.png (empty-scene frames),\n\
frames/<camera>/NNNNNN.png, gt.csv (frame,id,x,y,z of people inside the tracking\n\
area), lighting.csv (per-frame lighting) and scenario.toml (regenerates the output).\n\
Same scenario and seed give byte-identical output."
    )]
    Synth(SynthArgs),
    /// Score tracks against ground truth: CLEAR-MOT, IDF1 and HOTA.
    Eval(EvalArgs),
    /// Train a background model from empty-scene frames (or by a temporal median).
    Background(BackgroundArgs),
    /// Track people through a multi-camera sequence; writes tracks.csv.
    Run(RunArgs),
    /// Time the full per-frame step on a synthetic scene.
    Bench(BenchArgs),
    /// The visual cues beyond colour: calibration on scenes with ground truth.
    #[command(subcommand)]
    Cues(CuesCommand),
    /// Run the tracker live (cameras or a replayed input), serving the GUI and the robot
    /// link until stopped.
    Serve(ServeArgs),
    /// The whole system on a synthetic scene (rendered once, then cached): GUI, robot link,
    /// real-time replay. --headless runs it once without waiting and prints the metrics.
    Demo(DemoArgs),
}

#[derive(clap::Args)]
struct DemoArgs {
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
struct ServeArgs {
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

#[derive(Clone, Copy, ValueEnum)]
enum Fusion {
    Adaptive,
    Fixed,
}

impl Fusion {
    fn adaptive(self) -> bool {
        matches!(self, Fusion::Adaptive)
    }
}

/// `--cues`: a comma-separated cue list.
#[derive(Debug, Clone)]
struct CueList(Vec<CueName>);

fn parse_cues(s: &str) -> Result<CueList, String> {
    cuetrack::cue::parse_list(s).map(CueList)
}

fn parse_scale(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v > 0.0 && v <= 1.0 => Ok(v),
        _ => Err(format!("{s:?}: expected a number in (0, 1]")),
    }
}

fn parse_xy(s: &str) -> Result<[f64; 2], String> {
    let parts: Vec<&str> = s.split(',').collect();
    let [x, y] = parts.as_slice() else {
        return Err(format!("{s:?}: expected x,y in metres"));
    };
    let num = |t: &str| {
        t.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{s:?}: {t:?} is not a number"))
    };
    Ok([num(x)?, num(y)?])
}

fn serve_command(args: ServeArgs) -> Result<()> {
    use cuetrack::serve::{ServeConfig, run};
    let mut config = match &args.config {
        Some(path) => ServeConfig::load(path)?,
        None => {
            let need = |p: &Option<PathBuf>, flag: &str| {
                p.clone()
                    .ok_or_else(|| anyhow::anyhow!("serve: --{flag} is needed without --config"))
            };
            let input = if args.cameras.is_empty() {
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

fn demo_command(args: DemoArgs) -> Result<()> {
    use cuetrack::demo;
    let cache = args.cache.clone().unwrap_or_else(demo::cache_dir);
    let bar = indicatif::ProgressBar::new(args.frames as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} rendering the demo scene once (cached) [{bar:30}] {pos}/{len}, {eta} left",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let (scene, rendered) = demo::scene(&cache, &args.scenario, args.seed, args.frames, &|_| {
        bar.inc(1)
    })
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
        let summary = cuetrack::serve::run(&config, None, stop_on_signal()?, print_ready)?;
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
        println!("{value}");
    } else {
        println!(
            "demo: {} frame sets of {} (seed {}) in {seconds:.1} s",
            summary.frame_sets, args.scenario, args.seed
        );
        print!("{}", metrics.to_table());
    }
    Ok(())
}

/// A file name in `dir` no other process uses.
fn tempfile_path(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!("{}-{name}", std::process::id()))
}

/// A flag raised by Ctrl-C or SIGTERM.
fn stop_on_signal() -> Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.store(true, std::sync::atomic::Ordering::Relaxed))
        .context("installing the Ctrl-C / SIGTERM handler")?;
    Ok(stop)
}

fn print_ready(ready: &cuetrack::serve::Ready) {
    // The token is not put in the address: a browser would keep it in its history.
    println!("GUI: http://{}/", ready.gui);
    println!("robot link: {}", ready.link);
    println!("control token: {}", ready.token);
}

#[derive(clap::Args)]
struct BackgroundArgs {
    /// Input: a synth output, a folder of per-camera image folders, or of per-camera videos.
    #[arg(long)]
    input: PathBuf,
    /// Rig file (default: the input's rig.toml).
    #[arg(long)]
    rig: Option<PathBuf>,
    /// Output folder for the model.
    #[arg(long)]
    out: PathBuf,
    /// mean-spread needs empty frames; median tolerates people passing through.
    #[arg(long, value_enum, default_value = "mean-spread")]
    method: background::Method,
    /// Use at most this many frame sets (default: all).
    #[arg(long)]
    frames: Option<usize>,
}

/// Which implementation runs the image work of the per-frame step (segmentation, HSV,
/// particle scoring): `cpu`, `gpu` (any adapter, lavapipe included) or `auto` (the GPU
/// when the adapter is a real GPU, else the CPU).
#[derive(Clone, Copy, ValueEnum)]
enum Backend {
    Cpu,
    Gpu,
    Auto,
}

impl From<Backend> for track::Backend {
    fn from(b: Backend) -> track::Backend {
        match b {
            Backend::Cpu => track::Backend::Cpu,
            Backend::Gpu => track::Backend::Gpu,
            Backend::Auto => track::Backend::Auto,
        }
    }
}

#[derive(clap::Args)]
struct RunArgs {
    /// Input: a synth output, a recording (`serve --record`), a folder of per-camera
    /// image folders, or of per-camera videos. Required unless --print-config.
    #[arg(long, required_unless_present = "print_config")]
    input: Option<PathBuf>,
    /// Rig file (TOML; default: the input's rig.toml).
    #[arg(long)]
    rig: Option<PathBuf>,
    /// Background: a model from `cuetrack background`, or a folder of per-camera
    /// empty-scene frames (default: the input's background/).
    #[arg(long)]
    background: Option<PathBuf>,
    /// Where the tracks go: one row per reported target per frame set (see --out-format); required unless --print-config.
    #[arg(long, required_unless_present = "print_config")]
    out: Option<PathBuf>,
    /// The tracks' form: csv (frame,id,x,y,z with a header, frames from 0) or mot
    /// (MOTChallenge 3D rows frame,id,-1,-1,-1,-1,1,x,y,z, no header, frames from 1).
    #[arg(long, value_enum, default_value = "csv")]
    out_format: eval::TrackFormat,
    /// Print the effective tracker config (defaults, the config file, a recording's own
    /// and the flags, merged) as TOML and exit. The output is a valid --config file.
    #[arg(long)]
    print_config: bool,
    /// The tracker's seed (default 1; a recording's own).
    #[arg(long)]
    seed: Option<u64>,
    /// Tracker parameters (TOML, any fields of `TrackerConfig`; the rest keep their
    /// defaults; a recording's own by default). fixtures/tracker.toml lists them all.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Global particle budget N_p (default: the config's `particles`).
    #[arg(long)]
    particles: Option<usize>,
    /// The cues, comma-separated: colour, edges, motion, flow (default: the config's
    /// `[cue] enabled`).
    #[arg(long, value_parser = parse_cues)]
    cues: Option<CueList>,
    /// How the cues are weighed: adaptive (rated online by the SVMs; the default) or
    /// fixed (the config's weights). Overrides `[rating] adaptive`.
    #[arg(long, value_enum)]
    fusion: Option<Fusion>,
    /// Where the image work runs (segmentation, HSV, particle scoring): cpu, gpu (any
    /// adapter, lavapipe included) or auto (the GPU when the adapter is a real GPU, else
    /// the CPU).
    #[arg(long, value_enum, default_value = "cpu")]
    backend: Backend,
    /// With --backend gpu: a GPU failure mid-run ends the run with an error instead of
    /// carrying on on the CPU path (for tests and benchmarks that must run on the GPU).
    #[arg(long)]
    no_fallback: bool,
    /// Write one overlay image per frame set into this folder: every camera's view with
    /// the foreground tinted, each target's box and ID, the frame set and a legend
    /// (default: none written).
    #[arg(long)]
    overlay: Option<PathBuf>,
    /// The overlay's size: each camera's view at this fraction of its size, in (0, 1]
    /// (views are also kept at most 800 px wide).
    #[arg(long, default_value_t = 1.0, value_parser = parse_scale)]
    overlay_scale: f64,
    /// The overlay's encoding: png (lossless) or jpeg (quality 85, about a tenth of the
    /// size).
    #[arg(long, value_enum, default_value = "png")]
    overlay_format: cuetrack::output::ImageFormat,
    /// Write one occupancy map PNG per frame set into this folder: the detection scan's
    /// unexplained foreground per floor cell, with the area, metre axes, a colour bar and
    /// the detections (default: none written).
    #[arg(long)]
    occupancy_out: Option<PathBuf>,
    /// Write one JSON object per frame set into this file (default: none written).
    #[arg(long)]
    json_out: Option<PathBuf>,
    /// Stop after this many frame sets (default: no limit).
    #[arg(long)]
    frames: Option<u64>,
}

#[derive(clap::Args)]
struct BenchArgs {
    /// Where the image work runs (segmentation, HSV, particle scoring): cpu, gpu (any
    /// adapter, lavapipe included) or auto (the GPU when the adapter is a real GPU, else
    /// the CPU).
    #[arg(long, value_enum, default_value = "cpu")]
    backend: Backend,
    /// Cameras in the synthetic rig, on a circle around the area.
    #[arg(long, default_value_t = 4)]
    cameras: usize,
    /// People walking in the synthetic scene.
    #[arg(long, default_value_t = 8)]
    targets: usize,
    /// Global particle budget N_p, shared by the targets.
    #[arg(long, default_value_t = track::DEFAULT_PARTICLES)]
    particles: usize,
    /// The cues, comma-separated: colour, edges, motion, flow (default: the config's
    /// `[cue] enabled`).
    #[arg(long, value_parser = parse_cues)]
    cues: Option<CueList>,
    /// How the cues are weighed: adaptive (rated online by the SVMs; the default) or
    /// fixed (the config's weights). Overrides `[rating] adaptive`.
    #[arg(long, value_enum)]
    fusion: Option<Fusion>,
    /// Timed frame sets (after warm-up).
    #[arg(long, default_value_t = 300)]
    iterations: usize,
    /// Seed of the scene and of the tracker.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print one JSON object (with --sweep, one array of them).
    #[arg(long)]
    json: bool,
    /// Run the bench at several values of one quantity, the rest as given, and print one
    /// line per point. Default: one point.
    #[arg(long, value_enum)]
    sweep: Option<cuetrack::bench::Sweep>,
    /// With --sweep: the values, comma-separated (default: targets 2,4,8,16,32; particles
    /// 500,1000,2000,4000,8000; cameras 2,3,4,6,8).
    #[arg(long, value_delimiter = ',', requires = "sweep")]
    values: Vec<usize>,
    /// With --sweep: draw the cost per frame set and per stage against the swept quantity
    /// into this PNG file. Default: no plot.
    #[arg(long, requires = "sweep")]
    plot: Option<PathBuf>,
}

#[derive(Subcommand)]
enum CuesCommand {
    /// Labels a scene with ground truth for the rating classifiers: per window of
    /// `[rating] every_frames` frame sets, camera and cue, how well the cue alone tells
    /// every visible person's true box from displaced ones, its class, and the features
    /// at the window's start (CSV).
    ///
    /// With --steady-twin, the grades are against the same scene without its lighting
    /// events: the share of its steady-light power each cue retains (see docs/DESIGN.md,
    /// "Adaptive fusion").
    Label {
        #[command(flatten)]
        scene: SceneArgs,
        /// The scene's steady twin: a synth output or its `cues label` CSV. INPUT may
        /// then be a `cues label` CSV too. Default: none, the grades are absolute.
        #[arg(long)]
        steady_twin: Option<PathBuf>,
        /// Where the labelled samples go (CSV).
        #[arg(long)]
        out: PathBuf,
    },
    /// Trains a cue's five-class SVM (RBF; C, gamma and the class weighting by 5-fold
    /// cross-validation) and writes it in LIBSVM's model format.
    Train {
        /// The cue whose classifier is trained: colour, edges, motion or flow.
        #[arg(long)]
        cue: CueName,
        /// Labelled samples (`cues label` CSV), synth outputs (labelled on the fly), or
        /// hand-tagged folders (images and a classes.csv of image,class).
        #[arg(long, num_args = 1.., required = true)]
        data: Vec<PathBuf>,
        /// The model file to write (LIBSVM's format).
        #[arg(long)]
        out: PathBuf,
        /// Print the training report as one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// A model against labelled samples it was not trained on: accuracy and the
    /// confusion matrix.
    Test {
        /// The cue whose classifier is tested: colour, edges, motion or flow.
        #[arg(long)]
        cue: CueName,
        /// A LIBSVM model file (default: the built-in one).
        #[arg(long)]
        model: Option<PathBuf>,
        /// Labelled samples, as for `cues train`: `cues label` CSVs, synth outputs or
        /// hand-tagged folders.
        #[arg(long, num_args = 1.., required = true)]
        data: Vec<PathBuf>,
        /// Print one JSON object: accuracy and the confusion matrix.
        #[arg(long)]
        json: bool,
    },
    /// Rates every cue in every camera of an input every K frame sets (and at once when
    /// a camera's V histogram jumps) and prints the classes.
    Rate {
        /// Input: a synth output, a recording, or a folder of per-camera image folders
        /// or videos.
        #[arg(long)]
        input: PathBuf,
        /// Default: INPUT/rig.toml.
        #[arg(long)]
        rig: Option<PathBuf>,
        /// Stop after this many frame sets (default: all of them).
        #[arg(long)]
        frames: Option<u64>,
        /// Rate every this many frame sets (default: the config's, 10).
        #[arg(long)]
        every: Option<u32>,
        /// A folder of NAME.model files replacing the built-in models (default: the
        /// built-in ones).
        #[arg(long)]
        models: Option<PathBuf>,
        /// One JSON object per rating.
        #[arg(long)]
        json: bool,
    },
    /// Scores every person's true box and boxes displaced from it with each cue, and
    /// prints the likelihood variance lambda that fits (the mean disagreement at the true
    /// box over 2).
    Calibrate {
        #[command(flatten)]
        scene: SceneArgs,
        /// One JSON object.
        #[arg(long)]
        json: bool,
    },
}

/// A synth output (frames, rig.toml, background/, gt.csv), or any input with --rig,
/// --background and --gt.
#[derive(clap::Args, Clone)]
struct SceneArgs {
    /// A synth output, or any input with --rig, --background and --gt.
    #[arg(long)]
    input: PathBuf,
    /// Rig file (TOML; default: INPUT/rig.toml).
    #[arg(long)]
    rig: Option<PathBuf>,
    /// Background model or empty-scene frames (default: INPUT/background).
    #[arg(long)]
    background: Option<PathBuf>,
    /// Ground truth, frame,id,x,y,z CSV or MOTChallenge 3D rows (default: INPUT/gt.csv).
    #[arg(long)]
    gt: Option<PathBuf>,
    /// Only the first this many frame sets (default: all).
    #[arg(long)]
    frames: Option<u64>,
}

#[derive(Subcommand)]
enum RigCommand {
    /// Convert another calibration format into a cuetrack rig file.
    Import {
        /// The calibration's format.
        #[arg(long, value_enum)]
        format: ImportFormat,
        /// WILDTRACK: the calibrations folder; Qualisys: the Calib.qca.txt file.
        #[arg(long)]
        from: PathBuf,
        /// The rig file to write (TOML).
        #[arg(long)]
        out: PathBuf,
        /// WILDTRACK only: which intrinsics to use.
        #[arg(long, value_enum, default_value = "zero")]
        intrinsics: WildtrackIntrinsics,
    },
    /// Print one line per camera: resolution, focal length, position, where it looks.
    Show {
        /// Rig file (TOML).
        rig: PathBuf,
    },
    /// Project world points (CSV x,y,z in metres) into every camera; CSV to stdout.
    #[command(long_about = "Project world points into every camera of a rig.\n\n\
Reads CSV rows x,y,z (metres, world frame; a header line is optional) and writes CSV\n\
point,camera,u,v,visible to stdout: one row per point and camera, point = 0-based row\n\
index, u,v in pixels (empty when the point is behind the camera), visible = 1 when the\n\
point is in front of the camera and inside its image.")]
    Project {
        /// Rig file (TOML).
        #[arg(long)]
        rig: PathBuf,
        /// CSV of x,y,z rows in metres.
        #[arg(long)]
        points: PathBuf,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum ImportFormat {
    Wildtrack,
    Qualisys,
}

#[derive(Clone, Copy, ValueEnum)]
enum WildtrackIntrinsics {
    /// intrinsic_zero: undistorted images (the annotations belong to these).
    Zero,
    /// intrinsic_original: the raw lens with distortion.
    Original,
}

#[derive(clap::Args)]
struct SynthArgs {
    /// A built-in scenario name (see --list) or a scenario TOML file; required unless
    /// --list.
    #[arg(long, required_unless_present = "list")]
    scenario: Option<String>,
    /// Random seed (default: the scenario file's, else 1).
    #[arg(long)]
    seed: Option<u64>,
    /// Frames to render (default: the scenario's).
    #[arg(long)]
    frames: Option<u32>,
    /// Output folder; required unless --list.
    #[arg(long, required_unless_present = "list")]
    out: Option<PathBuf>,
    /// List the built-in scenarios and exit.
    #[arg(long)]
    list: bool,
}

#[derive(clap::Args)]
#[command(
    long_about = "Score tracks against ground truth: CLEAR-MOT (MOTA, MOTP), identity \
(IDF1, IDP, IDR) and HOTA (HOTA, DetA, AssA, LocA).\n\n\
Both files are frame,id,x,y,z CSVs (a header naming the columns, frames from 0) or\n\
MOTChallenge 3D rows (frame,id,bb_left,bb_top,bb_width,bb_height,flag,x,y,z, no header,\n\
frames from 1). Matching uses the ground-plane distance d between a true and a tracked\n\
position: CLEAR-MOT and IDF1 match pairs with d <= --threshold-m (as py-motmetrics does);\n\
HOTA uses the similarity max(0, 1 - d / threshold) and averages over the localisation\n\
levels 0.05..0.95, as TrackEval does."
)]
struct EvalArgs {
    /// Ground truth: frame,id,x,y,z CSV or MOTChallenge 3D rows.
    #[arg(long)]
    gt: PathBuf,
    /// Tracker output: frame,id,x,y,z CSV or MOTChallenge 3D rows.
    #[arg(long)]
    tracks: PathBuf,
    /// Largest ground-plane distance for a match, metres; HOTA's similarity falls to 0
    /// there.
    #[arg(long, default_value_t = eval::DEFAULT_THRESHOLD_M)]
    threshold_m: f64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Also draw plots into this folder: trajectories.png (the truth's and the tracks'
    /// paths on the floor) and metrics.png (the scores over time, and each frame's
    /// misses, false positives and switches). Default: no plots.
    #[arg(long)]
    plot: Option<PathBuf>,
}

fn main() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Rig(RigCommand::Import {
            format,
            from,
            out,
            intrinsics,
        }) => {
            let rig = match format {
                ImportFormat::Wildtrack => {
                    let which = match intrinsics {
                        WildtrackIntrinsics::Zero => rig::wildtrack::Intrinsic::Zero,
                        WildtrackIntrinsics::Original => rig::wildtrack::Intrinsic::Original,
                    };
                    rig::wildtrack::import(&from, which)?
                }
                ImportFormat::Qualisys => rig::qualisys::import(&from)?,
            };
            rig.save(&out)?;
            tracing::info!("wrote {} cameras to {}", rig.cameras().len(), out.display());
            Ok(())
        }
        Command::Rig(RigCommand::Show { rig }) => {
            let rig = Rig::load(&rig)?;
            print!("{}", show_rig(&rig));
            Ok(())
        }
        Command::Rig(RigCommand::Project { rig, points }) => {
            let rig = Rig::load(&rig)?;
            let points = read_points(&points)?;
            let stdout = std::io::stdout();
            let mut out = std::io::BufWriter::new(stdout.lock());
            writeln!(out, "point,camera,u,v,visible")?;
            for (i, p) in points.iter().enumerate() {
                for camera in rig.cameras() {
                    let proj = camera.projection(*p);
                    if proj.in_front {
                        writeln!(
                            out,
                            "{i},{},{:.3},{:.3},{}",
                            camera.name(),
                            proj.pixel.x,
                            proj.pixel.y,
                            u8::from(proj.visible)
                        )?;
                    } else {
                        writeln!(out, "{i},{},,,0", camera.name())?;
                    }
                }
            }
            out.flush()?;
            Ok(())
        }
        Command::Synth(args) => synth_command(args),
        Command::Background(args) => background_command(args),
        Command::Run(args) => run_command(args),
        Command::Bench(args) => bench_command(args),
        Command::Cues(CuesCommand::Calibrate { scene, json }) => {
            let (mut tracker, mut source, truth) = open_scene(&scene)?;
            let report =
                track::calibrate::calibrate(&mut tracker, source.as_mut(), &truth, scene.frames)?;
            if json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                println!("cue      samples  1-g true  1-g @0.1m  @0.2m  @0.3m  lambda");
                for c in &report {
                    let d = &c.displaced_disagreement;
                    println!(
                        "{:<8} {:>7}  {:>8.4}  {:>9.4}  {:>5.4}  {:>5.4}  {:.4}",
                        c.cue.as_str(),
                        c.samples,
                        c.true_disagreement,
                        d[0],
                        d[1],
                        d[2],
                        c.lambda
                    );
                }
            }
            Ok(())
        }
        Command::Cues(CuesCommand::Label {
            scene,
            steady_twin,
            out,
        }) => {
            use cuetrack::rating::samples;
            let labelled = |path: &Path| -> Result<Vec<samples::Sample>> {
                if path.is_file() {
                    Ok(samples::read_csv(path)?)
                } else {
                    label_scene(&SceneArgs {
                        input: path.to_owned(),
                        ..scene.clone()
                    })
                }
            };
            let mut samples = labelled(&scene.input)?;
            if let Some(twin) = &steady_twin {
                let steady = labelled(twin)?;
                samples = samples::relative_to(&samples, &steady);
            }
            let file = std::fs::File::create(&out)
                .with_context(|| format!("creating {}", out.display()))?;
            let mut w = std::io::BufWriter::new(file);
            cuetrack::rating::samples::write_csv(&samples, &mut w)
                .and_then(|_| w.flush())
                .with_context(|| format!("writing {}", out.display()))?;
            eprintln!("{} samples in {}", samples.len(), out.display());
            Ok(())
        }
        Command::Cues(CuesCommand::Train {
            cue,
            data,
            out,
            json,
        }) => {
            let samples = load_samples(&data, cue)?;
            let pairs: Vec<(Vec<f32>, cuetrack::rating::Class)> =
                samples.into_iter().map(|s| (s.features, s.class)).collect();
            let (model, report) = cuetrack::rating::Classifier::train(&pairs)
                .with_context(|| format!("training the {cue} classifier"))?;
            model.save(&out)?;
            if json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                println!(
                    "{cue}: {} samples (per class, very bad first: {:?}); C = {}, gamma = {}, classes {}; cross-validated accuracy {:.3}; model in {}",
                    report.samples,
                    report.per_class,
                    report.c,
                    report.gamma,
                    if report.balanced {
                        "weighted by frequency"
                    } else {
                        "unweighted"
                    },
                    report.cv_accuracy,
                    out.display()
                );
            }
            Ok(())
        }
        Command::Cues(CuesCommand::Test {
            cue,
            model,
            data,
            json,
        }) => {
            use cuetrack::rating::{self, samples::Confusion};
            let n = rating::features::len(cue);
            let classifier = match &model {
                Some(path) => rating::Classifier::load(path, n)?,
                None => rating::Classifier::read(
                    rating::builtin_model(cue).as_bytes(),
                    &format!("built-in {cue}"),
                    n,
                )?,
            };
            let mut confusion = Confusion::default();
            for s in load_samples(&data, cue)? {
                confusion.add(s.class, classifier.classify(&s.features));
            }
            if json {
                println!(
                    "{}",
                    serde_json::json!({"cue": cue, "samples": confusion.total(), "accuracy": confusion.accuracy(), "confusion": confusion.counts})
                );
            } else {
                println!(
                    "{cue}: {} samples, accuracy {:.3}\n{}",
                    confusion.total(),
                    confusion.accuracy(),
                    confusion.to_markdown()
                );
            }
            Ok(())
        }
        Command::Cues(CuesCommand::Rate {
            input,
            rig,
            frames,
            every,
            models,
            json,
        }) => rate_command(&input, rig, frames, every, models, json),
        Command::Serve(args) => serve_command(args),
        Command::Demo(args) => demo_command(args),
        Command::Eval(args) => {
            let gt = TrackTable::read(&args.gt)?;
            let tracks = TrackTable::read(&args.tracks)?;
            let metrics = eval::evaluate(&gt, &tracks, args.threshold_m)?;
            if args.json {
                println!("{}", serde_json::to_string(&metrics)?);
            } else {
                print!("{}", metrics.to_table());
            }
            if let Some(dir) = &args.plot {
                use cuetrack::output::plot;
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("{}: cannot create", dir.display()))?;
                let name = args.tracks.display().to_string();
                plot::trajectories(
                    &dir.join("trajectories.png"),
                    &gt,
                    &tracks,
                    &format!(
                        "{name}: MOTA {} IDF1 {} HOTA {:.3}",
                        metrics.mota.map_or("n/a".into(), |v| format!("{v:.3}")),
                        metrics.idf1.map_or("n/a".into(), |v| format!("{v:.3}")),
                        metrics.hota.hota
                    ),
                )?;
                plot::metrics_over_time(
                    &dir.join("metrics.png"),
                    &gt,
                    &tracks,
                    args.threshold_m,
                    &name,
                )?;
                if !args.json {
                    println!("plots in {}", dir.display());
                }
            }
            Ok(())
        }
    }
}

/// A scene with ground truth opened for the cue commands: a CPU tracker with every cue,
/// its frame source and its truth.
fn open_scene(
    scene: &SceneArgs,
) -> Result<(Tracker, Box<dyn cuetrack::source::FrameSource>, TrackTable)> {
    let input = &scene.input;
    let rig_path = scene.rig.clone().unwrap_or_else(|| input.join("rig.toml"));
    let rig = Rig::load(&rig_path)?;
    let background_path = scene
        .background
        .clone()
        .unwrap_or_else(|| input.join("background"));
    let background = BackgroundModel::open(&background_path, &rig)
        .with_context(|| format!("background {}", background_path.display()))?;
    let truth = TrackTable::read(&scene.gt.clone().unwrap_or_else(|| input.join("gt.csv")))?;
    let source = cuetrack::source::open(input, &rig)
        .with_context(|| format!("input {}", input.display()))?;
    let mut config = TrackerConfig::default();
    config.cue.enabled = CueName::ALL.to_vec();
    Ok((Tracker::new(rig, background, config, 1), source, truth))
}

/// Labels a scene (see `cues label`) with every cue.
fn label_scene(scene: &SceneArgs) -> Result<Vec<cuetrack::rating::samples::Sample>> {
    let (mut tracker, mut source, truth) = open_scene(scene)?;
    let params = tracker.config().rating.clone();
    Ok(track::labels::label(
        &mut tracker,
        source.as_mut(),
        &truth,
        &params,
        scene.frames,
    )?)
}

/// The samples of `cue` in every one of `data`: a `cues label` CSV, a hand-tagged folder
/// (with classes.csv) or a synth output (labelled now).
fn load_samples(data: &[PathBuf], cue: CueName) -> Result<Vec<cuetrack::rating::samples::Sample>> {
    use cuetrack::rating::samples;
    let mut out = Vec::new();
    for path in data {
        let found = if path.is_file() {
            samples::read_csv(path)?
        } else if path.join("classes.csv").is_file() {
            samples::hand_tagged(path, cue)?
        } else if path.join("gt.csv").is_file() {
            label_scene(&SceneArgs {
                input: path.clone(),
                rig: None,
                background: None,
                gt: None,
                frames: None,
            })?
        } else {
            bail!(
                "{}: expected a samples CSV, a folder with classes.csv, or a synth output with gt.csv",
                path.display()
            );
        };
        out.extend(found.into_iter().filter(|s| s.cue == cue));
    }
    if out.is_empty() {
        bail!("no {cue} samples in {data:?}");
    }
    Ok(out)
}

fn rate_command(
    input: &Path,
    rig: Option<PathBuf>,
    frames: Option<u64>,
    every: Option<u32>,
    models: Option<PathBuf>,
    json: bool,
) -> Result<()> {
    use cuetrack::rating::{self, Rater, RatingParams};
    let rig_path = rig.unwrap_or_else(|| input.join("rig.toml"));
    let rig = Rig::load(&rig_path)?;
    let mut source = cuetrack::source::open(input, &rig)
        .with_context(|| format!("input {}", input.display()))?;
    let mut params = RatingParams::default();
    if let Some(k) = every {
        params.every_frames = k;
    }
    params.models = models;
    params.validate()?;
    let cues = CueName::ALL.to_vec();
    let classifiers = rating::load_models(&cues, params.models.as_deref())?;
    let names: Vec<String> = rig.cameras().iter().map(|c| c.name().to_owned()).collect();
    let mut rater = Rater::new(params, cues, classifiers, names.len());
    let mut state: Vec<Option<cuetrack::features::CameraFrames>> = vec![None; names.len()];
    let mut done = 0u64;
    while let Some(set) = source.next_set()? {
        if frames.is_some_and(|n| done >= n) {
            break;
        }
        done += 1;
        cuetrack::features::advance_all(&mut state, &set.images);
        let rated = rater.observe(set.index, &set.images, &state);
        let ratings = rater.ratings();
        for (c, _) in rated {
            if json {
                println!(
                    "{}",
                    serde_json::json!({"frame": set.index, "camera": names[c], "cues": ratings[c]})
                );
            } else {
                let cells: Vec<String> = ratings[c]
                    .iter()
                    .map(|r| {
                        let class = r.class.map(|c| c.as_str()).unwrap_or("-");
                        format!("{}={class} ({:.2})", r.cue, r.weight)
                    })
                    .collect();
                println!(
                    "frame {:>5}  {:<14} {}",
                    set.index,
                    names[c],
                    cells.join("  ")
                );
            }
        }
    }
    Ok(())
}

fn synth_command(args: SynthArgs) -> Result<()> {
    if args.list {
        for (name, description) in synth::BUILTIN {
            println!("{name:<16} {description}");
        }
        return Ok(());
    }
    let (Some(name), Some(out)) = (args.scenario, args.out) else {
        bail!("--scenario and --out are required");
    };
    let scenario = synth::resolve_scenario(&name)?;
    let frames = args.frames.unwrap_or(scenario.frames);
    let seed = args.seed.or(scenario.seed).unwrap_or(synth::DEFAULT_SEED);
    let bar = indicatif::ProgressBar::new(frames as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} rendering [{bar:30}] {pos}/{len} frame sets, {eta} left",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let summary =
        synth::generate(&scenario, seed, frames, &out, &|_| bar.inc(1)).with_context(|| {
            format!(
                "rendering scenario \"{}\" into {}",
                scenario.name,
                out.display()
            )
        })?;
    bar.finish_and_clear();
    tracing::info!(
        "{}: {} frames x {} cameras, {} people, {} ground-truth rows in {:.1} s -> {}",
        scenario.name,
        summary.frames,
        summary.cameras,
        summary.people,
        summary.gt_rows,
        summary.seconds,
        out.display()
    );
    Ok(())
}

fn background_command(args: BackgroundArgs) -> Result<()> {
    let rig_path = args
        .rig
        .clone()
        .unwrap_or_else(|| args.input.join("rig.toml"));
    let rig = Rig::load(&rig_path)?;
    let mut source = cuetrack::source::open(&args.input, &rig)?;
    let model = background::train(source.as_mut(), &rig, args.method, args.frames)
        .with_context(|| format!("training the background from {}", args.input.display()))?;
    model.save(&args.out)?;
    tracing::info!(
        "background from {} frame sets x {} cameras -> {}",
        model.frames,
        model.cameras.len(),
        args.out.display()
    );
    Ok(())
}

/// The tracker config `run` uses: defaults, then the config file (or a recording's own),
/// then the flags.
fn run_config(
    args: &RunArgs,
    recording: Option<&cuetrack::output::recording::RecordingManifest>,
) -> Result<TrackerConfig> {
    let config_path = match (&args.config, recording, &args.input) {
        (Some(path), _, _) => Some(path.clone()),
        (None, Some(_), Some(input)) => Some(input.join("tracker.toml")),
        _ => None,
    };
    let mut config = match &config_path {
        Some(path) => track::load_config(path)?,
        None => TrackerConfig::default(),
    };
    if let Some(particles) = args.particles {
        config.particles = particles;
    }
    if let Some(cues) = &args.cues {
        config.cue.enabled = cues.0.clone();
    }
    if let Some(f) = args.fusion {
        config.rating.adaptive = f.adaptive();
    }
    Ok(config)
}

fn run_command(args: RunArgs) -> Result<()> {
    // A recording brings its own seed and tracker config, so that it replays as it ran.
    let recording = match &args.input {
        Some(input) => cuetrack::output::recording::RecordingManifest::load(input)
            .map_err(anyhow::Error::msg)?,
        None => None,
    };
    if args.print_config {
        let config = run_config(&args, recording.as_ref())?;
        config
            .validate()
            .map_err(|e| anyhow::anyhow!("tracker config: {e}"))?;
        print!(
            "{}",
            track::config_to_toml(&config).context("writing the tracker config as TOML")?
        );
        return Ok(());
    }
    let (Some(input), Some(out)) = (args.input.clone(), args.out.clone()) else {
        bail!("--input and --out are needed (unless --print-config)");
    };
    let in_input =
        |given: &Option<PathBuf>, name: &str| given.clone().unwrap_or_else(|| input.join(name));
    let (rig_path, background_path) = (
        in_input(&args.rig, "rig.toml"),
        in_input(&args.background, "background"),
    );
    let rig = Rig::load(&rig_path)?;
    let background = BackgroundModel::open(&background_path, &rig)
        .with_context(|| format!("background {}", background_path.display()))?;
    let mut source = cuetrack::source::open(&input, &rig)
        .with_context(|| format!("input {}", input.display()))?;
    let config_path = match (&args.config, &recording) {
        (Some(path), _) => Some(path.clone()),
        (None, Some(_)) => Some(input.join("tracker.toml")),
        (None, None) => None,
    };
    let seed = args
        .seed
        .or(recording.as_ref().map(|r| r.seed))
        .unwrap_or(1);
    if let Some(r) = &recording {
        tracing::info!(
            "replaying a recording: seed {seed}, {} (recorded on the {} backend)",
            config_path
                .as_ref()
                .map_or("default".into(), |p| p.display().to_string()),
            r.backend
        );
        if let Some(first) = r.retrained_at.first() {
            tracing::warn!(
                "the recorded run swapped in a background trained from the GUI at frame set {first}; this replay keeps the first background, so its tracks may differ from there on"
            );
        }
    }
    let config = run_config(&args, recording.as_ref())?;
    config
        .validate()
        .map_err(|e| anyhow::anyhow!("tracker config: {e}"))?;
    track::check_models(&config)?;
    let mut tracker =
        Tracker::with_backend(rig, background, config.clone(), seed, args.backend.into())?;
    tracing::info!("backend: {}", tracker.backend_name());
    let mut tracks = TracksWriter::create_as(&out, args.out_format)?;
    let mut json = args
        .json_out
        .as_deref()
        .map(JsonWriter::create)
        .transpose()?;
    for dir in [&args.overlay, &args.occupancy_out].into_iter().flatten() {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create", dir.display()))?;
    }
    let total = source
        .len_hint()
        .map(|n| args.frames.map_or(n, |m| m.min(n)));
    let bar = match total {
        Some(n) => indicatif::ProgressBar::new(n),
        None => indicatif::ProgressBar::new_spinner(),
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} tracking [{bar:30}] {pos}/{len} frame sets, {per_sec}, {eta} left {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let started = std::time::Instant::now();
    let mut sets = 0u64;
    while args.frames.is_none_or(|m| sets < m) {
        let Some(set) = source.next_set()? else { break };
        let report = tracker.step(&set);
        if let (Some(why), true) = (tracker.gpu_failure(), args.no_fallback) {
            anyhow::bail!(
                "frame set {}: {why}; --no-fallback ends the run ({} has the frame sets before it)",
                set.index,
                out.display()
            );
        }
        tracks.write(set.index, &tracker)?;
        if let Some(json) = json.as_mut() {
            json.write(&FrameRecord::new(&report, &tracker))?;
        }
        if let Some(dir) = &args.overlay {
            let path = dir.join(format!(
                "{:06}.{}",
                set.index,
                args.overlay_format.extension()
            ));
            let image = cuetrack::output::render_overlay(&set, &tracker, args.overlay_scale);
            args.overlay_format.save(&image, &path)?;
        }
        if let Some(dir) = &args.occupancy_out {
            let path = dir.join(format!("{:06}.png", set.index));
            cuetrack::output::write_occupancy_png(
                &path,
                tracker.grid(),
                tracker.occupancy(),
                &report.detections,
                config.detect.min_occupancy,
                tracker.rig().area(),
                set.index,
            )?;
        }
        sets += 1;
        bar.set_message(format!("{} targets", tracker.reported_targets().count()));
        bar.inc(1);
    }
    bar.finish_and_clear();
    tracing::info!(
        "{sets} frame sets in {:.1} s, {} targets at the end -> {}",
        started.elapsed().as_secs_f64(),
        tracker.reported_targets().count(),
        out.display()
    );
    Ok(())
}

fn bench_command(args: BenchArgs) -> Result<()> {
    let config = cuetrack::bench::BenchConfig {
        backend: args.backend.into(),
        cameras: args.cameras,
        targets: args.targets,
        particles: args.particles,
        cues: args
            .cues
            .map(|c| c.0)
            .unwrap_or_else(|| TrackerConfig::default().cue.enabled),
        adaptive: args
            .fusion
            .map(Fusion::adaptive)
            .unwrap_or(TrackerConfig::default().rating.adaptive),
        iterations: args.iterations.max(1),
        seed: args.seed,
        ..Default::default()
    };
    if let Some(what) = args.sweep {
        let values = if args.values.is_empty() {
            what.default_values()
        } else {
            args.values.clone()
        };
        let results = cuetrack::bench::sweep(&config, what, &values, |r| {
            tracing::info!(
                "{} {}: {:.1} frame sets/s",
                what.name(),
                what.value(r),
                r.frame_sets_per_s
            )
        })?;
        if args.json {
            println!("{}", serde_json::to_string(&results)?);
        } else {
            print!("{}", cuetrack::bench::sweep_table(what, &results));
        }
        if let Some(path) = &args.plot {
            let Some(first) = results.first() else {
                bail!("--values names no point to plot");
            };
            let title = format!(
                "cost per frame set against {} ({} backend, {} cues, {} threads; {})",
                what.name(),
                first.backend,
                first.cues.join("+"),
                first.threads,
                match what {
                    cuetrack::bench::Sweep::Targets =>
                        format!("{} cameras, {} particles", first.cameras, first.particles),
                    cuetrack::bench::Sweep::Particles =>
                        format!("{} cameras, {} targets", first.cameras, first.targets),
                    cuetrack::bench::Sweep::Cameras =>
                        format!("{} targets, {} particles", first.targets, first.particles),
                }
            );
            cuetrack::output::plot::sweep(
                path,
                &title,
                what.name(),
                "milliseconds",
                &cuetrack::bench::sweep_series(what, &results),
            )?;
            if !args.json {
                println!("plot in {}", path.display());
            }
        }
        return Ok(());
    }
    tracing::info!(
        "rendering the bench scene ({} cameras, {} people)",
        config.cameras,
        config.targets
    );
    let scene = cuetrack::bench::prepare(&config)?;
    let result = cuetrack::bench::run(&scene, &config)?;
    if args.json {
        println!("{}", serde_json::to_string(&result)?);
    } else {
        print!("{}", result.to_table());
    }
    Ok(())
}

fn show_rig(rig: &Rig) -> String {
    let mut s = format!(
        "{:<12} {:>10} {:>15} {:>24} {:>18}\n",
        "camera", "size px", "focal px", "centre m (x, y, z)", "looks at floor m"
    );
    for c in rig.cameras() {
        let k = c.intrinsics();
        let p = c.centre_m();
        let looks = c
            .floor_point_of_view()
            .map_or("(above horizon)".to_owned(), |q| {
                format!("({:.2}, {:.2})", q.x, q.y)
            });
        s.push_str(&format!(
            "{:<12} {:>10} {:>15} {:>24} {:>18}\n",
            c.name(),
            format!("{}x{}", c.width_px(), c.height_px()),
            format!("{:.1}/{:.1}", k.fx_px, k.fy_px),
            format!("({:.2}, {:.2}, {:.2})", p.x, p.y, p.z),
            looks
        ));
    }
    let (min, max) = rig.area().bounds_m();
    s.push_str(&format!(
        "tracking area: {} vertices, {:.1} m^2, bounds ({:.2}, {:.2}) to ({:.2}, {:.2})\n",
        rig.area().vertices_m().len(),
        rig.area().area_m2(),
        min.x,
        min.y,
        max.x,
        max.y
    ));
    s
}

/// Reads a points CSV (see [`rig::points::parse_points`]).
fn read_points(path: &Path) -> Result<Vec<DVec3>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    rig::points::parse_points(&text, path).map_err(anyhow::Error::msg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    /// Every option of every subcommand, with the path of subcommands that leads to it.
    fn options() -> Vec<(String, clap::Arg)> {
        fn walk(prefix: &str, cmd: &clap::Command, out: &mut Vec<(String, clap::Arg)>) {
            let name = format!("{prefix} {}", cmd.get_name()).trim().to_owned();
            for arg in cmd.get_arguments() {
                if !matches!(arg.get_id().as_str(), "help" | "version") {
                    out.push((name.clone(), arg.clone()));
                }
            }
            for sub in cmd.get_subcommands() {
                walk(&name, sub, out);
            }
        }
        let mut out = Vec::new();
        walk("", &Cli::command(), &mut out);
        out
    }

    #[test]
    fn every_option_is_described_and_names_its_default() {
        let mut missing = Vec::new();
        for (cmd, arg) in options() {
            let help = arg
                .get_long_help()
                .or(arg.get_help())
                .map(|h| h.to_string())
                .unwrap_or_default();
            let id = arg.get_id().to_string();
            if help.trim().is_empty() {
                missing.push(format!("{cmd} --{id}: no description"));
                continue;
            }
            let takes_value = arg.get_action().takes_values();
            let optional = !arg.is_required_set();
            let has_default = !arg.get_default_values().is_empty();
            if takes_value
                && optional
                && !has_default
                && !arg.is_positional()
                && !help.to_lowercase().contains("default")
                && !help.contains("unless")
                && !help.contains("without it")
            {
                missing.push(format!(
                    "{cmd} --{id}: optional, but its help names no default"
                ));
            }
        }
        assert!(missing.is_empty(), "{}", missing.join("\n"));
    }
}
