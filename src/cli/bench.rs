//! `cuetrack bench`.

use std::path::PathBuf;

use anyhow::{Result, bail};

use cuetrack::track::{self, TrackerConfig};

use super::common::*;

#[derive(clap::Args)]
pub(crate) struct BenchArgs {
    /// Where the image work runs (segmentation, HSV, particle scoring): cpu, gpu (any
    /// adapter, lavapipe included) or auto (the GPU when the adapter is a real GPU, else
    /// the CPU).
    #[arg(long, value_enum, default_value = "cpu")]
    backend: Backend,
    /// The synthetic rig: ring (cameras on a circle around ceiling4's 6 x 6 m room) or
    /// hall16 (the 20 x 20 m hall; fewer cameras take the corners first, then the middle
    /// of each wall).
    #[arg(long, value_enum, default_value = "ring")]
    rig: cuetrack::bench::BenchRig,
    /// Cameras in the synthetic rig (default: 4 on the ring, 16 on hall16).
    #[arg(long)]
    cameras: Option<usize>,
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
    /// With --sweep: the values, comma-separated (default: targets 2,4,8,16,32, on hall16
    /// 8,16,25,50,75,100; particles 500,1000,2000,4000,8000; cameras 2,3,4,6,8, on hall16
    /// 4,8,12,16).
    #[arg(long, value_delimiter = ',', requires = "sweep")]
    values: Vec<usize>,
    /// With --sweep: draw the cost per frame set and per stage against the swept quantity
    /// into this PNG file. Default: no plot.
    #[arg(long, requires = "sweep")]
    plot: Option<PathBuf>,
}

pub(crate) fn bench_command(args: BenchArgs) -> Result<()> {
    let config = cuetrack::bench::BenchConfig {
        backend: args.backend.into(),
        rig: args.rig,
        cameras: args.cameras.unwrap_or(args.rig.default_cameras()),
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
            what.default_values(args.rig)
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
            outln!("{}", serde_json::to_string(&results)?)?;
        } else {
            out!("{}", cuetrack::bench::sweep_table(what, &results))?;
        }
        if let Some(path) = &args.plot {
            let Some(first) = results.first() else {
                bail!("--values names no point to plot");
            };
            let title = format!(
                "cost per frame set against {} ({}, {} backend, {} cues, {} threads; {})",
                what.name(),
                first.rig.name(),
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
                outln!("plot in {}", path.display())?;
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
        outln!("{}", serde_json::to_string(&result)?)?;
    } else {
        out!("{}", result.to_table())?;
    }
    Ok(())
}
