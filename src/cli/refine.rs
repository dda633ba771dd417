//! `cuetrack rig refine`: re-seats the cameras that a run finds knocked.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::Serialize;

use cuetrack::rig::Rig;
use cuetrack::scene::{Scene, ScenePaths};
use cuetrack::track::refine::{correction_deg, reseated_background, residual_px, rotated_by_shift};
use cuetrack::track::{HealthState, PersonObservation, Shift, Tracker, TrackerConfig};

/// One camera's line of the report.
#[derive(Debug, Serialize)]
struct Refined {
    camera: String,
    /// Whether the run flagged it `drifted` (only those are re-seated), and the frame set
    /// where it first did.
    drifted_at: Option<u64>,
    /// The turn applied, degrees about the camera's x, y and z axes (pitch, yaw, roll).
    correction_deg: [f64; 3],
    /// Its residual against the tracked people, pixels, from the first flag on (over the
    /// whole run where no camera was flagged): with the given rig, and tracked again with
    /// the refined rig and the re-seated cameras' backgrounds turned with them.
    residual_before_px: Option<f64>,
    residual_after_px: Option<f64>,
    observations: usize,
}

pub(crate) fn refine_command(
    input: &Path,
    rig: Option<&Path>,
    background: Option<&Path>,
    config: Option<&Path>,
    out: &Path,
    json: bool,
) -> Result<()> {
    let paths = ScenePaths::of(input, rig, background);
    let scene = paths.open()?;
    let config = match config {
        Some(path) => cuetrack::track::load_config(path)?,
        None => TrackerConfig::default(),
    };
    config
        .validate()
        .map_err(|e| anyhow::anyhow!("tracker config: {e}"))?;
    // The rig as given is measured as it is: a drifted camera's frames are not turned back
    // onto its calibration in this pass, so that its residual shows the knock.
    let as_given = TrackerConfig {
        steady_drifted: false,
        ..config.clone()
    };
    let given = run_pass(&scene, &scene.rig, &scene.background, &as_given, 0)?;
    anyhow::ensure!(
        given.sets > 0,
        "{}: no frame sets to refine from",
        input.display()
    );
    let (rig, cameras) = (&scene.rig, scene.rig.cameras().len());
    // The flagged cameras turned back by their median turn after the flag, and what each
    // sees of the empty room where it now stands.
    let mut refined_cameras = Vec::with_capacity(cameras);
    let mut reseated = scene.background.clone();
    for (c, camera) in rig.cameras().iter().enumerate() {
        let shift = median_shift(&given.shifts[c]).filter(|_| given.drifted_at[c].is_some());
        let Some(shift) = shift else {
            refined_cameras.push(camera.clone());
            continue;
        };
        if let Some(b) = scene
            .background
            .cameras
            .get(c)
            .and_then(|b| reseated_background(b, camera, &shift))
        {
            reseated.cameras[c] = b;
        }
        refined_cameras.push(rotated_by_shift(camera, &shift));
    }
    let refined = Rig::new(refined_cameras, rig.area().clone());
    // The residuals after: the same frames from the first flag on, tracked again with the
    // refined rig, so that every silhouette is measured around the box the refined
    // calibration places.
    let first_flag = given.drifted_at.iter().flatten().min().copied();
    let after = match first_flag {
        Some(from) => Some(run_pass(&scene, &refined, &reseated, &config, from)?),
        None => None,
    };
    let mut report = Vec::with_capacity(cameras);
    for (c, camera) in rig.cameras().iter().enumerate() {
        let before = seen_since(&given.observations, c, first_flag);
        let refined_camera = &refined.cameras()[c];
        let residual_before = residual_px(camera, &before);
        let residual_after = match &after {
            Some(after) => residual_px(
                refined_camera,
                &seen_since(&after.observations, c, first_flag),
            ),
            None => residual_before,
        };
        report.push(Refined {
            camera: camera.name().to_owned(),
            drifted_at: given.drifted_at[c],
            correction_deg: correction_deg(camera, refined_camera)
                .map(|a| (a * 1000.0).round() / 1000.0),
            residual_before_px: residual_before.map(round1),
            residual_after_px: residual_after.map(round1),
            observations: before.len(),
        });
    }
    refined
        .save(out)
        .with_context(|| format!("writing the refined rig to {}", out.display()))?;
    let stdout = std::io::stdout();
    let mut w = std::io::BufWriter::new(stdout.lock());
    if json {
        writeln!(w, "{}", serde_json::to_string(&report)?)?;
    } else {
        writeln!(
            w,
            "camera        drifted at  correction (pitch, yaw, roll deg)  residual before -> after px  observations"
        )?;
        for r in &report {
            let px = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.1}"));
            writeln!(
                w,
                "{:<13} {:>10}  {:>+7.2} {:>+7.2} {:>+7.2}              {:>6} -> {:<6}              {}",
                r.camera,
                r.drifted_at.map_or("-".to_string(), |f| f.to_string()),
                r.correction_deg[0],
                r.correction_deg[1],
                r.correction_deg[2],
                px(r.residual_before_px),
                px(r.residual_after_px),
                r.observations
            )?;
        }
    }
    w.flush()?;
    tracing::info!(
        "{} frame sets; {} camera(s) re-seated -> {}",
        given.sets,
        report.iter().filter(|r| r.drifted_at.is_some()).count(),
        out.display()
    );
    Ok(())
}

