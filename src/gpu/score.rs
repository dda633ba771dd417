//! The particle-scoring kernel (`shaders/score.wgsl`): every hypothesis of every target in
//! every scoring camera in one submission, the GPU twin of the CPU filter's loop
//! ([`crate::occlusion::region`], [`crate::track::appearance::bhattacharyya`],
//! [`crate::track::appearance::likelihood`]). One float per particle comes back: the colour
//! likelihood; the CPU multiplies in the repulsion between targets and resamples.
//!
//! Exactness: the sampling, the integer histogram, the sum order and the square-root table
//! are the CPU's, so given the same region the coefficient and fill agree to the last bit
//! or two (the GPU may fuse a multiply-add). The projection runs in f32 where the CPU's is
//! f64: a region edge that falls within about 1e-4 px of a pixel centre can round the other
//! way, and that hypothesis then samples a grid one pixel off. The parity tests measure both
//! (regions read back in debug mode).
//!
//! Buffers grow (doubling) when a frame set brings more targets, particles or excluded
//! spans than any before, and are reused otherwise; the bind group is rebuilt only then.

use bytemuck::{Pod, Zeroable};

use super::timestamps::PassTimer;
use super::{GpuContext, GpuError};
use crate::geometry::Camera;
use crate::occlusion::{BANDS, Region, Span};
use crate::segment::{HS_BINS, Segmentation};
use crate::track::appearance;
pub use crate::track::score::{TargetJob, ViewJob};

pub const SHADER: &str = include_str!("../../shaders/score.wgsl");

const WORKGROUP: u32 = 64;
/// Storage buffers the kernel binds.
const STORAGE_BUFFERS: u32 = 11;

/// Mirrors `Params` in score.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct ScoreParams {
    pub particles: u32,
    pub cameras: u32,
    pub lambda: f32,
    pub lambda_fill: f32,
    pub debug: u32,
    pub _pad: [u32; 3],
}

/// Mirrors `Camera` in score.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct CameraUniform {
    pub rot: [[f32; 4]; 3],
    pub centre: [f32; 4],
    pub intrinsics: [f32; 4],
    pub distortion: [f32; 4],
    pub extra: [f32; 4],
    pub size: [u32; 4],
}

/// Mirrors `Target` in score.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct TargetUniform {
    pub shape: [f32; 4],
    pub range: [u32; 4],
}

/// Mirrors `View` in score.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct ViewUniform {
    pub weight: f32,
    pub _pad: u32,
    pub exclude_first: u32,
    pub exclude_count: u32,
}

/// Mirrors `RegionOut` in score.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct RegionUniform {
    pub span: [u32; 4],
    pub bands: [[u32; 4]; BANDS],
}

/// What a debug run reads back besides the likelihoods: per particle (all targets in
/// order) and camera, the region the GPU projected and its (bc, fill).
#[derive(Debug, Clone, Default)]
pub struct ScoreDebug {
    pub regions: Vec<Vec<Option<Region>>>,
    pub scores: Vec<Vec<appearance::Score>>,
}

/// A storage buffer that grows when asked for more than it holds.
struct Growable {
    label: &'static str,
    usage: wgpu::BufferUsages,
    buffer: wgpu::Buffer,
    capacity: u64,
}

impl Growable {
    fn new(device: &wgpu::Device, label: &'static str, usage: wgpu::BufferUsages) -> Growable {
        let capacity = 256;
        Growable {
            label,
            usage,
            buffer: create(device, label, capacity, usage),
            capacity,
        }
    }

    /// Makes room for `bytes`; true when the buffer was replaced.
    fn reserve(&mut self, device: &wgpu::Device, bytes: u64) -> bool {
        if bytes <= self.capacity {
            return false;
        }
        self.capacity = bytes.max(2 * self.capacity).next_multiple_of(256);
        self.buffer = create(device, self.label, self.capacity, self.usage);
        true
    }
}

fn create(
    device: &wgpu::Device,
    label: &str,
    size: u64,
    usage: wgpu::BufferUsages,
) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size,
        usage,
        mapped_at_creation: false,
    })
}

