//! The edge cue: histograms of gradient orientation weighted by gradient magnitude, per
//! band of a target's region, against the histogram taken at registration.
//!
//! Gradients: 3x3 Sobel on the half-resolution grey level (pyramid level 1, see
//! [`crate::features`]), magnitude `|gx| + |gy|` in [0, 2040], unsigned orientation in
//! [`ORIENTATIONS`] bins of 22.5 degrees over [0, 180), found by integer comparisons with
//! tangents in 12-bit fixed point (no float, the same on every device). A global change of
//! light or camera gain scales `gx` and `gy` alike: the orientations stay and the
//! magnitudes scale, so the normalised histogram stays (up to rounding and clipping).
//!
//! A region's histogram has `BANDS x ORIENTATIONS` bins (the region's 4 bands, each over
//! its own columns), read from an integral histogram in 4 lookups per bin, so a
//! hypothesis costs the same whatever the box's size. Model and hypothesis are compared by
//! the Bhattacharyya coefficient of the normalised histograms; the model holds
//! `round(sqrt(q_i) * 16384)`.

use super::images::{CameraImages, FeedImage, FeedStore};
use super::{
    CameraFrames, Cue, CueName, Model, Reference, ReferenceAt, SCORE_SCALE, check_image_size,
    gaussian_likelihood,
};
use crate::occlusion::{BANDS, Region};
use crate::segment::Segmentation;
use multiversion::multiversion;

/// Orientation bins over [0, 180) degrees.
pub const ORIENTATIONS: usize = 8;

const _: () = assert!(ORIENTATIONS.is_power_of_two());
/// Bins of a region's histogram.
pub const BINS: usize = BANDS * ORIENTATIONS;
/// The pyramid level the gradients are taken at (half resolution).
pub const LEVEL: usize = 1;
/// Largest Sobel L1 magnitude on 8-bit images.
pub const MAX_MAGNITUDE: u32 = 2040;
/// tan(22.5), tan(45), tan(67.5) degrees in 12-bit fixed point.
pub const TAN_Q12: [i64; 3] = [1697, 4096, 9889];
/// A gradient this strong (of [`MAX_MAGNITUDE`]) counts as an edge in the quality features.
const STRONG_EDGE: u32 = 128;
/// Square roots in fixed point: 14 fractional bits, as the colour model's.
pub const SQRT_SCALE: f64 = 16384.0;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EdgesParams {
    /// Fusion weight.
    pub weight: f64,
    /// Variance of the Gaussian in the distance `sqrt(1 - BC)` (see [`super::gaussian_likelihood`]).
    pub lambda: f64,
}

impl Default for EdgesParams {
    fn default() -> Self {
        EdgesParams {
            weight: 1.0,
            lambda: 0.03,
        }
    }
}

/// One camera's gradient features.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct EdgeImage {
    pub width_px: u32,
    pub height_px: u32,
    /// Per pixel of level [`LEVEL`]: orientation bin and magnitude (0 on the border).
    pub orientation: Vec<u8>,
    pub magnitude: Vec<u16>,
    /// Integral histogram, `(width + 1) x (height + 1)` entries of [`ORIENTATIONS`] sums:
    /// entry `(x, y)` holds, per bin, the magnitudes above and left of pixel `(x, y)`.
    #[serde(skip)]
    pub integral: Vec<u32>,
}

impl FeedImage for EdgeImage {
    fn check(&self, image_px: (u32, u32)) -> Result<(), String> {
        let (width_px, height_px) = (self.width_px, self.height_px);
        check_image_size(width_px, height_px, image_px)?;
        let n = width_px as u64 * height_px as u64;
        if self.orientation.len() as u64 != n || self.magnitude.len() as u64 != n {
            return Err(format!(
                "{} orientations and {} magnitudes for {width_px}x{height_px}",
                self.orientation.len(),
                self.magnitude.len()
            ));
        }
        if self.orientation.iter().any(|&o| o as usize >= ORIENTATIONS)
            || self.magnitude.iter().any(|&m| m as u32 > MAX_MAGNITUDE)
        {
            return Err("an orientation bin or a magnitude out of range".into());
        }
        Ok(())
    }

    fn complete(&mut self) {
        integrate(self);
    }
}

