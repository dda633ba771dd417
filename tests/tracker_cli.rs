//! The tracker end to end through the command line: accuracy on short synthetic runs,
//! determinism, outputs, and clear errors on bad input.

mod common;

use std::path::Path;

use common::{assert_bar, fails, metrics, ok, run, run_args, s, strs, synth};

/// The accuracy bar (MOTA >= 0.9, IDF1 >= 0.9, MOTP <= 0.15 m at 1 m) on short runs of
/// two built-in scenarios.
#[test]
fn accuracy_bar_on_pair_crossing_and_enter_leave() {
    for (scenario, seed, frames) in [("pair-crossing", 7, 150), ("enter-leave", 8, 150)] {
        let (_dir, scene) = synth(scenario, seed, frames);
        let tracks = scene.join("tracks.csv");
        run(&scene, &tracks, &[]);
        assert_bar(scenario, &metrics(&scene, &tracks));
    }
}

/// The hall: 16 cameras and 25 people, from the first frame set (the scores count the
/// frames before each person is confirmed, so the floor is below the bar).
#[test]
fn hall_crowd_is_tracked() {
    let (_dir, scene) = synth("hall-crowd-25", 32, 40);
    let tracks = scene.join("tracks.csv");
    run(&scene, &tracks, &[]);
    let m = metrics(&scene, &tracks);
    for (key, floor) in [("mota", 0.8), ("idf1", 0.85)] {
        let value = m[key].as_f64().unwrap();
        assert!(
            value >= floor,
            "hall-crowd-25: {key} {value:.3} below {floor}"
        );
    }
}

/// The swaps `--json-out` reports over a run.
fn swaps_of(json: &Path) -> Vec<(u64, u64)> {
    let text = std::fs::read_to_string(json).unwrap();
    text.lines()
        .flat_map(|line| {
            let v: serde_json::Value = serde_json::from_str(line).unwrap();
            v["swapped"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| (p[0].as_u64().unwrap(), p[1].as_u64().unwrap()))
                .collect::<Vec<_>>()
        })
        .collect()
}

/// A person who stops beside another just as that one walks off looks like a swap by
/// motion alone (`crowd-8` seed 7001, frame set 108: targets 1 and 5, 1.2 m apart by
/// then). They wear different clothes, and colour rules the swap out; with colour's say
/// turned off (`swap_appearance_margin = inf`) the swap comes back.
#[test]
fn colour_rules_out_a_swap_that_motion_alone_would_make() {
    let (dir, scene) = synth("crowd-8", 7001, 112);
    let json = scene.join("run.jsonl");
    run(&scene, &scene.join("t.csv"), &["--json-out", s(&json)]);
    assert_eq!(swaps_of(&json), vec![], "colour should rule the swap out");
    let config = dir.path().join("motion-only.toml");
    std::fs::write(&config, "swap_appearance_margin = inf\n").unwrap();
    let motion_only = scene.join("motion-only.jsonl");
    run(
        &scene,
        &scene.join("m.csv"),
        &["--config", s(&config), "--json-out", s(&motion_only)],
    );
    assert_eq!(
        swaps_of(&motion_only),
        vec![(1, 5)],
        "by motion alone: a swap"
    );
}

/// Same input and seed, byte-identical tracks, on two threads or one; the JSON and image
/// outputs are complete.
#[test]
fn deterministic_with_complete_outputs() {
    let (dir, scene) = synth("four-people", 4, 30);
    let (a, b) = (dir.path().join("a.csv"), dir.path().join("b.csv"));
    let (json, overlay, occupancy) = (
        dir.path().join("run.jsonl"),
        dir.path().join("overlay"),
        dir.path().join("occupancy"),
    );
    run(
        &scene,
        &a,
        &[
            "--seed",
            "3",
            "--json-out",
            s(&json),
            "--overlay",
            s(&overlay),
            "--occupancy-out",
            s(&occupancy),
        ],
    );
    // The second run on one thread: the result must not depend on scheduling.
    let single = std::process::Command::new(env!("CARGO_BIN_EXE_cuetrack"))
        .env("RAYON_NUM_THREADS", "1")
        .args(run_args(
            &scene,
            &scene.join("rig.toml"),
            &scene.join("background"),
            &b,
        ))
        .args(["--seed", "3"])
        .output()
        .unwrap();
    assert!(
        single.status.success(),
        "{}",
        String::from_utf8_lossy(&single.stderr)
    );
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    let text = std::fs::read_to_string(&a).unwrap();
    assert!(
        text.starts_with("frame,id,x,y,z\n") && text.lines().count() > 30,
        "{text}"
    );
    let records: Vec<serde_json::Value> = std::fs::read_to_string(&json)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(records.len(), 30);
    let last = &records[29];
    for key in ["frame", "timestamp_s", "cameras", "targets", "stages_ms"] {
        assert!(last.get(key).is_some(), "no {key} in {last}");
    }
    let target = &last["targets"][0];
    for key in [
        "id",
        "position_m",
        "velocity_m_s",
        "visible_cameras",
        "likelihood",
    ] {
        assert!(target.get(key).is_some(), "no {key} in {target}");
    }
    assert_eq!(std::fs::read_dir(&overlay).unwrap().count(), 30);
    assert_eq!(std::fs::read_dir(&occupancy).unwrap().count(), 30);
    // By default JPEG at half size: four 752x480 views, two by two, under the header.
    let jpeg = image::open(overlay.join("000029.jpg")).unwrap();
    assert_eq!(jpeg.width(), 2 * 376);
    assert!(
        (2 * 240 + 10..2 * 240 + 60).contains(&jpeg.height()),
        "{}",
        jpeg.height()
    );
}

