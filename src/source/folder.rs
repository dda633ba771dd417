//! Per-camera image folders (`<root>/<camera>/*.png|jpg`, sorted by file name); a synth
//! output is this layout under `frames/`.

use std::path::{Path, PathBuf};

use image::RgbImage;
use rayon::prelude::*;

use super::{FrameSet, FrameSource, SourceError, assemble};
use crate::rig::Rig;

const IMAGE_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];

pub struct ImageFolders {
    cameras: Vec<String>,
    sizes_px: Vec<(u32, u32)>,
    files: Vec<Vec<PathBuf>>,
    fps: f64,
    next: u64,
}

/// The image files of one folder, sorted by name.
pub fn list_images(dir: &Path) -> Result<Vec<PathBuf>, SourceError> {
    let entries = std::fs::read_dir(dir).map_err(|source| SourceError::Read {
        path: dir.to_owned(),
        source,
    })?;
    let mut files: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.is_file()
                && p.extension()
                    .and_then(|e| e.to_str())
                    .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
        })
        .collect();
    files.sort();
    Ok(files)
}

impl ImageFolders {
    /// Opens `root/<camera>/` for every rig camera. Fails, naming the folder and camera,
    /// when a camera has no folder or no images, when a folder names no rig camera, or when
    /// the first image's size differs from the calibration.
    pub fn open(root: &Path, rig: &Rig, fps: f64) -> Result<ImageFolders, SourceError> {
        let names: Vec<String> = rig.cameras().iter().map(|c| c.name().to_owned()).collect();
        check_no_extra_folders(root, &names)?;
        let mut files = Vec::new();
        let mut sizes_px = Vec::new();
        for camera in rig.cameras() {
            let dir = root.join(camera.name());
            let camera_error = |message: String| SourceError::Camera {
                path: dir.clone(),
                camera: camera.name().to_owned(),
                message,
            };
            if !dir.is_dir() {
                return Err(camera_error(
                    "no such folder: the input has no frames for this rig camera".into(),
                ));
            }
            let list = list_images(&dir)?;
            let Some(first) = list.first() else {
                return Err(camera_error("holds no .png or .jpg images".into()));
            };
            let size = (camera.width_px(), camera.height_px());
            let found = image::image_dimensions(first).map_err(|e| SourceError::Camera {
                path: first.clone(),
                camera: camera.name().to_owned(),
                message: format!("cannot read image: {e}"),
            })?;
            if found != size {
                return Err(SourceError::Camera {
                    path: first.clone(),
                    camera: camera.name().to_owned(),
                    message: format!(
                        "image is {}x{} but the rig calibrates this camera at {}x{}",
                        found.0, found.1, size.0, size.1
                    ),
                });
            }
            files.push(list);
            sizes_px.push(size);
        }
        Ok(ImageFolders {
            cameras: names,
            sizes_px,
            files,
            fps,
            next: 0,
        })
    }
}

fn check_no_extra_folders(root: &Path, names: &[String]) -> Result<(), SourceError> {
    let entries = std::fs::read_dir(root).map_err(|source| SourceError::Read {
        path: root.to_owned(),
        source,
    })?;
    let mut extra: Vec<String> = entries
        .flatten()
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !names.contains(n))
        .collect();
    extra.sort();
    if !extra.is_empty() {
        return Err(SourceError::Layout {
            path: root.to_owned(),
            message: format!(
                "has camera folders {extra:?} that the rig does not have (rig cameras: {names:?})"
            ),
        });
    }
    Ok(())
}

fn load(path: &Path, size: (u32, u32)) -> Result<RgbImage, String> {
    let image = image::open(path).map_err(|e| format!("{}: cannot decode: {e}", path.display()))?;
    let rgb = image.into_rgb8();
    if rgb.dimensions() != size {
        return Err(format!(
            "{}: image is {}x{}, expected {}x{}",
            path.display(),
            rgb.width(),
            rgb.height(),
            size.0,
            size.1
        ));
    }
    Ok(rgb)
}

impl FrameSource for ImageFolders {
    fn cameras(&self) -> &[String] {
        &self.cameras
    }

    fn next_set(&mut self) -> Result<Option<FrameSet>, SourceError> {
        let index = self.next;
        let i = index as usize;
        if self.files.iter().all(|f| i >= f.len()) {
            return Ok(None);
        }
        self.next += 1;
        let images: Vec<Result<RgbImage, String>> = self
            .files
            .par_iter()
            .zip(&self.sizes_px)
            .map(|(files, size)| match files.get(i) {
                Some(path) => load(path, *size),
                None => Err(format!("ran out after {} frames", files.len())),
            })
            .collect();
        assemble(index, index as f64 / self.fps, &self.cameras, images).map(Some)
    }

    fn len_hint(&self) -> Option<u64> {
        self.files.iter().map(|f| f.len() as u64).max()
    }
}
