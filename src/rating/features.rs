//! What the rating classifiers see of a camera: per cue, a short feature vector in
//! [0, 1] computed from the camera's latest frame (and the one before), never from a
//! cue's own scores or from the fusion, so that no cue is rated by its agreement with
//! a fusion that includes it. Both backends compute them here, on the CPU, from the same
//! frames: the ratings, and so the weights, are the same on either.
//!
//! The frame is first subsampled every [`THUMB_STEP`] pixels ([`Thumb`]). The features:
//!
//! | cue | features |
//! |---|---|
//! | colour | the V-channel histogram ([`V_BINS`] bins, the paper's lighting feature), mean saturation, the fraction of nearly grey pixels, the V histogram's jump since the last rating; against the camera's background: contrast, saturation, the washed-out fraction |
//! | edges | mean gradient magnitude, its square root, the fractions above 0.1 and 0.25, mean V, the dark fraction, the jump; against the camera's background: sharpness, contrast, the washed-out fraction |
//! | motion | the changed fraction (frame difference > 15 of 255) and above 40, the mean absolute difference, the global brightness change, mean V, the jump |
//! | flow | the flow cue's own grid: tracked fraction, forward-backward error (px / 4, at most 1), the flow-magnitude histogram (4 bins); the mean absolute difference, mean V, the jump |
//!
//! The features against the background ([`Lens`]) compare the frame with the camera's
//! trained background: they see what a camera's lens does to the image whatever the
//! view holds (a defocus, a smudge, the sun in it), where the others describe the image
//! alone.

use image::RgbImage;

use crate::cue::{CueName, flow};
use crate::features::CameraFrames;

/// Every this many pixels, in both directions, a frame is sampled for the features.
pub const THUMB_STEP: u32 = 4;
/// Bins of the V (value) histogram.
pub const V_BINS: usize = 8;

/// A camera frame subsampled every [`THUMB_STEP`] pixels: what every frame set pays is a
/// copy of those pixels and their V; grey and saturation are derived when a rating needs
/// them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Thumb {
    pub width_px: u32,
    pub height_px: u32,
    /// R, G, B per sample.
    pub rgb: Vec<u8>,
    /// V = max(R, G, B).
    pub value: Vec<u8>,
}

impl Thumb {
    pub fn of(image: &RgbImage) -> Thumb {
        Thumb::of_raw(image.width(), image.height(), image.as_raw())
    }

    /// The thumb of an RGB image of `width` x `height` pixels, interleaved and row-major
    /// (a background model's mean); an empty thumb where `raw` is too short for them.
    pub fn of_raw(width: u32, height: u32, raw: &[u8]) -> Thumb {
        if raw.len() < width as usize * height as usize * 3 {
            return Thumb::default();
        }
        let (w, h) = (width.div_ceil(THUMB_STEP), height.div_ceil(THUMB_STEP));
        let n = (w * h) as usize;
        let (mut rgb, mut value) = (vec![0u8; 3 * n], vec![0u8; n]);
        let stride = width as usize * 3;
        let step = THUMB_STEP as usize;
        for (y, (rgb_row, value_row)) in rgb
            .chunks_exact_mut(3 * w as usize)
            .zip(value.chunks_exact_mut(w as usize))
            .enumerate()
        {
            let row = &raw[y * step * stride..][..stride];
            for (x, (out, v)) in rgb_row.chunks_exact_mut(3).zip(value_row).enumerate() {
                let px = &row[x * step * 3..x * step * 3 + 3];
                out.copy_from_slice(px);
                *v = px[0].max(px[1]).max(px[2]);
            }
        }
        Thumb {
            width_px: w,
            height_px: h,
            rgb,
            value,
        }
    }

    /// A thumb from its samples (as a camera node sends them); V is derived.
    pub fn from_rgb(width_px: u32, height_px: u32, rgb: Vec<u8>) -> Thumb {
        let value = rgb
            .chunks_exact(3)
            .map(|p| p[0].max(p[1]).max(p[2]))
            .collect();
        Thumb {
            width_px,
            height_px,
            rgb,
            value,
        }
    }

    /// Grey (Rec. 601 luma), 0..=255, per sample.
    pub fn grey(&self) -> Vec<u8> {
        self.rgb
            .chunks_exact(3)
            .map(|p| ((77 * p[0] as u32 + 150 * p[1] as u32 + 29 * p[2] as u32 + 128) >> 8) as u8)
            .collect()
    }

    /// S = (max - min) / max, in 0..=255, per sample.
    pub fn saturation(&self) -> Vec<u8> {
        self.rgb
            .chunks_exact(3)
            .map(|p| {
                let (max, min) = (p[0].max(p[1]).max(p[2]), p[0].min(p[1]).min(p[2]));
                if max == 0 {
                    0
                } else {
                    ((max - min) as u32 * 255 / max as u32) as u8
                }
            })
            .collect()
    }

