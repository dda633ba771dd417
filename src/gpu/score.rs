//! The particle-scoring kernel (`shaders/score.wgsl`): every hypothesis of every target in
//! every scoring camera in one submission, the GPU twin of [`crate::cue::score`]. One
//! u32 per particle comes back: its weighted mean coefficient and fill as 16-bit fractions
//! ([`crate::cue::score::Means`]); the CPU turns it into the likelihood and multiplies in
//! the repulsion between targets, for either backend alike.
//!
//! Exactness: sampling, counting, the fixed-point sums and the means are integer
//! arithmetic, the same as the CPU's. The projection is floating point: in f64 where the
//! device has `SHADER_F64` (the CPU's own precision and order of operations: regions then
//! agree unless an edge falls within ~1e-13 px of a pixel centre), else in f32 (an edge
//! within ~1e-4 px of a pixel centre can round the other way, about one region in a
//! thousand, by one pixel). The parity tests read the regions back in debug mode.
//!
//! Buffers grow (doubling) when a frame set brings more targets, particles or excluded
//! spans than any before, and are reused otherwise; the bind group is rebuilt only then.

use bytemuck::{Pod, Zeroable};

use super::cues::{GpuCue, Hypotheses};
use super::features::FeatureKernel;
pub use super::prelude::Precision;
use super::timestamps::PassTimer;
use super::{GpuContext, GpuError, Growable, create, read_pod, storage_entry, uniform_entry};
pub use crate::cue::score::{TargetJob, ViewJob};
use crate::cue::{colour, score};
use crate::geometry::Camera;
use crate::occlusion::{BANDS, Region, Span};
use crate::segment::{HS_BINS, Segmentation};

pub const SHADER: &str = include_str!("../../shaders/score.wgsl");

const WORKGROUP: u32 = 64;
/// The integer means fit a u32 with up to this many cameras (1024 * 65535 per camera).
pub const MAX_CAMERAS: usize = 32;
/// Storage buffers the kernel binds.
const STORAGE_BUFFERS: u32 = 11;

/// Mirrors `Params` in score.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct ScoreParams {
    pub particles: u32,
    pub cameras: u32,
    pub debug: u32,
    pub _pad: u32,
}

/// The kernel's source for a precision: `real` aliased to f32 or f64, after the prelude
/// and project.wgsl.
pub fn shader_source(precision: Precision) -> String {
    super::prelude::source(SHADER, Some(precision), true)
}

/// Bytes of one `Camera` in score.wgsl: 7 `vec4<real>` then 2 `vec4<u32>`, rounded up to
/// the struct's alignment (that of `vec4<real>`).
pub fn camera_bytes(precision: Precision) -> usize {
    let v = 4 * precision.bytes();
    (7 * v + 32).next_multiple_of(v)
}

/// Bytes of one `Target` in score.wgsl: a `vec4<real>` and a `vec4<u32>`, aligned.
pub fn target_bytes(precision: Precision) -> usize {
    let v = 4 * precision.bytes();
    (v + 16).next_multiple_of(v)
}

/// Mirrors `View` in score.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct ViewUniform {
    pub weight: u32,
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

/// What a debug run reads back besides the means: per particle (all targets in order) and
/// camera, the region the GPU projected and its integer score.
#[derive(Debug, Clone, Default)]
pub struct ScoreDebug {
    pub regions: Vec<Vec<Option<Region>>>,
    pub scores: Vec<Vec<colour::Score>>,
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
    means: Growable,
    regions: Growable,
    readback: Growable,
    bind_group: Option<wgpu::BindGroup>,
    /// Bumped whenever a hypothesis buffer is replaced (the cue kernels bind them too).
    generation: u64,
    timer: Option<PassTimer>,
    precision: Precision,
    /// Milliseconds per pass of the last submission, from the GPU's clock.
    pub last_gpu_ms: Vec<(&'static str, f64)>,
    // Per-frame staging, reused.
    target_data: Vec<u8>,
    view_data: Vec<ViewUniform>,
    model_data: Vec<u32>,
    excluded_data: Vec<[u32; 4]>,
    particle_data: Vec<u8>,
    particle_count: usize,
}

impl ScoreKernel {
    /// The kernel for `cameras`, projecting in f64 where the device has it.
    pub fn new(ctx: &GpuContext, cameras: &[Camera]) -> Result<ScoreKernel, GpuError> {
        let precision = if ctx.features.contains(wgpu::Features::SHADER_F64) {
            Precision::F64
        } else {
            Precision::F32
        };
        Self::with_precision(ctx, cameras, precision)
    }

