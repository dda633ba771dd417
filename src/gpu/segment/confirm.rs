//! The cross-view shadow confirmation on the GPU (`confirm_shadows` in segment.wgsl), the
//! twin of [`FloorViews::confirm_shadows`]: every camera's first-pass labels are copied
//! into one buffer, and each camera's pass reads the others' through its per-pixel floor
//! links (uploaded once, when the stage is built), so the labels read back are final.

use bytemuck::{Pod, Zeroable};
use image::RgbImage;

use super::super::timestamps::PassTimer;
use super::super::{GpuContext, GpuError, storage_entry, uniform_entry};
use super::{CameraSlot, WORKGROUP, label_words};
use crate::segment::FloorViews;

/// Mirrors `ConfirmParams` in segment.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct ConfirmUniform {
    pub camera: u32,
    pub cameras: u32,
    pub _pad: [u32; 2],
}

/// The confirmation pipeline and its buffers, built once for a rig of two or more cameras.
pub(super) struct ConfirmStage {
    pipeline: wgpu::ComputePipeline,
    /// Every camera's first-pass labels, one after the other.
    raw: wgpu::Buffer,
    /// First word of each camera in `raw`.
    firsts: Vec<u32>,
    delivered: wgpu::Buffer,
    /// Per camera: group 1 (its uniform and links, the shared buffers).
    groups: Vec<wgpu::BindGroup>,
}

impl ConfirmStage {
    /// The stage for `cameras` (their image sizes), whose labelling pass binds
    /// `segment_layout` as group 0 from `module`; `floor` holds the rig's links.
    pub(super) fn new(
        ctx: &GpuContext,
        segment_layout: &wgpu::BindGroupLayout,
        module: &wgpu::ShaderModule,
        cameras: &[CameraSlot],
        floor: &FloorViews,
    ) -> Result<ConfirmStage, GpuError> {
        use wgpu::util::DeviceExt;
        let device = &ctx.device;
        let n = cameras.len();
        let (firsts, words) = label_firsts(device, cameras, floor)?;
        let (layout, pipeline) = build_pipeline(device, segment_layout, module);
        let raw = super::super::create(
            device,
            "segment: first-pass labels",
            (words * 4).max(4),
            wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
        );
        let init = |label: &'static str, contents: &[u8], usage: wgpu::BufferUsages| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents,
                usage,
            })
        };
        let firsts_buffer = init(
            "segment: label firsts",
            bytemuck::cast_slice(&firsts),
            wgpu::BufferUsages::STORAGE,
        );
        let delivered = init(
            "segment: delivered",
            bytemuck::cast_slice(&vec![0u32; n]),
            wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
        );
        let mut groups = Vec::with_capacity(n);
        for c in 0..n {
            let uniform = init(
                "segment: confirm params",
                bytemuck::bytes_of(&ConfirmUniform {
                    camera: c as u32,
                    cameras: n as u32,
                    _pad: [0; 2],
                }),
                wgpu::BufferUsages::UNIFORM,
            );
            let links = init(
                "segment: floor links",
                bytemuck::cast_slice(floor.links(c)),
                wgpu::BufferUsages::STORAGE,
            );
            groups.push(super::super::buffer_group(
                device,
                "segment confirm",
                &layout,
                &[&uniform, &raw, &firsts_buffer, &delivered, &links],
            ));
        }
        Ok(ConfirmStage {
            pipeline,
            raw,
            firsts,
            delivered,
            groups,
        })
    }

    /// Encodes the confirmation of the cameras that delivered `images`: their first-pass
    /// labels into `raw`, then one pass over them that rewrites their label buffers.
    pub(super) fn encode(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        cameras: &[CameraSlot],
        images: &[Option<&RgbImage>],
        timer: Option<&PassTimer>,
    ) {
        let delivered: Vec<u32> = images.iter().map(|i| i.is_some() as u32).collect();
        ctx.queue
            .write_buffer(&self.delivered, 0, bytemuck::cast_slice(&delivered));
        for ((slot, image), &first) in cameras.iter().zip(images).zip(&self.firsts) {
            if image.is_some() {
                encoder.copy_buffer_to_buffer(&slot.labels, 0, &self.raw, first as u64 * 4, None);
            }
        }
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("segment confirm"),
            timestamp_writes: timer.map(|t| t.writes(1)),
        });
        pass.set_pipeline(&self.pipeline);
        for ((slot, image), group) in cameras.iter().zip(images).zip(&self.groups) {
            if image.is_none() {
                continue;
            }
            pass.set_bind_group(0, &slot.bind_group, &[]);
            pass.set_bind_group(1, group, &[]);
            let invocations = label_words(slot.width, slot.height) as u32;
            pass.dispatch_workgroups(invocations.div_ceil(WORKGROUP), 1, 1);
        }
    }
}

/// Checks every camera's floor links (one per pixel and other camera, within one storage
/// binding) and lays the cameras' labels out in `raw`: each one's first word, and the
/// words of all.
fn label_firsts(
    device: &wgpu::Device,
    cameras: &[CameraSlot],
    floor: &FloorViews,
) -> Result<(Vec<u32>, u64), GpuError> {
    let n = cameras.len();
    let mut firsts = Vec::with_capacity(n);
    let mut words = 0u64;
    let limits = device.limits();
    let max_bytes = limits
        .max_storage_buffer_binding_size
        .min(limits.max_buffer_size);
    for (c, slot) in cameras.iter().enumerate() {
        let pixels = slot.width as usize * slot.height as usize;
        if floor.links(c).len() != pixels * (n - 1) {
            return Err(GpuError::Input {
                what: "floor views",
                got: format!("camera {c}: {} links", floor.links(c).len()),
                why: "one per pixel and other camera",
            });
        }
        let bytes = pixels as u64 * (n as u64 - 1) * 4;
        if bytes > max_bytes {
            return Err(GpuError::Input {
                what: "rig",
                got: format!(
                    "camera {c}: {}x{} and {} other cameras ({bytes} bytes of floor links; \
                     the device binds at most {max_bytes})",
                    slot.width,
                    slot.height,
                    n - 1
                ),
                why: "a camera's shadow-confirmation links must fit one storage buffer",
            });
        }
        firsts.push(words as u32);
        words += label_words(slot.width, slot.height);
    }
    Ok((firsts, words))
}

/// Group 1's layout and the `confirm_shadows` pipeline, which binds the labelling pass's
/// `segment_layout` as group 0.
fn build_pipeline(
    device: &wgpu::Device,
    segment_layout: &wgpu::BindGroupLayout,
    module: &wgpu::ShaderModule,
) -> (wgpu::BindGroupLayout, wgpu::ComputePipeline) {
    let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("segment confirm: params, raw, firsts, delivered, links"),
        entries: &[
            uniform_entry(0),
            storage_entry(1, true),
            storage_entry(2, true),
            storage_entry(3, true),
            storage_entry(4, true),
        ],
    });
    let pipeline_layout =
        crate::gpu::pipeline_layout(device, "segment confirm", &[segment_layout, &layout]);
    let pipeline = super::super::compute_pipeline(
        device,
        "segment confirm",
        &pipeline_layout,
        module,
        "confirm_shadows",
    );
    (layout, pipeline)
}