/// The pipelines, the per-camera constants and the growable per-frame buffers.
pub struct ScoreKernel {
    layout: wgpu::BindGroupLayout,
    views_pipeline: wgpu::ComputePipeline,
    combine_pipeline: wgpu::ComputePipeline,
    params: wgpu::Buffer,
    cameras: wgpu::Buffer,
    labels: wgpu::Buffer,
    sqrt_table: wgpu::Buffer,
    /// First label word and pixel count per camera.
    label_slots: Vec<(u64, u32, u32)>,
    targets: Growable,
    views: Growable,
    models: Growable,
    excluded: Growable,
    particles: Growable,
    scores: Growable,
    likelihoods: Growable,
    regions: Growable,
    readback: Growable,
    bind_group: Option<wgpu::BindGroup>,
    timer: Option<PassTimer>,
    /// Milliseconds per pass of the last submission, from the GPU's clock.
    pub last_gpu_ms: Vec<(&'static str, f64)>,
    // Per-frame staging, reused.
    target_data: Vec<TargetUniform>,
    view_data: Vec<ViewUniform>,
    model_data: Vec<f32>,
    excluded_data: Vec<[u32; 4]>,
    particle_data: Vec<[f32; 4]>,
}

impl ScoreKernel {
    pub fn new(ctx: &GpuContext, cameras: &[Camera]) -> Result<ScoreKernel, GpuError> {
        use wgpu::util::DeviceExt;
        let device = &ctx.device;
        if cameras.is_empty() {
            return Err(GpuError::Input {
                what: "rig",
                got: "no cameras".into(),
                why: "the scoring kernel needs at least one camera",
            });
        }
        let have = device.limits().max_storage_buffers_per_shader_stage;
        if have < STORAGE_BUFFERS {
            return Err(GpuError::Input {
                what: "device",
                got: format!("{have} storage buffers per shader stage"),
                why: "the scoring kernel binds 11",
            });
        }
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("score.wgsl"),
            source: wgpu::ShaderSource::Wgsl(SHADER.into()),
        });
        let storage = |binding: u32, read_only: bool| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        let mut entries = vec![wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        }];
        entries.extend((1..=8).map(|b| storage(b, true)));
        entries.extend((9..=11).map(|b| storage(b, false)));
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some(
                "score: params, cameras, targets, views, models, excluded, particles, labels, \
                 sqrt table, scores, likelihoods, regions",
            ),
            entries: &entries,
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("score"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = |entry: &'static str| {
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(&pipeline_layout),
                module: &module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        let views_pipeline = pipeline("views");
        let combine_pipeline = pipeline("combine");

        let mut label_slots = Vec::with_capacity(cameras.len());
        let mut words = 0u64;
        let camera_data: Vec<CameraUniform> = cameras
            .iter()
            .map(|c| {
                let (w, h) = (c.width_px(), c.height_px());
                label_slots.push((words, w, h));
                let first = words as u32;
                words += (w as u64 * h as u64).div_ceil(4);
                camera_uniform(c, first)
            })
            .collect();
        let init = |label: &'static str, contents: &[u8], usage: wgpu::BufferUsages| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents,
                usage,
            })
        };
        let cameras_buffer = init(
            "score: cameras",
            bytemuck::cast_slice(&camera_data),
            wgpu::BufferUsages::STORAGE,
        );
        let sqrt_table = init(
            "score: sqrt table",
            bytemuck::cast_slice(appearance::sqrt_table()),
            wgpu::BufferUsages::STORAGE,
        );
        let labels = create(
            device,
            "score: labels",
            (words * 4).max(4),
            wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
        );
        let params = create(
            device,
            "score: params",
            std::mem::size_of::<ScoreParams>() as u64,
            wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        );
        let input = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
        let output = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC;
        Ok(ScoreKernel {
            views_pipeline,
            combine_pipeline,
            params,
            cameras: cameras_buffer,
            labels,
            sqrt_table,
            label_slots,
            targets: Growable::new(device, "score: targets", input),
            views: Growable::new(device, "score: views", input),
            models: Growable::new(device, "score: models", input),
            excluded: Growable::new(device, "score: excluded", input),
            particles: Growable::new(device, "score: particles", input),
            scores: Growable::new(device, "score: scores", output),
            likelihoods: Growable::new(device, "score: likelihoods", output),
            regions: Growable::new(device, "score: regions", output),
            readback: Growable::new(
                device,
                "score: likelihoods readback",
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            ),
            layout,
            bind_group: None,
            timer: PassTimer::new(ctx, &["score/views", "score/combine"]),
            last_gpu_ms: Vec::new(),
            target_data: Vec::new(),
            view_data: Vec::new(),
            model_data: Vec::new(),
            excluded_data: Vec::new(),
            particle_data: Vec::new(),
        })
    }

    /// Uploads the labels the hypotheses are scored on (after the CPU's shadow
    /// confirmation). A missing camera keeps its previous labels; nothing scores on them.
    pub fn upload_labels(
        &self,
        ctx: &GpuContext,
        segs: &[Option<Segmentation>],
    ) -> Result<(), GpuError> {
        if segs.len() != self.label_slots.len() {
            return Err(GpuError::Input {
                what: "segmentations",
                got: format!("{} cameras", segs.len()),
                why: "one entry per camera the kernel was built for",
            });
        }
        for (c, (seg, &(first, w, h))) in segs.iter().zip(&self.label_slots).enumerate() {
            let Some(seg) = seg else { continue };
            let n = w as usize * h as usize;
            if seg.width_px != w || seg.height_px != h || seg.labels.len() != n {
                return Err(GpuError::Input {
                    what: "segmentation",
                    got: format!("camera {c}: {}x{}", seg.width_px, seg.height_px),
                    why: "not the camera's image size",
                });
            }
            // Four labels per little-endian word: the bytes as they are.
            let whole = n - n % 4;
            if whole > 0 {
                ctx.queue
                    .write_buffer(&self.labels, first * 4, &seg.labels[..whole]);
            }
            if whole < n {
                let mut tail = [0u8; 4];
                tail[..n - whole].copy_from_slice(&seg.labels[whole..]);
                ctx.queue
                    .write_buffer(&self.labels, first * 4 + whole as u64, &tail);
            }
        }
        Ok(())
    }

    /// Scores every job's particles: `out` gets one colour likelihood per particle, jobs
    /// one after the other, with `lambda` and `lambda_fill` as in
    /// [`appearance::likelihood`].
    pub fn score(
        &mut self,
        ctx: &GpuContext,
        jobs: &[TargetJob<'_>],
        lambda: f32,
        lambda_fill: f32,
        out: &mut Vec<f32>,
    ) -> Result<(), GpuError> {
        self.run(ctx, jobs, lambda, lambda_fill, out, None)
    }

    /// [`Self::score`], also reading back every region and per-camera score (tests).
    pub fn score_debug(
        &mut self,
        ctx: &GpuContext,
        jobs: &[TargetJob<'_>],
        lambda: f32,
        lambda_fill: f32,
        out: &mut Vec<f32>,
    ) -> Result<ScoreDebug, GpuError> {
        let mut debug = ScoreDebug::default();
        self.run(ctx, jobs, lambda, lambda_fill, out, Some(&mut debug))?;
        Ok(debug)
    }

    fn run(
        &mut self,
        ctx: &GpuContext,
        jobs: &[TargetJob<'_>],
        lambda: f32,
        lambda_fill: f32,
        out: &mut Vec<f32>,
        debug: Option<&mut ScoreDebug>,
    ) -> Result<(), GpuError> {
        let cameras = self.label_slots.len();
        self.stage(jobs)?;
        out.clear();
        let particles = self.particle_data.len();
        if particles == 0 {
            return Ok(());
        }
        let device = &ctx.device;
        let views_n = (particles * cameras) as u64;
        let max_groups = device.limits().max_compute_workgroups_per_dimension as u64;
        if views_n.div_ceil(WORKGROUP as u64) > max_groups {
            return Err(GpuError::Input {
                what: "particles",
                got: format!("{particles} particles in {cameras} cameras"),
                why: "more particle-camera pairs than one dispatch holds",
            });
        }
        let mut grown = self.bind_group.is_none();
        let sizes = [
            (
                &mut self.targets,
                std::mem::size_of_val(&self.target_data[..]),
            ),
            (&mut self.views, std::mem::size_of_val(&self.view_data[..])),
            (
                &mut self.models,
                std::mem::size_of_val(&self.model_data[..]),
            ),
            (
                &mut self.excluded,
                std::mem::size_of_val(&self.excluded_data[..]),
            ),
            (
                &mut self.particles,
                std::mem::size_of_val(&self.particle_data[..]),
            ),
        ];
        for (buffer, bytes) in sizes {
            grown |= buffer.reserve(device, bytes as u64);
        }
        grown |= self.scores.reserve(device, views_n * 8);
        grown |= self.likelihoods.reserve(device, particles as u64 * 4);
        if debug.is_some() {
            grown |= self.regions.reserve(
                device,
                views_n * std::mem::size_of::<RegionUniform>() as u64,
            );
        }
        self.readback.reserve(device, particles as u64 * 4);
        if grown {
            self.bind_group = Some(self.bind_group(device));
        }
        let queue = &ctx.queue;
        let write = |g: &Growable, bytes: &[u8]| {
            if !bytes.is_empty() {
                queue.write_buffer(&g.buffer, 0, bytes);
            }
        };
        write(&self.targets, bytemuck::cast_slice(&self.target_data));
        write(&self.views, bytemuck::cast_slice(&self.view_data));
        write(&self.models, bytemuck::cast_slice(&self.model_data));
        write(&self.excluded, bytemuck::cast_slice(&self.excluded_data));
        write(&self.particles, bytemuck::cast_slice(&self.particle_data));
        let params = ScoreParams {
            particles: particles as u32,
            cameras: cameras as u32,
            lambda,
            lambda_fill,
            debug: debug.is_some() as u32,
            _pad: [0; 3],
        };
        queue.write_buffer(&self.params, 0, bytemuck::bytes_of(&params));

        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("score"),
        });
        let bind_group = self
            .bind_group
            .as_ref()
            .ok_or_else(|| GpuError::Readback("score: bind group missing after staging".into()))?;
        let passes = [
            (&self.views_pipeline, views_n as u32, "score/views"),
            (&self.combine_pipeline, particles as u32, "score/combine"),
        ];
        for (i, (pipeline, invocations, label)) in passes.into_iter().enumerate() {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(label),
                timestamp_writes: self.timer.as_ref().map(|t| t.writes(i)),
            });
            pass.set_pipeline(pipeline);
            pass.set_bind_group(0, bind_group, &[]);
            pass.dispatch_workgroups(invocations.div_ceil(WORKGROUP), 1, 1);
        }
        let bytes = particles as u64 * 4;
        encoder.copy_buffer_to_buffer(
            &self.likelihoods.buffer,
            0,
            &self.readback.buffer,
            0,
            Some(bytes),
        );
        if let Some(timer) = &self.timer {
            timer.resolve(&mut encoder);
        }
        // Debug readbacks are made per call: tests only.
        let debug_buffers = debug.as_ref().map(|_| {
            let regions = create(
                device,
                "score: regions readback",
                views_n * std::mem::size_of::<RegionUniform>() as u64,
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            );
            let scores = create(
                device,
                "score: scores readback",
                views_n * 8,
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            );
            encoder.copy_buffer_to_buffer(
                &self.regions.buffer,
                0,
                &regions,
                0,
                Some(views_n * std::mem::size_of::<RegionUniform>() as u64),
            );
            encoder.copy_buffer_to_buffer(&self.scores.buffer, 0, &scores, 0, Some(views_n * 8));
            (regions, scores)
        });
        queue.submit([encoder.finish()]);
        let slice = self.readback.buffer.slice(..bytes);
        slice.map_async(wgpu::MapMode::Read, |_| {});
        if let Some(timer) = &self.timer {
            timer.map();
        }
        if let Some((r, s)) = &debug_buffers {
            r.slice(..).map_async(wgpu::MapMode::Read, |_| {});
            s.slice(..).map_async(wgpu::MapMode::Read, |_| {});
        }
        ctx.wait()?;
        {
            let view = slice
                .get_mapped_range()
                .map_err(|e| GpuError::Readback(e.to_string()))?;
            out.extend(
                view.chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            );
        }
        self.readback.buffer.unmap();
        if let Some(timer) = &self.timer {
            self.last_gpu_ms = timer.read()?;
        }
        if let (Some(debug), Some((r, s))) = (debug, debug_buffers) {
            let regions: Vec<RegionUniform> = read_pod(&r)?;
            let scores: Vec<[f32; 2]> = read_pod(&s)?;
            for p in 0..particles {
                let row = p * cameras..(p + 1) * cameras;
                debug
                    .regions
                    .push(regions[row.clone()].iter().map(to_region).collect());
                debug.scores.push(
                    scores[row]
                        .iter()
                        .map(|s| appearance::Score {
                            bc: s[0],
                            fill: s[1],
                        })
                        .collect(),
                );
            }
        }
        Ok(())
    }

    /// Lays the jobs out as the kernel reads them.
    fn stage(&mut self, jobs: &[TargetJob<'_>]) -> Result<(), GpuError> {
        let cameras = self.label_slots.len();
        self.target_data.clear();
        self.view_data.clear();
        self.model_data.clear();
        self.excluded_data.clear();
        self.particle_data.clear();
        for (t, job) in jobs.iter().enumerate() {
            if job.views.len() != cameras {
                return Err(GpuError::Input {
                    what: "target job",
                    got: format!("target {t}: {} cameras", job.views.len()),
                    why: "one entry per camera the kernel was built for",
                });
            }
            let first = self.particle_data.len() as u32;
            self.target_data.push(TargetUniform {
                shape: [
                    job.shape.size_x_m as f32,
                    job.shape.size_y_m as f32,
                    job.shape.height_m as f32,
                    job.inverse_weight(),
                ],
                range: [first, job.particles.len() as u32, 0, 0],
            });
            for view in &job.views {
                match view {
                    Some(v) if v.weight > 0.0 => {
                        self.view_data.push(ViewUniform {
                            weight: v.weight,
                            _pad: 0,
                            exclude_first: self.excluded_data.len() as u32,
                            exclude_count: v.exclude.len() as u32,
                        });
                        self.model_data.extend_from_slice(&v.model.sqrt_bins);
                        self.excluded_data
                            .extend(v.exclude.iter().map(|e| [e.u0, e.u1, e.v0, e.v1]));
                    }
                    _ => {
                        self.view_data.push(ViewUniform::zeroed());
                        self.model_data.extend_from_slice(&[0.0; HS_BINS]);
                    }
                }
            }
            let index = f32::from_bits(t as u32);
            self.particle_data.extend(
                job.particles
                    .iter()
                    .map(|p| [p.x as f32, p.y as f32, p.z as f32, index]),
            );
        }
        Ok(())
    }

    fn bind_group(&self, device: &wgpu::Device) -> wgpu::BindGroup {
        let buffers = [
            &self.params,
            &self.cameras,
            &self.targets.buffer,
            &self.views.buffer,
            &self.models.buffer,
            &self.excluded.buffer,
            &self.particles.buffer,
            &self.labels,
            &self.sqrt_table,
            &self.scores.buffer,
            &self.likelihoods.buffer,
            &self.regions.buffer,
        ];
        let entries: Vec<wgpu::BindGroupEntry> = buffers
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: i as u32,
                resource: b.as_entire_binding(),
            })
            .collect();
        device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("score"),
            layout: &self.layout,
            entries: &entries,
        })
    }
}

