//! The store every image cue keeps: per camera, its feature image of the last prepared
//! frame set (`None` for a camera that delivered no frame), rebuilt in parallel and in
//! place, or installed from a camera node's feed.

use rayon::prelude::*;

use super::{CueName, import_into};
use crate::features::CameraFrames;

/// Per camera, a cue's feature image.
#[derive(Debug, Clone)]
pub struct CameraImages<T> {
    images: Vec<Option<T>>,
}

impl<T: Default + Send> CameraImages<T> {
    pub fn new(cameras: usize) -> CameraImages<T> {
        CameraImages {
            images: (0..cameras).map(|_| None).collect(),
        }
    }

    /// Camera `camera`'s image from the last [`CameraImages::prepare`] (or import).
    pub fn get(&self, camera: usize) -> Option<&T> {
        self.images.get(camera)?.as_ref()
    }

    /// Every camera's image of this frame set, the cameras in parallel: `make` rewrites a
    /// camera's image (last frame set's, whose buffers it reuses, or a default one) from its
    /// frame state; a camera without one has none.
    pub fn prepare(
        &mut self,
        frames: &[Option<CameraFrames>],
        make: impl Fn(&mut T, &CameraFrames) + Sync,
    ) {
        self.images
            .par_iter_mut()
            .zip(frames)
            .for_each(|(slot, frames)| {
                let Some(frames) = frames else {
                    *slot = None;
                    return;
                };
                let mut image = slot.take().unwrap_or_default();
                make(&mut image, frames);
                *slot = Some(image);
            });
    }

    /// Installs camera `camera`'s image from a feed's `data` (`None`: the camera has none);
    /// see [`import_into`].
    pub fn import(
        &mut self,
        camera: usize,
        data: Option<&[u8]>,
        cue: CueName,
        decode: impl FnOnce(&[u8]) -> Result<T, String>,
    ) -> Result<(), String> {
        import_into(&mut self.images, camera, data, cue, decode)
    }
}
