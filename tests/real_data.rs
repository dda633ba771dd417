//! Checks of the camera model against real calibrations in `../shared/data`.
//!
//! Outside CI a missing data folder skips these tests with a printed reason; under
//! `CI=true` it is a failure.

mod common;

use std::path::Path;

use cuetrack::rig::{Rig, qualisys, wildtrack};
use glam::{DVec2, DVec3};
use serde::Deserialize;

#[derive(Deserialize)]
struct Person {
    #[serde(rename = "positionID")]
    position_id: u32,
    views: Vec<View>,
}

#[derive(Deserialize)]
struct View {
    #[serde(rename = "viewNum")]
    view: usize,
    xmin: i32,
    ymin: i32,
    xmax: i32,
    ymax: i32,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Foot-point and head-edge distances (pixels) over the annotated frames `frames`.
fn wildtrack_residuals(
    rig: &Rig,
    annotations: &Path,
    frames: impl Iterator<Item = u32>,
) -> (Vec<f64>, Vec<f64>) {
    let (mut foot, mut head) = (Vec::new(), Vec::new());
    for frame in frames {
        let path = annotations.join(format!("{frame:08}.json"));
        let text = std::fs::read_to_string(&path).unwrap();
        let people: Vec<Person> = serde_json::from_str(&text).unwrap();
        for person in people {
            let ground = wildtrack::position_id_to_ground_m(person.position_id);
            for v in person.views {
                if v.xmin < 0 || v.view >= rig.cameras().len() {
                    continue;
                }
                // Boxes cut by the image border have no true bottom or top edge.
                let (w, h) = wildtrack::IMAGE_SIZE_PX;
                if v.xmin <= 0 || v.ymin <= 0 || v.xmax >= w as i32 - 1 || v.ymax >= h as i32 - 1 {
                    continue;
                }
                let camera = &rig.cameras()[v.view];
                let (Some(f), Some(t)) = (
                    camera.project(ground.extend(0.0)),
                    camera.project(DVec3::new(ground.x, ground.y, 1.8)),
                ) else {
                    continue;
                };
                let bottom_centre = DVec2::new((v.xmin + v.xmax) as f64 / 2.0, v.ymax as f64);
                foot.push((f - bottom_centre).length());
                head.push((t.y - v.ymin as f64).abs());
            }
        }
    }
    (foot, head)
}

#[test]
fn wildtrack_projection_reproduces_annotated_boxes() {
    let Some(root) = common::shared_data("wildtrack") else {
        return;
    };
    let rig = wildtrack::import(&root.join("calibrations"), wildtrack::Intrinsic::Zero).unwrap();
    assert_eq!(rig.cameras().len(), 7);
    assert_eq!(rig.cameras()[4].name(), "IDIAP1");
    let annotations = root.join("annotations_positions");
    // Two disjoint halves of the annotated frames, each must pass on its own.
    for (label, frames) in [
        ("frames 0-495", (0..=495).step_by(5)),
        ("frames 500-995", (500..=995).step_by(5)),
    ] {
        let (foot, head) = wildtrack_residuals(&rig, &annotations, frames);
        assert!(foot.len() > 1000, "{label}: only {} boxes", foot.len());
        let (foot_px, head_px) = (median(foot), median(head));
        eprintln!(
            "WILDTRACK {label}: median foot-point distance {foot_px:.2} px, median head-edge distance {head_px:.2} px"
        );
        assert!(
            foot_px <= 10.0,
            "{label}: median foot distance {foot_px} px"
        );
        assert!(head_px <= 4.0, "{label}: median head distance {head_px} px");
    }
}

#[test]
fn wildtrack_original_intrinsics_keep_the_lens_distortion() {
    let Some(root) = common::shared_data("wildtrack") else {
        return;
    };
    let zero = wildtrack::import(&root.join("calibrations"), wildtrack::Intrinsic::Zero).unwrap();
    let original =
        wildtrack::import(&root.join("calibrations"), wildtrack::Intrinsic::Original).unwrap();
    assert!(zero.cameras().iter().all(|c| c.distortion().is_zero()));
    assert!(original.cameras().iter().all(|c| !c.distortion().is_zero()));
    // Same poses, so the image centre ray hits the floor at the same place.
    for (a, b) in zero.cameras().iter().zip(original.cameras()) {
        let (pa, pb) = (
            a.floor_point_of_view().unwrap(),
            b.floor_point_of_view().unwrap(),
        );
        assert!((pa - pb).length() < 1e-6);
    }
}

/// Where another camera's housing is visible in frame 30 of each Pose2Sim demo video, read
/// off the frames by eye (full-resolution pixels): (seen in, camera seen, u, v).
const POSE2SIM_CAMERAS_SEEN: [(&str, &str, f64, f64); 4] = [
    ("cam01", "cam03", 779.0, 219.0),
    ("cam02", "cam04", 304.0, 366.0),
    ("cam03", "cam01", 313.0, 244.0),
    ("cam04", "cam02", 500.0, 288.0),
];

#[test]
fn qualisys_import_sees_the_other_cameras_where_the_video_shows_them() {
    let Some(root) = common::shared_data("pose2sim-demo") else {
        return;
    };
    let rig = qualisys::import(&root.join("Calib.qca.txt")).unwrap();
    assert_eq!(rig.cameras().len(), 4);
    assert!(
        rig.area().contains(DVec2::ZERO),
        "the estimated area covers the lab's centre"
    );
    for c in rig.cameras() {
        assert_eq!((c.width_px(), c.height_px()), (1088, 1920));
        // The lab's origin is on the floor in the middle of every view.
        let origin = c.projection(DVec3::ZERO);
        assert!(origin.visible, "{}: origin not visible", c.name());
        // Up is up: a point above the origin is higher in the image.
        let above = c.project(DVec3::new(0.0, 0.0, 1.7)).unwrap();
        assert!(above.y < origin.pixel.y);
    }
    for (seen_in, seen, u, v) in POSE2SIM_CAMERAS_SEEN {
        let camera = rig.camera(seen_in).unwrap();
        let other = rig.camera(seen).unwrap().centre_m();
        let p = camera.project(other).unwrap();
        let d = (p - DVec2::new(u, v)).length();
        eprintln!(
            "Pose2Sim: {seen} projects into {seen_in} at ({:.0}, {:.0}), {d:.0} px from where the video shows it",
            p.x, p.y
        );
        assert!(d < 40.0, "{seen} in {seen_in}: {d} px off");
    }
}
