//! How far a camera's image has moved against its calibrated background: a direct
//! (Lucas-Kanade) alignment of the current frame to the background the camera was
//! trained on, for a shift right and down and a roll about the image centre, with a gain
//! and an offset for the light.
//!
//! A camera that has not moved sees its background where it was, whatever the light, the
//! lens or the people do: they change the pixels' values, not where the floor's and the
//! walls' texture lies. A knocked camera sees all of it moved. The alignment works on a
//! coarse-to-fine pyramid of grey images (an eighth, a sixteenth and a quarter of the
//! frame's size are not enough to find sub-pixel texture, so the finest level is a
//! quarter), on the textured pixels of the reference only, and leaves out the people's
//! boxes and, by a robust weight, whatever else does not match (a lamp's pool, a moved
//! chair, glare).

use glam::DVec2;
use image::RgbImage;

use crate::background::CameraBackground;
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

/// One alignment: the image's shift against the reference (pixels of the frame, right
/// and down) and its roll (radians, clockwise in the image).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shift {
    pub shift_px: DVec2,
    pub roll_rad: f64,
}

impl Shift {
    /// How far the image moved at `radius_px` from the centre, at most: the length of the
    /// shift plus what the roll moves there.
    pub fn moved_px(&self, radius_px: f64) -> f64 {
        self.shift_px.length() + self.roll_rad.abs() * radius_px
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
}

/// One camera's reference: the textured pixels of its calibrated background, per level.
#[derive(Debug, Clone)]
pub struct Reference {
    width_px: u32,
    height_px: u32,
    /// Per level, `FINEST..=COARSEST`.
    texels: Vec<Vec<Texel>>,
}

impl Reference {
    pub fn new(background: &CameraBackground) -> Reference {
        let (w, h) = (background.width_px as usize, background.height_px as usize);
        let levels = Grey::pyramid(&background.mean, w, h);
        let texels = levels
            .iter()
            .enumerate()
            .map(|(k, level)| textured(level, if k == 0 { CELL_PX } else { CELL_PX / 2 }))
            .collect();
        Reference {
            width_px: background.width_px,
            height_px: background.height_px,
            texels,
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
        let centre = DVec2::new(self.width_px as f64 / 2.0, self.height_px as f64 / 2.0);
        // Parameters in frame pixels: shift x, shift y, roll; and the light: gain, offset.
        let (mut shift, mut roll, mut gain, mut offset) = (DVec2::ZERO, 0.0f64, 1.0f64, 0.0f64);
        let mut inliers = 0.0;
        for level in (FINEST..=COARSEST).rev() {
            let image = &levels[level - FINEST];
            let scale = (1usize << level) as f64;
            let texels: Vec<Texel> = self.texels[level - FINEST]
                .iter()
                .copied()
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
            let c = centre / scale;
            for _ in 0..ITERATIONS {
                let (sin, cos) = roll.sin_cos();
                let mut normal = [[0.0f64; 5]; 5];
                let mut rhs = [0.0f64; 5];
                // Residuals first, for their spread; then Tukey's weights, which give a
                // pixel that does not match at all (a person not yet tracked, a moved
                // chair) no say.
                let mut samples: Vec<(f64, [f64; 5])> = Vec::with_capacity(texels.len());
                for t in &texels {
                    let (px, py) = (t.x as f64 - c.x, t.y as f64 - c.y);
                    let x = c.x + cos * px - sin * py + shift.x / scale;
                    let y = c.y + sin * px + cos * py + shift.y / scale;
                    let Some((value, gx, gy)) = image.sample(x, y) else {
                        continue;
                    };
                    let r = value as f64 - gain * t.value as f64 - offset;
                    let (gx, gy) = (gx as f64, gy as f64);
                    // d(x, y)/d(roll) at the current roll.
                    let (dxr, dyr) = (-sin * px - cos * py, cos * px - sin * py);
                    let j = [
                        gx / scale,
                        gy / scale,
                        gx * dxr + gy * dyr,
                        -(t.value as f64),
                        -1.0,
                    ];
                    samples.push((r, j));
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
                inliers = if total > 0.0 { kept / total } else { 0.0 };
                for (a, row) in normal.iter_mut().enumerate() {
                    row[a] *= 1.0 + 1e-3;
                    row[a] += 1e-6;
                }
                let step = solve5(normal, rhs)?;
                shift += DVec2::new(step[0], step[1]);
                roll += step[2];
                gain += step[3];
                offset += step[4];
                if !(shift.is_finite() && roll.is_finite() && gain.is_finite()) {
                    return None;
                }
            }
        }
        if std::env::var_os("CUETRACK_HEALTH_DEBUG").is_some() {
            eprintln!("ALIGN inliers {inliers:.2} gain {gain:.2} shift {shift:?} roll {roll:.4}");
        }
        (inliers >= MIN_INLIERS && gain > 0.1).then_some(Shift {
            shift_px: shift,
            roll_rad: roll,
        })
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
                });
            }
        }
    }
    texels
}

/// Solves a symmetric 5x5 system by Gaussian elimination with partial pivoting.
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

    /// A textured background (random blobs on a gradient) and the same scene shifted.
    fn scene(shift: (i64, i64), gain: f32) -> (CameraBackground, RgbImage) {
        let (w, h) = (752u32, 480u32);
        let value = |x: i64, y: i64| -> u8 {
            let (xf, yf) = (x as f32, y as f32);
            let v = 100.0
                + 50.0 * ((xf / 23.0).sin() * (yf / 17.0).cos())
                + 30.0 * ((xf / 7.3 + yf / 11.0).sin());
            v.clamp(0.0, 255.0) as u8
        };
        let mut mean = Vec::with_capacity((w * h * 3) as usize);
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                let v = value(x, y);
                mean.extend([v, v, v]);
            }
        }
        let frame = RgbImage::from_fn(w, h, |x, y| {
            let v = (value(x as i64 - shift.0, y as i64 - shift.1) as f32 * gain).min(255.0) as u8;
            image::Rgb([v, v, v])
        });
        let background = CameraBackground {
            camera: "c".into(),
            width_px: w,
            height_px: h,
            spread: vec![4; (w * h) as usize],
            mean,
        };
        (background, frame)
    }

    #[test]
    fn a_still_camera_has_not_moved_whatever_the_light() {
        let (background, frame) = scene((0, 0), 0.6);
        let shift = Reference::new(&background)
            .align(&frame, &[])
            .expect("aligned");
        assert!(shift.moved_px(200.0) < 0.5, "{shift:?}");
    }

    #[test]
    fn a_knocked_camera_is_seen_to_have_moved() {
        let (background, frame) = scene((14, -7), 1.0);
        let shift = Reference::new(&background)
            .align(&frame, &[])
            .expect("aligned");
        assert!(
            (shift.shift_px - DVec2::new(14.0, -7.0)).length() < 1.0,
            "{shift:?}"
        );
    }
}
