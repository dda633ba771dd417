//! What the GUI shows, built from the tracker once per frame set: the scene (cameras,
//! tracking area, robot; fixed for a run) and the frame view (targets with their projected
//! boxes per camera and trails, the occupancy map, timings).
//!
//! Units: metres in the world frame (z up, floor at 0), pixels in each camera's image (u
//! right, v down, origin at the top-left corner), milliseconds for timings.

use std::collections::{BTreeMap, VecDeque};

use glam::DVec2;
use serde::Serialize;

use crate::detect::{DetectionGrid, OccupancyMap};
use crate::geometry::BoxRegion;
use crate::rig::Rig;
use crate::track::{Input, StageTimes, StepReport, Tracker};

/// Positions kept per target for its trail (6 s at 25 fps).
pub const TRAIL_POINTS: usize = 150;
/// A camera's frustum is drawn this far from its centre in the 3D view.
const FRUSTUM_DEPTH_M: f64 = 0.8;

/// The fixed part of the scene.
#[derive(Debug, Clone, Serialize)]
pub struct SceneView {
    pub cameras: Vec<CameraView>,
    pub area_m: Vec<[f64; 2]>,
    pub robot_m: [f64; 2],
    pub radius_m: f64,
    /// The person box: width (x), depth (y), height, metres.
    pub shape_m: [f64; 3],
    pub grid: GridView,
}

#[derive(Debug, Clone, Serialize)]
pub struct CameraView {
    pub name: String,
    pub width_px: u32,
    pub height_px: u32,
    pub centre_m: [f64; 3],
    /// The image corners (top-left, top-right, bottom-right, bottom-left) pushed out to
    /// `FRUSTUM_DEPTH_M` along their rays.
    pub frustum_m: [[f64; 3]; 4],
}

#[derive(Debug, Clone, Serialize)]
pub struct GridView {
    pub origin_m: [f64; 2],
    pub cell_m: f64,
    pub cols: usize,
    pub rows: usize,
}

impl SceneView {
    pub fn new(
        rig: &Rig,
        grid: &DetectionGrid,
        shape_m: [f64; 3],
        robot_m: DVec2,
        radius_m: f64,
    ) -> Self {
        let cameras = rig
            .cameras()
            .iter()
            .map(|c| {
                let (w, h) = (c.width_px() as f64, c.height_px() as f64);
                let corner = |u: f64, v: f64| {
                    let (origin, dir) = c.ray(DVec2::new(u, v));
                    (origin + dir.normalize_or_zero() * FRUSTUM_DEPTH_M).to_array()
                };
                CameraView {
                    name: c.name().to_string(),
                    width_px: c.width_px(),
                    height_px: c.height_px(),
                    centre_m: c.centre_m().to_array(),
                    frustum_m: [
                        corner(0.0, 0.0),
                        corner(w, 0.0),
                        corner(w, h),
                        corner(0.0, h),
                    ],
                }
            })
            .collect();
        SceneView {
            cameras,
            area_m: rig.area().vertex_pairs_m(),
            robot_m: robot_m.to_array(),
            radius_m,
            shape_m,
            grid: GridView {
                origin_m: grid.origin_m.to_array(),
                cell_m: grid.cell_m,
                cols: grid.cols,
                rows: grid.rows,
            },
        }
    }
}

/// One frame set as the GUI shows it.
#[derive(Debug, Clone, Default, Serialize)]
pub struct FrameView {
    pub frame: u64,
    #[serde(serialize_with = "crate::link::protocol::microseconds")]
    pub timestamp_s: f64,
    /// Frame sets per second over the last second or so (wall clock).
    pub fps: f64,
    pub stage_ms: BTreeMap<&'static str, f64>,
    /// The cues in use and their configured fusion weights.
    pub cue_weights: BTreeMap<&'static str, f64>,
    /// With adaptive fusion, per rig camera (in rig order) and cue: the class of its
    /// latest rating and the weight it has now (0: dropped there). Empty without.
    pub cue_ratings: Vec<BTreeMap<&'static str, crate::rating::CueWeight>>,
    /// Every cue is dropped in every camera: the targets coast.
    pub all_cues_dropped: bool,
    /// Per rig camera: whether it delivered a frame to this set.
    pub cameras_live: Vec<bool>,
    /// Per rig camera without a frame in this set: why, where the source said.
    pub cameras_missing: Vec<Option<String>>,
    /// Per rig camera (in rig order): its health (state, why, and its figures).
    pub camera_health: Vec<crate::track::CameraHealth>,
    pub targets: Vec<TargetView>,
    /// Where new people were registered this frame set.
    pub detections_m: Vec<[f64; 2]>,
    pub occupancy: OccupancyView,
    /// The scene's ground truth and the live metrics, where `serve` was given the truth.
    pub truth: Option<super::truth::TruthView>,
}

#[derive(Debug, Clone, Serialize)]
pub struct TargetView {
    pub id: u64,
    pub position_m: [f64; 3],
    pub velocity_m_s: [f64; 3],
    /// Per rig camera: the projected box `[u0, v0, u1, v1]` (clipped to the image), or
    /// `None` where the box misses the image.
    pub boxes_px: Vec<Option<[f32; 4]>>,
    /// Per rig camera: unoccluded there (at least 70% uncovered by nearer targets).
    pub visible: Vec<bool>,
    /// Recent floor positions, oldest first.
    pub trail_m: Vec<[f32; 2]>,
    /// Best particle likelihood this frame set (0 while coasting).
    pub likelihood: f64,
    /// The best particle's mean Bhattacharyya coefficient (colour) in [0, 1] and the
    /// fraction of its boxes that is foreground in [0, 1].
    pub bhattacharyya: f32,
    pub fill: f32,
    /// Foreground only this target explains, in its best visible camera, in [0, 1].
    pub support: f64,
    pub coasting: bool,
    /// Per cue in use, the best particle's mean score over its cameras in [0, 1]; a cue that
    /// could not judge the target this frame set is left out.
    pub cue_scores: BTreeMap<&'static str, f32>,
}

