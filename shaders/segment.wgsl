// Foreground segmentation, shadow test and hue-saturation bins: the GPU twin of
// `segment::label_pixels` (src/segment/mod.rs), label for label.
//
// One invocation labels 4 consecutive pixels (row-major over the whole image) and writes
// them packed into one u32, so no two invocations touch the same word. Labels: 0..99 the
// pixel's hue-saturation bin (foreground), 252 skipped (no target region can reach it),
// 254 shadow, 255 background (the constants come from the generated prelude,
// src/gpu/prelude.rs).

struct Params {
    width: u32,
    height: u32,
    // Shadow test, as `segment::is_shadow`.
    shadow_lo: f32,
    shadow_hi: f32,
    shadow_chroma: f32,
    sigmas: f32,
    // max(sigmas, 1)
    sigmas_floor: f32,
    // Tiles per row of `tile_gains`.
    tiles_x: u32,
    // The light's gains in units of 1/256 (`segment::Light`): the background mean is
    // scaled by them before the comparison, min(255, (m * g + 128) / 256).
    gain_r: u32,
    gain_g: u32,
    gain_b: u32,
    // 1: the light is followed per tile (`segment::LocalLight`), `tile_gains` in place
    // of the gains above.
    local: u32,
}

@group(0) @binding(0) var frame: texture_2d<u32>;
// rgb: the background mean, a: its spread.
@group(0) @binding(1) var background: texture_2d<u32>;
@group(0) @binding(2) var<uniform> params: Params;
// Squared distance thresholds by spread, exactly the CPU's table.
@group(0) @binding(3) var<storage, read> thresholds2: array<u32, 256>;
// Per row: first and one-past-last column to look at.
@group(0) @binding(4) var<storage, read> rows: array<vec2<u32>>;
// One bit per pixel: shadow may be here (the floor near the tracking area).
@group(0) @binding(5) var<storage, read> shadow_floor: array<u32>;
@group(0) @binding(6) var<storage, read_write> labels: array<u32>;
// Per tile of TILE_PX pixels, row-major: the gains there (rgb), when `params.local` is 1.
@group(0) @binding(7) var<storage, read> tile_gains: array<vec4<u32>>;


fn hs_bin(c: vec3<u32>) -> u32 {
    let mx = max(c.r, max(c.g, c.b));
    let mn = min(c.r, min(c.g, c.b));
    let delta = mx - mn;
    if (delta == 0u) {
        return 0u;
    }
    var hue6: u32;
    if (mx == c.r) {
        if (c.g >= c.b) {
            hue6 = c.g - c.b;
        } else {
            hue6 = 6u * delta - (c.b - c.g);
        }
    } else if (mx == c.g) {
        hue6 = 2u * delta + c.b - c.r;
    } else {
        hue6 = 4u * delta + c.r - c.g;
    }
    let h_bin = min(HUE_BINS * hue6 / (6u * delta), HUE_BINS - 1u);
    let s_bin = min(SATURATION_BINS * delta / mx, SATURATION_BINS - 1u);
    return h_bin * SATURATION_BINS + s_bin;
}

// The light at pixel (x, y): its tile's with local light, else the camera's.
fn light_gain(x: u32, y: u32) -> vec3<u32> {
    if (params.local == 1u) {
        return tile_gains[(y / TILE_PX) * params.tiles_x + x / TILE_PX].rgb;
    }
    return vec3<u32>(params.gain_r, params.gain_g, params.gain_b);
}

// The background mean in this frame's light, as `Light::tables`.
fn lit(m: vec3<u32>, gain: vec3<u32>) -> vec3<u32> {
    return min((m * gain + vec3<u32>(128u)) / 256u, vec3<u32>(255u));
}

// The pixel in the background's light: each channel divided by its gain, as
// `Light::unlit` (a gain of 256 gives the pixel back).
fn unlit(c: vec3<u32>, light: vec3<u32>) -> vec3<u32> {
    let gain = max(light, vec3<u32>(1u));
    return min((c * 256u + gain / 2u) / gain, vec3<u32>(255u));
}

fn is_shadow(c: vec3<u32>, m: vec3<u32>, noise: f32) -> bool {
    let i = vec3<f32>(c);
    let mf = vec3<f32>(m);
    let mm = mf.x * mf.x + mf.y * mf.y + mf.z * mf.z;
    if (mm <= 0.0) {
        return false;
    }
    let im = i.x * mf.x + i.y * mf.y + i.z * mf.z;
    let alpha = im / mm;
    if (!(alpha >= params.shadow_lo && alpha <= params.shadow_hi)) {
        return false;
    }
    let residual2 = max(i.x * i.x + i.y * i.y + i.z * i.z - alpha * im, 0.0);
    let allowed = params.shadow_chroma * alpha * sqrt(mm) + noise / params.sigmas_floor;
    return residual2 <= allowed * allowed;
}

