//! The cue layer: what the tracker and the GPU kernels agree on when they score a
//! hypothesis. It sits below both `track` and `gpu`.
//!
//! - [`score`]: the scoring contract, hypothesis jobs ([`score::TargetJob`]), views,
//!   excluded spans and the integer means that come back per particle;
//! - [`colour`]: the paper's colour cue, 10x10 hue-saturation histograms compared by the
//!   Bhattacharyya coefficient.

pub mod colour;
pub mod score;
