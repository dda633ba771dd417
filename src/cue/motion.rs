//! The motion-history cue (Bobick & Davis): per camera a motion-history image, and per
//! hypothesis how much more recent motion its region holds than its surroundings.
//!
//! The image is taken at half resolution (pyramid level 1, see [`crate::features`]): where
//! the grey level changed by more than [`MotionParams::diff_levels`] since the previous
//! frame a pixel is set to [`TAU`]; elsewhere it decays by `TAU / duration_frames` per
//! frame. A hypothesis's score is `d_in / (d_in + d_ring)`, the motion density (mean
//! history) inside its region's span against that of a ring around it (the span widened by
//! half its width on each side and an eighth of its height above and below), both from one
//! integral image: 8 lookups whatever the box's size.
//!
//! A person standing still makes no motion, which is no evidence against them: where the
//! window around a target's estimate holds less than [`MotionParams::min_evidence`] of the
//! largest history, the cue makes no reference there, and that camera does not weigh its
//! hypotheses (a neutral likelihood, not a low one).

use super::images::{CameraImages, FeedImage, FeedStore};
use super::{
    CameraFrames, Cue, CueName, Model, Reference, ReferenceAt, SCORE_SCALE, check_image_size,
    gaussian_likelihood,
};
use crate::occlusion::{Region, Span};
use crate::segment::Segmentation;
use multiversion::multiversion;

/// The history of a pixel that just moved.
pub const TAU: u8 = 255;
/// The pyramid level the history is kept at (half resolution).
pub const LEVEL: usize = 1;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotionParams {
    /// Fusion weight.
    pub weight: f64,
    /// Variance of the Gaussian in the distance `sqrt(1 - score)` (see [`super::gaussian_likelihood`]).
    pub lambda: f64,
    /// A grey-level change above this (of 255) between frames is motion.
    pub diff_levels: u8,
    /// How many frames a motion stays in the history.
    pub duration_frames: u32,
    /// Least mean history (a fraction of [`TAU`]) around a target for the cue to judge it.
    pub min_evidence: f64,
}

impl Default for MotionParams {
    fn default() -> Self {
        MotionParams {
            weight: 1.0,
            lambda: 0.15,
            diff_levels: 15,
            duration_frames: 6,
            min_evidence: 0.03,
        }
    }
}

/// One camera's motion history.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct MotionImage {
    pub width_px: u32,
    pub height_px: u32,
    pub history: Vec<u8>,
    /// Integral image of `history`, `(width + 1) x (height + 1)`.
    #[serde(skip)]
    pub integral: Vec<u32>,
    /// Pixels whose level changed by more than the threshold in the last frame, and the
    /// mean absolute change (of 255): the quality features.
    pub changed_fraction: f32,
    pub mean_change: f32,
}

impl FeedImage for MotionImage {
    fn check(&self, image_px: (u32, u32)) -> Result<(), String> {
        let (width_px, height_px) = (self.width_px, self.height_px);
        check_image_size(width_px, height_px, image_px)?;
        if self.history.len() as u64 != width_px as u64 * height_px as u64 {
            return Err(format!(
                "{} history pixels for {width_px}x{height_px}",
                self.history.len()
            ));
        }
        Ok(())
    }

    fn complete(&mut self) {
        integrate(self);
    }
}

/// `update_history`: one frame's step of the motion history from the previous and the
/// current grey image (`previous: None`: the history is cleared).
#[multiversion(targets("x86_64+avx2"))]
pub fn update_history(
    previous: Option<&[u8]>,
    current: &[u8],
    w: u32,
    h: u32,
    params: &MotionParams,
    out: &mut MotionImage,
) {
    let n = (w * h) as usize;
    if (out.width_px, out.height_px) != (w, h) || out.history.len() != n {
        out.width_px = w;
        out.height_px = h;
        out.history.clear();
        out.history.resize(n, 0);
    }
    let Some(previous) = previous else {
        out.history.fill(0);
        out.changed_fraction = 0.0;
        out.mean_change = 0.0;
        return;
    };
    let decay = decay(params);
    let (mut changed, mut change) = (0u64, 0u64);
    for ((m, &a), &b) in out.history.iter_mut().zip(previous).zip(current) {
        let d = a.abs_diff(b);
        change += d as u64;
        if d > params.diff_levels {
            *m = TAU;
            changed += 1;
        } else {
            *m = m.saturating_sub(decay);
        }
    }
    out.changed_fraction = (changed as f64 / n.max(1) as f64) as f32;
    out.mean_change = (change as f64 / n.max(1) as f64 / 255.0) as f32;
}

