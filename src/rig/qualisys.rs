//! Importer for Qualisys calibration exports (`Calib.qca.txt`, XML).
//!
//! Conventions, worked out from the file and checked against the Pose2Sim demo videos (see
//! docs/CALIBRATION.md and `tests/real_data.rs`):
//! - `transform`: `x y z` is the camera centre in the world, millimetres; the matrix
//!   `[r11 r12 r13; r21 r22 r23; r31 r32 r33]` (row-major) rotates world to a camera frame
//!   whose y and z axes point opposite to OpenCV's, so `R_opencv = diag(1, -1, -1) * M`.
//! - `intrinsic`: focal length and principal point in sensor sub-pixel units; the scale to
//!   pixels is `(sensorMaxU - sensorMinU) / (fov_video_max.right - fov_video_max.left)`
//!   (64 for these cameras). Distortion `radialDistortion1..3`, `tangentalDistortion1..2` is
//!   OpenCV's `k1, k2, k3, p1, p2`.
//! - `fov_video` gives the image rectangle (inclusive pixel bounds), whose top-left corner
//!   is pixel (0, 0) of the exported video.
//! - The tracking area is not in the file: the importer takes the bounding rectangle of
//!   the floor where a standing person is seen by all cameras but one (see
//!   `covered_area`); the user can edit it.

use std::path::Path;

use glam::{DMat3, DVec2, DVec3};

use super::file::{MAX_IMAGE_SIDE_PX, check_camera_name, check_rotation};
use super::{Rig, RigError, TrackingArea};
use crate::files::FileError;
use crate::geometry::{Camera, Distortion, Intrinsics};

const MILLIMETRES_PER_METRE: f64 = 1000.0;

pub fn import(path: &Path) -> Result<Rig, RigError> {
    let text = std::fs::read_to_string(path).map_err(FileError::read(path))?;
    parse(&text, path)
}

fn error(path: &Path, message: String) -> RigError {
    RigError::Import {
        path: path.to_owned(),
        message,
    }
}

pub fn parse(text: &str, path: &Path) -> Result<Rig, RigError> {
    let doc =
        roxmltree::Document::parse(text).map_err(|e| error(path, format!("not valid XML: {e}")))?;
    let mut cameras: Vec<Camera> = Vec::new();
    for node in doc.descendants().filter(|n| n.has_tag_name("camera")) {
        let element = CameraElement {
            node,
            path,
            line: doc.text_pos_at(node.range().start).row,
            name: node.attribute("serial").unwrap_or("").to_owned(),
        };
        let Some(camera) = element.camera()? else {
            continue;
        };
        if cameras.iter().any(|c| c.name() == camera.name()) {
            return Err(element.error("the serial is used by an earlier camera too"));
        }
        cameras.push(camera);
    }
    if cameras.is_empty() {
        return Err(RigError::NoCameras {
            path: path.to_owned(),
        });
    }
    let area = covered_area(&cameras, 0.0);
    Ok(Rig::new(cameras, area))
}

/// One `<camera>` element, with what its errors name: the file, the line, the serial.
struct CameraElement<'a, 'input> {
    node: roxmltree::Node<'a, 'input>,
    path: &'a Path,
    line: u32,
    name: String,
}

/// The video's image rectangle in pixels, and the widest one's horizontal bounds.
struct VideoRect {
    left: f64,
    top: f64,
    width: f64,
    height: f64,
    max_left: f64,
    max_right: f64,
}

impl<'a, 'input> CameraElement<'a, 'input> {
    /// An import error about this camera.
    fn error(&self, what: &str) -> RigError {
        error(
            self.path,
            format!("line {}, camera \"{}\": {what}", self.line, self.name),
        )
    }

    /// The camera, or `None` for an inactive one.
    fn camera(&self) -> Result<Option<Camera>, RigError> {
        let node = self.node;
        if node.attribute("active") == Some("0") {
            return Ok(None);
        }
        if self.name.is_empty() {
            return Err(self.error("no serial attribute to name the camera"));
        }
        check_camera_name(&self.name).map_err(|m| self.error(&format!("serial {m}")))?;
        if let Some(rotation) = node.attribute("viewrotation")
            && rotation != "0"
        {
            return Err(self.error(&format!(
                "viewrotation=\"{rotation}\" (rotated video) is not supported"
            )));
        }
        let transform = self.child("transform")?;
        let intrinsic = self.child("intrinsic")?;
        let fov = self.child("fov_video")?;
        let fov_max = node
            .children()
            .find(|n| n.has_tag_name("fov_video_max"))
            .unwrap_or(fov);
        let (rotation, centre_m) = self.pose(transform)?;
        let rect = self.video_rect(fov, fov_max)?;
        let (intrinsics, distortion) = self.lens(intrinsic, &rect)?;
        Ok(Some(Camera::new(
            self.name.clone(),
            rect.width as u32,
            rect.height as u32,
            intrinsics,
            distortion,
            rotation,
            -(rotation * centre_m),
        )))
    }

    /// The child element `tag`.
    fn child(&self, tag: &str) -> Result<roxmltree::Node<'a, 'input>, RigError> {
        self.node
            .children()
            .find(|n| n.has_tag_name(tag))
            .ok_or_else(|| self.error(&format!("no <{tag}> element")))
    }

