//! How far a camera has turned since its background was trained: a direct
//! (Lucas-Kanade) alignment of the current frame to the background the camera was
//! calibrated with, for a turn of the camera about its own centre (pitch, yaw, roll, seen
//! through its lens model), with a gain and an offset for the light.
//!
//! A camera that has not moved sees its background where it was, whatever the light, the
//! lens or the people do: they change the pixels' values, not where the floor's and the
//! walls' texture lies. A knocked camera sees all of it moved, and a turn moves the image
//! the same way at every depth. The alignment works coarse to fine on levels of a quarter,
//! an eighth and a sixteenth of the frame's size, each less its local mean (so a lamp's
//! pool or a window's patch is gone), on the most textured pixels of the reference, and
//! leaves out the people's boxes and, by Tukey's weight, whatever else does not match (a
//! person not yet tracked, a moved chair, glare).

use glam::{DMat3, DVec2, DVec3};
use image::RgbImage;
use rayon::prelude::*;

use crate::background::CameraBackground;
use crate::geometry::Camera;
use crate::occlusion::Span;

/// The pyramid's levels: each halves the one before; level 0 is the frame.
const FINEST: usize = 2;
const COARSEST: usize = 4;
/// The local mean taken off each level is over this many pixels each side.
const LOCAL_RADIUS: usize = 3;
/// Gauss-Newton iterations per level.
const ITERATIONS: usize = 8;
/// Reference pixels kept per level: the most textured of each cell of this many pixels
/// square (half as many on the coarser levels, which have fewer pixels).
const CELL_PX: usize = 4;
/// A level needs this many reference pixels outside the people's boxes.
const MIN_TEXELS: usize = 40;
/// A reference pixel needs at least this gradient (grey levels per pixel) to be kept.
const MIN_GRADIENT: f32 = 4.0;
/// Tukey's weight falls to zero at this many robust standard deviations of the
/// residuals, which are taken as at least [`MIN_SIGMA`] grey levels.
const TUKEY: f64 = 4.685;
const MIN_SIGMA: f64 = 1.5;
/// An alignment that keeps less than this share of its pixels as inliers says nothing.
const MIN_INLIERS: f64 = 0.4;

/// One alignment: how the camera has turned since its background was trained, as a
/// rotation vector in its own frame (x right, y down the image, z along the view; radians),
/// and how far that moves its image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shift {
    pub rotation_rad: DVec3,
    /// The most the turn moves any of a 3 x 3 grid of points spread over the image, pixels.
    pub moved_px: f64,
}

impl Shift {
    /// Whether `other` is a turn more than about a pixel away.
    pub fn differs(&self, other: &Shift, focal_px: f64) -> bool {
        (self.rotation_rad - other.rotation_rad).length() * focal_px > 1.0
    }

    /// The turn as a rotation matrix (applied to camera coordinates).
    pub fn matrix(&self) -> DMat3 {
        crate::geometry::rodrigues(self.rotation_rad)
    }
}

/// A grey image.
#[derive(Debug, Clone)]
struct Grey {
    width: usize,
    height: usize,
    pixels: Vec<f32>,
}

impl Grey {
    fn from_rgb(rgb: &[u8], width: usize, height: usize, factor: usize) -> Grey {
        let (w, h) = (width / factor, height / factor);
        let mut pixels = vec![0.0f32; w * h];
        let scale = 1.0 / (factor * factor) as f32;
        for y in 0..h {
            for x in 0..w {
                let mut sum = 0.0f32;
                for dy in 0..factor {
                    let row = (y * factor + dy) * width;
                    for dx in 0..factor {
                        let i = (row + x * factor + dx) * 3;
                        sum += 0.299 * rgb[i] as f32
                            + 0.587 * rgb[i + 1] as f32
                            + 0.114 * rgb[i + 2] as f32;
                    }
                }
                pixels[y * w + x] = sum * scale;
            }
        }
        Grey {
            width: w,
            height: h,
            pixels,
        }
    }

