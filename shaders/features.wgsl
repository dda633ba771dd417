// The shared frame state on the GPU: the GPU twin of `features::Pyramid::build` for the
// levels the cues read. `downsample` (`Grey::from_rgb` and `Grey::downsample` in one pass): level 1 (half resolution), one invocation per level-1
// pixel of one camera (one dispatch per camera, its own bind group): the BT.601 luma of
// each of the 2x2 full-resolution pixels it covers, `(77 R + 150 G + 29 B + 128) >> 8`,
// and their rounded mean, `(sum + 2) >> 2`. `from_rgb`: level 0 where a cue reads it (flow),
// one invocation per four pixels, packed four to a word. Integer arithmetic: the CPU's
// grey levels exactly.
//
// The frame is the segmentation kernel's texture of the camera (RGBA8, uploaded once per
// frame set); the grey levels go to this camera's part of the frame set's grey buffers.

// Mirrors `gpu::features::GreyUniform`.
struct GreyParams {
    // Level-1 size and this camera's first pixel in `grey`.
    width: u32,
    height: u32,
    pixel_first: u32,
    // This camera's first word in `grey_full`, and the level-0 size.
    full_first: u32,
    full_width: u32,
    full_height: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var frame: texture_2d<u32>;
@group(0) @binding(1) var<uniform> camera: GreyParams;
@group(0) @binding(2) var<storage, read_write> grey: array<u32>;
// Level 0, four pixels per word (little-endian), row-major.
@group(0) @binding(3) var<storage, read_write> grey_full: array<u32>;

fn luma(u: u32, v: u32) -> u32 {
    let c = textureLoad(frame, vec2<u32>(u, v), 0);
    return (77u * c.r + 150u * c.g + 29u * c.b + 128u) >> 8u;
}

@compute @workgroup_size(64)
fn downsample(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x >= camera.width * camera.height {
        return;
    }
    let u = 2u * (gid.x % camera.width);
    let v = 2u * (gid.x / camera.width);
    let sum = luma(u, v) + luma(u + 1u, v) + luma(u, v + 1u) + luma(u + 1u, v + 1u);
    grey[camera.pixel_first + gid.x] = (sum + 2u) >> 2u;
}

@compute @workgroup_size(64)
fn from_rgb(@builtin(global_invocation_id) gid: vec3<u32>) {
    let n = camera.full_width * camera.full_height;
    if 4u * gid.x >= n {
        return;
    }
    var word = 0u;
    for (var k = 0u; k < 4u; k++) {
        let p = 4u * gid.x + k;
        if p < n {
            word |= luma(p % camera.full_width, p / camera.full_width) << (8u * k);
        }
    }
    grey_full[camera.full_first + gid.x] = word;
}
