//! A scene folder as every command opens it: an input (a synth output, image folders,
//! videos or a recording) with its rig, its background model and its ground truth. A synth
//! output or a recording carries them itself (`rig.toml`, `background/`, `gt.csv`, a synth
//! output also `objects.csv`); paths
//! given on the command line or in a config take their place.

use std::path::{Path, PathBuf};

use crate::background::{BackgroundError, BackgroundModel};
use crate::eval::{EvalError, ObjectTable, TrackTable};
use crate::rig::{Rig, RigError};
use crate::source::{FrameSource, SourceError};

/// The rig file a scene folder carries.
pub const RIG_FILE: &str = "rig.toml";
/// The background (a model, or empty-scene frames) a scene folder carries.
pub const BACKGROUND_DIR: &str = "background";
/// The ground truth a synth output carries.
pub const TRUTH_FILE: &str = "gt.csv";

#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error(transparent)]
    Rig(#[from] RigError),
    #[error("{}", named("background", path, error))]
    Background {
        path: PathBuf,
        error: BackgroundError,
    },
    #[error("{}", named("input", path, error))]
    Input { path: PathBuf, error: SourceError },
    #[error(transparent)]
    Truth(#[from] EvalError),
    #[error("input {}: no such file or folder", path.display())]
    Missing { path: PathBuf },
}

/// `error` as the scene's `what` at `path` gave it, the path named once: an error that
/// names a file under `path` already says where.
fn named(what: &str, path: &Path, error: &dyn std::fmt::Display) -> String {
    let (path, error) = (path.display().to_string(), error.to_string());
    if error.contains(&path) {
        format!("{what}: {error}")
    } else {
        format!("{what} {path}: {error}")
    }
}

/// Where a scene's pieces are: given paths, or the folder's own.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenePaths {
    pub input: PathBuf,
    pub rig: PathBuf,
    pub background: PathBuf,
}

impl ScenePaths {
    /// The pieces of the scene folder `input`, `rig` and `background` where given.
    pub fn of(input: &Path, rig: Option<&Path>, background: Option<&Path>) -> ScenePaths {
        ScenePaths {
            input: input.to_path_buf(),
            rig: rig.map_or_else(|| input.join(RIG_FILE), Path::to_path_buf),
            background: background.map_or_else(|| input.join(BACKGROUND_DIR), Path::to_path_buf),
        }
    }

    /// The ground truth `given`, or the folder's own.
    pub fn truth(&self, given: Option<&Path>) -> PathBuf {
        given.map_or_else(|| self.input.join(TRUTH_FILE), Path::to_path_buf)
    }

    pub fn load_rig(&self) -> Result<Rig, SceneError> {
        Ok(Rig::load(&self.rig)?)
    }

    /// The background model for `rig`'s cameras.
    pub fn load_background(&self, rig: &Rig) -> Result<BackgroundModel, SceneError> {
        BackgroundModel::open(&self.background, rig).map_err(|error| SceneError::Background {
            path: self.background.clone(),
            error,
        })
    }

    /// The input's frame sets, for `rig`'s cameras.
    pub fn open_source(&self, rig: &Rig) -> Result<Box<dyn FrameSource>, SceneError> {
        crate::source::open(&self.input, rig).map_err(|error| SceneError::Input {
            path: self.input.clone(),
            error,
        })
    }

    /// Opens the rig and the background.
    pub fn open(&self) -> Result<Scene, SceneError> {
        if !self.input.exists() {
            return Err(SceneError::Missing {
                path: self.input.clone(),
            });
        }
        let rig = self.load_rig()?;
        let background = self.load_background(&rig)?;
        Ok(Scene {
            paths: self.clone(),
            rig,
            background,
        })
    }
}

/// A scene folder opened: its rig and background model.
pub struct Scene {
    pub paths: ScenePaths,
    pub rig: Rig,
    pub background: BackgroundModel,
}

impl Scene {
    /// The input's frame sets.
    pub fn source(&self) -> Result<Box<dyn FrameSource>, SceneError> {
        self.paths.open_source(&self.rig)
    }

    /// The ground truth `given`, or the folder's own.
    pub fn truth(&self, given: Option<&Path>) -> Result<TrackTable, SceneError> {
        Ok(TrackTable::read(&self.paths.truth(given))?)
    }

    /// The solid objects of the folder's truth (`objects.csv`), none where it has no such
    /// file.
    pub fn objects(&self) -> Result<ObjectTable, SceneError> {
        let path = self.paths.input.join(crate::eval::OBJECTS_FILE);
        if !path.is_file() {
            return Ok(ObjectTable::default());
        }
        Ok(ObjectTable::read(&path)?)
    }
}
