//! Per-camera frame state, kept once per camera and shared by the cues: the current and the
//! previous frame as grey-level pyramids.
//!
//! Grey levels are BT.601 luma in integer arithmetic, `(77 R + 150 G + 29 B + 128) >> 8`,
//! in [0, 255]. Level 0 is the camera's full resolution; each further level halves it
//! (width and height rounded down, each pixel the rounded mean of a 2x2 block), so a
//! pixel `(u, v)` of level `l` covers full-resolution pixels `(2^l u .. 2^l (u + 1), ...)`.
//! Everything here is integer: the same on every machine and on the GPU.

use image::RgbImage;
use multiversion::multiversion;

/// Levels of each pyramid: full and half resolution (what the cues read).
pub const LEVELS: usize = 2;

/// One grey-level image, row-major.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Grey {
    pub width_px: u32,
    pub height_px: u32,
    pub pixels: Vec<u8>,
}

impl Grey {
    #[inline]
    pub fn at(&self, u: u32, v: u32) -> u8 {
        self.pixels[(v * self.width_px + u) as usize]
    }

    /// The luma of an RGB image.
    pub fn from_rgb(image: &RgbImage, out: &mut Grey) {
        out.width_px = image.width();
        out.height_px = image.height();
        let n = image.as_raw().len() / 3;
        out.pixels.resize(n, 0);
        luma_into(image.as_raw(), &mut out.pixels);
    }

    /// Half the size: the rounded mean of each 2x2 block.
    pub fn downsample(&self, out: &mut Grey) {
        let (w, h) = (self.width_px / 2, self.height_px / 2);
        out.width_px = w;
        out.height_px = h;
        out.pixels.resize((w * h) as usize, 0);
        halve(
            &self.pixels,
            self.width_px as usize,
            &mut out.pixels,
            w as usize,
        );
    }
}

/// The luma of interleaved RGB, one grey level per pixel (a slice of known length, so
/// that the loop vectorises).
#[multiversion(targets("x86_64+avx2"))]
fn luma_into(rgb: &[u8], out: &mut [u8]) {
    for (o, rgb) in out.iter_mut().zip(rgb.chunks_exact(3)) {
        *o = luma(rgb);
    }
}

/// [`Grey::downsample`]'s loop: `out` rows of `w` pixels, each the rounded mean of a 2x2
/// block of `pixels` (rows of `sw`).
#[multiversion(targets("x86_64+avx2"))]
fn halve(pixels: &[u8], sw: usize, out: &mut [u8], w: usize) {
    if w == 0 {
        return;
    }
    for (v, row) in out.chunks_exact_mut(w).enumerate() {
        let top = &pixels[2 * v * sw..2 * v * sw + sw];
        let bottom = &pixels[(2 * v + 1) * sw..(2 * v + 1) * sw + sw];
        for (u, o) in row.iter_mut().enumerate() {
            let s = top[2 * u] as u32
                + top[2 * u + 1] as u32
                + bottom[2 * u] as u32
                + bottom[2 * u + 1] as u32;
            *o = ((s + 2) >> 2) as u8;
        }
    }
}

#[inline]
fn luma(rgb: &[u8]) -> u8 {
    ((77 * rgb[0] as u32 + 150 * rgb[1] as u32 + 29 * rgb[2] as u32 + 128) >> 8) as u8
}

/// A grey-level pyramid, level 0 first.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Pyramid {
    pub levels: [Grey; LEVELS],
}

impl Pyramid {
    pub fn build(image: &RgbImage, out: &mut Pyramid) {
        Grey::from_rgb(image, &mut out.levels[0]);
        for l in 1..LEVELS {
            let (done, rest) = out.levels.split_at_mut(l);
            done[l - 1].downsample(&mut rest[0]);
        }
    }
}

/// One camera's frame state.
#[derive(Debug, Clone, Default)]
pub struct CameraFrames {
    pub current: Pyramid,
    /// The camera's previous frame, `None` at its first frame, or after a frame set it
    /// missed (the motion cues then have nothing to compare with).
    pub previous: Option<Pyramid>,
}

impl CameraFrames {
    /// Moves the current frame to `previous` and builds the new one from `image` (the
    /// buffers are reused).
    pub fn advance(&mut self, image: &RgbImage) {
        let mut next = self.previous.take().unwrap_or_default();
        std::mem::swap(&mut next, &mut self.current);
        self.previous = Some(next);
        Pyramid::build(image, &mut self.current);
        if self
            .previous
            .as_ref()
            .map(|p| &p.levels[0])
            .map(|g| (g.width_px, g.height_px))
            != Some((
                self.current.levels[0].width_px,
                self.current.levels[0].height_px,
            ))
        {
            self.previous = None;
        }
    }

    /// A fresh state from a camera's first frame (or its first after a gap).
    pub fn first(image: &RgbImage) -> CameraFrames {
        let mut frames = CameraFrames::default();
        Pyramid::build(image, &mut frames.current);
        frames
    }
}

/// Every camera's frame state after a frame set: cameras that delivered advance, the others
/// lose their state (their next frame starts afresh).
pub fn advance_all(frames: &mut [Option<CameraFrames>], images: &[Option<RgbImage>]) {
    use rayon::prelude::*;
    frames
        .par_iter_mut()
        .zip(images.par_iter())
        .for_each(|(slot, image)| match (slot.as_mut(), image) {
            (Some(f), Some(image)) => f.advance(image),
            (None, Some(image)) => *slot = Some(CameraFrames::first(image)),
            (_, None) => *slot = None,
        });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn luma_and_pyramid_match_a_scalar_oracle_at_odd_sizes() {
        let (w, h) = (101u32, 77u32);
        let image = RgbImage::from_fn(w, h, |u, v| {
            image::Rgb([
                (u * 7 % 256) as u8,
                (v * 13 % 256) as u8,
                ((u + v) * 3 % 256) as u8,
            ])
        });
        let mut p = Pyramid::default();
        Pyramid::build(&image, &mut p);
        for v in 0..h {
            for u in 0..w {
                let [r, g, b] = image.get_pixel(u, v).0;
                let y = (0.299 * r as f64 + 0.587 * g as f64 + 0.114 * b as f64).round();
                assert!((p.levels[0].at(u, v) as f64 - y).abs() <= 1.0);
            }
        }
        assert_eq!((p.levels[1].width_px, p.levels[1].height_px), (50, 38));
        let l0 = &p.levels[0];
        let s = l0.at(4, 6) as u32 + l0.at(5, 6) as u32 + l0.at(4, 7) as u32 + l0.at(5, 7) as u32;
        assert_eq!(p.levels[1].at(2, 3) as u32, (s + 2) / 4);
    }

    #[test]
    fn a_missed_frame_set_drops_the_previous_frame() {
        let a = RgbImage::from_pixel(8, 8, image::Rgb([10, 10, 10]));
        let mut frames = vec![None];
        advance_all(&mut frames, &[Some(a.clone())]);
        assert!(frames[0].as_ref().unwrap().previous.is_none());
        advance_all(&mut frames, &[Some(a.clone())]);
        assert!(frames[0].as_ref().unwrap().previous.is_some());
        advance_all(&mut frames, &[None]);
        assert!(frames[0].is_none());
    }
}
