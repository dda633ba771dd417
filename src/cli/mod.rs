//! The subcommands, one module each; `main.rs` holds the command tree and dispatches.

pub(crate) mod bench;
pub(crate) mod common;
pub(crate) mod cues;
pub(crate) mod eval;
pub(crate) mod node;
pub(crate) mod rig;
pub(crate) mod run;
pub(crate) mod serve;
pub(crate) mod synth;