    fn half(&self) -> Grey {
        let (w, h) = (self.width / 2, self.height / 2);
        let mut pixels = vec![0.0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let at = |dx: usize, dy: usize| self.pixels[(2 * y + dy) * self.width + 2 * x + dx];
                pixels[y * w + x] = 0.25 * (at(0, 0) + at(1, 0) + at(0, 1) + at(1, 1));
            }
        }
        Grey {
            width: w,
            height: h,
            pixels,
        }
    }

    /// Levels `FINEST..=COARSEST` of the pyramid of an RGB frame, each less its local
    /// mean: the light's slow changes over the image (a lamp's pool, a window's patch, a
    /// vignette) go, the texture stays.
    fn pyramid(rgb: &[u8], width: usize, height: usize) -> Vec<Grey> {
        let mut levels = vec![Grey::from_rgb(rgb, width, height, 1 << FINEST)];
        for _ in FINEST..COARSEST {
            let next = levels[levels.len() - 1].half();
            levels.push(next);
        }
        levels.iter().map(Grey::less_local_mean).collect()
    }

    /// The image less its mean over a square of `2 * LOCAL_RADIUS + 1` pixels.
    fn less_local_mean(&self) -> Grey {
        let (w, h) = (self.width, self.height);
        // Summed-area table, one row and column of zeros in front.
        let mut sums = vec![0.0f64; (w + 1) * (h + 1)];
        for y in 0..h {
            let mut row = 0.0;
            for x in 0..w {
                row += self.pixels[y * w + x] as f64;
                sums[(y + 1) * (w + 1) + x + 1] = sums[y * (w + 1) + x + 1] + row;
            }
        }
        let mut pixels = vec![0.0f32; w * h];
        for y in 0..h {
            let (y0, y1) = (
                y.saturating_sub(LOCAL_RADIUS),
                (y + LOCAL_RADIUS + 1).min(h),
            );
            for x in 0..w {
                let (x0, x1) = (
                    x.saturating_sub(LOCAL_RADIUS),
                    (x + LOCAL_RADIUS + 1).min(w),
                );
                let at = |u: usize, v: usize| sums[v * (w + 1) + u];
                let sum = at(x1, y1) + at(x0, y0) - at(x0, y1) - at(x1, y0);
                let mean = sum / ((x1 - x0) * (y1 - y0)) as f64;
                pixels[y * w + x] = self.pixels[y * w + x] - mean as f32;
            }
        }
        Grey {
            width: w,
            height: h,
            pixels,
        }
    }

    /// Bilinear value and gradient at (x, y); `None` outside.
    fn sample(&self, x: f64, y: f64) -> Option<(f32, f32, f32)> {
        if x < 1.0 || y < 1.0 || x >= (self.width - 2) as f64 || y >= (self.height - 2) as f64 {
            return None;
        }
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let at = |u: usize, v: usize| self.pixels[v * self.width + u];
        let bilinear = |u: usize, v: usize| {
            (1.0 - fx) * (1.0 - fy) * at(u, v)
                + fx * (1.0 - fy) * at(u + 1, v)
                + (1.0 - fx) * fy * at(u, v + 1)
                + fx * fy * at(u + 1, v + 1)
        };
        let value = bilinear(x0, y0);
        let gx = 0.5 * (bilinear(x0 + 1, y0) - bilinear(x0 - 1, y0));
        let gy = 0.5 * (bilinear(x0, y0 + 1) - bilinear(x0, y0 - 1));
        Some((value, gx, gy))
    }
}

/// A reference pixel of one level: where it is and its grey value.
#[derive(Debug, Clone, Copy)]
struct Texel {
    x: f32,
    y: f32,
    value: f32,
    /// Its ray in the camera's frame (undistorted, z = 1).
    ray: DVec3,
}

