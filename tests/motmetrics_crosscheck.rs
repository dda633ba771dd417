//! cuetrack's evaluation against the reference implementations: CLEAR-MOT and identity
//! metrics against py-motmetrics 1.4.0, HOTA (with DetA, AssA, LocA and their recall and
//! precision parts) against TrackEval 1.3.0, the TrackEval authors' `trackeval` package.
//!
//! Inputs: WILDTRACK's annotated ground-plane positions (real trajectories) against
//! themselves and against corrupted copies (noise, dropped and false detections, identity
//! swaps and fragmented identities), several seeds, plus hand-made edge cases. Counts
//! must agree exactly, ratios, MOTP and the HOTA family to 1e-6.
//!
//! Needs `python3` with `motmetrics==1.4.0` and `trackeval==1.3.0` (`.ci/run` installs
//! them). Outside CI a missing interpreter or package skips with a printed reason; under
//! `CI=true` it fails.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use cuetrack::eval::{self, Metrics, TrackPoint, TrackTable};
use cuetrack::rig::wildtrack;
use glam::{DVec2, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

fn motmetrics_available() -> bool {
    let ok = Command::new("python3")
        .args([
            "-c",
            "import motmetrics; assert motmetrics.__version__ == '1.4.0', motmetrics.__version__",
        ])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        common::skip_or_fail("python3 with motmetrics==1.4.0 is not installed");
        return false;
    }
    let ok = Command::new("python3")
        .args([
            "-c",
            "import importlib.metadata as m; assert m.version('trackeval') == '1.3.0'",
        ])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        common::skip_or_fail("python3 with trackeval==1.3.0 is not installed");
    }
    ok
}

fn wildtrack_truth() -> Option<TrackTable> {
    let dir = common::shared_data("wildtrack")?.join("annotations_positions");
    #[derive(Deserialize)]
    struct Person {
        #[serde(rename = "personID")]
        person_id: u64,
        #[serde(rename = "positionID")]
        position_id: u32,
    }
    let mut table = TrackTable::default();
    for frame in (0..=995).step_by(5) {
        let text = std::fs::read_to_string(dir.join(format!("{frame:08}.json"))).unwrap();
        let people: Vec<Person> = serde_json::from_str(&text).unwrap();
        for p in people {
            let g = wildtrack::position_id_to_ground_m(p.position_id);
            let point = TrackPoint {
                id: p.person_id,
                position_m: g.extend(0.0),
            };
            assert!(
                table.insert(frame as u64, point),
                "person {} twice in frame {frame}",
                p.person_id
            );
        }
    }
    Some(table)
}

/// A corrupted copy of `truth`: noise, misses, false tracks, swaps and fragments.
fn corrupt(truth: &TrackTable, seed: u64) -> TrackTable {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise_m = rng.random_range(0.05..0.4);
    let drop = rng.random_range(0.02..0.2);
    let false_rate = rng.random_range(0.0..0.15);
    let mut relabel: std::collections::HashMap<u64, u64> = std::collections::HashMap::new();
    let mut next_id = 10_000;
    let mut out = TrackTable::default();
    for (frame, rows) in &truth.frames {
        // Occasionally swap two people's track ids, or give one a fresh id (fragment).
        if rows.len() >= 2 && rng.random_bool(0.05) {
            let a = rows[rng.random_range(0..rows.len())].id;
            let b = rows[rng.random_range(0..rows.len())].id;
            let (la, lb) = (
                *relabel.get(&a).unwrap_or(&a),
                *relabel.get(&b).unwrap_or(&b),
            );
            relabel.insert(a, lb);
            relabel.insert(b, la);
        }
        if !rows.is_empty() && rng.random_bool(0.05) {
            let a = rows[rng.random_range(0..rows.len())].id;
            relabel.insert(a, next_id);
            next_id += 1;
        }
        for p in rows {
            if rng.random_bool(drop) {
                continue;
            }
            let offset =
                DVec2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)) * noise_m;
            let id = *relabel.get(&p.id).unwrap_or(&p.id);
            out.insert(
                *frame,
                TrackPoint {
                    id,
                    position_m: p.position_m + offset.extend(0.0),
                },
            );
        }
        let n_false = (rows.len() as f64 * false_rate).round() as usize;
        for _ in 0..n_false {
            let at = DVec3::new(
                rng.random_range(-3.0..9.0),
                rng.random_range(-9.0..27.0),
                0.0,
            );
            out.insert(
                *frame,
                TrackPoint {
                    id: 50_000 + rng.random_range(0..40),
                    position_m: at,
                },
            );
        }
    }
    out
}

fn write(table: &TrackTable, path: &Path) {
    let mut bytes = Vec::new();
    table.write(&mut bytes).unwrap();
    std::fs::write(path, bytes).unwrap();
}

