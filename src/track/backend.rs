//! Which path runs the image work of a step: the CPU (the reference) or the GPU kernels
//! (segmentation with HSV bins and the cross-view shadow confirmation, particle scoring,
//! and the cues beyond colour where the device has f64). Either way the CPU keeps the
//! integral image, the occlusion ordering, resampling, the lifecycle and the detection
//! scan. On the GPU path a frame set's labels come back in the scoring's wait: the CPU
//! waits for the GPU once per frame set.
//!
//! `auto` takes the GPU where the adapter is a real GPU (discrete or integrated) and the
//! CPU otherwise: lavapipe, a CPU rasteriser, is slower than the CPU path. `gpu` forces the
//! GPU path on any adapter, lavapipe included.

use std::sync::Arc;

use image::RgbImage;

use crate::background::CameraBackground;
use crate::cue::CueName;
use crate::cue::score::TargetJob;
use crate::gpu::cues::{CueJob, CueLayouts, GpuCue, Submission};
use crate::gpu::edges::EdgesKernel;
use crate::gpu::features::FeatureKernel;
use crate::gpu::flow::FlowKernel;
use crate::gpu::labels::Transfers;
use crate::gpu::motion::MotionKernel;
use crate::gpu::score::Precision;
use crate::gpu::score::ScoreKernel;
use crate::gpu::segment::{CameraInput, SegmentKernel};
use crate::gpu::{GpuContext, GpuError};
use crate::segment::{Light, LocalLight, Segmentation};

use super::scorer::{CpuScorer, PlanScores, Scorer, ScorerSetup, ScoringWork, cpu_cue_means};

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
    /// The rig and the config do not fit together (an area too large for the scan grid).
    #[error("tracker config: {0}")]
    Rig(crate::params::InvalidParameter),
}

/// The GPU kernels a tracker uses, built once for its rig.
pub(crate) struct GpuStages {
    ctx: Arc<GpuContext>,
    segment: SegmentKernel,
    score: ScoreKernel,
    /// Segmentations the kernel writes into, swapped with the tracker's (no allocation
    /// per frame set).
    scratch: Vec<Segmentation>,
    /// Flat packed means of one submission, reused.
    flat: Vec<u32>,
    /// The frame state and the kernels of the cues beyond colour that run on the GPU (on
    /// devices with f64), in `CueName` order.
    features: Option<FeatureKernel>,
    cues: Vec<Box<dyn GpuCue>>,
    transfers: Transfers,
    /// Which cameras the last [`Scorer::submit_labels`] labelled, and whether its
    /// readback still needs a wait (no scoring has waited since).
    delivered: Vec<bool>,
    unwaited: bool,
}

/// Per cue on the GPU (in [`Scorer::cue_names`] order) and scored target, every
/// particle's mean score (`None`: no camera judged the target).
type GpuCueMeans = Vec<Vec<Option<Vec<u32>>>>;

impl GpuStages {
    /// The scorer for `backend`: the GPU stages, or the CPU (`cpu`, and `auto` on a CPU
    /// adapter or without one: logged).
    pub fn for_backend(
        backend: Backend,
        setup: ScorerSetup<'_>,
    ) -> Result<Box<dyn Scorer>, BackendError> {
        let ctx = match backend {
            Backend::Cpu => return Ok(Box::new(CpuScorer)),
            Backend::Gpu => crate::gpu::shared_context().map_err(BackendError::NoGpu)?,
            Backend::Auto => match crate::gpu::shared_context() {
                Ok(ctx) if ctx.is_real_gpu() => ctx,
                Ok(ctx) => {
                    tracing::info!(
                        "--backend auto: {} is not a real GPU; using the CPU path",
                        ctx.adapter
                    );
                    return Ok(Box::new(CpuScorer));
                }
                Err(e) => {
                    tracing::info!("--backend auto: {e}; using the CPU path");
                    return Ok(Box::new(CpuScorer));
                }
            },
        };
        let built = crate::gpu::scoped(&ctx.clone(), "building the GPU stages", || {
            Self::build(ctx, &setup)
        });
        match (built, backend) {
            (Ok(stages), _) => Ok(Box::new(stages)),
            (Err(e), Backend::Auto) => {
                tracing::info!("--backend auto: {e}; using the CPU path");
                Ok(Box::new(CpuScorer))
            }
            (Err(e), _) => Err(BackendError::Kernel(e)),
        }
    }

