//! The light a camera sees now against the light its background model was trained in.
//!
//! A change of the room's light level, of the white balance or of a camera's gain scales
//! every pixel's colour by about the same factor per channel (the gamma encoding keeps a
//! product a product). The background test then compares each pixel against the
//! background mean scaled by those factors, so that the room does not turn into
//! foreground when the light changes. The factors are the median ratio of frame to
//! background over a sparse grid of pixels: people and specular spots cover a minority of
//! them and do not move the median.
//!
//! Everything here is integer arithmetic (gains in units of 1/256), so that the CPU path
//! and the GPU kernel scale the background identically.

use image::RgbImage;

use super::Segmentation;
use crate::background::CameraBackground;

/// Gains in units of 1/256: 256 is "as trained".
pub const UNIT: u32 = 256;
/// The largest gain measured (16 times brighter than trained).
pub const MAX_GAIN: u32 = 16 * UNIT;
/// Every `STRIDE`-th pixel of every `STRIDE`-th row is sampled.
const STRIDE: usize = 8;
/// Background levels too dark or too bright to measure a ratio on.
const DARKEST: u8 = 16;
const BRIGHTEST: u8 = 240;
/// Fewer usable samples than this and the frame cannot say what its light is.
const MIN_SAMPLES: usize = 64;

/// One camera's per-channel light gains against its background model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Light {
    /// R, G and B gains in units of 1/256.
    pub gain: [u32; 3],
}

impl Default for Light {
    fn default() -> Self {
        Light::UNCHANGED
    }
}

/// `(i * 256 + m / 2) / m` for every pixel value `i` and background level `m` (0 where `m`
/// is 0), indexed by `i * 256 + m`: the ratio of frame over background as the estimates
/// take it, looked up instead of divided.
static RATIOS: [u16; 256 * 256] = {
    let mut table = [0u16; 256 * 256];
    let mut k = 0;
    while k < 256 * 256 {
        let (i, m) = ((k / 256) as u32, (k % 256) as u32);
        if let Some(r) = (i * UNIT + m / 2).checked_div(m) {
            table[k] = r as u16;
        }
        k += 1;
    }
    table
};

/// The ratio of a pixel value `i` to a background level `m` (not 0), in units of
/// [`UNIT`], rounded: `(i * 256 + m / 2) / m`.
#[inline]
fn ratio(i: u8, m: u8) -> u32 {
    RATIOS[i as usize * 256 + m as usize] as u32
}

/// A background level `m` in a light whose gain is `g` (within 1..=[`MAX_GAIN`]):
/// `min(255, (m * g + 128) / 256)`.
#[inline]
pub fn scaled(m: u8, g: u32) -> u8 {
    ((m as u32 * g + UNIT / 2) / UNIT).min(255) as u8
}

impl Light {
    pub const UNCHANGED: Light = Light { gain: [UNIT; 3] };

    pub fn is_unchanged(&self) -> bool {
        *self == Light::UNCHANGED
    }

    /// The gains within 1..=[`MAX_GAIN`] (what [`estimate`] gives; a hand-made `Light`
    /// past them is clamped wherever it is applied, so no product overflows).
    pub fn clamped(&self) -> Light {
        Light {
            gain: self.gain.map(|g| g.clamp(1, MAX_GAIN)),
        }
    }

    /// Per channel, the scaled value of every background level, [`scaled`] (the GPU
    /// kernel computes the same).
    pub fn tables(&self) -> [[u8; 256]; 3] {
        self.clamped()
            .gain
            .map(|g| std::array::from_fn(|m| scaled(m as u8, g)))
    }

    /// `pixel` as it would look in the background's light: each channel divided by its
    /// gain, `min(255, (c * 256 + g / 2) / g)` (the GPU kernel computes the same; a gain
    /// of 256 gives the pixel back).
    #[inline]
    pub fn unlit(&self, pixel: [u8; 3]) -> [u8; 3] {
        std::array::from_fn(|k| {
            let g = self.gain[k].clamp(1, MAX_GAIN);
            ((pixel[k] as u32 * UNIT + g / 2) / g).min(255) as u8
        })
    }

