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

mod debug;
mod layout;

use super::cues::{GpuCue, Hypotheses, Submission};
use super::features::FeatureKernel;
pub use super::prelude::Precision;
use super::timestamps::PassTimer;
use super::{GpuContext, GpuError, Growable, create, storage_entry, uniform_entry};
use crate::cue::colour;
pub use crate::cue::score::{TargetJob, ViewJob};
use crate::geometry::Camera;
use crate::segment::Segmentation;
use debug::DebugReadback;
pub use debug::ScoreDebug;
pub use layout::{RegionUniform, ScoreParams, ViewUniform, camera_bytes, target_bytes};
use layout::{Staging, camera_record};

pub const SHADER: &str = include_str!("../../../shaders/score.wgsl");

const WORKGROUP: u32 = 64;
/// The integer means fit a u32 with up to this many cameras (1024 * 65535 per camera).
pub const MAX_CAMERAS: usize = 32;
/// Storage buffers the kernel binds.
const STORAGE_BUFFERS: u32 = 11;

/// The kernel's source for a precision: `real` aliased to f32 or f64, after the prelude
/// and project.wgsl.
pub fn shader_source(precision: Precision) -> String {
    super::prelude::source(SHADER, Some(precision), true)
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
    staged: Staging,
}

/// The buffers that never change after construction.
struct ConstantBuffers {
    params: wgpu::Buffer,
    cameras: wgpu::Buffer,
    labels: wgpu::Buffer,
    sqrt_table: wgpu::Buffer,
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
        check_device(ctx, cameras, precision)?;
        let device = &ctx.device;
        let (layout, views_pipeline, combine_pipeline) = build_pipelines(device, precision);
        let (label_slots, camera_data, words) = camera_table(cameras, precision);
        let constants = constant_buffers(device, &camera_data, words);
        let input = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
        let output = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC;
        Ok(ScoreKernel {
            views_pipeline,
            combine_pipeline,
            params: constants.params,
            cameras: constants.cameras,
            labels: constants.labels,
            sqrt_table: constants.sqrt_table,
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
            staged: Staging::default(),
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
            return Err(GpuError::not_per_camera(
                "segmentations",
                format!("{} cameras", segs.len()),
            ));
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
            particle_count: self.staged.particle_count as u32,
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

    /// One scoring submission: stages the jobs, grows and writes the buffers, encodes the
    /// passes (and the cues' scoring passes when `features` is given), waits once and
    /// reads every result back.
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
        self.staged.stage(jobs, cameras, self.precision)?;
        out.clear();
        let particles = self.staged.particle_count;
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
        self.reserve(device, views_n, debug.is_some());
        self.write_inputs(&ctx.queue, debug.is_some());
        let mut encoder = crate::gpu::encoder(device, "score");
        self.encode_passes(&mut encoder, views_n)?;
        if let Some(features) = features {
            let hypotheses = self.hypotheses();
            let at = Submission {
                ctx,
                hypotheses: &hypotheses,
                features,
            };
            for cue in cues.iter_mut() {
                cue.encode_scoring(&at, &mut encoder)?;
            }
        }
        if let Some(timer) = &self.timer {
            timer.resolve(&mut encoder);
        }
        let debug_readback = debug.as_ref().map(|_| {
            DebugReadback::encode(
                device,
                &mut encoder,
                &self.regions.buffer,
                &self.scores.buffer,
                views_n,
            )
        });
        ctx.queue.submit([encoder.finish()]);
        self.map_results(cues, debug_readback.as_ref());
        ctx.wait()?;
        self.read_results(out, cues)?;
        if let (Some(debug), Some(readback)) = (debug, debug_readback) {
            readback.read(debug, particles, cameras)?;
        }
        Ok(())
    }

    /// Grows the per-frame buffers to this frame set's staging (and the outputs to its
    /// `views_n` particle-camera pairs); a replaced buffer rebuilds the bind group and
    /// bumps the generation the cue kernels watch.
    fn reserve(&mut self, device: &wgpu::Device, views_n: u64, debug: bool) {
        let particles = self.staged.particle_count as u64;
        let mut grown = self.bind_group.is_none();
        let staged = &self.staged;
        let sizes = [
            (
                &mut self.targets,
                std::mem::size_of_val(&staged.targets[..]),
            ),
            (&mut self.views, std::mem::size_of_val(&staged.views[..])),
            (&mut self.models, std::mem::size_of_val(&staged.models[..])),
            (
                &mut self.excluded,
                std::mem::size_of_val(&staged.excluded[..]),
            ),
            (
                &mut self.particles,
                std::mem::size_of_val(&staged.particles[..]),
            ),
        ];
        for (buffer, bytes) in sizes {
            grown |= buffer.reserve(device, bytes as u64);
        }
        grown |= self.scores.reserve(device, views_n * 16);
        grown |= self.means.reserve(device, particles * 4);
        if debug {
            grown |= self.regions.reserve(
                device,
                views_n * std::mem::size_of::<RegionUniform>() as u64,
            );
        }
        self.readback.reserve(device, particles * 4);
        if grown {
            self.bind_group = Some(self.bind_group(device));
            self.generation += 1;
        }
    }

    /// Writes the staged jobs and the frame set's `Params` into their buffers.
    fn write_inputs(&self, queue: &wgpu::Queue, debug: bool) {
        let write = |g: &Growable, bytes: &[u8]| {
            if !bytes.is_empty() {
                queue.write_buffer(&g.buffer, 0, bytes);
            }
        };
        let staged = &self.staged;
        write(&self.targets, &staged.targets);
        write(&self.views, bytemuck::cast_slice(&staged.views));
        write(&self.models, bytemuck::cast_slice(&staged.models));
        write(&self.excluded, bytemuck::cast_slice(&staged.excluded));
        write(&self.particles, &staged.particles);
        let params = ScoreParams {
            particles: staged.particle_count as u32,
            cameras: self.label_slots.len() as u32,
            debug: debug as u32,
            _pad: 0,
        };
        queue.write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
    }

    /// Encodes the two passes (every particle-camera pair, then every particle) and the
    /// copy of the means into their readback.
    fn encode_passes(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        views_n: u64,
    ) -> Result<(), GpuError> {
        let particles = self.staged.particle_count;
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
        Ok(())
    }

    /// Asks for every result of the submission back: the means, the pass times, each
    /// cue's scores and a debug run's readbacks.
    fn map_results(&self, cues: &mut [&mut dyn GpuCue], debug: Option<&DebugReadback>) {
        let bytes = self.staged.particle_count as u64 * 4;
        self.readback
            .buffer
            .slice(..bytes)
            .map_async(wgpu::MapMode::Read, |_| {});
        if let Some(timer) = &self.timer {
            timer.map();
        }
        for cue in cues.iter_mut() {
            cue.scoring().map();
        }
        if let Some(d) = debug {
            d.map();
        }
    }

    /// After the wait: the means into `out`, each cue's scores and the pass times.
    fn read_results(
        &mut self,
        out: &mut Vec<u32>,
        cues: &mut [&mut dyn GpuCue],
    ) -> Result<(), GpuError> {
        let bytes = self.staged.particle_count as u64 * 4;
        {
            let view = self
                .readback
                .buffer
                .slice(..bytes)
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

/// Refuses a precision the device lacks, a rig the kernel cannot take and a device with
/// too few storage buffers per stage.
fn check_device(
    ctx: &GpuContext,
    cameras: &[Camera],
    precision: Precision,
) -> Result<(), GpuError> {
    if precision == Precision::F64 && !ctx.features.contains(wgpu::Features::SHADER_F64) {
        return Err(GpuError::Input {
            what: "device",
            got: ctx.adapter.to_string(),
            why: "f64 projection needs SHADER_F64",
        });
    }
    if cameras.is_empty() || cameras.len() > MAX_CAMERAS {
        return Err(GpuError::Input {
            what: "rig",
            got: format!("{} cameras", cameras.len()),
            why: "the scoring kernel takes 1 to 32 cameras",
        });
    }
    let have = ctx.device.limits().max_storage_buffers_per_shader_stage;
    if have < STORAGE_BUFFERS {
        return Err(GpuError::Input {
            what: "device",
            got: format!("{have} storage buffers per shader stage"),
            why: "the scoring kernel binds 11",
        });
    }
    Ok(())
}

/// The bind group layout and the `views` and `combine` pipelines of the kernel at
/// `precision`.
fn build_pipelines(
    device: &wgpu::Device,
    precision: Precision,
) -> (
    wgpu::BindGroupLayout,
    wgpu::ComputePipeline,
    wgpu::ComputePipeline,
) {
    let module = crate::gpu::wgsl_module(device, "score.wgsl", &shader_source(precision));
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
    let pipeline_layout = crate::gpu::pipeline_layout(device, "score", &[&layout]);
    let pipeline = |entry: &'static str| {
        super::compute_pipeline(device, entry, &pipeline_layout, &module, entry)
    };
    let views_pipeline = pipeline("views");
    let combine_pipeline = pipeline("combine");
    (layout, views_pipeline, combine_pipeline)
}

/// Per camera its label slot (first word, width, height) and its `Camera` record, and the
/// label words of all cameras.
fn camera_table(cameras: &[Camera], precision: Precision) -> (Vec<(u64, u32, u32)>, Vec<u8>, u64) {
    let mut label_slots = Vec::with_capacity(cameras.len());
    let mut words = 0u64;
    let mut camera_data = Vec::new();
    for c in cameras {
        let (w, h) = (c.width_px(), c.height_px());
        label_slots.push((words, w, h));
        camera_record(&mut camera_data, c, words as u32, precision);
        words += (w as u64 * h as u64).div_ceil(4);
    }
    (label_slots, camera_data, words)
}

/// The cameras and the square-root table (uploaded once), the labels (`words` of them)
/// and the params.
fn constant_buffers(device: &wgpu::Device, camera_data: &[u8], words: u64) -> ConstantBuffers {
    use wgpu::util::DeviceExt;
    let init = |label: &'static str, contents: &[u8], usage: wgpu::BufferUsages| {
        device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents,
            usage,
        })
    };
    let cameras = init("score: cameras", camera_data, wgpu::BufferUsages::STORAGE);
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
    ConstantBuffers {
        params,
        cameras,
        labels,
        sqrt_table,
    }
}
