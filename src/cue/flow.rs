//! The optical-flow cue: pyramidal Lucas-Kanade (Bouguet's formulation) from the previous
//! frame to the current one on a grid of points in a target's region at its estimate, with
//! a forward-backward check, and per hypothesis how well those points' motion agrees with
//! the image motion the hypothesis implies.
//!
//! A hypothesis implies, for each tracked point, where that point should be now: the same
//! relative place (as fractions of the span's width and height) in the hypothesis's
//! region. Its score is the mean over the points of `max(0, 1 - e / tolerance)`, `e` the
//! larger coordinate difference between where the flow took the point and where the
//! hypothesis puts it. Only points whose tracked place is foreground now count (the
//! background inside the box does not move with the person).
//!
//! Flow runs on the first [`LEVELS`] levels of the grey pyramids of [`crate::features`],
//! windows of `(2 * WINDOW_RADIUS + 1)^2` pixels, bilinear interpolation, and everything
//! in integers, so that the GPU twin (`shaders/flow.wgsl`, `track`) tracks every point to
//! the same 1/256 pixel:
//! - positions and displacements in 1/256 pixel (`_q8`);
//! - grey levels sampled in 1/16 level (`_q4`), bilinear weights in 1/256;
//! - gradients as central differences of samples (1/32 level per pixel), the gradient
//!   matrix and the mismatch vector as 32-bit sums (they cannot overflow: 49 products of
//!   at most 4080^2), the 2x2 solve in 64 bits, truncated toward zero.

use super::{
    CameraFrames, Cue, CueName, Model, Reference, ReferenceAt, SCORE_SCALE, gaussian_likelihood,
};
use crate::features::{Grey, Pyramid};
use crate::occlusion::Region;
use crate::segment::{Segmentation, is_foreground};

/// Tracked points per region: columns and rows of the grid.
pub const GRID_COLS: u32 = 3;
pub const GRID_ROWS: u32 = 6;
/// Points per region.
pub const POINTS: u32 = GRID_COLS * GRID_ROWS;
/// Pyramid levels the flow uses (full and half resolution: people move a few pixels per
/// frame, well within what two levels of a 7x7 window follow).
pub const LEVELS: usize = 2;
/// Half size of the Lucas-Kanade window.
pub const WINDOW_RADIUS: i32 = 3;
const SIDE: usize = (2 * WINDOW_RADIUS + 1) as usize;
/// Pixels of a window.
pub const WINDOW_PIXELS: usize = SIDE * SIDE;
pub const MAX_ITERATIONS: u32 = 5;
/// An update smaller than this along both axes (1/256 pixel, 0.03 px) ends the iterations.
pub const EPSILON_Q8: i32 = 8;
/// An update larger than this along either axis (1/256 pixel, 64 px) loses the point.
pub const MAX_STEP_Q8: i64 = 64 * 256;
/// A window whose gradient matrix has a smaller eigenvalue (per pixel, grey levels
/// squared per pixel squared) has too little texture to track.
pub const MIN_EIGENVALUE: i64 = 4;
/// [`MIN_EIGENVALUE`] in the units of the integer gradient matrix (gradients in 1/32
/// level per pixel, summed over the window).
pub const MIN_EIGENVALUE_SUM: i64 = MIN_EIGENVALUE * 1024 * WINDOW_PIXELS as i64;
// The GPU twin takes both through 32-bit uniforms, and reads exactly two levels.
const _: () = assert!(MIN_EIGENVALUE_SUM < 1 << 31 && MAX_STEP_Q8 < 1 << 31 && LEVELS == 2);
/// Fixed point of positions and displacements: 1/256 pixel.
pub const Q8: i32 = 256;
/// A point the flow lost: its tracked place in the GPU's point buffer.
pub const LOST: i32 = -1;
/// The quality grid over the whole image: columns and rows.
const QUALITY_COLS: u32 = 8;
const QUALITY_ROWS: u32 = 6;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FlowParams {
    /// Fusion weight.
    pub weight: f64,
    /// Variance of the Gaussian in the distance `sqrt(1 - score)` (see [`super::gaussian_likelihood`]).
    pub lambda: f64,
    /// A point whose flow misses the hypothesis's prediction by this much scores 0.
    pub tolerance_px: f64,
    /// Largest forward-backward error of a point that counts.
    pub max_fb_error_px: f64,
    /// Least number of points a reference needs.
    pub min_points: u32,
}