    /// The bin of pixel `p` of an interleaved RGB image (see [`Light::hs_bin`]).
    #[inline]
    pub fn pixel_bin(&self, rgb: &[u8], p: u32) -> u8 {
        let q = p as usize * 3;
        self.hs_bin([rgb[q], rgb[q + 1], rgb[q + 2]])
    }

    /// The hue-saturation bin of `pixel` in the background's light, so that a colour
    /// model built before a white-balance change still matches its person after it.
    #[inline]
    pub fn hs_bin(&self, pixel: [u8; 3]) -> u8 {
        let [r, g, b] = if self.is_unchanged() {
            pixel
        } else {
            self.unlit(pixel)
        };
        super::hs_bin(r, g, b)
    }

    /// The gains as factors, for reports.
    pub fn factors(&self) -> [f64; 3] {
        self.gain.map(|g| g as f64 / UNIT as f64)
    }
}

/// The light of `image` against `background`: per channel the median of frame over
/// background on a sparse grid, within the columns `rows` allows (as in
/// [`super::label_pixels`]). A gain within `deadband` (a fraction) of 1 is taken as 1, so
/// that sensor noise does not rescale a steady scene. `None` where the frame cannot say:
/// it is not the background's size, or too few of its samples are neither black nor
/// clipped (a blackout, a blinding flash); the caller keeps the light it had.
pub fn estimate(
    image: &RgbImage,
    background: &CameraBackground,
    rows: &[(u32, u32)],
    deadband: f32,
) -> Option<Light> {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let (rgb, mean) = (image.as_raw(), &background.mean);
    if (background.width_px, background.height_px) != (image.width(), image.height())
        || mean.len() < w * h * 3
        || rgb.len() < w * h * 3
    {
        return None;
    }
    let bins = MAX_GAIN as usize + 1;
    let mut histograms = vec![0u32; 3 * bins];
    let mut samples = 0usize;
    for y in (STRIDE / 2..h).step_by(STRIDE) {
        let (a, b) = rows
            .get(y)
            .map_or((0, w), |&(a, b)| ((a as usize).min(w), (b as usize).min(w)));
        let first = a.next_multiple_of(STRIDE);
        for x in (first..b).step_by(STRIDE) {
            let p = (y * w + x) * 3;
            let (i, m) = (&rgb[p..p + 3], &mean[p..p + 3]);
            if m.iter().any(|&v| !(DARKEST..=BRIGHTEST).contains(&v))
                || i.iter().any(|&v| v == 0 || v == 255)
            {
                continue;
            }
            for c in 0..3 {
                histograms[c * bins + ratio(i[c], m[c]).min(MAX_GAIN) as usize] += 1;
            }
            samples += 1;
        }
    }
    if samples < MIN_SAMPLES {
        return None;
    }
    let band = (deadband.max(0.0) * UNIT as f32).round() as u32;
    let gain = std::array::from_fn(|c| {
        let histogram = &histograms[c * bins..(c + 1) * bins];
        let half = samples.div_ceil(2) as u32;
        let mut seen = 0;
        let median = histogram
            .iter()
            .position(|&n| {
                seen += n;
                seen >= half
            })
            .unwrap_or(UNIT as usize) as u32;
        if median.abs_diff(UNIT) <= band {
            UNIT
        } else {
            median.max(1)
        }
    });
    Some(Light { gain })
}

/// Side of the square tiles in which light is followed locally, in pixels.
pub const TILE_PX: u32 = 32;
/// Every `LOCAL_STRIDE`-th pixel of every `LOCAL_STRIDE`-th row of a tile is sampled...
const LOCAL_STRIDE: u32 = 4;
/// ...and a tile with fewer usable samples than this says nothing about its light.
const MIN_TILE_SAMPLES: usize = 16;
/// The local gains are the median over this many tiles square around each tile: a person
/// (at most two tiles wide) is a minority in it, a lamp's pool of light is not.
const TILE_WINDOW: usize = 3;
/// Foreground pixels whose ratio to the lit background is this near (a fraction of) the
/// region's median ratio agree with one light ([`lit_share`]).
const LIT_TOLERANCE: f64 = 0.12;
/// A region with fewer usable foreground pixels than this says nothing of its light.
const MIN_LIT_SAMPLES: usize = 24;

