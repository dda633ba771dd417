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
//! Flow runs on the first [`LEVELS`] levels of the grey pyramids of [`crate::features`], windows of
//! `(2 * WINDOW_RADIUS + 1)^2` pixels, bilinear interpolation, in f32 on the CPU.
//! Positions and displacements in the reference are kept in 1/256 pixel.

use super::{CameraFrames, Cue, CueName, Model, Reference, SCORE_SCALE, gaussian_likelihood};
use crate::features::{Grey, Pyramid};
use crate::occlusion::Region;
use crate::segment::{Segmentation, is_foreground};

/// Tracked points per region: columns and rows of the grid.
pub const GRID_COLS: u32 = 3;
pub const GRID_ROWS: u32 = 6;
/// Pyramid levels the flow uses (full and half resolution: people move a few pixels per
/// frame, well within what two levels of a 7x7 window follow).
pub const LEVELS: usize = 2;
/// Half size of the Lucas-Kanade window.
pub const WINDOW_RADIUS: i32 = 3;
const MAX_ITERATIONS: usize = 5;
/// An update smaller than this (pixels) ends the iterations.
const EPSILON_PX: f32 = 0.03;
/// A window whose gradient matrix has a smaller eigenvalue (per pixel, grey levels
/// squared) has too little texture to track.
const MIN_EIGENVALUE: f32 = 4.0;
/// Fixed point of positions and displacements: 1/256 pixel.
const Q8: f32 = 256.0;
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

/// Bilinear grey level at `(x, y)` (pixel centres at integers), clamped at the border.
#[inline]
fn sample(g: &Grey, x: f32, y: f32) -> f32 {
    let (w, h) = (g.width_px as i32, g.height_px as i32);
    let x = x.clamp(0.0, (w - 1) as f32);
    let y = y.clamp(0.0, (h - 1) as f32);
    let (x0, y0) = (x.floor() as i32, y.floor() as i32);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let p = |u: i32, v: i32| g.pixels[(v * w + u) as usize] as f32;
    let top = p(x0, y0) * (1.0 - fx) + p(x1, y0) * fx;
    let bottom = p(x0, y1) * (1.0 - fx) + p(x1, y1) * fx;
    top * (1.0 - fy) + bottom * fy
}