impl Default for FlowParams {
    fn default() -> Self {
        FlowParams {
            weight: 1.0,
            lambda: 0.2,
            tolerance_px: 2.0,
            max_fb_error_px: 1.0,
            min_points: 5,
        }
    }
}

/// `sample_q4`: the bilinear grey level at `(x, y)` (1/256 pixel, pixel centres at
/// integers) in 1/16 level; taps outside the image take the nearest border pixel.
#[inline]
pub fn sample_q4(g: &Grey, x: i32, y: i32) -> i32 {
    let (w, h) = (g.width_px as i32, g.height_px as i32);
    let (x0, y0) = (x >> 8, y >> 8);
    let (fx, fy) = (x & 255, y & 255);
    let p = |u: i32, v: i32| g.pixels[(v.clamp(0, h - 1) * w + u.clamp(0, w - 1)) as usize] as i32;
    let top = p(x0, y0) * (256 - fx) + p(x0 + 1, y0) * fx;
    let bottom = p(x0, y0 + 1) * (256 - fx) + p(x0 + 1, y0 + 1) * fx;
    (top * (256 - fy) + bottom * fy + 2048) >> 12
}

/// Samples of `g` at `(x + dx, y + dy)` (1/256 pixel) for whole-pixel `dx, dy` in
/// `-radius..=radius`, row by row into `out`: [`sample_q4`] at each, with the fractions
/// shared; inside the image the taps need no clamping.
fn sample_window(g: &Grey, x: i32, y: i32, radius: i32, out: &mut [i32]) {
    let side = (2 * radius + 1) as usize;
    let (x0, y0) = (x >> 8, y >> 8);
    let (fx, fy) = (x & 255, y & 255);
    let (w, h) = (g.width_px as i32, g.height_px as i32);
    let (u0, v0) = (x0 - radius, y0 - radius);
    let inside = u0 >= 0 && v0 >= 0 && u0 + (side as i32) < w && v0 + (side as i32) < h;
    if !inside {
        for r in 0..side {
            for c in 0..side {
                let (dx, dy) = (c as i32 - radius, r as i32 - radius);
                out[r * side + c] = sample_q4(g, x + dx * Q8, y + dy * Q8);
            }
        }
        return;
    }
    let wu = w as usize;
    for r in 0..side {
        let top = &g.pixels[(v0 as usize + r) * wu + u0 as usize..][..side + 1];
        let bottom = &g.pixels[(v0 as usize + r + 1) * wu + u0 as usize..][..side + 1];
        for k in 0..side {
            let t = top[k] as i32 * (256 - fx) + top[k + 1] as i32 * fx;
            let b = bottom[k] as i32 * (256 - fx) + bottom[k + 1] as i32 * fx;
            out[r * side + k] = (t * (256 - fy) + b * fy + 2048) >> 12;
        }
    }
}

