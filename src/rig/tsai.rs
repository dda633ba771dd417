//! Importer for Tsai calibrations (the XML of PETS 2009 and EPFL's multi-camera datasets).
//!
//! One file per camera: `<Camera name="...">` with three elements, as written by Willson's
//! reference implementation of Tsai (1987):
//! - `<Geometry width height ncx nfx dx dy dpx dpy>`: the image size, sensor elements and
//!   frame pixels in x, the sensor element size and the effective pixel size (mm);
//! - `<Intrinsic focal kappa1 cx cy sx>`: focal length (mm), the radial coefficient on
//!   distorted sensor coordinates (1/mm²), the principal point (pixels from 0) and the
//!   horizontal scale factor;
//! - `<Extrinsic tx ty tz rx ry rz>`: world to camera, millimetres and radians, with
//!   `R = Rz(rz) Ry(ry) Rx(rx)`.
//!
//! A world point P (mm) maps to `Pc = R P + T`, to the undistorted sensor point
//! `Xu = f Pc.x / Pc.z` (same for y), and the distorted one solves
//! `Xu = Xd (1 + kappa1 (Xd² + Yd²))`; then `u = sx Xd / dpx + cx`, `v = Yd / dpy + cy`.
//!
//! cuetrack's camera model is OpenCV's, whose polynomial runs the other way (undistorted to
//! distorted). The importer fits `k1, k2, k3` to Tsai's mapping over the image's radii
//! by least squares; [`Fit::max_error_px`] says how close the fit is (on PETS's View_001,
//! well under a hundredth of a pixel). The files name no tracking area: the command takes
//! one (`--area`, `--area-from-truth`) or uses the floor the cameras see.

use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};

use super::file::{MAX_IMAGE_SIDE_PX, check_camera_name, check_rotation};
use super::{RigError, TrackingArea};
use crate::files::FileError;
use crate::geometry::{Camera, Distortion, Intrinsics};

const MILLIMETRES_PER_METRE: f64 = 1000.0;

/// Sample radii of the distortion fit, from the centre to past the image's farthest corner.
const FIT_SAMPLES: usize = 400;
/// The fit covers radii up to this multiple of the farthest corner's.
const FIT_REACH: f64 = 1.1;
/// A file whose distortion OpenCV's polynomial cannot follow this closely inside the
/// image is refused.
pub const MAX_FIT_ERROR_PX: f64 = 0.5;

/// One imported camera and how well OpenCV's polynomial reproduces its Tsai distortion.
#[derive(Clone, Debug)]
pub struct Imported {
    pub camera: Camera,
    pub fit: Fit,
}

/// The distortion fit of one camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fit {
    /// The largest distance, in pixels, between Tsai's distorted point and the fitted
    /// model's, over the radii inside the image.
    pub max_error_px: f64,
}

/// Reads a Tsai file, or every `*.xml` file of a folder (one camera each, in file-name
/// order). `image_size` rescales the intrinsics to frames of another size than the file's.
pub fn import(from: &Path, image_size: Option<(u32, u32)>) -> Result<Vec<Imported>, RigError> {
    let files = if from.is_dir() {
        let entries = std::fs::read_dir(from).map_err(FileError::read(from))?;
        let mut files: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("xml")))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(error(
                from,
                "the folder holds no .xml calibration file".into(),
            ));
        }
        files
    } else {
        vec![from.to_owned()]
    };
    let mut cameras: Vec<Imported> = Vec::with_capacity(files.len());
    for file in &files {
        let text = std::fs::read_to_string(file).map_err(FileError::read(&file))?;
        let imported = parse(&text, file, image_size)?;
        if let Some(first) = cameras
            .iter()
            .position(|c| c.camera.name() == imported.camera.name())
        {
            return Err(error(
                file,
                format!(
                    "camera name \"{}\" is also that of {}",
                    imported.camera.name(),
                    files[first].display()
                ),
            ));
        }
        cameras.push(imported);
    }
    Ok(cameras)
}