/// A rig that does not match the input, a missing background, a camera folder that runs
/// out, a corrupt frame: clear errors naming the file and camera, or a warning and a
/// dropped camera, never a panic; rows written before an error stay in tracks.csv.
#[test]
fn bad_input_errors_name_the_file_and_camera() {
    let (dir, scene) = synth("single", 2, 6);
    let tracks = dir.path().join("t.csv");
    let rig = scene.join("rig.toml");
    let bg = scene.join("background");
    let args = |rig: &Path, bg: &Path, input: &Path| run_args(input, rig, bg, &tracks);
    let run_fails = |a: Vec<String>| fails(&strs(&a));

    // Missing background.
    let err = run_fails(args(&rig, &dir.path().join("nope"), &scene));
    assert!(
        err.contains("nope") && err.contains("no such background"),
        "{err}"
    );

    // A missing input is named once, as the input; the system's reason is said once.
    let missing = dir.path().join("no-such-input");
    let err = fails(&["run", "--input", s(&missing), "--out", s(&tracks)]);
    assert!(
        err.contains("no-such-input") && err.contains("no such file or folder"),
        "{err}"
    );
    assert!(!err.contains("rig.toml"), "{err}");
    let none = dir.path().join("none.toml");
    let err = fails(&[
        "run",
        "--input",
        s(&scene),
        "--rig",
        s(&none),
        "--out",
        s(&tracks),
    ]);
    assert_eq!(err.matches("os error 2").count(), 1, "{err}");

    // A rig whose image size differs from the frames.
    let text = std::fs::read_to_string(&rig).unwrap();
    let small = dir.path().join("small.toml");
    std::fs::write(
        &small,
        text.replace("width_px = 752", "width_px = 640")
            .replace("cx_px = 378.2", "cx_px = 320.0"),
    )
    .unwrap();
    let err = run_fails(args(&small, &bg, &scene));
    assert!(
        err.contains("north-east") && err.contains("752x480") && err.contains("640x480"),
        "{err}"
    );

    // A rig with a camera the input lacks.
    let extra = dir.path().join("extra.toml");
    let first = text.find("[[camera]]").unwrap();
    let block = &text[first..text[first + 5..].find("[[camera]]").unwrap() + first + 5];
    std::fs::write(
        &extra,
        format!("{text}\n{}", block.replace("north-east", "roof")),
    )
    .unwrap();
    let err = run_fails(args(&extra, &bg, &scene));
    assert!(err.contains("roof"), "{err}");

    // A rig from another scene: the background's path is named once.
    let renamed = dir.path().join("renamed.toml");
    std::fs::write(&renamed, text.replace("\"north-east\"", "\"roof\"")).unwrap();
    let err = run_fails(args(&renamed, &bg, &scene));
    assert!(err.contains("roof"), "{err}");
    let line = err.lines().find(|l| l.starts_with("error:")).unwrap_or("");
    assert_eq!(line.matches(s(&bg)).count(), 1, "{err}");

    // A tracker config with an unknown field, and one with a value it cannot run with.
    for (name, text, expect) in [
        ("typo.toml", "particels = 10\n", "particels"),
        (
            "zero.toml",
            "lambda = 0.0\n",
            "lambda is 0, outside its range (0, 100]",
        ),
    ] {
        let config = dir.path().join(name);
        std::fs::write(&config, text).unwrap();
        let mut a = args(&rig, &bg, &scene);
        a.extend(["--config".to_owned(), s(&config).to_owned()]);
        let err = run_fails(a);
        assert!(err.contains(name) && err.contains(expect), "{err}");
    }

    // A corrupt frame in one camera: dropped with a warning, the run goes on.
    let frame = scene.join("frames/south-west/000003.png");
    std::fs::write(&frame, b"not a png").unwrap();
    let out = common::cuetrack(&strs(&args(&rig, &bg, &scene)));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("south-west") && stderr.contains("000003.png"),
        "{stderr}"
    );

    // Three corrupt cameras in one frame set: a clear error, and the frame sets before it
    // are in tracks.csv.
    for camera in ["north-east", "north-west", "south-east"] {
        std::fs::write(scene.join(format!("frames/{camera}/000003.png")), b"broken").unwrap();
    }
    let err = run_fails(args(&rig, &bg, &scene));
    assert!(
        err.contains("frame set 3") && err.contains("at least 2"),
        "{err}"
    );
    let rows = std::fs::read_to_string(&tracks).unwrap();
    assert!(
        rows.lines().any(|l| l.starts_with("2,")),
        "frames 0-2 kept: {rows}"
    );
}

