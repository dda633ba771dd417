//! Keeping the labels on the GPU between segmentation and scoring. The segmentation kernel
//! confirms shadows across views itself, so its labels are final: for scoring they are
//! copied GPU to GPU into the scoring kernel's label buffer, and no label goes back up.
//! They also come back to the CPU (the detection scan and the integral image run there),
//! in the same wait as the scores: one readback per frame set. [`Transfers`] counts what
//! crosses the bus.

use super::score::ScoreKernel;
use super::segment::SegmentKernel;
use super::{GpuContext, GpuError};

/// What crossed the bus between the CPU and the GPU, in buffer writes and readbacks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Transfers {
    /// Frames uploaded (one per delivering camera and frame set) and their bytes.
    pub frame_uploads: u64,
    pub frame_upload_bytes: u64,
    /// Label readbacks (one per delivering camera and frame set) and their bytes.
    pub label_downloads: u64,
    pub label_download_bytes: u64,
    /// Times the CPU waited for the GPU to hand results back (labels, scores or both).
    pub readbacks: u64,
}

/// Gives the scoring kernel this frame set's labels: per delivering camera
/// (`delivered[c]`) a GPU-to-GPU copy of the segmentation kernel's labels. Submitted
/// without waiting, after the segmentation's submission.
pub fn keep(
    ctx: &GpuContext,
    segment: &SegmentKernel,
    score: &ScoreKernel,
    delivered: &[bool],
) -> Result<(), GpuError> {
    let slots = score.label_slots();
    if delivered.len() != slots.len() || segment.cameras() != slots.len() {
        return Err(GpuError::Input {
            what: "frame set",
            got: format!("{} cameras", delivered.len()),
            why: "one entry per camera the kernels were built for",
        });
    }
    let mut encoder = super::encoder(&ctx.device, "labels");
    for (c, _) in delivered.iter().enumerate().filter(|(_, d)| **d) {
        let (first, w, h) = slots[c];
        if segment.size(c) != (w, h) {
            return Err(GpuError::Input {
                what: "segmentation",
                got: format!("camera {c}: {:?}", segment.size(c)),
                why: "not the scoring kernel's image size",
            });
        }
        let words = (w as u64 * h as u64).div_ceil(4);
        encoder.copy_buffer_to_buffer(
            segment.labels(c),
            0,
            score.labels_buffer(),
            first * 4,
            Some(words * 4),
        );
    }
    ctx.queue.submit([encoder.finish()]);
    Ok(())
}
