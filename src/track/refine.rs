//! Re-seating a knocked camera: its rotation re-estimated from how its image moved against
//! the background it was calibrated with, the other cameras held fixed, and checked
//! against the tracked people, whom the other cameras place.
//!
//! A knock turns a camera about its own centre, and a turn moves the image the same way
//! whatever the depth: the alignment ([`Shift`]) finds the turn, and the new rotation is
//! the old one turned by it; the camera's centre stays. The people check it: each camera's residual is the median
//! distance, per image axis, between where it saw a tracked person's silhouette and where
//! its calibration puts the person's box.

use glam::DMat3;

use super::{PersonObservation, Shift, health::Reference};
use crate::background::CameraBackground;
use crate::geometry::Camera;
use crate::occlusion;

/// Observations an axis needs before its median residual says anything.
pub const MIN_OBSERVATIONS: usize = 10;

/// `camera` turned about its centre as `shift` says it has.
pub fn rotated_by_shift(camera: &Camera, shift: &Shift) -> Camera {
    with_rotation(camera, shift.matrix() * camera.rotation())
}

/// What a camera re-seated by `shift` sees of the empty room: its calibrated `background`
/// turned as its image was (`None` where the background does not fit the camera). A run
/// with the refined rig and this background measures the camera where it now stands.
pub fn reseated_background(
    background: &CameraBackground,
    calibrated: &Camera,
    shift: &Shift,
) -> Option<CameraBackground> {
    Some(Reference::new(background, calibrated)?.moved_background(shift))
}

/// `camera` with another world-to-camera rotation, its centre kept.
fn with_rotation(camera: &Camera, rotation: DMat3) -> Camera {
    camera.with_pose(rotation, camera.centre_m())
}

/// The rotation that carries `from` to `to` (both world-to-camera), as angles about the
/// camera's own axes, degrees: x (pitch, down positive), y (yaw, right positive), z (roll).
pub fn correction_deg(from: &Camera, to: &Camera) -> [f64; 3] {
    let delta = to.rotation() * from.rotation().transpose();
    let q = glam::DQuat::from_mat3(&delta);
    let (axis, angle) = q.to_axis_angle();
    let v = axis * angle.to_degrees();
    [v.x, v.y, v.z]
}

/// A camera's residual against the tracked people: per image axis, the median of where it
/// saw their silhouettes' centroids less where its calibration puts their boxes' centres;
/// the length of the two (an axis with fewer than [`MIN_OBSERVATIONS`] counts 0), or `None`
/// where neither axis has enough.
pub fn residual_px(camera: &Camera, observations: &[&PersonObservation]) -> Option<f64> {
    let mut axes: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    for o in observations {
        let Some(region) = occlusion::region(camera, &o.shape, o.position_m) else {
            continue;
        };
        let s = region.span;
        let predicted = [(s.u0 + s.u1) as f64 / 2.0, (s.v0 + s.v1) as f64 / 2.0];
        for axis in 0..2 {
            if let Some(seen) = o.observed_px[axis] {
                axes[axis].push(seen - predicted[axis]);
            }
        }
    }
    let median = |v: &mut Vec<f64>| {
        if v.len() < MIN_OBSERVATIONS {
            return None;
        }
        v.sort_by(f64::total_cmp);
        Some(v[v.len() / 2])
    };
    let [mut u, mut v] = axes;
    match (median(&mut u), median(&mut v)) {
        (None, None) => None,
        (u, v) => Some(u.unwrap_or(0.0).hypot(v.unwrap_or(0.0))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Distortion, Intrinsics, rodrigues};

    #[test]
    fn a_camera_turned_by_its_image_shift_comes_back() {
        let true_camera = Camera::looking_at(
            "c",
            752,
            480,
            Intrinsics {
                fx_px: 418.0,
                fy_px: 419.5,
                cx_px: 378.0,
                cy_px: 241.0,
                skew_px: 0.0,
            },
            Distortion::default(),
            glam::DVec3::new(4.0, 4.0, 2.6),
            glam::DVec3::ZERO,
        );
        let knock = glam::DVec3::new(-1.0f64.to_radians(), 2.0f64.to_radians(), 0.0);
        let knocked = with_rotation(&true_camera, rodrigues(knock) * true_camera.rotation());
        let shift = Shift {
            rotation_rad: knock,
            moved_px: 15.0,
        };
        let refined = rotated_by_shift(&true_camera, &shift);
        let c = correction_deg(&knocked, &refined);
        assert!(c.iter().all(|a| a.abs() < 0.15), "left over: {c:?}");
    }
}