/// One camera's reference: the textured pixels of its calibrated background, per level.
#[derive(Debug, Clone)]
pub struct Reference {
    camera: Camera,
    width_px: u32,
    height_px: u32,
    /// Per level, `FINEST..=COARSEST`.
    texels: Vec<Vec<Texel>>,
    /// The background itself, to move where a knocked camera now sees it.
    background: CameraBackground,
}

impl Reference {
    /// `None` where the background is not the camera's size.
    pub fn new(background: &CameraBackground, camera: &Camera) -> Option<Reference> {
        if (background.width_px, background.height_px) != (camera.width_px(), camera.height_px()) {
            return None;
        }
        let (w, h) = (background.width_px as usize, background.height_px as usize);
        let levels = Grey::pyramid(&background.mean, w, h);
        let texels = levels
            .iter()
            .enumerate()
            .map(|(k, level)| {
                let scale = (1usize << (FINEST + k)) as f64;
                let mut texels = textured(level, if k == 0 { CELL_PX } else { CELL_PX / 2 });
                for t in &mut texels {
                    let pixel = DVec2::new(t.x as f64 + 0.5, t.y as f64 + 0.5) * scale - 0.5;
                    t.ray = camera.pixel_to_normalized(pixel).extend(1.0);
                }
                texels
            })
            .collect();
        Some(Reference {
            camera: camera.clone(),
            width_px: background.width_px,
            height_px: background.height_px,
            texels,
            background: background.clone(),
        })
    }

    /// The calibrated background as it is.
    pub fn background(&self) -> &CameraBackground {
        &self.background
    }

    /// The calibrated background moved as `shift` says the camera's image has: what the
    /// knocked camera sees of the empty room. Pixels it now sees that the background never
    /// showed get the widest spread, so they are never foreground.
    pub fn moved_background(&self, shift: &Shift) -> CameraBackground {
        let b = &self.background;
        let (w, h) = (b.width_px as usize, b.height_px as usize);
        // A frame pixel shows what the background showed along the ray turned back.
        let back = shift.matrix().transpose();
        let rows: Vec<(Vec<u8>, Vec<u8>)> = (0..h)
            .into_par_iter()
            .map(|y| {
                let mut mean = vec![0u8; w * 3];
                let mut spread = vec![u8::MAX; w];
                for x in 0..w {
                    let Some(src) = self.turned_px(&back, DVec2::new(x as f64, y as f64)) else {
                        continue;
                    };
                    let (sx, sy) = (src.x.round(), src.y.round());
                    if sx < 0.0 || sy < 0.0 || sx >= w as f64 || sy >= h as f64 {
                        continue;
                    }
                    let j = sy as usize * w + sx as usize;
                    mean[3 * x..3 * x + 3].copy_from_slice(&b.mean[3 * j..3 * j + 3]);
                    spread[x] = b.spread[j];
                }
                (mean, spread)
            })
            .collect();
        let (mut mean, mut spread) = (Vec::with_capacity(w * h * 3), Vec::with_capacity(w * h));
        for (m, s) in rows {
            mean.extend(m);
            spread.extend(s);
        }
        CameraBackground {
            camera: b.camera.clone(),
            width_px: b.width_px,
            height_px: b.height_px,
            mean,
            spread,
        }
    }

    /// What turns a camera's frames, turned by `shift`, back onto its calibrated view:
    /// for each pixel of that view, where the turned camera's frame shows it.
    pub fn steady(&self, shift: &Shift) -> Steady {
        let (w, h) = (self.width_px as usize, self.height_px as usize);
        let turn = shift.matrix();
        let source_px: Vec<[f32; 2]> = (0..h)
            .into_par_iter()
            .flat_map_iter(|y| {
                let turn = &turn;
                (0..w).map(
                    move |x| match self.turned_px(turn, DVec2::new(x as f64, y as f64)) {
                        Some(src) => [src.x as f32, src.y as f32],
                        None => [f32::NAN; 2],
                    },
                )
            })
            .collect();
        Steady {
            shift: *shift,
            width_px: self.width_px,
            height_px: self.height_px,
            source_px,
            fill: self.background.mean.clone(),
        }
    }

