// What the kernels of the cues beyond colour share (built after the prelude and
// project.wgsl, before the cue's own file): their bindings, the per-hypothesis loop and the
// weighted mean over the cameras, the GPU twins of `cue::hypotheses::cue_means`.
//
// A cue's kernel file defines `view_score(c, p, region, view) -> u32`, its score in
// [0, SCORE_SCALE] of particle `p`'s region in camera `c`, and its own feature passes.
//
// Feature images are at pyramid level 1 (half resolution), every camera's one after the
// other in one buffer: camera `c`'s pixel (u, v) is at `features[c].pixel_first + v *
// width + u`, its integral entry (u, v) at `(features[c].integral_first + v * (width + 1)
// + u) * channels`. Everything a score is made of is integer, or f64 holding integers
// exactly; with IEEE-rounded f64 division and square root (lavapipe) the scores are the
// CPU's to the bit.

// Mirrors `gpu::cues::FeatureCamera`.
struct FeatureCamera {
    // Level-1 size.
    width: u32,
    height: u32,
    pixel_first: u32,
    integral_first: u32,
    // Bit 0: the camera delivered this frame set; bit 1: and the previous one.
    flags: u32,
    // First word of the camera's level 0 in the full-resolution grey buffers (four pixels
    // per word), where the frame state keeps level 0 (the flow cue's).
    full_first: u32,
    _pad0: u32,
    _pad1: u32,
}

// One target in one camera (index target * cameras + camera): mirrors `gpu::cues::CueView`.
struct CueView {
    // The reference's weight_q10; 0: the cue does not judge this target here.
    weight: u32,
    // The reference's integers in `data`: first index, count.
    data_first: u32,
    data_count: u32,
    _pad: u32,
}

const FLAG_DELIVERED: u32 = 1u;
const FLAG_PREVIOUS: u32 = 2u;

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> cameras: array<Camera>;
@group(0) @binding(2) var<storage, read> targets: array<Target>;
@group(0) @binding(3) var<storage, read> particles: array<vec4<real>>;

@group(1) @binding(0) var<storage, read> features: array<FeatureCamera>;
// Level-1 grey levels of the current and the previous frame, one u32 per pixel.
@group(1) @binding(1) var<storage, read> grey: array<u32>;
@group(1) @binding(2) var<storage, read> grey_previous: array<u32>;
@group(1) @binding(3) var<storage, read_write> views_in: array<CueView>;
@group(1) @binding(4) var<storage, read> data: array<i32>;
// Per particle and camera (index particle * cameras + camera).
@group(1) @binding(5) var<storage, read_write> scores: array<u32>;
// Per particle: the weighted mean over the judging cameras, u32 max where none judges.
@group(1) @binding(6) var<storage, read_write> means: array<u32>;

fn view_of(t: u32, c: u32) -> CueView {
    return views_in[t * params.cameras + c];
}

// A full-resolution span at level 1, clipped to the image: (u0, u1, v0, v1), as
// `EdgeImage::box_sums` and `MotionImage::sum` take it.
fn level1_span(f: FeatureCamera, s: vec4<u32>) -> vec4<u32> {
    return vec4<u32>(
        min(s.x >> 1u, f.width),
        min((s.y + 1u) >> 1u, f.width),
        min(s.z >> 1u, f.height),
        min((s.w + 1u) >> 1u, f.height),
    );
}

// One invocation per (camera, particle), camera-major.
@compute @workgroup_size(64)
fn views(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= params.particles * params.cameras {
        return;
    }
    let c = i / params.particles;
    let p = i % params.particles;
    let particle = particles[p];
    let t = u32(particle.w);
    let view = view_of(t, c);
    var score = 0u;
    if view.weight != 0u {
        let s = silhouette(cameras[c], targets[t].shape.xyz, particle.xyz);
        // Out of view: 0, with the camera's weight (the CPU's rule).
        if s.ok {
            score = view_score(c, p, s, view);
        }
    }
    scores[p * params.cameras + c] = score;
}

// One invocation per particle: the cameras' weighted mean (at most 32 cameras of weight
// 1024 and score 65535: the sum fits a u32).
@compute @workgroup_size(64)
fn combine(@builtin(global_invocation_id) gid: vec3<u32>) {
    let p = gid.x;
    if p >= params.particles {
        return;
    }
    let t = u32(particles[p].w);
    var sum = 0u;
    var total = 0u;
    for (var c = 0u; c < params.cameras; c++) {
        let weight = view_of(t, c).weight;
        if weight == 0u {
            continue;
        }
        sum += weight * scores[p * params.cameras + c];
        total += weight;
    }
    if total == 0u {
        means[p] = 0xffffffffu;
    } else {
        means[p] = sum / total;
    }
}
