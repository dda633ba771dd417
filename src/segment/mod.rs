//! Foreground segmentation against the background model, shadow suppression, and RGB to
//! HSV for the foreground: one pass per camera image that writes a label per pixel and the
//! integral image of the foreground mask.
//!
//! A pixel is foreground when its colour lies farther from the background mean than
//! [`SegmentParams::sigmas`] times the pixel's spread (and at least
//! [`SegmentParams::min_distance_levels`]), unless it is shadow: darker than the background
//! by a brightness factor in [`SegmentParams::shadow_brightness`] with the same
//! chromaticity (the colour vector's direction changes by less than
//! [`SegmentParams::shadow_chroma`], in radians, beyond what the pixel's noise explains).

pub mod hsv;
pub mod light;
mod shadow;
pub mod upkeep;

pub use shadow::{FloorViews, NO_PIXEL, ShadowColours};

use image::RgbImage;
use multiversion::multiversion;

pub use hsv::{HS_BINS, HUE_BINS, SATURATION_BINS, hs_bin, rgb_to_hsv};
pub use light::{Light, LocalLight};
pub use upkeep::{Upkeep, UpkeepParams, UpkeepReport};

use glam::DVec2;

use crate::background::CameraBackground;
use crate::geometry::Camera;
use crate::params::Range;
use crate::rig::TrackingArea;

/// Labels below [`HS_BINS`] are foreground and hold the pixel's hue-saturation bin.
pub const LABEL_SHADOW: u8 = 254;
/// Not looked at: outside every place a target's region can reach.
pub const LABEL_SKIPPED: u8 = 252;
pub const LABEL_BACKGROUND: u8 = 255;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SegmentParams {
    /// Foreground distance threshold, in multiples of the pixel's spread.
    pub sigmas: f32,
    /// Foreground distance threshold floor, Euclidean in 8-bit RGB levels.
    pub min_distance_levels: f32,
    /// Brightness ratio (pixel over background) that a shadow may have.
    #[serde(deserialize_with = "crate::params::exact")]
    pub shadow_brightness: [f32; 2],
    /// Largest change of colour direction (radians) that still counts as shadow.
    pub shadow_chroma: f32,
    /// Shadow is looked for only where the floor within this distance of the tracking
    /// area is seen (see [`FloorViews`]).
    pub shadow_margin_m: f64,
    /// Compare each frame with the background scaled to the light it was taken in
    /// ([`light`]): a change of light level, white balance or camera gain then leaves the
    /// room background.
    pub follow_light: bool,
    /// Light gains within this fraction of 1 count as unchanged.
    pub light_deadband: f32,
    /// With `follow_light`, also follow light per tile of the image
    /// ([`light::estimate_local`]): a lamp or a patch of sun that lights part of the view
    /// then leaves it background.
    pub follow_local_light: bool,
}

impl Default for SegmentParams {
    fn default() -> Self {
        SegmentParams {
            sigmas: 4.0,
            min_distance_levels: 12.0,
            shadow_brightness: [0.5, 1.0],
            shadow_chroma: 0.04,
            shadow_margin_m: 1.2,
            follow_light: true,
            light_deadband: 0.03,
            follow_local_light: true,
        }
    }
}

impl SegmentParams {
    /// The range of each field (`[segment]`): beyond these a camera sees no one (a
    /// threshold of more sigmas or levels than a person differs from the floor by).
    pub const RANGES: &'static [(&'static str, Range)] = &[
        ("sigmas", Range::above(0.0, 10.0)),
        ("min_distance_levels", Range::closed(0.0, 100.0)),
        ("shadow_brightness", Range::UNIT),
        ("shadow_chroma", Range::closed(0.0, 1.6)),
        ("shadow_margin_m", Range::closed(0.0, 100.0)),
        ("light_deadband", Range::closed(0.0, 0.5)),
    ];
}

/// One camera's segmentation.
#[derive(Debug, Clone, Default)]
pub struct Segmentation {
    pub width_px: u32,
    pub height_px: u32,
    /// Per pixel: a hue-saturation bin (foreground), [`LABEL_SHADOW`] or [`LABEL_BACKGROUND`].
    pub labels: Vec<u8>,
    /// Integral image of the foreground mask, `(width + 1) x (height + 1)`, row-major:
    /// entry `(x, y)` counts the foreground pixels above and left of pixel `(x, y)`.
    pub integral: Vec<u32>,
    /// Indices of the pixels labelled [`LABEL_SHADOW`], for the cross-view test.
    pub shadow_px: Vec<u32>,
}

