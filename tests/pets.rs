//! PETS 2009 S2.L1 View_001 (real footage, one camera, Tsai calibration, MOT15 ground
//! truth), from `../shared/data/pets09-s2l1`: the Tsai import reproduces the ground truth's
//! feet, and 100 frames tracked with `fixtures/pets09-s2l1.toml` keep a floor of accuracy.
//!
//! Outside CI a missing data folder (or ffmpeg) skips these tests with a printed reason;
//! under `CI=true` it is a failure.

mod common;

use std::path::Path;

use common::{ok, s};
use cuetrack::rig::Rig;
use glam::{DVec2, DVec3};

const GT: &str = "gt_frames_0001_0400.txt";

/// `(bottom centre of the box, feet)` of every ground-truth row whose box lies wholly in
/// the 768x576 image, boxes 1-based as MOT writes them.
fn boxes_and_feet(gt: &Path) -> Vec<(DVec2, DVec3)> {
    let text = std::fs::read_to_string(gt).unwrap();
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .filter_map(|l| {
            let f: Vec<f64> = l.trim().split(',').map(|v| v.parse().unwrap()).collect();
            let (left, top, w, h) = (f[2], f[3], f[4], f[5]);
            let inside = left >= 1.0 && top >= 1.0 && left + w <= 768.0 && top + h <= 576.0;
            inside.then(|| {
                (
                    DVec2::new(left + w / 2.0, top + h),
                    DVec3::new(f[7], f[8], 0.0),
                )
            })
        })
        .collect()
}

fn import(root: &Path, dir: &Path) -> std::path::PathBuf {
    let rig = dir.join("rig.toml");
    ok(&[
        "rig",
        "import",
        "--format",
        "tsai",
        "--from",
        s(&root.join("View_001.xml")),
        "--area-from-truth",
        s(&root.join(GT)),
        "--out",
        s(&rig),
    ]);
    rig
}

#[test]
fn tsai_import_puts_the_truths_feet_on_the_bottom_centre_of_its_boxes() {
    let Some(root) = common::shared_data("pets09-s2l1") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let rig = Rig::load(&import(&root, dir.path())).unwrap();
    let camera = &rig.cameras()[0];
    assert_eq!(camera.name(), "View_001");
    let mut errors: Vec<f64> = boxes_and_feet(&root.join(GT))
        .into_iter()
        .map(|(bottom, feet)| {
            // cuetrack's pixels count from 0, MOT's boxes from 1.
            let p = camera.project(feet).unwrap() + DVec2::ONE;
            p.distance(bottom)
        })
        .collect();
    assert!(errors.len() > 2300, "{} boxes", errors.len());
    errors.sort_by(f64::total_cmp);
    let (median, max) = (errors[errors.len() / 2], errors[errors.len() - 1]);
    eprintln!(
        "PETS View_001: {} boxes, feet to box bottom centre median {median:.2} px, max {max:.2} px",
        errors.len()
    );
    // Rounding the boxes to whole pixels alone leaves up to 0.7 px.
    assert!(median < 1.0 && max < 2.0, "median {median} max {max}");
    // The area is the truth's extent grown by 0.5 m.
    let (lo, hi) = rig.area().bounds_m();
    assert!((lo - DVec2::new(-13.659, -15.627)).length() < 1e-3, "{lo}");
    assert!((hi - DVec2::new(7.855, 8.1544)).length() < 1e-3, "{hi}");
}

#[test]
fn a_hundred_frames_of_pets_keep_their_floor_of_accuracy() {
    let Some(root) = common::shared_data("pets09-s2l1") else {
        return;
    };
    if std::process::Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_err()
    {
        common::skip_or_fail("ffmpeg is not installed (it decodes the PETS video)");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let rig = import(&root, dir.path());
    let input = dir.path().join("input");
    std::fs::create_dir(&input).unwrap();
    std::os::unix::fs::symlink(root.join("vtest.avi"), input.join("View_001.avi")).unwrap();
    let background = dir.path().join("background");
    ok(&[
        "background",
        "--input",
        s(&input),
        "--rig",
        s(&rig),
        "--method",
        "median",
        "--out",
        s(&background),
    ]);
    let tracks = dir.path().join("tracks.csv");
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/pets09-s2l1.toml");
    ok(&[
        "run",
        "--input",
        s(&input),
        "--rig",
        s(&rig),
        "--background",
        s(&background),
        "--config",
        s(&config),
        "--frames",
        "100",
        "--out",
        s(&tracks),
    ]);
    let json = ok(&[
        "eval",
        "--gt",
        s(&root.join(GT)),
        "--tracks",
        s(&tracks),
        "--frames",
        "100",
        "--json",
    ]);
    let m: serde_json::Value = serde_json::from_str(&json).unwrap();
    let (mota, idf1) = (m["mota"].as_f64().unwrap(), m["idf1"].as_f64().unwrap());
    eprintln!(
        "PETS frames 1-100 at 1 m: MOTA {mota:.3} IDF1 {idf1:.3} MOTP {:.3} m, {} FP, {} misses, {} switches",
        m["motp_m"], m["false_positives"], m["misses"], m["id_switches"]
    );
    // Measured on frames 1-100: MOTA 0.945, IDF1 0.972 (the run is deterministic; the
    // floor leaves room for changes that move a few boxes).
    assert!(mota > 0.85 && idf1 > 0.85, "MOTA {mota} IDF1 {idf1}");
}
