// The optical-flow cue (built after the prelude, project.wgsl and cue.wgsl), the GPU twins
// of `cue::flow`: `track` follows a target's grid points from the previous frame to the
// current one (pyramidal Lucas-Kanade, forward and backward), `gather` counts the points
// each view kept, and `view_score` scores a hypothesis against them.
//
// A view's data (from the CPU, `flow::start_points`) are its grid points at the target's
// estimate: per point its place relative to the span (16-bit fractions of width and
// height) and in the image (1/256 pixel). `track` writes per point its relative place and
// where the flow took it, or LOST; `gather` sets the view's `data_count` to the points
// kept, and its weight to 0 where they are too few or the camera has no previous frame.
// A hypothesis scores the mean over the kept points of `tolerance - min(e, tolerance)`,
// `e` the larger coordinate difference between where the flow took the point and where
// the hypothesis's region puts it. Integers throughout (64-bit for the 2x2 solve): the
// CPU's points and scores to the bit.

// Mirrors `gpu::flow::FlowUniform`.
struct FlowParams {
    // `FlowParams::tolerance_px` in 1/256 pixel; the kernel is built only where
    // `tolerance_q8 * points` stays below 2^31.
    tolerance_q8: u32,
    min_points: u32,
    // `flow::max_fb_q8`: the largest forward-backward error, 1/256 pixel.
    max_fb_q8: u32,
    // Views in this submission (targets * cameras).
    views: u32,
    // `flow::MIN_EIGENVALUE_SUM` and `flow::MAX_STEP_Q8`. The 64-bit values are made at
    // run time from these: 64-bit literals compared at run time gave wrong answers on
    // lavapipe (Mesa 22.3).
    min_eigenvalue_sum: u32,
    max_step_q8: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(2) @binding(0) var<uniform> flow: FlowParams;
// Level 0 of the current and the previous frame, four pixels per word.
@group(2) @binding(1) var<storage, read> full: array<u32>;
@group(2) @binding(2) var<storage, read> full_previous: array<u32>;
// Every camera's labels, 4 per word (the scoring kernel's).
@group(2) @binding(3) var<storage, read> labels: array<u32>;
// Per view and point (index view * FLOW_POINTS + point): relative x, y, tracked x, y.
@group(2) @binding(4) var<storage, read_write> tracked: array<vec4<i32>>;

const RIM_SIDE: u32 = 2u * FLOW_WINDOW_RADIUS + 3u;
const SIDE: u32 = 2u * FLOW_WINDOW_RADIUS + 1u;

// Level `level`'s size of camera `c`.
fn level_size(c: u32, level: u32) -> vec2<i32> {
    if level == 0u {
        return vec2<i32>(cameras[c].size.xy);
    }
    return vec2<i32>(i32(features[c].width), i32(features[c].height));
}

// The grey level of pixel (u, v), clamped to the image, at `level` of camera `c`'s
// previous or current frame.
fn grey_at(c: u32, level: u32, previous: bool, u: i32, v: i32) -> i32 {
    let size = level_size(c, level);
    let p = u32(clamp(v, 0, size.y - 1) * size.x + clamp(u, 0, size.x - 1));
    if level == 0u {
        let at = features[c].full_first + p / 4u;
        var word: u32;
        if previous {
            word = full_previous[at];
        } else {
            word = full[at];
        }
        return i32((word >> (8u * (p % 4u))) & 255u);
    }
    let at = features[c].pixel_first + p;
    if previous {
        return i32(grey_previous[at]);
    }
    return i32(grey[at]);
}

// `flow::sample_q4`: the bilinear grey level at (x, y) (1/256 pixel) in 1/16 level.
fn sample_q4(c: u32, level: u32, previous: bool, x: i32, y: i32) -> i32 {
    let x0 = x >> 8u;
    let y0 = y >> 8u;
    let fx = x & 255;
    let fy = y & 255;
    let top = grey_at(c, level, previous, x0, y0) * (256 - fx)
        + grey_at(c, level, previous, x0 + 1, y0) * fx;
    let bottom = grey_at(c, level, previous, x0, y0 + 1) * (256 - fx)
        + grey_at(c, level, previous, x0 + 1, y0 + 1) * fx;
    return (top * (256 - fy) + bottom * fy + 2048) >> 12u;
}

// `flow::track_point`: where (x, y) (1/256 pixel, level 0) of the previous frame
// (`from_previous`) or the current one went in the other: (1, qx, qy), or (0, _, _).
fn track_point(c: u32, from_previous: bool, x: i32, y: i32) -> vec3<i32> {
    let lost = vec3<i32>(0, 0, 0);
    let to_previous = !from_previous;
    var guess = vec2<i32>(0, 0);
    var rim: array<i32, RIM_SIDE * RIM_SIDE>;
    var window: array<vec3<i32>, FLOW_WINDOW_PIXELS>;
    let radius = i32(FLOW_WINDOW_RADIUS);
    for (var step = 0u; step < FLOW_LEVELS; step++) {
        let level = FLOW_LEVELS - 1u - step;
        let size = level_size(c, level);
        if size.x < 2 || size.y < 2 {
            return lost;
        }
        let px = x >> level;
        let py = y >> level;
        for (var r = 0u; r < RIM_SIDE; r++) {
            for (var k = 0u; k < RIM_SIDE; k++) {
                let dx = i32(k) - radius - 1;
                let dy = i32(r) - radius - 1;
                rim[r * RIM_SIDE + k] = sample_q4(c, level, from_previous, px + dx * 256, py + dy * 256);
            }
        }
        var gxx = 0;
        var gxy = 0;
        var gyy = 0;
        for (var r = 0u; r < SIDE; r++) {
            for (var k = 0u; k < SIDE; k++) {
                let at = (r + 1u) * RIM_SIDE + k + 1u;
                let ix = rim[at + 1u] - rim[at - 1u];
                let iy = rim[at + RIM_SIDE] - rim[at - RIM_SIDE];
                window[r * SIDE + k] = vec3<i32>(rim[at], ix, iy);
                gxx += ix * ix;
                gxy += ix * iy;
                gyy += iy * iy;
            }
        }
        let a = i64(gxx);
        let b = i64(gxy);
        let d = i64(gyy);
        let t = i64(flow.min_eigenvalue_sum);
        if a < t || d < t || (a - t) * (d - t) < b * b {
            return lost;
        }
        let det_9 = (a * d - b * b) >> 9u;
        let max_step = i64(flow.max_step_q8);
        var nu = vec2<i32>(0, 0);
        for (var it = 0u; it < FLOW_MAX_ITERATIONS; it++) {
            let qx = px + guess.x + nu.x;
            let qy = py + guess.y + nu.y;
            var bx = 0;
            var by = 0;
            for (var r = 0u; r < SIDE; r++) {
                for (var k = 0u; k < SIDE; k++) {
                    let dx = i32(k) - radius;
                    let dy = i32(r) - radius;
                    let m = sample_q4(c, level, to_previous, qx + dx * 256, qy + dy * 256);
                    let p = window[r * SIDE + k];
                    let diff = p.x - m;
                    bx += diff * p.y;
                    by += diff * p.z;
                }
            }
            let ex = (d * i64(bx) - b * i64(by)) / det_9;
            let ey = (a * i64(by) - b * i64(bx)) / det_9;
            if ex > max_step || -ex > max_step || ey > max_step || -ey > max_step {
                return lost;
            }
            let eta = vec2<i32>(i32(ex), i32(ey));
            nu += eta;
            if abs(eta.x) < FLOW_EPSILON_Q8 && abs(eta.y) < FLOW_EPSILON_Q8 {
                break;
            }
        }
        guess += nu;
        if level > 0u {
            guess *= 2;
        }
    }
    let q = vec2<i32>(x, y) + guess;
    let size = level_size(c, 0u);
    if q.x < 0 || q.y < 0 || q.x > (size.x - 1) * 256 || q.y > (size.y - 1) * 256 {
        return lost;
    }
    return vec3<i32>(1, q.x, q.y);
}

// One invocation per (view, point): `flow::track` of the view's start point.
@compute @workgroup_size(64)
fn track(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= flow.views * FLOW_POINTS {
        return;
    }
    let v = i / FLOW_POINTS;
    let k = i % FLOW_POINTS;
    let c = v % params.cameras;
    let view = views_in[v];
    var out = vec4<i32>(0, 0, FLOW_LOST, FLOW_LOST);
    if view.weight != 0u && (features[c].flags & FLAG_PREVIOUS) != 0u
        && view.data_count == 4u * FLOW_POINTS {
        let d = view.data_first + 4u * k;
        out.x = data[d];
        out.y = data[d + 1u];
        let x = data[d + 2u];
        let y = data[d + 3u];
        let there = track_point(c, true, x, y);
        if there.x == 1 {
            let back = track_point(c, false, there.y, there.z);
            let ex = i64(back.y - x);
            let ey = i64(back.z - y);
            let fb = i64(flow.max_fb_q8);
            if back.x == 1 && ex * ex + ey * ey <= fb * fb {
                let u = u32((there.y + 128) >> 8u);
                let w = u32((there.z + 128) >> 8u);
                let cam = cameras[c];
                if u < cam.size.x && w < cam.size.y {
                    let p = w * cam.size.x + u;
                    let label = (labels[cam.size.z + p / 4u] >> (8u * (p % 4u))) & 0xffu;
                    if label < HS_BINS {
                        out.z = there.y;
                        out.w = there.z;
                    }
                }
            }
        }
    }
    tracked[i] = out;
}

// One invocation per view: the points it kept; a view that kept too few does not judge.
@compute @workgroup_size(64)
fn gather(@builtin(global_invocation_id) gid: vec3<u32>) {
    let v = gid.x;
    if v >= flow.views || views_in[v].weight == 0u {
        return;
    }
    var kept = 0u;
    for (var k = 0u; k < FLOW_POINTS; k++) {
        kept += u32(tracked[v * FLOW_POINTS + k].z != FLOW_LOST);
    }
    let c = v % params.cameras;
    let previous = (features[c].flags & FLAG_PREVIOUS) != 0u;
    let complete = views_in[v].data_count == 4u * FLOW_POINTS;
    if !previous || !complete || kept < flow.min_points {
        views_in[v].weight = 0u;
    }
    views_in[v].data_count = kept;
}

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

// `flow::agreement` over the points the view kept.
fn view_score(c: u32, p: u32, s: Silhouette, view: CueView) -> u32 {
    let n = view.data_count;
    let tolerance = i32(flow.tolerance_q8);
    if n == 0u || tolerance <= 0 {
        return 0u;
    }
    let v = u32(particles[p].w) * params.cameras + c;
    let w = i32(s.span.y - s.span.x);
    let h = i32(s.span.w - s.span.z);
    var total = 0u;
    for (var k = 0u; k < FLOW_POINTS; k++) {
        let point = tracked[v * FLOW_POINTS + k];
        if point.z == FLOW_LOST {
            continue;
        }
        let px = i32(s.span.x) * 256 + mul_shr8(point.x, w);
        let py = i32(s.span.z) * 256 + mul_shr8(point.y, h);
        let e = max(abs(px - point.z), abs(py - point.w));
        total += u32(tolerance - min(e, tolerance));
    }
    return ratio_q16(total, flow.tolerance_q8 * n);
}