#[inline]
pub fn is_foreground(label: u8) -> bool {
    (label as usize) < HS_BINS
}

impl Segmentation {
    /// Foreground pixels in columns `u0..u1` and rows `v0..v1` (clamped to the image).
    #[inline]
    pub fn count(&self, u0: u32, u1: u32, v0: u32, v1: u32) -> u32 {
        let stride = self.width_px as usize + 1;
        let (u0, u1) = (
            u0.min(self.width_px) as usize,
            u1.min(self.width_px) as usize,
        );
        let (v0, v1) = (
            v0.min(self.height_px) as usize,
            v1.min(self.height_px) as usize,
        );
        if u1 <= u0 || v1 <= v0 {
            return 0;
        }
        let at = |u: usize, v: usize| self.integral[v * stride + u];
        at(u1, v1) + at(u0, v0) - at(u0, v1) - at(u1, v0)
    }

    pub fn foreground_px(&self) -> u32 {
        *self.integral.last().unwrap_or(&0)
    }
}

/// Segments `image` against `background` into `out`, reusing its buffers: labels, then the
/// integral image. `shadow_floor` (from [`FloorViews::eligible`]) says where shadow may be;
/// an empty slice allows it everywhere.
pub fn segment(
    image: &RgbImage,
    background: &CameraBackground,
    shadow_floor: &[bool],
    params: &SegmentParams,
    out: &mut Segmentation,
) {
    label_pixels(
        image,
        background,
        shadow_floor,
        &[],
        params,
        &Light::UNCHANGED,
        None,
        out,
    );
    integrate(out);
}

/// The labels of every pixel (first pass; [`integrate`] completes a segmentation).
/// `rows[y]`, where given, is the column range of row `y` that any target's region can
/// reach (see [`relevant_columns`]); the rest of the row is labelled [`LABEL_SKIPPED`]
/// without being looked at. An empty `rows` labels everything. Each pixel is compared
/// with the background mean scaled by `light` ([`light::estimate`]), and a foreground
/// pixel's hue-saturation bin is taken in the background's light ([`Light::hs_bin`]).
#[allow(clippy::too_many_arguments)]
#[multiversion(targets("x86_64+avx2"))]
pub fn label_pixels(
    image: &RgbImage,
    background: &CameraBackground,
    shadow_floor: &[bool],
    rows: &[(u32, u32)],
    params: &SegmentParams,
    light: &Light,
    local: Option<&LocalLight>,
    out: &mut Segmentation,
) {
    let (w, h) = (image.width() as usize, image.height() as usize);
    out.width_px = w as u32;
    out.height_px = h as u32;
    out.labels.resize(w * h, LABEL_BACKGROUND);
    let rgb = image.as_raw();
    let thresholds2 = thresholds2(params);
    let mean = &background.mean;
    let spread = &background.spread;
    let n = out.labels.len();
    let (rgb, mean, spread) = (&rgb[..n * 3], &mean[..n * 3], &spread[..n]);
    let tables = (!light.is_unchanged()).then(|| light.tables());
    let mut scaled = [0u8; 3 * CHUNK];
    out.shadow_px.clear();
    for y in 0..h {
        let (a, b) = rows
            .get(y)
            .map_or((0, w), |&(a, b)| ((a as usize).min(w), (b as usize).min(w)));
        let row = &mut out.labels[y * w..(y + 1) * w];
        if a >= b {
            row.fill(LABEL_SKIPPED);
            continue;
        }
        row[..a].fill(LABEL_SKIPPED);
        row[b..].fill(LABEL_SKIPPED);
        // In chunks of 64 pixels: first every pixel's squared distance (a loop that
        // vectorises), then one bit per pixel that is not background. Only those few
        // percent of pixels take the full classification.
        let mut x0 = a;
        while x0 < b {
            let n = (b - x0).min(CHUNK);
            let p0 = y * w + x0;
            // A run whose tiles all have the camera's light is scaled as without tiles.
            let local_here = local.filter(|local| !local.is_run_at(light, (x0, x0 + n), y));
            let mean = match (&tables, local_here) {
                (_, Some(local)) => {
                    let scaled = &mut scaled[..3 * n];
                    scale_locally(&mean[p0 * 3..(p0 + n) * 3], local, (x0, y), scaled);
                    &*scaled
                }
                (None, None) => &mean[p0 * 3..(p0 + n) * 3],
                (Some([red, green, blue]), None) => {
                    let scaled = &mut scaled[..3 * n];
                    for (s, m) in scaled
                        .chunks_exact_mut(3)
                        .zip(mean[p0 * 3..(p0 + n) * 3].chunks_exact(3))
                    {
                        s.copy_from_slice(&[
                            red[m[0] as usize],
                            green[m[1] as usize],
                            blue[m[2] as usize],
                        ]);
                    }
                    &*scaled
                }
            };
            let mut distance2 = [0u32; CHUNK];
            squared_distances(&rgb[p0 * 3..(p0 + n) * 3], mean, &mut distance2[..n]);
            let mut outside = 0u64;
            for (i, (&d, &sp)) in distance2[..n].iter().zip(&spread[p0..p0 + n]).enumerate() {
                outside |= ((d > thresholds2[sp as usize]) as u64) << i;
            }
            let labels = &mut row[x0..x0 + n];
            labels.fill(LABEL_BACKGROUND);
            while outside != 0 {
                let i = outside.trailing_zeros() as usize;
                outside &= outside - 1;
                let p = p0 + i;
                let (r, g, bl) = (rgb[p * 3], rgb[p * 3 + 1], rgb[p * 3 + 2]);
                let m = [mean[i * 3], mean[i * 3 + 1], mean[i * 3 + 2]];
                let mut l = classify([r, g, bl], m, spread[p], params);
                let here = local.map_or(light, |local| local.at((x0 + i) as u32, y as u32));
                if l == LABEL_SHADOW {
                    if shadow_floor.get(p).copied().unwrap_or(true) {
                        out.shadow_px.push(p as u32);
                    } else {
                        l = here.hs_bin([r, g, bl]);
                    }
                } else if (tables.is_some() || !here.is_unchanged()) && is_foreground(l) {
                    l = here.hs_bin([r, g, bl]);
                }
                labels[i] = l;
            }
            x0 += n;
        }
    }
}

