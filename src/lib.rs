//! cuetrack: finds and tracks people in 3D from several calibrated, overlapping cameras.
//!
//! The crate follows the pipeline. Foundations: [`geometry`] (cameras, the person box),
//! [`rig`] (a calibrated camera set), [`synth`] (a multi-camera world with ground truth),
//! [`eval`] (CLEAR-MOT and IDF1). Per frame set: [`source`] delivers the images;
//! [`background`] and [`segment`] label foreground (with HSV bins); [`features`] keeps
//! each camera's frame state; [`occlusion`] orders targets far to near; [`cue`] holds the
//! visual cues, their scoring contract and their fusion; [`rating`] rates the cues per
//! camera with SVMs and turns the classes into fusion weights; [`detect`] scans the floor;
//! [`track`] runs the particle filters and the target lifecycle on top of them. [`gpu`]
//! runs segmentation, the colour scoring and the cues beyond colour as WGSL kernels,
//! implementing the contracts of `segment`, `features`, `cue::score`, `cue::edges`,
//! `cue::motion` and `cue::flow`. Around it: [`output`], [`bench`](mod@bench), the robot [`link`], the
//! [`gui`], [`serve`] and [`demo`]; [`node`] runs the per-camera half on camera nodes
//! that publish to the tracker over Zenoh.

pub mod background;
pub mod bench;
pub mod cue;
pub mod demo;
pub mod detect;
pub mod eval;
pub mod features;
pub mod files;
pub mod geometry;
pub mod gpu;
pub mod gui;
pub mod limits;
pub mod link;
pub mod node;
pub mod occlusion;
pub mod output;
pub mod params;
pub mod rating;
pub mod rig;
pub mod scene;
pub mod segment;
pub mod serve;
pub mod source;
mod sync;
pub mod synth;
pub mod track;