    /// The V histogram, as fractions.
    pub fn v_histogram(&self) -> [f32; V_BINS] {
        let mut counts = [0u32; V_BINS];
        for &v in &self.value {
            counts[(v as usize * V_BINS) >> 8] += 1;
        }
        let n = self.value.len().max(1) as f32;
        counts.map(|c| c as f32 / n)
    }

    fn mean_value(&self) -> f32 {
        mean(self.value.iter().map(|&v| v as f32 / 255.0))
    }

    fn dark_fraction(&self) -> f32 {
        mean(self.value.iter().map(|&v| (v < 26) as u8 as f32))
    }
}

/// Half the L1 distance of two histograms of fractions, in [0, 1]: how much of the mass
/// moved.
pub fn histogram_jump(a: &[f32; V_BINS], b: &[f32; V_BINS]) -> f32 {
    (a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f32>() / 2.0).min(1.0)
}

fn mean(values: impl Iterator<Item = f32>) -> f32 {
    let (mut sum, mut n) = (0.0f64, 0u64);
    for v in values {
        sum += v as f64;
        n += 1;
    }
    if n == 0 { 0.0 } else { (sum / n as f64) as f32 }
}

/// How many features a cue's classifier takes.
pub fn len(cue: CueName) -> usize {
    match cue {
        CueName::Colour => V_BINS + 3 + 3,
        CueName::Edges => 7 + 3,
        CueName::Motion => 6,
        CueName::Flow => 9,
    }
}

/// What a camera shows the classifiers now.
pub struct View<'a> {
    pub thumb: &'a Thumb,
    /// The camera's previous thumb (`None` at its first frame or after a gap).
    pub previous: Option<&'a Thumb>,
    /// The V histogram's jump since the camera was last rated.
    pub jump: f32,
    /// The tracker's frame state of the camera (kept when a cue beyond colour is in use).
    pub frames: Option<&'a CameraFrames>,
    /// What the lens does to the thumb against the camera's trained background
    /// ([`Lens::of`]; [`Lens::CLEAR`] where none is known, as for footage rated without
    /// one: the lens features are then neutral).
    pub lens: Lens,
}

/// The features of `cue` in a camera ([`len`] of them, each in [0, 1]).
pub fn of(cue: CueName, view: &View<'_>) -> Vec<f32> {
    let t = view.thumb;
    let out = match cue {
        CueName::Colour => {
            let mut f = view.thumb.v_histogram().to_vec();
            let saturation = t.saturation();
            f.push(mean(saturation.iter().map(|&s| s as f32 / 255.0)));
            f.push(mean(saturation.iter().map(|&s| (s < 26) as u8 as f32)));
            f.push(view.jump);
            let lens = view.lens;
            f.extend([lens.contrast / 2.0, lens.saturation / 2.0, lens.washed]);
            f
        }
        CueName::Edges => {
            let g = gradients(t);
            let m = mean(g.iter().copied());
            let lens = view.lens;
            vec![
                m,
                m.sqrt(),
                mean(g.iter().map(|&x| (x > 0.1) as u8 as f32)),
                mean(g.iter().map(|&x| (x > 0.25) as u8 as f32)),
                t.mean_value(),
                t.dark_fraction(),
                view.jump,
                lens.sharpness / 2.0,
                lens.contrast / 2.0,
                lens.washed,
            ]
        }
        CueName::Motion => {
            let d = differences(t, view.previous);
            vec![
                d.changed,
                d.strongly_changed,
                d.mean_abs,
                d.global,
                t.mean_value(),
                view.jump,
            ]
        }
        CueName::Flow => {
            let mut f = flow::quality_of(view.frames);
            f[1] = (f[1] / 4.0).min(1.0);
            let d = differences(t, view.previous);
            f.extend([d.mean_abs, t.mean_value(), view.jump]);
            f
        }
    };
    debug_assert_eq!(out.len(), len(cue));
    out.into_iter()
        .map(|x| {
            if x.is_finite() {
                x.clamp(0.0, 1.0)
            } else {
                0.0
            }
        })
        .collect()
}

/// What the lens does to a camera's image, measured against its trained background on the
/// same samples: ratios are 1 for a clear lens, whatever the light's level (a dimmer room
/// scales the frame's spread, its mean and its gradients alike).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lens {
    /// The frame's coefficient of variation of grey over the background's: a smudge pulls
    /// the image towards grey and lowers it.
    pub contrast: f32,
    /// Mean gradient over the frame's spread, against the background's: a defocus lowers
    /// the gradients more than the spread.
    pub sharpness: f32,
    /// Mean saturation against the background's: glare and haze wash out colour.
    pub saturation: f32,
    /// The fraction of samples far brighter than the background in the frame's light
    /// (by over 40 levels): the sun in the lens.
    pub washed: f32,
}

