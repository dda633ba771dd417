//! What a run writes: `tracks.csv` (the `frame,id,x,y,z` format that `eval` reads), one
//! JSON object per frame set, overlay PNGs, and occupancy heat maps (in [`crate::detect`]).
//! Every writer flushes after each frame set, so a run that stops early keeps everything
//! up to its last complete frame set.

mod occupancy;
mod overlay;
pub mod plot;
pub mod recording;

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use std::collections::BTreeMap;

use serde::Serialize;

pub use occupancy::write_occupancy_png;
pub use overlay::{TruthMark, render_overlay, render_overlay_with_truth};

/// How overlay frames are encoded.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum ImageFormat {
    /// Lossless PNG.
    #[default]
    Png,
    /// JPEG at quality 85: about a tenth of the PNG's size.
    Jpeg,
}

impl ImageFormat {
    pub fn extension(self) -> &'static str {
        match self {
            ImageFormat::Png => "png",
            ImageFormat::Jpeg => "jpg",
        }
    }

    /// Writes `image` to `path` in this format.
    pub fn save(self, image: &image::RgbImage, path: &Path) -> Result<(), OutputError> {
        let io = |e: image::ImageError| FileError::write_other(path, e);
        match self {
            ImageFormat::Png => image.save(path).map_err(io),
            ImageFormat::Jpeg => {
                let mut out = create(path)?;
                image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 85)
                    .encode_image(image)
                    .map_err(io)?;
                out.flush().map_err(FileError::write(path))
            }
        }
    }
}

use crate::eval::TrackFormat;
use crate::files::FileError;
use crate::track::{BackgroundState, Removal, StageTimes, StepReport, Tracker};

/// What output returns when a file cannot be written.
pub type OutputError = crate::files::FileError;

fn create(path: &Path) -> Result<BufWriter<File>, OutputError> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(FileError::write(parent))?;
    }
    File::create(path)
        .map(BufWriter::new)
        .map_err(FileError::write(path))
}

/// Streams `tracks.csv`.
pub struct TracksWriter {
    path: PathBuf,
    out: BufWriter<File>,
    format: TrackFormat,
}

impl TracksWriter {
    /// A `frame,id,x,y,z` CSV.
    pub fn create(path: &Path) -> Result<TracksWriter, OutputError> {
        Self::create_as(path, TrackFormat::Csv)
    }

    pub fn create_as(path: &Path, format: TrackFormat) -> Result<TracksWriter, OutputError> {
        let mut out = create(path)?;
        if let Some(header) = format.header() {
            writeln!(out, "{header}").map_err(FileError::write(path))?;
        }
        Ok(TracksWriter {
            path: path.to_owned(),
            out,
            format,
        })
    }

    /// Appends the reported targets of frame `index` and flushes.
    pub fn write(&mut self, index: u64, tracker: &Tracker) -> Result<(), OutputError> {
        let result = (|| {
            for t in tracker.reported_targets() {
                writeln!(self.out, "{}", self.format.row(index, t.id, t.position_m))?;
            }
            self.out.flush()
        })();
        result.map_err(FileError::write(&self.path))
    }
}

/// One target in a frame record.
#[derive(Debug, Serialize)]
pub struct TargetRecord {
    pub id: u64,
    pub position_m: [f64; 3],
    pub velocity_m_s: [f64; 3],
    pub visible_cameras: Vec<String>,
    /// Best particle likelihood this frame; 0 while coasting.
    pub likelihood: f64,
    /// The best particle's mean Bhattacharyya coefficient and foreground fraction.
    pub bhattacharyya: f32,
    pub fill: f32,
    /// Foreground only this target explains, in its best visible camera.
    pub support: f64,
    pub coasting: bool,
    pub particles: usize,
    /// Per cue in use, the best particle's mean score over its cameras in [0, 1]
    /// (colour: its Bhattacharyya coefficient); a cue that could not judge the target this
    /// frame set is left out.
    pub cues: BTreeMap<String, f32>,
}