/// The background means `mean` of the pixels from `(x0, y)` on, scaled by the light of
/// their tiles into `scaled`, as [`Light::tables`] scales them (and the GPU kernel).
fn scale_locally(mean: &[u8], local: &LocalLight, (x0, y): (usize, usize), scaled: &mut [u8]) {
    let n = mean.len() / 3;
    let tile = light::TILE_PX as usize;
    let mut i = 0;
    // A run of pixels in one tile at a time: one gain, a loop that vectorises.
    while i < n {
        let end = (((x0 + i) / tile + 1) * tile - x0).min(n);
        let g = local.at((x0 + i) as u32, y as u32).clamped().gain;
        for (s, m) in scaled[i * 3..end * 3]
            .chunks_exact_mut(3)
            .zip(mean[i * 3..end * 3].chunks_exact(3))
        {
            for c in 0..3 {
                s[c] = light::scaled(m[c], g[c]);
            }
        }
        i = end;
    }
}

/// Per pixel, the squared RGB distance of `rgb` from `mean` (both interleaved). Each
/// channel's square is at most 255^2 and fits a u16, so the squares are taken in 16-bit
/// lanes (which every x86-64 vector unit multiplies) and summed in 32 bits.
#[inline]
fn squared_distances(rgb: &[u8], mean: &[u8], out: &mut [u32]) {
    let mut squares = [0u16; 3 * CHUNK];
    let squares = &mut squares[..rgb.len()];
    for ((s, &a), &b) in squares.iter_mut().zip(rgb).zip(mean) {
        let d = a.abs_diff(b) as u16;
        *s = d * d;
    }
    for (o, s) in out.iter_mut().zip(squares.chunks_exact(3)) {
        *o = s[0] as u32 + s[1] as u32 + s[2] as u32;
    }
}

/// Pixels per chunk of [`label_pixels`]' background test (one bit each in a `u64`).
const CHUNK: usize = 64;

/// The squared foreground distance threshold for every spread value: a pixel whose
/// squared RGB distance from the background mean is at most `thresholds2[spread]` is
/// background. Distances are integers, so `d^2 > t^2` exactly when `d^2 > floor(t^2)`; the
/// GPU kernel uploads this same table.
pub fn thresholds2(params: &SegmentParams) -> [u32; 256] {
    std::array::from_fn(|spread| {
        let t = (params.sigmas * spread as f32).max(params.min_distance_levels);
        (t * t).min(u32::MAX as f32) as u32
    })
}

