//! Per-camera video files (`<root>/<camera>.mp4` and the like), decoded by an `ffmpeg`
//! child process per camera that writes raw RGB24 frames to a pipe.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};

use image::RgbImage;

use super::{DEFAULT_FPS, FrameSet, FrameSource, SourceError, VIDEO_EXTENSIONS, assemble};
use crate::files::FileError;
use crate::rig::Rig;

pub struct VideoFiles {
    cameras: Vec<String>,
    drops: super::DropLog,
    streams: Vec<Stream>,
    fps: f64,
    frames_hint: Option<u64>,
    next: u64,
}

struct Stream {
    path: PathBuf,
    width_px: u32,
    height_px: u32,
    child: Child,
    stdout: Option<ChildStdout>,
    done: Option<String>,
}

/// What ffprobe says about a video's first stream.
struct Probe {
    width_px: u32,
    height_px: u32,
    fps: Option<f64>,
    frames: Option<u64>,
}

fn probe(path: &Path, camera: &str) -> Result<Probe, SourceError> {
    let error = |message: String| {
        SourceError::File(FileError::camera(
            path.to_owned(),
            camera.to_owned(),
            message,
        ))
    };
    let output = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-show_entries"])
        .arg("stream=width,height,r_frame_rate,nb_frames")
        .args(["-of", "default=noprint_wrappers=1"])
        .arg(path)
        .output()
        .map_err(|e| {
            error(format!(
                "cannot run ffprobe (install the ffmpeg package): {e}"
            ))
        })?;
    if !output.status.success() {
        return Err(error(format!(
            "ffprobe cannot open the video: {}",
            String::from_utf8_lossy(&output.stderr).trim()
        )));
    }
    let text = String::from_utf8_lossy(&output.stdout);
    let field = |key: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(key).and_then(|v| v.strip_prefix('=')))
            .map(str::trim)
    };
    let dimension = |key: &str| {
        field(key)
            .and_then(|v| v.parse::<u32>().ok())
            .filter(|v| *v > 0)
            .ok_or_else(|| error(format!("ffprobe reports no video {key}")))
    };
    let fps = field("r_frame_rate").and_then(|v| {
        let (n, d) = v.split_once('/')?;
        let (n, d) = (n.parse::<f64>().ok()?, d.parse::<f64>().ok()?);
        (n > 0.0 && d > 0.0).then_some(n / d)
    });
    Ok(Probe {
        width_px: dimension("width")?,
        height_px: dimension("height")?,
        fps,
        frames: field("nb_frames").and_then(|v| v.parse().ok()),
    })
}

impl VideoFiles {
    /// Opens `root/<camera>.<ext>` for every rig camera and starts its decoder. Fails,
    /// naming the file and camera, when a video is missing, cannot be opened, or has a size
    /// other than the calibration's.
    pub fn open(root: &Path, rig: &Rig) -> Result<VideoFiles, SourceError> {
        let mut streams = Vec::new();
        let mut fps = None;
        let mut frames_hint: Option<u64> = None;
        for camera in rig.cameras() {
            let name = camera.name();
            let path = VIDEO_EXTENSIONS
                .iter()
                .map(|e| root.join(format!("{name}.{e}")))
                .find(|p| p.is_file())
                .ok_or_else(|| {
                    SourceError::File(FileError::camera(
                        root.join(format!("{name}.mp4")),
                        name.to_owned(),
                        "no video for this rig camera".into(),
                    ))
                })?;
            let info = probe(&path, name)?;
            if (info.width_px, info.height_px) != (camera.width_px(), camera.height_px()) {
                return Err(SourceError::File(FileError::camera(
                    path,
                    name.to_owned(),
                    format!(
                        "video is {}x{} but the rig calibrates this camera at {}x{}",
                        info.width_px,
                        info.height_px,
                        camera.width_px(),
                        camera.height_px()
                    ),
                )));
            }
            fps = fps.or(info.fps);
            frames_hint = match (frames_hint, info.frames) {
                (Some(a), Some(b)) => Some(a.max(b)),
                (a, b) => a.or(b),
            };
            let mut child = Command::new("ffmpeg")
                .args(["-nostdin", "-v", "error", "-i"])
                .arg(&path)
                .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .map_err(|e| {
                    SourceError::File(FileError::camera(
                        path.clone(),
                        name.to_owned(),
                        format!("cannot start ffmpeg (install the ffmpeg package): {e}"),
                    ))
                })?;
            let stdout = child.stdout.take();
            streams.push(Stream {
                path,
                width_px: info.width_px,
                height_px: info.height_px,
                child,
                stdout,
                done: None,
            });
        }
        Ok(VideoFiles {
            cameras: rig.cameras().iter().map(|c| c.name().to_owned()).collect(),
            drops: Default::default(),
            streams,
            fps: fps.unwrap_or(DEFAULT_FPS),
            frames_hint,
            next: 0,
        })
    }
}

impl Stream {
    fn read_frame(&mut self, index: u64) -> Result<RgbImage, String> {
        if let Some(why) = &self.done {
            return Err(why.clone());
        }
        let Some(stdout) = self.stdout.as_mut() else {
            return Err("decoder has no output pipe".into());
        };
        let mut buffer = vec![0u8; self.width_px as usize * self.height_px as usize * 3];
        match stdout.read_exact(&mut buffer) {
            Ok(()) => RgbImage::from_raw(self.width_px, self.height_px, buffer)
                .ok_or_else(|| "frame buffer has the wrong size".into()),
            Err(e) => {
                self.stdout = None;
                let mut stderr = String::new();
                if let Some(mut pipe) = self.child.stderr.take() {
                    let _ = pipe.read_to_string(&mut stderr);
                }
                let status = self.child.wait().ok();
                let why = if e.kind() == std::io::ErrorKind::UnexpectedEof
                    && status.is_some_and(|s| s.success())
                {
                    format!("{}: ran out after {index} frames", self.path.display())
                } else {
                    format!(
                        "{}: ffmpeg stopped at frame {index}: {}",
                        self.path.display(),
                        stderr.trim().lines().last().unwrap_or(&e.to_string())
                    )
                };
                self.done = Some(why.clone());
                Err(why)
            }
        }
    }
}

impl FrameSource for VideoFiles {
    fn cameras(&self) -> &[String] {
        &self.cameras
    }

    fn next_set(&mut self) -> Result<Option<FrameSet>, SourceError> {
        let index = self.next;
        if self.streams.iter().all(|s| s.done.is_some()) {
            return Ok(None);
        }
        let images: Vec<Result<RgbImage, String>> = self
            .streams
            .iter_mut()
            .map(|s| s.read_frame(index))
            .collect();
        if self.streams.iter().all(|s| s.done.is_some()) {
            return Ok(None);
        }
        self.next += 1;
        assemble(
            index,
            index as f64 / self.fps,
            &self.cameras,
            images,
            &mut self.drops,
        )
        .map(Some)
    }

    fn len_hint(&self) -> Option<u64> {
        self.frames_hint
    }
}

impl Drop for VideoFiles {
    fn drop(&mut self) {
        for stream in &mut self.streams {
            let _ = stream.child.kill();
            let _ = stream.child.wait();
        }
    }
}
