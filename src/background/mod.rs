//! The static background model: per camera and pixel, a mean colour and a spread (the
//! noise level of that pixel), trained from empty-scene frames.
//!
//! Two trainers: [`Method::MeanSpread`] (mean and standard deviation over the frames, for
//! footage with empty frames, such as the synth output's `background/`) and
//! [`Method::Median`] (per-pixel temporal median and median absolute deviation, for footage
//! in which people walk through every frame but each pixel is free most of the time).
//! Values are 8-bit sRGB levels; the spread is the largest of the three channels' spreads,
//! at least [`MIN_SPREAD_LEVELS`] so that a noiseless pixel does not flag every rounding.
//!
//! On disk a model is a folder: `background.toml` (method, frame count, cameras and sizes)
//! and `<camera>/mean.png` (RGB) and `<camera>/spread.png` (grey, in levels) per camera.

mod train;

use std::path::{Path, PathBuf};

use image::{GrayImage, RgbImage};
use serde::{Deserialize, Serialize};

pub use train::{MEDIAN_MAX_FRAMES, train};

use crate::files::FileError;
use crate::rig::Rig;
use crate::source::{ImageFolders, SourceError};

/// Floor on a pixel's spread, in 8-bit levels: below this, quantisation alone would make
/// the model flag unchanged pixels.
pub const MIN_SPREAD_LEVELS: u8 = 2;

pub const MANIFEST: &str = "background.toml";

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Mean and standard deviation: needs empty-scene frames.
    MeanSpread,
    /// Temporal median and median absolute deviation: tolerates people passing through.
    Median,
}