/// What a pixel's history loses per frame without motion: `TAU / duration_frames`, rounded
/// up.
pub fn decay(params: &MotionParams) -> u8 {
    (TAU as u32)
        .div_ceil(params.duration_frames.max(1))
        .min(255) as u8
}

/// `integrate`: the integral image of the history.
#[multiversion(targets("x86_64+avx2"))]
pub fn integrate(image: &mut MotionImage) {
    let (w, h) = (image.width_px as usize, image.height_px as usize);
    crate::segment::integral_image(&image.history, w, h, u32::from, &mut image.integral);
}

impl MotionImage {
    /// The history summed over a span of full-resolution pixels, and that span's area at
    /// this image's level.
    fn sum(&self, span: &Span) -> (u64, u64) {
        let u0 = (span.u0 >> LEVEL).min(self.width_px);
        let u1 = span.u1.div_ceil(2).min(self.width_px);
        let v0 = (span.v0 >> LEVEL).min(self.height_px);
        let v1 = span.v1.div_ceil(2).min(self.height_px);
        if u1 <= u0 || v1 <= v0 {
            return (0, 0);
        }
        let w = self.width_px as usize + 1;
        let at = |u: u32, v: u32| self.integral[v as usize * w + u as usize] as u64;
        let s = at(u1, v1) + at(u0, v0) - at(u1, v0) - at(u0, v1);
        (s, (u1 - u0) as u64 * (v1 - v0) as u64)
    }
}

/// The span and the ring window around it.
fn window(span: &Span) -> Span {
    let (w, h) = (span.u1 - span.u0, span.v1 - span.v0);
    Span {
        u0: span.u0.saturating_sub(w / 2),
        u1: span.u1 + w / 2,
        v0: span.v0.saturating_sub(h / 8),
        v1: span.v1 + h / 8,
    }
}

/// `contrast`: a region's motion density against its ring's, as a 16-bit fraction (0 where
/// neither holds any motion).
pub fn contrast(image: &MotionImage, region: &Region) -> u32 {
    let (inside, a_in) = image.sum(&region.span);
    let (all, a_all) = image.sum(&window(&region.span));
    let (ring, a_ring) = (all.saturating_sub(inside), a_all.saturating_sub(a_in));
    if a_in == 0 {
        return 0;
    }
    // d_in / (d_in + d_ring) = inside * a_ring / (inside * a_ring + ring * a_in); no
    // motion at all is 0 (whether the cue judges a target is its reference's question).
    let (num, other) = (inside * a_ring.max(1), ring * a_in);
    if num + other == 0 {
        return 0;
    }
    ((num as u128 * SCORE_SCALE as u128) / (num + other) as u128) as u32
}

/// One camera's step of [`Cue::prepare`]: `image` rewritten from its frame state.
fn prepare_camera(image: &mut MotionImage, frames: &CameraFrames, params: &MotionParams) {
    let grey = &frames.current.levels[LEVEL];
    let previous = frames
        .previous
        .as_ref()
        .map(|p| &p.levels[LEVEL].pixels[..]);
    update_history(
        previous,
        &grey.pixels,
        grey.width_px,
        grey.height_px,
        params,
        image,
    );
    integrate(image);
}

/// The motion-history cue of a rig.
pub struct Motion {
    params: MotionParams,
    cameras: CameraImages<MotionImage>,
}

impl Motion {
    pub fn new(params: MotionParams, cameras: usize) -> Motion {
        Motion {
            params,
            cameras: CameraImages::new(cameras),
        }
    }

    pub fn image(&self, camera: usize) -> Option<&MotionImage> {
        self.cameras.get(camera)
    }
}

impl Cue for Motion {
    fn name(&self) -> CueName {
        CueName::Motion
    }

    fn prepare(&mut self, frames: &[Option<CameraFrames>]) {
        let params = &self.params;
        self.cameras.prepare(frames, |image, frames| {
            prepare_camera(image, frames, params)
        });
    }

    fn model(&self, _camera: usize, _region: &Region, _seg: &Segmentation) -> Option<Model> {
        None
    }

