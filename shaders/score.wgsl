// Particle scoring: the GPU twin of the CPU filter's per-hypothesis loop
// (`occlusion::region`, `appearance::bhattacharyya` and `appearance::likelihood`), for every
// hypothesis of every target in every camera in one submission.
//
// Two entry points, dispatched one after the other in one pass:
//   `views`:   one invocation per (camera, particle). Projects the person box standing at
//              the particle (f32; the CPU projects in f64, see src/gpu/score.rs), samples its
//              region on the fixed 8 x 16 grid, skipping points inside the target's
//              excluded spans, counts the hue-saturation bins in a private packed-u8
//              histogram and returns the Bhattacharyya coefficient and the fill.
//   `combine`: one invocation per particle. Averages the scoring cameras' (bc, fill) with
//              their weights, in camera order as the CPU does, and writes the likelihood: the
//              one float per particle that is read back.
//
// Value ranges: labels 0..99 are hue-saturation bins (foreground), 100..255 background,
// shadow or skipped. Pixel coordinates: column u in [0, width), row v in [0, height), pixel
// centres at integers.

const HS_BINS: u32 = 100u;
const BANDS: u32 = 4u;
const SAMPLE_COLS: u32 = 8u;
const SAMPLE_ROWS: u32 = 16u;
// occlusion::MIN_IN_IMAGE_FRACTION
const MIN_IN_IMAGE_FRACTION: f32 = 0.7;
// geometry::MIN_DEPTH_M
const MIN_DEPTH_M: f32 = 1e-3;
const F32_MAX: f32 = 3.4028235e38;