/// `gradients`: Sobel orientation bin and magnitude per pixel of `grey` (row-major, `w x h`).
#[multiversion(targets("x86_64+avx2"))]
pub fn gradients(grey: &[u8], w: u32, h: u32, out: &mut EdgeImage) {
    let (wu, hu) = (w as usize, h as usize);
    out.width_px = w;
    out.height_px = h;
    out.orientation.resize(wu * hu, 0);
    out.magnitude.resize(wu * hu, 0);
    if w < 3 || h < 3 {
        out.orientation.fill(0);
        out.magnitude.fill(0);
        return;
    }
    // The border is zero; the interior is all written below.
    for v in [0, hu - 1] {
        out.orientation[v * wu..(v + 1) * wu].fill(0);
        out.magnitude[v * wu..(v + 1) * wu].fill(0);
    }
    for v in 1..hu - 1 {
        for u in [v * wu, v * wu + wu - 1] {
            out.orientation[u] = 0;
            out.magnitude[u] = 0;
        }
    }
    for v in 1..hu - 1 {
        let (up, row, down) = (
            &grey[(v - 1) * wu..],
            &grey[v * wu..],
            &grey[(v + 1) * wu..],
        );
        for u in 1..wu - 1 {
            let p = |r: &[u8], x: usize| r[x] as i32;
            let gx = (p(up, u + 1) + 2 * p(row, u + 1) + p(down, u + 1))
                - (p(up, u - 1) + 2 * p(row, u - 1) + p(down, u - 1));
            let gy = (p(down, u - 1) + 2 * p(down, u) + p(down, u + 1))
                - (p(up, u - 1) + 2 * p(up, u) + p(up, u + 1));
            out.orientation[v * wu + u] = orientation_bin(gx, gy);
            out.magnitude[v * wu + u] = (gx.unsigned_abs() + gy.unsigned_abs()) as u16;
        }
    }
}

/// The unsigned orientation bin of a gradient: `floor(angle / 22.5 deg)` for the angle in
/// [0, 180), by integer comparisons.
#[inline]
pub fn orientation_bin(gx: i32, gy: i32) -> u8 {
    // A gradient and its opposite are one orientation: make gx >= 0.
    let (gx, gy) = if gx < 0 { (-gx, -gy) } else { (gx, gy) };
    let (a, b) = (gy.unsigned_abs() as i64 * 4096, gx as i64);
    let k = TAN_Q12.iter().filter(|&&t| a > t * b).count() as u8;
    if gy >= 0 { k } else { 7 - k }
}

/// `integrate`: the integral histogram of an [`EdgeImage`]'s orientations and magnitudes.
#[multiversion(targets("x86_64+avx2"))]
pub fn integrate(image: &mut EdgeImage) {
    let (w, h) = (image.width_px as usize, image.height_px as usize);
    let stride = (w + 1) * ORIENTATIONS;
    // Every entry is written below except row 0 and column 0, which are zeroed by hand:
    // zeroing the whole table first cost as much as filling it.
    image.integral.resize(stride * (h + 1), 0);
    image.integral[..stride].fill(0);
    for v in 0..h {
        // Row v + 1 is row v plus this row's running sums, 8 bins at a time (fixed-size
        // chunks, so that the additions vectorise).
        let (above, below) = image.integral.split_at_mut((v + 1) * stride);
        let above = &above[v * stride..];
        let below = &mut below[..stride];
        below[..ORIENTATIONS].fill(0);
        let orientation = &image.orientation[v * w..(v + 1) * w];
        let magnitude = &image.magnitude[v * w..(v + 1) * w];
        let mut row = [0u32; ORIENTATIONS];
        for (((out, up), &o), &m) in below[ORIENTATIONS..]
            .chunks_exact_mut(ORIENTATIONS)
            .zip(above[ORIENTATIONS..].chunks_exact(ORIENTATIONS))
            .zip(orientation)
            .zip(magnitude)
        {
            // Bins are below ORIENTATIONS, a power of two: the mask drops a bounds check.
            row[o as usize & (ORIENTATIONS - 1)] += m as u32;
            for ((out, &up), &r) in out.iter_mut().zip(up).zip(&row) {
                *out = up + r;
            }
        }
    }
}

impl EdgeImage {
    /// Per orientation, the magnitudes in columns `u0..u1`, rows `v0..v1` of this image.
    fn box_sums(&self, u0: u32, u1: u32, v0: u32, v1: u32) -> [u32; ORIENTATIONS] {
        let (u1, v1) = (u1.min(self.width_px), v1.min(self.height_px));
        let mut out = [0u32; ORIENTATIONS];
        if u1 <= u0 || v1 <= v0 {
            return out;
        }
        let stride = (self.width_px as usize + 1) * ORIENTATIONS;
        let at = |u: u32, v: u32| v as usize * stride + u as usize * ORIENTATIONS;
        let (a, b, c, d) = (at(u0, v0), at(u1, v0), at(u0, v1), at(u1, v1));
        for (k, o) in out.iter_mut().enumerate() {
            *o = self.integral[d + k]
                .wrapping_sub(self.integral[b + k])
                .wrapping_sub(self.integral[c + k])
                .wrapping_add(self.integral[a + k]);
        }
        out
    }

