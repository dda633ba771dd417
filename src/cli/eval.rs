//! `cuetrack eval`.

use std::path::PathBuf;

use anyhow::{Context, Result};

use cuetrack::eval::{self, TrackTable};

pub(crate) fn eval_command(args: EvalArgs) -> Result<()> {
    let mut gt = TrackTable::read(&args.gt)?;
    let mut tracks = TrackTable::read(&args.tracks)?;
    if args.frames == Some(0) {
        anyhow::bail!("--frames 0 scores nothing: give at least 1");
    }
    if let Some(n) = args.frames {
        for table in [&mut gt, &mut tracks] {
            table.frames.retain(|f, _| *f < n);
            table.ignored.retain(|f, _| *f < n);
        }
    }
    let metrics = eval::evaluate(&gt, &tracks, args.threshold_m)?;
    if args.json {
        outln!("{}", serde_json::to_string(&metrics)?)?;
    } else {
        out!("{}", metrics.to_table())?;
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
            outln!("plots in {}", dir.display())?;
        }
    }
    Ok(())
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
pub(crate) struct EvalArgs {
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
    /// Score only the first N frames (cuetrack frames 0..N, MOT frames 1..=N), of both
    /// files. Default: every frame either names.
    #[arg(long)]
    frames: Option<u64>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Also draw plots into this folder: trajectories.png (the truth's and the tracks'
    /// paths on the floor) and metrics.png (the scores over time, and each frame's
    /// misses, false positives and switches). Default: no plots.
    #[arg(long)]
    plot: Option<PathBuf>,
}
