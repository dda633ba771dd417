//! What the kernels of the cues beyond colour share (`shaders/cue.wgsl`): the hypothesis
//! buffers they bind from the colour kernel (cameras, targets, particles: uploaded once per
//! frame set), the per-view references and per-particle means, and the pipelines' layouts.
//!
//! A cue kernel runs in two parts: its feature passes right after the frame state's
//! ([`super::features`]), in the frame set's first submission, and its scoring passes in
//! the colour kernel's submission, whose one wait reads every cue's means back. A cue
//! kernel needs `SHADER_F64`: its sums exceed 32 bits and f64 holds them exactly.

use bytemuck::{Pod, Zeroable};

use super::features::FeatureKernel;
use super::{GpuContext, GpuError, Growable, storage_entry, uniform_entry};
use crate::cue::{CueName, Model, edges, motion};
use crate::occlusion::Region;

pub const SHADER: &str = include_str!("../../shaders/cue.wgsl");

pub(crate) const WORKGROUP: u32 = 64;

// Both cues read level 1; `level1_span` in cue.wgsl halves spans once.
const _: () = assert!(edges::LEVEL == 1 && motion::LEVEL == 1);

/// Mirrors `FeatureCamera` in cue.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct FeatureCamera {
    pub width: u32,
    pub height: u32,
    pub pixel_first: u32,
    pub integral_first: u32,
    pub flags: u32,
    /// First word of the camera's level 0 in the full-resolution grey buffers (four
    /// pixels per word), where the frame state keeps level 0.
    pub full_first: u32,
    pub _pad: [u32; 2],
}

pub const FLAG_DELIVERED: u32 = 1;
pub const FLAG_PREVIOUS: u32 = 2;

/// Mirrors `CueView` in cue.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct CueView {
    pub weight: u32,
    pub data_first: u32,
    pub data_count: u32,
    pub _pad: u32,
}

/// What one target's hypotheses in one camera are compared with: the reference's weight
/// (`weight_q10`) and its integers (the edge model; the span at the estimate for motion).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CueViewInput {
    pub weight_q10: u32,
    pub data: Vec<i32>,
}

/// Per target (in the colour jobs' order) and camera.
pub type CueJob = Vec<Option<CueViewInput>>;

/// A cue kernel's source: the prelude (`real` is f64), project.wgsl, cue.wgsl, its file.
pub fn shader_source(kernel: &str) -> String {
    let mut s = super::prelude::source(SHADER, Some(super::prelude::Precision::F64), true);
    s.push_str(kernel);
    s
}

/// The colour kernel's hypothesis buffers, bound by the cue kernels as their group 0;
/// `generation` changes whenever one of them is replaced.
pub struct Hypotheses<'a> {
    pub params: &'a wgpu::Buffer,
    pub cameras: &'a wgpu::Buffer,
    pub targets: &'a wgpu::Buffer,
    pub particles: &'a wgpu::Buffer,
    /// Every camera's labels as the colour kernel scores on them (4 per word).
    pub labels: &'a wgpu::Buffer,
    pub generation: u64,
    pub particle_count: u32,
    pub camera_count: u32,
}

/// The bind group layouts every cue kernel shares, built once.
#[derive(Clone)]
pub struct CueLayouts {
    pub hypotheses: wgpu::BindGroupLayout,
    pub scoring: wgpu::BindGroupLayout,
}

impl CueLayouts {
    pub fn new(device: &wgpu::Device) -> CueLayouts {
        let hypotheses = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("cue hypotheses: params, cameras, targets, particles"),
            entries: &[
                uniform_entry(0),
                storage_entry(1, true),
                storage_entry(2, true),
                storage_entry(3, true),
            ],
        });
        let scoring = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("cue scoring: features, grey, previous grey, views, data, scores, means"),
            entries: &[
                storage_entry(0, true),
                storage_entry(1, true),
                storage_entry(2, true),
                storage_entry(3, false),
                storage_entry(4, true),
                storage_entry(5, false),
                storage_entry(6, false),
            ],
        });
        CueLayouts {
            hypotheses,
            scoring,
        }
    }
}

