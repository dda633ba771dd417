//! Bad input never panics: seeded random corruptions of valid files go through every
//! parser and must come back as `Ok` or as an error, never as a panic.

mod common;

use std::path::Path;

use cuetrack::eval::TrackTable;
use cuetrack::rig::{parse_rig, qualisys};
use cuetrack::synth::Scenario;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn mutations(text: &str, seed: u64, count: usize) -> Vec<String> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let alphabet = b"0123456789-+.,eE[]{}=\"'\n #xyz_aNn\x00";
    (0..count)
        .map(|_| {
            let mut bytes = text.as_bytes().to_vec();
            for _ in 0..rng.random_range(1..6) {
                if bytes.is_empty() {
                    break;
                }
                let at = rng.random_range(0..bytes.len());
                match rng.random_range(0..4) {
                    0 => bytes[at] = alphabet[rng.random_range(0..alphabet.len())],
                    1 => {
                        bytes.remove(at);
                    }
                    2 => bytes.insert(at, alphabet[rng.random_range(0..alphabet.len())]),
                    _ => bytes.truncate(at),
                }
            }
            String::from_utf8_lossy(&bytes).into_owned()
        })
        .collect()
}

#[test]
fn rig_parser_survives_corruption() {
    let good = include_str!("../calibration/ceiling4.toml");
    for text in mutations(good, 1, 3000) {
        let _ = parse_rig(&text, Path::new("fuzz.toml"));
    }
}

#[test]
fn qualisys_parser_survives_corruption() {
    let Some(dir) = common::shared_data("pose2sim-demo") else {
        return;
    };
    let good = std::fs::read_to_string(dir.join("Calib.qca.txt")).unwrap();
    for text in mutations(&good, 2, 3000) {
        let _ = qualisys::parse(&text, Path::new("fuzz.qca.txt"));
    }
}

#[test]
fn tracks_parser_survives_corruption() {
    let good = "frame,id,x,y,z\n0,1,0.5,1.5,0\n0,2,-1.25,2,0\n1,1,0.6,1.4,0\n3,7,1e3,-2,0.1\n";
    for text in mutations(good, 3, 5000) {
        let _ = TrackTable::from_reader(text.as_bytes(), Path::new("fuzz.csv"));
    }
}

#[test]
fn scenario_parser_survives_corruption() {
    let good = include_str!("../fixtures/scenario-example.toml");
    for text in mutations(good, 4, 2000) {
        if let Ok(s) = toml::from_str::<Scenario>(&text) {
            let _ = s.validate();
        }
    }
}

/// The fuzzers start from these seeds: each must be a valid input, so that mutations begin
/// deep inside each parser rather than at its first error.
#[test]
fn the_fuzz_seeds_are_valid_inputs() {
    let seeds = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/seeds");
    let read = |p: &str| std::fs::read_to_string(seeds.join(p)).unwrap();
    let at = Path::new("seed");
    parse_rig(&read("rig_toml/ceiling4.toml"), at).unwrap();
    cuetrack::track::parse_config(&read("tracker_config/tracker.toml"), "seed").unwrap();
    Scenario::parse(
        &read("scenario_toml/scenario-example.toml"),
        &seeds.join("scenario_toml/x.toml"),
    )
    .unwrap();
    let rig = qualisys::parse(&read("qualisys_xml/calib.qca.txt"), at).unwrap();
    assert_eq!(rig.cameras().len(), 2);
    let wildtrack = cuetrack::rig::wildtrack::parse_numbers;
    assert_eq!(
        wildtrack(&read("wildtrack_xml/intr.xml"), at, "camera_matrix", 9)
            .unwrap()
            .len(),
        9
    );
    wildtrack(
        &read("wildtrack_xml/intr.xml"),
        at,
        "distortion_coefficients",
        5,
    )
    .unwrap();
    wildtrack(&read("wildtrack_xml/extr.xml"), at, "rvec", 3).unwrap();
    wildtrack(&read("wildtrack_xml/extr.xml"), at, "tvec", 3).unwrap();
    TrackTable::from_reader(read("tracks_csv/tracks.csv").as_bytes(), at).unwrap();
    TrackTable::from_reader(read("tracks_csv/mot.txt").as_bytes(), at).unwrap();
    for p in ["points_csv/header.csv", "points_csv/plain.csv"] {
        cuetrack::rig::points::parse_points(&read(p), at).unwrap();
    }
    for entry in std::fs::read_dir(seeds.join("link_request")).unwrap() {
        let text = std::fs::read_to_string(entry.unwrap().path()).unwrap();
        cuetrack::link::protocol::parse_request(&text).unwrap();
    }
}
