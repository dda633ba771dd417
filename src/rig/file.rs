//! The native rig file (TOML).
//!
//! ```toml
//! [area]                      # the tracking area on the floor, world metres
//! polygon_m = [[-3.0, -3.0], [3.0, -3.0], [3.0, 3.0], [-3.0, 3.0]]
//!
//! [[camera]]                  # one table per camera, in view order
//! name = "north-east"         # unique
//! width_px = 752
//! height_px = 480
//! fx_px = 400.0               # focal lengths and principal point, pixels (OpenCV)
//! fy_px = 400.0
//! cx_px = 375.5
//! cy_px = 239.5
//! skew_px = 0.0               # optional, default 0
//! distortion = [-0.05, 0.0, 0.0, 0.0, 0.0]   # optional: OpenCV k1, k2, p1, p2, k3
//! rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]  # world to camera, rows
//! translation_m = [0.0, 0.0, 3.0]            # world to camera: X_cam = R X_world + t
//! ```

use std::path::Path;

use glam::{DMat3, DVec2, DVec3};
use serde::{Deserialize, Serialize};

use super::{Rig, RigError, TrackingArea};
use crate::files::FileError;
use crate::geometry::{Camera, Distortion, Intrinsics};

/// Largest image side accepted, pixels; larger is surely a typo and would exhaust memory.
pub(crate) const MAX_IMAGE_SIDE_PX: u32 = 32768;

/// Largest deviation of `R^T R` from the identity accepted as orthonormal.
const ORTHONORMAL_TOLERANCE: f64 = 1e-5;

