//! Stateless, seeded hash noise: the same inputs give the same draw on any thread.

/// SplitMix64's finaliser: a good 64-bit mix.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[inline]
pub fn hash4(a: u64, b: u64, c: u64, d: u64) -> u64 {
    mix64(mix64(mix64(mix64(a) ^ b) ^ c) ^ d)
}

/// A uniform draw in [0, 1).
#[inline]
pub fn hash_unit(a: u64, b: u64, c: u64, d: u64) -> f64 {
    (hash4(a, b, c, d) >> 11) as f64 / (1u64 << 53) as f64
}

/// Three approximately standard-normal draws from one hash (Irwin-Hall of four 16-bit
/// uniforms each; plenty for sensor noise).
#[inline]
pub fn gaussian3(h: u64) -> [f32; 3] {
    let h2 = mix64(h ^ 0x9E37_79B9_7F4A_7C15);
    let h3 = mix64(h2);
    let sum4 = |x: u64| {
        let s = (x & 0xFFFF) + ((x >> 16) & 0xFFFF) + ((x >> 32) & 0xFFFF) + (x >> 48);
        // Mean 2 * 65535, variance 4 / 12 (in units of 65536^2).
        (s as f32 / 65536.0 - 2.0) * 1.732_050_8
    };
    [sum4(h), sum4(h2), sum4(h3)]
}

/// Smooth value noise on the plane, in [0, 1), with cells of size 1.
pub fn value_noise(seed: u64, x: f64, y: f64) -> f64 {
    let (xi, yi) = (x.floor(), y.floor());
    let (fx, fy) = (x - xi, y - yi);
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let corner =
        |dx: f64, dy: f64| hash_unit(seed, (xi + dx) as i64 as u64, (yi + dy) as i64 as u64, 7);
    let top = corner(0.0, 0.0) + (corner(1.0, 0.0) - corner(0.0, 0.0)) * sx;
    let bottom = corner(0.0, 1.0) + (corner(1.0, 1.0) - corner(0.0, 1.0)) * sx;
    top + (bottom - top) * sy
}
