//! Camera health: a camera knocked 2 degrees is flagged `drifted` within 3 s, left out of
//! tracking (which holds), and no camera is flagged in a scene where none was knocked; the
//! health reaches `--json-out` with its figures; a glared and a smudged lens are
//! `degraded` through their trouble, and tracking holds; `rig refine` re-seats the
//! knocked camera and brings its residual down.

mod common;

use common::{metrics, run, synth};

const FPS: f64 = 25.0;

/// Per frame set, each camera's `camera_health` entry, from a `--json-out` file.
fn health(json: &std::path::Path) -> Vec<serde_json::Map<String, serde_json::Value>> {
    std::fs::read_to_string(json)
        .unwrap()
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["camera_health"].as_object().unwrap().clone()
        })
        .collect()
}

/// The first frame at which each camera is `drifted`.
fn first_drifted(records: &[serde_json::Map<String, serde_json::Value>]) -> Vec<(String, usize)> {
    let mut first: Vec<(String, usize)> = Vec::new();
    for (frame, cameras) in records.iter().enumerate() {
        for (name, h) in cameras {
            if h["state"] == "drifted" && !first.iter().any(|(n, _)| n == name) {
                first.push((name.clone(), frame));
            }
        }
    }
    first
}

#[test]
fn a_knocked_camera_is_flagged_within_3_s_and_tracking_holds() {
    // The built-in knock: the south-east camera, 2 degrees aside and 1 down at 5 s.
    let (_dir, scene) = synth("knocked-camera", 7303, 225);
    let knock_frame = (5.0 * FPS) as usize;
    let tracks = scene.join("tracks.csv");
    let json = scene.join("out.jsonl");
    run(&scene, &tracks, &["--json-out", json.to_str().unwrap()]);
    let records = health(&json);
    let first = first_drifted(&records);
    assert_eq!(first.len(), 1, "one camera flagged: {first:?}");
    let (name, frame) = &first[0];
    assert_eq!(name, "south-east");
    assert!(
        *frame >= knock_frame && *frame <= knock_frame + (3.0 * FPS) as usize,
        "flagged at frame {frame}, knocked at {knock_frame}"
    );
    let after = &records[records.len() - 1]["south-east"];
    assert_eq!(after["state"], "drifted", "{after}");
    assert!(after["moved_px"].as_f64().unwrap() > 10.0, "{after}");
    assert!(
        after["reason"].as_str().unwrap().contains("moved"),
        "{after}"
    );
    for h in records[records.len() - 1].values() {
        assert!(
            h["residual_px"].is_null() || h["residual_px"].is_number(),
            "{h}"
        );
    }
    let turn: Vec<f64> = after["turn_deg"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_f64().unwrap())
        .collect();
    let truth = [-1.0, 2.0, 0.0];
    assert!(
        turn.iter().zip(truth).all(|(a, b)| (a - b).abs() < 0.15),
        "the turn found {turn:?}, the knock (pitch, yaw, roll) {truth:?}"
    );
    // Its frames are turned back by that turn, and it scores again.
    assert_eq!(after["steadied"], true, "{after}");
    let text = std::fs::read_to_string(&json).unwrap();
    let last: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    let scoring = last["targets"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|t| {
            t["visible_cameras"]
                .as_array()
                .unwrap()
                .iter()
                .any(|c| c == "south-east")
        })
        .count();
    assert!(scoring > 0, "no target scored in south-east: {last}");
    let m = metrics(&scene, &tracks);
    assert!(m["mota"].as_f64().unwrap() >= 0.9, "through the knock: {m}");

    // `rig refine` re-seats it, and only it.
    let refined = scene.join("refined.toml");
    let report = common::ok(&[
        "rig",
        "refine",
        "--input",
        scene.to_str().unwrap(),
        "--out",
        refined.to_str().unwrap(),
        "--json",
    ]);
    let report: serde_json::Value = serde_json::from_str(report.trim()).unwrap();
    // The residual against the people, after: the re-seated camera's comes down to the
    // level of the cameras that were never knocked.
    let residual = |camera: &serde_json::Value, when: &str| {
        camera[format!("residual_{when}_px")]
            .as_f64()
            .unwrap_or_else(|| panic!("{camera}: no residual {when}"))
    };
    let healthy = report
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["camera"] != "south-east")
        .map(|c| residual(c, "after"))
        .fold(0.0, f64::max);
    let knocked = report
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["camera"] == "south-east")
        .unwrap();
    assert!(
        residual(knocked, "before") > 2.0 * residual(knocked, "after")
            && residual(knocked, "after") <= healthy.max(3.0),
        "south-east's residual, before and after, against the others' {healthy}: {knocked}"
    );
    for camera in report.as_array().unwrap() {
        let correction: Vec<f64> = camera["correction_deg"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| a.as_f64().unwrap())
            .collect();
        let want = if camera["camera"] == "south-east" {
            assert!(camera["drifted_at"].is_u64(), "{camera}");
            truth
        } else {
            assert!(camera["drifted_at"].is_null(), "{camera}");
            [0.0; 3]
        };
        assert!(
            correction
                .iter()
                .zip(want)
                .all(|(a, b)| (a - b).abs() < 0.15),
            "{camera}"
        );
    }
    let rig = cuetrack::rig::Rig::load(&refined).unwrap();
    let before = cuetrack::rig::Rig::load(&scene.join("rig.toml")).unwrap();
    let moved = |name: &str| {
        let (a, b) = (before.camera(name).unwrap(), rig.camera(name).unwrap());
        (a.rotation() - b.rotation())
            .to_cols_array()
            .iter()
            .fold(0.0f64, |m, x| m.max(x.abs()))
    };
    assert!(moved("south-east") > 0.01 && moved("north-west") == 0.0);
}