/// `track_point`: where the point `(x, y)` of `from` (full-resolution pixels) went in
/// `to`, or `None` where its window lacks texture or it leaves the image.
pub fn track_point(from: &Pyramid, to: &Pyramid, x: f32, y: f32) -> Option<(f32, f32)> {
    const SIDE: usize = (2 * WINDOW_RADIUS + 1) as usize;
    const N: usize = SIDE * SIDE;
    // The window with a one-pixel rim, for the central differences.
    const RIM_SIDE: usize = SIDE + 2;
    let mut guess = (0.0f32, 0.0f32);
    let mut rim = [0.0f32; RIM_SIDE * RIM_SIDE];
    let mut moved = [0.0f32; N];
    for level in (0..LEVELS).rev() {
        let (i, j) = (&from.levels[level], &to.levels[level]);
        if i.width_px < 2 || i.height_px < 2 {
            return None;
        }
        let scale = (1u32 << level) as f32;
        let (px, py) = (x / scale, y / scale);
        // The window's levels and gradients in `from`, and its gradient matrix.
        sample_window(i, px, py, WINDOW_RADIUS + 1, &mut rim);
        let mut patch = [(0.0f32, 0.0f32, 0.0f32); N];
        let (mut gxx, mut gxy, mut gyy) = (0.0f32, 0.0f32, 0.0f32);
        for r in 0..SIDE {
            for c in 0..SIDE {
                let at = (r + 1) * RIM_SIDE + c + 1;
                let ix = (rim[at + 1] - rim[at - 1]) * 0.5;
                let iy = (rim[at + RIM_SIDE] - rim[at - RIM_SIDE]) * 0.5;
                patch[r * SIDE + c] = (rim[at], ix, iy);
                gxx += ix * ix;
                gxy += ix * iy;
                gyy += iy * iy;
            }
        }
        let det = gxx * gyy - gxy * gxy;
        let min_eig =
            (gxx + gyy - ((gxx - gyy).powi(2) + 4.0 * gxy * gxy).sqrt()) / (2.0 * N as f32);
        if min_eig < MIN_EIGENVALUE || det.abs() < f32::EPSILON {
            return None;
        }
        let mut nu = (0.0f32, 0.0f32);
        for _ in 0..MAX_ITERATIONS {
            sample_window(
                j,
                px + guess.0 + nu.0,
                py + guess.1 + nu.1,
                WINDOW_RADIUS,
                &mut moved,
            );
            let (mut bx, mut by) = (0.0f32, 0.0f32);
            for (&(value, ix, iy), &m) in patch.iter().zip(&moved) {
                let diff = value - m;
                bx += diff * ix;
                by += diff * iy;
            }
            let eta = ((gyy * bx - gxy * by) / det, (gxx * by - gxy * bx) / det);
            nu = (nu.0 + eta.0, nu.1 + eta.1);
            if !(eta.0.is_finite() && eta.1.is_finite()) {
                return None;
            }
            if eta.0.abs() < EPSILON_PX && eta.1.abs() < EPSILON_PX {
                break;
            }
        }
        guess = (guess.0 + nu.0, guess.1 + nu.1);
        if level > 0 {
            guess = (guess.0 * 2.0, guess.1 * 2.0);
        }
    }
    let (qx, qy) = (x + guess.0, y + guess.1);
    let g = &to.levels[0];
    let inside =
        qx >= 0.0 && qy >= 0.0 && qx <= (g.width_px - 1) as f32 && qy <= (g.height_px - 1) as f32;
    (inside && qx.is_finite() && qy.is_finite()).then_some((qx, qy))
}

/// Bilinear samples of `g` at `(x + dx, y + dy)` for `dx, dy` in `-radius..=radius`, row by
/// row into `out`. The fractions are the same for every sample of the window, so inside
/// the image each sample is four loads; near the border it falls back to [`sample`].
fn sample_window(g: &Grey, x: f32, y: f32, radius: i32, out: &mut [f32]) {
    let side = (2 * radius + 1) as usize;
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (u0, v0) = (x0 as i64 - radius as i64, y0 as i64 - radius as i64);
    let (w, h) = (g.width_px as i64, g.height_px as i64);
    let inside = x.is_finite()
        && y.is_finite()
        && u0 >= 0
        && v0 >= 0
        && u0 + (side as i64) < w
        && v0 + (side as i64) < h;
    if !inside {
        for r in 0..side {
            for c in 0..side {
                let (dx, dy) = (c as i32 - radius, r as i32 - radius);
                out[r * side + c] = sample(g, x + dx as f32, y + dy as f32);
            }
        }
        return;
    }
    let (a, b, c, d) = (
        (1.0 - fx) * (1.0 - fy),
        fx * (1.0 - fy),
        (1.0 - fx) * fy,
        fx * fy,
    );
    let wu = w as usize;
    for r in 0..side {
        let top = &g.pixels[(v0 as usize + r) * wu + u0 as usize..][..side + 1];
        let bottom = &g.pixels[(v0 as usize + r + 1) * wu + u0 as usize..][..side + 1];
        for k in 0..side {
            out[r * side + k] = top[k] as f32 * a
                + top[k + 1] as f32 * b
                + bottom[k] as f32 * c
                + bottom[k + 1] as f32 * d;
        }
    }
}

/// Forward then backward: the tracked place and the forward-backward error.
fn track_checked(frames: &CameraFrames, x: f32, y: f32) -> Option<((f32, f32), f32)> {
    let previous = frames.previous.as_ref()?;
    let (qx, qy) = track_point(previous, &frames.current, x, y)?;
    let (bx, by) = track_point(&frames.current, previous, qx, qy)?;
    Some(((qx, qy), (bx - x).hypot(by - y)))
}

