// What every kernel that scores hypotheses shares: the hypothesis buffers' structs (laid out
// by src/gpu/score.rs, which owns the buffers; the cue kernels bind the same ones) and the
// projection of a person box standing at a particle into a camera, the GPU twin of
// `occlusion::region` (`Camera::world_to_camera`, `Camera::camera_to_pixel`,
// `PixelRect::pixel_ranges`).
//
// `real` is f64 where the device has it (the CPU projects in f64: then the regions agree
// to the pixel) and f32 otherwise; the constants come from the generated prelude
// (src/gpu/prelude.rs). Pixel coordinates: column u in [0, width), row v in [0, height),
// pixel centres at integers. Spans are (u0, u1, v0, v1), half-open.

const F32_MAX = 3.4028235e38;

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

