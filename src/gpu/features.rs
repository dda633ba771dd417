//! The shared frame state on the GPU (`shaders/features.wgsl`): per camera the level-1 grey
//! levels of the current and the previous frame, computed from the segmentation kernel's
//! frame texture (the frame set's one upload), the GPU twin of [`crate::features`] at the
//! level the cues read. Two grey buffers hold every camera's current and previous frame
//! and swap roles each frame set ([`FeatureKernel::parity`]); the per-camera table
//! ([`FeatureCamera`]) says which cameras delivered this frame set and the one before.

use bytemuck::{Pod, Zeroable};

use super::cues::{FLAG_DELIVERED, FLAG_PREVIOUS, FeatureCamera, WORKGROUP};
use super::segment::SegmentKernel;
use super::{GpuContext, GpuError, create, storage_entry, uniform_entry};

pub const SHADER: &str = include_str!("../../shaders/features.wgsl");

/// Largest level-1 image of a camera: one dispatch of 64-pixel workgroups covers it
/// (wgpu's default limit of 65535 workgroups per dimension), and the cue kernels' f64
/// sums stay exact below it.
pub const MAX_PIXELS: u64 = 65535 * 64;

/// Mirrors `GreyParams` in features.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct GreyUniform {
    pub width: u32,
    pub height: u32,
    pub pixel_first: u32,
    pub _pad: u32,
}

/// The kernel's source: the prelude, then features.wgsl.
pub fn shader_source() -> String {
    super::prelude::source(SHADER, None, false)
}

pub struct FeatureKernel {
    pipeline: wgpu::ComputePipeline,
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
    pub fn new(ctx: &GpuContext, segment: &SegmentKernel) -> Result<FeatureKernel, GpuError> {
        let device = &ctx.device;
        let mut cameras = Vec::new();
        let (mut pixels, mut integral) = (0u64, 0u64);
        for c in 0..segment.cameras() {
            let (w, h) = segment.size(c);
            let (w, h) = (w / 2, h / 2);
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
                _pad: [0; 3],
            });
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
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("features.wgsl"),
            source: wgpu::ShaderSource::Wgsl(shader_source().into()),
        });
        let bind_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("features: frame, camera, grey"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Uint,
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                },
                uniform_entry(1),
                storage_entry(2, false),
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("features"),
            bind_group_layouts: &[Some(&bind_layout)],
            immediate_size: 0,
        });
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("features"),
            layout: Some(&pipeline_layout),
            module: &module,
            entry_point: Some("main"),
            compilation_options: Default::default(),
            cache: None,
        });
        let grey_usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC;
        let grey = [
            create(device, "features: grey a", (pixels * 4).max(4), grey_usage),
            create(device, "features: grey b", (pixels * 4).max(4), grey_usage),
        ];
        let layout = create(
            device,
            "features: cameras",
            std::mem::size_of_val(&cameras[..]).max(32) as u64,
            wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
        );
        let mut bind_groups = Vec::new();
        for (c, f) in cameras.iter().enumerate() {
            use wgpu::util::DeviceExt;
            let uniform = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("features: camera"),
                contents: bytemuck::bytes_of(&GreyUniform {
                    width: f.width,
                    height: f.height,
                    pixel_first: f.pixel_first,
                    _pad: 0,
                }),
                usage: wgpu::BufferUsages::UNIFORM,
            });
            let view = segment
                .frame(c)
                .create_view(&wgpu::TextureViewDescriptor::default());
            bind_groups.push([0, 1].map(|parity| {
                device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some("features"),
                    layout: &bind_layout,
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
                    ],
                })
            }));
        }
        Ok(FeatureKernel {
            pipeline,
            bind_groups,
            grey,
            layout,
            cameras,
            parity: 0,
            pixels,
            integral_entries: integral,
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
            return Err(GpuError::Input {
                what: "frame set",
                got: format!("{} cameras", delivered.len()),
                why: "one entry per camera the kernel was built for",
            });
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
        Ok(())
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