    /// `histogram`: a region's (full-resolution pixels) band-by-orientation histogram.
    pub fn histogram(&self, region: &Region) -> [u32; BINS] {
        let mut out = [0u32; BINS];
        for (band, span) in region.bands.iter().enumerate() {
            if span.is_empty() {
                continue;
            }
            let sums = self.box_sums(
                span.u0 >> LEVEL,
                span.u1.div_ceil(2),
                span.v0 >> LEVEL,
                span.v1.div_ceil(2),
            );
            out[band * ORIENTATIONS..(band + 1) * ORIENTATIONS].copy_from_slice(&sums);
        }
        out
    }
}

/// The square roots of a normalised histogram in 14-bit fixed point, `None` when empty.
pub fn sqrt_q14(histogram: &[u32; BINS]) -> Option<[i32; BINS]> {
    let total: u64 = histogram.iter().map(|&h| h as u64).sum();
    if total == 0 {
        return None;
    }
    Some(histogram.map(|h| ((h as f64 / total as f64).sqrt() * SQRT_SCALE).round() as i32))
}

/// `bhattacharyya`: the coefficient of a histogram with a model of [`sqrt_q14`] square
/// roots, as a 16-bit fraction (floor).
pub fn bhattacharyya(histogram: &[u32; BINS], model: &[i32]) -> u32 {
    let Some(hyp) = sqrt_q14(histogram) else {
        return 0;
    };
    let sum: i64 = hyp
        .iter()
        .zip(model)
        .map(|(&a, &b)| a as i64 * b as i64)
        .sum();
    ((sum.max(0) as u64 * SCORE_SCALE as u64) >> 28).min(SCORE_SCALE as u64) as u32
}

/// One camera's step of [`Cue::prepare`]: `image` rewritten from its frame state.
fn prepare_camera(image: &mut EdgeImage, frames: &CameraFrames) {
    let grey = &frames.current.levels[LEVEL];
    gradients(&grey.pixels, grey.width_px, grey.height_px, image);
    integrate(image);
}

/// The edge cue of a rig.
pub struct Edges {
    params: EdgesParams,
    cameras: CameraImages<EdgeImage>,
}

impl Edges {
    pub fn new(params: EdgesParams, cameras: usize) -> Edges {
        Edges {
            params,
            cameras: CameraImages::new(cameras),
        }
    }

    /// Camera `camera`'s gradient features from the last [`Cue::prepare`].
    pub fn image(&self, camera: usize) -> Option<&EdgeImage> {
        self.cameras.get(camera)
    }
}

impl Cue for Edges {
    fn name(&self) -> CueName {
        CueName::Edges
    }

    fn prepare(&mut self, frames: &[Option<CameraFrames>]) {
        self.cameras.prepare(frames, prepare_camera);
    }

    fn model(&self, camera: usize, region: &Region, _seg: &Segmentation) -> Option<Model> {
        let image = self.image(camera)?;
        sqrt_q14(&image.histogram(region)).map(|m| Model::from(&m[..]))
    }

    fn feed_images(&self) -> Option<&dyn FeedStore> {
        Some(&self.cameras)
    }

    fn feed_images_mut(&mut self) -> Option<&mut dyn FeedStore> {
        Some(&mut self.cameras)
    }

    fn needs_model(&self) -> bool {
        true
    }

    fn reference(&self, at: &ReferenceAt<'_>) -> Option<Reference> {
        let ReferenceAt { camera, model, .. } = *at;
        self.image(camera)?;
        Some(Reference {
            data: model?.to_vec(),
            weight_q10: 1024,
        })
    }

    fn score(&self, camera: usize, region: &Region, reference: &Reference) -> u32 {
        self.image(camera)
            .map(|image| bhattacharyya(&image.histogram(region), &reference.data))
            .unwrap_or(0)
    }

    fn likelihood(&self, mean_q16: u32) -> f64 {
        gaussian_likelihood(mean_q16, self.params.lambda)
    }

