//! Per-camera image folders (`<root>/<camera>/*.png|jpg`); a synth output is this layout
//! under `frames/`.
//!
//! Frames are paired across cameras by the frame number in their file names (the last run
//! of digits: `000123.png`, `cam1_0042.jpg`), so that a file missing from one folder drops
//! that camera from that one frame set instead of shifting it out of step for the rest of
//! the run. Frame set `i` holds the frames numbered `first + i`. Only where some file
//! name carries no number are the folders paired by position in name order (with a
//! warning).

use std::path::{Path, PathBuf};

use image::RgbImage;
use rayon::prelude::*;

use super::{FrameSet, FrameSource, SourceError, assemble};
use crate::files::FileError;
use crate::rig::Rig;

const IMAGE_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];

pub struct ImageFolders {
    cameras: Vec<String>,
    drops: super::DropLog,
    sizes_px: Vec<(u32, u32)>,
    sets: Vec<PairedFiles>,
    fps: f64,
    /// A recording's capture times per frame set index (then indices are the file
    /// numbers, not counted from the first).
    timestamps: Option<std::collections::BTreeMap<u64, f64>>,
    next: usize,
}

/// One frame set's files: its index and each camera's file (`None`: missing).
type PairedFiles = (u64, Vec<Option<PathBuf>>);

/// The frame number in a file name: its stem's last run of ASCII digits.
pub fn frame_number(path: &Path) -> Option<u64> {
    let stem = path.file_stem()?.to_str()?;
    let end = stem.rfind(|c: char| c.is_ascii_digit())? + 1;
    let start = stem[..end]
        .rfind(|c: char| !c.is_ascii_digit())
        .map_or(0, |i| i + 1);
    stem[start..end].parse().ok()
}

/// Pairs the cameras' file lists into frame sets: by frame number where every file has
/// one, by position otherwise. Two files of one camera with the same number are an error.
fn pair(
    root: &Path,
    names: &[String],
    files: Vec<Vec<PathBuf>>,
) -> Result<Vec<PairedFiles>, SourceError> {
    let numbered: Option<Vec<Vec<u64>>> = files
        .iter()
        .map(|list| list.iter().map(|p| frame_number(p)).collect())
        .collect();
    let Some(numbers) = numbered else {
        tracing::warn!(
            "{}: some image names carry no frame number; pairing the cameras' frames by their position in name order",
            root.display()
        );
        let len = files.iter().map(Vec::len).max().unwrap_or(0);
        return Ok((0..len)
            .map(|i| (i as u64, files.iter().map(|f| f.get(i).cloned()).collect()))
            .collect());
    };
    let mut by_number = std::collections::BTreeMap::<u64, Vec<Option<PathBuf>>>::new();
    for (c, (list, numbers)) in files.into_iter().zip(&numbers).enumerate() {
        for (path, &n) in list.into_iter().zip(numbers) {
            let slot = &mut by_number
                .entry(n)
                .or_insert_with(|| vec![None; names.len()])[c];
            if let Some(first) = slot {
                return Err(SourceError::File(FileError::camera(
                    path.clone(),
                    names[c].clone(),
                    format!(
                        "frame number {n} twice: {} and {}",
                        first.display(),
                        path.display()
                    ),
                )));
            }
            *slot = Some(path);
        }
    }
    Ok(by_number.into_iter().collect())
}

/// The largest capture time a recording may hold, in seconds (Unix times are about 2e9).
pub const MAX_TIMESTAMP_S: f64 = 1e12;