    /// Aligns `frame` to the reference, leaving out `boxes` (the people's spans, frame
    /// pixels). `None` where the frame does not fit the reference, too little texture is
    /// left or the alignment does not hold (a blackout, a frame of another scene).
    pub fn align(&self, frame: &RgbImage, boxes: &[Span]) -> Option<Shift> {
        if frame.width() != self.width_px || frame.height() != self.height_px {
            return None;
        }
        let levels = Grey::pyramid(
            frame.as_raw(),
            frame.width() as usize,
            frame.height() as usize,
        );
        let k = *self.camera.intrinsics();
        // The turn, and the light: gain, offset.
        let (mut turn, mut gain, mut offset) = (DMat3::IDENTITY, 1.0f64, 0.0f64);
        let mut inliers = 0.0;
        for level in (FINEST..=COARSEST).rev() {
            let image = &levels[level - FINEST];
            let scale = (1usize << level) as f64;
            let texels: Vec<&Texel> = self.texels[level - FINEST]
                .iter()
                .filter(|t| {
                    let (u, v) = ((t.x as f64 + 0.5) * scale, (t.y as f64 + 0.5) * scale);
                    !boxes.iter().any(|b| {
                        let margin = 0.25 * (b.u1 - b.u0) as f64 + scale;
                        u >= b.u0 as f64 - margin
                            && u < b.u1 as f64 + margin
                            && v >= b.v0 as f64 - margin
                            && v < b.v1 as f64 + margin
                    })
                })
                .collect();
            // A coarse level that the people leave too little texture is skipped.
            if texels.len() < MIN_TEXELS {
                if level == FINEST {
                    return None;
                }
                continue;
            }
            for _ in 0..ITERATIONS {
                let mut normal = [[0.0f64; 5]; 5];
                let mut rhs = [0.0f64; 5];
                // Residuals first, for their spread; then Tukey's weights, which give a
                // pixel that does not match at all (a person not yet tracked, a moved
                // chair) no say.
                let mut samples: Vec<(f64, [f64; 5])> = Vec::with_capacity(texels.len());
                for t in &texels {
                    let r = turn * t.ray;
                    if r.z <= 1e-6 {
                        continue;
                    }
                    let n = DVec2::new(r.x / r.z, r.y / r.z);
                    let p = (self.camera.normalized_to_pixel(n) + 0.5) / scale - 0.5;
                    let Some((value, gx, gy)) = image.sample(p.x, p.y) else {
                        continue;
                    };
                    let residual = value as f64 - gain * t.value as f64 - offset;
                    // d(pixel)/d(turn): a small turn w more moves the ray by w x r; the
                    // lens's own bending is left out of the derivative.
                    let (gx, gy) = (gx as f64 / scale, gy as f64 / scale);
                    let mut j = [0.0; 5];
                    for (axis, e) in [DVec3::X, DVec3::Y, DVec3::Z].into_iter().enumerate() {
                        let dr = e.cross(r);
                        let du = k.fx_px * (dr.x / r.z - r.x * dr.z / (r.z * r.z));
                        let dv = k.fy_px * (dr.y / r.z - r.y * dr.z / (r.z * r.z));
                        j[axis] = gx * du + gy * dv;
                    }
                    j[3] = -(t.value as f64);
                    j[4] = -1.0;
                    samples.push((residual, j));
                }
                let total = texels.len() as f64;
                if samples.len() < MIN_TEXELS {
                    return None;
                }
                let mut abs: Vec<f64> = samples.iter().map(|(r, _)| r.abs()).collect();
                abs.sort_by(f64::total_cmp);
                let sigma = (1.4826 * abs[abs.len() / 2]).max(MIN_SIGMA);
                let knee = TUKEY * sigma;
                let mut kept = 0.0;
                for &(r, j) in &samples {
                    if r.abs() >= knee {
                        continue;
                    }
                    kept += 1.0;
                    let u = 1.0 - (r / knee).powi(2);
                    let weight = u * u;
                    for a in 0..5 {
                        rhs[a] -= weight * j[a] * r;
                        for b in 0..5 {
                            normal[a][b] += weight * j[a] * j[b];
                        }
                    }
                }
                inliers = kept / total;
                for (a, row) in normal.iter_mut().enumerate() {
                    row[a] *= 1.0 + 1e-3;
                    row[a] += 1e-6;
                }
                let step = solve5(normal, rhs)?;
                turn = crate::geometry::rodrigues(DVec3::new(step[0], step[1], step[2])) * turn;
                gain += step[3];
                offset += step[4];
                if !(turn.is_finite() && gain.is_finite() && offset.is_finite()) {
                    return None;
                }
            }
        }
        if inliers < MIN_INLIERS || gain <= 0.1 {
            return None;
        }
        let (axis, angle) = glam::DQuat::from_mat3(&turn).to_axis_angle();
        let rotation_rad = axis * angle;
        Some(Shift {
            rotation_rad,
            moved_px: self.moved_px(&turn),
        })
    }

