//! The renderer and the camera model agree: people appear in the images exactly where
//! projecting their ground truth through the rig says, lens distortion included.

mod common;

use std::path::Path;

use cuetrack::eval::TrackTable;
use cuetrack::geometry::{BoxRegion, PersonBox};
use cuetrack::rig::Rig;
use cuetrack::synth::{self, Scenario};
use glam::DVec2;

#[test]
fn people_are_drawn_where_the_rig_projects_them() {
    let mut scenario = Scenario::builtin("single").unwrap();
    scenario.background_frames = 1;
    scenario.lighting.noise_sigma = 0.0;
    let dir = tempfile::tempdir().unwrap();
    synth::generate(&scenario, 21, 3, dir.path(), &|_| {}).unwrap();
    let rig = Rig::load(&dir.path().join("rig.toml")).unwrap();
    let gt = TrackTable::read(&dir.path().join("gt.csv")).unwrap();
    let person = gt.frames[&2][0].position_m;
    let body = PersonBox {
        size_x_m: 0.5,
        size_y_m: 0.5,
        height_m: 1.95,
    };
    let mut checked = 0;
    for camera in rig.cameras() {
        let BoxRegion::InImage { clipped, full } = body.project(camera, person) else {
            continue;
        };
        if clipped != full {
            continue;
        }
        let frame = image::open(
            dir.path()
                .join(format!("frames/{}/000002.png", camera.name())),
        )
        .unwrap()
        .to_rgb8();
        let empty = image::open(
            dir.path()
                .join(format!("background/{}/000000.png", camera.name())),
        )
        .unwrap()
        .to_rgb8();
        let changed = |i: u32, j: u32| {
            let (a, b) = (frame.get_pixel(i, j).0, empty.get_pixel(i, j).0);
            a.iter()
                .zip(b)
                .map(|(x, y)| (*x as i32 - y as i32).abs())
                .max()
                .unwrap_or(0)
                > 12
        };
        // Pixels that changed: inside the projected box, and in a ring just around it.
        let (cols, rows) = clipped.pixel_ranges();
        let inside = rows
            .clone()
            .flat_map(|j| cols.clone().map(move |i| (i, j)))
            .filter(|&(i, j)| changed(i, j))
            .count();
        let area = (cols.len() * rows.len()) as f64;
        assert!(
            inside as f64 > 0.25 * area,
            "{}: only {inside} of {area} box pixels show the person",
            camera.name()
        );
        // The topmost drawn pixels are the top of the head, directly above the ground point:
        // they must lie on the projection (a curve, under distortion) of the head's region.
        let top = rows
            .clone()
            .find(|&j| cols.clone().filter(|&i| changed(i, j)).count() >= 2)
            .unwrap();
        let drawn: Vec<u32> = cols.clone().filter(|&i| changed(i, top)).collect();
        let crown = DVec2::new(
            drawn.iter().sum::<u32>() as f64 / drawn.len() as f64,
            top as f64,
        );
        // The head is a sphere of about 0.1 m (plus hair), so its silhouette's top may lie
        // up to that far from the vertical: search the disc of that radius.
        let mut off_px = f64::INFINITY;
        for cm in 140..=200 {
            for k in 0..24 {
                for r_m in [0.0, 0.04, 0.08, 0.12] {
                    let a = k as f64 * std::f64::consts::TAU / 24.0;
                    let p =
                        person + glam::DVec3::new(r_m * a.cos(), r_m * a.sin(), cm as f64 / 100.0);
                    if let Some(px) = camera.project(p) {
                        off_px = off_px.min((px - crown).length());
                    }
                }
            }
        }
        eprintln!(
            "{}: head top {off_px:.2} px from the projected head region",
            camera.name()
        );
        assert!(
            off_px < 4.0,
            "{}: head top drawn {off_px:.1} px from the projected vertical",
            camera.name()
        );
        // Far from the person (2 m to the side on the floor, outside any shadow), nothing changed.
        let away =
            person.truncate() + DVec2::new(2.0, 2.0) * if person.x > 0.0 { -1.0 } else { 1.0 };
        if let Some(p) = camera
            .projection(away.extend(1.0))
            .visible
            .then(|| camera.project(away.extend(1.0)).unwrap())
        {
            assert!(
                !changed(p.x.round() as u32, p.y.round() as u32),
                "{}: change far from the person",
                camera.name()
            );
        }
        checked += 1;
    }
    assert!(
        checked >= 2,
        "the person must be wholly in view of at least two cameras"
    );
}

/// hall16's promise: every floor point of its 20 x 20 m area, edges and corners included,
/// is seen whole (the paper's 0.2 x 0.3 x 1.8 m person box, all eight corners inside the
/// image, in either orientation) by at least 3 cameras; in fact by at least 8.
#[test]
fn every_hall16_floor_point_is_seen_whole_by_at_least_three_cameras() {
    let rig = synth::hall16_rig();
    assert_eq!(rig.cameras().len(), 16);
    let (min, max) = rig.area().bounds_m();
    assert_eq!((max - min).to_array(), [20.0, 20.0]);
    let boxes = [
        PersonBox {
            size_x_m: 0.2,
            size_y_m: 0.3,
            height_m: 1.8,
        },
        PersonBox {
            size_x_m: 0.3,
            size_y_m: 0.2,
            height_m: 1.8,
        },
    ];
    let step = 0.2;
    let n = ((max.x - min.x) / step).round() as usize;
    let mut fewest = (usize::MAX, DVec2::ZERO);
    for i in 0..=n {
        for j in 0..=n {
            let p = min + DVec2::new(i as f64, j as f64) * step;
            let seen = rig
                .cameras()
                .iter()
                .filter(|c| boxes.iter().all(|b| synth::sees_whole(c, b, p.extend(0.0))))
                .count();
            if seen < fewest.0 {
                fewest = (seen, p);
            }
        }
    }
    println!(
        "fewest cameras seeing a floor point whole: {} at {:?}",
        fewest.0, fewest.1
    );
    assert!(
        fewest.0 >= 8,
        "only {} cameras see {:?} whole",
        fewest.0,
        fewest.1
    );
}

/// The test scene cache (`common::synth` under `CUETRACK_SCENE_CACHE`) serves a shorter
/// scene cut from a longer render: the cut must be the shorter render, byte for byte,
/// with people walking and with the light changing.
#[test]
fn a_cut_scene_is_a_shorter_render() {
    let dir = tempfile::tempdir().unwrap();
    for (scenario, seed) in [("pair-crossing", 3), ("lights-out", 2)] {
        let (long, short, cut) = (
            dir.path().join(format!("{scenario}-long")),
            dir.path().join(format!("{scenario}-short")),
            dir.path().join(format!("{scenario}-cut")),
        );
        common::render(scenario, seed, 6, &long);
        common::render(scenario, seed, 4, &short);
        common::cut_scene(&long, 4, &cut);
        let (a, b) = (files_of(&short), files_of(&cut));
        assert_eq!(
            a.keys().collect::<Vec<_>>(),
            b.keys().collect::<Vec<_>>(),
            "{scenario}: the same files"
        );
        for (name, bytes) in &a {
            assert!(bytes == &b[name], "{scenario}: {name} differs");
        }
    }
}

/// Every file below `root` by its path relative to `root`, with its bytes.
fn files_of(root: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    let mut out = std::collections::BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap().flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let name = path.strip_prefix(root).unwrap().display().to_string();
                out.insert(name, std::fs::read(&path).unwrap());
            }
        }
    }
    out
}