/// Camera `c`'s observations from frame set `from` on (all of them without one).
fn seen_since(
    observations: &[(u64, PersonObservation)],
    c: usize,
    from: Option<u64>,
) -> Vec<&PersonObservation> {
    observations
        .iter()
        .filter(|(i, o)| o.camera == c && from.is_none_or(|d| *i >= d))
        .map(|(_, o)| o)
        .collect()
}

/// What one tracking pass over the scene saw.
struct Pass {
    /// Per camera, the frame set where it was first flagged `drifted`.
    drifted_at: Vec<Option<u64>>,
    /// Per camera, its alignments from its flag on.
    shifts: Vec<Vec<Shift>>,
    /// Every person observation, with its frame set.
    observations: Vec<(u64, PersonObservation)>,
    sets: u64,
}

/// Tracks the scene's frame sets from index `from` on with `rig` and `background`.
fn run_pass(
    scene: &Scene,
    rig: &Rig,
    background: &cuetrack::background::BackgroundModel,
    config: &TrackerConfig,
    from: u64,
) -> Result<Pass> {
    let mut source = scene.source()?;
    let cameras = rig.cameras().len();
    let mut tracker = Tracker::new(rig.clone(), background.clone(), config.clone(), 1);
    let mut pass = Pass {
        drifted_at: vec![None; cameras],
        shifts: vec![Vec::new(); cameras],
        observations: Vec::new(),
        sets: 0,
    };
    while let Some(set) = source.next_set()? {
        if set.index < from {
            continue;
        }
        tracker.step(&set);
        let index = set.index;
        for (c, h) in tracker.camera_health().iter().enumerate() {
            if h.state == HealthState::Drifted {
                pass.drifted_at[c].get_or_insert(index);
            }
        }
        for (c, shift) in tracker.camera_shifts().into_iter().enumerate() {
            if let (Some(shift), Some(_)) = (shift, pass.drifted_at[c]) {
                pass.shifts[c].push(shift);
            }
        }
        pass.observations
            .extend(tracker.person_observations().iter().map(|o| (index, *o)));
        pass.sets += 1;
    }
    Ok(pass)
}

/// The median of each of the alignments' figures.
fn median_shift(shifts: &[Shift]) -> Option<Shift> {
    if shifts.is_empty() {
        return None;
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let axis = |k: usize| median(shifts.iter().map(|s| s.rotation_rad[k]).collect());
    Some(Shift {
        rotation_rad: glam::DVec3::new(axis(0), axis(1), axis(2)),
        moved_px: median(shifts.iter().map(|s| s.moved_px).collect()),
    })
}

fn round1(x: f64) -> f64 {
    (x * 10.0).round() / 10.0
}

#[derive(clap::Args)]
pub(crate) struct RefineArgs {
    /// Input: a synth output, a recording, or a folder of per-camera image folders or
    /// videos, in which the people walk while a camera is knocked.
    #[arg(long)]
    pub input: PathBuf,
    /// Rig file (TOML; default: the input's rig.toml).
    #[arg(long)]
    pub rig: Option<PathBuf>,
    /// Background the cameras were calibrated with (default: the input's background/).
    #[arg(long)]
    pub background: Option<PathBuf>,
    /// Tracker parameters (TOML; default: the defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The refined rig file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Print the report as one JSON array instead of a table.
    #[arg(long)]
    pub json: bool,
}