/// Below this contrast against the background a lens is smudged: a hazed image (0.46-0.54
/// at a haze of 0.55) against clear ones (at least 0.89 through every lighting, lamp and
/// furniture scene measured).
pub const MIN_CONTRAST: f32 = 0.7;
/// Above this washed-out share the sun is in the lens (0.21-0.22 under the built-in
/// glare; at most 0.084 beside a lamp).
pub const MAX_WASHED: f32 = 0.15;

impl Lens {
    /// What is wrong with the lens, in words, where its image says so: its contrast has
    /// collapsed ([`MIN_CONTRAST`]) or a bloom washes it out ([`MAX_WASHED`]). The
    /// background test cannot segment such an image.
    pub fn trouble(&self) -> Option<String> {
        if self.washed > MAX_WASHED {
            Some(format!(
                "{:.0}% of its image is washed out: the sun in the lens?",
                100.0 * self.washed
            ))
        } else if self.contrast < MIN_CONTRAST {
            Some(format!(
                "its contrast is {:.2} of its background's: a smudged lens?",
                self.contrast
            ))
        } else {
            None
        }
    }

    /// Neutral: no background to compare with.
    pub const CLEAR: Lens = Lens {
        contrast: 1.0,
        sharpness: 1.0,
        saturation: 1.0,
        washed: 0.0,
    };

    /// The frame's lens against `background` (the same size), or [`Lens::CLEAR`].
    pub fn of(frame: &Thumb, background: Option<&Thumb>) -> Lens {
        let Some(b) = background.filter(|b| {
            (b.width_px, b.height_px) == (frame.width_px, frame.height_px)
                && b.rgb.len() == frame.rgb.len()
        }) else {
            return Lens::CLEAR;
        };
        let (gf, gb) = (frame.grey(), b.grey());
        let (mf, sf) = mean_and_spread(&gf);
        let (mb, sb) = mean_and_spread(&gb);
        if mf < 1.0 || mb < 1.0 || sf <= 0.0 || sb <= 0.0 {
            return Lens::CLEAR;
        }
        let contrast = (sf / mf) / (sb / mb);
        let (df, db) = (
            mean(gradients(frame).into_iter()),
            mean(gradients(b).into_iter()),
        );
        let sharpness = if db > 0.0 { (df / sf) / (db / sb) } else { 1.0 };
        let saturation_of = |t: &Thumb| mean(t.saturation().iter().map(|&s| s as f32));
        let (satf, satb) = (saturation_of(frame), saturation_of(b));
        let saturation = if satb > 0.0 { satf / satb } else { 1.0 };
        let gain = mf / mb;
        let washed = mean(
            gf.iter()
                .zip(&gb)
                .map(|(&f, &b)| (f as f32 > b as f32 * gain + 40.0) as u8 as f32),
        );
        Lens {
            contrast,
            sharpness,
            saturation,
            washed,
        }
    }
}

fn mean_and_spread(values: &[u8]) -> (f32, f32) {
    let n = values.len().max(1) as f64;
    let (mut sum, mut squares) = (0.0f64, 0.0f64);
    for &v in values {
        sum += v as f64;
        squares += (v as f64) * (v as f64);
    }
    let m = sum / n;
    (m as f32, (squares / n - m * m).max(0.0).sqrt() as f32)
}

/// Gradient magnitudes (|dx| + |dy| of central differences, over 2 x 255) inside the
/// thumb.
fn gradients(t: &Thumb) -> Vec<f32> {
    let (w, h) = (t.width_px as usize, t.height_px as usize);
    if w < 3 || h < 3 {
        return Vec::new();
    }
    let grey = t.grey();
    let mut out = Vec::with_capacity((w - 2) * (h - 2));
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let at = |x: usize, y: usize| grey[y * w + x] as i32;
            let dx = (at(x + 1, y) - at(x - 1, y)).abs();
            let dy = (at(x, y + 1) - at(x, y - 1)).abs();
            out.push((dx + dy) as f32 / 510.0);
        }
    }
    out
}

#[derive(Default)]
struct Differences {
    changed: f32,
    strongly_changed: f32,
    mean_abs: f32,
    global: f32,
}

