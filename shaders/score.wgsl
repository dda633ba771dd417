// Particle scoring: the GPU twin of the CPU filter's per-hypothesis loop
// (`track::score`: `occlusion::region`, `appearance::bhattacharyya`, `score::Means`), for
// every hypothesis of every target in every camera in one submission.
//
// `real` is f64 where the device has it (the CPU projects in f64: then the regions agree
// to the pixel) and f32 otherwise; src/gpu/score.rs prepends the alias.
//
// Two entry points, dispatched one after the other:
//   `views`:   one invocation per (camera, particle). Projects the person box standing at
//              the particle, samples its region on the fixed 8 x 16 grid, skipping points
//              inside the target's excluded spans, counts the hue-saturation bins in a
//              private packed-u8 histogram and writes the integer score: the fixed-point
//              sum of sqrt(count) * sqrt(model), the foreground and the counted samples.
//   `combine`: one invocation per particle. The cameras' 16-bit coefficient and fill,
//              their weighted means in fixed point, packed in one u32: the one value per
//              particle that is read back. All integer arithmetic, so it is the CPU's to
//              the bit; the likelihood's exp runs on the CPU.
//
// Value ranges: labels 0..99 are hue-saturation bins (foreground), 100..255 background,
// shadow or skipped. Pixel coordinates: column u in [0, width), row v in [0, height), pixel
// centres at integers.

const HS_BINS: u32 = 100u;
const BANDS: u32 = 4u;
const SAMPLE_COLS: u32 = 8u;
const SAMPLE_ROWS: u32 = 16u;
// occlusion::MIN_IN_IMAGE_FRACTION
const MIN_IN_IMAGE_FRACTION = 0.7;
// geometry::MIN_DEPTH_M
const MIN_DEPTH_M = 1e-3;
const F32_MAX = 3.4028235e38;
// appearance::FILL_SCALE
const FILL_SCALE: u32 = 65535u;

struct Params {
    // Particles in this submission (all targets).
    particles: u32,
    cameras: u32,
    // Nonzero: write every (camera, particle) region to `regions` (tests).
    debug: u32,
    _pad: u32,
}

// One camera: laid out by `camera_bytes` in src/gpu/score.rs.
struct Camera {
    // Rows of the world-to-camera rotation; w: the translation's component.
    rot0: vec4<real>,
    rot1: vec4<real>,
    rot2: vec4<real>,
    // xyz: the camera centre in world metres; w: the lens model's monotonic radius squared
    // (the type's largest value when unbounded).
    centre: vec4<real>,
    // fx, fy, cx, cy in pixels.
    intrinsics: vec4<real>,
    // k1, k2, p1, p2.
    distortion: vec4<real>,
    // k3, skew, width, height (pixels, as floats).
    extra: vec4<real>,
    // width, height, first label word of this camera, unused.
    size: vec4<u32>,
    _pad: vec4<u32>,
}

// One target: laid out by `target_bytes`.
struct Target {
    // size_x, size_y, height in metres, unused.
    shape: vec4<real>,
    // First particle, particle count, the scoring cameras' weights summed, unused.
    range: vec4<u32>,
}

