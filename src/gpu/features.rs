//! The shared frame state on the GPU (`shaders/features.wgsl`): per camera the level-1 grey
//! levels of the current and the previous frame, and level 0 where a cue reads it (flow),
//! computed from the segmentation kernel's frame texture (the frame set's one upload), the
//! GPU twin of [`crate::features`] at the levels the cues read. Two buffers per level hold
//! every camera's current and previous frame and swap roles each frame set
//! ([`FeatureKernel::parity`]); the per-camera table ([`FeatureCamera`]) says which
//! cameras delivered this frame set and the one before.

use bytemuck::{Pod, Zeroable};

use super::cues::{FLAG_DELIVERED, FLAG_PREVIOUS, FeatureCamera, WORKGROUP};
use super::segment::SegmentKernel;
use super::{GpuContext, GpuError, create, storage_entry, uniform_entry};

pub const SHADER: &str = include_str!("../../shaders/features.wgsl");

/// Largest level-1 image of a camera: one dispatch of 64-pixel workgroups covers it
/// (wgpu's default limit of 65535 workgroups per dimension), and the cue kernels' f64
/// sums stay exact below it.
pub const MAX_PIXELS: u64 = 65535 * 64;

/// Whether a camera's level 0 fits the full-resolution pass (one dispatch of 64-word
/// workgroups, four pixels per word).
pub fn full_resolution_fits(width_px: u32, height_px: u32) -> bool {
    (width_px as u64 * height_px as u64)
        .div_ceil(4)
        .div_ceil(WORKGROUP as u64)
        <= 65535
}

/// Mirrors `GreyParams` in features.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct GreyUniform {
    pub width: u32,
    pub height: u32,
    pub pixel_first: u32,
    pub full_first: u32,
    pub full_width: u32,
    pub full_height: u32,
    pub _pad: [u32; 2],
}

/// The kernel's source: the prelude, then features.wgsl.
pub fn shader_source() -> String {
    super::prelude::source(SHADER, None, false)
}

pub struct FeatureKernel {
    pipeline: wgpu::ComputePipeline,
    /// Level 0, where kept.
    full_pipeline: Option<wgpu::ComputePipeline>,
    full: [wgpu::Buffer; 2],
    /// Per camera: level-0 words.
    full_words: Vec<u32>,
    /// Per camera, per parity: the bind group writing into `grey[parity]`.
    bind_groups: Vec<[wgpu::BindGroup; 2]>,
    grey: [wgpu::Buffer; 2],
    layout: wgpu::Buffer,
    cameras: Vec<FeatureCamera>,
    /// Which grey buffer holds the current frame.
    parity: usize,
    pixels: u64,
    integral_entries: u64,
}

impl FeatureKernel {
    /// The frame state of `segment`'s cameras; with `full_resolution`, level 0 too.
    pub fn new(
        ctx: &GpuContext,
        segment: &SegmentKernel,
        full_resolution: bool,
    ) -> Result<FeatureKernel, GpuError> {
        let device = &ctx.device;
        let table = FrameTable::new(segment, full_resolution)?;
        let (bind_layout, pipeline, full_pipeline) = build_pipelines(device, full_resolution);
        let grey_usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC;
        let grey_bytes = (table.pixels * 4).max(4);
        let grey = [
            create(device, "features: grey a", grey_bytes, grey_usage),
            create(device, "features: grey b", grey_bytes, grey_usage),
        ];
        let full_bytes = (table.words * 4).max(4);
        let full = [
            create(device, "features: full grey a", full_bytes, grey_usage),
            create(device, "features: full grey b", full_bytes, grey_usage),
        ];
        let layout = create(
            device,
            "features: cameras",
            std::mem::size_of_val(&table.cameras[..]).max(32) as u64,
            wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
        );
        let bind_groups = bind_groups(device, segment, &bind_layout, &table.cameras, &grey, &full);
        Ok(FeatureKernel {
            pipeline,
            full_pipeline,
            full,
            full_words: table.full_words,
            bind_groups,
            grey,
            layout,
            cameras: table.cameras,
            parity: 0,
            pixels: table.pixels,
            integral_entries: table.integral,
        })
    }