/// Per image row, the range of columns that the region of a person box standing anywhere
/// within `margin_m` of the tracking area can cover (sampled on a `step_m` grid, widened
/// by `pad_px`). Pixels outside never enter detection or scoring, so segmentation skips
/// them; for a ceiling camera that is the ceiling and the upper walls.
pub fn relevant_columns(
    camera: &Camera,
    area: &TrackingArea,
    shape: &crate::geometry::PersonBox,
    margin_m: f64,
    step_m: f64,
    pad_px: u32,
) -> Vec<(u32, u32)> {
    let (w, h) = (camera.width_px(), camera.height_px());
    let mut rows = vec![(u32::MAX, 0u32); h as usize];
    let (min, max) = area.bounds_m();
    let (min, max) = (min - DVec2::splat(margin_m), max + DVec2::splat(margin_m));
    let nx = ((max.x - min.x) / step_m).ceil() as usize + 1;
    let ny = ((max.y - min.y) / step_m).ceil() as usize + 1;
    for i in 0..nx {
        for j in 0..ny {
            let p = DVec2::new(min.x + i as f64 * step_m, min.y + j as f64 * step_m);
            let Some(region) = crate::occlusion::region(camera, shape, p.extend(0.0)) else {
                continue;
            };
            let s = region.span;
            let (u0, u1) = (s.u0.saturating_sub(pad_px), (s.u1 + pad_px).min(w));
            for v in s.v0.saturating_sub(pad_px)..(s.v1 + pad_px).min(h) {
                let r = &mut rows[v as usize];
                *r = (r.0.min(u0), r.1.max(u1));
            }
        }
    }
    rows.into_iter()
        .map(|(a, b)| if a >= b { (0, 0) } else { (a, b) })
        .collect()
}

/// The integral image of the foreground labels.
#[multiversion(targets("x86_64+avx2"))]
pub fn integrate(out: &mut Segmentation) {
    let (w, h) = (out.width_px as usize, out.height_px as usize);
    integral_image(
        &out.labels,
        w,
        h,
        |l| is_foreground(l) as u32,
        &mut out.integral,
    );
}

/// The integral image of `weight` over a `w x h` row-major image of `values` into `out`,
/// `(w + 1) x (h + 1)` entries: entry `(x, y)` sums the weights above and left of pixel
/// `(x, y)`. `out`'s buffer is reused: row 0 and column 0 are zeroed, every other entry is
/// written (zeroing the whole table first cost as much as filling it). Inlined into its
/// callers, so that it is compiled for their targets.
#[inline(always)]
pub fn integral_image(
    values: &[u8],
    w: usize,
    h: usize,
    weight: impl Fn(u8) -> u32,
    out: &mut Vec<u32>,
) {
    let stride = w + 1;
    out.resize(stride * (h + 1), 0);
    out[..stride].fill(0);
    for y in 0..h {
        let mut row_sum = 0u32;
        let (above, below) = out.split_at_mut((y + 1) * stride);
        let above = &above[y * stride + 1..];
        let below = &mut below[..stride];
        below[0] = 0;
        for ((out, &up), &value) in below[1..]
            .iter_mut()
            .zip(above)
            .zip(&values[y * w..(y + 1) * w])
        {
            row_sum += weight(value);
            *out = up + row_sum;
        }
    }
}

/// The label of one pixel.
#[inline]
pub fn classify(pixel: [u8; 3], mean: [u8; 3], spread: u8, params: &SegmentParams) -> u8 {
    let d = [
        pixel[0] as i32 - mean[0] as i32,
        pixel[1] as i32 - mean[1] as i32,
        pixel[2] as i32 - mean[2] as i32,
    ];
    let distance2 = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) as f32;
    let noise = params.sigmas * spread as f32;
    let threshold = noise.max(params.min_distance_levels);
    if distance2 <= threshold * threshold {
        return LABEL_BACKGROUND;
    }
    if is_shadow(pixel, mean, noise, params) {
        return LABEL_SHADOW;
    }
    hs_bin(pixel[0], pixel[1], pixel[2])
}