// One target in one camera (index target * cameras + camera): mirrors `ViewUniform`.
struct View {
    // round(weight * 1024); 0: the camera does not score this target.
    weight: u32,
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
// Per view, HS_BINS square roots of the reference histogram, times 16384, rounded.
@group(0) @binding(4) var<storage, read> models: array<u32>;
// (u0, u1, v0, v1) spans.
@group(0) @binding(5) var<storage, read> excluded: array<vec4<u32>>;
// xyz: position in world metres; w: the target's index.
@group(0) @binding(6) var<storage, read> particles: array<vec4<real>>;
// Every camera's labels, 4 per word, cameras one after the other.
@group(0) @binding(7) var<storage, read> labels: array<u32>;
// round(sqrt(k) * 16384) for k = 0..128, the CPU's table.
@group(0) @binding(8) var<storage, read> sqrt_table: array<u32, 129>;
// Per particle and camera (index particle * cameras + camera): (sum, foreground,
// counted, 0), as `appearance::Score`.
@group(0) @binding(9) var<storage, read_write> scores: array<vec4<u32>>;
// Per particle: the packed means (`score::Means::pack`).
@group(0) @binding(10) var<storage, read_write> means: array<u32>;
@group(0) @binding(11) var<storage, read_write> regions: array<RegionOut>;

fn distort_raw(cam: Camera, p: vec2<real>) -> vec2<real> {
    let x = p.x;
    let y = p.y;
    let k1 = cam.distortion.x;
    let k2 = cam.distortion.y;
    let p1 = cam.distortion.z;
    let p2 = cam.distortion.w;
    let k3 = cam.extra.x;
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    return vec2<real>(
        x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
        y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
    );
}

// `Camera::camera_to_pixel`: beyond the polynomial's monotonic range the mapping continues
// linearly along the ray.
fn to_pixel(cam: Camera, p_cam: vec3<real>) -> vec2<real> {
    let xy = vec2<real>(p_cam.x / p_cam.z, p_cam.y / p_cam.z);
    let r2 = xy.x * xy.x + xy.y * xy.y;
    var d: vec2<real>;
    if r2 > cam.centre.w {
        let scale = sqrt(r2 / cam.centre.w);
        d = distort_raw(cam, xy / scale) * scale;
    } else {
        d = distort_raw(cam, xy);
    }
    let k = cam.intrinsics;
    return vec2<real>(k.x * d.x + cam.extra.y * d.y + k.z, k.y * d.y + k.w);
}

// `Camera::world_to_camera`: R p + t, each row summed in glam's order.
fn world_to_camera(cam: Camera, p: vec3<real>) -> vec3<real> {
    return vec3<real>(
        cam.rot0.x * p.x + cam.rot0.y * p.y + cam.rot0.z * p.z + cam.rot0.w,
        cam.rot1.x * p.x + cam.rot1.y * p.y + cam.rot1.z * p.z + cam.rot1.w,
        cam.rot2.x * p.x + cam.rot2.y * p.y + cam.rot2.z * p.z + cam.rot2.w,
    );
}

fn span_empty(s: vec4<u32>) -> bool {
    return s.y <= s.x || s.w <= s.z;
}

// `PixelRect::pixel_ranges`: the first pixel index whose centre is at or past `x`.
fn to_index(x: real) -> u32 {
    return u32(max(ceil(x), 0.0));
}

// `occlusion::region`: the box's silhouette in four bands; `ok` false where the camera
// does not see enough of it.
struct Silhouette {
    ok: bool,
    span: vec4<u32>,
    bands: array<vec4<u32>, 4>,
}

fn silhouette(cam: Camera, shape: vec3<real>, base: vec3<real>) -> Silhouette {
    var out: Silhouette;
    out.ok = false;
    let sight = (base - cam.centre.xyz).xy;
    let length2 = sight.x * sight.x + sight.y * sight.y;
    var across = vec2<real>(1.0, 0.0);
    if length2 > 1e-12 {
        // glam's normalize: times the reciprocal of the length.
        let d = sight * (1.0 / sqrt(length2));
        across = vec2<real>(-d.y, d.x);
    }
    let width_m = shape.x * abs(across.x) + shape.y * abs(across.y);
    let half = vec3<real>(across * (width_m / 2.0), 0.0);
    var left: array<vec2<real>, 5>;
    var right: array<vec2<real>, 5>;
    for (var k = 0u; k <= BANDS; k++) {
        let z = shape.z * real(k) / real(BANDS);
        let mid = base + vec3<real>(0.0, 0.0, z);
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
    var full_area = real(0.0);
    var clipped_area = real(0.0);
    for (var k = 0u; k < BANDS; k++) {
        let lo = min(min(left[k], right[k]), min(left[k + 1u], right[k + 1u]));
        let hi = max(max(left[k], right[k]), max(left[k + 1u], right[k + 1u]));
        full_area += max(hi.x - lo.x, 0.0) * max(hi.y - lo.y, 0.0);
        let c0 = max(lo, vec2<real>(-0.5, -0.5));
        let c1 = min(hi, vec2<real>(w - 0.5, h - 0.5));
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

// The integer score of particle `p` in camera `c` (`appearance::bhattacharyya`): (sum,
// foreground, counted, 0). Writes the region in debug mode.
fn view_score(c: u32, p: u32) -> vec4<u32> {
    let out_index = p * params.cameras + c;
    let particle = particles[p];
    let t = u32(particle.w);
    let target_ = targets[t];
    let view = views_in[t * params.cameras + c];
    if view.weight == 0u {
        return vec4<u32>(0u);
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
        return vec4<u32>(0u);
    }
    // Packed u8 counts per bin (a bin holds at most 128 samples), and the foreground bins
    // in the order they were first met (the CPU's order; integer sums do not depend on it).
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
    let model = (t * params.cameras + c) * HS_BINS;
    var sum = 0u;
    for (var j = 0u; j < n_touched; j++) {
        let bin = (touched[j / 4u] >> (8u * (j % 4u))) & 0xffu;
        let count = (counts[bin / 4u] >> (8u * (bin % 4u))) & 0xffu;
        sum += sqrt_table[count] * models[model + bin];
    }
    return vec4<u32>(sum, foreground, counted, 0u);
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

// `Score::bc_q16` and `Score::fill_q16`.
fn bc_q16(s: vec4<u32>) -> u32 {
    if s.y == 0u {
        return 0u;
    }
    // floor(4 * sum / t) without overflowing, as the CPU.
    let t = sqrt_table[s.y];
    return min(4u * (s.x / t) + 4u * (s.x % t) / t, 65535u);
}

fn fill_q16(s: vec4<u32>) -> u32 {
    if s.z == 0u {
        return 0u;
    }
    return s.y * FILL_SCALE / s.z;
}

// `score::Means::of` and `Means::pack`. With at most 32 cameras the sums fit in a u32.
@compute @workgroup_size(64)
fn combine(@builtin(global_invocation_id) gid: vec3<u32>) {
    let p = gid.x;
    if p >= params.particles {
        return;
    }
    let t = u32(particles[p].w);
    var bc = 0u;
    var fill = 0u;
    var total = 0u;
    for (var c = 0u; c < params.cameras; c++) {
        let weight = views_in[t * params.cameras + c].weight;
        if weight == 0u {
            continue;
        }
        let s = scores[p * params.cameras + c];
        bc += weight * bc_q16(s);
        fill += weight * fill_q16(s);
        total += weight;
    }
    if total == 0u {
        means[p] = 0u;
        return;
    }
    means[p] = (bc / total) | ((fill / total) << 16u);
}
