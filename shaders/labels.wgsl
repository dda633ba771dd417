// Keeping the labels on the GPU: after the segmentation kernel's labels have been copied
// (GPU to GPU) into the scoring kernel's label buffer, the words that the CPU's cross-view
// shadow confirmation changed (`FloorViews::confirm_shadows`: shadow pixels that another
// camera sees as background become foreground) are written in, one invocation per word.
// Only those words cross the bus, not the 1.4 MB of labels of a 4-camera frame set.

// Mirrors `gpu::labels::PatchUniform`.
struct PatchParams {
    count: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> patch_params: PatchParams;
// (word index into `labels`, the word: 4 labels, little-endian).
@group(0) @binding(1) var<storage, read> patches: array<vec2<u32>>;
@group(0) @binding(2) var<storage, read_write> labels: array<u32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x >= patch_params.count {
        return;
    }
    let p = patches[gid.x];
    labels[p.x] = p.y;
}
