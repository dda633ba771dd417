//! The tracker in a room that changes: a person who stands still for a minute keeps one
//! identity and is never absorbed into the background, while objects put down and light
//! that stays are (the built-in `furniture` and `desk-lamp` scenes, with the upkeep and
//! local light on and off).

mod common;

use std::collections::BTreeSet;

use common::{metrics, run, synth};
use cuetrack::background::BackgroundModel;
use cuetrack::rig::Rig;
use cuetrack::source::FrameSet;
use cuetrack::track::{Tracker, TrackerConfig};

const FPS: f64 = 25.0;

/// The empty room's frames (the scene's `background/` folder), one frame set each.
fn empty_room(scene: &std::path::Path, rig: &Rig) -> Vec<FrameSet> {
    let camera_frames: Vec<Vec<image::RgbImage>> = rig
        .cameras()
        .iter()
        .map(|c| {
            let mut paths: Vec<_> = std::fs::read_dir(scene.join("background").join(c.name()))
                .unwrap()
                .map(|e| e.unwrap().path())
                .collect();
            paths.sort();
            paths
                .iter()
                .map(|p| image::open(p).unwrap().to_rgb8())
                .collect()
        })
        .collect();
    (0..camera_frames[0].len())
        .map(|i| FrameSet {
            index: 0,
            timestamp_s: 0.0,
            images: camera_frames.iter().map(|f| Some(f[i].clone())).collect(),
            missing: vec![None; rig.cameras().len()],
        })
        .collect()
}

/// A person walks into an empty room (they appear in it 1.6 s after tracking starts,
/// walking), walks for 4 s, then stands still for 60 s: one target, one identity, on
/// them throughout the minute, and not one pixel of their box absorbed.
#[test]
fn a_person_standing_still_for_60_s_keeps_one_id_and_is_never_absorbed() {
    let (_dir, scene) = synth("single", 2, 100);
    let rig = Rig::load(&scene.join("rig.toml")).unwrap();
    let trained = BackgroundModel::open(&scene.join("background"), &rig).unwrap();
    let mut tracker = Tracker::new(rig.clone(), trained.clone(), TrackerConfig::default(), 1);
    let empty = empty_room(&scene, &rig);
    let mut source = cuetrack::source::open(&scene, &rig).unwrap();
    let mut walking = Vec::new();
    while let Some(set) = source.next_set().unwrap() {
        walking.push(set);
    }
    let still = walking.last().unwrap().clone();
    let truth = cuetrack::eval::TrackTable::read(&scene.join("gt.csv")).unwrap();
    let standing_m = truth.frames[&(walking.len() as u64 - 1)][0].position_m;

    let (empty_sets, still_sets) = (40, (60.0 * FPS) as usize);
    let sets = (0..empty_sets)
        .map(|i| empty[i % empty.len()].clone())
        .chain(walking.iter().cloned())
        .chain(std::iter::repeat_n(still, still_sets));
    let mut ids_while_still = BTreeSet::new();
    for (i, mut set) in sets.enumerate() {
        set.index = i as u64;
        set.timestamp_s = i as f64 / FPS;
        let report = tracker.step(&set);
        if i < empty_sets + walking.len() {
            continue;
        }
        assert!(
            report.removed.is_empty(),
            "at {:.2} s: {report:?}",
            set.timestamp_s
        );
        let targets: Vec<_> = tracker.reported_targets().collect();
        assert_eq!(targets.len(), 1, "at {:.2} s", set.timestamp_s);
        let off_m = targets[0]
            .position_m
            .truncate()
            .distance(standing_m.truncate());
        assert!(
            off_m < 0.3,
            "at {:.2} s the target is {off_m:.2} m off",
            set.timestamp_s
        );
        ids_while_still.insert(targets[0].id);
    }
    assert_eq!(ids_while_still.len(), 1, "{ids_while_still:?}");

    // The background within the person's box is the trained one, in every camera.
    let shape = TrackerConfig::default().shape;
    for (c, camera) in rig.cameras().iter().enumerate() {
        let Some(region) = cuetrack::occlusion::region(camera, &shape, standing_m) else {
            continue;
        };
        let (now, then) = (&tracker.background().cameras[c], &trained.cameras[c]);
        let s = region.span;
        for v in s.v0..s.v1.min(now.height_px) {
            for u in s.u0..s.u1.min(now.width_px) {
                let p = (v * now.width_px + u) as usize * 3;
                assert_eq!(
                    now.mean[p..p + 3],
                    then.mean[p..p + 3],
                    "{}: pixel ({u}, {v}) of the person was absorbed",
                    camera.name()
                );
            }
        }
    }
}

fn background_records(json: &std::path::Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(json)
        .unwrap()
        .lines()
        .flat_map(|l| {
            let record: serde_json::Value = serde_json::from_str(l).unwrap();
            record["background"]
                .as_object()
                .unwrap()
                .values()
                .cloned()
                .collect::<Vec<_>>()
        })
        .collect()
}