    /// Attribute `key` of `element`, a finite number.
    fn number(&self, element: roxmltree::Node, key: &str) -> Result<f64, RigError> {
        let raw = element
            .attribute(key)
            .ok_or_else(|| self.error(&format!("<{}> has no {key}", element.tag_name().name())))?;
        raw.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| self.error(&format!("{key}=\"{raw}\" is not a finite number")))
    }

    /// The world-to-camera rotation (OpenCV's axes) and the camera centre, metres.
    fn pose(&self, transform: roxmltree::Node) -> Result<(DMat3, DVec3), RigError> {
        let mut m = [[0.0; 3]; 3];
        for (i, row) in m.iter_mut().enumerate() {
            for (j, value) in row.iter_mut().enumerate() {
                *value = self.number(transform, &format!("r{}{}", i + 1, j + 1))?;
            }
        }
        let qualisys = DMat3::from_cols_array_2d(&m).transpose();
        let rotation = DMat3::from_diagonal(DVec3::new(1.0, -1.0, -1.0)) * qualisys;
        check_rotation(rotation).map_err(|msg| self.error(&format!("transform {msg}")))?;
        let centre_m = DVec3::new(
            self.number(transform, "x")?,
            self.number(transform, "y")?,
            self.number(transform, "z")?,
        ) / MILLIMETRES_PER_METRE;
        Ok((rotation, centre_m))
    }

    /// The image rectangle from `fov_video` (inclusive bounds) and `fov_video_max`.
    fn video_rect(
        &self,
        fov: roxmltree::Node,
        fov_max: roxmltree::Node,
    ) -> Result<VideoRect, RigError> {
        let (left, right) = (self.number(fov, "left")?, self.number(fov, "right")?);
        let (top, bottom) = (self.number(fov, "top")?, self.number(fov, "bottom")?);
        let (max_left, max_right) = (
            self.number(fov_max, "left")?,
            self.number(fov_max, "right")?,
        );
        let width = right - left + 1.0;
        let height = bottom - top + 1.0;
        if !(width >= 1.0
            && height >= 1.0
            && width <= MAX_IMAGE_SIDE_PX as f64
            && height <= MAX_IMAGE_SIDE_PX as f64
            && max_right > max_left)
        {
            return Err(self.error(&format!(
                "fov_video gives an image of {width}x{height} pixels"
            )));
        }
        Ok(VideoRect {
            left,
            top,
            width,
            height,
            max_left,
            max_right,
        })
    }

    /// The intrinsics in pixels of the video `rect`, and the lens distortion.
    fn lens(
        &self,
        intrinsic: roxmltree::Node,
        rect: &VideoRect,
    ) -> Result<(Intrinsics, Distortion), RigError> {
        let number = |key: &str| self.number(intrinsic, key);
        let sensor_span = number("sensorMaxU")? - number("sensorMinU").unwrap_or(0.0);
        let scale = sensor_span / (rect.max_right - rect.max_left);
        if scale.is_nan() || scale <= 0.0 {
            return Err(self.error("sensorMaxU/sensorMinU give no positive scale to pixels"));
        }
        let fx = number("focalLengthU")? / scale;
        let fy = number("focalLengthV")? / scale;
        if !(fx > 0.0 && fy > 0.0) {
            return Err(self.error(&format!(
                "focal lengths must be positive, got {fx} and {fy} px"
            )));
        }
        let intrinsics = Intrinsics {
            fx_px: fx,
            fy_px: fy,
            cx_px: number("centerPointU")? / scale - rect.left,
            cy_px: number("centerPointV")? / scale - rect.top,
            skew_px: intrinsic
                .attribute("skew")
                .map(|_| number("skew"))
                .transpose()?
                .unwrap_or(0.0)
                / scale,
        };
        let distortion = Distortion {
            k1: number("radialDistortion1")?,
            k2: number("radialDistortion2")?,
            k3: number("radialDistortion3")?,
            p1: number("tangentalDistortion1")?,
            p2: number("tangentalDistortion2")?,
        };
        Ok((intrinsics, distortion))
    }
}

/// Floor grid step for estimating the covered area, metres.
const COVERAGE_STEP_M: f64 = 0.1;
/// A standing person's head height for the coverage test, metres.
const COVERAGE_HEAD_M: f64 = 1.8;

/// The file names no tracking area, so take the bounding rectangle of the floor points
/// where a standing person's feet and head are both seen by all cameras but one (all, for
/// two cameras); the user can edit it.
///
/// The floor is searched over the cameras' centres' bounding rectangle grown by `margin_m`
/// (0 for rigs that surround their area), at 0.1 m, at most 2000 steps a side.
pub(super) fn covered_area(cameras: &[Camera], margin_m: f64) -> TrackingArea {
    let needed = if cameras.len() > 2 {
        cameras.len() - 1
    } else {
        cameras.len()
    };
    let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
    for c in cameras {
        lo = lo.min(c.centre_m().truncate());
        hi = hi.max(c.centre_m().truncate());
    }
    let (lo, hi) = (lo - DVec2::splat(margin_m), hi + DVec2::splat(margin_m));
    let (mut min, mut max) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
    let steps = |a: f64, b: f64| ((b - a) / COVERAGE_STEP_M).ceil().clamp(0.0, 2000.0) as usize;
    for i in 0..=steps(lo.x, hi.x) {
        for j in 0..=steps(lo.y, hi.y) {
            let p = DVec2::new(
                lo.x + i as f64 * COVERAGE_STEP_M,
                lo.y + j as f64 * COVERAGE_STEP_M,
            );
            let seen = cameras
                .iter()
                .filter(|c| c.sees(p.extend(0.0)) && c.sees(p.extend(COVERAGE_HEAD_M)))
                .count();
            if seen >= needed {
                min = min.min(p);
                max = max.max(p);
            }
        }
    }
    if min.x < max.x && min.y < max.y {
        TrackingArea::rectangle(min, max)
    } else {
        let centre = (lo + hi) / 2.0;
        TrackingArea::rectangle(centre - DVec2::splat(1.0), centre + DVec2::splat(1.0))
    }
}
