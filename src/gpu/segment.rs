//! The segmentation kernel (`shaders/segment.wgsl`): the GPU twin of
//! [`crate::segment::label_pixels`]. Per camera, a frame texture (reused every frame set),
//! the background model as one texture (mean in rgb, spread in alpha, uploaded once), the
//! relevant columns per row and the shadow-floor mask (uploaded once), and a label buffer
//! read back into a [`Segmentation`]. After [`SegmentKernel::confirm_shadows`] the
//! cross-view shadow confirmation runs in the same submission (the per-pixel links to the
//! other cameras uploaded when the kernel is built), so the labels read back are final.
//! The integral image stays on the CPU ([`crate::segment::integrate`]); for scoring the
//! labels stay on the GPU ([`super::labels`]).

use bytemuck::{Pod, Zeroable};
use image::RgbImage;

use super::timestamps::PassTimer;
use super::{GpuContext, GpuError, storage_entry, uniform_entry};
use crate::background::CameraBackground;
use crate::segment::{FloorViews, LABEL_SHADOW, Light, SegmentParams, Segmentation};

pub const SHADER: &str = include_str!("../../shaders/segment.wgsl");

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
    pub _pad: u32,
    /// The light's gains (`segment::Light`, units of 1/256) that scale the background.
    pub gain: [u32; 3],
    pub _pad2: u32,
}

/// Mirrors `ConfirmParams` in segment.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct ConfirmUniform {
    pub camera: u32,
    pub cameras: u32,
    pub _pad: [u32; 2],
}

/// The cross-view shadow confirmation on the GPU (`confirm_shadows` in segment.wgsl).
struct ConfirmStage {
    pipeline: wgpu::ComputePipeline,
    /// Every camera's first-pass labels, one after the other.
    raw: wgpu::Buffer,
    /// First word of each camera in `raw`.
    firsts: Vec<u32>,
    delivered: wgpu::Buffer,
    /// Per camera: group 1 (its uniform and links, the shared buffers).
    groups: Vec<wgpu::BindGroup>,
}

/// What one camera needs on the GPU.
pub struct CameraInput<'a> {
    pub background: &'a CameraBackground,
    /// Per pixel: shadow may be here (empty: everywhere).
    pub shadow_floor: &'a [bool],
    /// Per row: the columns to look at (empty: every column).
    pub rows: &'a [(u32, u32)],
}

