//! Importer for WILDTRACK's calibration (OpenCV storage XML).
//!
//! Layout: `intrinsic_zero/intr_NAME.xml` (or `intrinsic_original/`) with `camera_matrix`
//! and `distortion_coefficients`; `extrinsic/extr_NAME.xml` with `rvec` (Rodrigues) and
//! `tvec` (world to camera, centimetres). Images are 1920x1080. The tracking area is the
//! annotation grid: 480 x 1440 cells of 2.5 cm from (-3.0 m, -9.0 m).

use std::path::{Path, PathBuf};

use glam::{DMat3, DVec2, DVec3};

use super::file::check_rotation;
use super::{Rig, RigError, TrackingArea};
use crate::files::FileError;
use crate::geometry::{Camera, Distortion, Intrinsics, rodrigues};

/// The seven views in WILDTRACK's view order 0..6.
pub const CAMERA_NAMES: [&str; 7] = [
    "CVLab1", "CVLab2", "CVLab3", "CVLab4", "IDIAP1", "IDIAP2", "IDIAP3",
];
pub const IMAGE_SIZE_PX: (u32, u32) = (1920, 1080);
/// Chavdarova et al. 2018: the ground grid is 480 x 1440 cells of 2.5 cm, origin (-3, -9) m.
pub const GRID_ORIGIN_M: (f64, f64) = (-3.0, -9.0);
pub const GRID_CELL_M: f64 = 0.025;
pub const GRID_CELLS: (u32, u32) = (480, 1440);
const CENTIMETRES_PER_METRE: f64 = 100.0;

/// Which intrinsics to import.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Intrinsic {
    /// `intrinsic_zero`: the undistorted images, to which the annotations belong.
    Zero,
    /// `intrinsic_original`: the raw lens, with distortion.
    Original,
}

/// The ground position of a WILDTRACK `positionID`, metres.
pub fn position_id_to_ground_m(position_id: u32) -> DVec2 {
    let (x0, y0) = GRID_ORIGIN_M;
    DVec2::new(
        x0 + GRID_CELL_M * (position_id % GRID_CELLS.0) as f64,
        y0 + GRID_CELL_M * (position_id / GRID_CELLS.0) as f64,
    )
}

/// Imports the calibration folder (the one holding `extrinsic/`).
pub fn import(folder: &Path, intrinsic: Intrinsic) -> Result<Rig, RigError> {
    let intrinsic_dir = match intrinsic {
        Intrinsic::Zero => "intrinsic_zero",
        Intrinsic::Original => "intrinsic_original",
    };
    let mut cameras = Vec::with_capacity(CAMERA_NAMES.len());
    for name in CAMERA_NAMES {
        let intr_path = folder.join(intrinsic_dir).join(format!("intr_{name}.xml"));
        let extr_path = folder.join("extrinsic").join(format!("extr_{name}.xml"));
        let intr = read_storage(&intr_path)?;
        let k = numbers(&intr, &intr_path, "camera_matrix", 9)?;
        let d = numbers(&intr, &intr_path, "distortion_coefficients", 5)?;
        let extr = read_storage(&extr_path)?;
        let rvec = numbers(&extr, &extr_path, "rvec", 3)?;
        let tvec = numbers(&extr, &extr_path, "tvec", 3)?;
        if !(k[0] > 0.0 && k[4] > 0.0) {
            return Err(import_error(
                &intr_path,
                format!("focal lengths must be positive, got {} and {}", k[0], k[4]),
            ));
        }
        let rotation: DMat3 = rodrigues(DVec3::new(rvec[0], rvec[1], rvec[2]));
        check_rotation(rotation)
            .map_err(|m| import_error(&extr_path, format!("rvec gives a rotation that {m}")))?;
        cameras.push(Camera::new(
            name,
            IMAGE_SIZE_PX.0,
            IMAGE_SIZE_PX.1,
            Intrinsics {
                fx_px: k[0],
                fy_px: k[4],
                cx_px: k[2],
                cy_px: k[5],
                skew_px: k[1],
            },
            Distortion {
                k1: d[0],
                k2: d[1],
                p1: d[2],
                p2: d[3],
                k3: d[4],
            },
            rotation,
            DVec3::new(tvec[0], tvec[1], tvec[2]) / CENTIMETRES_PER_METRE,
        ));
    }
    let (x0, y0) = GRID_ORIGIN_M;
    let max = DVec2::new(
        x0 + GRID_CELL_M * GRID_CELLS.0 as f64,
        y0 + GRID_CELL_M * GRID_CELLS.1 as f64,
    );
    Ok(Rig::new(
        cameras,
        TrackingArea::rectangle(DVec2::new(x0, y0), max),
    ))
}

