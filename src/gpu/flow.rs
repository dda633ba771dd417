//! The optical-flow cue's kernel (`shaders/flow.wgsl`), the GPU twin of [`crate::cue::flow`]:
//! in the colour kernel's submission, `track` follows every view's grid points from the
//! previous frame to the current one on the frame state's two levels (pyramidal
//! Lucas-Kanade, forward and backward, in integers), `gather` counts the points each view
//! kept, and every hypothesis is scored against them. The CPU sends only the grid points
//! ([`flow::start_points`]); the same points and integers as the CPU's
//! (`tests/gpu_cues.rs`). Needs `SHADER_INT64` (the 2x2 solve) and the frame state's
//! level 0.

use bytemuck::{Pod, Zeroable};

use super::cues::{
    CueLayouts, CueScoring, GpuCue, Hypotheses, ScoringPasses, Submission, WORKGROUP, shader_source,
};
use super::features::FeatureKernel;
use super::{GpuContext, GpuError, Growable, storage_entry, uniform_entry};
use crate::cue::{CueName, Model, flow};
use crate::occlusion::Region;

pub const SHADER: &str = include_str!("../../shaders/flow.wgsl");

/// Mirrors `FlowParams` in flow.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct FlowUniform {
    pub tolerance_q8: u32,
    pub min_points: u32,
    pub max_fb_q8: u32,
    pub views: u32,
    pub min_eigenvalue_sum: u32,
    pub max_step_q8: u32,
    pub _pad: [u32; 2],
}

/// The kernel's source (see [`shader_source`]).
pub fn source() -> String {
    shader_source(SHADER)
}

/// Storage buffers the kernel binds (groups 0, 1 and its own).
pub const STORAGE_BUFFERS: u32 = 3 + 7 + 4;

/// Why the flow kernel cannot run on this device with these parameters, if it cannot.
pub fn unsupported(ctx: &GpuContext, params: &flow::FlowParams) -> Option<String> {
    if !ctx.features.contains(wgpu::Features::SHADER_INT64) {
        return Some(format!("{}: no 64-bit integers in shaders", ctx.adapter));
    }
    let limit = ctx.device.limits().max_storage_buffers_per_shader_stage;
    if limit < STORAGE_BUFFERS {
        return Some(format!(
            "{}: {limit} storage buffers per shader stage, the flow kernel binds {STORAGE_BUFFERS}",
            ctx.adapter
        ));
    }
    let tolerance_q8 = flow::tolerance_q8(params);
    if tolerance_q8 <= 0 || tolerance_q8 * flow::POINTS as i64 >= i32::MAX as i64 {
        return Some(format!(
            "cue.flow.tolerance_px {}: too large for the kernel's 32-bit sums",
            params.tolerance_px
        ));
    }
    None
}

pub struct FlowKernel {
    track: wgpu::ComputePipeline,
    gather: wgpu::ComputePipeline,
    views: wgpu::ComputePipeline,
    combine: wgpu::ComputePipeline,
    own_layout: wgpu::BindGroupLayout,
    uniform: wgpu::Buffer,
    params: FlowUniform,
    tracked: Growable,
    /// Group 2 for each frame parity, and the (tracked generation, labels' hypotheses
    /// generation) it was built for.
    own: Option<([wgpu::BindGroup; 2], (u64, u64))>,
    tracked_generation: u64,
    scoring: CueScoring,
}