    fn build(ctx: Arc<GpuContext>, setup: &ScorerSetup<'_>) -> Result<GpuStages, GpuError> {
        let ScorerSetup {
            rig,
            background,
            floor,
            rows,
            params,
            cue,
        } = *setup;
        let inputs: Vec<CameraInput> = (0..rig.cameras().len())
            .map(|c| CameraInput {
                background: &background.cameras[c],
                shadow_floor: &floor.eligible[c],
                rows: &rows[c],
            })
            .collect();
        let mut segment = SegmentKernel::new(&ctx, &inputs, params)?;
        segment.confirm_shadows(&ctx, floor)?;
        let score = ScoreKernel::new(&ctx, rig.cameras())?;
        let wanted: Vec<CueName> = cue
            .enabled
            .iter()
            .copied()
            .filter(|c| *c != CueName::Colour)
            .collect();
        let (mut features, mut cues) = (None, Vec::<Box<dyn GpuCue>>::new());
        if !wanted.is_empty() {
            if score.precision() == Precision::F64 {
                let too_large = rig.cameras().iter().find(|c| {
                    !crate::gpu::features::full_resolution_fits(c.width_px(), c.height_px())
                });
                let why_not = crate::gpu::flow::unsupported(&ctx, &cue.flow).or_else(|| {
                    too_large.map(|c| {
                        format!(
                            "camera {}: {}x{} is past the flow kernel's 16.7 megapixels",
                            c.name(),
                            c.width_px(),
                            c.height_px()
                        )
                    })
                });
                let flow_kernel = wanted.contains(&CueName::Flow)
                    && match why_not {
                        None => true,
                        Some(why) => {
                            tracing::info!("{why}: flow scores on the CPU");
                            false
                        }
                    };
                let f = FeatureKernel::new(&ctx, &segment, flow_kernel)?;
                let layouts = CueLayouts::new(&ctx.device);
                for name in &wanted {
                    match name {
                        CueName::Edges => {
                            cues.push(Box::new(EdgesKernel::new(&ctx, &layouts, &f)?));
                        }
                        CueName::Motion => cues.push(Box::new(MotionKernel::new(
                            &ctx,
                            &layouts,
                            &f,
                            &cue.motion,
                        )?)),
                        CueName::Flow if flow_kernel => {
                            if let Some(k) = FlowKernel::new(&ctx, &layouts, &f, &cue.flow)? {
                                cues.push(Box::new(k));
                            }
                        }
                        CueName::Flow => {}
                        CueName::Colour => {}
                    }
                }
                features = Some(f);
            } else {
                tracing::info!(
                    "{}: no f64 in shaders; the cues beyond colour score on the CPU",
                    ctx.adapter
                );
            }
        }
        Ok(GpuStages {
            segment,
            score,
            scratch: vec![Segmentation::default(); rig.cameras().len()],
            flat: Vec::new(),
            features,
            cues,
            transfers: Transfers::default(),
            delivered: Vec::new(),
            unwaited: false,
            ctx,
        })
    }

    fn encode_features(&mut self, delivered: &[bool]) -> Result<(), GpuError> {
        let Some(features) = &mut self.features else {
            return Ok(());
        };
        let mut encoder = crate::gpu::encoder(&self.ctx.device, "features");
        features.encode(&self.ctx, &mut encoder, delivered)?;
        let hypotheses = self.score.hypotheses();
        let at = Submission {
            ctx: &self.ctx,
            hypotheses: &hypotheses,
            features,
        };
        for cue in &mut self.cues {
            cue.encode_features(&at, &mut encoder)?;
        }
        self.ctx.queue.submit([encoder.finish()]);
        Ok(())
    }