#[test]
fn no_camera_is_flagged_where_none_was_knocked() {
    // Lamps switched on and off, the light drifting on the floor: the light moves, the
    // cameras do not.
    for scenario in ["desk-lamp", "window-sun"] {
        let (_dir, scene) = synth(scenario, 7304, 200);
        let tracks = scene.join("tracks.csv");
        let json = scene.join("out.jsonl");
        run(&scene, &tracks, &["--json-out", json.to_str().unwrap()]);
        let records = health(&json);
        assert_eq!(first_drifted(&records), Vec::new(), "{scenario}");
        let moved = records
            .iter()
            .flat_map(|r| r.values())
            .filter_map(|h| h["moved_px"].as_f64())
            .fold(0.0, f64::max);
        assert!(
            moved < 2.0,
            "{scenario}: the most any camera moved: {moved} px"
        );
    }
}

#[test]
fn lens_trouble_is_rated_per_camera_and_tracking_holds() {
    // The built-in lens trouble: north-west defocused 2-8 s, the sun in north-east's lens
    // 4-10 s, south-west smudged 6-11 s; south-east stays clear.
    let (_dir, scene) = synth("lens-trouble", 7305, 275);
    let tracks = scene.join("tracks.csv");
    let json = scene.join("out.jsonl");
    run(&scene, &tracks, &["--json-out", json.to_str().unwrap()]);
    let troubles = [
        ("north-west", 2.0, 8.0),
        ("north-east", 4.0, 10.0),
        ("south-west", 6.0, 11.0),
    ];
    // Per camera, whether some cue was rated OK or worse during its trouble, and ever;
    // per camera, frame sets `degraded` and all, well inside its trouble.
    let mut during = std::collections::BTreeSet::new();
    let mut ever = std::collections::BTreeSet::new();
    let mut degraded = std::collections::BTreeMap::<String, (u32, u32)>::new();
    for line in std::fs::read_to_string(&json).unwrap().lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let t = v["timestamp_s"].as_f64().unwrap();
        for (camera, h) in v["camera_health"].as_object().unwrap() {
            let trouble = troubles.iter().find(|&&(c, ..)| c == camera);
            match trouble {
                Some(&(_, start, end)) if (start + 0.5..end).contains(&t) => {
                    let n = degraded.entry(camera.clone()).or_default();
                    n.0 += (h["state"] == "degraded") as u32;
                    n.1 += 1;
                }
                Some(&(_, start, end)) if (start..end + 0.5).contains(&t) => {}
                _ => assert_eq!(h["state"], "ok", "{camera} at {t} s: {h}"),
            }
        }
        for (camera, cues) in v["ratings"].as_object().unwrap() {
            let cues = cues.as_object().unwrap();
            if cues.values().any(|r| r["weight"].as_f64().unwrap() < 1.0) {
                assert_eq!(
                    v["camera_health"][camera]["state"], "degraded",
                    "{camera} at {t} s"
                );
            }
            let down = cues
                .values()
                .any(|r| ["ok", "bad", "very-bad"].contains(&r["class"].as_str().unwrap()));
            if !down {
                continue;
            }
            ever.insert(camera.clone());
            let troubled = troubles
                .iter()
                .any(|&(c, start, end)| c == camera && (start..end + 0.5).contains(&t));
            if troubled {
                during.insert(camera.clone());
            }
        }
    }
    assert!(during.len() >= 2, "rated down in their trouble: {during:?}");
    // The sun in the lens and the smudge are seen by the lens check, throughout.
    for camera in ["north-east", "south-west"] {
        let (down, all) = degraded[camera];
        assert!(
            down as f64 >= 0.9 * all as f64,
            "{camera} degraded in {down} of {all} frame sets of its trouble"
        );
    }
    assert!(!ever.contains("south-east"), "the clear camera: {ever:?}");
    let m = metrics(&scene, &tracks);
    assert!(
        m["mota"].as_f64().unwrap() >= 0.9 && m["idf1"].as_f64().unwrap() >= 0.85,
        "through the lens trouble: {m}"
    );
}
