//! The command line, end to end: what a user types, what comes out.

mod common;

use std::path::{Path, PathBuf};

use common::{fails, ok};
use cuetrack::rig::wildtrack;
use glam::DVec2;

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn read_tree(root: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut files = Vec::new();
    let mut stack = vec![root.to_owned()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                files.push((
                    path.strip_prefix(root).unwrap().to_owned(),
                    std::fs::read(&path).unwrap(),
                ));
            }
        }
    }
    files.sort();
    files
}

#[test]
fn synth_is_deterministic_and_its_truth_scores_perfectly() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("c"),
    );
    let pair_crossing = |seed: &str, frames: &str, out: &Path| {
        ok(&[
            "synth",
            "--scenario",
            "pair-crossing",
            "--seed",
            seed,
            "--frames",
            frames,
            "--out",
            s(out),
        ]);
    };
    pair_crossing("5", "8", &a);
    pair_crossing("5", "8", &b);
    pair_crossing("6", "8", &c);
    // Rendering into a used folder replaces the old frames instead of mixing with them.
    pair_crossing("5", "3", &b);
    assert!(!b.join("frames/north-east/000003.png").exists());
    pair_crossing("5", "8", &b);
    let (ta, tb) = (read_tree(&a), read_tree(&b));
    assert_eq!(
        ta.len(),
        6 + 4 * (30 + 8),
        "rig, scenario, gt, lighting, cameras, objects and the PNGs"
    );
    assert!(
        ta == tb,
        "same scenario and seed must give byte-identical output"
    );
    assert_ne!(
        std::fs::read(a.join("gt.csv")).unwrap(),
        std::fs::read(c.join("gt.csv")).unwrap()
    );
    for name in ["north-east", "north-west", "south-west", "south-east"] {
        assert!(a.join("frames").join(name).join("000007.png").exists());
        assert!(a.join("background").join(name).join("000029.png").exists());
    }
    let gt = s(&a.join("gt.csv")).to_owned();
    let json = ok(&["eval", "--gt", &gt, "--tracks", &gt, "--json"]);
    let m: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(m["mota"], 1.0);
    assert_eq!(m["idf1"], 1.0);
    assert_eq!(m["objects"], 16, "two people inside the area for 8 frames");
    for key in [
        "motp_m",
        "idp",
        "idr",
        "precision",
        "recall",
        "id_switches",
        "fragmentations",
        "false_positives",
        "misses",
        "matches",
        "mostly_tracked",
        "partly_tracked",
        "mostly_lost",
    ] {
        assert!(m.get(key).is_some(), "missing {key}");
    }
    // The resolved scenario regenerates the same output.
    let d = dir.path().join("d");
    ok(&[
        "synth",
        "--scenario",
        s(&a.join("scenario.toml")),
        "--out",
        s(&d),
    ]);
    assert!(
        read_tree(&d) == ta,
        "scenario.toml alone must regenerate the output"
    );
}

#[test]
fn synth_lists_scenarios_and_rejects_unknown_ones() {
    let list = ok(&["synth", "--list"]);
    for name in [
        "single",
        "pair-crossing",
        "four-people",
        "crowd-8",
        "similar-clothes",
        "enter-leave",
        "lights-dim",
        "lights-out",
        "flicker",
        "exposure-jump",
        "warm-light",
        "dim-for-good",
        "blackout",
    ] {
        assert!(
            list.lines().any(|l| l.starts_with(name)),
            "{name} missing from --list"
        );
    }
    let err = fails(&["synth", "--scenario", "nope", "--out", "/tmp/never"]);
    assert!(err.contains("unknown scenario \"nope\""), "{err}");
}

#[test]
fn rig_show_and_project_on_the_shipped_rig() {
    let rig = repo("calibration/ceiling4.toml");
    let table = ok(&["rig", "show", s(&rig)]);
    assert_eq!(
        table.lines().filter(|l| l.contains("752x480")).count(),
        4,
        "{table}"
    );
    let dir = tempfile::tempdir().unwrap();
    let points = dir.path().join("p.csv");
    std::fs::write(&points, "x,y,z\n0,0,0\n0,0,1.8\n0,0,-50\n").unwrap();
    let csv = ok(&["rig", "project", "--rig", s(&rig), "--points", s(&points)]);
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "point,camera,u,v,visible");
    assert_eq!(lines.len(), 1 + 3 * 4);
    assert!(
        lines[1..5].iter().all(|l| l.ends_with(",1")),
        "the centre is seen by every camera: {csv}"
    );
    // A header may name more columns, in any order.
    std::fs::write(&points, "# checkpoints\nid,z,x,y\n7,0,1.5,-0.5\n").unwrap();
    let named = ok(&["rig", "project", "--rig", s(&rig), "--points", s(&points)]);
    // Without a header, too.
    std::fs::write(&points, "1.5,-0.5,0\n").unwrap();
    let plain = ok(&["rig", "project", "--rig", s(&rig), "--points", s(&points)]);
    assert_eq!(plain.lines().count(), 5);
    assert_eq!(plain, named);
}

