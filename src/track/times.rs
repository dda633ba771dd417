//! What a step reports of its own cost: milliseconds per stage.

use std::time::Instant;

use serde::Serialize;

use crate::cue::CueName;

/// Milliseconds per stage of one step. A cue's stage is its feature images (after
/// segmentation) and its references (per target and camera, before scoring); the scoring
/// of the hypotheses, all cues in one pass, is part of `filters`, and the time `filters`
/// reports excludes the cues' references.
#[derive(Debug, Clone, Copy, Default)]
pub struct StageTimes {
    pub segment: f64,
    pub occlusion: f64,
    pub filters: f64,
    pub resample: f64,
    pub lifecycle: f64,
    pub detect: f64,
    /// The shared frame state (grey pyramids), when a cue beyond colour is in use.
    pub features: f64,
    pub edges: f64,
    pub motion: f64,
    pub flow: f64,
    /// The online rating of the cues (adaptive fusion).
    pub rating: f64,
    /// Keeping the background model up to date (and the GPU's copy of it).
    pub background: f64,
}

impl StageTimes {
    pub const NAMES: [&'static str; 12] = [
        "segment",
        "occlusion",
        "filters",
        "resample",
        "lifecycle",
        "detect",
        "features",
        "edges",
        "motion",
        "flow",
        "rating",
        "background",
    ];

    /// The stages that only cues beyond colour have: the shared frame state and each cue's
    /// own stage.
    pub const CUE_STAGES: [&'static str; 4] = ["features", "edges", "motion", "flow"];

    pub fn values(&self) -> [f64; 12] {
        [
            self.segment,
            self.occlusion,
            self.filters,
            self.resample,
            self.lifecycle,
            self.detect,
            self.features,
            self.edges,
            self.motion,
            self.flow,
            self.rating,
            self.background,
        ]
    }

    pub fn total(&self) -> f64 {
        self.values().iter().sum()
    }

    /// Adds to a cue's own stage: its feature images and its references (colour's is
    /// `segment`).
    pub(super) fn add_cue(&mut self, cue: CueName, ms: f64) {
        match cue {
            CueName::Colour => self.segment += ms,
            CueName::Edges => self.edges += ms,
            CueName::Motion => self.motion += ms,
            CueName::Flow => self.flow += ms,
        }
    }
}

impl Serialize for StageTimes {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut map = serializer.serialize_map(Some(Self::NAMES.len()))?;
        for (name, value) in Self::NAMES.iter().zip(self.values()) {
            map.serialize_entry(name, &value)?;
        }
        map.end()
    }
}

pub(super) fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}
