//! Appearance models and the colour likelihood.
//!
//! A model is a 10x10 hue-saturation histogram of the foreground pixels in a target's
//! region, normalised to sum 1 and stored as the square roots of its bins. A hypothesis is
//! scored on a fixed grid of [`SAMPLE_COLS`] x [`SAMPLE_ROWS`] points spread over its
//! region, so its cost does not grow with the box's size in pixels. Its histogram is
//! normalised by the number of sample points, not of foreground samples: background
//! inside the box then counts as a mismatch, and a hypothesis that drifts off the person
//! loses weight even where the person's colours are uniform.
//!
//! Score: Bhattacharyya coefficient `BC = sum_i sqrt(p_i q_i)`, distance `d^2 = 1 - BC`,
//! likelihood `exp(-d^2 / (2 lambda))`.
//!
//! Fixed point, so that the CPU and the GPU kernel (`shaders/score.wgsl`) compute the same
//! integers whatever their float rounding: the model's square roots are held as
//! `round(sqrt(q_i) * 16384)`, the samples' as `round(sqrt(count) * 16384)`
//! ([`sqrt_q14`]), their products summed exactly in a u32 (below 3.04e9 for a normalised
//! model, by Cauchy-Schwarz: `2^28 * sqrt(128)` plus the rounding), and the coefficient and the fill are 16-bit fractions
//! ([`Score::bc_q16`], [`Score::fill_q16`]). Only the final `exp` is a float, computed on
//! the CPU for either backend.

use crate::occlusion::{Region, Span};
use crate::segment::{HS_BINS, Segmentation, is_foreground};

/// Sample grid of a hypothesis: columns and rows of points in its region.
pub const SAMPLE_COLS: u32 = 8;
pub const SAMPLE_ROWS: u32 = 16;
pub const SAMPLES: usize = (SAMPLE_COLS * SAMPLE_ROWS) as usize;

/// A reference model needs at least this many foreground pixels.
pub const MIN_MODEL_PIXELS: u32 = 60;

/// Fixed-point scale of square roots: 14 fractional bits.
pub const SQRT_SCALE: f64 = 16384.0;

/// 16-bit fractions: the coefficient is `bc_q16 / 65536`, the fill `fill_q16 / 65535` (so
/// that a full box is exactly 1).
pub const BC_SCALE: f32 = 65536.0;
pub const FILL_SCALE: u32 = 65535;

/// Square roots of a normalised hue-saturation histogram.
#[derive(Debug, Clone, PartialEq)]
pub struct Appearance {
    pub sqrt_bins: [f32; HS_BINS],
    /// `round(sqrt_bins * 16384)`: what scoring multiplies with.
    pub sqrt_bins_q14: [u32; HS_BINS],
    /// Foreground pixels it was built from.
    pub pixels: u32,
}

impl Appearance {
    /// A model from the square roots of a normalised histogram.
    pub fn from_sqrt_bins(sqrt_bins: [f32; HS_BINS], pixels: u32) -> Appearance {
        Appearance {
            sqrt_bins_q14: sqrt_bins.map(|s| (s.max(0.0) as f64 * SQRT_SCALE).round() as u32),
            sqrt_bins,
            pixels,
        }
    }

    /// The Bhattacharyya coefficient of this model and `other`: 1 for the same
    /// histogram, 0 for histograms that share no bin.
    pub fn coefficient(&self, other: &Appearance) -> f64 {
        self.sqrt_bins
            .iter()
            .zip(&other.sqrt_bins)
            .map(|(p, q)| (*p as f64) * (*q as f64))
            .sum()
    }

    /// The histogram of every foreground pixel in `region` (row by row, each row over its
    /// band's columns), or `None` when there are fewer than [`MIN_MODEL_PIXELS`].
    pub fn from_region(seg: &Segmentation, region: &Region) -> Option<Appearance> {
        let mut counts = [0u32; HS_BINS];
        let w = seg.width_px as usize;
        let span = &region.span;
        for v in span.v0..span.v1.min(seg.height_px) {
            let (u0, u1) = band_columns(region, v);
            let row = &seg.labels[v as usize * w..(v as usize + 1) * w];
            for &label in &row[u0 as usize..(u1 as usize).min(w)] {
                if is_foreground(label) {
                    counts[label as usize] += 1;
                }
            }
        }
        let total: u32 = counts.iter().sum();
        if total < MIN_MODEL_PIXELS {
            return None;
        }
        let mut sqrt_bins = [0f32; HS_BINS];
        for (s, &c) in sqrt_bins.iter_mut().zip(&counts) {
            *s = (c as f32 / total as f32).sqrt();
        }
        Some(Appearance::from_sqrt_bins(sqrt_bins, total))
    }
}

