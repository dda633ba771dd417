//! cuetrack: finds and tracks people in 3D from several calibrated, overlapping cameras.
//!
//! The crate follows the pipeline: [`geometry`] (cameras, the person box) and [`rig`]
//! (a calibrated camera set) are the foundation; [`synth`] renders a multi-camera world
//! with known ground truth; [`eval`] scores tracks against it with CLEAR-MOT and IDF1.

pub mod background;
pub mod bench;
pub mod cue;
pub mod demo;
pub mod detect;
pub mod eval;
pub mod features;
pub mod geometry;
pub mod gpu;
pub mod gui;
pub mod link;
pub mod occlusion;
pub mod output;
pub mod rig;
pub mod segment;
pub mod serve;
pub mod source;
mod sync;
pub mod synth;
pub mod track;