/// `track_point`: where the point `(x, y)` of `from` (full-resolution pixels, 1/256
/// pixel) went in `to`, or `None` where its window lacks texture, an update runs away or
/// it leaves the image.
pub fn track_point(from: &Pyramid, to: &Pyramid, x: i32, y: i32) -> Option<(i32, i32)> {
    // The window with a one-pixel rim, for the central differences.
    const RIM_SIDE: usize = SIDE + 2;
    let mut guess = (0i32, 0i32);
    let mut rim = [0i32; RIM_SIDE * RIM_SIDE];
    let mut moved = [0i32; WINDOW_PIXELS];
    for level in (0..LEVELS).rev() {
        let (i, j) = (&from.levels[level], &to.levels[level]);
        if i.width_px < 2
            || i.height_px < 2
            || (j.width_px, j.height_px) != (i.width_px, i.height_px)
        {
            return None;
        }
        let (px, py) = (x >> level, y >> level);
        // The window's levels and gradients in `from`, and its gradient matrix.
        sample_window(i, px, py, WINDOW_RADIUS + 1, &mut rim);
        let mut patch = [(0i32, 0i32, 0i32); WINDOW_PIXELS];
        let (mut gxx, mut gxy, mut gyy) = (0i32, 0i32, 0i32);
        for r in 0..SIDE {
            for c in 0..SIDE {
                let at = (r + 1) * RIM_SIDE + c + 1;
                let ix = rim[at + 1] - rim[at - 1];
                let iy = rim[at + RIM_SIDE] - rim[at - RIM_SIDE];
                patch[r * SIDE + c] = (rim[at], ix, iy);
                gxx += ix * ix;
                gxy += ix * iy;
                gyy += iy * iy;
            }
        }
        let (gxx, gxy, gyy) = (gxx as i64, gxy as i64, gyy as i64);
        // Both eigenvalues at least the threshold: G - t I is positive semi-definite.
        let t = MIN_EIGENVALUE_SUM;
        if gxx < t || gyy < t || (gxx - t) * (gyy - t) < gxy * gxy {
            return None;
        }
        // eta = G^-1 b in 1/256 pixel is 512 (adj G) b / det (gradients in 1/32 level,
        // differences in 1/16); det >= t^2, so det / 512 keeps 26 bits.
        let det_9 = (gxx * gyy - gxy * gxy) >> 9;
        let mut nu = (0i32, 0i32);
        for _ in 0..MAX_ITERATIONS {
            sample_window(
                j,
                px + guess.0 + nu.0,
                py + guess.1 + nu.1,
                WINDOW_RADIUS,
                &mut moved,
            );
            let (mut bx, mut by) = (0i32, 0i32);
            for (&(value, ix, iy), &m) in patch.iter().zip(&moved) {
                let diff = value - m;
                bx += diff * ix;
                by += diff * iy;
            }
            let (bx, by) = (bx as i64, by as i64);
            let eta = ((gyy * bx - gxy * by) / det_9, (gxx * by - gxy * bx) / det_9);
            if eta.0.abs() > MAX_STEP_Q8 || eta.1.abs() > MAX_STEP_Q8 {
                return None;
            }
            nu = (nu.0 + eta.0 as i32, nu.1 + eta.1 as i32);
            if eta.0.abs() < EPSILON_Q8 as i64 && eta.1.abs() < EPSILON_Q8 as i64 {
                break;
            }
        }
        guess = (guess.0 + nu.0, guess.1 + nu.1);
        if level > 0 {
            guess = (guess.0 * 2, guess.1 * 2);
        }
    }
    let (qx, qy) = (x + guess.0, y + guess.1);
    let g = &to.levels[0];
    let inside = qx >= 0
        && qy >= 0
        && qx <= (g.width_px as i32 - 1) * Q8
        && qy <= (g.height_px as i32 - 1) * Q8;
    inside.then_some((qx, qy))
}

/// `track_checked`: forward then backward; the tracked place where the backward track
/// comes back within `max_fb_q8` (1/256 pixel) of the start, with the squared
/// forward-backward error.
pub fn track_checked(
    previous: &Pyramid,
    current: &Pyramid,
    x: i32,
    y: i32,
    max_fb_q8: i64,
) -> Option<((i32, i32), i64)> {
    let (qx, qy) = track_point(previous, current, x, y)?;
    let (bx, by) = track_point(current, previous, qx, qy)?;
    let (ex, ey) = ((bx - x) as i64, (by - y) as i64);
    let fb_sq = ex * ex + ey * ey;
    (fb_sq <= max_fb_q8 * max_fb_q8).then_some(((qx, qy), fb_sq))
}

/// The grid point `i` of `n` along a span `a..b`, 1/256 pixel: the centre of the `i`-th
/// of `n` slices (floor).
#[inline]
fn grid_q8(a: u32, b: u32, i: u32, n: u32) -> i32 {
    (a as i64 * 256 + ((2 * i + 1) as i64 * (b as i64 - a as i64) * 256) / (2 * n) as i64) as i32
}