#[test]
fn bad_input_gets_a_clear_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "[area]\npolygon_m = [[0,0],[1,0],[1,1]]\n[[camera]]\nname = 3\n",
    )
    .unwrap();
    let err = fails(&["rig", "show", s(&bad)]);
    assert!(err.contains("bad.toml") && err.contains("line 4"), "{err}");
    let points = dir.path().join("p.csv");
    std::fs::write(&points, "x,y,z\n1,2,3\n1,two,3\n").unwrap();
    let err = fails(&[
        "rig",
        "project",
        "--rig",
        s(&repo("calibration/ceiling4.toml")),
        "--points",
        s(&points),
    ]);
    assert!(err.contains("p.csv line 3"), "{err}");
    let gt = dir.path().join("gt.csv");
    std::fs::write(&gt, "frame,id,x,y,z\n0,1,0,0,0\n0,1,1,1,0\n").unwrap();
    let err = fails(&["eval", "--gt", s(&gt), "--tracks", s(&gt)]);
    assert!(
        err.contains("gt.csv line 3") && err.contains("twice"),
        "{err}"
    );
    let err = fails(&[
        "eval",
        "--gt",
        s(&dir.path().join("missing.csv")),
        "--tracks",
        s(&gt),
    ]);
    assert!(err.contains("missing.csv"), "{err}");
}

#[test]
fn wildtrack_import_and_project_reproduce_the_annotated_boxes() {
    let Some(data) = common::shared_data("wildtrack") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let rig = dir.path().join("w.toml");
    ok(&[
        "rig",
        "import",
        "--format",
        "wildtrack",
        "--from",
        s(&data.join("calibrations")),
        "--out",
        s(&rig),
    ]);
    let shown = ok(&["rig", "show", s(&rig)]);
    assert!(
        shown.contains("CVLab1") && shown.contains("IDIAP3"),
        "{shown}"
    );
    // Foot and head points of every annotated person in a sample of frames, through the CLI.
    let mut points = String::from("x,y,z\n");
    let mut boxes = Vec::new(); // (point index of the foot, view, xmin, ymin, xmax, ymax)
    for frame in (0..=995).step_by(45) {
        let text =
            std::fs::read_to_string(data.join(format!("annotations_positions/{frame:08}.json")))
                .unwrap();
        let people: serde_json::Value = serde_json::from_str(&text).unwrap();
        for p in people.as_array().unwrap() {
            let id = p["positionID"].as_u64().unwrap() as u32;
            let DVec2 { x, y } = wildtrack::position_id_to_ground_m(id);
            let foot = boxes.len() * 2;
            points.push_str(&format!("{x},{y},0\n{x},{y},1.8\n"));
            let views: Vec<[i64; 5]> = p["views"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| {
                    ["viewNum", "xmin", "ymin", "xmax", "ymax"].map(|k| v[k].as_i64().unwrap())
                })
                .collect();
            boxes.push((foot, views));
        }
    }
    let pts = dir.path().join("pts.csv");
    std::fs::write(&pts, points).unwrap();
    let csv = ok(&["rig", "project", "--rig", s(&rig), "--points", s(&pts)]);
    let names = wildtrack::CAMERA_NAMES;
    let (width, height) = wildtrack::IMAGE_SIZE_PX;
    let mut uv = std::collections::HashMap::new();
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if let (Ok(i), Ok(u), Ok(v)) = (
            f[0].parse::<usize>(),
            f[2].parse::<f64>(),
            f[3].parse::<f64>(),
        ) {
            uv.insert((i, f[1].to_owned()), (u, v));
        }
    }
    let (mut foot_d, mut head_d) = (Vec::new(), Vec::new());
    for (foot, views) in &boxes {
        for [view, x0, y0, x1, y1] in views {
            // Boxes cut by the image border have no true bottom or top edge.
            if *x0 <= 0 || *y0 <= 0 || *x1 >= width as i64 - 1 || *y1 >= height as i64 - 1 {
                continue;
            }
            let name = names[*view as usize].to_owned();
            let (Some(f), Some(h)) = (uv.get(&(*foot, name.clone())), uv.get(&(*foot + 1, name)))
            else {
                continue;
            };
            foot_d
                .push((((x0 + x1) as f64 / 2.0 - f.0).powi(2) + (*y1 as f64 - f.1).powi(2)).sqrt());
            head_d.push((h.1 - *y0 as f64).abs());
        }
    }
    foot_d.sort_by(f64::total_cmp);
    head_d.sort_by(f64::total_cmp);
    let (foot, head) = (foot_d[foot_d.len() / 2], head_d[head_d.len() / 2]);
    eprintln!(
        "CLI on {} boxes: median foot {foot:.2} px, head {head:.2} px",
        foot_d.len()
    );
    assert!(foot <= 10.0 && head <= 4.0);
}

