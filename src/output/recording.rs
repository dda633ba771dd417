//! A recording of a `serve` run (`serve --record DIR`), for diagnosing afterwards what the
//! tracker saw and did: every frame set the tracker took, as it took it, and what it wrote.
//!
//! Layout (a synth output's, so every command that reads inputs reads it):
//!
//! - `frames/<camera>/<index>.png`: each frame, lossless, named by its frame set index; a
//!   camera missing from a set has no file there;
//! - `timestamps.csv`: `frame,timestamp_s`, each frame set's capture time;
//! - `rig.toml`, `background/` (the model in use at the start), `tracker.toml` (the
//!   tracker's config) and `recording.toml` (seed, backend, the frame sets at which a
//!   background trained from the GUI was swapped in, and SHA-256 checksums of the rig,
//!   the config and the background, which a replay checks);
//! - `tracks.csv`: the tracker's output as it ran.
//!
//! `cuetrack run --input DIR` takes the rig, background, config and seed from the
//! recording and writes the same tracks, byte for byte. The frames are encoded on a thread
//! of their own (PNG, fast compression, the cameras in parallel), so that recording costs
//! the tracking thread a hand-over, not an encoding.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc;
use std::thread::JoinHandle;

use image::RgbImage;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{OutputError, TracksWriter};
use crate::background::BackgroundModel;
use crate::files::FileError;
use crate::rig::Rig;
use crate::track::{Tracker, TrackerConfig};

/// The recording's own file, and what `run` takes from it.
pub const MANIFEST: &str = "recording.toml";
/// Frame sets waiting to be written before the tracker waits for the writer.
const QUEUE_SETS: usize = 16;

/// `recording.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingManifest {
    /// The tracker's seed.
    pub seed: u64,
    /// The backend the tracker ran on (cpu or gpu: they write the same tracks).
    pub backend: String,
    /// Frame sets from which a background trained from the GUI was in use (a replay
    /// keeps the first background throughout, so its tracks may differ from there on).
    #[serde(default)]
    pub retrained_at: Vec<u64>,
    /// Frame sets at which a looping input started over and the tracker with it (a
    /// replay starts its tracker afresh there too).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub restarted_at: Vec<u64>,
    /// SHA-256 of what a replay takes from the recording, as written (absent from
    /// recordings made before they were kept).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checksums: Option<Checksums>,
}

/// What a replay takes from a recording, fingerprinted: `sha256:HEX` of `rig.toml` and
/// `tracker.toml` (what `sha256sum` prints), and of the `background/` folder (its files in
/// name order, each as its relative path, a zero byte, its length and its bytes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Checksums {
    pub rig_toml: String,
    pub tracker_toml: String,
    pub background: String,
}

/// Which of a recording's files a replay reads (a flag that names another file skips
/// the recording's).
#[derive(Debug, Clone, Copy)]
pub struct Replayed {
    pub rig: bool,
    pub tracker: bool,
    pub background: bool,
}

impl Checksums {
    /// The checksums of the recording in `dir` as its files are now.
    pub fn of(dir: &Path) -> Result<Checksums, String> {
        Ok(Checksums {
            rig_toml: file_sha256(&dir.join("rig.toml"))?,
            tracker_toml: file_sha256(&dir.join("tracker.toml"))?,
            background: folder_sha256(&dir.join("background"))?,
        })
    }
}

fn hex(digest: &[u8]) -> String {
    let mut s = String::with_capacity(7 + digest.len() * 2);
    s.push_str("sha256:");
    for b in digest {
        s.push_str(&format!("{b:02x}"));
    }
    s
}

fn file_sha256(path: &Path) -> Result<String, String> {
    use sha2::Digest;
    let bytes = std::fs::read(path).map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    Ok(hex(&sha2::Sha256::digest(&bytes)))
}