fn error(path: &Path, message: String) -> RigError {
    RigError::Import {
        path: path.to_owned(),
        message,
    }
}

/// Parses one Tsai file; `path` names it in errors and gives the camera's name when the
/// `<Camera>` element has none.
pub fn parse(
    text: &str,
    path: &Path,
    image_size: Option<(u32, u32)>,
) -> Result<Imported, RigError> {
    let doc =
        roxmltree::Document::parse(text).map_err(|e| error(path, format!("not valid XML: {e}")))?;
    let (root, name) = camera_element(&doc, path)?;
    let element = |tag: &str| {
        root.children()
            .find(|n| n.has_tag_name(tag))
            .ok_or_else(|| error(path, format!("no <{tag}> element in <Camera>")))
    };
    let geometry = element("Geometry")?;
    let intrinsic = element("Intrinsic")?;
    let extrinsic = element("Extrinsic")?;
    let fields = Fields { doc: &doc, path };
    let sensor = read_geometry(&fields, geometry)?;
    let (intrinsics, focal, kappa1) = read_intrinsics(&fields, intrinsic, &sensor)?;
    let (rotation, t) = read_extrinsics(&fields, extrinsic)?;
    let (distortion, fit) = fit_lens(&intrinsics, focal, kappa1, &sensor)
        .map_err(|m| error(path, format!("kappa1 = {kappa1}: {m}")))?;
    let (out_w, out_h) = image_size.unwrap_or((sensor.width, sensor.height));
    let (intrinsics, fit) =
        rescale(intrinsics, fit, (out_w, out_h), &sensor).map_err(|m| error(path, m))?;
    Ok(Imported {
        camera: Camera::new(
            name,
            out_w,
            out_h,
            intrinsics,
            distortion,
            rotation,
            t / MILLIMETRES_PER_METRE,
        ),
        fit,
    })
}

/// The file's `<Camera>` element and the camera's name (its `name` attribute, else the
/// file's stem).
fn camera_element<'a, 'input>(
    doc: &'a roxmltree::Document<'input>,
    path: &Path,
) -> Result<(roxmltree::Node<'a, 'input>, String), RigError> {
    let root = doc
        .descendants()
        .find(|n| n.has_tag_name("Camera"))
        .ok_or_else(|| error(path, "no <Camera> element".into()))?;
    let name = match root.attribute("name") {
        Some(n) => n.to_owned(),
        None => path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
    };
    check_camera_name(&name).map_err(|m| error(path, format!("camera name {m}")))?;
    Ok((root, name))
}

/// Reads numeric attributes, with errors that name the file, the line and the attribute.
struct Fields<'a, 'input> {
    doc: &'a roxmltree::Document<'input>,
    path: &'a Path,
}

impl Fields<'_, '_> {
    /// Attribute `key` of `node` (tag `tag`), a finite number.
    fn number(&self, node: roxmltree::Node, tag: &str, key: &str) -> Result<f64, RigError> {
        let path = self.path;
        let line = self.doc.text_pos_at(node.range().start).row;
        let raw = node
            .attribute(key)
            .ok_or_else(|| error(path, format!("line {line}: <{tag}> has no {key} attribute")))?;
        let value: f64 = raw.trim().parse().map_err(|_| {
            error(
                path,
                format!("line {line}: <{tag}> {key}=\"{raw}\" is not a number"),
            )
        })?;
        if !value.is_finite() {
            return Err(error(
                path,
                format!("line {line}: <{tag}> {key} is {value}, not a finite number"),
            ));
        }
        Ok(value)
    }

    /// Attribute `key` of `node` (tag `tag`), a positive number.
    fn positive(&self, node: roxmltree::Node, tag: &str, key: &str) -> Result<f64, RigError> {
        let value = self.number(node, tag, key)?;
        if value <= 0.0 {
            let line = self.doc.text_pos_at(node.range().start).row;
            return Err(error(
                self.path,
                format!("line {line}: <{tag}> {key} must be positive, got {value}"),
            ));
        }
        Ok(value)
    }
}

