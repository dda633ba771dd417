//! Frame sources: one synchronised frame set (one RGB image per rig camera) at a time.
//!
//! A source is opened against a rig, so its cameras are the rig's cameras in the rig's
//! order and every image has the size that camera's calibration says. Offline sources
//! (a `synth` output folder, per-camera image folders, per-camera video files) yield every
//! frame in order; a live source fits the same trait by returning the latest frame of each
//! camera on every call. A camera whose frame fails to decode, or that has run out early,
//! is dropped from that frame set with a warning (`None` in [`FrameSet::images`]); a set
//! with fewer than [`MIN_CAMERAS`] images ends the run with [`SourceError::TooFewCameras`].

mod device;
mod folder;
pub mod live;
mod replay;
mod slot;
#[cfg(feature = "v4l")]
pub mod v4l_camera;
mod video;

use std::path::Path;

use image::RgbImage;

pub use folder::{ImageFolders, list_images};
pub use replay::Replay;
pub use video::VideoFiles;

use crate::files::FileError;
use crate::rig::Rig;

/// A frame set needs at least this many cameras to localise anyone in 3D (or every camera
/// of a smaller rig, such as a camera node's).
pub const MIN_CAMERAS: usize = 2;

/// How many cameras a frame set of a rig of `cameras` needs: [`MIN_CAMERAS`], or all of a
/// smaller rig.
pub fn min_cameras(cameras: usize) -> usize {
    MIN_CAMERAS.min(cameras).max(1)
}

/// Frame rate assumed when a source does not say (the paper's cameras ran at 25-35 fps).
pub const DEFAULT_FPS: f64 = 25.0;

#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error(transparent)]
    File(#[from] crate::files::FileError),
    #[error("{devices} camera devices for a rig of {cameras} cameras")]
    DeviceCount { devices: usize, cameras: usize },
    #[error("camera {camera} ({device}): {message}")]
    Device {
        device: String,
        camera: String,
        message: String,
    },
    #[error("live cameras need the `v4l` feature (cargo build --release --features v4l)")]
    NoLiveCameras,
    /// The camera nodes' subscription ended (the Zenoh session closed).
    #[error("zenoh: the subscription ended: {0}")]
    SubscriptionEnded(String),
    #[error(
        "frame set {index}: only {available} of {cameras} cameras delivered a frame ({reasons}); at least {} are needed", min_cameras(*cameras)
    )]
    TooFewCameras {
        index: u64,
        available: usize,
        cameras: usize,
        reasons: String,
    },
}

/// One synchronised frame set.
#[derive(Debug, Clone)]
pub struct FrameSet {
    /// 0-based frame index in the sequence.
    pub index: u64,
    /// Seconds since the start of the sequence.
    pub timestamp_s: f64,
    /// One entry per rig camera, in rig order; `None` where the camera was dropped.
    pub images: Vec<Option<RgbImage>>,
    /// Per rig camera: why it has no image in this set (`None` where it has one, or where
    /// the source does not say).
    pub missing: Vec<Option<String>>,
}

impl FrameSet {
    pub fn of_images(
        index: u64,
        timestamp_s: f64,
        images: Vec<Option<RgbImage>>,
        missing: Vec<Option<String>>,
    ) -> FrameSet {
        FrameSet {
            index,
            timestamp_s,
            images,
            missing,
        }
    }

    /// Per rig camera, whether it delivered an image.
    pub fn delivered(&self) -> Vec<bool> {
        self.images.iter().map(Option::is_some).collect()
    }

    pub fn available(&self) -> usize {
        self.delivered().into_iter().filter(|&d| d).count()
    }
}

/// Yields frame sets until the sequence ends.
pub trait FrameSource: Send {
    /// Camera names, in rig order.
    fn cameras(&self) -> &[String];
    /// The next frame set, `Ok(None)` once every camera has run out. A live source blocks
    /// until each camera has a frame newer than the last one returned and returns the
    /// newest, dropping any older ones.
    fn next_set(&mut self) -> Result<Option<FrameSet>, SourceError>;
    /// How many frame sets an offline source holds, for progress reporting.
    fn len_hint(&self) -> Option<u64>;
    /// Skips, without decoding them where the source can, the frame sets before
    /// `timestamp_s`; returns how many. A live source has nothing to skip.
    fn skip_until(&mut self, _timestamp_s: f64) -> u64 {
        0
    }
    /// Keeps only the cameras named in `keep` (in the source's order), so that the others
    /// are not decoded; `false` where the source cannot (it then yields every camera).
    fn keep_only(&mut self, _keep: &[String]) -> bool {
        false
    }
}

