//! `bench --sweep`: the step timed at several values of one quantity (targets, particles,
//! cameras), as a table and as the series of a plot.

use serde::Serialize;

use super::*;

/// The quantity `bench --sweep` varies; everything else stays as configured.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Sweep {
    /// People in the scene (each a tracked target).
    Targets,
    /// The global particle budget N_p.
    Particles,
    /// Cameras in the rig (on the ring, or the first of hall16).
    Cameras,
}

impl Sweep {
    /// The points swept when none are given.
    pub fn default_values(self, rig: BenchRig) -> Vec<usize> {
        match (self, rig) {
            (Sweep::Targets, BenchRig::Ring) => vec![2, 4, 8, 16, 32],
            (Sweep::Targets, BenchRig::Hall16) => vec![8, 16, 25, 50, 75, 100],
            (Sweep::Particles, _) => vec![500, 1000, 2000, 4000, 8000],
            (Sweep::Cameras, BenchRig::Ring) => vec![2, 3, 4, 6, 8],
            (Sweep::Cameras, BenchRig::Hall16) => vec![4, 8, 12, 16],
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Sweep::Targets => "targets",
            Sweep::Particles => "particles",
            Sweep::Cameras => "cameras",
        }
    }

    /// `config` with the swept quantity set to `value`.
    pub fn apply(self, config: &BenchConfig, value: usize) -> BenchConfig {
        let mut c = config.clone();
        match self {
            Sweep::Targets => c.targets = value,
            Sweep::Particles => c.particles = value,
            Sweep::Cameras => c.cameras = value,
        }
        c
    }

    /// The swept quantity's value in a result.
    pub fn value(self, r: &BenchResult) -> usize {
        match self {
            Sweep::Targets => r.targets,
            Sweep::Particles => r.particles,
            Sweep::Cameras => r.cameras,
        }
    }
}

/// Runs the bench at each value of the swept quantity, in order, calling `each` after
/// every point. A particle sweep renders the scene once; the others once per point.
pub fn sweep(
    config: &BenchConfig,
    what: Sweep,
    values: &[usize],
    mut each: impl FnMut(&BenchResult),
) -> Result<Vec<BenchResult>, BenchError> {
    let mut results = Vec::with_capacity(values.len());
    let mut scene: Option<BenchScene> = None;
    for &value in values {
        let point = what.apply(config, value);
        if scene.is_none() || what != Sweep::Particles {
            scene = Some(prepare(&point)?);
        }
        if let Some(scene) = &scene {
            let result = run(scene, &point)?;
            each(&result);
            results.push(result);
        }
    }
    Ok(results)
}

/// The lines a sweep plot draws: the whole frame set (mean) and each stage (median), in
/// milliseconds against the swept quantity. Stages are ordered by their cost at the
/// largest point, dearest first.
pub fn sweep_series(what: Sweep, results: &[BenchResult]) -> Vec<crate::output::plot::Series> {
    use crate::output::plot::Series;
    let x = |r: &BenchResult| what.value(r) as f64;
    let mut series = vec![Series {
        name: "frame set (mean)".into(),
        points: results.iter().map(|r| (x(r), r.mean_ms)).collect(),
    }];
    let mut stages: Vec<(&String, f64)> = results
        .last()
        .map(|r| r.stages_ms.iter().map(|(k, v)| (k, *v)).collect())
        .unwrap_or_default();
    stages.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(b.0)));
    for (stage, _) in stages {
        series.push(Series {
            name: format!("{stage} (median)"),
            points: results
                .iter()
                .filter_map(|r| r.stages_ms.get(stage).map(|ms| (x(r), *ms)))
                .collect(),
        });
    }
    series
}

/// One line per point of a sweep.
pub fn sweep_table(what: Sweep, results: &[BenchResult]) -> String {
    let mut s = format!(
        "{:>10} {:>14} {:>10} {:>10} {:>10}\n",
        what.name(),
        "frame sets/s",
        "mean ms",
        "p95 ms",
        "tracked"
    );
    for r in results {
        s += &format!(
            "{:>10} {:>14.1} {:>10.2} {:>10.2} {:>10}\n",
            what.value(r),
            r.frame_sets_per_s,
            r.mean_ms,
            r.p95_ms,
            r.targets_at_end
        );
    }
    s
}
