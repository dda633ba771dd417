// The optical-flow cue's scoring: the GPU twin of `cue::flow::agreement` (built after the
// prelude, project.wgsl and cue.wgsl). The reference, tracked on the CPU from the shared
// frame state (pyramidal Lucas-Kanade on the points of a target's region at its estimate),
// comes as the view's data: per point its place relative to the span (16-bit fractions of
// width and height) and where the flow took it (1/256 pixel). A hypothesis scores the mean
// over the points of `tolerance - min(e, tolerance)`, `e` the larger coordinate difference
// between where the flow took the point and where the hypothesis's region puts it. Integer
// arithmetic: the CPU's score to the bit. No feature passes.

// Mirrors `gpu::flow::FlowUniform`.
struct FlowParams {
    // `FlowParams::tolerance_px` in 1/256 pixel; the kernel is built only where
    // `tolerance_q8 * points` stays below 2^31.
    tolerance_q8: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(2) @binding(0) var<uniform> flow: FlowParams;

// floor(x * w / 256) for w >= 0 without overflowing i32 (Rust's i64 `(x * w) >> 8`).
fn mul_shr8(x: i32, w: i32) -> i32 {
    return (x >> 8u) * w + (((x & 255) * w) >> 8u);
}

// floor(num * 65535 / d) for num <= d < 2^31, by long division (the CPU's u64 division).
fn ratio_q16(num: u32, d: u32) -> u32 {
    // num * 2^16 = q * d + r, 0 <= r < d.
    var q = 0u;
    var r = num;
    if r >= d {
        q = 1u;
        r -= d;
    }
    for (var i = 0u; i < 16u; i++) {
        r *= 2u;
        q *= 2u;
        if r >= d {
            r -= d;
            q += 1u;
        }
    }
    // num * 65535 = num * 2^16 - num.
    if r >= num {
        return q;
    }
    return q - 1u;
}

fn view_score(c: u32, p: u32, s: Silhouette, view: CueView) -> u32 {
    let n = view.data_count / 4u;
    let tolerance = i32(flow.tolerance_q8);
    if n == 0u || tolerance <= 0 {
        return 0u;
    }
    let w = i32(s.span.y - s.span.x);
    let h = i32(s.span.w - s.span.z);
    var total = 0u;
    for (var k = 0u; k < n; k++) {
        let d = view.data_first + 4u * k;
        let px = i32(s.span.x) * 256 + mul_shr8(data[d], w);
        let py = i32(s.span.z) * 256 + mul_shr8(data[d + 1u], h);
        let e = max(abs(px - data[d + 2u]), abs(py - data[d + 3u]));
        total += u32(tolerance - min(e, tolerance));
    }
    return ratio_q16(total, flow.tolerance_q8 * n);
}