/// A cue kernel's pipelines: the layout with its own group 2, and one pipeline per entry.
pub(crate) fn pipelines<const N: usize>(
    device: &wgpu::Device,
    label: &'static str,
    source: &str,
    layouts: &CueLayouts,
    own: &wgpu::BindGroupLayout,
    entries: [&'static str; N],
) -> [wgpu::ComputePipeline; N] {
    let module = crate::gpu::wgsl_module(device, label, source);
    let layout =
        crate::gpu::pipeline_layout(device, label, &[&layouts.hypotheses, &layouts.scoring, own]);
    entries.map(|entry| super::compute_pipeline(device, entry, &layout, &module, entry))
}

/// The per-frame-set part of a cue kernel's scoring: its views and reference data, the
/// per-(particle, camera) scores and per-particle means, their readback, and the bind
/// groups (rebuilt only when a buffer is replaced or the frame parity flips).
pub struct CueScoring {
    name: CueName,
    layouts: CueLayouts,
    views: Growable,
    data: Growable,
    scores: Growable,
    means: Growable,
    readback: Growable,
    view_data: Vec<CueView>,
    data_data: Vec<i32>,
    /// Bind groups 0 and 1, and what they were built for: (hypotheses generation, own
    /// generation, frame parity).
    groups: Option<(wgpu::BindGroup, wgpu::BindGroup, (u64, u64, usize))>,
    generation: u64,
    /// Particles and cameras of the last [`Self::bind`].
    particles: u32,
    cameras: u32,
    pub out: Vec<u32>,
}

impl CueScoring {
    pub fn new(device: &wgpu::Device, name: CueName, layouts: &CueLayouts) -> CueScoring {
        let input = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
        let output = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC;
        CueScoring {
            name,
            layouts: layouts.clone(),
            views: Growable::new(device, "cue: views", input | output),
            data: Growable::new(device, "cue: data", input),
            scores: Growable::new(device, "cue: scores", output),
            means: Growable::new(device, "cue: means", output),
            readback: Growable::new(
                device,
                "cue: means readback",
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            ),
            view_data: Vec::new(),
            data_data: Vec::new(),
            groups: None,
            generation: 0,
            particles: 0,
            cameras: 0,
            out: Vec::new(),
        }
    }

    /// Lays out every target's views (one entry per camera).
    pub fn stage(&mut self, jobs: &[CueJob], cameras: usize) -> Result<(), GpuError> {
        self.view_data.clear();
        self.data_data.clear();
        for (t, job) in jobs.iter().enumerate() {
            if job.len() != cameras {
                return Err(GpuError::not_per_camera(
                    "cue job",
                    format!("{}: target {t}: {} cameras", self.name, job.len()),
                ));
            }
            for view in job {
                self.view_data.push(match view {
                    Some(v) => {
                        let first = self.data_data.len() as u32;
                        self.data_data.extend_from_slice(&v.data);
                        CueView {
                            weight: v.weight_q10,
                            data_first: first,
                            data_count: v.data.len() as u32,
                            _pad: 0,
                        }
                    }
                    None => CueView::default(),
                });
            }
        }
        Ok(())
    }

    /// Views in use (targets * cameras).
    pub fn view_count(&self) -> u32 {
        self.view_data.len() as u32
    }

    /// Makes room for this submission's particles, writes the views and data, and builds
    /// bind groups 0 and 1 where needed ([`Self::groups`]).
    pub fn bind(
        &mut self,
        ctx: &GpuContext,
        hypotheses: &Hypotheses<'_>,
        features: &FeatureKernel,
    ) {
        let device = &ctx.device;
        let particles = hypotheses.particle_count as u64;
        let views_n = particles * hypotheses.camera_count as u64;
        let mut grown = false;
        grown |= self
            .views
            .reserve(device, std::mem::size_of_val(&self.view_data[..]) as u64);
        grown |= self
            .data
            .reserve(device, std::mem::size_of_val(&self.data_data[..]) as u64);
        grown |= self.scores.reserve(device, views_n * 4);
        grown |= self.means.reserve(device, particles * 4);
        self.readback.reserve(device, particles * 4);
        if grown {
            self.generation += 1;
        }
        if !self.view_data.is_empty() {
            ctx.queue
                .write_buffer(&self.views.buffer, 0, bytemuck::cast_slice(&self.view_data));
        }
        if !self.data_data.is_empty() {
            ctx.queue
                .write_buffer(&self.data.buffer, 0, bytemuck::cast_slice(&self.data_data));
        }
        self.particles = hypotheses.particle_count;
        self.cameras = hypotheses.camera_count;
        self.ensure_groups(device, hypotheses, features);
    }

    /// Builds bind groups 0 and 1 unless those of the last call still hold.
    pub fn ensure_groups(
        &mut self,
        device: &wgpu::Device,
        hypotheses: &Hypotheses<'_>,
        features: &FeatureKernel,
    ) {
        let layouts = &self.layouts;
        let key = (hypotheses.generation, self.generation, features.parity());
        if self.groups.as_ref().map(|g| g.2) != Some(key) {
            let group0 = super::buffer_group(
                device,
                "cue hypotheses",
                &layouts.hypotheses,
                &[
                    hypotheses.params,
                    hypotheses.cameras,
                    hypotheses.targets,
                    hypotheses.particles,
                ],
            );
            let group1 = super::buffer_group(
                device,
                "cue scoring",
                &layouts.scoring,
                &[
                    features.layout_buffer(),
                    features.current(),
                    features.previous(),
                    &self.views.buffer,
                    &self.data.buffer,
                    &self.scores.buffer,
                    &self.means.buffer,
                ],
            );
            self.groups = Some((group0, group1, key));
        }
    }

    /// Bind groups 0 and 1 of the last [`Self::bind`].
    pub fn groups(&self) -> Result<(&wgpu::BindGroup, &wgpu::BindGroup), GpuError> {
        self.groups
            .as_ref()
            .map(|(a, b, _)| (a, b))
            .ok_or(GpuError::Unbound {
                kernel: self.name.as_str(),
            })
    }

    /// Dispatches `passes` (pipeline, workgroups along x and y), each in its own compute
    /// pass so that each reads what the one before wrote (wgpu orders storage writes
    /// between passes), with bind groups 0, 1 and the cue's own `own`.
    pub fn encode_passes(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        own: &wgpu::BindGroup,
        passes: &[(&wgpu::ComputePipeline, u32, u32)],
    ) -> Result<(), GpuError> {
        let groups = self.groups()?;
        for &(pipeline, x, y) in passes {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(self.name.as_str()),
                timestamp_writes: None,
            });
            pass.set_bind_group(0, groups.0, &[]);
            pass.set_bind_group(1, groups.1, &[]);
            pass.set_bind_group(2, own, &[]);
            pass.set_pipeline(pipeline);
            pass.dispatch_workgroups(x, y, 1);
        }
        Ok(())
    }

    /// A cue's per-camera feature passes over `features` (y: the camera): one per pixel,
    /// one per integral row and one per integral column times `channels`.
    pub fn encode_feature_passes(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        own: &wgpu::BindGroup,
        features: &FeatureKernel,
        [per_pixel, rows, columns]: [&wgpu::ComputePipeline; 3],
        channels: u32,
    ) -> Result<(), GpuError> {
        let cameras = features.cameras();
        let n = cameras.len() as u32;
        let max_rows = cameras.iter().map(|f| f.height + 1).max().unwrap_or(0);
        let max_columns = cameras.iter().map(|f| f.width + 1).max().unwrap_or(0);
        self.encode_passes(
            encoder,
            own,
            &[
                (per_pixel, features.pixel_groups(), n),
                (rows, max_rows.div_ceil(WORKGROUP), n),
                (columns, (max_columns * channels).div_ceil(WORKGROUP), n),
            ],
        )
    }

    /// Dispatches the cue's `views` and `combine` (after whatever passes the caller ran)
    /// and copies the means to the readback buffer.
    pub fn encode_views_and_combine(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        own: &wgpu::BindGroup,
        views: &wgpu::ComputePipeline,
        combine: &wgpu::ComputePipeline,
    ) -> Result<(), GpuError> {
        let (particles, cameras) = (self.particles, self.cameras);
        self.encode_passes(
            encoder,
            own,
            &[
                (views, (particles * cameras).div_ceil(WORKGROUP), 1),
                (combine, particles.div_ceil(WORKGROUP), 1),
            ],
        )?;
        let bytes = particles as u64 * 4;
        if bytes > 0 {
            encoder.copy_buffer_to_buffer(
                &self.means.buffer,
                0,
                &self.readback.buffer,
                0,
                Some(bytes),
            );
        }
        Ok(())
    }

    pub fn map(&self) {
        if self.particles > 0 {
            self.readback
                .buffer
                .slice(..self.particles as u64 * 4)
                .map_async(wgpu::MapMode::Read, |_| {});
        }
    }

    /// After the submission's wait: the means into `out`.
    pub fn read(&mut self) -> Result<(), GpuError> {
        self.out.clear();
        if self.particles == 0 {
            return Ok(());
        }
        {
            let view = self
                .readback
                .buffer
                .slice(..self.particles as u64 * 4)
                .get_mapped_range()
                .map_err(|e| GpuError::Readback(e.to_string()))?;
            self.out.extend(
                view.chunks_exact(4)
                    .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            );
        }
        self.readback.buffer.unmap();
        Ok(())
    }
}