/// A recording's `timestamps.csv` (`frame,timestamp_s`): the frame sets it holds and their
/// capture times, which must increase with the frame number.
pub fn read_timestamps(path: &Path) -> Result<std::collections::BTreeMap<u64, f64>, SourceError> {
    let text = std::fs::read_to_string(path).map_err(FileError::read(path))?;
    let mut stamps = std::collections::BTreeMap::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let bad = |why: &str| {
            SourceError::File(FileError::content(
                path.to_owned(),
                format!("line {}: {why}: {line:?}", i + 1),
            ))
        };
        if line.trim().is_empty() {
            continue;
        }
        let (frame, t) = line
            .split_once(',')
            .ok_or_else(|| bad("expected frame,timestamp_s"))?;
        let frame: u64 = frame
            .trim()
            .parse()
            .map_err(|_| bad("not a frame number"))?;
        let t: f64 = t
            .trim()
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite())
            .ok_or_else(|| bad("not a finite time"))?;
        if t.abs() > MAX_TIMESTAMP_S {
            return Err(bad(&format!("a time beyond {MAX_TIMESTAMP_S:e} s")));
        }
        if stamps.insert(frame, (t, i)).is_some() {
            return Err(bad("frame listed twice"));
        }
    }
    let mut previous: Option<(u64, f64)> = None;
    for (&frame, &(t, i)) in &stamps {
        if let Some((before, t0)) = previous
            && t <= t0
        {
            return Err(SourceError::File(FileError::content(
                path.to_owned(),
                format!(
                    "line {}: frame {frame} at {t} s, not after frame {before} at {t0} s",
                    i + 1
                ),
            )));
        }
        previous = Some((frame, t));
    }
    Ok(stamps.into_iter().map(|(f, (t, _))| (f, t)).collect())
}

/// The image files of one folder, sorted by name.
pub fn list_images(dir: &Path) -> Result<Vec<PathBuf>, SourceError> {
    let entries = std::fs::read_dir(dir).map_err(FileError::read(dir))?;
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
        ImageFolders::open_with(root, rig, fps, None)
    }

    /// A recording's frames (`serve --record`): the frame sets its `timestamps` list, with
    /// their recorded indices and capture times.
    pub fn open_recording(
        root: &Path,
        rig: &Rig,
        timestamps: std::collections::BTreeMap<u64, f64>,
    ) -> Result<ImageFolders, SourceError> {
        ImageFolders::open_with(root, rig, super::DEFAULT_FPS, Some(timestamps))
    }

    fn open_with(
        root: &Path,
        rig: &Rig,
        fps: f64,
        timestamps: Option<std::collections::BTreeMap<u64, f64>>,
    ) -> Result<ImageFolders, SourceError> {
        let names: Vec<String> = rig.cameras().iter().map(|c| c.name().to_owned()).collect();
        check_no_extra_folders(root, &names)?;
        let mut files = Vec::new();
        let mut sizes_px = Vec::new();
        for camera in rig.cameras() {
            let dir = root.join(camera.name());
            let camera_error = |message: String| {
                SourceError::File(FileError::camera(
                    dir.clone(),
                    camera.name().to_owned(),
                    message,
                ))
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
            let found = image::image_dimensions(first).map_err(|e| {
                SourceError::File(FileError::camera(
                    first.clone(),
                    camera.name().to_owned(),
                    format!("cannot read image: {e}"),
                ))
            })?;
            if found != size {
                return Err(SourceError::File(FileError::camera(
                    first.clone(),
                    camera.name().to_owned(),
                    format!(
                        "image is {}x{} but the rig calibrates this camera at {}x{}",
                        found.0, found.1, size.0, size.1
                    ),
                )));
            }
            files.push(list);
            sizes_px.push(size);
        }
        let mut sets = pair(root, &names, files)?;
        match &timestamps {
            // A set whose time was never written was cut short.
            Some(stamps) => sets.retain(|(n, _)| stamps.contains_key(n)),
            None => {
                let first = sets.first().map_or(0, |(n, _)| *n);
                for (n, _) in &mut sets {
                    *n -= first;
                }
            }
        }
        Ok(ImageFolders {
            cameras: names,
            drops: Default::default(),
            sizes_px,
            sets,
            fps,
            timestamps,
            next: 0,
        })
    }
}

