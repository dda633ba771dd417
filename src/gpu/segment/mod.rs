//! The segmentation kernel (`shaders/segment.wgsl`): the GPU twin of
//! [`crate::segment::label_pixels`]. Per camera, a frame texture (reused every frame set),
//! the background model as one texture (mean in rgb, spread in alpha, uploaded once), the
//! relevant columns per row and the shadow-floor mask (uploaded once), and a label buffer
//! read back into a [`Segmentation`]. After [`SegmentKernel::confirm_shadows`] the
//! cross-view shadow confirmation runs in the same submission (the per-pixel links to the
//! other cameras uploaded when the kernel is built), so the labels read back are final.
//! The integral image stays on the CPU ([`crate::segment::integrate`]); for scoring the
//! labels stay on the GPU ([`super::labels`]).

mod camera;
mod confirm;

use bytemuck::{Pod, Zeroable};
use image::RgbImage;

use super::timestamps::PassTimer;
use super::{GpuContext, GpuError, storage_entry, uniform_entry};
use crate::background::CameraBackground;
use crate::segment::{FloorViews, LABEL_SHADOW, Light, LocalLight, SegmentParams, Segmentation};
pub use camera::CameraInput;
use camera::CameraSlot;
use confirm::ConfirmStage;
pub use confirm::ConfirmUniform;

pub const SHADER: &str = include_str!("../../../shaders/segment.wgsl");

/// The kernel's source: the prelude, then segment.wgsl.
pub fn shader_source() -> String {
    super::prelude::source(SHADER, None, false)
}

/// Pixels per invocation (packed into one u32 label word) and invocations per workgroup.
const PIXELS_PER_INVOCATION: u32 = 4;
const WORKGROUP: u32 = 64;

/// Mirrors `Params` in segment.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct SegmentUniform {
    pub width: u32,
    pub height: u32,
    pub shadow_lo: f32,
    pub shadow_hi: f32,
    pub shadow_chroma: f32,
    pub sigmas: f32,
    pub sigmas_floor: f32,
    /// Tiles per row of the tile gains.
    pub tiles_x: u32,
    /// The light's gains (`segment::Light`, units of 1/256) that scale the background.
    pub gain: [u32; 3],
    /// 1: the tile gains (`segment::LocalLight`) in place of `gain`.
    pub local: u32,
}

/// The pipeline and every camera's resources, built once.
pub struct SegmentKernel {
    pipeline: wgpu::ComputePipeline,
    module: wgpu::ShaderModule,
    layout: wgpu::BindGroupLayout,
    /// Whether the labels the kernel returns are confirmed across views (a rig of one
    /// camera has nothing to confirm).
    confirms: bool,
    confirm: Option<ConfirmStage>,
    cameras: Vec<CameraSlot>,
    timer: Option<PassTimer>,
    /// Per camera, whether the last [`SegmentKernel::submit`] labelled it (its readback
    /// is mapped); empty once [`SegmentKernel::collect`] has read them.
    pending: Vec<bool>,
    /// Milliseconds of the last submission's pass, from the GPU's clock.
    pub last_gpu_ms: Vec<(&'static str, f64)>,
}

fn label_words(width: u32, height: u32) -> u64 {
    (width as u64 * height as u64).div_ceil(PIXELS_PER_INVOCATION as u64)
}

impl SegmentKernel {
    pub fn new(
        ctx: &GpuContext,
        cameras: &[CameraInput<'_>],
        params: &SegmentParams,
    ) -> Result<SegmentKernel, GpuError> {
        let device = &ctx.device;
        let module = crate::gpu::wgsl_module(device, "segment.wgsl", &shader_source());
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some(
                "segment: frame, background, params, thresholds, rows, floor, labels, tiles",
            ),
            entries: &[
                super::texture_entry(0),
                super::texture_entry(1),
                uniform_entry(2),
                storage_entry(3, true),
                storage_entry(4, true),
                storage_entry(5, true),
                storage_entry(6, false),
                storage_entry(7, true),
            ],
        });
        let pipeline_layout = crate::gpu::pipeline_layout(device, "segment", &[&layout]);
        let pipeline =
            super::compute_pipeline(device, "segment", &pipeline_layout, &module, "label_pixels");
        // The CPU's threshold table itself.
        let thresholds2 = crate::segment::thresholds2(params);
        let mut slots = Vec::with_capacity(cameras.len());
        for (c, input) in cameras.iter().enumerate() {
            slots.push(CameraSlot::new(
                ctx,
                &layout,
                c,
                input,
                params,
                &thresholds2,
            )?);
        }
        Ok(SegmentKernel {
            pipeline,
            module,
            layout,
            confirms: false,
            confirm: None,
            cameras: slots,
            timer: PassTimer::new(ctx, &["segment"]),
            pending: Vec::new(),
            last_gpu_ms: Vec::new(),
        })
    }

