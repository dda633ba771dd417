//! Background training from a frame source.

use rayon::prelude::*;

use super::{BackgroundError, BackgroundModel, CameraBackground, MIN_SPREAD_LEVELS, Method};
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
    let limit = max_frames.unwrap_or(usize::MAX);
    let stride = match (method, source.len_hint()) {
        (Method::Median, Some(n)) => (n as usize).min(limit).div_ceil(MEDIAN_MAX_FRAMES).max(1),
        _ => 1,
    };
    let mut sums: Vec<Vec<[f64; 6]>> = Vec::new();
    let mut kept: Vec<Vec<Vec<u8>>> = vec![Vec::new(); cameras.len()];
    if method == Method::MeanSpread {
        sums = pixels.iter().map(|&n| vec![[0.0; 6]; n]).collect();
    }
    let mut counts = vec![0usize; cameras.len()];
    let mut frames = 0;
    while frames < limit {
        let Some(set) = source.next_set()? else { break };
        frames += 1;
        if method == Method::Median && !(set.index as usize).is_multiple_of(stride) {
            continue;
        }
        for (ci, image) in set.images.into_iter().enumerate() {
            let Some(image) = image else { continue };
            match method {
                Method::MeanSpread => {
                    sums[ci]
                        .par_chunks_mut(4096)
                        .zip(image.as_raw().par_chunks(4096 * 3))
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
                Method::Median => {
                    if kept[ci].len() < MEDIAN_MAX_FRAMES {
                        kept[ci].push(image.into_raw());
                    }
                }
            }
            counts[ci] += 1;
        }
    }
    let mut out = Vec::new();
    for (ci, camera) in cameras.iter().enumerate() {
        if counts[ci] == 0 {
            return Err(BackgroundError::Camera {
                path: camera.name().into(),
                camera: camera.name().to_owned(),
                message: "no frames to train the background from".into(),
            });
        }
        let n = pixels[ci];
        let mut mean = vec![0u8; n * 3];
        let mut spread = vec![0u8; n];
        match method {
            Method::MeanSpread => {
                let k = counts[ci] as f64;
                mean.par_chunks_mut(3)
                    .zip(spread.par_iter_mut())
                    .zip(sums[ci].par_iter())
                    .for_each(|((m, s), a)| {
                        let mut sigma: f64 = 0.0;
                        for c in 0..3 {
                            let mu = a[c] / k;
                            m[c] = mu.round().clamp(0.0, 255.0) as u8;
                            sigma = sigma.max((a[3 + c] / k - mu * mu).max(0.0).sqrt());
                        }
                        *s = spread_level(sigma);
                    });
            }
            Method::Median => {
                let frames = &kept[ci];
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
                            let mut deviations: Vec<u8> =
                                values.iter().map(|v| v.abs_diff(median)).collect();
                            deviations.sort_unstable();
                            sigma =
                                sigma.max(deviations[deviations.len() / 2] as f64 * MAD_TO_SIGMA);
                        }
                        *s = spread_level(sigma);
                    });
            }
        }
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
        frames,
        cameras: out,
    })
}

fn spread_level(sigma: f64) -> u8 {
    sigma.ceil().clamp(MIN_SPREAD_LEVELS as f64, 255.0) as u8
}