    /// The most `turn` moves any of a 3 x 3 grid of points over the image, pixels.
    fn moved_px(&self, turn: &DMat3) -> f64 {
        let (w, h) = (self.width_px as f64, self.height_px as f64);
        let mut most: f64 = 0.0;
        for i in 0..3 {
            for j in 0..3 {
                let p = DVec2::new(w * (0.1 + 0.4 * i as f64), h * (0.1 + 0.4 * j as f64));
                let Some(q) = self.turned_px(turn, p) else {
                    return f64::INFINITY;
                };
                most = most.max(q.distance(p));
            }
        }
        most
    }

    /// Where `pixel`'s ray, turned by `turn` (in the camera's frame), meets the image;
    /// `None` where it turns behind the camera.
    fn turned_px(&self, turn: &DMat3, pixel: DVec2) -> Option<DVec2> {
        let r = *turn * self.camera.pixel_to_normalized(pixel).extend(1.0);
        (r.z > 1e-6).then(|| {
            self.camera
                .normalized_to_pixel(DVec2::new(r.x / r.z, r.y / r.z))
        })
    }
}

/// A knocked camera's frames turned back onto its calibrated view ([`Reference::steady`]):
/// its segmentation against its calibrated background, and its boxes from its calibration,
/// hold again. A turn about the camera's own centre moves every depth alike, so this is
/// exact for a turn; a shift of the camera's position is taken up as the turn nearest it.
#[derive(Debug, Clone)]
pub struct Steady {
    /// The turn it undoes.
    pub shift: Shift,
    width_px: u32,
    height_px: u32,
    /// Per pixel of the calibrated view, row by row: where the frame shows it (NaN where
    /// the turned camera does not see it).
    source_px: Vec<[f32; 2]>,
    /// What stands in where the frame does not reach: the calibrated background's mean, so
    /// that it is never foreground.
    fill: Vec<u8>,
}