/// The occupancy map in percent (0-100) per grid cell, row-major; -1 where the cell was
/// not scored (outside the area, too few cameras, next to a tracked target).
#[derive(Debug, Clone, Default, Serialize)]
pub struct OccupancyView {
    pub cols: usize,
    pub rows: usize,
    pub percent: Vec<i8>,
}

impl From<&OccupancyMap> for OccupancyView {
    fn from(map: &OccupancyMap) -> Self {
        OccupancyView {
            cols: map.cols,
            rows: map.rows,
            percent: map
                .values
                .iter()
                .map(|&v| {
                    if v < 0.0 {
                        -1
                    } else {
                        (v.clamp(0.0, 1.0) * 100.0).round() as i8
                    }
                })
                .collect(),
        }
    }
}

/// Builds frame views, keeping the trails and the frame rate between frame sets.
#[derive(Debug, Default)]
pub struct ViewBuilder {
    trails: BTreeMap<u64, VecDeque<[f32; 2]>>,
    /// Wall-clock times of recent frame sets, seconds.
    recent_s: VecDeque<f64>,
}

/// A target's box in every camera of `rig`, clipped to the image, in pixels (`None` where
/// it does not project into the image).
fn boxes_px(rig: &crate::rig::Rig, t: &crate::track::Target) -> Vec<Option<[f32; 4]>> {
    rig.cameras()
        .iter()
        .map(|c| match t.shape.project(c, t.position_m) {
            BoxRegion::InImage { clipped, .. } => Some([
                clipped.u0 as f32,
                clipped.v0 as f32,
                clipped.u1 as f32,
                clipped.v1 as f32,
            ]),
            _ => None,
        })
        .collect()
}

impl ViewBuilder {
    /// The view of the frame set `set` that `tracker` has just stepped through (`report`
    /// is what the step returned); `now_s` is the wall clock, seconds.
    pub fn build(
        &mut self,
        tracker: &Tracker,
        set: &Input,
        report: &StepReport,
        now_s: f64,
    ) -> FrameView {
        self.recent_s.push_back(now_s);
        while self.recent_s.len() > 2 && now_s - self.recent_s[0] > 1.0 {
            self.recent_s.pop_front();
        }
        let fps = match (self.recent_s.front(), self.recent_s.len()) {
            (Some(&first), n) if n >= 2 && now_s > first => (n - 1) as f64 / (now_s - first),
            _ => 0.0,
        };
        let rig = tracker.rig();
        let mut targets = Vec::new();
        let mut alive = Vec::new();
        for t in tracker.reported_targets() {
            alive.push(t.id);
            let trail = self.trails.entry(t.id).or_default();
            trail.push_back([t.position_m.x as f32, t.position_m.y as f32]);
            if trail.len() > TRAIL_POINTS {
                trail.pop_front();
            }
            let boxes_px = boxes_px(rig, t);
            targets.push(TargetView {
                id: t.id,
                position_m: t.position_m.to_array(),
                velocity_m_s: t.velocity_m_s.to_array(),
                boxes_px,
                visible: t.visible.clone(),
                trail_m: trail.iter().copied().collect(),
                likelihood: t.likelihood,
                bhattacharyya: t.bhattacharyya,
                fill: t.fill,
                support: t.support,
                coasting: t.is_coasting(),
                cue_scores: t.cue_scores.iter().map(|(c, s)| (c.as_str(), *s)).collect(),
            });
        }
        self.trails.retain(|id, _| alive.contains(id));
        let mut stage = BTreeMap::new();
        for (name, ms) in StageTimes::NAMES.into_iter().zip(report.stage_ms.values()) {
            // The cues' stages only where cues beyond colour are in use, the rating only
            // with adaptive fusion.
            if !(StageTimes::CUE_STAGES.contains(&name) || name == "rating") || ms > 0.0 {
                stage.insert(name, ms);
            }
        }
        stage.insert("total", report.stage_ms.total());
        FrameView {
            frame: set.index(),
            timestamp_s: set.timestamp_s(),
            fps,
            stage_ms: stage,
            cue_weights: tracker
                .cue_weights()
                .into_iter()
                .map(|(c, w)| (c.as_str(), w))
                .collect(),
            camera_health: tracker.camera_health(),
            cue_ratings: tracker
                .ratings()
                .into_iter()
                .map(|cues| {
                    cues.into_iter()
                        .map(|r| {
                            let weight = crate::rating::CueWeight {
                                class: r.class,
                                weight: r.weight,
                            };
                            (r.cue.as_str(), weight)
                        })
                        .collect()
                })
                .collect(),
            all_cues_dropped: tracker.all_cues_dropped(),
            cameras_live: set.delivered(),
            cameras_missing: set.missing().to_vec(),
            targets,
            detections_m: report
                .detections
                .iter()
                .map(|d| d.position_m.to_array())
                .collect(),
            occupancy: OccupancyView::from(tracker.occupancy()),
            truth: None,
        }
    }
}