/// The sensor as `<Geometry>` gives it: image size, pixels, and effective pixel size, mm.
struct Sensor {
    width: u32,
    height: u32,
    dpx: f64,
    dpy: f64,
}

/// Reads `<Geometry>`: the image size and the effective pixel size.
fn read_geometry(fields: &Fields, geometry: roxmltree::Node) -> Result<Sensor, RigError> {
    let side = |key: &str| -> Result<u32, RigError> {
        let value = fields.positive(geometry, "Geometry", key)?;
        if value.fract() != 0.0 || value > MAX_IMAGE_SIDE_PX as f64 {
            return Err(error(
                fields.path,
                format!(
                    "<Geometry> {key} must be a whole number of pixels up to \
                     {MAX_IMAGE_SIDE_PX}, got {value}"
                ),
            ));
        }
        Ok(value as u32)
    };
    let (width, height) = (side("width")?, side("height")?);
    let positive = |key: &str| fields.positive(geometry, "Geometry", key);
    // The effective pixel size; Willson's code derives it when the file leaves it out.
    let dpx = match geometry.attribute("dpx") {
        Some(_) => positive("dpx")?,
        None => positive("dx")? * positive("ncx")? / positive("nfx")?,
    };
    let dpy = match geometry.attribute("dpy") {
        Some(_) => positive("dpy")?,
        None => positive("dy")?,
    };
    Ok(Sensor {
        width,
        height,
        dpx,
        dpy,
    })
}

/// Reads `<Intrinsic>`: the intrinsics in pixels, and the focal length (mm) and kappa1
/// the lens fit needs.
fn read_intrinsics(
    fields: &Fields,
    intrinsic: roxmltree::Node,
    sensor: &Sensor,
) -> Result<(Intrinsics, f64, f64), RigError> {
    let focal = fields.positive(intrinsic, "Intrinsic", "focal")?;
    let kappa1 = fields.number(intrinsic, "Intrinsic", "kappa1")?;
    let sx = fields.positive(intrinsic, "Intrinsic", "sx")?;
    let (cx, cy) = (
        fields.number(intrinsic, "Intrinsic", "cx")?,
        fields.number(intrinsic, "Intrinsic", "cy")?,
    );
    let intrinsics = Intrinsics {
        fx_px: focal * sx / sensor.dpx,
        fy_px: focal / sensor.dpy,
        cx_px: cx,
        cy_px: cy,
        skew_px: 0.0,
    };
    Ok((intrinsics, focal, kappa1))
}

/// Reads `<Extrinsic>`: the rotation (checked) and the translation, mm.
fn read_extrinsics(
    fields: &Fields,
    extrinsic: roxmltree::Node,
) -> Result<(DMat3, DVec3), RigError> {
    let number = |key: &str| fields.number(extrinsic, "Extrinsic", key);
    let t = DVec3::new(number("tx")?, number("ty")?, number("tz")?);
    let rotation = tsai_rotation(number("rx")?, number("ry")?, number("rz")?);
    check_rotation(rotation).map_err(|m| error(fields.path, format!("the rotation {m}")))?;
    Ok((rotation, t))
}

/// Tsai's one-coefficient radial model fitted out to the image's farthest corner.
fn fit_lens(
    intrinsics: &Intrinsics,
    focal: f64,
    kappa1: f64,
    sensor: &Sensor,
) -> Result<(Distortion, Fit), String> {
    // On normalised coordinates (sensor mm over f) Tsai's model is
    // x_u = x_d (1 + a r_d²) with a = kappa1 f².
    let a = kappa1 * focal * focal;
    let (w, h) = (sensor.width as f64, sensor.height as f64);
    let (cx, cy) = (intrinsics.cx_px, intrinsics.cy_px);
    let corners = [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h)]
        .into_iter()
        .map(|(u, v)| {
            let x = (u - 0.5 - cx) / intrinsics.fx_px;
            let y = (v - 0.5 - cy) / intrinsics.fy_px;
            (x * x + y * y).sqrt()
        })
        .fold(0.0, f64::max);
    fit_distortion(a, corners, intrinsics.fx_px.max(intrinsics.fy_px))
}

