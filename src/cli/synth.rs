//! `cuetrack synth` and `cuetrack background`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};

use cuetrack::background::{self};
use cuetrack::rig::Rig;
use cuetrack::synth;

#[derive(clap::Args)]
pub(crate) struct SynthArgs {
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
pub(crate) struct BackgroundArgs {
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

pub(crate) fn synth_command(args: SynthArgs) -> Result<()> {
    if args.list {
        for (name, description) in synth::BUILTIN {
            outln!("{name:<16} {description}")?;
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

pub(crate) fn background_command(args: BackgroundArgs) -> Result<()> {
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
