//! `eval`'s HOTA fields, MOTChallenge rows and plots, `run --print-config`, and
//! `bench --sweep --plot`, through the binary.

mod common;

use std::path::Path;

use common::{ok, s};

/// A PNG that decodes and is not a blank canvas.
fn assert_drawn(path: &Path) {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    let drawn = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
    assert!(
        drawn * 100 > (img.width() * img.height()) as usize,
        "{}: only {drawn} pixels drawn",
        path.display()
    );
}

#[test]
fn eval_reports_hota_reads_mot_rows_and_plots() {
    let (dir, scene) = common::synth("pair-crossing", 5, 30);
    let tracks = dir.path().join("tracks.csv");
    let mot = dir.path().join("tracks.txt");
    let mut args = common::run_args(
        &scene,
        &scene.join("rig.toml"),
        &scene.join("background"),
        &tracks,
    );
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    ok(&refs);
    args.extend(["--out-format".into(), "mot".into()]);
    if let Some(i) = args.iter().position(|a| a == s(&tracks)) {
        args[i] = s(&mot).to_owned();
    }
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    ok(&refs);
    let first_frame = |path: &Path, skip: usize| -> u64 {
        let text = std::fs::read_to_string(path).unwrap();
        let line = text.lines().nth(skip).unwrap_or_default().to_owned();
        line.split(',').next().unwrap_or_default().parse().unwrap()
    };
    assert_eq!(
        first_frame(&mot, 0),
        first_frame(&tracks, 1) + 1,
        "MOT rows count frames from 1, cuetrack's CSV from 0"
    );
    let gt = scene.join("gt.csv");
    let plots = dir.path().join("plots");
    let json = |tracks: &Path, extra: &[&str]| -> serde_json::Value {
        let mut a = vec!["eval", "--gt", s(&gt), "--tracks", s(tracks), "--json"];
        a.extend_from_slice(extra);
        serde_json::from_str(&ok(&a)).unwrap()
    };
    let csv = json(&tracks, &["--plot", s(&plots)]);
    for key in [
        "hota", "deta", "assa", "loca", "detre", "detpr", "assre", "asspr",
    ] {
        let v = csv[key]
            .as_f64()
            .unwrap_or_else(|| panic!("no {key} in {csv}"));
        assert!((0.0..=1.0).contains(&v), "{key} {v}");
    }
    assert!(csv["hota"].as_f64().unwrap() > 0.5, "{csv}");
    // The same tracks as MOT rows score the same.
    assert_eq!(json(&mot, &[]), csv);
    assert_drawn(&plots.join("trajectories.png"));
    assert_drawn(&plots.join("metrics.png"));
}

#[test]
fn print_config_is_a_config_file_that_run_accepts() {
    let printed = ok(&[
        "run",
        "--print-config",
        "--particles",
        "1234",
        "--cues",
        "colour",
    ]);
    assert!(printed.contains("particles = 1234"), "{printed}");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("tracker.toml");
    std::fs::write(&path, &printed).unwrap();
    let again = ok(&["run", "--print-config", "--config", s(&path)]);
    assert_eq!(again, printed, "printing what was printed changes nothing");
}

#[test]
fn bench_sweep_writes_a_table_and_a_plot() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("sweep.png");
    let out = ok(&[
        "bench",
        "--sweep",
        "particles",
        "--values",
        "200,400",
        "--targets",
        "2",
        "--iterations",
        "3",
        "--plot",
        s(&png),
    ]);
    let rows: Vec<&str> = out
        .lines()
        .filter(|l| l.trim_start().starts_with("200") || l.trim_start().starts_with("400"))
        .collect();
    assert_eq!(rows.len(), 2, "{out}");
    assert_drawn(&png);
}

#[test]
fn overlays_scale_and_encode_as_asked_and_occupancy_maps_are_drawn() {
    let (dir, scene) = common::synth("pair-crossing", 5, 6);
    let (overlay, occupancy) = (dir.path().join("overlay"), dir.path().join("occupancy"));
    let mut args = common::run_args(
        &scene,
        &scene.join("rig.toml"),
        &scene.join("background"),
        &dir.path().join("tracks.csv"),
    );
    args.extend(
        [
            "--overlay",
            s(&overlay),
            "--overlay-scale",
            "0.75",
            "--overlay-format",
            "png",
            "--occupancy-out",
            s(&occupancy),
        ]
        .map(String::from),
    );
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    ok(&refs);
    let png = image::open(overlay.join("000005.png")).unwrap();
    // Four 752x480 views at three quarters, two by two, under a header strip (its legend
    // on two lines).
    assert_eq!(png.width(), 2 * 564);
    assert!(png.height() > 2 * 360 + 20 && png.height() < 2 * 360 + 70);
    assert_drawn(&occupancy.join("000005.png"));
    let bad = common::cuetrack(&[
        "run",
        "--input",
        s(&scene),
        "--out",
        s(&dir.path().join("t.csv")),
        "--overlay",
        s(&overlay),
        "--overlay-scale",
        "2",
    ]);
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(
        !bad.status.success() && stderr.contains("(0, 1]"),
        "{stderr}"
    );
}