/// `cuetrack background` trains a model that `run` accepts; a model for other cameras is
/// refused, naming the camera.
#[test]
fn trained_background_round_trip() {
    let (dir, scene) = synth("single", 3, 10);
    let model = dir.path().join("bg");
    ok(&[
        "background",
        "--input",
        s(&scene.join("background")),
        "--rig",
        s(&scene.join("rig.toml")),
        "--out",
        s(&model),
    ]);
    assert!(model.join("background.toml").is_file() && model.join("north-east/mean.png").is_file());
    let tracks = dir.path().join("t.csv");
    let with_model = run_args(&scene, &scene.join("rig.toml"), &model, &tracks);
    ok(&strs(&with_model));
    let manifest = std::fs::read_to_string(model.join("background.toml")).unwrap();
    std::fs::write(
        model.join("background.toml"),
        manifest.replace("north-east", "elsewhere"),
    )
    .unwrap();
    let err = fails(&strs(&with_model));
    assert!(
        err.contains("north-east") && err.contains("background.toml"),
        "{err}"
    );
}

/// Videos decoded by ffmpeg: a synth sequence encoded losslessly per camera tracks like
/// the PNGs; a video ffmpeg cannot open is an error naming the file and camera.
#[test]
fn video_input_through_ffmpeg() {
    if std::process::Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_err()
    {
        common::skip_or_fail("ffmpeg is not installed");
        return;
    }
    let (dir, scene) = synth("single", 5, 20);
    let videos = dir.path().join("videos");
    std::fs::create_dir_all(&videos).unwrap();
    for camera in ["north-east", "north-west", "south-west", "south-east"] {
        let status = std::process::Command::new("ffmpeg")
            .args(["-v", "error", "-framerate", "25", "-i"])
            .arg(scene.join(format!("frames/{camera}/%06d.png")))
            .args(["-c:v", "ffv1"])
            .arg(videos.join(format!("{camera}.mkv")))
            .status()
            .unwrap();
        assert!(status.success());
    }
    let (from_png, from_video) = (dir.path().join("png.csv"), dir.path().join("video.csv"));
    run(&scene, &from_png, &[]);
    let from_videos = run_args(
        &videos,
        &scene.join("rig.toml"),
        &scene.join("background"),
        &from_video,
    );
    ok(&strs(&from_videos));
    assert_eq!(
        std::fs::read(&from_png).unwrap(),
        std::fs::read(&from_video).unwrap()
    );

    std::fs::write(videos.join("north-west.mkv"), b"garbage").unwrap();
    let err = fails(&strs(&from_videos));
    assert!(
        err.contains("north-west.mkv") && err.contains("north-west"),
        "{err}"
    );
}

/// `cuetrack bench --json` prints the keys the issue names, for a small configuration.
#[test]
fn bench_json_has_the_documented_keys() {
    let json = ok(&[
        "bench",
        "--json",
        "--targets",
        "2",
        "--particles",
        "200",
        "--iterations",
        "5",
    ]);
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    for key in [
        "backend",
        "cameras",
        "width",
        "height",
        "targets",
        "particles",
        "frame_sets_per_s",
        "p50_ms",
        "p95_ms",
        "stages_ms",
    ] {
        assert!(v.get(key).is_some(), "no {key} in {v}");
    }
    assert_eq!(v["targets"], 2);
    assert_eq!(v["cameras"], 4);
    assert!(v["stages_ms"]["filters"].as_f64().is_some());
}