fn folder_sha256(dir: &Path) -> Result<String, String> {
    use sha2::Digest;
    let mut files = Vec::new();
    let mut folders = vec![dir.to_path_buf()];
    while let Some(folder) = folders.pop() {
        let entries = std::fs::read_dir(&folder)
            .map_err(|e| format!("{}: cannot read: {e}", folder.display()))?;
        for entry in entries {
            let path = entry
                .map_err(|e| format!("{}: cannot read: {e}", folder.display()))?
                .path();
            if path.is_dir() {
                folders.push(path);
            } else {
                files.push(path);
            }
        }
    }
    files.sort();
    let mut hasher = sha2::Sha256::new();
    for path in files {
        let relative = path.strip_prefix(dir).unwrap_or(&path);
        let bytes =
            std::fs::read(&path).map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        hasher.update(relative.to_string_lossy().as_bytes());
        hasher.update([0]);
        hasher.update((bytes.len() as u64).to_le_bytes());
        hasher.update(&bytes);
    }
    Ok(hex(&hasher.finalize()))
}

impl RecordingManifest {
    pub fn load(dir: &Path) -> Result<Option<RecordingManifest>, String> {
        let path = dir.join(MANIFEST);
        if !path.is_file() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path)
            .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        toml::from_str(&text)
            .map(Some)
            .map_err(|e| format!("{}: {e}", path.display()))
    }

    /// What of the recording in `dir` has changed since it was recorded, among the files a
    /// replay reads: one line per file; empty where nothing has (or the recording keeps no
    /// checksums).
    pub fn changed(&self, dir: &Path, replayed: Replayed) -> Vec<String> {
        let Some(recorded) = &self.checksums else {
            return Vec::new();
        };
        let now = match Checksums::of(dir) {
            Ok(now) => now,
            Err(e) => return vec![e],
        };
        [
            (replayed.rig, "rig.toml", &recorded.rig_toml, &now.rig_toml),
            (
                replayed.tracker,
                "tracker.toml",
                &recorded.tracker_toml,
                &now.tracker_toml,
            ),
            (
                replayed.background,
                "background/",
                &recorded.background,
                &now.background,
            ),
        ]
        .into_iter()
        .filter(|(read, _, was, is)| *read && was != is)
        .map(|(_, name, was, is)| {
            format!(
                "{} has changed since it was recorded ({is}, recorded {was})",
                dir.join(name).display()
            )
        })
        .collect()
    }
}

type Frames = (u64, f64, Vec<Option<Arc<RgbImage>>>);

pub struct Recorder {
    dir: PathBuf,
    manifest: RecordingManifest,
    frames: Option<mpsc::SyncSender<Frames>>,
    writer: Option<JoinHandle<Result<u64, OutputError>>>,
    tracks: TracksWriter,
}

fn io_error(path: &Path) -> impl Fn(std::io::Error) -> OutputError + '_ {
    move |source| FileError::write(path)(source)
}

fn other(path: &Path, message: String) -> OutputError {
    FileError::write_other(path, message)
}