/// A tile's ratios agree when, per channel, their interquartile range is at most this
/// fraction of their median: light on a surface scales its texture, a person in front of
/// it replaces it.
const MAX_TILE_SPREAD: f64 = 0.1;

/// Whether a tile whose `n` samples' ratios sum to `sums` is unchanged (1): its mean ratio
/// is within half of `band` of 1 in every channel. In steady light that is nearly every
/// tile, and it needs no order statistics.
fn is_steady(sums: [u64; 3], n: usize, band: u32) -> bool {
    sums.iter()
        .all(|&sum| (sum / n as u64).abs_diff(UNIT as u64) * 2 <= band as u64)
}

/// The median ratio of a tile's samples per channel, or `None` where they do not agree on
/// one (see [`MAX_TILE_SPREAD`]).
fn tile_ratio(samples: &mut [Vec<u32>; 3]) -> Option<[u32; 3]> {
    let mut ratio = [0u32; 3];
    for (c, s) in samples.iter_mut().enumerate() {
        let n = s.len();
        let q1 = *s.select_nth_unstable(n / 4).1;
        let q3 = *s.select_nth_unstable(3 * n / 4).1;
        let median = *s.select_nth_unstable(n / 2).1;
        if (q3 - q1) as f64 > MAX_TILE_SPREAD * median as f64 {
            return None;
        }
        ratio[c] = median;
    }
    Some(ratio)
}

/// The sample points of the tiles of one frame against its background scaled by the
/// camera's light ([`estimate_local`]).
struct TileSampler<'a> {
    rgb: &'a [u8],
    mean: &'a [u8],
    tables: &'a [[u8; 256]; 3],
    guarded: &'a [bool],
    grid_w: u32,
    size_px: (u32, u32),
}

impl TileSampler<'_> {
    /// The ratio of the sample at pixel `(x, y)`, if it is usable (see
    /// [`TileSampler::each`]).
    #[inline]
    fn at(&self, x: u32, y: u32) -> Option<[u32; 3]> {
        if self.guarded[((y / LOCAL_STRIDE) * self.grid_w + x / LOCAL_STRIDE) as usize] {
            return None;
        }
        let p = ((y * self.size_px.0 + x) * 3) as usize;
        let m: [u8; 3] = std::array::from_fn(|c| self.tables[c][self.mean[p + c] as usize]);
        let i = &self.rgb[p..p + 3];
        if m.iter().any(|&v| !(DARKEST..=BRIGHTEST).contains(&v))
            || i.iter().any(|&v| v == 0 || v == 255)
        {
            return None;
        }
        Some(std::array::from_fn(|c| ratio(i[c], m[c])))
    }

    /// Per tile of tile row `ty`, the sums of its usable samples' ratios and their number,
    /// visiting the samples row by row across the image (in memory order).
    fn row_sums(&self, ty: u32, sums: &mut [([u64; 3], usize)]) {
        let (w, h) = self.size_px;
        sums.iter_mut().for_each(|s| *s = ([0; 3], 0));
        let y1 = ((ty + 1) * TILE_PX).min(h);
        for y in (ty * TILE_PX + LOCAL_STRIDE / 2..y1).step_by(LOCAL_STRIDE as usize) {
            for x in (LOCAL_STRIDE / 2..w).step_by(LOCAL_STRIDE as usize) {
                if let Some(r) = self.at(x, y) {
                    let (sum, n) = &mut sums[(x / TILE_PX) as usize];
                    (0..3).for_each(|c| sum[c] += r[c] as u64);
                    *n += 1;
                }
            }
        }
    }

    /// Calls `f` with the ratios of every usable sample of tile `(tx, ty)`: away from the
    /// guards, the scaled background neither too dark nor too bright, the frame unclipped.
    #[inline]
    fn each(&self, tx: u32, ty: u32, mut f: impl FnMut([u32; 3])) {
        let (w, h) = self.size_px;
        let (x1, y1) = (((tx + 1) * TILE_PX).min(w), ((ty + 1) * TILE_PX).min(h));
        for y in (ty * TILE_PX + LOCAL_STRIDE / 2..y1).step_by(LOCAL_STRIDE as usize) {
            for x in (tx * TILE_PX + LOCAL_STRIDE / 2..x1).step_by(LOCAL_STRIDE as usize) {
                if let Some(r) = self.at(x, y) {
                    f(r);
                }
            }
        }
    }
}