/// A box put down, a clutter object moved into the area and another taken away: with the
/// background kept up the scene holds (MOTA >= 0.85) and the model absorbs the changes;
/// with the trained model throughout, the objects are tracked as people.
#[test]
fn placed_and_moved_furniture_becomes_background() {
    let (dir, scene) = synth("furniture", 7301, 250);
    let tracks = scene.join("kept.csv");
    let json = scene.join("kept.jsonl");
    run(&scene, &tracks, &["--json-out", json.to_str().unwrap()]);
    let kept = metrics(&scene, &tracks);
    let updated: f64 = background_records(&json)
        .iter()
        .map(|r| r["updated"].as_f64().unwrap())
        .sum();
    assert!(updated > 0.001, "the changes are absorbed: {updated}");

    let config = dir.path().join("trained.toml");
    // The trained model throughout, and neither stature nor stillness tells an object.
    let trained_only = "object_frames = 0\nstill_object_s = 1e9\n\
                        [background]\nkeep_up = false\n[detect]\nmin_top_occupancy = 0.0\n";
    std::fs::write(&config, trained_only).unwrap();
    let fixed = scene.join("fixed.csv");
    run(
        &scene,
        &fixed,
        &[
            "--config",
            config.to_str().unwrap(),
            "--json-out",
            json.to_str().unwrap(),
        ],
    );
    let trained = metrics(&scene, &fixed);
    assert!(
        kept["mota"].as_f64().unwrap() >= 0.85,
        "background kept up: {kept}"
    );
    assert!(
        trained["false_positives"].as_u64().unwrap()
            > 2 * kept["false_positives"].as_u64().unwrap(),
        "with the trained background and no stature test, objects are people: {trained} against {kept}"
    );
    let updated: f64 = background_records(&json)
        .iter()
        .map(|r| r["updated"].as_f64().unwrap())
        .sum();
    assert_eq!(updated, 0.0, "keep_up = false absorbs nothing");
}

/// Two lamps switched on: the light is followed per tile where they shine (reported in
/// `--json-out`) and the scene holds; without local light the lamps fill it with ghosts.
#[test]
fn lamps_are_followed_locally() {
    let (dir, scene) = synth("desk-lamp", 7301, 180);
    let tracks = scene.join("local.csv");
    let json = scene.join("local.jsonl");
    run(&scene, &tracks, &["--json-out", json.to_str().unwrap()]);
    let local = metrics(&scene, &tracks);
    let records = background_records(&json);
    assert!(
        records
            .iter()
            .any(|r| r["local_light"].as_f64().unwrap() > 0.1 && r["local_light_px"].is_array()),
        "the lamps' light is followed in some camera"
    );
    assert!(
        local["mota"].as_f64().unwrap() >= 0.85,
        "local light: {local}"
    );

    let config = dir.path().join("global.toml");
    // Neither the tiles nor the lit-share test at registration.
    std::fs::write(
        &config,
        "[segment]\nfollow_local_light = false\n[detect]\nmax_lit_share = 1.0\n",
    )
    .unwrap();
    let global = scene.join("global.csv");
    run(&scene, &global, &["--config", config.to_str().unwrap()]);
    let global = metrics(&scene, &global);
    assert!(
        global["false_positives"].as_u64().unwrap()
            > 3 * local["false_positives"].as_u64().unwrap().max(10),
        "the camera's light alone leaves the lamps as ghosts: {global} against {local}"
    );
}

/// Where a lamp lights the floor beside a person walking into its pool (`desk-lamp` seed
/// 8102, the second lamp, 10.5-11.5 s), the person's filter stays behind on the lit floor:
/// it is foreground there, and the person's clothes are of the floor's colours. Such a
/// track is light in every camera that sees it and is removed as `light`, far from
/// anyone; with the rule off it lingers as a false positive to the end.
#[test]
fn a_track_left_on_a_lamps_pool_is_removed_as_light() {
    let (dir, scene) = synth("desk-lamp", 8102, 300);
    let tracks = scene.join("tracks.csv");
    let json = scene.join("run.jsonl");
    run(&scene, &tracks, &["--json-out", json.to_str().unwrap()]);
    let truth = common::rows(&scene.join("gt.csv"));
    let rows = common::rows(&tracks);
    let mut removed_as_light = 0;
    for line in std::fs::read_to_string(&json).unwrap().lines() {
        let record: serde_json::Value = serde_json::from_str(line).unwrap();
        let frame = record["frame"].as_u64().unwrap();
        for r in record["removed"].as_array().unwrap() {
            if r["reason"] != "light" {
                continue;
            }
            removed_as_light += 1;
            let id = r["id"].as_u64().unwrap();
            // Its last estimate, against every true person of that frame set.
            let last = rows
                .iter()
                .filter(|t| t.1 == id && t.0 < frame)
                .max_by_key(|t| t.0)
                .unwrap();
            for person in truth.iter().filter(|p| p.0 == last.0) {
                let d = ((person.2 - last.2).powi(2) + (person.3 - last.3).powi(2)).sqrt();
                assert!(
                    d > 0.5,
                    "target {id}, removed as light at frame set {frame}, was {d:.2} m from person {}",
                    person.1
                );
            }
        }
    }
    assert!(removed_as_light >= 1, "no track was removed as light");
    let on = metrics(&scene, &tracks);

    let config = dir.path().join("off.toml");
    std::fs::write(&config, "lit_frames = 0\n").unwrap();
    let off = scene.join("off.csv");
    run(&scene, &off, &["--config", config.to_str().unwrap()]);
    let off = metrics(&scene, &off);
    assert!(
        2 * on["false_positives"].as_u64().unwrap() < off["false_positives"].as_u64().unwrap(),
        "light removal: {on}; off: {off}"
    );
    assert!(on["mota"].as_f64().unwrap() >= 0.98, "{on}");
}