    /// From now on [`Self::label`] also runs the cross-view shadow confirmation
    /// ([`FloorViews::confirm_shadows`]) on the GPU, in the same submission: the labels it
    /// returns are final. `floor` must be the views of the rig the kernel was built for.
    pub fn confirm_shadows(
        &mut self,
        ctx: &GpuContext,
        floor: &FloorViews,
    ) -> Result<(), GpuError> {
        let n = self.cameras.len();
        if floor.cameras() != n {
            return Err(GpuError::Input {
                what: "floor views",
                got: format!("{} cameras", floor.cameras()),
                why: "one per camera the kernel was built for",
            });
        }
        self.confirms = true;
        if n < 2 {
            return Ok(());
        }
        let stage = ConfirmStage::new(ctx, &self.layout, &self.module, &self.cameras, floor)?;
        self.timer = PassTimer::new(ctx, &["segment", "segment/confirm"]);
        self.confirm = Some(stage);
        Ok(())
    }

    /// Whether [`Self::label`] returns labels confirmed across views.
    pub fn confirms_shadows(&self) -> bool {
        self.confirms
    }

    /// Cameras the kernel was built for.
    pub fn cameras(&self) -> usize {
        self.cameras.len()
    }

    /// Camera `c`'s image size.
    pub fn size(&self, c: usize) -> (u32, u32) {
        (self.cameras[c].width, self.cameras[c].height)
    }

    /// Camera `c`'s label buffer (4 labels per word), as the last submission wrote it.
    pub fn labels(&self, c: usize) -> &wgpu::Buffer {
        &self.cameras[c].labels
    }

    /// Camera `c`'s frame texture (RGBA8, the last frame it delivered): what the frame
    /// state on the GPU is computed from.
    pub fn frame(&self, c: usize) -> &wgpu::Texture {
        &self.cameras[c].frame
    }

    /// Labels every camera's frame in one submission: `images[c]` (None: camera missing
    /// from this frame set, its `out[c]` left as it is). Fills labels and the shadow
    /// pixel list, like [`crate::segment::label_pixels`], and after
    /// [`Self::confirm_shadows`] like `FloorViews::confirm_shadows` after it.
    pub fn label(
        &mut self,
        ctx: &GpuContext,
        images: &[Option<&RgbImage>],
        out: &mut [Segmentation],
    ) -> Result<(), GpuError> {
        if out.len() != self.cameras.len() {
            return Err(GpuError::not_per_camera(
                "segmentations",
                format!("{} entries", out.len()),
            ));
        }
        self.submit(ctx, images)?;
        ctx.wait()?;
        self.collect(out)
    }

    /// Rewrites camera `c`'s background model (kept up to date by the tracker); the next
    /// [`SegmentKernel::submit`] labels against it.
    pub fn write_background(
        &mut self,
        ctx: &GpuContext,
        c: usize,
        background: &CameraBackground,
    ) -> Result<(), GpuError> {
        let slot = self.cameras.get(c).ok_or(GpuError::Input {
            what: "camera",
            got: format!("camera {c}"),
            why: "not one of the kernel's cameras",
        })?;
        slot.write_background(ctx, c, background)
    }

    /// From the next submission on, camera `c`'s background is scaled by `lights[c]`
    /// before the comparison, or per tile by `locals[c]` where that is given, as
    /// [`crate::segment::label_pixels`] scales it (only what changed is written). A camera
    /// past the end of `lights` is taken as unchanged, as in
    /// [`FloorViews::confirm_shadows`]; one past the end of `locals` has no local light.
    pub fn set_lights(
        &mut self,
        ctx: &GpuContext,
        lights: &[Light],
        locals: &[Option<LocalLight>],
    ) -> Result<(), GpuError> {
        for (c, slot) in self.cameras.iter_mut().enumerate() {
            let gain = lights.get(c).copied().unwrap_or_default().clamped().gain;
            let local = locals.get(c).and_then(Option::as_ref);
            if let Some(local) = local {
                slot.write_tiles(ctx, c, local)?;
            }
            let (tiles_x, local) = local.map_or((slot.params.tiles_x, 0), |l| (l.tiles_x, 1));
            if (slot.params.gain, slot.params.local, slot.params.tiles_x) != (gain, local, tiles_x)
            {
                slot.params.gain = gain;
                slot.params.local = local;
                slot.params.tiles_x = tiles_x;
                ctx.queue
                    .write_buffer(&slot.uniform, 0, bytemuck::bytes_of(&slot.params));
            }
        }
        Ok(())
    }