/// The intrinsics and fit error scaled from the file's image size to `out_w` x `out_h`.
fn rescale(
    mut intrinsics: Intrinsics,
    fit: Fit,
    (out_w, out_h): (u32, u32),
    sensor: &Sensor,
) -> Result<(Intrinsics, Fit), String> {
    let (width, height) = (sensor.width, sensor.height);
    if out_w == 0 || out_h == 0 || out_w > MAX_IMAGE_SIDE_PX || out_h > MAX_IMAGE_SIDE_PX {
        return Err(format!(
            "image size {out_w}x{out_h} must be 1 to {MAX_IMAGE_SIDE_PX} pixels a side"
        ));
    }
    if (out_w, out_h) != (width, height) {
        // Pixel centres scale about the image's corner at (-0.5, -0.5).
        let (su, sv) = (out_w as f64 / width as f64, out_h as f64 / height as f64);
        intrinsics.fx_px *= su;
        intrinsics.fy_px *= sv;
        intrinsics.cx_px = (intrinsics.cx_px + 0.5) * su - 0.5;
        intrinsics.cy_px = (intrinsics.cy_px + 0.5) * sv - 0.5;
    }
    let fit = Fit {
        max_error_px: fit.max_error_px * out_w as f64 / width as f64,
    };
    Ok((intrinsics, fit))
}

/// Tsai's `R = Rz(rz) Ry(ry) Rx(rx)` (world to camera).
pub fn tsai_rotation(rx: f64, ry: f64, rz: f64) -> DMat3 {
    DMat3::from_rotation_z(rz) * DMat3::from_rotation_y(ry) * DMat3::from_rotation_x(rx)
}

/// OpenCV's radial `k1, k2, k3` closest (least squares on the distorted radius) to Tsai's
/// `x_u = x_d (1 + a r_d²)` for distorted radii up to `FIT_REACH * corner` (normalised),
/// and the largest error inside the image in pixels (`focal_px` per normalised unit).
fn fit_distortion(a: f64, corner: f64, focal_px: f64) -> Result<(Distortion, Fit), String> {
    if a == 0.0 {
        return Ok((Distortion::default(), Fit { max_error_px: 0.0 }));
    }
    // Samples (r_u, r_d): OpenCV's model is r_d = r_u (1 + k1 r_u² + k2 r_u⁴ + k3 r_u⁶).
    let reach = corner * FIT_REACH;
    let mut samples = Vec::with_capacity(FIT_SAMPLES);
    for i in 1..=FIT_SAMPLES {
        let rd = reach * i as f64 / FIT_SAMPLES as f64;
        let ru = rd * (1.0 + a * rd * rd);
        // d r_u / d r_d = 1 + 3 a r_d²: where it is not positive, two distorted radii
        // share one undistorted radius.
        if rd <= corner && 1.0 + 3.0 * a * rd * rd <= 0.0 {
            return Err(format!(
                "Tsai's mapping folds back inside the image (at normalised radius {rd:.3})"
            ));
        }
        samples.push((ru, rd));
    }
    // Normal equations of rd - ru = k1 ru³ + k2 ru⁵ + k3 ru⁷.
    let mut ata = [[0.0f64; 3]; 3];
    let mut atb = [0.0f64; 3];
    for &(ru, rd) in &samples {
        let basis = [ru.powi(3), ru.powi(5), ru.powi(7)];
        for i in 0..3 {
            for j in 0..3 {
                ata[i][j] += basis[i] * basis[j];
            }
            atb[i] += basis[i] * (rd - ru);
        }
    }
    let m = DMat3::from_cols_array_2d(&ata).transpose();
    if m.determinant().abs() < 1e-300 {
        return Err("the distortion fit is singular".into());
    }
    let k = m.inverse() * DVec3::from_array(atb);
    let distortion = Distortion {
        k1: k.x,
        k2: k.y,
        p1: 0.0,
        p2: 0.0,
        k3: k.z,
    };
    let max_error_px = samples
        .iter()
        .filter(|(_, rd)| *rd <= corner)
        .map(|&(ru, rd)| {
            let r2 = ru * ru;
            let model = ru * (1.0 + r2 * (k.x + r2 * (k.y + r2 * k.z)));
            (model - rd).abs() * focal_px
        })
        .fold(0.0, f64::max);
    if !max_error_px.is_finite() {
        return Err("the distortion fit failed".into());
    }
    if max_error_px > MAX_FIT_ERROR_PX {
        return Err(format!(
            "OpenCV's k1..k3 follow Tsai's distortion only within {max_error_px:.1} px inside \
             the image (at most {MAX_FIT_ERROR_PX} px is accepted)"
        ));
    }
    Ok((distortion, Fit { max_error_px }))
}