    /// Starts a frame set: the previous frame's grey levels become `previous`, and every
    /// camera that delivered (`delivered[c]`) gets its current ones.
    pub fn encode(
        &mut self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        delivered: &[bool],
    ) -> Result<(), GpuError> {
        if delivered.len() != self.cameras.len() {
            return Err(GpuError::not_per_camera(
                "frame set",
                format!("{} cameras", delivered.len()),
            ));
        }
        self.parity ^= 1;
        for (f, &now) in self.cameras.iter_mut().zip(delivered) {
            let before = f.flags & FLAG_DELIVERED != 0;
            f.flags = if now { FLAG_DELIVERED } else { 0 }
                | if now && before { FLAG_PREVIOUS } else { 0 };
        }
        ctx.queue
            .write_buffer(&self.layout, 0, bytemuck::cast_slice(&self.cameras));
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("features"),
            timestamp_writes: None,
        });
        pass.set_pipeline(&self.pipeline);
        for (f, groups) in self.cameras.iter().zip(&self.bind_groups) {
            if f.flags & FLAG_DELIVERED == 0 {
                continue;
            }
            pass.set_bind_group(0, &groups[self.parity], &[]);
            pass.dispatch_workgroups((f.width * f.height).div_ceil(WORKGROUP), 1, 1);
        }
        if let Some(full) = &self.full_pipeline {
            pass.set_pipeline(full);
            for ((f, groups), &words) in self
                .cameras
                .iter()
                .zip(&self.bind_groups)
                .zip(&self.full_words)
            {
                if f.flags & FLAG_DELIVERED == 0 {
                    continue;
                }
                pass.set_bind_group(0, &groups[self.parity], &[]);
                pass.dispatch_workgroups(words.div_ceil(WORKGROUP), 1, 1);
            }
        }
        Ok(())
    }

    /// Whether level 0 is kept ([`Self::full_current`]).
    pub fn has_full_resolution(&self) -> bool {
        self.full_pipeline.is_some()
    }

    /// Level 0 of the current frame, four pixels per word, every camera's from its
    /// [`FeatureCamera::full_first`].
    pub fn full_current(&self) -> &wgpu::Buffer {
        self.full_of(self.parity)
    }

    /// The level-0 buffer that holds the current frame when [`Self::parity`] is `parity`.
    pub fn full_of(&self, parity: usize) -> &wgpu::Buffer {
        &self.full[parity]
    }

    pub fn parity(&self) -> usize {
        self.parity
    }

    pub fn current(&self) -> &wgpu::Buffer {
        &self.grey[self.parity]
    }

    pub fn previous(&self) -> &wgpu::Buffer {
        &self.grey[self.parity ^ 1]
    }

    /// The per-camera table as cue.wgsl reads it.
    pub fn layout_buffer(&self) -> &wgpu::Buffer {
        &self.layout
    }

    pub fn cameras(&self) -> &[FeatureCamera] {
        &self.cameras
    }

    /// Level-1 pixels of all cameras.
    pub fn pixels(&self) -> u64 {
        self.pixels
    }

    /// Integral-image entries of all cameras (per channel).
    pub fn integral_entries(&self) -> u64 {
        self.integral_entries
    }

    /// Workgroups along x of a per-pixel pass over the largest camera.
    pub fn pixel_groups(&self) -> u32 {
        self.cameras
            .iter()
            .map(|f| (f.width * f.height).div_ceil(WORKGROUP))
            .max()
            .unwrap_or(0)
    }
}

/// Where every camera's frame state lies in the shared buffers.
struct FrameTable {
    cameras: Vec<FeatureCamera>,
    /// Per camera: level-0 words (0 where level 0 is not kept).
    full_words: Vec<u32>,
    /// Level-1 pixels, integral-image entries and level-0 words of all cameras.
    pixels: u64,
    integral: u64,
    words: u64,
}