/// `start_points`: the grid of a region, per point its place relative to the span
/// (16-bit fractions of width and height, rounded) and in the image (1/256 pixel), row by
/// row, [`POINTS`] of them; empty for an empty span.
pub fn start_points(region: &Region) -> Vec<i32> {
    let span = &region.span;
    if span.is_empty() {
        return Vec::new();
    }
    let rel = |p: i32, a: u32, b: u32| -> i32 {
        let len = (b - a) as i64 * 256;
        (((p as i64 - a as i64 * 256) * 65536 + len / 2).div_euclid(len)) as i32
    };
    let mut out = Vec::with_capacity(4 * POINTS as usize);
    for r in 0..GRID_ROWS {
        let y = grid_q8(span.v0, span.v1, r, GRID_ROWS);
        let band = crate::cue::colour::band_columns(region, (y >> 8) as u32);
        for c in 0..GRID_COLS {
            let x = grid_q8(band.0, band.1, c, GRID_COLS);
            out.extend_from_slice(&[rel(x, span.u0, span.u1), rel(y, span.v0, span.v1), x, y]);
        }
    }
    out
}

/// `track`: one start point of [`start_points`] (`[rel_x, rel_y, x, y]`) tracked from
/// `previous` to `current`: where it went, where it passed the forward-backward check and
/// its place is foreground now (on the person).
pub fn track(
    previous: &Pyramid,
    current: &Pyramid,
    seg: &Segmentation,
    point: &[i32],
    max_fb_q8: i64,
) -> Option<(i32, i32)> {
    let ((qx, qy), _) = track_checked(previous, current, point[2], point[3], max_fb_q8)?;
    let (u, v) = (((qx + Q8 / 2) >> 8) as u32, ((qy + Q8 / 2) >> 8) as u32);
    let on_person = u < seg.width_px
        && v < seg.height_px
        && seg
            .labels
            .get((v * seg.width_px + u) as usize)
            .is_some_and(|&l| is_foreground(l));
    on_person.then_some((qx, qy))
}

/// The largest forward-backward error in 1/256 pixel (at most [`MAX_FB_Q8`]).
pub fn max_fb_q8(params: &FlowParams) -> i64 {
    (params.max_fb_error_px.clamp(0.0, 65536.0) * Q8 as f64) as i64
}

/// The largest forward-backward error [`max_fb_q8`] gives (65536 px: no limit).
pub const MAX_FB_Q8: i64 = 65536 * Q8 as i64;

/// The quality features of one camera (see [`Cue::quality`]).
pub fn quality_of(frames: Option<&CameraFrames>) -> Vec<f32> {
    // Quality: a coarse grid over the whole image: tracked fraction, mean
    // forward-backward error, and the flow magnitudes' histogram (< 0.5, < 2, < 8, >= 8 px).
    let mut q = vec![0.0f32; 6];
    let Some(f) = frames else { return q };
    let Some(previous) = &f.previous else {
        return q;
    };
    let g = &f.current.levels[0];
    let (mut tracked, mut fb_sum) = (0u32, 0.0f32);
    for r in 0..QUALITY_ROWS {
        for c in 0..QUALITY_COLS {
            let x = grid_q8(0, g.width_px, c, QUALITY_COLS);
            let y = grid_q8(0, g.height_px, r, QUALITY_ROWS);
            if let Some(((qx, qy), fb_sq)) = track_checked(previous, &f.current, x, y, MAX_FB_Q8) {
                tracked += 1;
                fb_sum += (fb_sq as f32).sqrt() / Q8 as f32;
                let m = ((qx - x) as f32).hypot((qy - y) as f32) / Q8 as f32;
                let bin = [0.5, 2.0, 8.0].iter().filter(|&&t| m >= t).count();
                q[2 + bin] += 1.0;
            }
        }
    }
    let n = (QUALITY_COLS * QUALITY_ROWS) as f32;
    q[0] = tracked as f32 / n;
    q[1] = if tracked > 0 {
        fb_sum / tracked as f32
    } else {
        0.0
    };
    for b in &mut q[2..] {
        *b /= tracked.max(1) as f32;
    }
    q
}

/// The optical-flow cue of a rig.
pub struct Flow {
    params: FlowParams,
}

impl Flow {
    pub fn new(params: FlowParams, _cameras: usize) -> Flow {
        Flow { params }
    }
}

impl Cue for Flow {
    fn name(&self) -> CueName {
        CueName::Flow
    }

    /// Flow needs nothing beyond the shared frame state.
    fn prepare(&mut self, _frames: &[Option<CameraFrames>]) {}

    /// Flow has no feature images: it tracks points between the frames themselves.
    fn model(&self, _camera: usize, _region: &Region, _seg: &Segmentation) -> Option<Model> {
        None
    }

    fn needs_model(&self) -> bool {
        false
    }