/// One frame set's JSON record.
#[derive(Debug, Serialize)]
pub struct FrameRecord {
    pub frame: u64,
    #[serde(serialize_with = "crate::link::protocol::microseconds")]
    pub timestamp_s: f64,
    pub cameras: Vec<String>,
    pub targets: Vec<TargetRecord>,
    /// This frame set's detections (before confirmation): ground point and occupancy.
    pub detections: Vec<DetectionRecord>,
    pub registered: Vec<u64>,
    pub removed: Vec<RemovedRecord>,
    /// Registrations of this frame set (also in `registered`) that took back the ID of a
    /// target lost or gone out of the area: its ID, the colour models' mean Bhattacharyya
    /// coefficient against the departed one's, the seconds and metres since.
    pub reidentified: Vec<crate::track::Reidentified>,
    /// Pairs of targets that traded identities after a close pass (their filters had come
    /// out on each other's person).
    pub swapped: Vec<[u64; 2]>,
    /// Per camera of the rig: the R, G, B gains of its frame's light against its
    /// background model (1 = as trained), by which the background is scaled; `null` for
    /// a camera that delivered no frame in this set.
    pub light: BTreeMap<String, Option<[f64; 3]>>,
    /// With adaptive fusion, per camera and cue: the class of its latest rating (`null`
    /// before the first) and the weight it has now (0: dropped there). Empty without.
    pub ratings: crate::rating::CueWeights,
    /// Per camera of the rig: what keeping its background model up to date did in this
    /// frame set, and where light was followed locally; `null` for a camera that
    /// delivered no frame (or that a camera node segments).
    pub background: BTreeMap<String, Option<BackgroundState>>,
    /// Per camera of the rig: its state (ok, degraded, drifted, lost) and its agreement
    /// with the others about where the people stand.
    pub camera_health: BTreeMap<String, crate::track::CameraHealth>,
    pub stages_ms: StageTimes,
}

#[derive(Debug, Serialize)]
pub struct DetectionRecord {
    pub position_m: [f64; 2],
    pub occupancy: f64,
}

#[derive(Debug, Serialize)]
pub struct RemovedRecord {
    pub id: u64,
    pub reason: Removal,
}

impl FrameRecord {
    pub fn new(report: &StepReport, tracker: &Tracker) -> FrameRecord {
        let names: Vec<String> = tracker
            .rig()
            .cameras()
            .iter()
            .map(|c| c.name().to_owned())
            .collect();
        FrameRecord {
            camera_health: names.iter().cloned().zip(tracker.camera_health()).collect(),
            ratings: tracker.ratings_by_camera(),
            light: names
                .iter()
                .zip(tracker.lights().iter().zip(tracker.segmentations()))
                .map(|(n, (l, s))| (n.clone(), s.as_ref().map(|_| l.factors())))
                .collect(),
            frame: report.index,
            timestamp_s: report.timestamp_s,
            cameras: names
                .iter()
                .zip(tracker.segmentations())
                .filter(|(_, s)| s.is_some())
                .map(|(n, _)| n.clone())
                .collect(),
            targets: tracker
                .reported_targets()
                .map(|t| TargetRecord {
                    id: t.id,
                    position_m: t.position_m.to_array(),
                    velocity_m_s: t.velocity_m_s.to_array(),
                    visible_cameras: names
                        .iter()
                        .zip(&t.visible)
                        .filter(|(_, v)| **v)
                        .map(|(n, _)| n.clone())
                        .collect(),
                    likelihood: t.likelihood,
                    bhattacharyya: t.bhattacharyya,
                    fill: t.fill,
                    support: t.support,
                    coasting: t.is_coasting(),
                    particles: t.filter.particles.len(),
                    cues: t
                        .cue_scores
                        .iter()
                        .map(|(c, v)| (c.to_string(), *v))
                        .collect(),
                })
                .collect(),
            detections: report
                .detections
                .iter()
                .map(|d| DetectionRecord {
                    position_m: d.position_m.to_array(),
                    occupancy: d.occupancy,
                })
                .collect(),
            registered: report.registered.clone(),
            removed: report
                .removed
                .iter()
                .map(|&(id, reason)| RemovedRecord { id, reason })
                .collect(),
            reidentified: report.reidentified.clone(),
            swapped: report.swapped.iter().map(|&(a, b)| [a, b]).collect(),
            background: names
                .iter()
                .cloned()
                .zip(tracker.background_states())
                .collect(),
            stages_ms: report.stage_ms,
        }
    }
}

/// Streams JSON lines, one [`FrameRecord`] per frame set.
pub struct JsonWriter {
    path: PathBuf,
    out: BufWriter<File>,
}

impl JsonWriter {
    pub fn create(path: &Path) -> Result<JsonWriter, OutputError> {
        Ok(JsonWriter {
            path: path.to_owned(),
            out: create(path)?,
        })
    }

    pub fn write(&mut self, record: &FrameRecord) -> Result<(), OutputError> {
        let result = (|| {
            serde_json::to_writer(&mut self.out, record)?;
            writeln!(self.out)?;
            self.out.flush()
        })();
        result.map_err(FileError::write(&self.path))
    }
}
