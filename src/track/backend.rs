//! Which path runs the image work of a step: the CPU (the reference) or the GPU kernels
//! (segmentation with HSV bins, and particle scoring). Either way the CPU keeps the shadow
//! confirmation, the integral image, the occlusion ordering, resampling, the lifecycle and
//! the detection scan.
//!
//! `auto` takes the GPU where the adapter is a real GPU (discrete or integrated) and the
//! CPU otherwise: lavapipe, a CPU rasteriser, is slower than the CPU path. `gpu` forces the
//! GPU path on any adapter, lavapipe included.

use std::sync::Arc;

use image::RgbImage;

use crate::background::BackgroundModel;
use crate::cue::score::TargetJob;
use crate::gpu::score::ScoreKernel;
use crate::gpu::segment::{CameraInput, SegmentKernel};
use crate::gpu::{GpuContext, GpuError};
use crate::rig::Rig;
use crate::segment::{SegmentParams, Segmentation};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    #[default]
    Cpu,
    Gpu,
    Auto,
}

impl std::str::FromStr for Backend {
    type Err = String;
    fn from_str(s: &str) -> Result<Backend, String> {
        match s {
            "cpu" => Ok(Backend::Cpu),
            "gpu" => Ok(Backend::Gpu),
            "auto" => Ok(Backend::Auto),
            other => Err(format!("backend {other:?}: expected cpu, gpu or auto")),
        }
    }
}

/// Why the GPU path could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    #[error("--backend gpu: {0}")]
    NoGpu(GpuError),
    #[error("--backend gpu: {0}")]
    Kernel(#[from] GpuError),
}

/// The GPU kernels a tracker uses, built once for its rig.
pub(crate) struct GpuStages {
    pub ctx: Arc<GpuContext>,
    segment: SegmentKernel,
    score: ScoreKernel,
    /// Segmentations the kernel writes into, swapped with the tracker's (no allocation
    /// per frame set).
    scratch: Vec<Segmentation>,
    /// Flat packed means of one submission, reused.
    flat: Vec<u32>,
}

impl GpuStages {
    /// The GPU stages for `backend`, or `None` for the CPU path (`auto` on a CPU adapter,
    /// or without one: logged).
    pub fn for_backend(
        backend: Backend,
        rig: &Rig,
        background: &BackgroundModel,
        floor: &[Vec<bool>],
        rows: &[Vec<(u32, u32)>],
        params: &SegmentParams,
    ) -> Result<Option<GpuStages>, BackendError> {
        let ctx = match backend {
            Backend::Cpu => return Ok(None),
            Backend::Gpu => crate::gpu::shared_context().map_err(BackendError::NoGpu)?,
            Backend::Auto => match crate::gpu::shared_context() {
                Ok(ctx) if ctx.is_real_gpu() => ctx,
                Ok(ctx) => {
                    tracing::info!(
                        "--backend auto: {} is not a real GPU; using the CPU path",
                        ctx.adapter
                    );
                    return Ok(None);
                }
                Err(e) => {
                    tracing::info!("--backend auto: {e}; using the CPU path");
                    return Ok(None);
                }
            },
        };
        let inputs: Vec<CameraInput> = (0..rig.cameras().len())
            .map(|c| CameraInput {
                background: &background.cameras[c],
                shadow_floor: &floor[c],
                rows: &rows[c],
            })
            .collect();
        let segment = SegmentKernel::new(&ctx, &inputs, params)?;
        let score = ScoreKernel::new(&ctx, rig.cameras())?;
        Ok(Some(GpuStages {
            segment,
            score,
            scratch: vec![Segmentation::default(); rig.cameras().len()],
            flat: Vec::new(),
            ctx,
        }))
    }

    /// Labels every camera's image into `segs` (a camera missing from the set: `None`).
    pub fn label(
        &mut self,
        images: &[Option<RgbImage>],
        segs: &mut [Option<Segmentation>],
    ) -> Result<(), GpuError> {
        let views: Vec<Option<&RgbImage>> = images.iter().map(|i| i.as_ref()).collect();
        self.segment.label(&self.ctx, &views, &mut self.scratch)?;
        for ((slot, scratch), image) in segs.iter_mut().zip(&mut self.scratch).zip(images) {
            if image.is_none() {
                *slot = None;
                continue;
            }
            let mut seg = slot.take().unwrap_or_default();
            std::mem::swap(&mut seg, scratch);
            *slot = Some(seg);
        }
        Ok(())
    }

    /// The final labels (after shadow confirmation), for scoring.
    pub fn upload_labels(&self, segs: &[Option<Segmentation>]) -> Result<(), GpuError> {
        self.score.upload_labels(&self.ctx, segs)
    }

    /// Every job's packed means (`track::score::Means`), one submission for all of them.
    pub fn score(&mut self, jobs: &[TargetJob<'_>]) -> Result<Vec<Vec<u32>>, GpuError> {
        self.score.score(&self.ctx, jobs, &mut self.flat)?;
        let total: usize = jobs.iter().map(|j| j.particles.len()).sum();
        if self.flat.len() != total {
            return Err(GpuError::Readback(format!(
                "score: {} results for {total} particles",
                self.flat.len()
            )));
        }
        let mut out = Vec::with_capacity(jobs.len());
        let mut at = 0;
        for job in jobs {
            let n = job.particles.len();
            out.push(self.flat[at..at + n].to_vec());
            at += n;
        }
        Ok(out)
    }

    /// The GPU's own time per kernel pass of the last scoring submission (empty without
    /// timestamp queries).
    pub fn last_gpu_ms(&self) -> Vec<(&'static str, f64)> {
        let mut times = self.segment.last_gpu_ms.clone();
        times.extend_from_slice(&self.score.last_gpu_ms);
        times
    }
}