#[test]
fn scenario_file_with_its_own_rig() {
    let dir = tempfile::tempdir().unwrap();
    // Two of the ceiling cameras at a quarter of the resolution.
    let full = std::fs::read_to_string(repo("calibration/ceiling4.toml")).unwrap();
    let mut small =
        String::from("[area]\npolygon_m = [[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]]\n");
    for block in full.split("[[camera]]").skip(1).take(2) {
        small.push_str("\n[[camera]]");
        for line in block.lines() {
            let scaled = |key: &str, div: f64| {
                line.strip_prefix(key)
                    .and_then(|v| v.trim().parse::<f64>().ok())
                    .map(|v| format!("{key}{}", v / div))
            };
            let line = scaled("width_px = ", 4.0)
                .or_else(|| scaled("height_px = ", 4.0))
                .or_else(|| scaled("fx_px = ", 4.0))
                .or_else(|| scaled("fy_px = ", 4.0))
                .or_else(|| scaled("cx_px = ", 4.0))
                .or_else(|| scaled("cy_px = ", 4.0))
                .unwrap_or_else(|| line.to_owned());
            small.push_str(&line);
            small.push('\n');
        }
    }
    std::fs::create_dir_all(dir.path().join("rigs")).unwrap();
    std::fs::write(dir.path().join("rigs/small.toml"), &small).unwrap();
    let scenario = dir.path().join("walk.toml");
    std::fs::write(&scenario, "name = \"walk\"\nrig = \"rigs/small.toml\"\nseed = 9\nframes = 5\nbackground_frames = 2\n[people]\nstart_inside = 2\n").unwrap();
    let out = dir.path().join("out");
    ok(&["rig", "show", s(&dir.path().join("rigs/small.toml"))]);
    ok(&["synth", "--scenario", s(&scenario), "--out", s(&out)]);
    let png = image::open(out.join("frames/north-east/000004.png")).unwrap();
    assert_eq!((png.width(), png.height()), (188, 120));
    assert!(out.join("background/north-west/000001.png").exists());
    assert!(
        !out.join("frames/south-west").exists(),
        "only the rig's two cameras"
    );
    let resolved = std::fs::read_to_string(out.join("scenario.toml")).unwrap();
    assert!(
        resolved.contains("rig = \"rig.toml\"") && resolved.contains("seed = 9"),
        "{resolved}"
    );
}

#[test]
fn a_tracking_area_too_large_for_the_scan_grid_is_refused() {
    let (_dir, scene) = common::synth("pair-crossing", 3, 2);
    let rig = std::fs::read_to_string(scene.join("rig.toml")).unwrap();
    let start = rig.find("polygon_m = [").unwrap();
    let end = start + rig[start..].find('\n').unwrap();
    let huge = format!(
        "{}polygon_m = [[-1e7, -1e7], [1e7, -1e7], [1e7, 1e7], [-1e7, 1e7]]{}",
        &rig[..start],
        &rig[end..]
    );
    let huge_rig = scene.join("huge.toml");
    std::fs::write(&huge_rig, huge).unwrap();
    let out = scene.join("tracks.csv");
    let mut args = common::run_args(&scene, &huge_rig, &scene.join("background"), &out);
    args.extend(["--frames", "1"].map(String::from));
    let err = fails(&common::strs(&args));
    assert!(
        err.contains("detect.max_cells") && err.contains("cells"),
        "{err}"
    );
}

#[test]
fn a_closed_stdout_ends_a_command_quietly() {
    let (_dir, scene) = common::synth("pair-crossing", 3, 2);
    let gt = scene.join("gt.csv");
    for args in [
        vec!["eval", "--gt", s(&gt), "--tracks", s(&gt)],
        vec!["run", "--print-config"],
        vec!["rig", "show", s(&scene.join("rig.toml"))],
    ] {
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_cuetrack"))
            .args(&args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        // The reader goes before the command writes: `cuetrack ... | true`.
        drop(child.stdout.take());
        let output = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(
            output.status.success() && !stderr.contains("panicked"),
            "{args:?}: {}\n{stderr}",
            output.status
        );
    }
}
