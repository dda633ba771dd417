//! The cues beyond colour through the command line: `--cues colour` is the colour-only
//! tracker whatever the default; all cues on a lighting scene run and report a score and a
//! stage time per cue; the GPU backend with all cues writes the CPU's tracks byte for
//! byte (on a device with f64; without a Vulkan adapter this skips outside CI and fails
//! under `CI=true`); bad cue lists and cue configs are refused with the field named.

mod common;

use common::{fails, metrics, ok, run, synth};

const ALL: &str = "colour,edges,motion,flow";

#[test]
fn colour_alone_is_the_colour_tracker_and_a_config_can_say_so() {
    let (dir, scene) = synth("pair-crossing", 5, 40);
    let flag = scene.join("flag.csv");
    run(&scene, &flag, &["--cues", "colour"]);
    let config = dir.path().join("colour.toml");
    std::fs::write(&config, "[cue]\nenabled = [\"colour\"]\n").unwrap();
    let file = scene.join("file.csv");
    run(&scene, &file, &["--config", config.to_str().unwrap()]);
    assert_eq!(std::fs::read(&flag).unwrap(), std::fs::read(&file).unwrap());
    let all = scene.join("all.csv");
    run(&scene, &all, &["--cues", ALL]);
    assert_ne!(
        std::fs::read(&flag).unwrap(),
        std::fs::read(&all).unwrap(),
        "the other cues change the weights"
    );
}

#[test]
fn each_cue_alone_tracks() {
    let (_dir, scene) = synth("crowd-8", 6, 30);
    for cue in ["edges", "motion", "flow"] {
        let tracks = scene.join(format!("{cue}.csv"));
        run(&scene, &tracks, &["--cues", cue]);
        assert!(metrics(&scene, &tracks)["mota"].as_f64().is_some(), "{cue}");
    }
}

#[test]
fn all_cues_on_a_lighting_scene_report_scores_and_stage_times() {
    let (_dir, scene) = synth("lights-out", 9, 40);
    let tracks = scene.join("t.csv");
    let json = scene.join("run.jsonl");
    run(
        &scene,
        &tracks,
        &["--cues", ALL, "--json-out", json.to_str().unwrap()],
    );
    let m = metrics(&scene, &tracks);
    assert!(m["mota"].as_f64().is_some());
    let text = std::fs::read_to_string(&json).unwrap();
    let records: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(records.len(), 40);
    let last = &records[39];
    for stage in ["segment", "features", "edges", "motion", "flow", "filters"] {
        assert!(
            last["stages_ms"][stage].as_f64().is_some(),
            "stage {stage} missing: {}",
            last["stages_ms"]
        );
    }
    // Some target, some frame, has a score from each cue.
    for cue in ["colour", "edges", "motion", "flow"] {
        let seen = records.iter().any(|r| {
            r["targets"].as_array().unwrap().iter().any(|t| {
                t["cues"][cue]
                    .as_f64()
                    .is_some_and(|v| (0.0..=1.0).contains(&v))
            })
        });
        assert!(seen, "no target was scored by {cue}");
    }
}

#[test]
fn bad_cue_lists_and_configs_are_named() {
    let (dir, scene) = synth("single", 2, 3);
    let out = scene.join("t.csv");
    let base = common::run_args(
        &scene,
        &scene.join("rig.toml"),
        &scene.join("background"),
        &out,
    );
    let with = |extra: &[&str]| {
        let mut args = base.clone();
        args.extend(extra.iter().map(|s| s.to_string()));
        args
    };
    // A bad flag is a usage error (exit status 2), named.
    let usage = |args: Vec<String>| {
        let out = common::cuetrack(&common::strs(&args));
        assert_eq!(out.status.code(), Some(2), "a usage error, not a panic");
        String::from_utf8(out.stderr).unwrap()
    };
    let err = usage(with(&["--cues", "colour,sound"]));
    assert!(err.contains("\"sound\""), "{err}");
    let err = usage(with(&["--cues", "edges,edges"]));
    assert!(err.contains("twice"), "{err}");
    let config = dir.path().join("bad.toml");
    std::fs::write(&config, "[cue.flow]\ntolerance_px = -1.0\n").unwrap();
    let err = fails(&common::strs(&with(&[
        "--config",
        config.to_str().unwrap(),
    ])));
    assert!(err.contains("cue.flow.tolerance_px"), "{err}");
    std::fs::write(&config, "[cue.edges]\nlamda = 0.1\n").unwrap();
    let err = fails(&common::strs(&with(&[
        "--config",
        config.to_str().unwrap(),
    ])));
    assert!(err.contains("lamda"), "{err}");
}

#[test]
fn calibrate_prints_a_lambda_per_cue() {
    let (_dir, scene) = synth("pair-crossing", 4, 30);
    let json = ok(&[
        "cues",
        "calibrate",
        "--input",
        scene.to_str().unwrap(),
        "--json",
    ]);
    let report: serde_json::Value = serde_json::from_str(&json).unwrap();
    let cues: Vec<&str> = report
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["cue"].as_str().unwrap())
        .collect();
    assert_eq!(cues, ["edges", "motion", "flow"]);
    for c in report.as_array().unwrap() {
        assert!(c["samples"].as_u64().unwrap() > 20, "{c}");
        let lambda = c["lambda"].as_f64().unwrap();
        assert!(lambda > 0.0 && lambda < 0.5, "{c}");
        // A box 0.3 m off disagrees more than the true one.
        let off = c["displaced_disagreement"][2].as_f64().unwrap();
        assert!(off > c["true_disagreement"].as_f64().unwrap(), "{c}");
    }
}

#[test]
fn all_cues_same_tracks_on_both_backends() {
    let Some(ctx) = common::gpu() else { return };
    for (scenario, seed) in [("four-people", 21), ("lights-out", 3)] {
        let (_dir, scene) = synth(scenario, seed, 60);
        let cpu = scene.join("cpu.csv");
        let gpu = scene.join("gpu.csv");
        run(&scene, &cpu, &["--backend", "cpu", "--cues", ALL]);
        run(
            &scene,
            &gpu,
            &["--backend", "gpu", "--no-fallback", "--cues", ALL],
        );
        if ctx
            .features
            .contains(wgpu::Features::SHADER_F64 | wgpu::Features::SHADER_INT64)
        {
            assert!(
                std::fs::read(&cpu).unwrap() == std::fs::read(&gpu).unwrap(),
                "{scenario} seed {seed}: tracks differ between the backends with all cues"
            );
        }
    }
}