/// Frame-difference statistics against the previous thumb (zero without one).
fn differences(t: &Thumb, previous: Option<&Thumb>) -> Differences {
    let Some(p) = previous.filter(|p| p.rgb.len() == t.rgb.len()) else {
        return Differences::default();
    };
    let (now, before) = (t.grey(), p.grey());
    let n = now.len().max(1) as f32;
    let (mut changed, mut strong, mut abs, mut signed) = (0u32, 0u32, 0u64, 0i64);
    for (&a, &b) in now.iter().zip(&before) {
        let d = a as i32 - b as i32;
        changed += (d.abs() > 15) as u32;
        strong += (d.abs() > 40) as u32;
        abs += d.unsigned_abs() as u64;
        signed += d as i64;
    }
    Differences {
        changed: changed as f32 / n,
        strongly_changed: strong as f32 / n,
        mean_abs: abs as f32 / n / 255.0,
        global: (signed as f32 / n).abs() / 255.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn features_have_their_length_and_stay_in_range() {
        let image = RgbImage::from_fn(64, 48, |x, y| {
            image::Rgb([(x * 4) as u8, (y * 5) as u8, 90])
        });
        let dark = RgbImage::from_pixel(64, 48, image::Rgb([3, 3, 3]));
        let (a, b) = (Thumb::of(&image), Thumb::of(&dark));
        assert_eq!((a.width_px, a.height_px), (16, 12));
        for cue in CueName::ALL {
            for previous in [None, Some(&b)] {
                let f = of(
                    cue,
                    &View {
                        thumb: &a,
                        previous,
                        jump: histogram_jump(&a.v_histogram(), &b.v_histogram()),
                        frames: None,
                        lens: Lens::of(&a, Some(&b)),
                    },
                );
                assert_eq!(f.len(), len(cue), "{cue}");
                assert!(f.iter().all(|x| (0.0..=1.0).contains(x)), "{cue}: {f:?}");
            }
        }
        assert_eq!(histogram_jump(&b.v_histogram(), &b.v_histogram()), 0.0);
        assert_eq!(b.v_histogram()[0], 1.0);
    }

    #[test]
    fn the_lens_features_see_a_defocus_a_smudge_and_the_sun_but_not_the_light() {
        // A textured background: a checkerboard of 8 px squares in two colours.
        let (w, h) = (256u32, 192u32);
        let texture = |x: u32, y: u32| {
            if ((x / 8) + (y / 8)).is_multiple_of(2) {
                [170.0f32, 110.0, 60.0]
            } else {
                [60.0, 90.0, 150.0]
            }
        };
        let image = |f: &dyn Fn(u32, u32) -> [f32; 3]| {
            RgbImage::from_fn(w, h, |x, y| {
                image::Rgb(f(x, y).map(|v| v.round().clamp(0.0, 255.0) as u8))
            })
        };
        let background = Thumb::of(&image(&texture));
        let lens =
            |f: &dyn Fn(u32, u32) -> [f32; 3]| Lens::of(&Thumb::of(&image(f)), Some(&background));
        let clear = lens(&texture);
        assert!((clear.contrast - 1.0).abs() < 1e-3 && (clear.sharpness - 1.0).abs() < 1e-3);
        assert_eq!(clear.washed, 0.0);
        // Half the light: every ratio stays.
        let dim = lens(&|x, y| texture(x, y).map(|v| v * 0.5));
        assert!((dim.contrast - 1.0).abs() < 0.05, "{dim:?}");
        assert!((dim.sharpness - 1.0).abs() < 0.05, "{dim:?}");
        assert!((dim.saturation - 1.0).abs() < 0.05, "{dim:?}");
        // A smudge: halfway to grey.
        let haze = lens(&|x, y| texture(x, y).map(|v| 0.5 * v + 0.5 * 128.0));
        assert!(haze.contrast < 0.6 && haze.saturation < 0.7, "{haze:?}");
        // A defocus: a 9 x 9 box blur.
        let blurred = |x: u32, y: u32| {
            let mut sum = [0.0f32; 3];
            for dy in -4i32..=4 {
                for dx in -4i32..=4 {
                    let (sx, sy) = (
                        (x as i32 + dx).clamp(0, w as i32 - 1),
                        (y as i32 + dy).clamp(0, h as i32 - 1),
                    );
                    let c = texture(sx as u32, sy as u32);
                    (0..3).for_each(|k| sum[k] += c[k] / 81.0);
                }
            }
            sum
        };
        let blur = lens(&blurred);
        assert!(blur.sharpness < 0.8, "{blur:?}");
        // The sun in a corner.
        let glare = lens(&|x, y| {
            if x < w / 3 && y < h / 3 {
                [255.0; 3]
            } else {
                texture(x, y)
            }
        });
        assert!(glare.washed > 0.05, "{glare:?}");
    }
}