fn camera_uniform(c: &Camera, first_word: u32) -> CameraUniform {
    let r = c.rotation();
    let t = c.translation_m();
    let centre = c.centre_m();
    let k = c.intrinsics();
    let d = c.distortion();
    let mono = c.monotonic_radius2();
    let row = |i: usize| {
        [
            r.row(i).x as f32,
            r.row(i).y as f32,
            r.row(i).z as f32,
            t[i] as f32,
        ]
    };
    CameraUniform {
        rot: [row(0), row(1), row(2)],
        centre: [
            centre.x as f32,
            centre.y as f32,
            centre.z as f32,
            if mono.is_finite() {
                mono as f32
            } else {
                f32::MAX
            },
        ],
        intrinsics: [
            k.fx_px as f32,
            k.fy_px as f32,
            k.cx_px as f32,
            k.cy_px as f32,
        ],
        distortion: [d.k1 as f32, d.k2 as f32, d.p1 as f32, d.p2 as f32],
        extra: [
            d.k3 as f32,
            k.skew_px as f32,
            c.width_px() as f32,
            c.height_px() as f32,
        ],
        size: [c.width_px(), c.height_px(), first_word, 0],
    }
}

fn to_region(r: &RegionUniform) -> Option<Region> {
    let span = |s: [u32; 4]| Span {
        u0: s[0],
        u1: s[1],
        v0: s[2],
        v1: s[3],
    };
    let s = span(r.span);
    if s == Span::default() {
        return None;
    }
    Some(Region {
        span: s,
        bands: r.bands.map(span),
        depth_m: 0.0,
    })
}

fn read_pod<T: Pod>(buffer: &wgpu::Buffer) -> Result<Vec<T>, GpuError> {
    let out = {
        let view = buffer
            .slice(..)
            .get_mapped_range()
            .map_err(|e| GpuError::Readback(e.to_string()))?;
        bytemuck::pod_collect_to_vec(&view)
    };
    buffer.unmap();
    Ok(out)
}
