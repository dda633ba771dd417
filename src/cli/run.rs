//! `cuetrack run`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};

use cuetrack::eval;
use cuetrack::output::{FrameRecord, JsonWriter, TracksWriter};
use cuetrack::scene::{Scene, ScenePaths};
use cuetrack::track::{self, Tracker, TrackerConfig};

use super::common::*;

#[derive(clap::Args)]
pub(crate) struct RunArgs {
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
    /// Replaying a recording: refuse to run where its rig, tracker config or background
    /// has changed since it was recorded (default: warn and run).
    #[arg(long)]
    strict: bool,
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
    /// Draw this ground truth on the overlay (frame,id,x,y,z CSV or MOTChallenge 3D rows;
    /// a cross at each person's feet). Default: no truth is drawn.
    #[arg(long, value_name = "GT", requires = "overlay")]
    overlay_truth: Option<PathBuf>,
    /// The overlay's size: each camera's view at this fraction of its size, in (0, 1]
    /// (views are also kept at most 800 px wide). Half size keeps a frame set of four
    /// 752x480 views near 115 KB in JPEG; 1 gives every pixel.
    #[arg(long, default_value_t = 0.5, value_parser = parse_scale)]
    overlay_scale: f64,
    /// The overlay's encoding: jpeg (quality 85, about a tenth of the size) or png
    /// (lossless).
    #[arg(long, value_enum, default_value = "jpeg")]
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

/// The tracker config `run` uses: defaults, then the config file (or a recording's own),
/// then the flags.
pub(crate) fn run_config(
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

pub(crate) fn run_command(args: RunArgs) -> Result<()> {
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
        out!(
            "{}",
            track::config_to_toml(&config).context("writing the tracker config as TOML")?
        )?;
        return Ok(());
    }
    let (Some(input), Some(out)) = (args.input.clone(), args.out.clone()) else {
        bail!("--input and --out are needed (unless --print-config)");
    };
    let scene = ScenePaths::of(&input, args.rig.as_deref(), args.background.as_deref()).open()?;
    let mut source = scene.source()?;
    let seed = args
        .seed
        .or(recording.as_ref().map(|r| r.seed))
        .unwrap_or(1);
    if let Some(r) = &recording {
        log_replay(r, &args, &input, seed);
        check_recording(r, &args, &input)?;
    }
    let config = run_config(&args, recording.as_ref())?;
    config
        .validate()
        .map_err(|e| anyhow::anyhow!("tracker config: {e}"))?;
    track::check_models(&config)?;
    let Scene {
        rig, background, ..
    } = scene;
    // A recorded run whose looping input started over started its tracker afresh there.
    let restarts = recording
        .as_ref()
        .map_or(Vec::new(), |r| r.restarted_at.clone());
    let fresh = || {
        Tracker::with_backend(
            rig.clone(),
            background.clone(),
            config.clone(),
            seed,
            args.backend.into(),
        )
    };
    let mut tracker = fresh()?;
    tracing::info!("backend: {}", tracker.backend_name());
    let mut outputs = RunOutputs::create(&args, &out)?;
    let bar = progress_bar(
        source
            .len_hint()
            .map(|n| args.frames.map_or(n, |m| m.min(n))),
    );
    let started = std::time::Instant::now();
    let mut sets = 0u64;
    while args.frames.is_none_or(|m| sets < m) {
        let Some(set) = source.next_set()? else { break };
        if restarts.contains(&set.index) {
            tracker = fresh()?;
        }
        let report = tracker.step(&set);
        if let (Some(why), true) = (tracker.gpu_failure(), args.no_fallback) {
            anyhow::bail!(
                "frame set {}: {why}; --no-fallback ends the run ({} has the frame sets before it)",
                set.index,
                out.display()
            );
        }
        outputs.write(&args, &set, &report, &tracker)?;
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

/// Says what a replayed recording brings, and warns where its replay may part from the
/// recorded run.
fn log_replay(
    r: &cuetrack::output::recording::RecordingManifest,
    args: &RunArgs,
    input: &std::path::Path,
    seed: u64,
) {
    let config_path = match &args.config {
        Some(path) => path.clone(),
        None => input.join("tracker.toml"),
    };
    tracing::info!(
        "replaying a recording: seed {seed}, {} (recorded on the {} backend)",
        config_path.display(),
        r.backend
    );
    if let Some(first) = r.retrained_at.first() {
        tracing::warn!(
            "the recorded run swapped in a background trained from the GUI at frame set {first}; this replay keeps the first background, so its tracks may differ from there on"
        );
    }
}

/// Warns of each file of the recording that the replay reads and that has changed since
/// it was recorded; with --strict, refuses to run.
fn check_recording(
    r: &cuetrack::output::recording::RecordingManifest,
    args: &RunArgs,
    input: &std::path::Path,
) -> Result<()> {
    if r.checksums.is_none() {
        tracing::info!(
            "{}: keeps no checksums, so changes to its files cannot be told",
            input.join(cuetrack::output::recording::MANIFEST).display()
        );
        return Ok(());
    }
    let changed = r.changed(
        input,
        cuetrack::output::recording::Replayed {
            rig: args.rig.is_none(),
            tracker: args.config.is_none(),
            background: args.background.is_none(),
        },
    );
    if changed.is_empty() {
        return Ok(());
    }
    if args.strict {
        bail!("{}; --strict refuses to replay it", changed.join("; "));
    }
    for c in &changed {
        tracing::warn!("{c}: the replay's tracks may differ from the recorded run's");
    }
    Ok(())
}

/// The progress of a run of `total` frame sets (a spinner where the source does not say).
fn progress_bar(total: Option<u64>) -> indicatif::ProgressBar {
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
    bar
}

/// What a run writes per frame set: the tracks, and where asked the JSON records, the
/// overlays (with the truth's marks) and the occupancy maps.
struct RunOutputs {
    tracks: TracksWriter,
    json: Option<JsonWriter>,
    truth: Option<eval::TrackTable>,
}

impl RunOutputs {
    fn create(args: &RunArgs, out: &std::path::Path) -> Result<RunOutputs> {
        let tracks = TracksWriter::create_as(out, args.out_format)?;
        let json = args
            .json_out
            .as_deref()
            .map(JsonWriter::create)
            .transpose()?;
        let truth = args
            .overlay_truth
            .as_deref()
            .map(cuetrack::eval::TrackTable::read)
            .transpose()?;
        for dir in [&args.overlay, &args.occupancy_out].into_iter().flatten() {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("{}: cannot create", dir.display()))?;
        }
        Ok(RunOutputs {
            tracks,
            json,
            truth,
        })
    }

    fn write(
        &mut self,
        args: &RunArgs,
        set: &cuetrack::source::FrameSet,
        report: &track::StepReport,
        tracker: &Tracker,
    ) -> Result<()> {
        self.tracks.write(set.index, tracker)?;
        if let Some(json) = self.json.as_mut() {
            json.write(&FrameRecord::new(report, tracker))?;
        }
        if let Some(dir) = &args.overlay {
            let path = dir.join(format!(
                "{:06}.{}",
                set.index,
                args.overlay_format.extension()
            ));
            let marks = self.truth_marks(set.index);
            let image = cuetrack::output::render_overlay_with_truth(
                set,
                tracker,
                args.overlay_scale,
                &marks,
            );
            args.overlay_format.save(&image, &path)?;
        }
        if let Some(dir) = &args.occupancy_out {
            let path = dir.join(format!("{:06}.png", set.index));
            cuetrack::output::write_occupancy_png(
                &path,
                tracker.grid(),
                tracker.occupancy(),
                &report.detections,
                tracker.config().detect.min_occupancy,
                tracker.rig().area(),
                set.index,
            )?;
        }
        Ok(())
    }

    /// The truth's people in frame set `index`, scored and ignored, for the overlay.
    fn truth_marks(&self, index: u64) -> Vec<cuetrack::output::TruthMark> {
        self.truth
            .iter()
            .flat_map(|t| {
                let rows = |m: &std::collections::BTreeMap<u64, Vec<_>>, ignored| {
                    m.get(&index)
                        .into_iter()
                        .flatten()
                        .map(move |p| (*p, ignored))
                        .collect::<Vec<_>>()
                };
                let mut all = rows(&t.frames, false);
                all.extend(rows(&t.ignored, true));
                all
            })
            .collect()
    }
}
