//! The shipped rig and the rig file format, through the public API.

use std::path::Path;

use cuetrack::geometry::{BoxRegion, PersonBox};
use cuetrack::rig::{Rig, RigError};
use glam::{DVec2, DVec3};

fn ceiling4() -> Rig {
    Rig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("calibration/ceiling4.toml")).unwrap()
}

#[test]
fn ceiling4_is_the_papers_setup() {
    let rig = ceiling4();
    assert_eq!(rig.cameras().len(), 4);
    assert!((rig.area().area_m2() - 36.0).abs() < 1e-9);
    for c in rig.cameras() {
        assert_eq!((c.width_px(), c.height_px()), (752, 480));
        assert!(
            (c.centre_m().z - 2.8).abs() < 1e-9,
            "{} on the ceiling",
            c.name()
        );
        assert!(
            c.distortion().k1 < 0.0 && c.distortion().k1 > -0.15,
            "small barrel distortion"
        );
        assert!(c.forward_world().z < -0.2, "{} looks down", c.name());
        let looks = c.floor_point_of_view().unwrap().truncate();
        assert!(
            rig.area().contains(looks),
            "{} looks into the area, at {looks}",
            c.name()
        );
        assert!(
            looks.dot(c.centre_m().truncate()) < 0.0,
            "{} looks inward, past the centre",
            c.name()
        );
    }
    // Everywhere in the area, a standing person is fully in view of at least two cameras.
    let person = PersonBox::default();
    for i in 0..=24 {
        for j in 0..=24 {
            let p = DVec2::new(-3.0 + 0.25 * i as f64, -3.0 + 0.25 * j as f64).extend(0.0);
            let seen = rig
                .cameras()
                .iter()
                .filter(|c| matches!(person.project(c, p), BoxRegion::InImage { clipped, full } if clipped == full))
                .count();
            assert!(
                seen >= 2,
                "({:.2}, {:.2}) seen whole by {seen} cameras",
                p.x,
                p.y
            );
        }
    }
}

#[test]
fn saved_rig_loads_back_identically() {
    let rig = ceiling4();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("copy.toml");
    rig.save(&path).unwrap();
    assert_eq!(Rig::load(&path).unwrap(), rig);
    let back = Rig::load(&path).unwrap();
    let p = DVec3::new(0.7, -1.2, 1.1);
    for (a, b) in rig.cameras().iter().zip(back.cameras()) {
        assert_eq!(a.project(p), b.project(p));
    }
}

#[test]
fn missing_file_is_a_read_error_naming_it() {
    let err = Rig::load(Path::new("/nonexistent/rig.toml")).unwrap_err();
    assert!(matches!(err, RigError::File(_)));
    assert!(err.to_string().contains("/nonexistent/rig.toml"));
}

#[test]
fn deeply_nested_calibration_xml_is_an_error_not_a_stack_overflow() {
    // Run on a thread with a small stack, as a test harness or a server thread has.
    let outcome = std::thread::Builder::new()
        .stack_size(256 * 1024)
        .spawn(|| {
            let depth = 200_000;
            let text = format!("{}{}", "<a>".repeat(depth), "</a>".repeat(depth));
            let qualisys = cuetrack::rig::qualisys::parse(&text, Path::new("deep.qca.xml"));
            qualisys.map(|_| ()).map_err(|e| e.to_string())
        })
        .unwrap()
        .join()
        .expect("the parser must not overflow its stack");
    let err = outcome.unwrap_err();
    assert!(err.contains("deep.qca.xml"), "{err}");
}

#[test]
fn extra_array_elements_in_a_rig_file_are_refused() {
    let good = cuetrack::rig::rig_to_toml(&ceiling4());
    for (from, to, field) in [
        ("distortion = [", "distortion = [0.0, 0.0, ", "distortion"),
        (
            "translation_m = [",
            "translation_m = [1.0, ",
            "translation_m",
        ),
    ] {
        let bad = good.replacen(from, to, 1);
        assert_ne!(bad, good, "{from}");
        let err = cuetrack::rig::parse_rig(&bad, Path::new("rig.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("rig.toml") && err.contains("invalid length") && err.contains(field),
            "{err}"
        );
    }
}
