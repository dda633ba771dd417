//! The camera rig: calibrated cameras sharing one world frame, plus the tracking area.
//!
//! The native format is a TOML file, described in [`file`] and in docs/CALIBRATION.md. Importers
//! turn other calibration formats into a [`Rig`]: [`wildtrack`] (OpenCV XML) and
//! [`qualisys`] (`Calib.qca.txt`) and [`tsai`] (PETS's and EPFL's Tsai XML).

mod area;
mod file;
pub mod points;
pub mod qualisys;
pub mod tsai;
pub mod wildtrack;

use std::path::{Path, PathBuf};

pub use area::TrackingArea;
pub use file::{RIG_FILE_HEADER, parse_rig, rig_to_toml};

use crate::files::FileError;
use crate::geometry::Camera;

/// Everything that can go wrong reading, validating or importing a rig.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    #[error(transparent)]
    File(#[from] crate::files::FileError),
    #[error("{path}{}: {}{field}: {message}", line.map(|l| format!(" line {l}")).unwrap_or_default(), camera.as_ref().map(|c| format!("camera \"{c}\", ")).unwrap_or_default())]
    Invalid {
        path: PathBuf,
        line: Option<usize>,
        camera: Option<String>,
        field: String,
        message: String,
    },
    #[error("{path}: the rig has no cameras")]
    NoCameras { path: PathBuf },
    #[error(
        "{path} line {line}: camera name \"{name}\" is used twice (first on line {first_line})"
    )]
    DuplicateCamera {
        path: PathBuf,
        line: usize,
        first_line: usize,
        name: String,
    },
    #[error("{path}: {message}")]
    Import { path: PathBuf, message: String },
}

/// Calibrated cameras and the floor area in which people are tracked.
#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    cameras: Vec<Camera>,
    area: TrackingArea,
}

impl Rig {
    /// A rig from already validated parts; file input goes through [`Rig::load`].
    pub fn new(cameras: Vec<Camera>, area: TrackingArea) -> Self {
        Rig { cameras, area }
    }

    /// Reads and validates a rig file.
    pub fn load(path: &Path) -> Result<Rig, RigError> {
        let text = std::fs::read_to_string(path).map_err(FileError::read(path))?;
        parse_rig(&text, path)
    }

    /// Writes the rig in the native TOML format.
    pub fn save(&self, path: &Path) -> Result<(), RigError> {
        Ok(std::fs::write(path, rig_to_toml(self)).map_err(FileError::write(path))?)
    }

    pub fn cameras(&self) -> &[Camera] {
        &self.cameras
    }

    pub fn camera(&self, name: &str) -> Option<&Camera> {
        self.cameras.iter().find(|c| c.name() == name)
    }

    pub fn area(&self) -> &TrackingArea {
        &self.area
    }
}