/// A recording's (`serve --record`) capture times, next to its `frames/`.
pub const RECORDING_TIMESTAMPS: &str = "timestamps.csv";

/// What kind of input a path is, decided from its layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SourceKind {
    /// A `cuetrack synth` output folder, or a recording: `frames/<camera>/*.png` (with
    /// `timestamps.csv` in a recording).
    Synth,
    /// A folder with one image folder per camera: `<camera>/*.png|jpg`.
    ImageFolders,
    /// A folder with one video per camera: `<camera>.mp4` (or .avi, .mkv, .mov, .webm).
    VideoFiles,
}

pub const VIDEO_EXTENSIONS: [&str; 5] = ["mp4", "avi", "mkv", "mov", "webm"];

/// Opens `path` as a frame source for `rig`, recognising its layout (see [`SourceKind`]).
pub fn open(path: &Path, rig: &Rig) -> Result<Box<dyn FrameSource>, SourceError> {
    Ok(match detect_kind(path)? {
        SourceKind::Synth if path.join(RECORDING_TIMESTAMPS).is_file() => {
            let stamps = folder::read_timestamps(&path.join(RECORDING_TIMESTAMPS))?;
            Box::new(ImageFolders::open_recording(
                &path.join("frames"),
                rig,
                stamps,
            )?)
        }
        SourceKind::Synth => {
            let fps = synth_fps(path).unwrap_or(DEFAULT_FPS);
            Box::new(ImageFolders::open(&path.join("frames"), rig, fps)?)
        }
        SourceKind::ImageFolders => Box::new(ImageFolders::open(path, rig, DEFAULT_FPS)?),
        SourceKind::VideoFiles => Box::new(VideoFiles::open(path, rig)?),
    })
}

pub fn detect_kind(path: &Path) -> Result<SourceKind, SourceError> {
    let meta = std::fs::metadata(path).map_err(FileError::read(path))?;
    if !meta.is_dir() {
        return Err(SourceError::File(FileError::content(path.to_owned(), "an input is a folder (a synth output, one image folder per camera, or one video per camera)".into())));
    }
    if path.join("frames").is_dir() {
        return Ok(SourceKind::Synth);
    }
    let entries = std::fs::read_dir(path).map_err(FileError::read(path))?;
    let mut dirs = 0;
    let mut videos = 0;
    for entry in entries.flatten() {
        let p = entry.path();
        if p.is_dir() {
            dirs += 1;
        } else if is_video(&p) {
            videos += 1;
        }
    }
    match (dirs > 0, videos > 0) {
        (false, true) => Ok(SourceKind::VideoFiles),
        (true, false) => Ok(SourceKind::ImageFolders),
        (true, true) => Err(SourceError::File(FileError::content(
            path.to_owned(),
            "holds both camera folders and video files; keep one kind per input".into(),
        ))),
        (false, false) => Err(SourceError::File(FileError::content(
            path.to_owned(),
            "holds neither frames/, camera folders, nor video files".into(),
        ))),
    }
}

fn is_video(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| VIDEO_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
}

/// The frame rate a synth folder's `scenario.toml` states.
fn synth_fps(path: &Path) -> Option<f64> {
    let text = std::fs::read_to_string(path.join("scenario.toml")).ok()?;
    let value: toml::Table = toml::from_str(&text).ok()?;
    value.get("fps")?.as_float().filter(|f| *f > 0.0)
}

/// How often a camera that keeps dropping its frames is logged again.
const DROPS_RELOG: std::time::Duration = std::time::Duration::from_secs(60);

/// What is logged of cameras dropping their frames: the first drop of a spell, with its
/// reason, then at most once a minute with a count, and the end of the spell; never once
/// per frame set (a camera that cannot be read for minutes must not flood the log).
#[derive(Debug, Default)]
pub(crate) struct DropLog {
    /// Per camera in a spell of drops: its first frame set, drops since, and when last
    /// logged.
    spells: std::collections::HashMap<String, (u64, u64, std::time::Instant)>,
}