    /// The first half of [`Self::label`]: uploads the frames, submits the segmentation
    /// (and the confirmation) and asks for the labels back, without waiting. Whatever
    /// waits for the queue next (the scoring submission) also completes this readback;
    /// [`Self::collect`] then reads it.
    pub fn submit(
        &mut self,
        ctx: &GpuContext,
        images: &[Option<&RgbImage>],
    ) -> Result<(), GpuError> {
        self.release_abandoned();
        if images.len() != self.cameras.len() {
            return Err(GpuError::not_per_camera(
                "frame set",
                format!("{} images", images.len()),
            ));
        }
        let mut encoder = crate::gpu::encoder(&ctx.device, "segment");
        for (c, (slot, image)) in self.cameras.iter_mut().zip(images).enumerate() {
            if let Some(image) = image {
                slot.upload(ctx, c, image)?;
            }
        }
        self.encode_labelling(&mut encoder, images);
        if let Some(stage) = &self.confirm {
            stage.encode(
                ctx,
                &mut encoder,
                &self.cameras,
                images,
                self.timer.as_ref(),
            );
        }
        for (slot, image) in self.cameras.iter().zip(images) {
            if image.is_some() {
                encoder.copy_buffer_to_buffer(&slot.labels, 0, &slot.readback, 0, None);
            }
        }
        if let Some(timer) = &self.timer {
            timer.resolve(&mut encoder);
        }
        ctx.queue.submit([encoder.finish()]);
        for (slot, image) in self.cameras.iter().zip(images) {
            if image.is_some() {
                slot.readback
                    .slice(..)
                    .map_async(wgpu::MapMode::Read, |_| {});
            }
        }
        if let Some(timer) = &self.timer {
            timer.map();
        }
        self.pending = images.iter().map(Option::is_some).collect();
        Ok(())
    }

    /// A submission that was never collected (its frame set was abandoned) gives its
    /// mapped buffers back first: a mapped buffer cannot be copied into.
    fn release_abandoned(&mut self) {
        let abandoned = std::mem::take(&mut self.pending);
        for (slot, &mapped) in self.cameras.iter().zip(&abandoned) {
            if mapped {
                slot.readback.unmap();
            }
        }
        if let (Some(timer), false) = (&self.timer, abandoned.is_empty()) {
            timer.abandon();
        }
    }

    /// Encodes the labelling of every camera that delivered `images`, in one pass.
    fn encode_labelling(&self, encoder: &mut wgpu::CommandEncoder, images: &[Option<&RgbImage>]) {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("segment"),
            timestamp_writes: self.timer.as_ref().map(|t| t.writes(0)),
        });
        pass.set_pipeline(&self.pipeline);
        for (slot, image) in self.cameras.iter().zip(images) {
            if image.is_none() {
                continue;
            }
            pass.set_bind_group(0, &slot.bind_group, &[]);
            let invocations = label_words(slot.width, slot.height) as u32;
            pass.dispatch_workgroups(invocations.div_ceil(WORKGROUP), 1, 1);
        }
    }

    /// The second half of [`Self::label`], after the queue has been waited for: every
    /// camera of the last [`Self::submit`] gets its labels and shadow pixel list (the
    /// others' `out[c]` are left as they are).
    pub fn collect(&mut self, out: &mut [Segmentation]) -> Result<(), GpuError> {
        if self.pending.is_empty() {
            return Err(GpuError::Input {
                what: "segmentation readback",
                got: "nothing submitted".into(),
                why: "collect follows a submit",
            });
        }
        let pending = std::mem::take(&mut self.pending);
        if let Some(timer) = &self.timer {
            self.last_gpu_ms = timer.read()?;
        }
        for ((slot, &delivered), seg) in self.cameras.iter().zip(&pending).zip(out.iter_mut()) {
            if !delivered {
                continue;
            }
            let n = slot.width as usize * slot.height as usize;
            {
                let view = slot
                    .readback
                    .slice(..)
                    .get_mapped_range()
                    .map_err(|e| GpuError::Readback(e.to_string()))?;
                seg.width_px = slot.width;
                seg.height_px = slot.height;
                seg.labels.clear();
                seg.labels.extend_from_slice(&view[..n]);
            }
            slot.readback.unmap();
            seg.shadow_px.clear();
            seg.shadow_px.extend(
                seg.labels
                    .iter()
                    .enumerate()
                    .filter(|(_, l)| **l == LABEL_SHADOW)
                    .map(|(p, _)| p as u32),
            );
        }
        Ok(())
    }
}
