//! Flags and helpers several commands share.

use anyhow::Result;
use clap::ValueEnum;

use cuetrack::cue::CueName;
use cuetrack::track::{self};

#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum Fusion {
    Adaptive,
    Fixed,
}

impl Fusion {
    pub(crate) fn adaptive(self) -> bool {
        matches!(self, Fusion::Adaptive)
    }
}

/// `--cues`: a comma-separated cue list.
#[derive(Debug, Clone)]
pub(crate) struct CueList(pub(crate) Vec<CueName>);

pub(crate) fn parse_cues(s: &str) -> Result<CueList, String> {
    cuetrack::cue::parse_list(s).map(CueList)
}

pub(crate) fn parse_scale(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v > 0.0 && v <= 1.0 => Ok(v),
        _ => Err(format!("{s:?}: expected a number in (0, 1]")),
    }
}

pub(crate) fn parse_xy(s: &str) -> Result<[f64; 2], String> {
    let parts: Vec<&str> = s.split(',').collect();
    let [x, y] = parts.as_slice() else {
        return Err(format!("{s:?}: expected x,y in metres"));
    };
    let num = |t: &str| {
        t.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{s:?}: {t:?} is not a number"))
    };
    Ok([num(x)?, num(y)?])
}

/// Which implementation runs the image work of the per-frame step (segmentation, HSV,
/// particle scoring): `cpu`, `gpu` (any adapter, lavapipe included) or `auto` (the GPU
/// when the adapter is a real GPU, else the CPU).
#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum Backend {
    Cpu,
    Gpu,
    Auto,
}

impl From<Backend> for track::Backend {
    fn from(b: Backend) -> track::Backend {
        match b {
            Backend::Cpu => track::Backend::Cpu,
            Backend::Gpu => track::Backend::Gpu,
            Backend::Auto => track::Backend::Auto,
        }
    }
}