fn import_error(path: &Path, message: String) -> RigError {
    RigError::Import {
        path: path.to_owned(),
        message,
    }
}

fn read_storage(path: &Path) -> Result<(PathBuf, String), RigError> {
    let text = std::fs::read_to_string(path).map_err(FileError::read(path))?;
    Ok((path.to_owned(), text))
}

fn numbers(
    storage: &(PathBuf, String),
    path: &Path,
    node: &str,
    count: usize,
) -> Result<Vec<f64>, RigError> {
    parse_numbers(&storage.1, path, node, count)
}

/// The `count` numbers of node `node` in the text of an OpenCV storage file: its `<data>`
/// child's text or its own; `path` is only used in error messages.
pub fn parse_numbers(
    text: &str,
    path: &Path,
    node: &str,
    count: usize,
) -> Result<Vec<f64>, RigError> {
    let doc = roxmltree::Document::parse(text)
        .map_err(|e| import_error(path, format!("not valid XML: {e}")))?;
    let element = doc
        .descendants()
        .find(|n| n.has_tag_name(node))
        .ok_or_else(|| import_error(path, format!("no <{node}> element")))?;
    let data = element
        .children()
        .find(|n| n.has_tag_name("data"))
        .unwrap_or(element);
    let text: String = data
        .descendants()
        .filter(|n| n.is_text())
        .filter_map(|n| n.text())
        .collect::<Vec<_>>()
        .join(" ");
    let line = doc.text_pos_at(data.range().start).row;
    let values = text
        .split_whitespace()
        .map(|t| {
            t.parse::<f64>().map_err(|_| {
                import_error(
                    path,
                    format!("line {line}: <{node}> holds \"{t}\", not a number"),
                )
            })
        })
        .collect::<Result<Vec<f64>, _>>()?;
    if values.len() != count {
        return Err(import_error(
            path,
            format!(
                "line {line}: <{node}> needs {count} numbers, found {}",
                values.len()
            ),
        ));
    }
    if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(import_error(
            path,
            format!(
                "line {line}: <{node}> number {} is {v}; all {count} must be finite",
                i + 1
            ),
        ));
    }
    Ok(values)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_positions_follow_the_dataset_formula() {
        assert_eq!(position_id_to_ground_m(0), DVec2::new(-3.0, -9.0));
        let p = position_id_to_ground_m(480 * 10 + 7);
        assert!((p - DVec2::new(-3.0 + 0.175, -9.0 + 0.25)).length() < 1e-12);
    }

    #[test]
    fn bad_xml_is_reported_with_the_file() {
        let dir = tempfile::tempdir().unwrap();
        for sub in ["intrinsic_zero", "extrinsic"] {
            std::fs::create_dir_all(dir.path().join(sub)).unwrap();
        }
        let err = import(dir.path(), Intrinsic::Zero).unwrap_err().to_string();
        assert!(err.contains("intr_CVLab1.xml"), "{err}");
        std::fs::write(
            dir.path().join("intrinsic_zero/intr_CVLab1.xml"),
            "<opencv_storage><camera_matrix><data>1 0 x</data></camera_matrix></opencv_storage>",
        )
        .unwrap();
        let err = import(dir.path(), Intrinsic::Zero).unwrap_err().to_string();
        assert!(
            err.contains("intr_CVLab1.xml") && err.contains("\"x\""),
            "{err}"
        );
    }

    #[test]
    fn a_number_that_is_not_finite_is_named_as_such() {
        let storage = |data: &str| {
            let text =
                format!("<opencv_storage><tvec>\n<data>{data}</data></tvec></opencv_storage>");
            (PathBuf::from("extr_CVLab1.xml"), text)
        };
        let path = Path::new("extr_CVLab1.xml");
        let err = numbers(&storage("1 nan 3"), path, "tvec", 3)
            .unwrap_err()
            .to_string();
        assert!(err.contains("<tvec> number 2 is NaN"), "{err}");
        let err = numbers(&storage("1 2"), path, "tvec", 3)
            .unwrap_err()
            .to_string();
        assert!(err.contains("needs 3 numbers, found 2"), "{err}");
        assert_eq!(
            numbers(&storage("1 2 3"), path, "tvec", 3).unwrap(),
            [1.0, 2.0, 3.0]
        );
    }
}