impl Steady {
    /// `frame` turned back, sampled bilinearly; `None` where it is not the camera's size.
    pub fn apply(&self, frame: &RgbImage) -> Option<RgbImage> {
        if (frame.width(), frame.height()) != (self.width_px, self.height_px) {
            return None;
        }
        let (w, h) = (self.width_px as usize, self.height_px as usize);
        let src = frame.as_raw();
        let mut out = vec![0u8; w * h * 3];
        out.par_chunks_mut(w * 3).enumerate().for_each(|(y, row)| {
            for x in 0..w {
                let i = y * w + x;
                let [sx, sy] = self.source_px[i];
                let px = &mut row[3 * x..3 * x + 3];
                if !(sx >= 0.0 && sy >= 0.0 && sx <= (w - 1) as f32 && sy <= (h - 1) as f32) {
                    px.copy_from_slice(&self.fill[3 * i..3 * i + 3]);
                    continue;
                }
                let (x0, y0) = (sx as usize, sy as usize);
                let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
                let (fx, fy) = (sx - x0 as f32, sy - y0 as f32);
                for (k, value) in px.iter_mut().enumerate() {
                    let at = |u: usize, v: usize| src[3 * (v * w + u) + k] as f32;
                    let top = at(x0, y0) + fx * (at(x1, y0) - at(x0, y0));
                    let bottom = at(x0, y1) + fx * (at(x1, y1) - at(x0, y1));
                    *value = (top + fy * (bottom - top)).round().clamp(0.0, 255.0) as u8;
                }
            }
        });
        RgbImage::from_raw(self.width_px, self.height_px, out)
    }
}

/// The most textured pixel of each cell, where it is textured at all.
fn textured(level: &Grey, cell_px: usize) -> Vec<Texel> {
    let mut texels = Vec::new();
    for cy in (2..level.height.saturating_sub(2)).step_by(cell_px) {
        for cx in (2..level.width.saturating_sub(2)).step_by(cell_px) {
            let mut best: Option<(f32, usize, usize)> = None;
            for y in cy..(cy + cell_px).min(level.height - 2) {
                for x in cx..(cx + cell_px).min(level.width - 2) {
                    let at = |u: usize, v: usize| level.pixels[v * level.width + u];
                    let gx = 0.5 * (at(x + 1, y) - at(x - 1, y));
                    let gy = 0.5 * (at(x, y + 1) - at(x, y - 1));
                    let g = gx.hypot(gy);
                    if g >= MIN_GRADIENT && best.is_none_or(|(b, ..)| g > b) {
                        best = Some((g, x, y));
                    }
                }
            }
            if let Some((_, x, y)) = best {
                texels.push(Texel {
                    x: x as f32,
                    y: y as f32,
                    value: level.pixels[y * level.width + x],
                    ray: DVec3::ZERO,
                });
            }
        }
    }
    texels
}