/// The columns of row `v` of a region: those of the lowest band that contains the row
/// (bands are stored bottom to top), or the whole span where no band does.
#[inline]
pub fn band_columns(region: &Region, v: u32) -> (u32, u32) {
    region
        .bands
        .iter()
        .find(|b| !b.is_empty() && b.v0 <= v && v < b.v1)
        .map_or((region.span.u0, region.span.u1), |b| (b.u0, b.u1))
}

/// `round(sqrt(k) * 16384)` for every sample count `k` (the GPU kernel gets this table).
pub fn sqrt_q14() -> &'static [u32; SAMPLES + 1] {
    static TABLE: std::sync::OnceLock<[u32; SAMPLES + 1]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| std::array::from_fn(|k| ((k as f64).sqrt() * SQRT_SCALE).round() as u32))
}

/// The sample points' pixel columns (or rows) for a span `a..b` and `n` points: the
/// centres of `n` equal slices.
#[inline]
fn sample_positions<const N: usize>(a: u32, b: u32) -> [u32; N] {
    let len = (b - a) as u64;
    std::array::from_fn(|i| a + ((2 * i as u64 + 1) * len / (2 * N as u64)) as u32)
}

/// Bhattacharyya coefficient between the sampled region and `model`. The sample rows are
/// spread over the region's height; each row's columns over the width of the band that
/// row falls in. Sample points inside `exclude` (other targets' regions) are skipped and
/// not counted: those pixels are explained by someone else.
pub fn bhattacharyya(
    seg: &Segmentation,
    region: &Region,
    model: &Appearance,
    exclude: &[Span],
) -> Score {
    let span = &region.span;
    if span.is_empty() {
        return Score::default();
    }
    // Every label has a slot (bins 0..99 are foreground, the rest background, shadow or
    // skipped), and the list of foreground bins in the order they were first met grows by
    // arithmetic, not by a branch: foreground and background samples alternate at random,
    // and a branch on the label mispredicted about half the time (filters 3.9 -> 2.0 ms in
    // `cuetrack bench`).
    let mut counts = [0u8; 256];
    let mut touched = [0u8; SAMPLES + 1];
    let mut n_touched = 0;
    let mut foreground = 0usize;
    let rows = sample_positions::<{ SAMPLE_ROWS as usize }>(span.v0, span.v1);
    let w = seg.width_px as usize;
    let mut counted = 0usize;
    // The excluded spans that meet this region, kept on the stack (a handful at most in
    // practice; the rest, if any, are checked from the slice).
    const NEAR: usize = 8;
    let mut near = [Span::default(); NEAR];
    let mut n_near = 0;
    let mut spill = false;
    for e in exclude {
        if e.intersect(span).is_empty() {
            continue;
        }
        if n_near == NEAR {
            spill = true;
            break;
        }
        near[n_near] = *e;
        n_near += 1;
    }
    let near: &[Span] = if spill { exclude } else { &near[..n_near] };
    for &v in &rows {
        let (u0, u1) = band_columns(region, v);
        let cols = sample_positions::<{ SAMPLE_COLS as usize }>(u0, u1);
        let row = &seg.labels[v as usize * w..(v as usize + 1) * w];
        let mut row_exclude = [(0u32, 0u32); NEAR];
        let mut n_row = 0;
        let mut row_spill = false;
        for e in near.iter().filter(|e| e.v0 <= v && v < e.v1) {
            if n_row == NEAR {
                row_spill = true;
                break;
            }
            row_exclude[n_row] = (e.u0, e.u1);
            n_row += 1;
        }
        let excluded = |u: u32| {
            if row_spill {
                near.iter()
                    .any(|e| e.v0 <= v && v < e.v1 && e.u0 <= u && u < e.u1)
            } else {
                row_exclude[..n_row].iter().any(|&(a, b)| a <= u && u < b)
            }
        };
        for &u in &cols {
            if n_row > 0 && excluded(u) {
                continue;
            }
            counted += 1;
            let label = row[u as usize];
            let seen = counts[label as usize];
            let is_fg = is_foreground(label);
            touched[n_touched] = label;
            n_touched += (seen == 0 && is_fg) as usize;
            counts[label as usize] = seen + 1;
            foreground += is_fg as usize;
        }
    }
    let table = sqrt_q14();
    let mut sum = 0u32;
    for &bin in &touched[..n_touched] {
        // Wrapping, as the GPU's u32: a normalised model cannot overflow (see `bc_q16`).
        sum = sum.wrapping_add(
            table[counts[bin as usize] as usize].wrapping_mul(model.sqrt_bins_q14[bin as usize]),
        );
    }
    Score {
        sum_q28: sum,
        foreground: foreground as u32,
        counted: counted as u32,
    }
}

/// What a hypothesis region scores in one camera: integers, identical on both backends.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Score {
    /// `sum_i round(sqrt(count_i) * 16384) * round(sqrt(q_i) * 16384)` over the foreground
    /// samples' bins.
    pub sum_q28: u32,
    /// Foreground samples, and samples not excluded.
    pub foreground: u32,
    pub counted: u32,
}