/// A cue's own part of its feature passes ([`CueScoring::encode_feature_passes`]),
/// borrowed beside its shared scoring state.
pub struct FeaturePasses<'a> {
    pub scoring: &'a CueScoring,
    /// Group 2.
    pub own: &'a wgpu::BindGroup,
    /// Per pixel, per integral row and per integral column.
    pub pipelines: [&'a wgpu::ComputePipeline; 3],
    /// Channels of the integral image.
    pub channels: u32,
}

/// The kernel of an image cue (edges, motion): per camera a feature image and its
/// integral, made by three feature passes (the image, the integral's rows, its columns),
/// and per hypothesis the `views` and `combine` passes, all binding the cue's own group 2.
pub struct ImageCueKernel {
    /// Per pixel, per integral row and per integral column.
    pub features: [wgpu::ComputePipeline; 3],
    pub views: wgpu::ComputePipeline,
    pub combine: wgpu::ComputePipeline,
    pub own: wgpu::BindGroup,
    pub image: wgpu::Buffer,
    pub integral: wgpu::Buffer,
    /// Channels of the integral image.
    pub channels: u32,
    pub scoring: CueScoring,
}

impl ImageCueKernel {
    /// The feature image and the integral of every camera, for the parity tests.
    pub fn buffers(&self) -> (&wgpu::Buffer, &wgpu::Buffer) {
        (&self.image, &self.integral)
    }