    /// Every job's packed means (`track::score::Means`), and per GPU cue every job's
    /// means given its references (`cue_jobs[k][job]`), one submission for all of them.
    fn submit_scoring(
        &mut self,
        jobs: &[TargetJob<'_>],
        cue_jobs: &[Vec<CueJob>],
    ) -> Result<(Vec<Vec<u32>>, GpuCueMeans), GpuError> {
        let cameras = self.segment.cameras();
        for (cue, cue_job) in self.cues.iter_mut().zip(cue_jobs) {
            cue.stage(cue_job, cameras)?;
        }
        match &self.features {
            Some(features) if !self.cues.is_empty() => {
                let mut cues: Vec<&mut dyn GpuCue> = self
                    .cues
                    .iter_mut()
                    .map(|c| &mut **c as &mut dyn GpuCue)
                    .collect();
                self.score
                    .score_with_cues(&self.ctx, jobs, &mut self.flat, &mut cues, features)?;
            }
            _ => self.score.score(&self.ctx, jobs, &mut self.flat)?,
        }
        let total: usize = jobs.iter().map(|j| j.particles.len()).sum();
        if self.flat.len() != total {
            return Err(GpuError::Readback(format!(
                "score: {} results for {total} particles",
                self.flat.len()
            )));
        }
        fn split<'a>(jobs: &[TargetJob<'_>], flat: &'a [u32]) -> Vec<&'a [u32]> {
            let mut at = 0;
            jobs.iter()
                .map(|job| {
                    let n = job.particles.len();
                    at += n;
                    &flat[at - n..at]
                })
                .collect()
        }
        let out = split(jobs, &self.flat)
            .into_iter()
            .map(<[u32]>::to_vec)
            .collect();
        let mut cue_means = Vec::with_capacity(self.cues.len());
        for cue in &mut self.cues {
            let name = cue.name();
            let flat = &cue.scoring().out;
            if flat.len() != total {
                return Err(GpuError::Readback(format!(
                    "{name}: {} results for {total} particles",
                    flat.len()
                )));
            }
            cue_means.push(
                split(jobs, flat)
                    .into_iter()
                    .map(|m| m.iter().any(|&x| x != u32::MAX).then(|| m.to_vec()))
                    .collect(),
            );
        }
        Ok((out, cue_means))
    }
}

impl Scorer for GpuStages {
    fn name(&self) -> String {
        format!("gpu: {}", self.ctx.adapter)
    }

    /// The cues beyond colour that this GPU scores.
    fn cue_names(&self) -> Vec<CueName> {
        self.cues.iter().map(|c| c.name()).collect()
    }

    /// The scoring's wait brings the labels back: one readback per frame set.
    fn labels_with_scores(&self) -> bool {
        true
    }

    /// Whether the labels [`Scorer::collect_labels`] returns are final (confirmed across
    /// views on the GPU), so that the CPU's shadow confirmation has nothing left to do.
    fn confirms_shadows(&self) -> bool {
        self.segment.confirms_shadows()
    }

    /// Camera nodes send labels, which the GPU stages do not take.
    fn takes_feeds(&self) -> bool {
        false
    }

    /// Submits the segmentation of a frame set (a camera missing from the set: `None`)
    /// and the copy of its labels into the scoring kernel, without waiting: the labels
    /// come back in the scoring's wait, or in [`Scorer::collect_labels`]' own when nothing
    /// is scored.
    fn submit_labels(
        &mut self,
        images: &[Option<RgbImage>],
        lights: &[Light],
        locals: &[Option<LocalLight>],
    ) -> Result<bool, GpuError> {
        let views: Vec<Option<&RgbImage>> = images.iter().map(|i| i.as_ref()).collect();
        let delivered: Vec<bool> = images.iter().map(Option::is_some).collect();
        let (ctx, segment, score) = (&self.ctx, &mut self.segment, &self.score);
        crate::gpu::scoped(ctx, "segmentation", || {
            segment.set_lights(ctx, lights, locals)?;
            segment.submit(ctx, &views)?;
            crate::gpu::labels::keep(ctx, segment, score, &delivered)
        })?;
        for image in images.iter().flatten() {
            let pixels = image.width() as u64 * image.height() as u64;
            self.transfers.frame_uploads += 1;
            self.transfers.frame_upload_bytes += pixels * 4;
            self.transfers.label_downloads += 1;
            self.transfers.label_download_bytes += pixels.div_ceil(4) * 4;
        }
        self.delivered = delivered;
        self.unwaited = true;
        Ok(true)
    }