    /// The tracked points of the region: per point its place relative to the span (16-bit
    /// fractions of width and height) and where it went (1/256 pixel).
    fn reference(&self, at: &ReferenceAt<'_>) -> Option<Reference> {
        let ReferenceAt {
            frames,
            region,
            seg,
            ..
        } = *at;
        let frames = frames?;
        let previous = frames.previous.as_ref()?;
        let max_fb = max_fb_q8(&self.params);
        let points = start_points(region);
        if points.is_empty() {
            return None;
        }
        let mut data = Vec::new();
        for point in points.chunks_exact(4) {
            if let Some((qx, qy)) = track(previous, &frames.current, seg, point, max_fb) {
                data.extend_from_slice(&[point[0], point[1], qx, qy]);
            }
        }
        ((data.len() / 4) as u32 >= self.params.min_points).then_some(Reference {
            data,
            weight_q10: 1024,
        })
    }

    fn score(&self, _camera: usize, region: &Region, reference: &Reference) -> u32 {
        agreement(region, &reference.data, tolerance_q8(&self.params))
    }

    fn likelihood(&self, mean_q16: u32) -> f64 {
        gaussian_likelihood(mean_q16, self.params.lambda)
    }

    /// Tracked fraction and mean forward-backward error of a grid over the image, then the
    /// flow-magnitude histogram (4 bins).
    fn quality(&self, _camera: usize, frames: &CameraFrames) -> Vec<f32> {
        quality_of(Some(frames))
    }
}

/// The tolerance in 1/256 pixel, as [`agreement`] takes it.
pub fn tolerance_q8(params: &FlowParams) -> i64 {
    (params.tolerance_px * Q8 as f64) as i64
}

