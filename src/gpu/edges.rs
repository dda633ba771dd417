//! The edge cue's kernel (`shaders/edges.wgsl`), the GPU twin of [`crate::cue::edges`]:
//! Sobel gradients and the integral histogram of every camera in the frame set's first
//! submission, and per hypothesis the band-by-orientation histogram's Bhattacharyya
//! coefficient with the target's model in the scoring submission. The same integers as
//! the CPU's (`tests/gpu_cues.rs`).

use super::cues::{
    CueLayouts, CueScoring, FeaturePasses, GpuCue, ImageCueKernel, ScoringPasses, shader_source,
};
use super::features::FeatureKernel;
use super::{GpuContext, GpuError, create, storage_entry};
use crate::cue::{CueName, Model, edges};
use crate::occlusion::Region;

pub const SHADER: &str = include_str!("../../shaders/edges.wgsl");

/// Group 2: the gradient pixels (the feature image) and the integral histogram.
pub struct EdgesKernel {
    kernel: ImageCueKernel,
}

impl EdgesKernel {
    pub fn new(
        ctx: &GpuContext,
        layouts: &CueLayouts,
        features: &FeatureKernel,
    ) -> Result<EdgesKernel, GpuError> {
        let device = &ctx.device;
        let own_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("edges: gradient pixels, integral histogram"),
            entries: &[storage_entry(0, false), storage_entry(1, false)],
        });
        let [gradients, rows, columns, views, combine] = super::cues::pipelines(
            device,
            "edges.wgsl",
            &shader_source(SHADER),
            layouts,
            &own_layout,
            [
                "gradients",
                "integrate_rows",
                "integrate_columns",
                "views",
                "combine",
            ],
        );
        let usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC;
        let pixels = create(
            device,
            "edges: gradient pixels",
            (features.pixels() * 4).max(4),
            usage,
        );
        let integral = create(
            device,
            "edges: integral histogram",
            (features.integral_entries() * edges::ORIENTATIONS as u64 * 4).max(4),
            usage,
        );
        let own = super::buffer_group(device, "edges", &own_layout, &[&pixels, &integral]);
        Ok(EdgesKernel {
            kernel: ImageCueKernel {
                features: [gradients, rows, columns],
                views,
                combine,
                own,
                image: pixels,
                integral,
                channels: edges::ORIENTATIONS as u32,
                scoring: CueScoring::new(device, CueName::Edges, layouts),
            },
        })
    }

    /// The gradient pixels (`orientation << 16 | magnitude`) and the integral histogram
    /// of every camera, for the parity tests.
    pub fn buffers(&self) -> (&wgpu::Buffer, &wgpu::Buffer) {
        self.kernel.buffers()
    }
}

impl GpuCue for EdgesKernel {
    fn name(&self) -> CueName {
        CueName::Edges
    }

    fn view_data(&self, _region: &Region, model: Option<&Model>) -> Option<Vec<i32>> {
        Some(model?.to_vec())
    }

    fn scoring(&mut self) -> &mut CueScoring {
        &mut self.kernel.scoring
    }

    /// Gradients, then the integral histogram's rows and columns, per orientation.
    fn feature_passes(&self) -> Option<FeaturePasses<'_>> {
        Some(self.kernel.feature_passes())
    }

    fn scoring_passes(&self, _features: &FeatureKernel) -> Result<ScoringPasses<'_>, GpuError> {
        Ok(self.kernel.scoring_passes(Vec::new()))
    }
}