/// `bench --rig hall16` runs the hall's cameras (the first four: its corners).
#[test]
fn bench_runs_the_hall() {
    let json = ok(&[
        "bench",
        "--json",
        "--rig",
        "hall16",
        "--cameras",
        "4",
        "--targets",
        "6",
        "--iterations",
        "3",
    ]);
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["rig"], "hall16");
    assert_eq!(v["cameras"], 4);
    assert_eq!(v["targets"], 6);
    let err = fails(&["bench", "--rig", "hall16", "--cameras", "17"]);
    assert!(err.contains("2 to 16"), "{err}");
}

/// Three of the four cameras show the empty room for 1.6 s (a frozen feed): with one view
/// of them left the people are lost. When the cameras see them again they are registered
/// again, and those who look like no one else take their old IDs back (`reidentified` in
/// `--json-out`). Two of these four look alike (a coefficient of 0.86 between them); of
/// those the one who comes back first would be taken for either and gets a new ID, which
/// no ID may be handed to another person to avoid. `reid_s = 0` gives every one a new ID.
#[test]
fn people_found_again_after_an_outage_keep_their_ids() {
    let (_dir, scene) = synth("four-people", 13, 110);
    for camera in ["north-west", "south-west", "south-east"] {
        let empty = scene.join(format!("background/{camera}/000000.png"));
        for frame in 25..65 {
            let file = scene.join(format!("frames/{camera}/{frame:06}.png"));
            std::fs::copy(&empty, &file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        }
    }
    // `frame,id,x,y,...` rows: (frame, id, x, y).
    let rows = |path: &Path| -> Vec<(u64, u64, f64, f64)> {
        std::fs::read_to_string(path)
            .unwrap()
            .lines()
            .skip(1)
            .filter_map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                Some((
                    f.first()?.parse().ok()?,
                    f.get(1)?.parse().ok()?,
                    f.get(2)?.parse().ok()?,
                    f.get(3)?.parse().ok()?,
                ))
            })
            .collect()
    };
    let truth = rows(&scene.join("gt.csv"));
    // Per track ID, the people (truth IDs) nearest it, outside the outage.
    let people_of = |tracks: &[(u64, u64, f64, f64)]| {
        let mut people = std::collections::BTreeMap::<u64, std::collections::BTreeSet<u64>>::new();
        for &(frame, id, x, y) in tracks.iter().filter(|t| !(25..70).contains(&t.0)) {
            let nearest = truth
                .iter()
                .filter(|t| t.0 == frame)
                .map(|t| (((t.2 - x).powi(2) + (t.3 - y).powi(2)).sqrt(), t.1))
                .min_by(|a, b| a.0.total_cmp(&b.0));
            if let Some((_, person)) = nearest.filter(|n| n.0 < 1.0) {
                people.entry(id).or_default().insert(person);
            }
        }
        people
    };
    let ids = |tracks: &[(u64, u64, f64, f64)], frames: std::ops::Range<u64>| {
        tracks
            .iter()
            .filter(|t| frames.contains(&t.0))
            .map(|t| t.1)
            .collect::<std::collections::BTreeSet<u64>>()
    };
    let (tracks, json) = (scene.join("tracks.csv"), scene.join("out.jsonl"));
    run(&scene, &tracks, &["--json-out", s(&json)]);
    let tracked = rows(&tracks);
    let before = ids(&tracked, 0..25);
    assert_eq!(
        before.len(),
        4,
        "four people tracked before the outage: {before:?}"
    );
    for (id, people) in people_of(&tracked) {
        assert_eq!(people.len(), 1, "ID {id} was given to people {people:?}");
    }
    let text = std::fs::read_to_string(&json).unwrap();
    let reidentified: Vec<serde_json::Value> = text
        .lines()
        .flat_map(|line| {
            let v: serde_json::Value = serde_json::from_str(line).unwrap();
            v["reidentified"].as_array().unwrap().clone()
        })
        .collect();
    assert!(reidentified.len() >= 2, "{reidentified:?}");
    let kept = ids(&tracked, 80..110).intersection(&before).count();
    assert_eq!(kept, reidentified.len(), "{reidentified:?}");
    for r in &reidentified {
        let score = r["score"].as_f64().unwrap();
        assert!(score >= 0.75 && r["gap_s"].as_f64().unwrap() > 0.0, "{r}");
    }

    let config = scene.join("no-reid.toml");
    std::fs::write(&config, "reid_s = 0.0\n").unwrap();
    let plain = scene.join("plain.csv");
    run(&scene, &plain, &["--config", s(&config)]);
    let fresh = ids(&rows(&plain), 80..110);
    assert!(fresh.is_disjoint(&before), "{fresh:?} against {before:?}");
}