struct CameraSlot {
    width: u32,
    height: u32,
    frame: wgpu::Texture,
    labels: wgpu::Buffer,
    readback: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    /// The frame as RGBA, reused.
    staging: Vec<u8>,
    /// Its `Params`, as last written.
    uniform: wgpu::Buffer,
    params: SegmentUniform,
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
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("segment.wgsl"),
            source: wgpu::ShaderSource::Wgsl(shader_source().into()),
        });
        let texture = |binding: u32| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Texture {
                sample_type: wgpu::TextureSampleType::Uint,
                view_dimension: wgpu::TextureViewDimension::D2,
                multisampled: false,
            },
            count: None,
        };
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("segment: frame, background, params, thresholds, rows, floor, labels"),
            entries: &[
                texture(0),
                texture(1),
                uniform_entry(2),
                storage_entry(3, true),
                storage_entry(4, true),
                storage_entry(5, true),
                storage_entry(6, false),
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("segment"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline =
            super::compute_pipeline(device, "segment", &pipeline_layout, &module, "label_pixels");
        // The CPU's threshold table itself.
        let thresholds2 = crate::segment::thresholds2(params);
        let mut slots = Vec::with_capacity(cameras.len());
        for (c, input) in cameras.iter().enumerate() {
            slots.push(Self::camera_slot(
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

    fn camera_slot(
        ctx: &GpuContext,
        layout: &wgpu::BindGroupLayout,
        c: usize,
        input: &CameraInput<'_>,
        params: &SegmentParams,
        thresholds2: &[u32; 256],
    ) -> Result<CameraSlot, GpuError> {
        use wgpu::util::DeviceExt;
        let device = &ctx.device;
        let bg = input.background;
        let (width, height) = (bg.width_px, bg.height_px);
        let n = width as usize * height as usize;
        if width == 0 || height == 0 || bg.mean.len() != n * 3 || bg.spread.len() != n {
            return Err(GpuError::Input {
                what: "background model",
                got: format!("camera {} ({width}x{height})", bg.camera),
                why: "mean and spread must cover every pixel",
            });
        }
        if !input.rows.is_empty() && input.rows.len() != height as usize {
            return Err(GpuError::Input {
                what: "relevant rows",
                got: format!("{} rows for camera {}", input.rows.len(), bg.camera),
                why: "one entry per image row",
            });
        }
        let size = wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        };
        let texture_desc = |label: &'static str| wgpu::TextureDescriptor {
            label: Some(label),
            size,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba8Uint,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        };
        let frame = device.create_texture(&texture_desc("segment: frame"));
        let background = device.create_texture(&texture_desc("segment: background"));
        let mut rgba = Vec::with_capacity(n * 4);
        for (m, s) in bg.mean.chunks_exact(3).zip(&bg.spread) {
            rgba.extend_from_slice(&[m[0], m[1], m[2], *s]);
        }
        write_rgba(ctx, &background, &rgba, width, height);
        let uniform = SegmentUniform {
            width,
            height,
            shadow_lo: params.shadow_brightness[0],
            shadow_hi: params.shadow_brightness[1],
            shadow_chroma: params.shadow_chroma,
            sigmas: params.sigmas,
            sigmas_floor: params.sigmas.max(1.0),
            _pad: 0,
            gain: Light::UNCHANGED.gain,
            _pad2: 0,
        };
        let rows: Vec<[u32; 2]> = if input.rows.is_empty() {
            vec![[0, width]; height as usize]
        } else {
            input
                .rows
                .iter()
                .map(|&(a, b)| [a.min(width), b.min(width)])
                .collect()
        };
        let mut floor = vec![0u32; n.div_ceil(32)];
        for p in 0..n {
            if input.shadow_floor.get(p).copied().unwrap_or(true) {
                floor[p / 32] |= 1 << (p % 32);
            }
        }
        let init = |label: &'static str, contents: &[u8], usage: wgpu::BufferUsages| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents,
                usage,
            })
        };
        let params_uniform = uniform;
        let uniform = init(
            "segment: params",
            bytemuck::bytes_of(&uniform),
            wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        );
        let thresholds = init(
            "segment: thresholds",
            bytemuck::cast_slice(thresholds2),
            wgpu::BufferUsages::STORAGE,
        );
        let rows = init(
            "segment: rows",
            bytemuck::cast_slice(&rows),
            wgpu::BufferUsages::STORAGE,
        );
        let floor = init(
            "segment: shadow floor",
            bytemuck::cast_slice(&floor),
            wgpu::BufferUsages::STORAGE,
        );
        let bytes = label_words(width, height) * 4;
        let labels = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("segment: labels"),
            size: bytes,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("segment: labels readback"),
            size: bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let frame_view = frame.create_view(&Default::default());
        let background_view = background.create_view(&Default::default());
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("segment"),
            layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::TextureView(&frame_view),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::TextureView(&background_view),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: uniform.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 3,
                    resource: thresholds.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 4,
                    resource: rows.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 5,
                    resource: floor.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 6,
                    resource: labels.as_entire_binding(),
                },
            ],
        });
        tracing::debug!("segment kernel: camera {c} {width}x{height}");
        Ok(CameraSlot {
            width,
            height,
            frame,
            labels,
            readback,
            bind_group,
            staging: Vec::with_capacity(n * 4),
            uniform,
            params: params_uniform,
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
        use wgpu::util::DeviceExt;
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
        let device = &ctx.device;
        let mut firsts = Vec::with_capacity(n);
        let mut words = 0u64;
        let limits = device.limits();
        let max_bytes = limits
            .max_storage_buffer_binding_size
            .min(limits.max_buffer_size);
        for (c, slot) in self.cameras.iter().enumerate() {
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
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("segment confirm"),
            bind_group_layouts: &[Some(&self.layout), Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = super::compute_pipeline(
            device,
            "segment confirm",
            &pipeline_layout,
            &self.module,
            "confirm_shadows",
        );
        let raw = super::create(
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
            groups.push(super::buffer_group(
                device,
                "segment confirm",
                &layout,
                &[&uniform, &raw, &firsts_buffer, &delivered, &links],
            ));
        }
        self.timer = PassTimer::new(ctx, &["segment", "segment/confirm"]);
        self.confirm = Some(ConfirmStage {
            pipeline,
            raw,
            firsts,
            delivered,
            groups,
        });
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
            return Err(GpuError::Input {
                what: "segmentations",
                got: format!("{} entries", out.len()),
                why: "one entry per camera the kernel was built for",
            });
        }
        self.submit(ctx, images)?;
        ctx.wait()?;
        self.collect(out)
    }

    /// From the next submission on, camera `c`'s background is scaled by `lights[c]`
    /// before the comparison, as [`crate::segment::label_pixels`] scales it (only the
    /// cameras whose light changed are written).
    /// A camera past the end of `lights` is taken as unchanged, as in
    /// [`FloorViews::confirm_shadows`].
    pub fn set_lights(&mut self, ctx: &GpuContext, lights: &[Light]) {
        for (c, slot) in self.cameras.iter_mut().enumerate() {
            let gain = lights.get(c).copied().unwrap_or_default().clamped().gain;
            if slot.params.gain != gain {
                slot.params.gain = gain;
                ctx.queue
                    .write_buffer(&slot.uniform, 0, bytemuck::bytes_of(&slot.params));
            }
        }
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
        // A submission that was never collected (its frame set was abandoned) gives its
        // mapped buffers back first: a mapped buffer cannot be copied into.
        let abandoned = std::mem::take(&mut self.pending);
        for (slot, &mapped) in self.cameras.iter().zip(&abandoned) {
            if mapped {
                slot.readback.unmap();
            }
        }
        if let (Some(timer), false) = (&self.timer, abandoned.is_empty()) {
            timer.abandon();
        }
        if images.len() != self.cameras.len() {
            return Err(GpuError::Input {
                what: "frame set",
                got: format!("{} images", images.len()),
                why: "one entry per camera the kernel was built for",
            });
        }
        let mut encoder = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("segment"),
            });
        for (c, (slot, image)) in self.cameras.iter_mut().zip(images).enumerate() {
            let Some(image) = image else { continue };
            if image.width() != slot.width || image.height() != slot.height {
                return Err(GpuError::Input {
                    what: "frame",
                    got: format!("camera {c}: {}x{}", image.width(), image.height()),
                    why: "not the size of the camera's background model",
                });
            }
            slot.staging.clear();
            for p in image.as_raw().chunks_exact(3) {
                slot.staging.extend_from_slice(&[p[0], p[1], p[2], 0]);
            }
            write_rgba(ctx, &slot.frame, &slot.staging, slot.width, slot.height);
        }
        // Every camera in one pass.
        {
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
        if let Some(stage) = &self.confirm {
            let delivered: Vec<u32> = images.iter().map(|i| i.is_some() as u32).collect();
            ctx.queue
                .write_buffer(&stage.delivered, 0, bytemuck::cast_slice(&delivered));
            for ((slot, image), &first) in self.cameras.iter().zip(images).zip(&stage.firsts) {
                if image.is_some() {
                    encoder.copy_buffer_to_buffer(
                        &slot.labels,
                        0,
                        &stage.raw,
                        first as u64 * 4,
                        None,
                    );
                }
            }
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("segment confirm"),
                timestamp_writes: self.timer.as_ref().map(|t| t.writes(1)),
            });
            pass.set_pipeline(&stage.pipeline);
            for ((slot, image), group) in self.cameras.iter().zip(images).zip(&stage.groups) {
                if image.is_none() {
                    continue;
                }
                pass.set_bind_group(0, &slot.bind_group, &[]);
                pass.set_bind_group(1, group, &[]);
                let invocations = label_words(slot.width, slot.height) as u32;
                pass.dispatch_workgroups(invocations.div_ceil(WORKGROUP), 1, 1);
            }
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

fn write_rgba(ctx: &GpuContext, texture: &wgpu::Texture, rgba: &[u8], width: u32, height: u32) {
    ctx.queue.write_texture(
        wgpu::TexelCopyTextureInfo {
            texture,
            mip_level: 0,
            origin: wgpu::Origin3d::ZERO,
            aspect: wgpu::TextureAspect::All,
        },
        rgba,
        wgpu::TexelCopyBufferLayout {
            offset: 0,
            bytes_per_row: Some(width * 4),
            rows_per_image: Some(height),
        },
        wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        },
    );
}
