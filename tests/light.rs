//! Light changes through the command line: under flicker the tracker measures each
//! camera's light, reports it in `--json-out`, and holds its targets without ghosts; with
//! `follow_light = false` the same scene fills with ghosts (so the comparison against the
//! scaled background is what holds it).

mod common;

use common::{metrics, run, synth};

#[test]
fn flicker_leaves_the_room_background_only_when_the_light_is_followed() {
    let (dir, scene) = synth("flicker", 4, 90);
    let followed = scene.join("followed.csv");
    let json = scene.join("run.jsonl");
    run(&scene, &followed, &["--json-out", json.to_str().unwrap()]);
    let m = metrics(&scene, &followed);
    assert!(
        m["mota"].as_f64().unwrap() >= 0.85 && m["false_positives"].as_u64().unwrap() <= 10,
        "light followed: {m}"
    );

    let text = std::fs::read_to_string(&json).unwrap();
    let gains: Vec<f64> = text
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .flat_map(|r| {
            let light = r["light"].as_object().unwrap().clone();
            assert_eq!(light.len(), 4, "one entry per camera: {light:?}");
            light
                .values()
                .flat_map(|g| g.as_array().unwrap().clone())
                .map(|g| g.as_f64().unwrap())
                .collect::<Vec<_>>()
        })
        .collect();
    assert!(
        gains.contains(&1.0),
        "before the flicker the light is as trained"
    );
    assert!(
        gains.iter().any(|&g| g < 0.9),
        "the flicker's dips are measured"
    );

    let config = dir.path().join("off.toml");
    // Nor the lit-share test at registration, which keeps the dips' ghosts out too.
    std::fs::write(
        &config,
        "[segment]\nfollow_light = false\n[detect]\nmax_lit_share = 1.0\n",
    )
    .unwrap();
    let fixed = scene.join("fixed.csv");
    run(&scene, &fixed, &["--config", config.to_str().unwrap()]);
    let m = metrics(&scene, &fixed);
    assert!(
        m["false_positives"].as_u64().unwrap() > 100,
        "against the fixed background the dips fill the scan with ghosts: {m}"
    );
}

/// Adaptive fusion with every cue under flicker: the motion cue, whose frame differences
/// the flicker floods, is rated out in the cameras while the light flickers, the other
/// cues carry the targets, and the scene meets the lighting bar (MOTA >= 0.85, IDF1 >=
/// 0.80).
#[test]
fn adaptive_fusion_drops_motion_under_flicker_and_holds_the_targets() {
    let (_dir, scene) = synth("flicker", 6, 90);
    let tracks = scene.join("adaptive.csv");
    let json = scene.join("adaptive.jsonl");
    run(
        &scene,
        &tracks,
        &[
            "--cues",
            "colour,edges,motion,flow",
            "--fusion",
            "adaptive",
            "--json-out",
            json.to_str().unwrap(),
        ],
    );
    let m = metrics(&scene, &tracks);
    assert!(
        m["mota"].as_f64().unwrap() >= 0.85 && m["idf1"].as_f64().unwrap() >= 0.80,
        "adaptive fusion under flicker: {m}"
    );
    let records: Vec<serde_json::Value> = std::fs::read_to_string(&json)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let weight = |r: &serde_json::Value, cue: &str| -> Vec<f64> {
        let cameras = r["ratings"].as_object().unwrap();
        assert_eq!(cameras.len(), 4, "every camera rated: {cameras:?}");
        cameras
            .values()
            .map(|c| c[cue]["weight"].as_f64().unwrap())
            .collect()
    };
    // Before the flicker (frame 30 on) every cue is live everywhere.
    assert!(weight(&records[20], "motion").iter().all(|&w| w > 0.0));
    let dropped = records[30..]
        .iter()
        .filter(|r| weight(r, "motion").contains(&0.0))
        .count();
    assert!(dropped >= 10, "motion dropped in {dropped} frame sets");
    assert!(
        records
            .iter()
            .all(|r| weight(r, "edges").iter().all(|&w| w > 0.0)),
        "gradient orientation does not mind the flicker"
    );
}