/// The comment block written at the top of every rig file cuetrack saves.
pub const RIG_FILE_HEADER: &str = "\
# cuetrack rig: calibrated cameras in one world frame.
# World: metres, z up, floor z = 0. Camera: OpenCV (x right, y down, z forward).
# rotation (rows) and translation_m map world to camera: X_cam = R X_world + t.
# distortion: OpenCV k1, k2, p1, p2, k3. Pixel centres at integer coordinates.
";

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawRig {
    area: RawArea,
    #[serde(default)]
    camera: Vec<toml::Spanned<RawCamera>>,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawArea {
    #[serde(deserialize_with = "crate::params::exact_each")]
    polygon_m: Vec<[f64; 2]>,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawCamera {
    name: String,
    width_px: u32,
    height_px: u32,
    fx_px: f64,
    fy_px: f64,
    cx_px: f64,
    cy_px: f64,
    #[serde(default)]
    skew_px: f64,
    #[serde(default, deserialize_with = "crate::params::exact")]
    distortion: [f64; 5],
    #[serde(deserialize_with = "crate::params::exact_rows")]
    rotation: [[f64; 3]; 3],
    #[serde(deserialize_with = "crate::params::exact")]
    translation_m: [f64; 3],
}

fn line_of(text: &str, byte: usize) -> usize {
    text[..byte.min(text.len())]
        .bytes()
        .filter(|b| *b == b'\n')
        .count()
        + 1
}

/// Parses and validates the text of a rig file; `path` is only used in error messages.
pub fn parse_rig(text: &str, path: &Path) -> Result<Rig, RigError> {
    let raw: RawRig = toml::from_str(text)
        .map_err(|e| RigError::File(FileError::content(path.to_owned(), e.to_string())))?;
    let invalid = |line: Option<usize>, camera: Option<&str>, field: &str, message: String| {
        RigError::Invalid {
            path: path.to_owned(),
            line,
            camera: camera.map(str::to_owned),
            field: field.to_owned(),
            message,
        }
    };
    let area = TrackingArea::polygon(
        raw.area
            .polygon_m
            .iter()
            .map(|p| DVec2::new(p[0], p[1]))
            .collect(),
    )
    .map_err(|m| invalid(None, None, "area.polygon_m", m))?;
    if raw.camera.is_empty() {
        return Err(RigError::NoCameras {
            path: path.to_owned(),
        });
    }
    let mut cameras = Vec::with_capacity(raw.camera.len());
    let mut seen: Vec<(String, usize)> = Vec::new();
    for spanned in &raw.camera {
        let line = line_of(text, spanned.span().start);
        let c = spanned.get_ref();
        let name = c.name.as_str();
        let fail = |field: &str, message: String| invalid(Some(line), Some(name), field, message);
        check_camera_name(name).map_err(|m| fail("name", m))?;
        if let Some((_, first_line)) = seen.iter().find(|(n, _)| n == name) {
            return Err(RigError::DuplicateCamera {
                path: path.to_owned(),
                line,
                first_line: *first_line,
                name: name.to_owned(),
            });
        }
        seen.push((name.to_owned(), line));
        cameras.push(camera_from_raw(c).map_err(|(field, m)| fail(field, m))?);
    }
    Ok(Rig::new(cameras, area))
}

/// One camera table checked and converted: image size, focal lengths, finite numbers, a
/// rotation. An error names the field.
fn camera_from_raw(c: &RawCamera) -> Result<Camera, (&'static str, String)> {
    if c.width_px == 0 || c.height_px == 0 {
        return Err((
            "width_px/height_px",
            format!("image size {}x{} is empty", c.width_px, c.height_px),
        ));
    }
    if c.width_px > MAX_IMAGE_SIDE_PX || c.height_px > MAX_IMAGE_SIDE_PX {
        return Err((
            "width_px/height_px",
            format!(
                "image size {}x{} exceeds {MAX_IMAGE_SIDE_PX} pixels a side",
                c.width_px, c.height_px
            ),
        ));
    }
    for (field, value) in [("fx_px", c.fx_px), ("fy_px", c.fy_px)] {
        if !(value.is_finite() && value > 0.0) {
            return Err((field, format!("focal length must be positive, got {value}")));
        }
    }
    for (field, value) in [
        ("cx_px", c.cx_px),
        ("cy_px", c.cy_px),
        ("skew_px", c.skew_px),
    ] {
        if !value.is_finite() {
            return Err((field, format!("must be a finite number, got {value}")));
        }
    }
    if c.distortion.iter().any(|d| !d.is_finite()) {
        return Err(("distortion", "coefficients must be finite".into()));
    }
    if c.translation_m.iter().any(|d| !d.is_finite()) {
        return Err(("translation_m", "must be finite".into()));
    }
    let rotation = DMat3::from_cols_array_2d(&c.rotation).transpose();
    check_rotation(rotation).map_err(|m| ("rotation", m))?;
    let [k1, k2, p1, p2, k3] = c.distortion;
    let camera = Camera::new(
        c.name.as_str(),
        c.width_px,
        c.height_px,
        Intrinsics {
            fx_px: c.fx_px,
            fy_px: c.fy_px,
            cx_px: c.cx_px,
            cy_px: c.cy_px,
            skew_px: c.skew_px,
        },
        Distortion { k1, k2, p1, p2, k3 },
        rotation,
        DVec3::from_array(c.translation_m),
    );
    // The tracker's boxes stand on the floor (z = 0, z up) seen from above: a camera
    // under it (a rig mirrored through the floor) would see them upside down.
    let height_m = camera.centre_m().z;
    if height_m <= 0.0 {
        return Err((
            "translation_m",
            format!(
                "puts the camera's centre at z = {height_m:.2} m, at or under the floor; cameras \
                 look at the floor from above it (z up)"
            ),
        ));
    }
    Ok(camera)
}

/// Camera names become folder names (`frames/<camera>/`), so they must be plain: letters,
/// digits, `-`, `_` and `.`, not starting with a dot, at most 64 characters.
pub(crate) fn check_camera_name(name: &str) -> Result<(), String> {
    let plain = name
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
    if name.is_empty() || name.len() > 64 || name.starts_with('.') || !plain {
        return Err(format!(
            "\"{name}\" is not a usable camera name (1 to 64 of A-Z a-z 0-9 - _ ., not starting with a dot)"
        ));
    }
    Ok(())
}

/// Checks that a matrix is a proper rotation: orthonormal with determinant +1.
pub(crate) fn check_rotation(rotation: DMat3) -> Result<(), String> {
    if !rotation.is_finite() {
        return Err("has an entry that is not a finite number".into());
    }
    let error = (rotation.transpose() * rotation - DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .fold(0.0_f64, |m, v| m.max(v.abs()));
    if error > ORTHONORMAL_TOLERANCE {
        return Err(format!(
            "is not orthonormal (largest entry of R^T R - I is {error:.2e})"
        ));
    }
    if rotation.determinant() < 0.0 {
        return Err("is a reflection (determinant -1), not a rotation".into());
    }
    Ok(())
}

/// The rig as the text of a native rig file.
pub fn rig_to_toml(rig: &Rig) -> String {
    let raw = RawRig {
        area: RawArea {
            polygon_m: rig.area().vertices_m().iter().map(|v| [v.x, v.y]).collect(),
        },
        camera: rig
            .cameras()
            .iter()
            .map(|c| {
                let k = c.intrinsics();
                let d = c.distortion();
                toml::Spanned::new(
                    0..0,
                    RawCamera {
                        name: c.name().to_owned(),
                        width_px: c.width_px(),
                        height_px: c.height_px(),
                        fx_px: k.fx_px,
                        fy_px: k.fy_px,
                        cx_px: k.cx_px,
                        cy_px: k.cy_px,
                        skew_px: k.skew_px,
                        distortion: [d.k1, d.k2, d.p1, d.p2, d.k3],
                        rotation: c.rotation().transpose().to_cols_array_2d(),
                        translation_m: c.translation_m().to_array(),
                    },
                )
            })
            .collect(),
    };
    // Serialising plain numbers and strings cannot fail.
    let body = toml::to_string(&raw).unwrap_or_default();
    format!("{RIG_FILE_HEADER}\n{}", tiny_in_exponent_form(&body))
}

/// `text` with every number written as `0.` and at least six zeros (the serialiser's form
/// of a tiny float, such as a rounding error of 2e-16) in exponent form: the same value,
/// the shortest digits that give it back.
fn tiny_in_exponent_form(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(at) = rest.find("0.000000") {
        // Only a number's start: not inside a longer one ("10.0000001").
        let starts = rest[..at]
            .chars()
            .next_back()
            .is_none_or(|c| !(c.is_ascii_digit() || c == '.'));
        let len = rest[at..]
            .find(|c: char| !(c.is_ascii_digit() || c == '.'))
            .unwrap_or(rest.len() - at);
        let token = &rest[at..at + len];
        out.push_str(&rest[..at]);
        match token.parse::<f64>() {
            Ok(v) if starts && v != 0.0 => out.push_str(&format!("{v:e}")),
            _ => out.push_str(token),
        }
        rest = &rest[at + len..];
    }
    out.push_str(rest);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    #[test]
    fn tiny_floats_are_written_in_exponent_form_and_read_back_the_same() {
        let text = "t = [0.00000000000000019635728044659338, -0.00000000000000019635728044659338, 10.0000001, 0.0000001, 0.5]";
        let short = tiny_in_exponent_form(text);
        assert_eq!(
            short,
            "t = [1.9635728044659338e-16, -1.9635728044659338e-16, 10.0000001, 1e-7, 0.5]"
        );
        let read = |t: &str| toml::from_str::<toml::Table>(t).unwrap()["t"].clone();
        assert_eq!(read(text), read(&short));
    }

    const GOOD: &str = r#"
[area]
polygon_m = [[-3.0, -3.0], [3.0, -3.0], [3.0, 3.0], [-3.0, 3.0]]

[[camera]]
name = "a"
width_px = 752
height_px = 480
fx_px = 400.0
fy_px = 400.0
cx_px = 375.5
cy_px = 239.5
rotation = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]
translation_m = [0.0, 0.0, 3.0]

[[camera]]
name = "b"
width_px = 752
height_px = 480
fx_px = 400.0
fy_px = 400.0
cx_px = 375.5
cy_px = 239.5
distortion = [-0.05, 0.0, 0.0, 0.0, 0.0]
rotation = [[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]
translation_m = [0.0, 0.0, 3.0]
"#;

    fn parse(text: &str) -> Result<Rig, RigError> {
        parse_rig(text, &PathBuf::from("test.toml"))
    }

    #[test]
    fn good_file_parses_and_round_trips() {
        let rig = parse(GOOD).unwrap();
        assert_eq!(rig.cameras().len(), 2);
        let again = parse(&rig_to_toml(&rig)).unwrap();
        assert_eq!(rig, again);
    }

    #[test]
    fn syntax_errors_name_the_line() {
        let err = parse(&GOOD.replace(
            "fx_px = 400.0\nfy_px = 400.0\ncx_px = 375.5\ncy_px = 239.5\nrotation",
            "fx_px = 40x\nfy_px = 400.0\ncx_px = 375.5\ncy_px = 239.5\nrotation",
        ))
        .unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("test.toml") && text.contains("line 9"),
            "{text}"
        );
    }

    #[test]
    fn missing_field_is_named() {
        let err = parse(&GOOD.replacen("cy_px = 239.5\n", "", 1))
            .unwrap_err()
            .to_string();
        assert!(err.contains("cy_px"), "{err}");
    }

    #[test]
    fn validation_errors_name_camera_line_and_field() {
        let cases = [
            (
                GOOD.replacen("[0.0, -1.0, 0.0], [-1.0", "[0.0, -1.1, 0.0], [-1.0", 1),
                "rotation",
                "orthonormal",
            ),
            (
                GOOD.replacen(
                    "[[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]",
                    "[[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]",
                    1,
                ),
                "rotation",
                "reflection",
            ),
            (
                // Camera b mirrored through the floor: under it, looking up.
                GOOD.replacen(
                    "[[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]",
                    "[[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]",
                    1,
                ),
                "translation_m",
                "under the floor",
            ),
            (
                GOOD.replacen("fx_px = 400.0", "fx_px = -2.0", 1),
                "fx_px",
                "positive",
            ),
            (
                GOOD.replacen("fy_px = 400.0", "fy_px = 0.0", 1),
                "fy_px",
                "positive",
            ),
            (
                GOOD.replacen("width_px = 752", "width_px = 0", 1),
                "width_px",
                "empty",
            ),
        ];
        for (text, field, word) in cases {
            let err = parse(&text).unwrap_err().to_string();
            assert!(
                err.contains(field) && err.contains(word) && err.contains("camera \""),
                "{err}"
            );
            assert!(err.contains(" line "), "{err}");
        }
    }

    #[test]
    fn no_cameras_and_duplicates_are_rejected() {
        let none = GOOD.split("[[camera]]").next().unwrap();
        assert!(matches!(parse(none), Err(RigError::NoCameras { .. })));
        let dup = GOOD.replace("name = \"b\"", "name = \"a\"");
        let err = parse(&dup).unwrap_err();
        assert!(
            matches!(
                err,
                RigError::DuplicateCamera {
                    line: 16,
                    first_line: 5,
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn garbage_never_panics() {
        for text in [
            "",
            "[[camera]]",
            "area = 3",
            "\u{0}\u{1}",
            "[area]\npolygon_m = [[1,2]]\n",
            GOOD.split_at(200).0,
        ] {
            assert!(parse(text).is_err());
        }
    }
}