/// Which sample points (x, y = 2, 6, 10, ...) of a `w` x `h` image the `guards` cover, one
/// flag per point, row-major; and the points per row.
fn guarded_samples(guards: &[crate::occlusion::Span], w: u32, h: u32) -> (Vec<bool>, u32) {
    let (grid_w, grid_h) = (w.div_ceil(LOCAL_STRIDE), h.div_ceil(LOCAL_STRIDE));
    let mut guarded = vec![false; (grid_w * grid_h) as usize];
    let first_at = |from: u32| from.saturating_sub(LOCAL_STRIDE / 2).div_ceil(LOCAL_STRIDE);
    for g in guards {
        let (u0, u1) = (
            first_at(g.u0).min(grid_w),
            first_at(g.u1.min(w)).min(grid_w),
        );
        for gy in first_at(g.v0).min(grid_h)..first_at(g.v1.min(h)).min(grid_h) {
            let row = (gy * grid_w) as usize;
            guarded[row + u0 as usize..row + u1.max(u0) as usize].fill(true);
        }
    }
    (guarded, grid_w)
}

/// A camera's light per tile of [`TILE_PX`] pixels: where a lamp or a patch of sun lights
/// part of the view, its tiles' gains differ from the camera's [`Light`].
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct LocalLight {
    pub tiles_x: u32,
    pub tiles_y: u32,
    /// Per tile, row-major: the gains that scale the background there.
    pub gains: Vec<Light>,
}

impl LocalLight {
    /// The light at pixel `(x, y)`.
    #[inline]
    pub fn at(&self, x: u32, y: u32) -> &Light {
        &self.gains[((y / TILE_PX) * self.tiles_x + x / TILE_PX) as usize]
    }

    /// Whether the pixels `xs` of row `y` all lie in tiles whose light is `global`.
    #[inline]
    pub fn is_run_at(&self, global: &Light, xs: (usize, usize), y: usize) -> bool {
        if xs.1 <= xs.0 {
            return true;
        }
        let tile = TILE_PX as usize;
        let row = (y / tile) * self.tiles_x as usize;
        self.gains
            .get(row + xs.0 / tile..=row + (xs.1 - 1) / tile)
            .is_some_and(|run| run.iter().all(|g| g == global))
    }

    /// Tiles whose light differs from `global`.
    pub fn followed_tiles(&self, global: &Light) -> usize {
        self.gains.iter().filter(|g| *g != global).count()
    }

    /// The tiles whose light differs from `global`, each `[u0, v0, u1, v1]` in pixels
    /// (clipped to `size_px`), row-major.
    pub fn followed_spans(&self, global: &Light, size_px: (u32, u32)) -> Vec<[u32; 4]> {
        let tiles_x = self.tiles_x.max(1);
        (0..self.gains.len() as u32)
            .filter(|&i| self.gains[i as usize] != *global)
            .map(|i| {
                let (tx, ty) = (i % tiles_x, i / tiles_x);
                [
                    tx * TILE_PX,
                    ty * TILE_PX,
                    ((tx + 1) * TILE_PX).min(size_px.0),
                    ((ty + 1) * TILE_PX).min(size_px.1),
                ]
            })
            .collect()
    }

    /// The bounding box (`[u0, v0, u1, v1]`, pixels) of [`LocalLight::followed_spans`];
    /// `None` where no tile's light differs from `global`.
    pub fn followed_bounds(&self, global: &Light, size_px: (u32, u32)) -> Option<[u32; 4]> {
        self.followed_spans(global, size_px)
            .into_iter()
            .reduce(|b, t| {
                [
                    b[0].min(t[0]),
                    b[1].min(t[1]),
                    b[2].max(t[2]),
                    b[3].max(t[3]),
                ]
            })
    }
}