impl Recorder {
    /// Starts a recording in `dir`, which must not exist or be empty.
    pub fn create(
        dir: &Path,
        rig: &Rig,
        background: &BackgroundModel,
        config: &TrackerConfig,
        seed: u64,
        backend: &str,
    ) -> Result<Recorder, OutputError> {
        if dir.exists() {
            let mut entries = std::fs::read_dir(dir).map_err(io_error(dir))?;
            if entries.next().is_some() {
                return Err(other(
                    dir,
                    "is not empty; a recording needs a new or empty folder".into(),
                ));
            }
        }
        std::fs::create_dir_all(dir).map_err(io_error(dir))?;
        let rig_path = dir.join("rig.toml");
        rig.save(&rig_path)
            .map_err(|e| other(&rig_path, e.to_string()))?;
        let background_dir = dir.join("background");
        background
            .save(&background_dir)
            .map_err(|e| other(&background_dir, e.to_string()))?;
        let config_path = dir.join("tracker.toml");
        let text = toml::to_string(config).map_err(|e| other(&config_path, e.to_string()))?;
        std::fs::write(&config_path, text).map_err(io_error(&config_path))?;
        let manifest = RecordingManifest {
            seed,
            backend: backend.to_string(),
            retrained_at: Vec::new(),
            restarted_at: Vec::new(),
            checksums: Some(Checksums::of(dir).map_err(|e| other(dir, e))?),
        };
        let recorder_dir = dir.to_owned();
        write_manifest(&recorder_dir, &manifest)?;
        let cameras: Vec<PathBuf> = rig
            .cameras()
            .iter()
            .map(|c| dir.join("frames").join(c.name()))
            .collect();
        for c in &cameras {
            std::fs::create_dir_all(c).map_err(io_error(c))?;
        }
        let stamps_path = dir.join("timestamps.csv");
        let mut stamps =
            BufWriter::new(File::create(&stamps_path).map_err(io_error(&stamps_path))?);
        writeln!(stamps, "frame,timestamp_s").map_err(io_error(&stamps_path))?;
        let (frames, rx) = mpsc::sync_channel::<Frames>(QUEUE_SETS);
        let writer = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                let mut written = 0;
                for (index, timestamp_s, images) in rx {
                    cameras.par_iter().zip(&images).try_for_each(
                        |(folder, image)| match image {
                            Some(image) => {
                                write_png(&folder.join(format!("{index:06}.png")), image)
                            }
                            None => Ok(()),
                        },
                    )?;
                    // Written after the frames: a recording cut short lists only whole sets.
                    writeln!(stamps, "{index},{timestamp_s:?}")
                        .and_then(|()| stamps.flush())
                        .map_err(io_error(&stamps_path))?;
                    written += 1;
                }
                Ok(written)
            })
            .map_err(io_error(dir))?;
        let tracks = TracksWriter::create(&dir.join("tracks.csv"))?;
        Ok(Recorder {
            dir: recorder_dir,
            manifest,
            frames: Some(frames),
            writer: Some(writer),
            tracks,
        })
    }

    /// Records frame set `index` as the tracker took it, then its tracks.
    pub fn record(
        &mut self,
        index: u64,
        timestamp_s: f64,
        images: &[Option<Arc<RgbImage>>],
        tracker: &Tracker,
    ) -> Result<(), OutputError> {
        let sent = self
            .frames
            .as_ref()
            .is_some_and(|f| f.send((index, timestamp_s, images.to_vec())).is_ok());
        if !sent {
            // The writer stopped: its error says why.
            return Err(self
                .finish_writer()
                .err()
                .unwrap_or_else(|| other(&self.dir, "the frame writer stopped".into())));
        }
        self.tracks.write(index, tracker)
    }

    /// At frame set `index` the looping input started over, and the tracker with it.
    pub fn restarted(&mut self, index: u64) -> Result<(), OutputError> {
        self.manifest.restarted_at.push(index);
        write_manifest(&self.dir, &self.manifest)
    }

    /// From frame set `index` on, the tracker uses a background trained while running.
    pub fn retrained(&mut self, index: u64) -> Result<(), OutputError> {
        self.manifest.retrained_at.push(index);
        write_manifest(&self.dir, &self.manifest)
    }

    fn finish_writer(&mut self) -> Result<u64, OutputError> {
        self.frames = None;
        match self.writer.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(other(&self.dir, "the frame writer panicked".into())),
            None => Ok(0),
        }
    }

    /// Waits for every frame to be written; returns how many frame sets were.
    pub fn finish(mut self) -> Result<u64, OutputError> {
        self.finish_writer()
    }
}

fn write_manifest(dir: &Path, manifest: &RecordingManifest) -> Result<(), OutputError> {
    let path = dir.join(MANIFEST);
    let text = toml::to_string(manifest).map_err(|e| other(&path, e.to_string()))?;
    std::fs::write(&path, text).map_err(io_error(&path))
}

fn write_png(path: &Path, image: &RgbImage) -> Result<(), OutputError> {
    let file = BufWriter::new(File::create(path).map_err(io_error(path))?);
    let encoder = PngEncoder::new_with_quality(file, CompressionType::Fast, FilterType::Sub);
    image
        .write_with_encoder(encoder)
        .map_err(|e| other(path, format!("cannot encode PNG: {e}")))
}
