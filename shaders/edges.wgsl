// The edge cue: the GPU twin of `cue::edges` (built after the prelude, project.wgsl and
// cue.wgsl). Passes, dispatched in this order:
//   `gradients`:         one invocation per level-1 pixel of a camera (y: the camera):
//                        Sobel, orientation bin by integer tangent comparisons and L1
//                        magnitude, packed as `bin << 16 | magnitude` (`edges::gradients`);
//   `integrate_rows`:    one per row: the row's running sums per orientation;
//   `integrate_columns`: one per (column, orientation): the columns' running sums; the two
//                        give `edges::integrate`'s integral histogram;
//   `views`, `combine`:  cue.wgsl's, with `view_score` below: the region's band-by-
//                        orientation histogram from 4 lookups per bin, its square roots in
//                        14-bit fixed point and the Bhattacharyya coefficient with the
//                        model (`edges::bhattacharyya`), in f64 holding integers exactly.

@group(2) @binding(0) var<storage, read_write> pixels: array<u32>;
@group(2) @binding(1) var<storage, read_write> integral: array<u32>;

fn grey_at(f: FeatureCamera, u: u32, v: u32) -> i32 {
    return i32(grey[f.pixel_first + v * f.width + u]);
}

// `edges::orientation_bin`.
fn orientation_bin(gx_in: i32, gy_in: i32) -> u32 {
    var gx = gx_in;
    var gy = gy_in;
    if gx < 0 {
        gx = -gx;
        gy = -gy;
    }
    // |gy| * 4096 <= 1020 * 4096 and tan * gx <= 9889 * 1020: both fit a u32.
    let a = u32(abs(gy)) * 4096u;
    let b = u32(gx);
    var k = 0u;
    for (var i = 0u; i < 3u; i++) {
        if a > EDGE_TAN_Q12[i] * b {
            k += 1u;
        }
    }
    if gy >= 0 {
        return k;
    }
    return 7u - k;
}

@compute @workgroup_size(64)
fn gradients(@builtin(global_invocation_id) gid: vec3<u32>) {
    let f = features[gid.y];
    if (f.flags & FLAG_DELIVERED) == 0u || gid.x >= f.width * f.height {
        return;
    }
    let u = gid.x % f.width;
    let v = gid.x / f.width;
    var out = 0u;
    if u >= 1u && v >= 1u && u + 1u < f.width && v + 1u < f.height {
        let gx = (grey_at(f, u + 1u, v - 1u) + 2 * grey_at(f, u + 1u, v) + grey_at(f, u + 1u, v + 1u))
            - (grey_at(f, u - 1u, v - 1u) + 2 * grey_at(f, u - 1u, v) + grey_at(f, u - 1u, v + 1u));
        let gy = (grey_at(f, u - 1u, v + 1u) + 2 * grey_at(f, u, v + 1u) + grey_at(f, u + 1u, v + 1u))
            - (grey_at(f, u - 1u, v - 1u) + 2 * grey_at(f, u, v - 1u) + grey_at(f, u + 1u, v - 1u));
        out = (orientation_bin(gx, gy) << 16u) | u32(abs(gx) + abs(gy));
    }
    pixels[f.pixel_first + gid.x] = out;
}

fn integral_at(f: FeatureCamera, u: u32, v: u32) -> u32 {
    return (f.integral_first + v * (f.width + 1u) + u) * EDGE_ORIENTATIONS;
}

@compute @workgroup_size(64)
fn integrate_rows(@builtin(global_invocation_id) gid: vec3<u32>) {
    let f = features[gid.y];
    let v = gid.x;
    if (f.flags & FLAG_DELIVERED) == 0u || v > f.height {
        return;
    }
    var row: array<u32, EDGE_ORIENTATIONS>;
    for (var k = 0u; k < EDGE_ORIENTATIONS; k++) {
        integral[integral_at(f, 0u, v) + k] = 0u;
    }
    for (var u = 0u; u < f.width; u++) {
        if v > 0u {
            let p = pixels[f.pixel_first + (v - 1u) * f.width + u];
            row[p >> 16u] += p & 0xffffu;
        }
        let at = integral_at(f, u + 1u, v);
        for (var k = 0u; k < EDGE_ORIENTATIONS; k++) {
            integral[at + k] = row[k];
        }
    }
}

@compute @workgroup_size(64)
fn integrate_columns(@builtin(global_invocation_id) gid: vec3<u32>) {
    let f = features[gid.y];
    let column = gid.x / EDGE_ORIENTATIONS;
    let k = gid.x % EDGE_ORIENTATIONS;
    if (f.flags & FLAG_DELIVERED) == 0u || column > f.width {
        return;
    }
    for (var v = 1u; v <= f.height; v++) {
        integral[integral_at(f, column, v) + k] += integral[integral_at(f, column, v - 1u) + k];
    }
}

// `EdgeImage::box_sums`, one orientation.
fn box_sum(f: FeatureCamera, s: vec4<u32>, k: u32) -> u32 {
    if s.y <= s.x || s.w <= s.z {
        return 0u;
    }
    return integral[integral_at(f, s.y, s.w) + k] - integral[integral_at(f, s.y, s.z) + k]
        - integral[integral_at(f, s.x, s.w) + k] + integral[integral_at(f, s.x, s.z) + k];
}

// Rust's `f64::round` for x >= 0: halves away from zero (WGSL's `round` takes them to even).
fn round_half_up(x: f64) -> f64 {
    let f = floor(x);
    if x - f >= 0.5 {
        return f + 1.0;
    }
    return f;
}

fn view_score(c: u32, p: u32, s: Silhouette, view: CueView) -> u32 {
    let f = features[c];
    var histogram: array<u32, EDGE_BINS>;
    var total = f64(0.0);
    for (var band = 0u; band < BANDS; band++) {
        let b = s.bands[band];
        if span_empty(b) {
            continue;
        }
        let span = level1_span(f, b);
        for (var k = 0u; k < EDGE_ORIENTATIONS; k++) {
            let h = box_sum(f, span, k);
            histogram[band * EDGE_ORIENTATIONS + k] = h;
            total += f64(h);
        }
    }
    if total == 0.0 {
        return 0u;
    }
    // `edges::sqrt_q14` of the hypothesis, then the products with the model: each below
    // 2^28, their sum below 2^34, all exact in f64.
    var sum = f64(0.0);
    for (var i = 0u; i < EDGE_BINS; i++) {
        let root = round_half_up(sqrt(f64(histogram[i]) / total) * EDGE_SQRT_SCALE);
        sum += root * f64(data[view.data_first + i]);
    }
    return u32(min(floor(max(sum, 0.0) * f64(SCORE_SCALE) / 268435456.0), f64(SCORE_SCALE)));
}
