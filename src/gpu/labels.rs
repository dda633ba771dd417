//! Keeping the labels on the GPU between segmentation and scoring. The segmentation kernel
//! confirms shadows across views itself, so its labels are final: they come back to the
//! CPU once (the detection scan and the integral image run there) and, for scoring, are
//! copied GPU to GPU into the scoring kernel's label buffer; no label goes back up.
//! [`Transfers`] counts what crosses the bus.

use super::score::ScoreKernel;
use super::segment::SegmentKernel;
use super::{GpuContext, GpuError};
use crate::segment::Segmentation;

/// What crossed the bus between the CPU and the GPU, in buffer writes and readbacks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Transfers {
    /// Frames uploaded (one per delivering camera and frame set) and their bytes.
    pub frame_uploads: u64,
    pub frame_upload_bytes: u64,
    /// Label readbacks (one per delivering camera and frame set) and their bytes.
    pub label_downloads: u64,
    pub label_download_bytes: u64,
}

/// Gives the scoring kernel this frame set's labels: per delivering camera (`segs[c]` is
/// `Some`, the CPU's copy of what the segmentation kernel returned) a GPU-to-GPU copy of
/// the segmentation kernel's labels. Submitted without waiting.
pub fn keep(
    ctx: &GpuContext,
    segment: &SegmentKernel,
    score: &ScoreKernel,
    segs: &[Option<Segmentation>],
) -> Result<(), GpuError> {
    let slots = score.label_slots();
    if segs.len() != slots.len() || segment.cameras() != slots.len() {
        return Err(GpuError::Input {
            what: "segmentations",
            got: format!("{} cameras", segs.len()),
            why: "one entry per camera the kernels were built for",
        });
    }
    let mut encoder = ctx
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("labels"),
        });
    for (c, seg) in segs.iter().enumerate() {
        let Some(seg) = seg else { continue };
        let (first, w, h) = slots[c];
        let n = w as usize * h as usize;
        if seg.width_px != w || seg.height_px != h || seg.labels.len() != n {
            return Err(GpuError::Input {
                what: "segmentation",
                got: format!("camera {c}: {}x{}", seg.width_px, seg.height_px),
                why: "not the camera's image size",
            });
        }
        let words = (n as u64).div_ceil(4);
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
