//! The optical-flow cue's kernel (`shaders/flow.wgsl`), the GPU twin of
//! [`crate::cue::flow::agreement`]: per hypothesis, how well the target's tracked points
//! agree with the places its region puts them, in the colour kernel's submission. The
//! points themselves (the cue's reference) are tracked on the CPU from the shared frame
//! state, a few dozen Lucas-Kanade tracks per target and camera; the kernel scores every
//! hypothesis against them. The same integers as the CPU's (`tests/gpu_cues.rs`).

use bytemuck::{Pod, Zeroable};

use super::cues::{CueLayouts, CueScoring, GpuCue, Hypotheses, shader_source};
use super::features::FeatureKernel;
use super::{GpuContext, GpuError, uniform_entry};
use crate::cue::{CueName, Model, Reference, flow};
use crate::occlusion::Region;

pub const SHADER: &str = include_str!("../../shaders/flow.wgsl");

/// Mirrors `FlowParams` in flow.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct FlowUniform {
    pub tolerance_q8: u32,
    pub _pad: [u32; 3],
}

pub struct FlowKernel {
    views: wgpu::ComputePipeline,
    combine: wgpu::ComputePipeline,
    /// Group 2: the parameters.
    own: wgpu::BindGroup,
    scoring: CueScoring,
}

impl FlowKernel {
    /// The kernel, or `None` where the tolerance is too large for its 32-bit sums (the
    /// cue then scores on the CPU).
    pub fn new(
        ctx: &GpuContext,
        layouts: &CueLayouts,
        params: &flow::FlowParams,
    ) -> Result<Option<FlowKernel>, GpuError> {
        use wgpu::util::DeviceExt;
        let tolerance_q8 = flow::tolerance_q8(params);
        let points = (flow::GRID_COLS * flow::GRID_ROWS) as i64;
        if tolerance_q8 <= 0 || tolerance_q8 * points >= i32::MAX as i64 {
            return Ok(None);
        }
        let device = &ctx.device;
        let own_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("flow: params"),
            entries: &[uniform_entry(0)],
        });
        let [views, combine] = super::cues::pipelines(
            device,
            "flow.wgsl",
            &shader_source(SHADER),
            layouts,
            &own_layout,
            ["views", "combine"],
        );
        let uniform = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("flow: params"),
            contents: bytemuck::bytes_of(&FlowUniform {
                tolerance_q8: tolerance_q8 as u32,
                _pad: [0; 3],
            }),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let own = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("flow"),
            layout: &own_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: uniform.as_entire_binding(),
            }],
        });
        Ok(Some(FlowKernel {
            views,
            combine,
            own,
            scoring: CueScoring::new(device, CueName::Flow, layouts),
        }))
    }
}

impl GpuCue for FlowKernel {
    fn name(&self) -> CueName {
        CueName::Flow
    }

    /// Flow needs nothing beyond the frame state; its points are tracked on the CPU.
    fn encode_features(
        &mut self,
        _ctx: &GpuContext,
        _encoder: &mut wgpu::CommandEncoder,
        _hypotheses: &Hypotheses<'_>,
        _features: &FeatureKernel,
    ) -> Result<(), GpuError> {
        Ok(())
    }

    fn reference_on_cpu(&self) -> bool {
        true
    }

    /// The tracked points of the CPU's reference.
    fn view_data(
        &self,
        _region: &Region,
        _model: Option<&Model>,
        reference: Option<&Reference>,
    ) -> Option<Vec<i32>> {
        Some(reference?.data.clone())
    }

    fn encode_scoring(
        &mut self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        hypotheses: &Hypotheses<'_>,
        features: &FeatureKernel,
    ) -> Result<(), GpuError> {
        self.scoring.bind(ctx, hypotheses, features);
        self.scoring
            .encode_views_and_combine(encoder, &self.own, &self.views, &self.combine)
    }

    fn scoring(&mut self) -> &mut CueScoring {
        &mut self.scoring
    }
}