/// The local light of `image` against `background` already scaled by `global`: per tile
/// of [`TILE_PX`] pixels, the median ratio of frame over scaled background on a sparse
/// grid, away from the `guards` (the tracked people's boxes), then the median of those
/// over 3 x 3 tiles around it. A local ratio within `deadband` of 1 is 1. `None`
/// where no tile differs from `global` (segmentation then uses `global` alone), or the
/// frame is not the background's size.
pub fn estimate_local(
    image: &RgbImage,
    background: &CameraBackground,
    global: &Light,
    guards: &[crate::occlusion::Span],
    deadband: f32,
) -> Option<LocalLight> {
    let (w, h) = (image.width(), image.height());
    let (rgb, mean) = (image.as_raw(), &background.mean);
    if (background.width_px, background.height_px) != (w, h)
        || mean.len() < (w * h * 3) as usize
        || rgb.len() < (w * h * 3) as usize
    {
        return None;
    }
    let tables = global.tables();
    let (tiles_x, tiles_y) = (w.div_ceil(TILE_PX), h.div_ceil(TILE_PX));
    let (guarded, grid_w) = guarded_samples(guards, w, h);
    let band = (deadband.max(0.0) * UNIT as f32).round() as u32;
    let mut ratios: Vec<Option<[u32; 3]>> = Vec::with_capacity((tiles_x * tiles_y) as usize);
    let mut samples: [Vec<u32>; 3] = Default::default();
    let sampler = TileSampler {
        rgb,
        mean,
        tables: &tables,
        guarded: &guarded,
        grid_w,
        size_px: (w, h),
    };
    let mut row = vec![([0u64; 3], 0usize); tiles_x as usize];
    for ty in 0..tiles_y {
        // The sums first: a steady tile (nearly every one) needs nothing more.
        sampler.row_sums(ty, &mut row);
        for (tx, &(sums, n)) in (0..tiles_x).zip(&row) {
            let ratio = if n < MIN_TILE_SAMPLES {
                None
            } else if is_steady(sums, n, band) {
                Some([UNIT; 3])
            } else {
                samples.iter_mut().for_each(Vec::clear);
                sampler.each(tx, ty, |r| (0..3).for_each(|c| samples[c].push(r[c])));
                tile_ratio(&mut samples)
            };
            ratios.push(ratio);
        }
    }
    let reach = (TILE_WINDOW / 2) as i64;
    let mut gains = Vec::with_capacity(ratios.len());
    let mut window: [Vec<u32>; 3] = Default::default();
    let mut any = false;
    for ty in 0..tiles_y as i64 {
        for tx in 0..tiles_x as i64 {
            window.iter_mut().for_each(Vec::clear);
            let mut changed = false;
            for y in (ty - reach).max(0)..(ty + reach + 1).min(tiles_y as i64) {
                for x in (tx - reach).max(0)..(tx + reach + 1).min(tiles_x as i64) {
                    if let Some(r) = ratios[(y * tiles_x as i64 + x) as usize] {
                        (0..3).for_each(|c| window[c].push(r[c]));
                        changed |= r != [UNIT; 3];
                    }
                }
            }
            // A window of unchanged tiles is unchanged (the median of equal values).
            if !changed {
                window.iter_mut().for_each(Vec::clear);
            }
            let local: [u32; 3] = std::array::from_fn(|c| {
                if window[c].is_empty() {
                    return UNIT;
                }
                let mid = window[c].len() / 2;
                let r = *window[c].select_nth_unstable(mid).1;
                if r.abs_diff(UNIT) <= band { UNIT } else { r }
            });
            any |= local != [UNIT; 3];
            let gain = std::array::from_fn(|c| {
                ((global.gain[c] as u64 * local[c] as u64 + UNIT as u64 / 2) / UNIT as u64)
                    .clamp(1, MAX_GAIN as u64) as u32
            });
            gains.push(Light { gain });
        }
    }
    any.then_some(LocalLight {
        tiles_x,
        tiles_y,
        gains,
    })
}