struct Params {
    // Particles in this submission (all targets).
    particles: u32,
    cameras: u32,
    lambda: f32,
    lambda_fill: f32,
    // Nonzero: write every (camera, particle) region to `regions` (tests).
    debug: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// One camera: mirrors `CameraUniform` in src/gpu/score.rs.
struct Camera {
    // Rows of the world-to-camera rotation; w: the translation's component.
    rot0: vec4<f32>,
    rot1: vec4<f32>,
    rot2: vec4<f32>,
    // xyz: the camera centre in world metres; w: the lens model's monotonic radius squared
    // (F32_MAX when unbounded).
    centre: vec4<f32>,
    // fx, fy, cx, cy in pixels.
    intrinsics: vec4<f32>,
    // k1, k2, p1, p2.
    distortion: vec4<f32>,
    // k3, skew, width, height (pixels, as floats).
    extra: vec4<f32>,
    // width, height, first label word of this camera, unused.
    size: vec4<u32>,
}

// One target: mirrors `TargetUniform`.
struct Target {
    // size_x, size_y, height in metres; w: 1 / (sum of the scoring cameras' weights).
    shape: vec4<f32>,
    // First particle, particle count, unused, unused.
    range: vec4<u32>,
}

// One target in one camera (index target * cameras + camera): mirrors `ViewUniform`.
struct View {
    // 0: the camera does not score this target.
    weight: f32,
    _pad: u32,
    // The excluded spans: first index into `excluded`, count.
    exclude_first: u32,
    exclude_count: u32,
}

// A region as the CPU's `occlusion::Region` holds it, for the tests: the bounding span, then
// the bands bottom to top, each (u0, u1, v0, v1). All zero: no region (`None`).
struct RegionOut {
    span: vec4<u32>,
    bands: array<vec4<u32>, 4>,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> cameras: array<Camera>;
@group(0) @binding(2) var<storage, read> targets: array<Target>;
@group(0) @binding(3) var<storage, read> views_in: array<View>;
// Per view, HS_BINS square roots of the reference histogram.
@group(0) @binding(4) var<storage, read> models: array<f32>;
// (u0, u1, v0, v1) spans.
@group(0) @binding(5) var<storage, read> excluded: array<vec4<u32>>;
// xyz: position in world metres; w: the target's index (bits).
@group(0) @binding(6) var<storage, read> particles: array<vec4<f32>>;
// Every camera's labels, 4 per word, cameras one after the other.
@group(0) @binding(7) var<storage, read> labels: array<u32>;
// sqrt(k) for k = 0..128, the CPU's table.
@group(0) @binding(8) var<storage, read> sqrt_table: array<f32, 129>;
// Per particle and camera (index particle * cameras + camera): (bc, fill).
@group(0) @binding(9) var<storage, read_write> scores: array<vec2<f32>>;
@group(0) @binding(10) var<storage, read_write> likelihoods: array<f32>;
@group(0) @binding(11) var<storage, read_write> regions: array<RegionOut>;

fn distort_raw(cam: Camera, p: vec2<f32>) -> vec2<f32> {
    let x = p.x;
    let y = p.y;
    let k1 = cam.distortion.x;
    let k2 = cam.distortion.y;
    let p1 = cam.distortion.z;
    let p2 = cam.distortion.w;
    let k3 = cam.extra.x;
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    return vec2<f32>(
        x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
        y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
    );
}

// `Camera::camera_to_pixel`: beyond the polynomial's monotonic range the mapping continues
// linearly along the ray.
fn to_pixel(cam: Camera, p_cam: vec3<f32>) -> vec2<f32> {
    let xy = vec2<f32>(p_cam.x / p_cam.z, p_cam.y / p_cam.z);
    let r2 = xy.x * xy.x + xy.y * xy.y;
    var d: vec2<f32>;
    if r2 > cam.centre.w {
        let scale = sqrt(r2 / cam.centre.w);
        d = distort_raw(cam, xy / scale) * scale;
    } else {
        d = distort_raw(cam, xy);
    }
    let k = cam.intrinsics;
    return vec2<f32>(k.x * d.x + cam.extra.y * d.y + k.z, k.y * d.y + k.w);
}

fn world_to_camera(cam: Camera, p: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(
        dot(cam.rot0.xyz, p) + cam.rot0.w,
        dot(cam.rot1.xyz, p) + cam.rot1.w,
        dot(cam.rot2.xyz, p) + cam.rot2.w,
    );
}

fn span_empty(s: vec4<u32>) -> bool {
    return s.y <= s.x || s.w <= s.z;
}

// `PixelRect::pixel_ranges`: the first pixel index whose centre is at or past `x`.
fn to_index(x: f32) -> u32 {
    return u32(max(ceil(x), 0.0));
}

// `occlusion::region`: the box's silhouette in four bands; `ok` false where the camera
// does not see enough of it.
struct Silhouette {
    ok: bool,
    span: vec4<u32>,
    bands: array<vec4<u32>, 4>,
}

fn silhouette(cam: Camera, shape: vec3<f32>, base: vec3<f32>) -> Silhouette {
    var out: Silhouette;
    out.ok = false;
    let sight = (base - cam.centre.xyz).xy;
    var across = vec2<f32>(1.0, 0.0);
    if dot(sight, sight) > 1e-12 {
        let d = normalize(sight);
        across = vec2<f32>(-d.y, d.x);
    }
    let width_m = shape.x * abs(across.x) + shape.y * abs(across.y);
    let half = vec3<f32>(across * (width_m / 2.0), 0.0);
    var left: array<vec2<f32>, 5>;
    var right: array<vec2<f32>, 5>;
    for (var k = 0u; k <= BANDS; k++) {
        let z = shape.z * f32(k) / f32(BANDS);
        let mid = base + vec3<f32>(0.0, 0.0, z);
        let pl = world_to_camera(cam, mid - half);
        let pr = world_to_camera(cam, mid + half);
        if pl.z <= MIN_DEPTH_M || pr.z <= MIN_DEPTH_M {
            return out;
        }
        left[k] = to_pixel(cam, pl);
        right[k] = to_pixel(cam, pr);
    }
    let w = cam.extra.z;
    let h = cam.extra.w;
    var full_area = 0.0;
    var clipped_area = 0.0;
    for (var k = 0u; k < BANDS; k++) {
        let lo = min(min(left[k], right[k]), min(left[k + 1u], right[k + 1u]));
        let hi = max(max(left[k], right[k]), max(left[k + 1u], right[k + 1u]));
        full_area += max(hi.x - lo.x, 0.0) * max(hi.y - lo.y, 0.0);
        let c0 = max(lo, vec2<f32>(-0.5, -0.5));
        let c1 = min(hi, vec2<f32>(w - 0.5, h - 0.5));
        out.bands[k] = vec4<u32>(0u);
        if c1.x <= c0.x || c1.y <= c0.y {
            continue;
        }
        clipped_area += (c1.x - c0.x) * (c1.y - c0.y);
        out.bands[k] = vec4<u32>(
            to_index(c0.x),
            min(to_index(c1.x), cam.size.x),
            to_index(c0.y),
            min(to_index(c1.y), cam.size.y),
        );
    }
    // A box just in front of the camera projects past f32's range; the CPU (f64) finds
    // almost none of it inside the image.
    if !(full_area <= F32_MAX) || clipped_area <= 0.0 || clipped_area < MIN_IN_IMAGE_FRACTION * full_area {
        return out;
    }
    var first = true;
    for (var k = 0u; k < BANDS; k++) {
        let b = out.bands[k];
        if span_empty(b) {
            continue;
        }
        if first {
            out.span = b;
            first = false;
        } else {
            out.span = vec4<u32>(min(out.span.x, b.x), max(out.span.y, b.y), min(out.span.z, b.z), max(out.span.w, b.w));
        }
    }
    out.ok = !first;
    return out;
}

// `appearance::sample_positions`: the centres of `n` equal slices of a..b.
fn sample_position(a: u32, b: u32, i: u32, n: u32) -> u32 {
    return a + ((2u * i + 1u) * (b - a)) / (2u * n);
}

fn label_at(cam: Camera, u: u32, v: u32) -> u32 {
    let p = v * cam.size.x + u;
    return (labels[cam.size.z + p / 4u] >> (8u * (p % 4u))) & 0xffu;
}

// (bc, fill) of particle `p` in camera `c`; writes the region in debug mode.
fn view_score(c: u32, p: u32) -> vec2<f32> {
    let out_index = p * params.cameras + c;
    let particle = particles[p];
    let t = bitcast<u32>(particle.w);
    let target_ = targets[t];
    let view = views_in[t * params.cameras + c];
    if view.weight == 0.0 {
        return vec2<f32>(0.0, 0.0);
    }
    let cam = cameras[c];
    let s = silhouette(cam, target_.shape.xyz, particle.xyz);
    if params.debug != 0u {
        var r: RegionOut;
        if s.ok {
            r.span = s.span;
            r.bands = s.bands;
        }
        regions[out_index] = r;
    }
    if !s.ok {
        return vec2<f32>(0.0, 0.0);
    }
    // Packed u8 counts per bin (a bin holds at most 128 samples), and the foreground bins
    // in the order they were first met: the CPU sums in that order.
    var counts: array<u32, 25>;
    var touched: array<u32, 25>;
    var n_touched = 0u;
    var foreground = 0u;
    var counted = 0u;
    for (var r = 0u; r < SAMPLE_ROWS; r++) {
        let v = sample_position(s.span.z, s.span.w, r, SAMPLE_ROWS);
        // `appearance::band_columns`: the lowest band holding the row, else the span.
        var u0 = s.span.x;
        var u1 = s.span.y;
        for (var k = 0u; k < BANDS; k++) {
            let b = s.bands[k];
            if !span_empty(b) && b.z <= v && v < b.w {
                u0 = b.x;
                u1 = b.y;
                break;
            }
        }
        for (var col = 0u; col < SAMPLE_COLS; col++) {
            let u = sample_position(u0, u1, col, SAMPLE_COLS);
            var skip = false;
            for (var e = 0u; e < view.exclude_count; e++) {
                let x = excluded[view.exclude_first + e];
                if x.z <= v && v < x.w && x.x <= u && u < x.y {
                    skip = true;
                    break;
                }
            }
            if skip {
                continue;
            }
            counted += 1u;
            let label = label_at(cam, u, v);
            if label < HS_BINS {
                let word = label / 4u;
                let shift = 8u * (label % 4u);
                let seen = (counts[word] >> shift) & 0xffu;
                if seen == 0u {
                    touched[n_touched / 4u] |= label << (8u * (n_touched % 4u));
                    n_touched += 1u;
                }
                counts[word] += 1u << shift;
                foreground += 1u;
            }
        }
    }
    if foreground == 0u {
        return vec2<f32>(0.0, 0.0);
    }
    let model = (t * params.cameras + c) * HS_BINS;
    var sum = 0.0;
    for (var j = 0u; j < n_touched; j++) {
        let bin = (touched[j / 4u] >> (8u * (j % 4u))) & 0xffu;
        let count = (counts[bin / 4u] >> (8u * (bin % 4u))) & 0xffu;
        sum += sqrt_table[count] * models[model + bin];
    }
    return vec2<f32>(sum / sqrt_table[foreground], f32(foreground) / f32(counted));
}

@compute @workgroup_size(64)
fn views(@builtin(global_invocation_id) gid: vec3<u32>) {
    let total = params.particles * params.cameras;
    let i = gid.x;
    if i >= total {
        return;
    }
    // Camera-major: neighbouring invocations score neighbouring particles (mostly of one
    // target) in one camera, and read nearby labels.
    let c = i / params.particles;
    let p = i % params.particles;
    scores[p * params.cameras + c] = view_score(c, p);
}

// The weighted sums' mean and `appearance::likelihood`.
fn likelihood_of(t: u32, bc_sum: f32, fill_sum: f32) -> f32 {
    let inv = targets[t].shape.w;
    let bc = bc_sum * inv;
    let fill = fill_sum * inv;
    let d2 = max(1.0 - bc, 0.0);
    let emptiness = max(1.0 - fill, 0.0);
    return exp(-d2 / (2.0 * params.lambda) - emptiness / (2.0 * params.lambda_fill));
}

@compute @workgroup_size(64)
fn combine(@builtin(global_invocation_id) gid: vec3<u32>) {
    let p = gid.x;
    if p >= params.particles {
        return;
    }
    let t = bitcast<u32>(particles[p].w);
    var bc = 0.0;
    var fill = 0.0;
    for (var c = 0u; c < params.cameras; c++) {
        let weight = views_in[t * params.cameras + c].weight;
        if weight == 0.0 {
            continue;
        }
        let s = scores[p * params.cameras + c];
        bc += s.x * weight;
        fill += s.y * weight;
    }
    likelihoods[p] = likelihood_of(t, bc, fill);
}