/// `agreement`: how well the tracked points of a reference agree with the places a
/// hypothesis's region puts them, a 16-bit fraction.
pub fn agreement(region: &Region, points: &[i32], tolerance_q8: i64) -> u32 {
    let span = &region.span;
    let n = points.len() / 4;
    if n == 0 || tolerance_q8 <= 0 {
        return 0;
    }
    let (w, h) = ((span.u1 - span.u0) as i64, (span.v1 - span.v0) as i64);
    let mut total = 0i64;
    for p in points.chunks_exact(4) {
        // The place in the hypothesis's region, 1/256 pixel: a + rel * len (rel in 1/65536).
        let px = span.u0 as i64 * 256 + ((p[0] as i64 * w) >> 8);
        let py = span.v0 as i64 * 256 + ((p[1] as i64 * h) >> 8);
        let e = (px - p[2] as i64).abs().max((py - p[3] as i64).abs());
        total += tolerance_q8 - e.min(tolerance_q8);
    }
    ((total as u64 * SCORE_SCALE as u64) / (tolerance_q8 as u64 * n as u64)) as u32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::occlusion::{BANDS, Span};

    fn textured(w: u32, h: u32, shift_x: f32, shift_y: f32) -> image::RgbImage {
        image::RgbImage::from_fn(w, h, |u, v| {
            let (x, y) = (u as f32 - shift_x, v as f32 - shift_y);
            let t = 128.0
                + 60.0 * (x * 0.21).sin() * (y * 0.17).cos()
                + 40.0 * (x * 0.05 + y * 0.08).sin();
            let g = t.clamp(0.0, 255.0) as u8;
            image::Rgb([g, g, g])
        })
    }

    /// Tracks `points` (pixels) across a known shift; how many were found, each within
    /// 0.3 px of the truth and back within 0.3 px.
    fn tracked_within(w: u32, h: u32, shift: (f32, f32), points: &[(f32, f32)]) -> usize {
        let mut frames = CameraFrames::first(&textured(w, h, 0.0, 0.0));
        frames.advance(&textured(w, h, shift.0, shift.1));
        let previous = frames.previous.as_ref().unwrap();
        let q8 = |p: f32| (p * Q8 as f32).round() as i32;
        let px = |q: i32| q as f32 / Q8 as f32;
        let mut good = 0;
        for &(x, y) in points {
            let found = track_checked(previous, &frames.current, q8(x), q8(y), q8(0.3) as i64);
            if let Some(((qx, qy), _)) = found {
                assert!(
                    (px(qx) - x - shift.0).abs() < 0.3 && (px(qy) - y - shift.1).abs() < 0.3,
                    "{x},{y} -> {},{}",
                    px(qx),
                    px(qy)
                );
                good += 1;
            }
        }
        good
    }

    #[test]
    fn lucas_kanade_finds_a_known_shift_at_an_odd_size() {
        let points = [(40.0, 40.0), (80.0, 60.0), (110.0, 70.0), (60.5, 50.25)];
        assert!(tracked_within(157, 113, (3.4, -2.2), &points) >= 3);
        // Larger than the window: the coarse level finds it.
        assert!(tracked_within(157, 113, (-5.6, 4.1), &points) >= 3);
        // Near the border (taps clamped) the answers stay within the image or are lost.
        let border = [(1.0, 1.0), (155.5, 111.0), (0.0, 60.0)];
        let _ = tracked_within(157, 113, (1.2, 0.7), &border);
    }

    #[test]
    fn a_flat_window_is_not_tracked() {
        let flat = image::RgbImage::from_pixel(64, 48, image::Rgb([90, 90, 90]));
        let mut frames = CameraFrames::first(&flat);
        frames.advance(&flat);
        let previous = frames.previous.as_ref().unwrap();
        assert_eq!(
            track_point(previous, &frames.current, 32 * Q8, 24 * Q8),
            None
        );
    }

    #[test]
    fn a_ramp_along_one_axis_is_not_tracked() {
        // 1 level per pixel across, nothing down: at half resolution 2 levels per pixel,
        // where the gradient matrix's x entry is exactly the texture threshold and its y
        // entry 0 (singular): lost, not a division by zero.
        let ramp = image::RgbImage::from_fn(200, 40, |u, _| {
            let g = u as u8;
            image::Rgb([g, g, g])
        });
        let mut frames = CameraFrames::first(&ramp);
        frames.advance(&ramp);
        let previous = frames.previous.as_ref().unwrap();
        for x in [40, 80, 120] {
            assert_eq!(
                track_point(previous, &frames.current, x * Q8, 20 * Q8),
                None
            );
        }
    }

    #[test]
    fn start_points_sit_inside_the_span() {
        let span = Span {
            u0: 100,
            u1: 131,
            v0: 50,
            v1: 171,
        };
        let region = Region {
            span,
            bands: [Span::default(); BANDS],
            depth_m: 1.0,
        };
        let points = start_points(&region);
        assert_eq!(points.len(), 4 * POINTS as usize);
        for p in points.chunks_exact(4) {
            assert!((0..65536).contains(&p[0]) && (0..65536).contains(&p[1]));
            assert!(p[2] >= 100 * Q8 && p[2] < 131 * Q8 && p[3] >= 50 * Q8 && p[3] < 171 * Q8);
            // The relative place puts the point back where it was (agreement's rule).
            let x = span.u0 as i64 * 256 + ((p[0] as i64 * 31) >> 8);
            assert!((x - p[2] as i64).abs() <= 1, "{x} vs {}", p[2]);
        }
    }

    #[test]
    fn hypotheses_that_follow_the_flow_score_higher() {
        let span = Span {
            u0: 100,
            u1: 130,
            v0: 50,
            v1: 170,
        };
        let region = |dx: u32| Region {
            span: Span {
                u0: span.u0 + dx,
                u1: span.u1 + dx,
                ..span
            },
            bands: [span; BANDS],
            depth_m: 1.0,
        };
        // Points that all moved 4 px right.
        let points: Vec<i32> = (0..6)
            .flat_map(|i| {
                let (rx, ry) = (10000 + i * 8000, 5000 + i * 9000);
                let x = span.u0 as f32 + rx as f32 / 65536.0 * 30.0 + 4.0;
                let y = span.v0 as f32 + ry as f32 / 65536.0 * 120.0;
                [
                    rx,
                    ry,
                    (x * 256.0).round() as i32,
                    (y * 256.0).round() as i32,
                ]
            })
            .collect();
        let tol = 2 * 256;
        let follows = agreement(&region(4), &points, tol);
        let stays = agreement(&region(0), &points, tol);
        let half = agreement(&region(3), &points, tol);
        assert!(follows > 65000, "{follows}");
        assert_eq!(stays, 0);
        assert!(half > 30000 && half < 35000, "{half}");
    }
}