    /// The labels of the last [`Scorer::submit_labels`] into `segs` (cameras not in that
    /// frame set: `None`), waiting for the GPU only if no scoring has waited since.
    fn collect_labels(&mut self, segs: &mut [Option<Segmentation>]) -> Result<bool, GpuError> {
        if self.unwaited {
            crate::gpu::scoped(&self.ctx.clone(), "segmentation", || self.ctx.wait())?;
            self.transfers.readbacks += 1;
            self.unwaited = false;
        }
        let (ctx, segment, scratch) = (&self.ctx, &mut self.segment, &mut self.scratch);
        crate::gpu::scoped(ctx, "segmentation", || segment.collect(scratch))?;
        for ((slot, scratch), &delivered) in
            segs.iter_mut().zip(&mut self.scratch).zip(&self.delivered)
        {
            if !delivered {
                *slot = None;
                continue;
            }
            let mut seg = slot.take().unwrap_or_default();
            std::mem::swap(&mut seg, scratch);
            *slot = Some(seg);
        }
        Ok(true)
    }

    /// The frame state and the GPU cues' feature images of a frame set, from the frames
    /// the segmentation uploaded (`delivered[c]`: camera `c` is in the set). Submitted
    /// without waiting: the scoring submission comes after it in the queue.
    fn prepare_features(&mut self, delivered: &[bool]) -> Result<(), GpuError> {
        let ctx = self.ctx.clone();
        crate::gpu::scoped(&ctx, "cue features", || self.encode_features(delivered))
    }

    /// What a target's view sends cue `k` (of [`Scorer::cue_names`]) as its reference.
    fn cue_view_data(
        &self,
        k: usize,
        region: &crate::occlusion::Region,
        model: Option<&crate::cue::Model>,
    ) -> Option<Vec<i32>> {
        self.cues[k].view_data(region, model)
    }

    /// Colour and the cues [`Scorer::cue_names`] in one submission for every job; the
    /// other cues on the CPU, from their references.
    fn score(&mut self, work: &ScoringWork<'_>) -> Result<PlanScores, GpuError> {
        if work.jobs.is_empty() {
            return Ok((Vec::new(), Vec::new()));
        }
        let ctx = self.ctx.clone();
        let scored = crate::gpu::scoped(&ctx, "scoring", || {
            self.submit_scoring(work.jobs, work.cue_jobs)
        });
        // The kernel waits only when it has particles to score.
        if scored.is_ok() && work.jobs.iter().any(|j| !j.particles.is_empty()) {
            self.transfers.readbacks += 1;
            self.unwaited = false;
        }
        let (means, gpu_means) = scored?;
        let mut cue_means = cpu_cue_means(work);
        for (name, per_job) in self.cue_names().iter().zip(gpu_means) {
            let q = work.cues.iter().position(|c| c.name() == *name);
            for (m, gpu) in cue_means.iter_mut().zip(per_job) {
                if let Some(q) = q {
                    m[q] = gpu;
                }
            }
        }
        Ok((means, cue_means))
    }

    /// Everything that crossed the bus since the stages were built.
    fn transfers(&self) -> Option<Transfers> {
        Some(self.transfers)
    }

    /// The GPU's own time per kernel pass of the last scoring submission (empty without
    /// timestamp queries).
    fn rebuilt(&self, setup: ScorerSetup<'_>) -> Result<Box<dyn Scorer>, BackendError> {
        let label = self.name();
        let scorer = GpuStages::for_backend(Backend::Gpu, setup)?;
        tracing::info!("background replaced ({label})");
        Ok(scorer)
    }

    fn write_background(
        &mut self,
        c: usize,
        background: &CameraBackground,
    ) -> Result<(), GpuError> {
        let (ctx, segment) = (&self.ctx, &mut self.segment);
        crate::gpu::scoped(ctx, "background upkeep", || {
            segment.write_background(ctx, c, background)
        })
    }

    fn kernel_ms(&self) -> Vec<(&'static str, f64)> {
        let mut times = self.segment.last_gpu_ms.clone();
        times.extend_from_slice(&self.score.last_gpu_ms);
        times
    }
}
