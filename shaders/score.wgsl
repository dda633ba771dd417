// The colour cue's particle scoring: the GPU twin of `cue::score::score_cpu`
// (`occlusion::region`, `colour::bhattacharyya`, `score::Means`), for every hypothesis of
// every target in every camera in one submission. Built after the prelude and
// project.wgsl (the hypothesis structs and the projection).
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
// Value ranges: labels 0..HS_BINS-1 are hue-saturation bins (foreground), the rest
// background, shadow or skipped.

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
// round(sqrt(k) * 16384) for k = 0..SAMPLES, the CPU's table.
@group(0) @binding(8) var<storage, read> sqrt_table: array<u32, SAMPLES + 1u>;
// Per particle and camera (index particle * cameras + camera): (sum, foreground,
// counted, 0), as `appearance::Score`.
@group(0) @binding(9) var<storage, read_write> scores: array<vec4<u32>>;
// Per particle: the packed means (`score::Means::pack`).
@group(0) @binding(10) var<storage, read_write> means: array<u32>;
@group(0) @binding(11) var<storage, read_write> regions: array<RegionOut>;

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
    var counts: array<u32, HS_BINS / 4u>;
    var touched: array<u32, HS_BINS / 4u>;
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
