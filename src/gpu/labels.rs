//! Keeping the labels on the GPU between segmentation and scoring (`shaders/labels.wgsl`).
//! The segmentation kernel's labels come back to the CPU once (the detection scan, the
//! integral image and the cross-view shadow confirmation run there); for scoring they are
//! copied GPU to GPU into the scoring kernel's label buffer, and only the words the shadow
//! confirmation changed are uploaded and written in. [`Transfers`] counts what crosses the
//! bus.

use bytemuck::{Pod, Zeroable};

use super::score::ScoreKernel;
use super::segment::SegmentKernel;
use super::{GpuContext, GpuError, Growable, create, storage_entry, uniform_entry};
use crate::segment::Segmentation;

pub const SHADER: &str = include_str!("../../shaders/labels.wgsl");

const WORKGROUP: u32 = 64;

/// Mirrors `PatchParams` in labels.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct PatchUniform {
    pub count: u32,
    pub _pad: [u32; 3],
}

/// What crossed the bus between the CPU and the GPU, in buffer writes and readbacks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Transfers {
    /// Frames uploaded (one per delivering camera and frame set) and their bytes.
    pub frame_uploads: u64,
    pub frame_upload_bytes: u64,
    /// Label readbacks (one per delivering camera and frame set) and their bytes.
    pub label_downloads: u64,
    pub label_download_bytes: u64,
    /// Label bytes uploaded for scoring: only the words the shadow confirmation changed.
    pub label_upload_bytes: u64,
}

/// The kernel's source: the prelude, then labels.wgsl.
pub fn shader_source() -> String {
    super::prelude::source(SHADER, None, false)
}

pub struct LabelKernel {
    pipeline: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
    params: wgpu::Buffer,
    patches: Growable,
    /// Built for the one scoring kernel this kernel serves (its label buffer never
    /// changes), rebuilt when the patch buffer grows.
    bind_group: Option<wgpu::BindGroup>,
    staging: Vec<[u32; 2]>,
}

impl LabelKernel {
    pub fn new(ctx: &GpuContext) -> LabelKernel {
        let device = &ctx.device;
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("labels.wgsl"),
            source: wgpu::ShaderSource::Wgsl(shader_source().into()),
        });
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("labels: params, patches, labels"),
            entries: &[
                uniform_entry(0),
                storage_entry(1, true),
                storage_entry(2, false),
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("labels"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("labels"),
            layout: Some(&pipeline_layout),
            module: &module,
            entry_point: Some("main"),
            compilation_options: Default::default(),
            cache: None,
        });
        LabelKernel {
            pipeline,
            layout,
            params: create(
                device,
                "labels: params",
                std::mem::size_of::<PatchUniform>() as u64,
                wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            ),
            patches: Growable::new(
                device,
                "labels: patches",
                wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            ),
            bind_group: None,
            staging: Vec::new(),
        }
    }

    /// Gives the scoring kernel this frame set's labels: per delivering camera
    /// (`segs[c]` is `Some`) a GPU copy of the segmentation kernel's labels, then the words
    /// holding the pixels in `changed[c]` (the shadow confirmation's flips), taken from
    /// the CPU's final labels. Submitted without waiting. Returns the bytes uploaded.
    pub fn keep(
        &mut self,
        ctx: &GpuContext,
        segment: &SegmentKernel,
        score: &ScoreKernel,
        segs: &[Option<Segmentation>],
        changed: &[Vec<u32>],
    ) -> Result<u64, GpuError> {
        let slots = score.label_slots();
        if segs.len() != slots.len() || segment.cameras() != slots.len() {
            return Err(GpuError::Input {
                what: "segmentations",
                got: format!("{} cameras", segs.len()),
                why: "one entry per camera the kernels were built for",
            });
        }
        let device = &ctx.device;
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("labels"),
        });
        self.staging.clear();
        for (c, seg) in segs.iter().enumerate() {
            let Some(seg) = seg else { continue };
            let (first, w, h) = slots[c];
            let n = w as usize * h as usize;
            if seg.width_px != w || seg.height_px != h || seg.labels.len() != n {
                return Err(GpuError::Input {
                    what: "segmentation",
                    got: format!("camera {c}: {}x{}", seg.width_px, seg.height_px),
                    why: "not the camera's image size",
                });
            }
            let words = (n as u64).div_ceil(4);
            encoder.copy_buffer_to_buffer(
                segment.labels(c),
                0,
                score.labels_buffer(),
                first * 4,
                Some(words * 4),
            );
            let mut last = u64::MAX;
            let mut flips: Vec<u32> = changed.get(c).cloned().unwrap_or_default();
            flips.sort_unstable();
            for p in flips {
                let word = p as u64 / 4;
                if word == last || p as usize >= n {
                    continue;
                }
                last = word;
                let at = word as usize * 4;
                let mut bytes = [0u8; 4];
                let end = (at + 4).min(n);
                bytes[..end - at].copy_from_slice(&seg.labels[at..end]);
                self.staging
                    .push([(first + word) as u32, u32::from_le_bytes(bytes)]);
            }
        }
        let count = self.staging.len() as u32;
        let bytes = std::mem::size_of_val(&self.staging[..]) as u64;
        if count > 0 {
            let grown = self.patches.reserve(device, bytes);
            if grown || self.bind_group.is_none() {
                let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some("labels"),
                    layout: &self.layout,
                    entries: &[
                        wgpu::BindGroupEntry {
                            binding: 0,
                            resource: self.params.as_entire_binding(),
                        },
                        wgpu::BindGroupEntry {
                            binding: 1,
                            resource: self.patches.buffer.as_entire_binding(),
                        },
                        wgpu::BindGroupEntry {
                            binding: 2,
                            resource: score.labels_buffer().as_entire_binding(),
                        },
                    ],
                });
                self.bind_group = Some(group);
            }
            ctx.queue
                .write_buffer(&self.patches.buffer, 0, bytemuck::cast_slice(&self.staging));
            ctx.queue.write_buffer(
                &self.params,
                0,
                bytemuck::bytes_of(&PatchUniform {
                    count,
                    _pad: [0; 3],
                }),
            );
            let group = self
                .bind_group
                .as_ref()
                .ok_or(GpuError::Unbound { kernel: "labels" })?;
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("labels"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, group, &[]);
            pass.dispatch_workgroups(count.div_ceil(WORKGROUP), 1, 1);
        }
        ctx.queue.submit([encoder.finish()]);
        Ok(bytes)
    }
}