impl FlowKernel {
    /// The kernel, or `None` where [`unsupported`] says why not (the cue then scores on
    /// the CPU). `features` must keep level 0.
    pub fn new(
        ctx: &GpuContext,
        layouts: &CueLayouts,
        features: &FeatureKernel,
        params: &flow::FlowParams,
    ) -> Result<Option<FlowKernel>, GpuError> {
        use wgpu::util::DeviceExt;
        if unsupported(ctx, params).is_some() {
            return Ok(None);
        }
        if !features.has_full_resolution() {
            return Err(GpuError::Input {
                what: "frame state",
                got: "level 1 only".into(),
                why: "the flow kernel reads level 0 too",
            });
        }
        let device = &ctx.device;
        let own_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("flow: params, full, full previous, labels, tracked"),
            entries: &[
                uniform_entry(0),
                storage_entry(1, true),
                storage_entry(2, true),
                storage_entry(3, true),
                storage_entry(4, false),
            ],
        });
        let [track, gather, views, combine] = super::cues::pipelines(
            device,
            "flow.wgsl",
            &source(),
            layouts,
            &own_layout,
            ["track", "gather", "views", "combine"],
        );
        let params = FlowUniform {
            tolerance_q8: flow::tolerance_q8(params) as u32,
            min_points: params.min_points,
            max_fb_q8: flow::max_fb_q8(params) as u32,
            views: 0,
            min_eigenvalue_sum: flow::MIN_EIGENVALUE_SUM as u32,
            max_step_q8: flow::MAX_STEP_Q8 as u32,
            _pad: [0; 2],
        };
        let uniform = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("flow: params"),
            contents: bytemuck::bytes_of(&params),
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        });
        Ok(Some(FlowKernel {
            track,
            gather,
            views,
            combine,
            own_layout,
            uniform,
            params,
            tracked: Growable::new(
                device,
                "flow: tracked points",
                wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            ),
            own: None,
            tracked_generation: 0,
            scoring: CueScoring::new(device, CueName::Flow, layouts),
        }))
    }

    /// The tracked points of the last submission (per view and point: relative x, y,
    /// tracked x, y; [`flow::LOST`] where lost), for tests.
    pub fn tracked(&self) -> &wgpu::Buffer {
        &self.tracked.buffer
    }

    /// Builds group 2 for both frame parities where the point buffer or the label buffer
    /// changed.
    fn ensure_own_groups(
        &mut self,
        device: &wgpu::Device,
        hypotheses: &Hypotheses<'_>,
        features: &FeatureKernel,
    ) {
        let key = (self.tracked_generation, hypotheses.generation);
        if self.own.as_ref().map(|o| o.1) != Some(key) {
            let groups = [0, 1].map(|parity| {
                super::buffer_group(
                    device,
                    "flow",
                    &self.own_layout,
                    &[
                        &self.uniform,
                        features.full_of(parity),
                        features.full_of(parity ^ 1),
                        hypotheses.labels,
                        &self.tracked.buffer,
                    ],
                )
            });
            self.own = Some((groups, key));
        }
    }
}

impl GpuCue for FlowKernel {
    fn name(&self) -> CueName {
        CueName::Flow
    }

    /// The region's grid points; the kernel tracks them.
    fn view_data(&self, region: &Region, _model: Option<&Model>) -> Option<Vec<i32>> {
        let points = flow::start_points(region);
        (!points.is_empty()).then_some(points)
    }

    fn scoring(&mut self) -> &mut CueScoring {
        &mut self.scoring
    }

    /// Room for this submission's tracked points, the parameters with its view count, and
    /// group 2 where a buffer it holds changed.
    fn prepare_scoring(&mut self, at: &Submission<'_>) {
        let Submission {
            ctx,
            hypotheses,
            features,
        } = *at;
        let views = self.scoring.view_count();
        let points = views as u64 * flow::POINTS as u64;
        if self.tracked.reserve(&ctx.device, (points * 16).max(16)) {
            self.tracked_generation += 1;
        }
        self.params.views = views;
        ctx.queue
            .write_buffer(&self.uniform, 0, bytemuck::bytes_of(&self.params));
        self.ensure_own_groups(&ctx.device, hypotheses, features);
    }

    /// Tracking every view's points, then gathering each view's, then every hypothesis.
    fn scoring_passes(&self, features: &FeatureKernel) -> Result<ScoringPasses<'_>, GpuError> {
        let views = self.scoring.view_count();
        let points = views as u64 * flow::POINTS as u64;
        let own = &self
            .own
            .as_ref()
            .ok_or(GpuError::Unbound { kernel: "flow" })?
            .0[features.parity()];
        Ok(ScoringPasses {
            scoring: &self.scoring,
            own,
            before_views: vec![
                (&self.track, (points as u32).div_ceil(WORKGROUP), 1),
                (&self.gather, views.div_ceil(WORKGROUP), 1),
            ],
            views: &self.views,
            combine: &self.combine,
        })
    }
}
