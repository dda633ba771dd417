//! `serve --record DIR` and its replay: the recording holds every frame set the tracker
//! took and the tracks it wrote, and `run --input DIR` writes the same tracks, byte for
//! byte, with nothing else given.

mod common;

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use common::{Served, ok, s, serve_config, synth};

#[test]
fn a_recording_replays_through_run_with_identical_tracks() {
    let (dir, scene) = synth("pair-crossing", 11, 40);
    let record = dir.path().join("recording");
    let mut config = serve_config(&scene, "rec0rd");
    config.realtime = false;
    config.record = Some(record.clone());
    config.seed = 5;
    config.tracker.particles = 600;
    let served = Served::start(config, None, Arc::new(AtomicBool::new(false)));
    // The replay ends by itself: wait for it through the summary.
    let summary = served.join();
    assert_eq!(summary.frame_sets, 40);
    let recorded = std::fs::read_to_string(record.join("tracks.csv")).unwrap();
    assert!(recorded.lines().count() > 40, "{recorded}");
    let stamps = std::fs::read_to_string(record.join("timestamps.csv")).unwrap();
    assert_eq!(
        stamps.lines().count(),
        41,
        "a header and one line per frame set"
    );
    let replay = dir.path().join("replay.csv");
    ok(&["run", "--input", s(&record), "--out", s(&replay)]);
    assert_eq!(
        std::fs::read_to_string(&replay).unwrap(),
        recorded,
        "the replay writes the recorded tracks"
    );
    // What the tracker said of each camera's background replays too, line for line.
    let json = |name: &str| {
        let out = dir.path().join(name);
        let json = dir.path().join(format!("{name}.jsonl"));
        ok(&[
            "run",
            "--input",
            s(&record),
            "--out",
            s(&out),
            "--json-out",
            s(&json),
        ]);
        // Everything but the stages' wall-clock times.
        std::fs::read_to_string(&json)
            .unwrap()
            .lines()
            .map(|l| {
                let mut record: serde_json::Value = serde_json::from_str(l).unwrap();
                record.as_object_mut().unwrap().remove("stages_ms");
                record
            })
            .collect::<Vec<_>>()
    };
    let (first, second) = (json("a.csv"), json("b.csv"));
    assert_eq!(first.len(), 40);
    assert!(
        first == second,
        "a replay's --json-out is the same every time"
    );
    let last = first.last().unwrap();
    let background = last["background"].as_object().unwrap();
    assert_eq!(background.len(), 4, "{last}");
    assert!(
        background
            .values()
            .all(|b| b["updated"].is_number() && b["waiting"].is_number()),
        "{last}"
    );
    // A different seed is a different run: the comparison above can fail.
    let other = dir.path().join("other.csv");
    ok(&[
        "run",
        "--input",
        s(&record),
        "--out",
        s(&other),
        "--seed",
        "6",
    ]);
    assert_ne!(std::fs::read_to_string(&other).unwrap(), recorded);
    // A changed file of the recording is warned of, and --strict refuses to replay it.
    let manifest = std::fs::read_to_string(record.join("recording.toml")).unwrap();
    assert!(manifest.contains("tracker_toml = \"sha256:"), "{manifest}");
    let strict = |what: &str| {
        let out = dir.path().join("strict.csv");
        let e = common::fails(&["run", "--input", s(&record), "--out", s(&out), "--strict"]);
        assert!(
            e.contains(what) && e.contains("has changed since it was recorded"),
            "{e}"
        );
    };
    let tracker_toml = record.join("tracker.toml");
    let original = std::fs::read_to_string(&tracker_toml).unwrap();
    std::fs::write(
        &tracker_toml,
        original.replace("particles = 600", "particles = 300"),
    )
    .unwrap();
    let warned = common::cuetrack(&["run", "--input", s(&record), "--out", s(&other)]);
    assert!(warned.status.success());
    let log = String::from_utf8_lossy(&warned.stderr);
    assert!(
        log.contains("tracker.toml has changed since it was recorded"),
        "{log}"
    );
    strict("tracker.toml");
    std::fs::write(&tracker_toml, &original).unwrap();
    let rig_toml = record.join("rig.toml");
    let rig = std::fs::read_to_string(&rig_toml).unwrap();
    std::fs::write(&rig_toml, format!("{rig}\n# edited\n")).unwrap();
    strict("rig.toml");
    std::fs::write(&rig_toml, &rig).unwrap();
    // Restored, it replays under --strict as recorded.
    ok(&["run", "--input", s(&record), "--out", s(&other), "--strict"]);
    assert_eq!(std::fs::read_to_string(&other).unwrap(), recorded);
    // A recording never overwrites one.
    let mut again = serve_config(&scene, "rec0rd");
    again.record = Some(record.clone());
    let rig = cuetrack::rig::Rig::load(&again.rig).unwrap();
    let source = cuetrack::source::Replay::open(&scene, &rig, false).unwrap();
    let e = cuetrack::serve::run(
        &again,
        Some(Box::new(source)),
        Arc::new(AtomicBool::new(false)),
        |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("not empty"), "{e}");
}

/// A recorded looping run that started its tracker afresh at each pass replays, through
/// `run`, with the same restarts and the same tracks.
#[test]
fn a_restarting_loop_replays_with_its_restarts() {
    let (dir, scene) = synth("pair-crossing", 12, 20);
    let record = dir.path().join("recording");
    let mut config = serve_config(&scene, "rec0rd");
    config.realtime = false;
    config.r#loop = true;
    config.restart_each_pass = true;
    config.frames = Some(50);
    config.record = Some(record.clone());
    config.tracker.particles = 600;
    let served = Served::start(config, None, Arc::new(AtomicBool::new(false)));
    assert_eq!(served.join().frame_sets, 50);
    let manifest = std::fs::read_to_string(record.join("recording.toml")).unwrap();
    assert!(manifest.contains("restarted_at = [20, 40]"), "{manifest}");
    let recorded = std::fs::read_to_string(record.join("tracks.csv")).unwrap();
    let replay = dir.path().join("replay.csv");
    ok(&["run", "--input", s(&record), "--out", s(&replay)]);
    assert_eq!(std::fs::read_to_string(&replay).unwrap(), recorded);
}
