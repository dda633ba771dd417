//! The detection scan's parameters (`[detect]` of a tracker config).

use crate::params::Range;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectParams {
    /// Floor grid spacing.
    pub cell_m: f64,
    /// Mean occupancy over the unoccluded cameras that a detection needs (the paper asks
    /// 70% of its projected box in each; docs/DESIGN.md, "Why 0.4", says why this is lower
    /// here).
    pub min_occupancy: f64,
    /// Occupancy that each unoccluded camera must reach on its own.
    pub min_camera_occupancy: f64,
    /// Paper: a target must be seen by at least 2 cameras. Not read from the config file:
    /// the tracker sets it to [`crate::track::TrackerConfig::min_views`].
    #[serde(skip)]
    pub min_cameras: usize,
    /// A person is tall: a detection becomes a target only where the top band of its box
    /// (from 1.35 m up: head and shoulders) is at least this full, on average over the
    /// cameras that see it unoccluded. An object put down (a box, a chair, a cabinet
    /// lower than 1.35 m) fills the lower bands, not this. 0 turns it off.
    pub min_top_occupancy: f64,
    /// Light is not a person: after the first second, a detection becomes a target only
    /// where at most this share of its foreground (away from the targets' boxes, in
    /// each camera that sees it unoccluded) is the background behind it scaled by one
    /// factor ([`crate::segment::light::lit_share`]): the pool of a lamp switched on a
    /// moment ago, before its light is followed. On the built-in lamp scenes people
    /// measured at most 0.65 in any camera as they were registered, lamps' pools 0.8-0.9
    /// in their best (a person tracked under a lamp later scored 0.92 in a view where
    /// their box was mostly lit floor, and under 0.4 in another). It is also the bar of
    /// [`crate::track::TrackerConfig::lit_frames`] for tracked targets. 0.5 to 1; 1 turns
    /// it off.
    pub max_lit_share: f64,
    /// A lamp's pool does not turn into a person from one frame set to the next: a
    /// detection within `confirm_radius_m` (top level) of one refused as light in the frame
    /// set before is refused while its share is above this (the share of a pool beside
    /// people wavers as they move). 1: as `max_lit_share` alone.
    pub held_lit_share: f64,
    /// Detections closer than this to a stronger one are suppressed.
    pub nms_radius_m: f64,
    /// Cells closer than this to an existing target are not scanned.
    pub exclusion_radius_m: f64,
    /// Passing cells within this radius of a peak refine its position.
    pub refine_radius_m: f64,
    /// A tracked target explains the foreground within its silhouette widened by this
    /// fraction of its width on each side: arms, a stride and loose clothes reach past the
    /// 0.2 x 0.3 m box, and between two close companions that unexplained foreground can
    /// fill a ghost's box. Only the foreground is explained: which cameras can judge a
    /// cell (at most 30% of it under known silhouettes) does not change, so the margin can
    /// only remove detections, never let one through. 0 turns it off.
    pub cover_margin: f64,
    /// The most floor cells the scan grid may have (each holds its box's region in every
    /// camera): a tracking area too large for the cell size is refused, not allocated.
    pub max_cells: u64,
    /// A grid of more cells than this is scanned coarse to fine: first on cells twice
    /// the size with both occupancy thresholds lowered to `coarse_fraction` of theirs,
    /// then at `cell_m` only within one coarse cell of a coarse cell that passed; the
    /// other cells are not scored (0).
    /// The default, 10,000, is a 10 x 10 m area at 0.1 m: rooms are scanned whole.
    pub coarse_above_cells: u64,
    /// See `coarse_above_cells`.
    pub coarse_fraction: f64,
}

/// The default cap on the scan grid: a 100 x 100 m hall at 0.1 m cells.
pub const DEFAULT_MAX_CELLS: u64 = 1_000_000;

impl Default for DetectParams {
    fn default() -> Self {
        DetectParams {
            cell_m: 0.1,
            min_occupancy: 0.4,
            min_camera_occupancy: 0.25,
            min_top_occupancy: 0.35,
            max_lit_share: 0.75,
            held_lit_share: 0.6,
            min_cameras: 2,
            nms_radius_m: 0.4,
            exclusion_radius_m: 0.5,
            refine_radius_m: 0.25,
            cover_margin: 0.5,
            max_cells: DEFAULT_MAX_CELLS,
            coarse_above_cells: 10_000,
            coarse_fraction: 0.6,
        }
    }
}

impl DetectParams {
    /// The range of each field (`[detect]`).
    pub const RANGES: &'static [(&'static str, Range)] = &[
        ("cell_m", Range::closed(0.01, 10.0)),
        ("min_occupancy", Range::FRACTION),
        ("min_camera_occupancy", Range::UNIT),
        ("min_top_occupancy", Range::UNIT),
        // At most half a box's foreground under one light is what a person shows; a bar
        // that low would refuse people, and remove them as light once tracked.
        ("max_lit_share", Range::closed(0.5, 1.0)),
        ("held_lit_share", Range::UNIT),
        ("nms_radius_m", Range::above(0.0, 10.0)),
        ("exclusion_radius_m", Range::closed(0.0, 10.0)),
        ("refine_radius_m", Range::closed(0.0, 2.0)),
        ("cover_margin", Range::closed(0.0, 2.0)),
        ("max_cells", Range::closed(1.0, 1e9)),
        ("coarse_above_cells", Range::closed(0.0, 1e9)),
        ("coarse_fraction", Range::UNIT),
    ];
}