/// Solves a symmetric 5x5 system by Gaussian elimination with partial pivoting.
#[allow(clippy::needless_range_loop)] // the elimination reads as it is written in books
fn solve5(mut a: [[f64; 5]; 5], mut b: [f64; 5]) -> Option<[f64; 5]> {
    for col in 0..5 {
        let pivot = (col..5).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs() < 1e-12 {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        for row in col + 1..5 {
            let f = a[row][col] / a[col][col];
            for k in col..5 {
                a[row][k] -= f * a[col][k];
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; 5];
    for row in (0..5).rev() {
        let s: f64 = (row + 1..5).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - s) / a[row][row];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Distortion, Intrinsics};

    fn camera() -> Camera {
        Camera::looking_at(
            "c",
            752,
            480,
            Intrinsics {
                fx_px: 418.0,
                fy_px: 419.5,
                cx_px: 378.0,
                cy_px: 241.0,
                skew_px: 0.0,
            },
            Distortion {
                k1: -0.07,
                ..Distortion::default()
            },
            DVec3::new(4.0, 4.0, 2.6),
            DVec3::ZERO,
        )
    }

    /// A textured background: value noise at two scales, like a floor's and a wall's
    /// texture (not periodic, so no level of the pyramid sees it aliased).
    fn background() -> CameraBackground {
        let (w, h) = (752u32, 480u32);
        let hash = |i: i64, j: i64, salt: i64| -> f32 {
            let mut x = (i * 73_856_093) ^ (j * 19_349_663) ^ (salt * 83_492_791);
            x = (x ^ (x >> 13)).wrapping_mul(0x5bd1_e995);
            ((x ^ (x >> 15)) & 0xffff) as f32 / 65535.0
        };
        let noise = |x: f32, y: f32, cell: f32, salt: i64| {
            let (gx, gy) = (x / cell, y / cell);
            let (i, j) = (gx.floor() as i64, gy.floor() as i64);
            let (fx, fy) = (gx - gx.floor(), gy - gy.floor());
            let v = |a: i64, b: i64| hash(i + a, j + b, salt);
            (1.0 - fx) * (1.0 - fy) * v(0, 0)
                + fx * (1.0 - fy) * v(1, 0)
                + (1.0 - fx) * fy * v(0, 1)
                + fx * fy * v(1, 1)
        };
        let mut mean = Vec::with_capacity((w * h * 3) as usize);
        for y in 0..h {
            for x in 0..w {
                let (xf, yf) = (x as f32, y as f32);
                let v = 40.0 + 120.0 * noise(xf, yf, 40.0, 1) + 70.0 * noise(xf, yf, 9.0, 2);
                let v = v.clamp(0.0, 255.0) as u8;
                mean.extend([v, v, v]);
            }
        }
        CameraBackground {
            camera: "c".into(),
            width_px: w,
            height_px: h,
            spread: vec![4; (w * h) as usize],
            mean,
        }
    }

    fn frame(b: &CameraBackground, gain: f32) -> RgbImage {
        let pixels = b
            .mean
            .iter()
            .map(|&v| (v as f32 * gain).min(255.0) as u8)
            .collect();
        RgbImage::from_raw(b.width_px, b.height_px, pixels).unwrap()
    }

    #[test]
    fn a_still_camera_has_not_moved_whatever_the_light() {
        let reference = Reference::new(&background(), &camera()).unwrap();
        let shift = reference
            .align(&frame(&background(), 0.6), &[])
            .expect("aligned");
        assert!(shift.moved_px < 0.5, "{shift:?}");
    }

    #[test]
    fn a_knocked_camera_is_seen_to_have_turned() {
        let reference = Reference::new(&background(), &camera()).unwrap();
        let knock = Shift {
            rotation_rad: DVec3::new(
                -1.0f64.to_radians(),
                2.0f64.to_radians(),
                0.3f64.to_radians(),
            ),
            moved_px: 0.0,
        };
        let knocked = reference.moved_background(&knock);
        let shift = reference
            .align(&frame(&knocked, 1.0), &[])
            .expect("aligned");
        let off = (shift.rotation_rad - knock.rotation_rad)
            .length()
            .to_degrees();
        assert!(off < 0.1, "{shift:?}, {off} degrees off");
        assert!(shift.moved_px > 14.0, "{shift:?}");
    }

    #[test]
    fn a_knocked_cameras_frame_is_turned_back_onto_its_calibration() {
        let b = background();
        let reference = Reference::new(&b, &camera()).unwrap();
        let knock = Shift {
            rotation_rad: DVec3::new(-1.0f64.to_radians(), 2.0f64.to_radians(), 0.0),
            moved_px: 0.0,
        };
        let knocked = frame(&reference.moved_background(&knock), 1.0);
        let shift = reference.align(&knocked, &[]).expect("aligned");
        let steadied = reference.steady(&shift).apply(&knocked).expect("same size");
        // Away from the border the knocked camera no longer sees, the steadied frame is
        // the background within the nearest-pixel resampling of the knock itself.
        let mean_error = |image: &RgbImage| {
            let (mut sum, mut n) = (0.0, 0.0);
            for y in 40..440 {
                for x in 60..692 {
                    let i = 3 * (y * 752 + x);
                    sum += (image.as_raw()[i] as f64 - b.mean[i] as f64).abs();
                    n += 1.0;
                }
            }
            sum / n
        };
        let (before, after) = (mean_error(&knocked), mean_error(&steadied));
        assert!(
            after < 0.2 * before,
            "{before} grey levels off before, {after} after"
        );
        assert!(after < 6.0, "{after} grey levels off");
        assert!(
            reference
                .steady(&shift)
                .apply(&RgbImage::new(10, 10))
                .is_none()
        );
    }
}