    /// Mean gradient magnitude (of the largest) and the fraction of strong edges.
    fn quality(&self, camera: usize, _frames: &CameraFrames) -> Vec<f32> {
        let Some(image) = self.image(camera) else {
            return vec![0.0, 0.0];
        };
        let n = image.magnitude.len().max(1) as f64;
        let sum: u64 = image.magnitude.iter().map(|&m| m as u64).sum();
        let strong = image
            .magnitude
            .iter()
            .filter(|&&m| m as u32 >= STRONG_EDGE)
            .count();
        vec![
            (sum as f64 / n / MAX_MAGNITUDE as f64) as f32,
            (strong as f64 / n) as f32,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::occlusion::Span;

    fn region(u0: u32, u1: u32, v0: u32, v1: u32) -> Region {
        let span = Span { u0, u1, v0, v1 };
        let h = (v1 - v0) / 4;
        let bands = std::array::from_fn(|i| Span {
            u0,
            u1,
            v0: v1 - (i as u32 + 1) * h,
            v1: v1 - i as u32 * h,
        });
        Region {
            span,
            bands,
            depth_m: 1.0,
        }
    }

    /// A textured grey image: a person-like blob of stripes on a gradient background.
    fn scene(w: u32, h: u32, gain: f64) -> Vec<u8> {
        (0..h)
            .flat_map(|v| {
                (0..w).map(move |u| {
                    let base = 40.0 + (u as f64 * 0.3) + (v as f64 * 0.2);
                    let person = (20..40).contains(&u) && (10..70).contains(&v);
                    let value = if person {
                        90.0 + 60.0 * (((u / 3 + v / 5) % 2) as f64)
                    } else {
                        base
                    };
                    (value * gain).round().clamp(0.0, 255.0) as u8
                })
            })
            .collect()
    }

    fn edge_image(grey: &[u8], w: u32, h: u32) -> EdgeImage {
        let mut e = EdgeImage::default();
        gradients(grey, w, h, &mut e);
        integrate(&mut e);
        e
    }

    #[test]
    fn orientation_bins_follow_the_angle() {
        for deg in 0..180 {
            let a = (deg as f64 + 0.25).to_radians();
            let (gx, gy) = (
                (a.cos() * 1000.0).round() as i32,
                (a.sin() * 1000.0).round() as i32,
            );
            assert_eq!(
                orientation_bin(gx, gy) as i32,
                ((deg as f64 + 0.25) / 22.5) as i32,
                "{deg}"
            );
            // The opposite gradient is the same orientation.
            assert_eq!(orientation_bin(-gx, -gy), orientation_bin(gx, gy));
        }
    }

    #[test]
    fn integral_histogram_equals_a_direct_sum_at_odd_sizes() {
        let (w, h) = (67u32, 45u32);
        let grey = scene(w, h, 1.0);
        let e = edge_image(&grey, w, h);
        for (u0, u1, v0, v1) in [
            (0, 67, 0, 45),
            (3, 9, 5, 44),
            (60, 80, 40, 60),
            (10, 10, 0, 5),
        ] {
            let sums = e.box_sums(u0, u1, v0, v1);
            let mut direct = [0u32; ORIENTATIONS];
            for v in v0..v1.min(h) {
                for u in u0..u1.min(w) {
                    let i = (v * w + u) as usize;
                    direct[e.orientation[i] as usize] += e.magnitude[i] as u32;
                }
            }
            assert_eq!(sums, direct, "{u0} {u1} {v0} {v1}");
        }
    }

    #[test]
    fn a_global_gain_change_keeps_the_edge_histogram() {
        let (w, h) = (64u32, 40u32);
        let r = region(36, 84, 16, 144); // full-resolution pixels around the person
        let model = {
            let e = edge_image(&scene(w, h, 1.0), w, h);
            sqrt_q14(&e.histogram(&r)).unwrap()
        };
        for gain in [0.5, 0.35, 1.3] {
            let e = edge_image(&scene(w, h, gain), w, h);
            let bc = bhattacharyya(&e.histogram(&r), &model) as f64 / SCORE_SCALE as f64;
            assert!(bc > 0.99, "gain {gain}: BC {bc}");
        }
        // ...while a displaced box does not match.
        let e = edge_image(&scene(w, h, 1.0), w, h);
        let off = region(90, 126, 16, 144);
        let bc = bhattacharyya(&e.histogram(&off), &model) as f64 / SCORE_SCALE as f64;
        assert!(bc < 0.9, "displaced: BC {bc}");
    }
}