/// How far from the cameras [`seen_area`] looks for floor they see.
pub const SEEN_AREA_REACH_M: f64 = 50.0;

/// The bounding rectangle of the floor within [`SEEN_AREA_REACH_M`] of the cameras where a
/// standing person is seen by all of them (all but one, with more than two): the default
/// for files that name no area. The ground truth's extent or a polygon is usually tighter.
pub fn seen_area(cameras: &[Camera]) -> TrackingArea {
    super::qualisys::covered_area(cameras, SEEN_AREA_REACH_M)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec2;

    /// PETS 2009's `View_001.xml`, verbatim (PETS 2009 data: free for research use; cite
    /// Ferryman and Shahrokni, PETS 2009).
    const VIEW_001: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<Camera name="View_001">
	<Geometry width="768" height="576" ncx="7.9500000000e+02" nfx="7.5200000000e+02" dx="4.8500000000e-03" dy="4.6500000000e-03" dpx="5.1273271277e-03" dpy="4.6500000000e-03"/>
	<Intrinsic focal="5.5549183034e+00" kappa1="5.1113043639e-03" cx="3.2422149053e+02" cy="2.8256650051e+02" sx="1.0937855397e+00"/>
	<Extrinsic tx="8.2873214225e+02" ty="-3.1754796051e+03" tz="3.5469298547e+04" rx="2.0405458695e+00" ry="-8.9337703748e-01" rz="-4.3056124791e-01"/>
 </Camera>"#;

    /// Tsai's projection as written in Willson's code (world mm to pixels), the reference
    /// the import must reproduce.
    fn tsai_pixel(p_mm: DVec3) -> DVec2 {
        let (f, kappa1, cx, cy, sx, dpx, dpy) = (
            5.5549183034,
            5.1113043639e-03,
            324.22149053,
            282.56650051,
            1.0937855397,
            5.1273271277e-03,
            4.65e-03,
        );
        let r = tsai_rotation(2.0405458695, -0.89337703748, -0.43056124791);
        let pc = r * p_mm + DVec3::new(828.73214225, -3175.4796051, 35469.298547);
        let (xu, yu) = (f * pc.x / pc.z, f * pc.y / pc.z);
        // Solve xu = xd (1 + kappa1 rd²) for the distorted point by fixed-point iteration.
        let (mut xd, mut yd) = (xu, yu);
        for _ in 0..200 {
            let s = 1.0 + kappa1 * (xd * xd + yd * yd);
            (xd, yd) = (xu / s, yu / s);
        }
        DVec2::new(sx * xd / dpx + cx, yd / dpy + cy)
    }

    #[test]
    fn view_001_reproduces_tsai_projection() {
        let imported = parse(VIEW_001, Path::new("View_001.xml"), None).unwrap();
        assert!(imported.fit.max_error_px < 0.01, "{:?}", imported.fit);
        let camera = &imported.camera;
        assert_eq!(camera.name(), "View_001");
        assert_eq!((camera.width_px(), camera.height_px()), (768, 576));
        let centre = camera.centre_m();
        assert!(
            (centre - DVec3::new(-28.9, -19.5, 7.1)).length() < 0.2,
            "{centre}"
        );
        let mut worst: f64 = 0.0;
        for x in -15..=5 {
            for y in -15..=5 {
                let p = DVec3::new(x as f64, y as f64, 0.0);
                let ours = camera.projection(p);
                if !ours.visible {
                    continue;
                }
                worst = worst.max((ours.pixel - tsai_pixel(p * 1000.0)).length());
            }
        }
        assert!(worst < 0.02, "worst {worst} px");
    }

    #[test]
    fn another_image_size_scales_the_intrinsics() {
        let full = parse(VIEW_001, Path::new("v.xml"), None).unwrap().camera;
        let half = parse(VIEW_001, Path::new("v.xml"), Some((384, 288)))
            .unwrap()
            .camera;
        let p = DVec3::new(-5.0, -8.0, 0.0);
        let (a, b) = (full.project(p).unwrap(), half.project(p).unwrap());
        assert!(((a + 0.5) / 2.0 - 0.5 - b).length() < 1e-9, "{a} {b}");
    }

    #[test]
    fn a_folder_gives_one_camera_per_file_in_name_order() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("b.xml"), VIEW_001.replace("View_001", "B")).unwrap();
        std::fs::write(dir.path().join("a.xml"), VIEW_001.replace("View_001", "A")).unwrap();
        std::fs::write(dir.path().join("notes.txt"), "not a calibration").unwrap();
        let cameras = import(dir.path(), None).unwrap();
        let names: Vec<&str> = cameras.iter().map(|c| c.camera.name()).collect();
        assert_eq!(names, ["A", "B"]);
        std::fs::write(dir.path().join("c.xml"), VIEW_001.replace("View_001", "A")).unwrap();
        let err = import(dir.path(), None).unwrap_err().to_string();
        assert!(
            err.contains("c.xml") && err.contains("also that of"),
            "{err}"
        );
        let empty = tempfile::tempdir().unwrap();
        let err = import(empty.path(), None).unwrap_err().to_string();
        assert!(err.contains("no .xml calibration file"), "{err}");
    }

    #[test]
    fn bad_files_say_what_and_where() {
        let path = Path::new("cam.xml");
        let err = |text: &str| parse(text, path, None).unwrap_err().to_string();
        assert!(err("<x/>").contains("no <Camera> element"));
        let no_focal = VIEW_001.replace("focal=\"5.5549183034e+00\"", "");
        let e = err(&no_focal);
        assert!(
            e.contains("cam.xml") && e.contains("<Intrinsic> has no focal"),
            "{e}"
        );
        let e = err(&VIEW_001.replace("tz=\"3.5469298547e+04\"", "tz=\"far\""));
        assert!(e.contains("line 5") && e.contains("tz=\"far\""), "{e}");
        let e = err(&VIEW_001.replace("width=\"768\"", "width=\"-3\""));
        assert!(e.contains("width must be positive"), "{e}");
        let e = err(&VIEW_001.replace("kappa1=\"5.1113043639e-03\"", "kappa1=\"-5\""));
        assert!(e.contains("folds back"), "{e}");
        // Folds back between the image's edge and its corner.
        let e = err(&VIEW_001.replace("kappa1=\"5.1113043639e-03\"", "kappa1=\"-0.1\""));
        assert!(e.contains("folds back"), "{e}");
        let e = err(&VIEW_001.replace("kappa1=\"5.1113043639e-03\"", "kappa1=\"0.5\""));
        assert!(e.contains("only within"), "{e}");
        assert!(err("<Camera").contains("not valid XML"));
    }
}
