//! Background training from a frame source.

use rayon::prelude::*;

use super::{BackgroundError, BackgroundModel, CameraBackground, MIN_SPREAD_LEVELS, Method};
use crate::files::FileError;
use crate::rig::Rig;
use crate::source::FrameSource;

/// The median trainer keeps at most this many frames per camera, spread evenly over the
/// sequence, to bound memory (a 1088x1920 camera needs 6 MB a frame).
pub const MEDIAN_MAX_FRAMES: usize = 31;

/// Scales a median absolute deviation to a standard deviation for Gaussian noise.
const MAD_TO_SIGMA: f64 = 1.4826;

/// Trains a model from every frame set of `source` (at most `max_frames`).
pub fn train(
    source: &mut dyn FrameSource,
    rig: &Rig,
    method: Method,
    max_frames: Option<usize>,
) -> Result<BackgroundModel, BackgroundError> {
    let cameras = rig.cameras();
    let pixels: Vec<usize> = cameras
        .iter()
        .map(|c| c.width_px() as usize * c.height_px() as usize)
        .collect();
    let seen = accumulate(source, &pixels, method, max_frames)?;
    let mut out = Vec::new();
    for (ci, camera) in cameras.iter().enumerate() {
        if seen.counts[ci] == 0 {
            return Err(BackgroundError::File(FileError::camera(
                camera.name(),
                camera.name().to_owned(),
                "no frames to train the background from".into(),
            )));
        }
        let (mean, spread) = match method {
            Method::MeanSpread => mean_and_spread(&seen.sums[ci], seen.counts[ci]),
            Method::Median => median_and_spread(&seen.kept[ci], pixels[ci]),
        };
        out.push(CameraBackground {
            camera: camera.name().to_owned(),
            width_px: camera.width_px(),
            height_px: camera.height_px(),
            mean,
            spread,
        });
    }
    Ok(BackgroundModel {
        method,
        frames: seen.frames,
        cameras: out,
    })
}

/// What the training frames leave behind, per camera.
struct Seen {
    /// Mean-spread: per pixel, the sums of each channel and of its square.
    sums: Vec<Vec<[f64; 6]>>,
    /// Median: the frames kept (at most [`MEDIAN_MAX_FRAMES`]), raw RGB.
    kept: Vec<Vec<Vec<u8>>>,
    /// Images used per camera.
    counts: Vec<usize>,
    /// Frame sets read.
    frames: usize,
}

/// Reads up to `max_frames` frame sets from `source` into what `method` needs; `pixels`
/// per camera. The median takes every n-th frame so that the kept ones span the source.
fn accumulate(
    source: &mut dyn FrameSource,
    pixels: &[usize],
    method: Method,
    max_frames: Option<usize>,
) -> Result<Seen, BackgroundError> {
    let cameras = pixels.len();
    let limit = max_frames.unwrap_or(usize::MAX);
    let stride = match (method, source.len_hint()) {
        (Method::Median, Some(n)) => (n as usize).min(limit).div_ceil(MEDIAN_MAX_FRAMES).max(1),
        _ => 1,
    };
    let mut seen = Seen {
        sums: Vec::new(),
        kept: vec![Vec::new(); cameras],
        counts: vec![0usize; cameras],
        frames: 0,
    };
    if method == Method::MeanSpread {
        seen.sums = pixels.iter().map(|&n| vec![[0.0; 6]; n]).collect();
    }
    while seen.frames < limit {
        let Some(set) = source.next_set()? else { break };
        seen.frames += 1;
        if method == Method::Median && !(set.index as usize).is_multiple_of(stride) {
            continue;
        }
        for (ci, image) in set.images.into_iter().enumerate() {
            let Some(image) = image else { continue };
            match method {
                Method::MeanSpread => add_to_sums(&mut seen.sums[ci], image.as_raw()),
                Method::Median => {
                    if seen.kept[ci].len() < MEDIAN_MAX_FRAMES {
                        seen.kept[ci].push(image.into_raw());
                    }
                }
            }
            seen.counts[ci] += 1;
        }
    }
    Ok(seen)
}

/// Adds one RGB image to the per-pixel sums of each channel and of its square.
fn add_to_sums(sums: &mut [[f64; 6]], rgb: &[u8]) {
    sums.par_chunks_mut(4096)
        .zip(rgb.par_chunks(4096 * 3))
        .for_each(|(acc, rgb)| {
            for (a, p) in acc.iter_mut().zip(rgb.chunks_exact(3)) {
                for c in 0..3 {
                    let v = p[c] as f64;
                    a[c] += v;
                    a[3 + c] += v * v;
                }
            }
        });
}

/// Per pixel, the rounded mean colour and the spread level of the largest channel's
/// standard deviation, from the sums over `count` images.
fn mean_and_spread(sums: &[[f64; 6]], count: usize) -> (Vec<u8>, Vec<u8>) {
    let n = sums.len();
    let mut mean = vec![0u8; n * 3];
    let mut spread = vec![0u8; n];
    let k = count as f64;
    mean.par_chunks_mut(3)
        .zip(spread.par_iter_mut())
        .zip(sums.par_iter())
        .for_each(|((m, s), a)| {
            let mut sigma: f64 = 0.0;
            for c in 0..3 {
                let mu = a[c] / k;
                m[c] = mu.round().clamp(0.0, 255.0) as u8;
                sigma = sigma.max((a[3 + c] / k - mu * mu).max(0.0).sqrt());
            }
            *s = spread_level(sigma);
        });
    (mean, spread)
}

/// Per pixel of `n`, the median colour of the kept `frames` and the spread level of the
/// largest channel's median absolute deviation (as a standard deviation).
fn median_and_spread(frames: &[Vec<u8>], n: usize) -> (Vec<u8>, Vec<u8>) {
    let mut mean = vec![0u8; n * 3];
    let mut spread = vec![0u8; n];
    mean.par_chunks_mut(3)
        .zip(spread.par_iter_mut())
        .enumerate()
        .for_each(|(p, (m, s))| {
            let mut values = Vec::with_capacity(frames.len());
            let mut sigma: f64 = 0.0;
            for c in 0..3 {
                values.clear();
                values.extend(frames.iter().map(|f| f[p * 3 + c]));
                values.sort_unstable();
                let median = values[values.len() / 2];
                m[c] = median;
                let mut deviations: Vec<u8> = values.iter().map(|v| v.abs_diff(median)).collect();
                deviations.sort_unstable();
                sigma = sigma.max(deviations[deviations.len() / 2] as f64 * MAD_TO_SIGMA);
            }
            *s = spread_level(sigma);
        });
    (mean, spread)
}

fn spread_level(sigma: f64) -> u8 {
    sigma.ceil().clamp(MIN_SPREAD_LEVELS as f64, 255.0) as u8
}