    pub fn feature_passes(&self) -> FeaturePasses<'_> {
        let [image, rows, columns] = &self.features;
        FeaturePasses {
            scoring: &self.scoring,
            own: &self.own,
            pipelines: [image, rows, columns],
            channels: self.channels,
        }
    }

    /// The scoring passes: `before_views`, then every hypothesis.
    pub fn scoring_passes<'a>(
        &'a self,
        before_views: Vec<(&'a wgpu::ComputePipeline, u32, u32)>,
    ) -> ScoringPasses<'a> {
        ScoringPasses {
            scoring: &self.scoring,
            own: &self.own,
            before_views,
            views: &self.views,
            combine: &self.combine,
        }
    }
}

/// A cue's own part of its scoring passes, borrowed beside its shared scoring state.
pub struct ScoringPasses<'a> {
    pub scoring: &'a CueScoring,
    /// Group 2.
    pub own: &'a wgpu::BindGroup,
    /// Passes before `views` (pipeline, workgroups along x and y).
    pub before_views: Vec<(&'a wgpu::ComputePipeline, u32, u32)>,
    pub views: &'a wgpu::ComputePipeline,
    pub combine: &'a wgpu::ComputePipeline,
}

/// What a cue's passes read in one submission: the device, the hypotheses being scored
/// and the frame state's feature images.
#[derive(Clone, Copy)]
pub struct Submission<'a> {
    pub ctx: &'a GpuContext,
    pub hypotheses: &'a Hypotheses<'a>,
    pub features: &'a FeatureKernel,
}

/// A cue's GPU twin as the scoring submission drives it. The submission's glue (binding,
/// then the passes) is written once here; a cue supplies its passes and what it writes
/// before them.
pub trait GpuCue: Send + Sync {
    fn name(&self) -> CueName;
    /// What a view of a target sends the kernel, from the target's region at its estimate
    /// and its model (where the cue needs one); `None` where the view cannot judge.
    fn view_data(&self, region: &Region, model: Option<&Model>) -> Option<Vec<i32>>;
    fn scoring(&mut self) -> &mut CueScoring;
    /// Its feature passes; `None` for a cue that needs nothing beyond the frame state.
    fn feature_passes(&self) -> Option<FeaturePasses<'_>> {
        None
    }
    /// What it writes before its feature passes (its parameters).
    fn prepare_features(&mut self, _ctx: &GpuContext) {}
    /// Its scoring passes, after [`Self::prepare_scoring`] and the binding.
    fn scoring_passes(&self, features: &FeatureKernel) -> Result<ScoringPasses<'_>, GpuError>;
    /// What it writes or grows before its scoring passes.
    fn prepare_scoring(&mut self, _at: &Submission<'_>) {}
    /// Lays out the references of this submission's targets.
    fn stage(&mut self, jobs: &[CueJob], cameras: usize) -> Result<(), GpuError> {
        self.scoring().stage(jobs, cameras)
    }
    /// Its feature passes for the frame set, after the frame state's.
    fn encode_features(
        &mut self,
        at: &Submission<'_>,
        encoder: &mut wgpu::CommandEncoder,
    ) -> Result<(), GpuError> {
        if self.feature_passes().is_none() {
            return Ok(());
        }
        let Submission {
            ctx,
            hypotheses,
            features,
        } = *at;
        self.scoring()
            .ensure_groups(&ctx.device, hypotheses, features);
        self.prepare_features(ctx);
        match self.feature_passes() {
            Some(p) => {
                p.scoring
                    .encode_feature_passes(encoder, p.own, features, p.pipelines, p.channels)
            }
            None => Ok(()),
        }
    }
    /// Its scoring passes, in the colour kernel's encoder.
    fn encode_scoring(
        &mut self,
        at: &Submission<'_>,
        encoder: &mut wgpu::CommandEncoder,
    ) -> Result<(), GpuError> {
        self.prepare_scoring(at);
        self.scoring().bind(at.ctx, at.hypotheses, at.features);
        let p = self.scoring_passes(at.features)?;
        if !p.before_views.is_empty() {
            p.scoring.encode_passes(encoder, p.own, &p.before_views)?;
        }
        p.scoring
            .encode_views_and_combine(encoder, p.own, p.views, p.combine)
    }
}