    fn feed_images(&self) -> Option<&dyn FeedStore> {
        Some(&self.cameras)
    }

    fn feed_images_mut(&mut self) -> Option<&mut dyn FeedStore> {
        Some(&mut self.cameras)
    }

    fn needs_model(&self) -> bool {
        false
    }

    fn reference(&self, at: &ReferenceAt<'_>) -> Option<Reference> {
        let ReferenceAt { camera, region, .. } = *at;
        let image = self.image(camera)?;
        let (sum, area) = image.sum(&window(&region.span));
        let evidence = sum as f64 / (area.max(1) as f64 * TAU as f64);
        (evidence >= self.params.min_evidence).then(|| Reference {
            data: Vec::new(),
            weight_q10: 1024,
        })
    }

    fn score(&self, camera: usize, region: &Region, _reference: &Reference) -> u32 {
        self.image(camera).map(|i| contrast(i, region)).unwrap_or(0)
    }

    fn likelihood(&self, mean_q16: u32) -> f64 {
        gaussian_likelihood(mean_q16, self.params.lambda)
    }

    /// The changed-pixel fraction and the mean absolute frame difference.
    fn quality(&self, camera: usize, _frames: &CameraFrames) -> Vec<f32> {
        self.image(camera)
            .map(|i| vec![i.changed_fraction, i.mean_change])
            .unwrap_or_else(|| vec![0.0, 0.0])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn region(u0: u32, u1: u32, v0: u32, v1: u32) -> Region {
        Region::of_span(u0, u1, v0, v1)
    }

    fn frame(w: u32, h: u32, x: u32) -> Vec<u8> {
        (0..h)
            .flat_map(|v| {
                (0..w).map(move |u| {
                    // A striped blob: its inside changes as it moves, not only its edges.
                    let on = (x..x + 10).contains(&u) && (10..50).contains(&v);
                    if on {
                        120 + 100 * ((u - x) % 2) as u8
                    } else {
                        50
                    }
                })
            })
            .collect()
    }

    #[test]
    fn a_moving_blob_scores_high_on_it_and_low_beside_it() {
        let (w, h) = (81u32, 61u32);
        let params = MotionParams::default();
        let mut image = MotionImage::default();
        for x in [20, 22, 24, 26] {
            let prev = frame(w, h, x - 2);
            update_history(Some(&prev), &frame(w, h, x), w, h, &params, &mut image);
        }
        integrate(&mut image);
        // Full-resolution regions (the image is level 1: halve).
        let on = contrast(&image, &region(40, 76, 20, 100));
        let beside = contrast(&image, &region(90, 126, 20, 100));
        assert!(on > 45000 && beside < 20000, "on {on} beside {beside}");
    }

    #[test]
    fn no_motion_is_no_reference_and_the_integral_matches_a_direct_sum() {
        let (w, h) = (33u32, 17u32);
        let params = MotionParams::default();
        let mut cue = Motion::new(params, 1);
        let mut frames = CameraFrames::default();
        let still = image::RgbImage::from_pixel(2 * w, 2 * h, image::Rgb([90, 90, 90]));
        crate::features::Pyramid::build(&still, &mut frames.current);
        frames.previous = Some(frames.current.clone());
        cue.prepare(&[Some(frames.clone())]);
        let seg = Segmentation::default();
        assert!(
            cue.reference(&ReferenceAt {
                camera: 0,
                frames: Some(&frames),
                region: &region(10, 30, 4, 30),
                seg: &seg,
                model: None,
            })
            .is_none()
        );

        let mut image = MotionImage::default();
        let a: Vec<u8> = (0..w * h).map(|i| (i * 37 % 256) as u8).collect();
        let b: Vec<u8> = (0..w * h).map(|i| (i * 53 % 256) as u8).collect();
        update_history(Some(&a), &b, w, h, &params, &mut image);
        integrate(&mut image);
        let span = Span {
            u0: 6,
            u1: 41,
            v0: 2,
            v1: 29,
        };
        let (s, area) = image.sum(&span);
        let direct: u64 = (1..15u32)
            .flat_map(|v| (3..21u32).map(move |u| (u, v)))
            .filter(|&(u, v)| u < w && v < h)
            .map(|(u, v)| image.history[(v * w + u) as usize] as u64)
            .sum();
        assert_eq!((s, area), (direct, 18 * 14));
    }
}