#[derive(Debug, thiserror::Error)]
pub enum BackgroundError {
    #[error(transparent)]
    File(#[from] crate::files::FileError),
    #[error(transparent)]
    Source(#[from] SourceError),
}

/// One camera's model.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraBackground {
    pub camera: String,
    pub width_px: u32,
    pub height_px: u32,
    /// Mean colour, RGB interleaved, row-major.
    pub mean: Vec<u8>,
    /// Spread in levels, one per pixel, each at least [`MIN_SPREAD_LEVELS`].
    pub spread: Vec<u8>,
}

/// A model for every camera of a rig, in rig order.
#[derive(Debug, Clone, PartialEq)]
pub struct BackgroundModel {
    pub method: Method,
    pub frames: usize,
    pub cameras: Vec<CameraBackground>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Manifest {
    method: Method,
    frames: usize,
    camera: Vec<ManifestCamera>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ManifestCamera {
    name: String,
    width_px: u32,
    height_px: u32,
}

impl BackgroundModel {
    /// The model of the cameras at `at` (indices into this model's cameras, such as a
    /// camera node's: `node::node_cameras`).
    pub fn of_cameras(&self, at: &[usize]) -> BackgroundModel {
        BackgroundModel {
            method: self.method,
            frames: self.frames,
            cameras: at.iter().map(|&c| self.cameras[c].clone()).collect(),
        }
    }

    pub fn save(&self, dir: &Path) -> Result<(), BackgroundError> {
        let write_error =
            |path: &Path, source| BackgroundError::File(FileError::write(path)(source));
        for camera in &self.cameras {
            let sub = dir.join(&camera.camera);
            std::fs::create_dir_all(&sub).map_err(|e| write_error(&sub, e))?;
            let encode = |path: PathBuf, result: image::ImageResult<()>| {
                result.map_err(|e| {
                    BackgroundError::File(FileError::content(
                        path,
                        format!("cannot write PNG: {e}"),
                    ))
                })
            };
            let (w, h) = (camera.width_px, camera.height_px);
            let mean = RgbImage::from_raw(w, h, camera.mean.clone()).ok_or_else(|| {
                BackgroundError::File(FileError::content(
                    sub.clone(),
                    "mean buffer has the wrong size".into(),
                ))
            })?;
            let spread = GrayImage::from_raw(w, h, camera.spread.clone()).ok_or_else(|| {
                BackgroundError::File(FileError::content(
                    sub.clone(),
                    "spread buffer has the wrong size".into(),
                ))
            })?;
            encode(sub.join("mean.png"), mean.save(sub.join("mean.png")))?;
            encode(sub.join("spread.png"), spread.save(sub.join("spread.png")))?;
        }
        let manifest = Manifest {
            method: self.method,
            frames: self.frames,
            camera: self
                .cameras
                .iter()
                .map(|c| ManifestCamera {
                    name: c.camera.clone(),
                    width_px: c.width_px,
                    height_px: c.height_px,
                })
                .collect(),
        };
        let text = toml::to_string(&manifest).map_err(|e| {
            BackgroundError::File(FileError::content(dir.join(MANIFEST), e.to_string()))
        })?;
        let path = dir.join(MANIFEST);
        std::fs::write(&path, text).map_err(|e| write_error(&path, e))
    }

    /// Loads a saved model and checks it against the rig: the same cameras (by name, in any
    /// order) with the same image sizes.
    pub fn load(dir: &Path, rig: &Rig) -> Result<BackgroundModel, BackgroundError> {
        let path = dir.join(MANIFEST);
        let text = std::fs::read_to_string(&path).map_err(FileError::read(&path))?;
        let manifest: Manifest = toml::from_str(&text)
            .map_err(|e| BackgroundError::File(FileError::content(path.clone(), e.to_string())))?;
        let mut cameras = Vec::new();
        for camera in rig.cameras() {
            let name = camera.name();
            let camera_error = |path: PathBuf, message: String| {
                BackgroundError::File(FileError::camera(path, name.to_owned(), message))
            };
            let Some(entry) = manifest.camera.iter().find(|c| c.name == name) else {
                return Err(camera_error(
                    path.clone(),
                    "the background model has no such camera (train it with this rig's cameras)"
                        .into(),
                ));
            };
            let size = (camera.width_px(), camera.height_px());
            if (entry.width_px, entry.height_px) != size {
                return Err(camera_error(
                    path.clone(),
                    format!(
                        "model is {}x{} but the rig calibrates this camera at {}x{}",
                        entry.width_px, entry.height_px, size.0, size.1
                    ),
                ));
            }
            let read = |file: &str| -> Result<image::DynamicImage, BackgroundError> {
                let p = dir.join(name).join(file);
                let image = image::open(&p)
                    .map_err(|e| camera_error(p.clone(), format!("cannot read: {e}")))?;
                if image.width() != size.0 || image.height() != size.1 {
                    return Err(camera_error(
                        p,
                        format!(
                            "image is {}x{}, expected {}x{}",
                            image.width(),
                            image.height(),
                            size.0,
                            size.1
                        ),
                    ));
                }
                Ok(image)
            };
            let mean = read("mean.png")?.into_rgb8().into_raw();
            let spread = read("spread.png")?
                .into_luma8()
                .into_raw()
                .into_iter()
                .map(|s| s.max(MIN_SPREAD_LEVELS))
                .collect();
            cameras.push(CameraBackground {
                camera: name.to_owned(),
                width_px: size.0,
                height_px: size.1,
                mean,
                spread,
            });
        }
        if manifest.camera.len() != rig.cameras().len() {
            return Err(BackgroundError::File(FileError::content(
                path,
                format!(
                    "model has {} cameras, the rig {}",
                    manifest.camera.len(),
                    rig.cameras().len()
                ),
            )));
        }
        Ok(BackgroundModel {
            method: manifest.method,
            frames: manifest.frames,
            cameras,
        })
    }

    /// What `run --background` accepts: a saved model (a folder with `background.toml`),
    /// or a folder of per-camera empty-scene frames (a synth output's `background/`), which
    /// is trained here with [`Method::MeanSpread`].
    pub fn open(path: &Path, rig: &Rig) -> Result<BackgroundModel, BackgroundError> {
        if path.join(MANIFEST).is_file() {
            return BackgroundModel::load(path, rig);
        }
        if !path.is_dir() {
            return Err(BackgroundError::File(FileError::content(path.to_owned(), "no such background: give a folder trained by `cuetrack background`, or one with an image folder per camera".into())));
        }
        tracing::info!(
            "training the background from the frames in {}",
            path.display()
        );
        let mut source = ImageFolders::open(path, rig, crate::source::DEFAULT_FPS)?;
        train(&mut source, rig, Method::MeanSpread, None)
    }
}