/// How a region's foreground pixels compare with the background behind them, scaled by
/// the light there: the share of them whose ratio to it is, within 12% per
/// channel, the region's median ratio. Light that the segmentation did not follow (a lamp
/// switched on a moment ago) scales the floor and walls by one factor: nearly all of its
/// pixels agree. A person replaces the background with other colours: few do. `None`
/// where the region has fewer than 24 usable foreground pixels.
pub fn lit_share(
    image: &RgbImage,
    background: &CameraBackground,
    light: &Light,
    local: Option<&LocalLight>,
    seg: &Segmentation,
    span: &crate::occlusion::Span,
    others: &[crate::occlusion::Span],
) -> Option<f64> {
    let (w, h) = (image.width(), image.height());
    let (rgb, mean) = (image.as_raw(), &background.mean);
    if (background.width_px, background.height_px) != (w, h)
        || (seg.width_px, seg.height_px) != (w, h)
        || mean.len() < (w * h * 3) as usize
        || rgb.len() < (w * h * 3) as usize
    {
        return None;
    }
    // Only the spans that meet this one can cover its pixels.
    let others: Vec<&crate::occlusion::Span> = others
        .iter()
        .filter(|o| !o.intersect(span).is_empty())
        .collect();
    let mut ratios: [Vec<u32>; 3] = Default::default();
    for y in (span.v0.min(h)..span.v1.min(h)).step_by(2) {
        for x in (span.u0.min(w)..span.u1.min(w)).step_by(2) {
            let p = (y * w + x) as usize;
            if !super::is_foreground(seg.labels[p])
                || others
                    .iter()
                    .any(|o| (o.u0..o.u1).contains(&x) && (o.v0..o.v1).contains(&y))
            {
                continue;
            }
            let gain = local.map_or(light, |l| l.at(x, y)).clamped().gain;
            let m: [u8; 3] = std::array::from_fn(|c| scaled(mean[p * 3 + c], gain[c]));
            let i = &rgb[p * 3..p * 3 + 3];
            if m.iter().any(|&v| v < DARKEST) || i.contains(&255) {
                continue;
            }
            (0..3).for_each(|c| ratios[c].push(ratio(i[c], m[c])));
        }
    }
    let n = ratios[0].len();
    if n < MIN_LIT_SAMPLES {
        return None;
    }
    let median: [u32; 3] = std::array::from_fn(|c| {
        let mut sorted = ratios[c].clone();
        *sorted.select_nth_unstable(n / 2).1
    });
    let agree = (0..n)
        .filter(|&k| {
            (0..3).all(|c| {
                ratios[c][k].abs_diff(median[c]) as f64 <= LIT_TOLERANCE * median[c] as f64
            })
        })
        .count();
    Some(agree as f64 / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn background(w: u32, h: u32) -> CameraBackground {
        let mean = (0..w * h)
            .flat_map(|p| {
                let v = 40 + (p * 7 % 160) as u8;
                [v, v / 2 + 30, 200 - v / 2]
            })
            .collect();
        CameraBackground {
            camera: "c".into(),
            width_px: w,
            height_px: h,
            mean,
            spread: vec![2; (w * h) as usize],
        }
    }

    /// The background scaled by `gain` per channel, with a block of "people" in it.
    fn lit(bg: &CameraBackground, gain: [f64; 3]) -> RgbImage {
        let mut image = RgbImage::new(bg.width_px, bg.height_px);
        for (p, px) in image.pixels_mut().enumerate() {
            let m = &bg.mean[p * 3..p * 3 + 3];
            px.0 = std::array::from_fn(|c| (m[c] as f64 * gain[c]).round().min(255.0) as u8);
            if p % bg.width_px as usize > 100 && p % bg.width_px as usize <= 140 {
                px.0 = [200, 20, 20];
            }
        }
        image
    }

    #[test]
    fn the_median_ratio_finds_the_gain_past_people() {
        let bg = background(320, 240);
        let light = estimate(&lit(&bg, [0.5, 0.6, 0.8]), &bg, &[], 0.03).unwrap();
        for (got, want) in light.factors().iter().zip([0.5, 0.6, 0.8]) {
            assert!((got - want).abs() < 0.02, "{got} vs {want}");
        }
    }

    #[test]
    fn a_steady_scene_is_unchanged() {
        let bg = background(320, 240);
        assert!(
            estimate(&lit(&bg, [1.0, 1.01, 0.99]), &bg, &[], 0.03)
                .unwrap()
                .is_unchanged()
        );
        assert!(
            !estimate(&lit(&bg, [1.0, 1.1, 1.0]), &bg, &[], 0.03)
                .unwrap()
                .is_unchanged()
        );
    }

    #[test]
    fn a_blackout_or_a_frame_of_another_size_says_nothing() {
        let bg = background(320, 240);
        assert_eq!(estimate(&RgbImage::new(320, 240), &bg, &[], 0.03), None);
        assert_eq!(estimate(&RgbImage::new(160, 240), &bg, &[], 0.03), None);
        assert_eq!(estimate(&RgbImage::new(0, 0), &bg, &[], 0.03), None);
    }

    #[test]
    fn gains_past_the_range_are_clamped_not_overflowed() {
        let wild = Light {
            gain: [0, u32::MAX, 256],
        };
        assert_eq!(wild.clamped().gain, [1, MAX_GAIN, 256]);
        assert_eq!(wild.tables()[1][255], 255);
        assert_eq!(wild.unlit([10, 200, 30]), [255, 13, 30]);
    }

    #[test]
    fn unlit_undoes_the_gain_and_keeps_the_hue() {
        let light = Light {
            gain: [320, 256, 192],
        };
        assert_eq!(light.unlit([125, 100, 75]), [100, 100, 100]);
        assert_eq!(Light::UNCHANGED.unlit([7, 200, 255]), [7, 200, 255]);
        assert_eq!(light.unlit([255, 0, 255]), [204, 0, 255], "saturates");
        // A warm cast on a grey shirt: its bin is the grey's again.
        let grey = [120u8, 120, 120];
        let warm = [150u8, 120, 90];
        assert_ne!(
            super::super::hs_bin(150, 120, 90),
            super::super::hs_bin(120, 120, 120)
        );
        assert_eq!(
            light.hs_bin(warm),
            super::super::hs_bin(grey[0], grey[1], grey[2])
        );
    }

    #[test]
    fn tables_scale_and_saturate() {
        let t = Light {
            gain: [128, 256, 512],
        }
        .tables();
        assert_eq!((t[0][100], t[1][100], t[2][100]), (50, 100, 200));
        assert_eq!(t[2][200], 255);
        assert_eq!(t[0][1], 1, "rounds half up, as the kernel does");
    }

    fn all_foreground(w: u32, h: u32) -> Segmentation {
        Segmentation {
            width_px: w,
            height_px: h,
            labels: vec![0; (w * h) as usize],
            ..Segmentation::default()
        }
    }

    #[test]
    fn the_ratio_table_is_the_division() {
        for i in 0..=255u8 {
            for m in 1..=255u8 {
                assert_eq!(ratio(i, m), (i as u32 * UNIT + m as u32 / 2) / m as u32);
            }
        }
    }

    #[test]
    fn lit_share_tells_a_lamps_pool_from_a_person() {
        let bg = background(64, 64);
        let span = crate::occlusion::Span {
            u0: 8,
            u1: 56,
            v0: 8,
            v1: 56,
        };
        let seg = all_foreground(64, 64);
        let pool = lit(&bg, [1.4, 1.3, 1.1]);
        let share = lit_share(&pool, &bg, &Light::UNCHANGED, None, &seg, &span, &[]).unwrap();
        assert!(share > 0.9, "{share}");
        let mut person = pool.clone();
        for (x, y, px) in person.enumerate_pixels_mut() {
            px.0 = [(x * 37 % 200) as u8 + 20, (y * 53 % 180) as u8 + 30, 120];
        }
        let share = lit_share(&person, &bg, &Light::UNCHANGED, None, &seg, &span, &[]).unwrap();
        assert!(share < 0.3, "{share}");
        // The pool's own light followed, and other targets' pixels, say nothing.
        let light = Light {
            gain: [358, 333, 282],
        };
        assert!(lit_share(&pool, &bg, &light, None, &seg, &span, &[span]).is_none());
    }
}