fn is_shadow(pixel: [u8; 3], mean: [u8; 3], noise: f32, params: &SegmentParams) -> bool {
    let i = pixel.map(|v| v as f32);
    let m = mean.map(|v| v as f32);
    let mm = m[0] * m[0] + m[1] * m[1] + m[2] * m[2];
    if mm <= 0.0 {
        return false;
    }
    let im = i[0] * m[0] + i[1] * m[1] + i[2] * m[2];
    let alpha = im / mm;
    let [lo, hi] = params.shadow_brightness;
    if !(lo..=hi).contains(&alpha) {
        return false;
    }
    // Distance of the pixel from the background's colour line, against what the angle
    // tolerance and the noise allow at this brightness.
    let residual2 = (i[0] * i[0] + i[1] * i[1] + i[2] * i[2] - alpha * im).max(0.0);
    let allowed = params.shadow_chroma * alpha * mm.sqrt() + noise / params.sigmas.max(1.0);
    residual2 <= allowed * allowed
}

#[cfg(test)]
mod tests {
    use super::*;

    fn background(w: u32, h: u32, colour: [u8; 3]) -> CameraBackground {
        CameraBackground {
            camera: "c".into(),
            width_px: w,
            height_px: h,
            mean: colour.repeat((w * h) as usize),
            spread: vec![2; (w * h) as usize],
        }
    }

    #[test]
    fn foreground_shadow_and_background() {
        let params = SegmentParams::default();
        let grey = [120, 110, 100];
        assert_eq!(classify(grey, grey, 2, &params), LABEL_BACKGROUND);
        assert_eq!(
            classify([123, 108, 101], grey, 2, &params),
            LABEL_BACKGROUND
        );
        // Same chromaticity, 65% brightness: shadow.
        assert_eq!(classify([78, 72, 65], grey, 2, &params), LABEL_SHADOW);
        // Red shirt: foreground, red hue, high saturation.
        let red = classify([200, 30, 30], grey, 2, &params);
        assert!(is_foreground(red));
        assert_eq!(red, hs_bin(200, 30, 30));
        // Very dark clothing is not shadow.
        assert!(is_foreground(classify([20, 20, 22], grey, 2, &params)));
    }

    /// The integral image agrees with a direct count on random rectangles, including ones
    /// cut by the border, on an image whose width is odd.
    #[test]
    fn integral_counts_match_direct_counts() {
        let (w, h) = (37u32, 23u32);
        let bg = background(w, h, [100, 100, 100]);
        let mut image = RgbImage::from_pixel(w, h, image::Rgb([100, 100, 100]));
        let mut state = 12345u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as u32
        };
        for _ in 0..300 {
            let (x, y) = (next() % w, next() % h);
            image.put_pixel(x, y, image::Rgb([250, 10, 10]));
        }
        let mut seg = Segmentation::default();
        segment(&image, &bg, &[], &SegmentParams::default(), &mut seg);
        for _ in 0..200 {
            let (u0, v0) = (next() % (w + 5), next() % (h + 5));
            let (u1, v1) = (u0 + next() % 20, v0 + next() % 20);
            let mut direct = 0;
            for v in v0..v1.min(h) {
                for u in u0..u1.min(w) {
                    direct += is_foreground(seg.labels[(v * w + u) as usize]) as u32;
                }
            }
            assert_eq!(seg.count(u0, u1, v0, v1), direct);
        }
    }
}

#[cfg(test)]
mod relevance_tests {
    use super::*;
    use crate::geometry::PersonBox;

    /// On the ceiling rig the relevant columns cover every region of a box inside the area
    /// and leave out a good part of each image (ceiling, upper walls).
    #[test]
    fn relevant_columns_cover_every_region_and_skip_the_ceiling() {
        let rig = crate::synth::ceiling4_rig();
        let shape = PersonBox::default();
        for camera in rig.cameras() {
            let rows = relevant_columns(camera, rig.area(), &shape, 1.0, 0.1, 12);
            let covered: u64 = rows.iter().map(|(a, b)| (b - a) as u64).sum();
            let fraction = covered as f64 / (camera.width_px() * camera.height_px()) as f64;
            assert!(
                (0.3..0.95).contains(&fraction),
                "{}: {fraction}",
                camera.name()
            );
            for (x, y) in [(0.0, 0.0), (2.9, 2.9), (-2.9, 1.0), (1.37, -2.51)] {
                let Some(r) = crate::occlusion::region(camera, &shape, glam::DVec3::new(x, y, 0.0))
                else {
                    continue;
                };
                for v in r.span.v0..r.span.v1 {
                    let (a, b) = rows[v as usize];
                    assert!(
                        a <= r.span.u0 && r.span.u1 <= b,
                        "{} row {v}",
                        camera.name()
                    );
                }
            }
        }
    }
}