fn reference(script: &str, gt: &Path, tracks: &Path, threshold_m: f64) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/reference")
        .join(script);
    let out = Command::new("python3")
        .arg(&script)
        .arg(gt)
        .arg(tracks)
        .arg(threshold_m.to_string())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{} failed: {}",
        script.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn compare(label: &str, ours: &Metrics, theirs: &serde_json::Value) {
    let count = |k: &str| {
        theirs[k]
            .as_u64()
            .unwrap_or_else(|| panic!("{label}: motmetrics gave no {k}: {theirs}"))
    };
    let counts = [
        ("num_switches", ours.id_switches),
        ("num_fragmentations", ours.fragmentations),
        ("num_false_positives", ours.false_positives),
        ("num_misses", ours.misses),
        ("num_matches", ours.matches),
        ("num_detections", ours.detections),
        ("num_objects", ours.objects),
        ("num_predictions", ours.predictions),
        ("num_unique_objects", ours.unique_objects),
        ("mostly_tracked", ours.mostly_tracked),
        ("partially_tracked", ours.partly_tracked),
        ("mostly_lost", ours.mostly_lost),
    ];
    for (k, v) in counts {
        assert_eq!(v, count(k), "{label}: {k}");
    }
    for (k, v) in [
        ("idtp", ours.idtp),
        ("idfp", ours.idfp),
        ("idfn", ours.idfn),
    ] {
        assert_eq!(v as f64, theirs[k].as_f64().unwrap(), "{label}: {k}");
    }
    let ratios = [
        ("mota", ours.mota),
        ("motp", ours.motp_m),
        ("idf1", ours.idf1),
        ("idp", ours.idp),
        ("idr", ours.idr),
        ("precision", ours.precision),
        ("recall", ours.recall),
    ];
    for (k, v) in ratios {
        match (v, theirs[k].as_f64()) {
            (Some(a), Some(b)) => {
                assert!((a - b).abs() <= 1e-6, "{label}: {k} {a} vs motmetrics {b}")
            }
            (None, None) => {}
            (a, b) => panic!("{label}: {k} {a:?} vs motmetrics {b:?}"),
        }
    }
}

fn compare_hota(label: &str, ours: &Metrics, theirs: &serde_json::Value) {
    let h = &ours.hota;
    for (k, a) in [
        ("hota", h.hota),
        ("deta", h.deta),
        ("assa", h.assa),
        ("loca", h.loca),
        ("detre", h.detre),
        ("detpr", h.detpr),
        ("assre", h.assre),
        ("asspr", h.asspr),
    ] {
        let b = theirs[k]
            .as_f64()
            .unwrap_or_else(|| panic!("{label}: TrackEval gave no {k}: {theirs}"));
        assert!((a - b).abs() <= 1e-6, "{label}: {k} {a} vs TrackEval {b}");
    }
}

fn check(
    label: &str,
    gt: &TrackTable,
    tracks: &TrackTable,
    threshold_m: f64,
    dir: &Path,
) -> Metrics {
    let (gt_path, tr_path): (PathBuf, PathBuf) = (
        dir.join(format!("{label}-gt.csv")),
        dir.join(format!("{label}-tr.csv")),
    );
    write(gt, &gt_path);
    write(tracks, &tr_path);
    // Evaluate what was written, as `cuetrack eval` would.
    let ours = eval::evaluate(
        &TrackTable::read(&gt_path).unwrap(),
        &TrackTable::read(&tr_path).unwrap(),
        threshold_m,
    )
    .unwrap();
    compare(
        label,
        &ours,
        &reference("motmetrics_eval.py", &gt_path, &tr_path, threshold_m),
    );
    compare_hota(
        label,
        &ours,
        &reference("trackeval_hota.py", &gt_path, &tr_path, threshold_m),
    );
    ours
}

#[test]
fn agrees_with_motmetrics_on_wildtrack_trajectories() {
    if !motmetrics_available() {
        return;
    }
    let Some(truth) = wildtrack_truth() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let perfect = check("self", &truth, &truth, 1.0, dir.path());
    assert_eq!((perfect.mota, perfect.idf1), (Some(1.0), Some(1.0)));
    assert_eq!((perfect.hota.hota, perfect.hota.loca), (1.0, 1.0));
    for seed in [1u64, 2, 3, 4, 5, 6] {
        let tracks = corrupt(&truth, seed);
        let threshold = [1.0, 0.5, 0.3][seed as usize % 3];
        let m = check(
            &format!("seed{seed}"),
            &truth,
            &tracks,
            threshold,
            dir.path(),
        );
        assert!(
            m.id_switches > 0 && m.false_positives > 0 && m.misses > 0,
            "seed {seed}: the corruption must exercise every count"
        );
        assert!(m.hota.hota > 0.0 && m.hota.hota < 1.0 && m.hota.assa < 1.0);
        eprintln!(
            "seed {seed}: MOTA {:.4} IDF1 {:.4} HOTA {:.4} switches {} frag {}",
            m.mota.unwrap(),
            m.idf1.unwrap(),
            m.hota.hota,
            m.id_switches,
            m.fragmentations
        );
    }
}

#[test]
fn agrees_with_motmetrics_on_edge_cases() {
    if !motmetrics_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    // Small crowded random scenes: many ambiguous assignments, frames with only tracks or
    // only truth, people who vanish and come back.
    for case in 0..8 {
        let (mut gt, mut tr) = (TrackTable::default(), TrackTable::default());
        let people = rng.random_range(1..7);
        for frame in 0..60u64 {
            for id in 0..people {
                if rng.random_bool(0.85) {
                    let p = DVec3::new(
                        (frame as f64 * 0.05 + id as f64) % 3.0,
                        id as f64 * 0.4,
                        0.0,
                    );
                    gt.insert(frame, TrackPoint { id, position_m: p });
                    if rng.random_bool(0.8) {
                        let jitter = DVec3::new(
                            rng.random_range(-0.5..0.5),
                            rng.random_range(-0.5..0.5),
                            0.0,
                        );
                        let hid = if rng.random_bool(0.1) {
                            rng.random_range(0..people + 2)
                        } else {
                            id
                        };
                        tr.insert(
                            frame + rng.random_range(0..2),
                            TrackPoint {
                                id: hid + 100,
                                position_m: p + jitter,
                            },
                        );
                    }
                }
            }
        }
        check(&format!("edge{case}"), &gt, &tr, 0.6, dir.path());
    }
}
