//! The store every image cue keeps: per camera, its feature image of the last prepared
//! frame set (`None` for a camera that delivered no frame), rebuilt in parallel and in
//! place, or installed from a camera node's feed.

use rayon::prelude::*;
use serde::Serialize;
use serde::de::DeserializeOwned;

use super::CueName;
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
}

/// A feature image that travels in a camera node's feed. Its wire form is the image less
/// what the tracker derives from it (`#[serde(skip)]`: the integral image), in postcard.
pub trait FeedImage: Serialize + DeserializeOwned {
    /// Checks a received image (its size against the camera's `image_px`, its values).
    fn check(&self, image_px: (u32, u32)) -> Result<(), String>;
    /// Derives what the wire form leaves out.
    fn complete(&mut self);
}

/// A cue's per-camera images as a camera node's feed carries them (what [`super::Cue`]'s
/// `export` and `import` go through).
pub trait FeedStore {
    /// Camera `camera`'s image in its wire form (`None`: the camera has none).
    fn export(&self, camera: usize) -> Option<Vec<u8>>;

    /// Installs camera `camera`'s image from its wire form in a feed (`None`: the camera
    /// has none), checked against the camera's `image_px` and completed; the camera's
    /// image is cleared first, so that a refused one leaves it without. Every error names
    /// `cue`.
    fn import_feed(
        &mut self,
        camera: usize,
        data: Option<&[u8]>,
        cue: CueName,
        image_px: (u32, u32),
    ) -> Result<(), String>;
}

impl<T: FeedImage + Default + Send> FeedStore for CameraImages<T> {
    fn export(&self, camera: usize) -> Option<Vec<u8>> {
        postcard::to_stdvec(self.get(camera)?).ok()
    }

    fn import_feed(
        &mut self,
        camera: usize,
        data: Option<&[u8]>,
        cue: CueName,
        image_px: (u32, u32),
    ) -> Result<(), String> {
        let slot = self
            .images
            .get_mut(camera)
            .ok_or_else(|| format!("{cue}: no camera {camera}"))?;
        *slot = None;
        let Some(data) = data else {
            return Ok(());
        };
        let mut image: T = postcard::from_bytes(data).map_err(|e| format!("{cue}: {e}"))?;
        image.check(image_px).map_err(|e| format!("{cue}: {e}"))?;
        image.complete();
        *slot = Some(image);
        Ok(())
    }
}