/// The grid point `(i, n)` of a span `a..b`: the centre of the `i`-th of `n` slices.
#[inline]
fn grid(a: u32, b: u32, i: u32, n: u32) -> f32 {
    a as f32 + (2 * i + 1) as f32 * (b - a) as f32 / (2 * n) as f32
}

/// The quality features of one camera (see [`Cue::quality`]).
fn quality_of(frames: Option<&CameraFrames>) -> Vec<f32> {
    // Quality: a coarse grid over the whole image: tracked fraction, mean
    // forward-backward error, and the flow magnitudes' histogram (< 0.5, < 2, < 8, >= 8 px).
    let mut q = vec![0.0f32; 6];
    if let Some(f) = frames {
        let g = &f.current.levels[0];
        let (mut tracked, mut fb_sum) = (0u32, 0.0f32);
        for r in 0..QUALITY_ROWS {
            for c in 0..QUALITY_COLS {
                let x = grid(0, g.width_px, c, QUALITY_COLS);
                let y = grid(0, g.height_px, r, QUALITY_ROWS);
                if let Some(((qx, qy), fb)) = track_checked(f, x, y) {
                    tracked += 1;
                    fb_sum += fb;
                    let m = (qx - x).hypot(qy - y);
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

    fn model(&self, _camera: usize, _region: &Region, _seg: &Segmentation) -> Option<Model> {
        None
    }

    fn needs_model(&self) -> bool {
        false
    }

    /// The tracked points of the region: per point its place relative to the span (16-bit
    /// fractions of width and height) and where it went (1/256 pixel).
    fn reference(
        &self,
        _camera: usize,
        frames: &CameraFrames,
        region: &Region,
        seg: &Segmentation,
        _model: Option<&Model>,
    ) -> Option<Reference> {
        frames.previous.as_ref()?;
        let span = &region.span;
        if span.is_empty() {
            return None;
        }
        let mut data = Vec::new();
        for r in 0..GRID_ROWS {
            let y = grid(span.v0, span.v1, r, GRID_ROWS);
            let band = crate::cue::colour::band_columns(region, y as u32);
            for c in 0..GRID_COLS {
                let x = grid(band.0, band.1, c, GRID_COLS);
                let Some(((qx, qy), fb)) = track_checked(frames, x, y) else {
                    continue;
                };
                let (u, v) = (qx.round() as u32, qy.round() as u32);
                let on_person = u < seg.width_px
                    && v < seg.height_px
                    && is_foreground(seg.labels[(v * seg.width_px + u) as usize]);
                if fb as f64 > self.params.max_fb_error_px || !on_person {
                    continue;
                }
                let rel = |p: f32, a: u32, b: u32| {
                    ((p - a as f32) / (b - a) as f32 * 65536.0).round() as i32
                };
                data.extend_from_slice(&[
                    rel(x, span.u0, span.u1),
                    rel(y, span.v0, span.v1),
                    (qx * Q8).round() as i32,
                    (qy * Q8).round() as i32,
                ]);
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

    #[test]
    fn lucas_kanade_finds_a_known_shift_at_an_odd_size() {
        let (w, h) = (157, 113);
        let mut frames = CameraFrames::first(&textured(w, h, 0.0, 0.0));
        frames.advance(&textured(w, h, 3.4, -2.2));
        let mut good = 0;
        for (x, y) in [(40.0, 40.0), (80.0, 60.0), (110.0, 70.0), (60.5, 50.25)] {
            if let Some(((qx, qy), fb)) = track_checked(&frames, x, y) {
                assert!(
                    (qx - x - 3.4).abs() < 0.3 && (qy - y + 2.2).abs() < 0.3,
                    "{x},{y} -> {qx},{qy}"
                );
                assert!(fb < 0.3);
                good += 1;
            }
        }
        assert!(good >= 3);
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
