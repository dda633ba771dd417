//! `cuetrack demo`: the whole system on a synthetic scene, no cameras needed. The scene is
//! rendered once into a cache folder (reused while its scenario, seed, length, the
//! crate's version and the generator's revision are the same; delete the folder to render again), then played through
//! `serve`: in real time, looping, with the GUI and the robot
//! link (interactive), or as fast as the tracker goes, once, ending with the tracking
//! metrics against the scene's ground truth (headless, for CI).

use std::path::{Path, PathBuf};

use crate::rig::Rig;
use crate::scene::ScenePaths;
use crate::serve::ServeConfig;

/// The demo's default scene: four people with different clothes crossing paths.
pub const DEFAULT_SCENARIO: &str = "four-people";
/// Ten seconds at 25 fps.
pub const DEFAULT_FRAMES: u32 = 250;
/// Written last into a cached scene: without it the folder is an interrupted render.
const COMPLETE: &str = "complete";

#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error(transparent)]
    Synth(#[from] crate::synth::SynthError),
    #[error("{path}: {reason}")]
    Io {
        path: PathBuf,
        reason: std::io::Error,
    },
    #[error(transparent)]
    Rig(#[from] crate::rig::RigError),
    #[error(transparent)]
    Truth(#[from] crate::eval::EvalError),
}

/// Where rendered scenes are kept: `$CUETRACK_CACHE`, else `$XDG_CACHE_HOME/cuetrack`, else
/// `~/.cache/cuetrack`, else the temp folder.
pub fn cache_dir() -> PathBuf {
    let env = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    env("CUETRACK_CACHE")
        .or_else(|| env("XDG_CACHE_HOME").map(|p| p.join("cuetrack")))
        .or_else(|| env("HOME").map(|p| p.join(".cache").join("cuetrack")))
        .unwrap_or_else(|| std::env::temp_dir().join("cuetrack"))
}

/// The scene's folder in `cache`, rendering it first when it is not there yet. Returns the
/// folder and whether it was rendered now.
pub fn scene(
    cache: &Path,
    scenario: &str,
    seed: u64,
    frames: u32,
    on_frame: &(dyn Fn(u32) + Sync),
) -> Result<(PathBuf, bool), DemoError> {
    let resolved = crate::synth::resolve_scenario(scenario)?;
    // A scenario file is named by its stem; a builtin by its name.
    let name: String = Path::new(scenario)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| resolved.name.clone())
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    // The key covers what the scene is made from: a changed scenario file renders anew.
    let key = {
        use std::hash::{Hash, Hasher};
        let mut h = std::collections::hash_map::DefaultHasher::new();
        toml::to_string(&resolved).unwrap_or_default().hash(&mut h);
        env!("CARGO_PKG_VERSION").hash(&mut h);
        crate::synth::GENERATOR_REVISION.hash(&mut h);
        h.finish() as u32
    };
    let dir = cache.join(format!("{name}-seed{seed}-{frames}f-{key:08x}"));
    if dir.join(COMPLETE).exists() {
        return Ok((dir, false));
    }
    let io = |path: &Path| {
        let path = path.to_owned();
        move |reason| DemoError::Io { path, reason }
    };
    let partial = cache.join(format!(
        "{name}-seed{seed}-{frames}f.partial-{}",
        std::process::id()
    ));
    if partial.exists() {
        std::fs::remove_dir_all(&partial).map_err(io(&partial))?;
    }
    tracing::info!(
        "rendering the demo scene {name} ({frames} frame sets) into {}, once: later runs \
         reuse it (about a minute on two cores)",
        dir.display()
    );
    crate::synth::generate(&resolved, seed, frames, &partial, on_frame)?;
    std::fs::write(partial.join(COMPLETE), b"").map_err(io(&partial))?;
    if dir.join(COMPLETE).exists() {
        // Another process finished the same scene meanwhile: same inputs, same bytes.
        std::fs::remove_dir_all(&partial).map_err(io(&partial))?;
        return Ok((dir, true));
    }
    if dir.exists() {
        // An interrupted render (no marker): replace it.
        std::fs::remove_dir_all(&dir).map_err(io(&dir))?;
    }
    std::fs::rename(&partial, &dir).map_err(io(&dir))?;
    Ok((dir, true))
}

/// How much farther than the safety radius the demo's robot stands from every person.
pub const ROBOT_CLEARANCE_M: f64 = 0.5;

/// `serve`'s config for a rendered scene: the robot stands beside the middle of the
/// tracking area's right edge, as near as the scene's people leave it: every true position
/// stays [`ROBOT_CLEARANCE_M`] beyond the safety radius, so that after a Reset the stop
/// holds off unless the tracker errs by that much. The scene's ground truth goes to the
/// GUI (the true positions and live metrics). Each loop starts the tracker afresh, as a
/// headless run of the scene does.
pub fn serve_config(scene: &Path) -> Result<ServeConfig, DemoError> {
    let paths = ScenePaths::of(scene, None, None);
    let rig = Rig::load(&paths.rig)?;
    let (min, max) = rig.area().bounds_m();
    let truth_path = paths.truth(None);
    let truth = crate::eval::TrackTable::read(&truth_path)?;
    let mut config = ServeConfig::new(paths.rig, paths.input, paths.background);
    let clear_of = config.robot.radius_m + ROBOT_CLEARANCE_M;
    let y = (min.y + max.y) / 2.0;
    let nearest = |x: f64| {
        (truth.frames.values().flatten())
            .map(|p| glam::DVec2::new(p.position_m.x - x, p.position_m.y - y).length())
            .fold(f64::INFINITY, f64::min)
    };
    let mut x = max.x + 0.5;
    while nearest(x) < clear_of {
        x += 0.25;
    }
    config.robot.position_m = [x, y];
    config.ground_truth = Some(truth_path);
    config.restart_each_pass = true;
    Ok(config)
}
