//! The scoring kernel's debug run (the parity tests): besides the means, every region the
//! GPU projected and every per-camera integer score, read back through buffers made per
//! call.

use super::super::{GpuError, create, read_pod};
use super::layout::{RegionUniform, to_region};
use crate::cue::colour;
use crate::occlusion::Region;

/// What a debug run reads back besides the means: per particle (all targets in order) and
/// camera, the region the GPU projected and its integer score.
#[derive(Debug, Clone, Default)]
pub struct ScoreDebug {
    pub regions: Vec<Vec<Option<Region>>>,
    pub scores: Vec<Vec<colour::Score>>,
}

/// The per-call readbacks of a debug run: regions and per-camera scores.
pub(super) struct DebugReadback {
    regions: wgpu::Buffer,
    scores: wgpu::Buffer,
}

impl DebugReadback {
    /// Makes the readbacks for `views_n` particle-camera pairs and encodes the copies of
    /// the kernel's `regions` and `scores` into them.
    pub(super) fn encode(
        device: &wgpu::Device,
        encoder: &mut wgpu::CommandEncoder,
        regions_buffer: &wgpu::Buffer,
        scores_buffer: &wgpu::Buffer,
        views_n: u64,
    ) -> DebugReadback {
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
            regions_buffer,
            0,
            &regions,
            0,
            Some(views_n * std::mem::size_of::<RegionUniform>() as u64),
        );
        encoder.copy_buffer_to_buffer(scores_buffer, 0, &scores, 0, Some(views_n * 16));
        DebugReadback { regions, scores }
    }

    /// Asks for both back (after the submission).
    pub(super) fn map(&self) {
        self.regions
            .slice(..)
            .map_async(wgpu::MapMode::Read, |_| {});
        self.scores.slice(..).map_async(wgpu::MapMode::Read, |_| {});
    }

    /// After the wait: per particle its regions and scores in every camera, into `debug`.
    pub(super) fn read(
        &self,
        debug: &mut ScoreDebug,
        particles: usize,
        cameras: usize,
    ) -> Result<(), GpuError> {
        let regions: Vec<RegionUniform> = read_pod(&self.regions)?;
        let scores: Vec<[u32; 4]> = read_pod(&self.scores)?;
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
        Ok(())
    }
}