fn check_no_extra_folders(root: &Path, names: &[String]) -> Result<(), SourceError> {
    let entries = std::fs::read_dir(root).map_err(FileError::read(root))?;
    let mut extra: Vec<String> = entries
        .flatten()
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !names.contains(n))
        .collect();
    extra.sort();
    if !extra.is_empty() {
        return Err(SourceError::File(FileError::content(
            root.to_owned(),
            format!(
                "has camera folders {extra:?} that the rig does not have (rig cameras: {names:?})"
            ),
        )));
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
        let Some((index, paths)) = self.sets.get(self.next) else {
            return Ok(None);
        };
        self.next += 1;
        let index = *index;
        let timestamp_s = self.timestamp_of(index);
        let images: Vec<Result<RgbImage, String>> = paths
            .par_iter()
            .zip(&self.sizes_px)
            .map(|(path, size)| match path {
                Some(path) => load(path, *size),
                None => Err(format!("no image for frame set {index} in its folder")),
            })
            .collect();
        assemble(index, timestamp_s, &self.cameras, images, &mut self.drops).map(Some)
    }

    fn len_hint(&self) -> Option<u64> {
        Some(self.sets.len() as u64)
    }

    fn skip_until(&mut self, timestamp_s: f64) -> u64 {
        let start = self.next;
        while let Some(&(index, _)) = self.sets.get(self.next)
            && self.timestamp_of(index) < timestamp_s
        {
            self.next += 1;
        }
        (self.next - start) as u64
    }

    fn keep_only(&mut self, keep: &[String]) -> bool {
        let kept: Vec<bool> = self.cameras.iter().map(|c| keep.contains(c)).collect();
        for (_, paths) in &mut self.sets {
            retain_kept(paths, &kept);
        }
        retain_kept(&mut self.sizes_px, &kept);
        retain_kept(&mut self.cameras, &kept);
        true
    }
}

/// Keeps the entries of `v` whose `kept` flag is set.
fn retain_kept<T>(v: &mut Vec<T>, kept: &[bool]) {
    let mut k = kept.iter();
    v.retain(|_| k.next().copied().unwrap_or(false));
}

impl ImageFolders {
    fn timestamp_of(&self, index: u64) -> f64 {
        match &self.timestamps {
            Some(stamps) => stamps.get(&index).copied().unwrap_or(0.0),
            None => index as f64 / self.fps,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recording_timestamps_must_be_finite_and_increase() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("timestamps.csv");
        let read = |body: &str| {
            std::fs::write(&path, format!("frame,timestamp_s\n{body}")).unwrap();
            read_timestamps(&path).map_err(|e| e.to_string())
        };
        let good = read("0,0.0\n2,0.08\n1,0.04\n").unwrap();
        assert_eq!(
            good.into_iter().collect::<Vec<_>>(),
            [(0, 0.0), (1, 0.04), (2, 0.08)]
        );
        for (body, says) in [
            ("0,0.0\n1,1e300\n", "line 3: a time beyond"),
            ("0,0.0\n1,inf\n", "line 3: not a finite time"),
            (
                "0,0.5\n1,0.25\n",
                "line 3: frame 1 at 0.25 s, not after frame 0 at 0.5 s",
            ),
            ("0,0.5\n1,0.5\n", "not after frame 0"),
            ("0,0.0\n0,0.1\n", "frame listed twice"),
        ] {
            let e = read(body).unwrap_err();
            assert!(
                e.contains(says) && e.contains("timestamps.csv"),
                "{body}: {e}"
            );
        }
    }

    #[test]
    fn frame_numbers_are_the_last_digits_of_the_stem() {
        for (name, n) in [
            ("000123.png", Some(123)),
            ("cam1_0042.jpg", Some(42)),
            ("frame12-a.png", Some(12)),
            ("still.png", None),
        ] {
            assert_eq!(frame_number(Path::new(name)), n, "{name}");
        }
    }
}
