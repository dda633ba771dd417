//! RGB to HSV, and the 10x10 hue-saturation bin of a pixel.
//!
//! Value ranges: H in [0, 360) degrees, S and V in [0, 1]. The bin is computed in integer
//! arithmetic, exactly as `floor(H / 36)` and `floor(10 S)` (each clamped to 9), so that a
//! GPU kernel can reproduce it bit for bit.

/// Hue bins and saturation bins of the appearance histograms (the paper's 10x10).
pub const HUE_BINS: usize = 10;
pub const SATURATION_BINS: usize = 10;
pub const HS_BINS: usize = HUE_BINS * SATURATION_BINS;

/// RGB (8-bit) to (H degrees, S, V).
pub fn rgb_to_hsv(r: u8, g: u8, b: u8) -> (f64, f64, f64) {
    let (rf, gf, bf) = (r as f64, g as f64, b as f64);
    let max = rf.max(gf).max(bf);
    let min = rf.min(gf).min(bf);
    let delta = max - min;
    let v = max / 255.0;
    let s = if max > 0.0 { delta / max } else { 0.0 };
    if delta == 0.0 {
        return (0.0, s, v);
    }
    let h = if max == rf {
        60.0 * ((gf - bf) / delta).rem_euclid(6.0)
    } else if max == gf {
        60.0 * ((bf - rf) / delta + 2.0)
    } else {
        60.0 * ((rf - gf) / delta + 4.0)
    };
    (h.rem_euclid(360.0), s, v)
}

/// The hue-saturation bin, `hue_bin * SATURATION_BINS + saturation_bin`, in 0..100.
#[inline]
pub fn hs_bin(r: u8, g: u8, b: u8) -> u8 {
    let (r, g, b) = (r as u32, g as u32, b as u32);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let delta = max - min;
    if delta == 0 {
        return 0;
    }
    // Hue as a position in [0, 6 delta): sextant times delta plus the offset within it.
    let hue6 = if max == r {
        if g >= b { g - b } else { 6 * delta - (b - g) }
    } else if max == g {
        2 * delta + b - r
    } else {
        4 * delta + r - g
    };
    let h_bin = (HUE_BINS as u32 * hue6 / (6 * delta)).min(HUE_BINS as u32 - 1);
    let s_bin = (SATURATION_BINS as u32 * delta / max).min(SATURATION_BINS as u32 - 1);
    (h_bin * SATURATION_BINS as u32 + s_bin) as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The integer bin agrees with the float HSV on every colour of a dense sample grid.
    #[test]
    fn integer_bin_matches_float_hsv() {
        for r in (0..=255u32).step_by(3) {
            for g in (0..=255u32).step_by(5) {
                for b in (0..=255u32).step_by(7) {
                    let (h, s, _) = rgb_to_hsv(r as u8, g as u8, b as u8);
                    let h_bin = ((h / 36.0 + 1e-9).floor() as usize).min(9);
                    let s_bin = ((s * 10.0 + 1e-9).floor() as usize).min(9);
                    let expected = if s == 0.0 { 0 } else { h_bin * 10 + s_bin };
                    assert_eq!(
                        hs_bin(r as u8, g as u8, b as u8) as usize,
                        expected,
                        "rgb {r} {g} {b} h {h} s {s}"
                    );
                }
            }
        }
    }

    #[test]
    fn primaries() {
        assert_eq!(rgb_to_hsv(255, 0, 0), (0.0, 1.0, 1.0));
        assert_eq!(rgb_to_hsv(0, 255, 0).0, 120.0);
        assert_eq!(rgb_to_hsv(0, 0, 255).0, 240.0);
        assert_eq!(hs_bin(255, 0, 0), 9);
        assert_eq!(hs_bin(0, 0, 255), 6 * 10 + 9);
        assert_eq!(hs_bin(128, 128, 128), 0);
    }
}