    /// The kernel with a chosen projection precision (f64 needs `SHADER_F64`).
    pub fn with_precision(
        ctx: &GpuContext,
        cameras: &[Camera],
        precision: Precision,
    ) -> Result<ScoreKernel, GpuError> {
        use wgpu::util::DeviceExt;
        if precision == Precision::F64 && !ctx.features.contains(wgpu::Features::SHADER_F64) {
            return Err(GpuError::Input {
                what: "device",
                got: ctx.adapter.to_string(),
                why: "f64 projection needs SHADER_F64",
            });
        }
        let device = &ctx.device;
        if cameras.is_empty() || cameras.len() > MAX_CAMERAS {
            return Err(GpuError::Input {
                what: "rig",
                got: format!("{} cameras", cameras.len()),
                why: "the scoring kernel takes 1 to 32 cameras",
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
            source: wgpu::ShaderSource::Wgsl(shader_source(precision).into()),
        });
        let mut entries = vec![uniform_entry(0)];
        entries.extend((1..=8).map(|b| storage_entry(b, true)));
        entries.extend((9..=11).map(|b| storage_entry(b, false)));
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some(
                "score: params, cameras, targets, views, models, excluded, particles, labels, \
                 sqrt table, scores, means, regions",
            ),
            entries: &entries,
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("score"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = |entry: &'static str| {
            super::compute_pipeline(device, entry, &pipeline_layout, &module, entry)
        };
        let views_pipeline = pipeline("views");
        let combine_pipeline = pipeline("combine");

        let mut label_slots = Vec::with_capacity(cameras.len());
        let mut words = 0u64;
        let mut camera_data = Vec::new();
        for c in cameras {
            let (w, h) = (c.width_px(), c.height_px());
            label_slots.push((words, w, h));
            camera_record(&mut camera_data, c, words as u32, precision);
            words += (w as u64 * h as u64).div_ceil(4);
        }
        let init = |label: &'static str, contents: &[u8], usage: wgpu::BufferUsages| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents,
                usage,
            })
        };
        let cameras_buffer = init("score: cameras", &camera_data, wgpu::BufferUsages::STORAGE);
        let sqrt_table = init(
            "score: sqrt table",
            bytemuck::cast_slice(colour::sqrt_q14()),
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
            means: Growable::new(device, "score: means", output),
            regions: Growable::new(device, "score: regions", output),
            readback: Growable::new(
                device,
                "score: means readback",
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            ),
            layout,
            bind_group: None,
            generation: 0,
            timer: PassTimer::new(ctx, &["score/views", "score/combine"]),
            precision,
            last_gpu_ms: Vec::new(),
            target_data: Vec::new(),
            view_data: Vec::new(),
            model_data: Vec::new(),
            excluded_data: Vec::new(),
            particle_data: Vec::new(),
            particle_count: 0,
        })
    }

    /// The projection's precision on this device.
    pub fn precision(&self) -> Precision {
        self.precision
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

    /// Scores every job's particles: `out` gets one packed
    /// [`crate::cue::score::Means`] per particle, jobs one after the other.
    pub fn score(
        &mut self,
        ctx: &GpuContext,
        jobs: &[TargetJob<'_>],
        out: &mut Vec<u32>,
    ) -> Result<(), GpuError> {
        self.run(ctx, jobs, out, None, &mut [], None)
    }

    /// [`Self::score`], and in the same submission the cue kernels' scoring passes on the
    /// same hypotheses (each cue staged with its references beforehand); one wait reads
    /// every result back, each cue's into its `scoring().out`.
    pub fn score_with_cues(
        &mut self,
        ctx: &GpuContext,
        jobs: &[TargetJob<'_>],
        out: &mut Vec<u32>,
        cues: &mut [&mut dyn GpuCue],
        features: &FeatureKernel,
    ) -> Result<(), GpuError> {
        self.run(ctx, jobs, out, None, cues, Some(features))
    }

    /// First label word, width and height per camera in [`Self::labels_buffer`].
    pub fn label_slots(&self) -> &[(u64, u32, u32)] {
        &self.label_slots
    }

    /// The labels the hypotheses are scored on, every camera's one after the other.
    pub fn labels_buffer(&self) -> &wgpu::Buffer {
        &self.labels
    }

    /// The hypothesis buffers as the cue kernels bind them.
    pub fn hypotheses(&self) -> Hypotheses<'_> {
        Hypotheses {
            params: &self.params,
            cameras: &self.cameras,
            targets: &self.targets.buffer,
            particles: &self.particles.buffer,
            labels: &self.labels,
            generation: self.generation,
            particle_count: self.particle_count as u32,
            camera_count: self.label_slots.len() as u32,
        }
    }

    /// [`Self::score`], also reading back every region and per-camera score (tests).
    pub fn score_debug(
        &mut self,
        ctx: &GpuContext,
        jobs: &[TargetJob<'_>],
        out: &mut Vec<u32>,
    ) -> Result<ScoreDebug, GpuError> {
        let mut debug = ScoreDebug::default();
        self.run(ctx, jobs, out, Some(&mut debug), &mut [], None)?;
        Ok(debug)
    }

    fn run(
        &mut self,
        ctx: &GpuContext,
        jobs: &[TargetJob<'_>],
        out: &mut Vec<u32>,
        debug: Option<&mut ScoreDebug>,
        cues: &mut [&mut dyn GpuCue],
        features: Option<&FeatureKernel>,
    ) -> Result<(), GpuError> {
        let cameras = self.label_slots.len();
        self.stage(jobs)?;
        out.clear();
        let particles = self.particle_count;
        if particles == 0 {
            for cue in cues.iter_mut() {
                cue.scoring().out.clear();
            }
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
        grown |= self.scores.reserve(device, views_n * 16);
        grown |= self.means.reserve(device, particles as u64 * 4);
        if debug.is_some() {
            grown |= self.regions.reserve(
                device,
                views_n * std::mem::size_of::<RegionUniform>() as u64,
            );
        }
        self.readback.reserve(device, particles as u64 * 4);
        if grown {
            self.bind_group = Some(self.bind_group(device));
            self.generation += 1;
        }
        let queue = &ctx.queue;
        let write = |g: &Growable, bytes: &[u8]| {
            if !bytes.is_empty() {
                queue.write_buffer(&g.buffer, 0, bytes);
            }
        };
        write(&self.targets, &self.target_data);
        write(&self.views, bytemuck::cast_slice(&self.view_data));
        write(&self.models, bytemuck::cast_slice(&self.model_data));
        write(&self.excluded, bytemuck::cast_slice(&self.excluded_data));
        write(&self.particles, &self.particle_data);
        let params = ScoreParams {
            particles: particles as u32,
            cameras: cameras as u32,
            debug: debug.is_some() as u32,
            _pad: 0,
        };
        queue.write_buffer(&self.params, 0, bytemuck::bytes_of(&params));

        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("score"),
        });
        let bind_group = self
            .bind_group
            .as_ref()
            .ok_or(GpuError::Unbound { kernel: "score" })?;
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
        encoder.copy_buffer_to_buffer(&self.means.buffer, 0, &self.readback.buffer, 0, Some(bytes));
        if let Some(features) = features {
            let hypotheses = self.hypotheses();
            for cue in cues.iter_mut() {
                cue.encode_scoring(ctx, &mut encoder, &hypotheses, features)?;
            }
        }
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
                views_n * 16,
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            );
            encoder.copy_buffer_to_buffer(
                &self.regions.buffer,
                0,
                &regions,
                0,
                Some(views_n * std::mem::size_of::<RegionUniform>() as u64),
            );
            encoder.copy_buffer_to_buffer(&self.scores.buffer, 0, &scores, 0, Some(views_n * 16));
            (regions, scores)
        });
        queue.submit([encoder.finish()]);
        let slice = self.readback.buffer.slice(..bytes);
        slice.map_async(wgpu::MapMode::Read, |_| {});
        if let Some(timer) = &self.timer {
            timer.map();
        }
        for cue in cues.iter_mut() {
            cue.scoring().map();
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
                    .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            );
        }
        self.readback.buffer.unmap();
        for cue in cues.iter_mut() {
            cue.scoring().read()?;
        }
        if let Some(timer) = &self.timer {
            self.last_gpu_ms = timer.read()?;
        }
        if let (Some(debug), Some((r, s))) = (debug, debug_buffers) {
            let regions: Vec<RegionUniform> = read_pod(&r)?;
            let scores: Vec<[u32; 4]> = read_pod(&s)?;
            for p in 0..particles {
                let row = p * cameras..(p + 1) * cameras;
                debug
                    .regions
                    .push(regions[row.clone()].iter().map(to_region).collect());
                debug.scores.push(
                    scores[row]
                        .iter()
                        .map(|s| colour::Score {
                            sum_q28: s[0],
                            foreground: s[1],
                            counted: s[2],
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
        let precision = self.precision;
        self.target_data.clear();
        self.view_data.clear();
        self.model_data.clear();
        self.excluded_data.clear();
        self.particle_data.clear();
        self.particle_count = 0;
        for (t, job) in jobs.iter().enumerate() {
            if job.views.len() != cameras {
                return Err(GpuError::Input {
                    what: "target job",
                    got: format!("target {t}: {} cameras", job.views.len()),
                    why: "one entry per camera the kernel was built for",
                });
            }
            let start = self.target_data.len();
            for x in [
                job.shape.size_x_m,
                job.shape.size_y_m,
                job.shape.height_m,
                0.0,
            ] {
                precision.push(&mut self.target_data, x);
            }
            let weights: u32 = job
                .views
                .iter()
                .flatten()
                .map(|v| score::weight_q10(v.weight))
                .sum();
            for x in [
                self.particle_count as u32,
                job.particles.len() as u32,
                weights,
                0,
            ] {
                self.target_data.extend_from_slice(&x.to_le_bytes());
            }
            self.target_data.resize(start + target_bytes(precision), 0);
            for view in &job.views {
                match view {
                    Some(v) => {
                        self.view_data.push(ViewUniform {
                            weight: score::weight_q10(v.weight),
                            _pad: 0,
                            exclude_first: self.excluded_data.len() as u32,
                            exclude_count: v.exclude.len() as u32,
                        });
                        self.model_data.extend_from_slice(&v.model.sqrt_bins_q14);
                        self.excluded_data
                            .extend(v.exclude.iter().map(|e| [e.u0, e.u1, e.v0, e.v1]));
                    }
                    None => {
                        self.view_data.push(ViewUniform::zeroed());
                        self.model_data.extend_from_slice(&[0; HS_BINS]);
                    }
                }
            }
            for p in job.particles {
                for x in [p.x, p.y, p.z, t as f64] {
                    precision.push(&mut self.particle_data, x);
                }
            }
            self.particle_count += job.particles.len();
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
            &self.means.buffer,
            &self.regions.buffer,
        ];
        super::buffer_group(device, "score", &self.layout, &buffers)
    }
}

/// Appends one camera as score.wgsl's `Camera` lays it out ([`camera_bytes`]).
fn camera_record(out: &mut Vec<u8>, c: &Camera, first_word: u32, precision: Precision) {
    let start = out.len();
    let r = c.rotation();
    let t = c.translation_m();
    let centre = c.centre_m();
    let k = c.intrinsics();
    let d = c.distortion();
    let mono = c.monotonic_radius2();
    let reals = [
        [r.row(0).x, r.row(0).y, r.row(0).z, t.x],
        [r.row(1).x, r.row(1).y, r.row(1).z, t.y],
        [r.row(2).x, r.row(2).y, r.row(2).z, t.z],
        [
            centre.x,
            centre.y,
            centre.z,
            if mono.is_finite() {
                mono.min(precision.max())
            } else {
                precision.max()
            },
        ],
        [k.fx_px, k.fy_px, k.cx_px, k.cy_px],
        [d.k1, d.k2, d.p1, d.p2],
        [d.k3, k.skew_px, c.width_px() as f64, c.height_px() as f64],
    ];
    for x in reals.iter().flatten() {
        precision.push(out, *x);
    }
    for x in [c.width_px(), c.height_px(), first_word, 0, 0, 0, 0, 0] {
        out.extend_from_slice(&x.to_le_bytes());
    }
    out.resize(start + camera_bytes(precision), 0);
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