fn label(p: u32) -> u32 {
    let y = p / params.width;
    let x = p - y * params.width;
    let span = rows[y];
    if (x < span.x || x >= span.y) {
        return LABEL_SKIPPED;
    }
    let c = textureLoad(frame, vec2<u32>(x, y), 0).rgb;
    let raw = textureLoad(background, vec2<u32>(x, y), 0);
    let gain = light_gain(x, y);
    let bg = vec4<u32>(lit(raw.rgb, gain), raw.a);
    let d = vec3<i32>(c) - vec3<i32>(bg.rgb);
    let distance2 = u32(d.x * d.x + d.y * d.y + d.z * d.z);
    if (distance2 <= thresholds2[bg.a]) {
        return LABEL_BACKGROUND;
    }
    let noise = params.sigmas * f32(bg.a);
    if (is_shadow(c, bg.rgb, noise)) {
        let floor = (shadow_floor[p / 32u] >> (p % 32u)) & 1u;
        if (floor == 1u) {
            return LABEL_SHADOW;
        }
    }
    return hs_bin(unlit(c, gain));
}

@compute @workgroup_size(64)
fn label_pixels(@builtin(global_invocation_id) id: vec3<u32>) {
    let n = params.width * params.height;
    let first = id.x * 4u;
    if (first >= n) {
        return;
    }
    var word = 0u;
    for (var k = 0u; k < 4u; k = k + 1u) {
        var l = LABEL_BACKGROUND;
        if (first + k < n) {
            l = label(first + k);
        }
        word = word | (l << (8u * k));
    }
    labels[id.x] = word;
}

// The cross-view shadow confirmation, the GPU twin of `FloorViews::confirm_shadows`: after
// `label_pixels` has labelled every camera and the labels of all of them have been copied into
// `raw` (one after the other), one invocation per word of this camera turns each shadow
// label whose floor point another camera of this frame set sees as background into the
// pixel's hue-saturation bin. Only shadow labels change and a background label never
// does, so every camera reads the others' first-pass labels.

// Mirrors `gpu::segment::ConfirmUniform`.
struct ConfirmParams {
    // This camera and the rig's camera count.
    camera: u32,
    cameras: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(1) @binding(0) var<uniform> confirm_params: ConfirmParams;
// Every camera's first-pass labels, 4 per word, camera `o` from word `firsts[o]`.
@group(1) @binding(1) var<storage, read> raw: array<u32>;
@group(1) @binding(2) var<storage, read> firsts: array<u32>;
// Per camera: nonzero where it delivered a frame in this frame set.
@group(1) @binding(3) var<storage, read> delivered: array<u32>;
// Per pixel of this camera and other camera (`FloorViews` links): the pixel showing the
// same floor point there, NO_PIXEL where none does.
@group(1) @binding(4) var<storage, read> links: array<u32>;

fn seen_lit_elsewhere(p: u32) -> bool {
    let c = confirm_params.camera;
    let others = confirm_params.cameras - 1u;
    for (var k = 0u; k < others; k = k + 1u) {
        let o = select(k + 1u, k, k < c);
        let link = links[p * others + k];
        if (link == NO_PIXEL || delivered[o] == 0u) {
            continue;
        }
        let l = (raw[firsts[o] + link / 4u] >> (8u * (link % 4u))) & 0xffu;
        if (l == LABEL_BACKGROUND) {
            return true;
        }
    }
    return false;
}

@compute @workgroup_size(64)
fn confirm_shadows(@builtin(global_invocation_id) id: vec3<u32>) {
    let n = params.width * params.height;
    let first = id.x * 4u;
    if (first >= n) {
        return;
    }
    var word = labels[id.x];
    for (var k = 0u; k < 4u; k = k + 1u) {
        let p = first + k;
        if (p >= n || ((word >> (8u * k)) & 0xffu) != LABEL_SHADOW) {
            continue;
        }
        if (seen_lit_elsewhere(p)) {
            let at = vec2<u32>(p % params.width, p / params.width);
            let c = textureLoad(frame, at, 0);
            let bin = hs_bin(unlit(c.rgb, light_gain(at.x, at.y)));
            word = (word & ~(0xffu << (8u * k))) | (bin << (8u * k));
        }
    }
    labels[id.x] = word;
}