impl Score {
    /// The Bhattacharyya coefficient of the foreground samples' histogram with the model,
    /// times 65536 (floor), at most 65535.
    pub fn bc_q16(&self) -> u32 {
        if self.foreground == 0 {
            return 0;
        }
        // floor(4 * sum / t) without overflowing: 4 * sum would pass 2^32.
        let t = sqrt_q14()[self.foreground as usize];
        (4 * (self.sum_q28 / t) + 4 * (self.sum_q28 % t) / t).min(u16::MAX as u32)
    }

    /// The fraction of the (not excluded) samples that are foreground, times 65535 (floor).
    pub fn fill_q16(&self) -> u32 {
        if self.counted == 0 {
            return 0;
        }
        self.foreground * FILL_SCALE / self.counted
    }

    pub fn bc(&self) -> f32 {
        self.bc_q16() as f32 / BC_SCALE
    }

    pub fn fill(&self) -> f32 {
        self.fill_q16() as f32 / FILL_SCALE as f32
    }
}

/// The likelihood of a hypothesis from its mean squared Bhattacharyya distance
/// `d^2 = 1 - BC` and its mean emptiness `1 - fill` over the scoring cameras: a Gaussian
/// in the distance with variance `lambda`, times a Gaussian in the emptiness with variance
/// `lambda_fill`, which keeps hypotheses on the person without letting the amount of
/// foreground outweigh its colour.
#[inline]
pub fn likelihood(d2: f32, emptiness: f32, lambda: f32, lambda_fill: f32) -> f32 {
    (-d2.max(0.0) / (2.0 * lambda) - emptiness.max(0.0) / (2.0 * lambda_fill)).exp()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::segment::LABEL_BACKGROUND;

    fn region(u0: u32, u1: u32, v0: u32, v1: u32) -> Region {
        Region::of_span(u0, u1, v0, v1)
    }

    fn seg_with(w: u32, h: u32, fill: impl Fn(u32, u32) -> u8) -> Segmentation {
        let mut labels = vec![LABEL_BACKGROUND; (w * h) as usize];
        for v in 0..h {
            for u in 0..w {
                labels[(v * w + u) as usize] = fill(u, v);
            }
        }
        Segmentation {
            width_px: w,
            height_px: h,
            labels,
            integral: Vec::new(),
            shadow_px: Vec::new(),
        }
    }

    #[test]
    fn identical_region_scores_one_and_background_scores_zero() {
        let seg = seg_with(200, 200, |u, v| {
            if (50..90).contains(&u) && (20..180).contains(&v) {
                ((u / 10) % 3 + 10 * (v / 60)) as u8
            } else {
                LABEL_BACKGROUND
            }
        });
        let person = region(50, 90, 20, 180);
        let model = Appearance::from_region(&seg, &person).unwrap();
        let full = bhattacharyya(&seg, &person, &model, &[]);
        assert!(
            (full.bc() - 1.0).abs() < 0.05 && full.fill() == 1.0,
            "{full:?}"
        );
        let empty = region(120, 160, 20, 180);
        let e = bhattacharyya(&seg, &empty, &model, &[]);
        assert!(e.bc() == 0.0 && e.fill() == 0.0, "{e:?}");
        let half = region(70, 110, 20, 180);
        let h = bhattacharyya(&seg, &half, &model, &[]);
        assert!(h.fill() > 0.4 && h.fill() < 0.6, "{h:?}");
        let l = |s: Score| likelihood(1.0 - s.bc(), 1.0 - s.fill(), 0.01, 0.05);
        assert!(l(full) > l(h));
        // Excluding the empty right half leaves only the person's samples.
        let exclude = [Span {
            u0: 90,
            u1: 200,
            v0: 0,
            v1: 200,
        }];
        assert_eq!(bhattacharyya(&seg, &half, &model, &exclude).fill(), 1.0);
    }

    #[test]
    fn the_fixed_point_sum_fits_a_u32_at_its_largest() {
        // Every sample in one bin that holds the whole model: the largest sum there is.
        let seg = seg_with(40, 80, |_, _| 7);
        let r = region(0, 40, 0, 80);
        let model = Appearance::from_region(&seg, &r).unwrap();
        let s = bhattacharyya(&seg, &r, &model, &[]);
        assert_eq!(s.foreground, SAMPLES as u32);
        assert_eq!(s.sum_q28 as u64, sqrt_q14()[SAMPLES] as u64 * 16384);
        assert_eq!(s.bc_q16(), u16::MAX as u32);
        assert_eq!(s.fill_q16(), FILL_SCALE);
    }

    #[test]
    fn samples_stay_inside_the_span() {
        let p = sample_positions::<8>(10, 13);
        assert!(p.iter().all(|&x| (10..13).contains(&x)));
        let p = sample_positions::<16>(0, 480);
        assert_eq!(p[0], 15);
        assert_eq!(p[15], 465);
    }
}