impl FrameTable {
    /// Lays `segment`'s cameras out one after the other, refusing a camera or a rig too
    /// large for one dispatch or for u32 indices.
    fn new(segment: &SegmentKernel, full_resolution: bool) -> Result<FrameTable, GpuError> {
        let mut cameras = Vec::new();
        let (mut pixels, mut integral, mut words) = (0u64, 0u64, 0u64);
        let mut full_words = Vec::new();
        for c in 0..segment.cameras() {
            let (w0, h0) = segment.size(c);
            let (w, h) = (w0 / 2, h0 / 2);
            let n0 = (w0 as u64 * h0 as u64).div_ceil(4);
            if full_resolution && !full_resolution_fits(w0, h0) {
                return Err(GpuError::Input {
                    what: "camera",
                    got: format!("camera {c}: {w0}x{h0}"),
                    why: "the full-resolution frame state takes images up to 16.7 megapixels",
                });
            }
            let n = w as u64 * h as u64;
            if n > MAX_PIXELS {
                return Err(GpuError::Input {
                    what: "camera",
                    got: format!("camera {c}: {}x{}", 2 * w, 2 * h),
                    why: "the cue kernels take images up to 16.7 megapixels (4 x 65535 x 64 pixels)",
                });
            }
            cameras.push(FeatureCamera {
                width: w,
                height: h,
                pixel_first: pixels as u32,
                integral_first: integral as u32,
                flags: 0,
                full_first: words as u32,
                _pad: [0; 2],
            });
            full_words.push(if full_resolution { n0 as u32 } else { 0 });
            if full_resolution {
                words += n0;
            }
            pixels += n;
            integral += (w as u64 + 1) * (h as u64 + 1);
        }
        if integral * crate::cue::edges::ORIENTATIONS as u64 >= u32::MAX as u64 / 4 {
            return Err(GpuError::Input {
                what: "rig",
                got: format!("{} cameras, {pixels} level-1 pixels", cameras.len()),
                why: "the cue kernels' feature buffers are indexed by u32",
            });
        }
        Ok(FrameTable {
            cameras,
            full_words,
            pixels,
            integral,
            words,
        })
    }
}

/// The bind group layout, the level-1 pipeline (`downsample`) and, with
/// `full_resolution`, the level-0 one (`from_rgb`).
fn build_pipelines(
    device: &wgpu::Device,
    full_resolution: bool,
) -> (
    wgpu::BindGroupLayout,
    wgpu::ComputePipeline,
    Option<wgpu::ComputePipeline>,
) {
    let module = crate::gpu::wgsl_module(device, "features.wgsl", &shader_source());
    let bind_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("features: frame, camera, grey"),
        entries: &[
            crate::gpu::texture_entry(0),
            uniform_entry(1),
            storage_entry(2, false),
            storage_entry(3, false),
        ],
    });
    let pipeline_layout = crate::gpu::pipeline_layout(device, "features", &[&bind_layout]);
    let pipeline_of = |entry: &'static str| {
        super::compute_pipeline(device, entry, &pipeline_layout, &module, entry)
    };
    let pipeline = pipeline_of("downsample");
    let full_pipeline = full_resolution.then(|| pipeline_of("from_rgb"));
    (bind_layout, pipeline, full_pipeline)
}

/// Per camera and parity, the bind group that reads its frame texture and writes into
/// `grey[parity]` and `full[parity]`, with the camera's uniform (uploaded once).
fn bind_groups(
    device: &wgpu::Device,
    segment: &SegmentKernel,
    bind_layout: &wgpu::BindGroupLayout,
    cameras: &[FeatureCamera],
    grey: &[wgpu::Buffer; 2],
    full: &[wgpu::Buffer; 2],
) -> Vec<[wgpu::BindGroup; 2]> {
    use wgpu::util::DeviceExt;
    let mut bind_groups = Vec::new();
    for (c, f) in cameras.iter().enumerate() {
        let (full_width, full_height) = segment.size(c);
        let uniform = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("features: camera"),
            contents: bytemuck::bytes_of(&GreyUniform {
                width: f.width,
                height: f.height,
                pixel_first: f.pixel_first,
                full_first: f.full_first,
                full_width,
                full_height,
                _pad: [0; 2],
            }),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let view = segment
            .frame(c)
            .create_view(&wgpu::TextureViewDescriptor::default());
        bind_groups.push([0, 1].map(|parity| {
            device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("features"),
                layout: bind_layout,
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: 0,
                        resource: wgpu::BindingResource::TextureView(&view),
                    },
                    wgpu::BindGroupEntry {
                        binding: 1,
                        resource: uniform.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 2,
                        resource: grey[parity].as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 3,
                        resource: full[parity].as_entire_binding(),
                    },
                ],
            })
        }));
    }
    bind_groups
}
