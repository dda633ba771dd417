//! The motion-history cue's kernel (`shaders/motion.wgsl`), the GPU twin of
//! [`crate::cue::motion`]: every camera's motion history (kept on the GPU from frame set to
//! frame set) and its integral image in the frame set's first submission; per target and
//! camera the evidence test, and per hypothesis the inside-against-ring contrast, in the
//! scoring submission. The same integers as the CPU's (`tests/gpu_cues.rs`).

use bytemuck::{Pod, Zeroable};

use super::cues::{
    CueLayouts, CueScoring, FeaturePasses, GpuCue, ImageCueKernel, ScoringPasses, Submission,
    WORKGROUP, shader_source,
};
use super::features::FeatureKernel;
use super::{GpuContext, GpuError, create, storage_entry, uniform_entry};
use crate::cue::{CueName, Model, motion};
use crate::occlusion::Region;

pub const SHADER: &str = include_str!("../../shaders/motion.wgsl");

/// Mirrors `MotionParams` in motion.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct MotionUniform {
    pub min_evidence: f64,
    pub diff_levels: u32,
    pub decay: u32,
    pub views: u32,
    pub _pad: [u32; 3],
}

/// Group 2: the history (the feature image), its integral image and the parameters.
pub struct MotionKernel {
    kernel: ImageCueKernel,
    /// The evidence test per target and camera, before the hypotheses.
    evidence: wgpu::ComputePipeline,
    uniform: wgpu::Buffer,
    params: MotionUniform,
}

impl MotionKernel {
    pub fn new(
        ctx: &GpuContext,
        layouts: &CueLayouts,
        features: &FeatureKernel,
        params: &motion::MotionParams,
    ) -> Result<MotionKernel, GpuError> {
        let device = &ctx.device;
        let own_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("motion: history, integral image, params"),
            entries: &[
                storage_entry(0, false),
                storage_entry(1, false),
                uniform_entry(2),
            ],
        });
        let [history, rows, columns, evidence, views, combine] = super::cues::pipelines(
            device,
            "motion.wgsl",
            &shader_source(SHADER),
            layouts,
            &own_layout,
            [
                "update_history",
                "integrate_rows",
                "integrate_columns",
                "reference",
                "views",
                "combine",
            ],
        );
        let usage = wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_SRC
            | wgpu::BufferUsages::COPY_DST;
        let history_buffer = create(
            device,
            "motion: history",
            (features.pixels() * 4).max(4),
            usage,
        );
        let integral = create(
            device,
            "motion: integral image",
            (features.integral_entries() * 4).max(4),
            usage,
        );
        let uniform = create(
            device,
            "motion: params",
            std::mem::size_of::<MotionUniform>() as u64,
            wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        );
        let own = super::buffer_group(
            device,
            "motion",
            &own_layout,
            &[&history_buffer, &integral, &uniform],
        );
        let params = MotionUniform {
            min_evidence: params.min_evidence,
            diff_levels: params.diff_levels as u32,
            decay: motion::decay(params) as u32,
            views: 0,
            _pad: [0; 3],
        };
        Ok(MotionKernel {
            kernel: ImageCueKernel {
                features: [history, rows, columns],
                views,
                combine,
                own,
                image: history_buffer,
                integral,
                channels: 1,
                scoring: CueScoring::new(device, CueName::Motion, layouts),
            },
            evidence,
            uniform,
            params,
        })
    }

    /// The history and the integral image of every camera, for the parity tests.
    pub fn buffers(&self) -> (&wgpu::Buffer, &wgpu::Buffer) {
        self.kernel.buffers()
    }
}

impl GpuCue for MotionKernel {
    fn name(&self) -> CueName {
        CueName::Motion
    }

    /// The span at the estimate, whose window the evidence test reads.
    fn view_data(&self, region: &Region, _model: Option<&Model>) -> Option<Vec<i32>> {
        let s = region.span;
        Some([s.u0, s.u1, s.v0, s.v1].map(|x| x as i32).to_vec())
    }

    fn scoring(&mut self) -> &mut CueScoring {
        &mut self.kernel.scoring
    }

    /// The history's update, then its integral image's rows and columns.
    fn feature_passes(&self) -> Option<FeaturePasses<'_>> {
        Some(self.kernel.feature_passes())
    }

    fn prepare_features(&mut self, ctx: &GpuContext) {
        ctx.queue
            .write_buffer(&self.uniform, 0, bytemuck::bytes_of(&self.params));
    }

    /// The parameters with this submission's view count, which the evidence test reads.
    fn prepare_scoring(&mut self, at: &Submission<'_>) {
        self.params.views = self.kernel.scoring.view_count();
        at.ctx
            .queue
            .write_buffer(&self.uniform, 0, bytemuck::bytes_of(&self.params));
    }

    /// The evidence test per target and camera, then every hypothesis.
    fn scoring_passes(&self, _features: &FeatureKernel) -> Result<ScoringPasses<'_>, GpuError> {
        let views = self.kernel.scoring.view_count();
        let evidence = (&self.evidence, views.div_ceil(WORKGROUP), 1);
        Ok(self.kernel.scoring_passes(vec![evidence]))
    }
}