impl DropLog {
    /// Camera `name` dropped frame set `index` for `why`; whether it was logged.
    pub(crate) fn dropped(&mut self, index: u64, name: &str, why: &str) -> bool {
        let now = std::time::Instant::now();
        match self.spells.get_mut(name) {
            None => {
                tracing::warn!("frame set {index}: camera \"{name}\" dropped: {why}");
                self.spells.insert(name.to_string(), (index, 1, now));
                true
            }
            Some((since, count, logged)) => {
                *count += 1;
                if now.duration_since(*logged) < DROPS_RELOG {
                    return false;
                }
                *logged = now;
                tracing::warn!(
                    "frame set {index}: camera \"{name}\" dropped {count} frame sets since \
                     frame set {since}; the latest: {why}"
                );
                true
            }
        }
    }

    /// Camera `name` delivered frame set `index`; whether the end of a spell was logged.
    pub(crate) fn delivered(&mut self, index: u64, name: &str) -> bool {
        let Some((since, count, _)) = self.spells.remove(name) else {
            return false;
        };
        tracing::info!(
            "frame set {index}: camera \"{name}\" delivers again, after {count} dropped \
             frame set(s) since {since}"
        );
        true
    }
}

/// Combines per-camera results into a frame set, applying the [`min_cameras`] rule.
/// `reasons` holds, per dropped camera, why it was dropped; `drops` logs them.
pub(crate) fn assemble(
    index: u64,
    timestamp_s: f64,
    cameras: &[String],
    images: Vec<Result<RgbImage, String>>,
    drops: &mut DropLog,
) -> Result<FrameSet, SourceError> {
    let mut reasons = Vec::new();
    let mut missing = Vec::with_capacity(images.len());
    let images: Vec<Option<RgbImage>> = images
        .into_iter()
        .zip(cameras)
        .map(|(r, name)| match r {
            Ok(image) => {
                drops.delivered(index, name);
                missing.push(None);
                Some(image)
            }
            Err(why) => {
                drops.dropped(index, name, &why);
                reasons.push(format!("{name}: {why}"));
                missing.push(Some(why));
                None
            }
        })
        .collect();
    let set = FrameSet::of_images(index, timestamp_s, images, missing);
    if set.available() < min_cameras(cameras.len()) {
        return Err(SourceError::TooFewCameras {
            index,
            available: set.available(),
            cameras: cameras.len(),
            reasons: reasons.join("; "),
        });
    }
    Ok(set)
}

/// The rig's cameras as V4L2 devices (`paths` in rig order), streaming into latest-frame
/// slots.
#[cfg(feature = "v4l")]
pub fn open_cameras(paths: &[String], rig: &Rig) -> Result<Box<dyn FrameSource>, SourceError> {
    if paths.len() != rig.cameras().len() {
        return Err(SourceError::DeviceCount {
            devices: paths.len(),
            cameras: rig.cameras().len(),
        });
    }
    let mut devices: Vec<Box<dyn live::CameraDevice>> = Vec::new();
    for (path, camera) in paths.iter().zip(rig.cameras()) {
        let device = v4l_camera::V4lCamera::open(path, camera.width_px(), camera.height_px())
            .map_err(|e| SourceError::Device {
                device: path.clone(),
                camera: camera.name().to_string(),
                message: e.to_string(),
            })?;
        devices.push(Box::new(device));
    }
    let sizes = rig
        .cameras()
        .iter()
        .map(|c| (c.width_px(), c.height_px()))
        .collect();
    Ok(Box::new(
        live::LiveSource::start(devices).expect_sizes(sizes),
    ))
}

/// Live cameras need the `v4l` feature.
#[cfg(not(feature = "v4l"))]
pub fn open_cameras(_paths: &[String], _rig: &Rig) -> Result<Box<dyn FrameSource>, SourceError> {
    Err(SourceError::NoLiveCameras)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_camera_that_keeps_dropping_is_logged_once_per_spell() {
        let mut drops = DropLog::default();
        let logged: usize = (0..500)
            .map(|i| drops.dropped(i, "north", &format!("{i:06}.png: Too many open files")))
            .filter(|&l| l)
            .count();
        assert_eq!(logged, 1, "one line for 500 drops in a minute");
        // Another camera's spell is its own.
        assert!(drops.dropped(500, "south", "gone"));
        // The spell ends once, and the next drop starts a new one.
        assert!(drops.delivered(501, "north"));
        assert!(!drops.delivered(502, "north"));
        assert!(drops.dropped(503, "north", "gone"));
    }
}
