// The motion-history cue: the GPU twin of `cue::motion` (built after the prelude,
// project.wgsl and cue.wgsl). Passes, dispatched in this order:
//   `update_history`:    one invocation per level-1 pixel of a camera (y: the camera): set
//                        to MOTION_TAU where the grey level changed by more than the
//                        threshold, else decayed; cleared without a previous frame
//                        (`motion::update_history`);
//   `integrate_rows`, `integrate_columns`: its integral image (`motion::integrate`);
//   `reference`:         one per (target, camera) that may judge: a view whose window
//                        around the target's estimate holds too little motion stops
//                        judging (its weight set to 0: `Motion::reference`);
//   `views`, `combine`:  cue.wgsl's, with `view_score` below: the region's motion density
//                        against its ring's (`motion::contrast`), in f64 holding integers
//                        exactly.

// Mirrors `gpu::motion::MotionUniform`.
struct MotionParams {
    min_evidence: f64,
    diff_levels: u32,
    decay: u32,
    // Views in use (targets * cameras).
    views: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(2) @binding(0) var<storage, read_write> motion_history: array<u32>;
@group(2) @binding(1) var<storage, read_write> integral: array<u32>;
@group(2) @binding(2) var<uniform> motion: MotionParams;

@compute @workgroup_size(64)
fn update_history(@builtin(global_invocation_id) gid: vec3<u32>) {
    let f = features[gid.y];
    if (f.flags & FLAG_DELIVERED) == 0u || gid.x >= f.width * f.height {
        return;
    }
    let at = f.pixel_first + gid.x;
    if (f.flags & FLAG_PREVIOUS) == 0u {
        motion_history[at] = 0u;
        return;
    }
    let a = grey_previous[at];
    let b = grey[at];
    let d = max(a, b) - min(a, b);
    if d > motion.diff_levels {
        motion_history[at] = MOTION_TAU;
    } else {
        motion_history[at] = motion_history[at] - min(motion_history[at], motion.decay);
    }
}

fn integral_at(f: FeatureCamera, u: u32, v: u32) -> u32 {
    return f.integral_first + v * (f.width + 1u) + u;
}

@compute @workgroup_size(64)
fn integrate_rows(@builtin(global_invocation_id) gid: vec3<u32>) {
    let f = features[gid.y];
    let v = gid.x;
    if (f.flags & FLAG_DELIVERED) == 0u || v > f.height {
        return;
    }
    var row = 0u;
    integral[integral_at(f, 0u, v)] = 0u;
    for (var u = 0u; u < f.width; u++) {
        if v > 0u {
            row += motion_history[f.pixel_first + (v - 1u) * f.width + u];
        }
        integral[integral_at(f, u + 1u, v)] = row;
    }
}

@compute @workgroup_size(64)
fn integrate_columns(@builtin(global_invocation_id) gid: vec3<u32>) {
    let f = features[gid.y];
    let column = gid.x;
    if (f.flags & FLAG_DELIVERED) == 0u || column > f.width {
        return;
    }
    for (var v = 1u; v <= f.height; v++) {
        integral[integral_at(f, column, v)] += integral[integral_at(f, column, v - 1u)];
    }
}

// `MotionImage::sum`: the history over a full-resolution span, and its area at level 1.
fn span_sum(f: FeatureCamera, full: vec4<u32>) -> vec2<u32> {
    let s = level1_span(f, full);
    if s.y <= s.x || s.w <= s.z {
        return vec2<u32>(0u);
    }
    let sum = integral[integral_at(f, s.y, s.w)] + integral[integral_at(f, s.x, s.z)]
        - integral[integral_at(f, s.y, s.z)] - integral[integral_at(f, s.x, s.w)];
    return vec2<u32>(sum, (s.y - s.x) * (s.w - s.z));
}

// `motion::window`: the span and the ring around it.
fn window(s: vec4<u32>) -> vec4<u32> {
    let w = s.y - s.x;
    let h = s.w - s.z;
    return vec4<u32>(s.x - min(s.x, w / 2u), s.y + w / 2u, s.z - min(s.z, h / 8u), s.w + h / 8u);
}

// One invocation per (target, camera); the view's data is the target's span at its
// estimate.
@compute @workgroup_size(64)
fn reference(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= motion.views {
        return;
    }
    let view = views_in[i];
    if view.weight == 0u {
        return;
    }
    let c = i % params.cameras;
    let d = view.data_first;
    let span = vec4<u32>(u32(data[d]), u32(data[d + 1u]), u32(data[d + 2u]), u32(data[d + 3u]));
    let s = span_sum(features[c], window(span));
    let density = f64(s.x) / (f64(max(s.y, 1u)) * f64(MOTION_TAU));
    if !(density >= motion.min_evidence) {
        views_in[i].weight = 0u;
    }
}

// floor(num * 65535 / (num + other)) for integers num, other < 2^52 held in f64: long
// division, every intermediate exact (`motion::contrast`'s u128 arithmetic).
fn fraction_q16(num: f64, other: f64) -> u32 {
    let d = num + other;
    // num * 2^16 = q * d + r, 0 <= r < d.
    var q = 0u;
    var r = num;
    if r >= d {
        q = 1u;
        r -= d;
    }
    for (var i = 0u; i < 16u; i++) {
        r *= 2.0;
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
    let f = features[c];
    let inside = span_sum(f, s.span);
    let all = span_sum(f, window(s.span));
    if inside.y == 0u {
        return 0u;
    }
    let ring = all.x - min(all.x, inside.x);
    let a_ring = all.y - min(all.y, inside.y);
    let num = f64(inside.x) * f64(max(a_ring, 1u));
    let other = f64(ring) * f64(inside.y);
    if num + other == 0.0 {
        return 0u;
    }
    return fraction_q16(num, other);
}
