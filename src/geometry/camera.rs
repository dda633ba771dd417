//! A calibrated pinhole camera with OpenCV's five-parameter lens distortion.

use glam::{DMat3, DVec2, DVec3};

/// Points closer than this to the camera plane (camera-frame z, metres) count as behind it.
pub const MIN_DEPTH_M: f64 = 1e-3;

/// Largest normalised image radius searched for the end of the distortion's monotonic range.
const MAX_SEARCH_RADIUS: f64 = 20.0;

/// Newton iterations for undistortion; convergence is usually reached in under ten.
const UNDISTORT_ITERATIONS: usize = 30;

/// Pinhole intrinsics in pixels (OpenCV's camera matrix `[fx s cx; 0 fy cy; 0 0 1]`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub fx_px: f64,
    pub fy_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
    pub skew_px: f64,
}

/// OpenCV's distortion coefficients `(k1, k2, p1, p2, k3)` on normalised coordinates.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Distortion {
    pub k1: f64,
    pub k2: f64,
    pub p1: f64,
    pub p2: f64,
    pub k3: f64,
}

impl Distortion {
    pub fn is_zero(&self) -> bool {
        *self == Distortion::default()
    }

    fn radial(&self, r2: f64) -> f64 {
        1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
    }

    /// Distorts normalised coordinates exactly as OpenCV's `projectPoints` does.
    fn apply_raw(&self, p: DVec2) -> DVec2 {
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = self.radial(r2);
        DVec2::new(
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// The squared normalised radius where `r * radial(r^2)` stops increasing, or infinity.
    ///
    /// Beyond it the polynomial folds back, and points far outside the field of view would
    /// land inside the image; cuetrack extends the mapping linearly along the ray instead.
    fn monotonic_radius2(&self) -> f64 {
        let slope = |r: f64| {
            let r2 = r * r;
            1.0 + r2 * (3.0 * self.k1 + r2 * (5.0 * self.k2 + r2 * 7.0 * self.k3))
        };
        let steps = 4000;
        let mut previous = 0.0;
        for i in 1..=steps {
            let r = MAX_SEARCH_RADIUS * i as f64 / steps as f64;
            if slope(r) <= 0.0 {
                let (mut lo, mut hi) = (previous, r);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if slope(mid) > 0.0 { lo = mid } else { hi = mid }
                }
                return lo * lo;
            }
            previous = r;
        }
        f64::INFINITY
    }
}

/// Where a world point lands in one camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Projection {
    /// Pixel coordinates; meaningful only when `in_front`.
    pub pixel: DVec2,
    /// Camera-frame z in metres (negative behind the camera).
    pub depth_m: f64,
    pub in_front: bool,
    /// In front, inside the image and inside the calibrated range of the lens model.
    pub visible: bool,
}

/// One calibrated camera: image size, intrinsics, distortion and the world-to-camera pose.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    name: String,
    width_px: u32,
    height_px: u32,
    intrinsics: Intrinsics,
    distortion: Distortion,
    rotation: DMat3,
    translation_m: DVec3,
    monotonic_radius2: f64,
}

impl Camera {
    /// Builds a camera; `rotation` and `translation_m` map world to camera
    /// (`X_cam = R X_world + t`). Validation of user input lives in [`crate::rig`].
    pub fn new(
        name: impl Into<String>,
        width_px: u32,
        height_px: u32,
        intrinsics: Intrinsics,
        distortion: Distortion,
        rotation: DMat3,
        translation_m: DVec3,
    ) -> Self {
        Camera {
            name: name.into(),
            width_px,
            height_px,
            intrinsics,
            distortion,
            rotation,
            translation_m,
            monotonic_radius2: distortion.monotonic_radius2(),
        }
    }

    /// A camera at `centre_m` whose optical axis passes through `target_m`, with the image's up
    /// direction as close to world +z as the view allows.
    pub fn looking_at(
        name: impl Into<String>,
        width_px: u32,
        height_px: u32,
        intrinsics: Intrinsics,
        distortion: Distortion,
        centre_m: DVec3,
        target_m: DVec3,
    ) -> Self {
        let forward = (target_m - centre_m).normalize();
        let world_up = if forward.cross(DVec3::Z).length() < 1e-6 {
            DVec3::Y
        } else {
            DVec3::Z
        };
        let right = forward.cross(world_up).normalize();
        let down = forward.cross(right);
        // Rows of R are the camera axes expressed in the world frame.
        let rotation = DMat3::from_cols(right, down, forward).transpose();
        let translation_m = -(rotation * centre_m);
        Camera::new(
            name,
            width_px,
            height_px,
            intrinsics,
            distortion,
            rotation,
            translation_m,
        )
    }

    pub fn name(&self) -> &str {
        &self.name
    }
    pub fn width_px(&self) -> u32 {
        self.width_px
    }
    pub fn height_px(&self) -> u32 {
        self.height_px
    }
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }
    pub fn distortion(&self) -> &Distortion {
        &self.distortion
    }
    /// World-to-camera rotation.
    pub fn rotation(&self) -> DMat3 {
        self.rotation
    }
    /// The squared normalised radius where the lens polynomial stops being monotonic
    /// (infinity when it never does): beyond it the projection continues linearly.
    pub fn monotonic_radius2(&self) -> f64 {
        self.monotonic_radius2
    }
    /// World-to-camera translation, metres.
    pub fn translation_m(&self) -> DVec3 {
        self.translation_m
    }

    /// The camera centre in the world frame.
    pub fn centre_m(&self) -> DVec3 {
        -(self.rotation.transpose() * self.translation_m)
    }

    /// This camera (its lens and image) at another pose: world-to-camera `rotation` and
    /// its centre at `centre_m` in the world.
    pub fn with_pose(&self, rotation: DMat3, centre_m: DVec3) -> Camera {
        Camera::new(
            self.name(),
            self.width_px(),
            self.height_px(),
            *self.intrinsics(),
            *self.distortion(),
            rotation,
            -(rotation * centre_m),
        )
    }

    /// The optical axis as a unit vector in the world frame.
    pub fn forward_world(&self) -> DVec3 {
        self.rotation.row(2)
    }

    pub fn world_to_camera(&self, point_m: DVec3) -> DVec3 {
        self.rotation * point_m + self.translation_m
    }

    /// The lens model on normalised coordinates; beyond the polynomial's monotonic range
    /// it continues linearly along the ray.
    fn distort(&self, xy: DVec2) -> DVec2 {
        let r2 = xy.length_squared();
        if r2 > self.monotonic_radius2 {
            let scale = (r2 / self.monotonic_radius2).sqrt();
            self.distortion.apply_raw(xy / scale) * scale
        } else {
            self.distortion.apply_raw(xy)
        }
    }

    /// Normalised (z = 1) coordinates to pixels, through the lens model. Beyond the lens
    /// polynomial's monotonic range the mapping continues linearly along the ray.
    pub fn normalized_to_pixel(&self, xy: DVec2) -> DVec2 {
        let distorted = self.distort(xy);
        let k = &self.intrinsics;
        DVec2::new(
            k.fx_px * distorted.x + k.skew_px * distorted.y + k.cx_px,
            k.fy_px * distorted.y + k.cy_px,
        )
    }

    /// Pixels to undistorted normalised coordinates (the inverse of [`Self::normalized_to_pixel`]).
    pub fn pixel_to_normalized(&self, pixel: DVec2) -> DVec2 {
        let k = &self.intrinsics;
        let yd = (pixel.y - k.cy_px) / k.fy_px;
        let xd = (pixel.x - k.cx_px - k.skew_px * yd) / k.fx_px;
        let target = DVec2::new(xd, yd);
        if self.distortion.is_zero() {
            return target;
        }
        // Newton's method on distort(x) = target, with a finite-difference Jacobian.
        let mut x = target;
        for _ in 0..UNDISTORT_ITERATIONS {
            let residual = self.distort(x) - target;
            if residual.length() < 1e-14 {
                break;
            }
            let h = 1e-7 * (1.0 + x.length());
            let dx = (self.distort(x + DVec2::new(h, 0.0)) - self.distort(x - DVec2::new(h, 0.0)))
                / (2.0 * h);
            let dy = (self.distort(x + DVec2::new(0.0, h)) - self.distort(x - DVec2::new(0.0, h)))
                / (2.0 * h);
            let det = dx.x * dy.y - dy.x * dx.y;
            if det.abs() < 1e-15 {
                break;
            }
            let step = DVec2::new(
                (dy.y * residual.x - dy.x * residual.y) / det,
                (-dx.y * residual.x + dx.x * residual.y) / det,
            );
            x -= step;
        }
        x
    }

    /// The pixel an ideal (distortion-free) camera with the same intrinsics would see.
    pub fn undistort_pixel(&self, pixel: DVec2) -> DVec2 {
        let n = self.pixel_to_normalized(pixel);
        let k = &self.intrinsics;
        DVec2::new(
            k.fx_px * n.x + k.skew_px * n.y + k.cx_px,
            k.fy_px * n.y + k.cy_px,
        )
    }

    /// Pixel coordinates of a world point, or `None` when it is behind the camera.
    pub fn project(&self, point_m: DVec3) -> Option<DVec2> {
        let p = self.world_to_camera(point_m);
        (p.z > MIN_DEPTH_M).then(|| self.camera_to_pixel(p))
    }

    /// Pixel coordinates of a camera-frame point that is in front of the camera.
    pub fn camera_to_pixel(&self, p_cam: DVec3) -> DVec2 {
        self.normalized_to_pixel(DVec2::new(p_cam.x / p_cam.z, p_cam.y / p_cam.z))
    }

    /// Full projection record: pixel, depth, and whether the point is visible.
    pub fn projection(&self, point_m: DVec3) -> Projection {
        let p = self.world_to_camera(point_m);
        let in_front = p.z > MIN_DEPTH_M;
        if !in_front {
            return Projection {
                pixel: DVec2::splat(f64::NAN),
                depth_m: p.z,
                in_front,
                visible: false,
            };
        }
        let xy = DVec2::new(p.x / p.z, p.y / p.z);
        let pixel = self.normalized_to_pixel(xy);
        let visible = xy.length_squared() <= self.monotonic_radius2 && self.contains_pixel(pixel);
        Projection {
            pixel,
            depth_m: p.z,
            in_front,
            visible,
        }
    }

    /// Whether a world point is in front of the camera and inside its image.
    pub fn sees(&self, point_m: DVec3) -> bool {
        self.projection(point_m).visible
    }

    /// Whether pixel coordinates fall inside the image, `[-0.5, w - 0.5) x [-0.5, h - 0.5)`.
    pub fn contains_pixel(&self, pixel: DVec2) -> bool {
        pixel.x >= -0.5
            && pixel.y >= -0.5
            && pixel.x < self.width_px as f64 - 0.5
            && pixel.y < self.height_px as f64 - 0.5
    }

    /// The viewing ray through a pixel: the camera centre and a unit direction, world frame.
    pub fn ray(&self, pixel: DVec2) -> (DVec3, DVec3) {
        let n = self.pixel_to_normalized(pixel);
        let direction = self.rotation.transpose() * DVec3::new(n.x, n.y, 1.0);
        (self.centre_m(), direction.normalize())
    }

    /// Where the ray through `pixel` meets the horizontal plane z = `height_m`, if it does
    /// so in front of the camera.
    pub fn pixel_to_plane(&self, pixel: DVec2, height_m: f64) -> Option<DVec3> {
        let (origin, direction) = self.ray(pixel);
        if direction.z.abs() < 1e-12 {
            return None;
        }
        let s = (height_m - origin.z) / direction.z;
        (s > 0.0).then(|| origin + direction * s)
    }

    /// Where the centre of the image meets the floor, if the camera looks down at it.
    pub fn floor_point_of_view(&self) -> Option<DVec3> {
        let k = &self.intrinsics;
        self.pixel_to_plane(DVec2::new(k.cx_px, k.cy_px), 0.0)
    }
}

/// Rotation matrix of a Rodrigues vector (axis times angle in radians), as OpenCV's
/// `cv::Rodrigues`.
pub fn rodrigues(rvec: DVec3) -> DMat3 {
    let angle = rvec.length();
    if angle < 1e-15 {
        return DMat3::IDENTITY;
    }
    DMat3::from_axis_angle(rvec / angle, angle)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn test_camera(distortion: Distortion) -> Camera {
        Camera::looking_at(
            "test",
            752,
            480,
            Intrinsics {
                fx_px: 420.0,
                fy_px: 415.0,
                cx_px: 370.0,
                cy_px: 245.0,
                skew_px: 0.3,
            },
            distortion,
            DVec3::new(-3.0, -3.0, 2.8),
            DVec3::new(0.5, 0.2, 0.0),
        )
    }

    #[test]
    fn projection_matches_a_hand_computed_pinhole() {
        let cam = Camera::new(
            "c",
            100,
            100,
            Intrinsics {
                fx_px: 100.0,
                fy_px: 200.0,
                cx_px: 50.0,
                cy_px: 40.0,
                skew_px: 0.0,
            },
            Distortion::default(),
            DMat3::IDENTITY,
            DVec3::new(0.0, 0.0, 2.0),
        );
        let px = cam.project(DVec3::new(0.2, -0.1, 2.0)).unwrap();
        assert!((px - DVec2::new(55.0, 35.0)).length() < 1e-12);
        assert!(cam.project(DVec3::new(0.0, 0.0, -2.5)).is_none());
        assert_eq!(cam.centre_m(), DVec3::new(0.0, 0.0, -2.0));
    }

    #[test]
    fn distortion_matches_opencv_formula() {
        let d = Distortion {
            k1: -0.2,
            k2: 0.05,
            p1: 0.001,
            p2: -0.002,
            k3: 0.01,
        };
        let (x, y) = (0.3_f64, -0.2_f64);
        let r2 = x * x + y * y;
        let radial = 1.0 + d.k1 * r2 + d.k2 * r2 * r2 + d.k3 * r2 * r2 * r2;
        let xd = x * radial + 2.0 * d.p1 * x * y + d.p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + d.p1 * (r2 + 2.0 * y * y) + 2.0 * d.p2 * x * y;
        let got = d.apply_raw(DVec2::new(x, y));
        assert!((got - DVec2::new(xd, yd)).length() < 1e-15);
    }

    #[test]
    fn undistort_inverts_distort_across_the_image() {
        let cam = test_camera(Distortion {
            k1: -0.3,
            k2: 0.1,
            p1: 0.002,
            p2: -0.001,
            k3: 0.0,
        });
        for j in (0..480).step_by(37) {
            for i in (0..752).step_by(41) {
                let pixel = DVec2::new(i as f64, j as f64);
                let n = cam.pixel_to_normalized(pixel);
                let back = cam.normalized_to_pixel(n);
                assert!((back - pixel).length() < 1e-6, "{pixel} -> {n} -> {back}");
            }
        }
    }

    #[test]
    fn back_projection_to_a_plane_returns_the_point() {
        let cam = test_camera(Distortion {
            k1: -0.05,
            ..Default::default()
        });
        for p in [
            DVec3::new(0.0, 0.0, 0.0),
            DVec3::new(1.3, -0.7, 0.0),
            DVec3::new(-0.4, 1.1, 1.8),
        ] {
            let pixel = cam.project(p).unwrap();
            let back = cam.pixel_to_plane(pixel, p.z).unwrap();
            assert!((back - p).length() < 1e-6, "{p} -> {back}");
        }
    }

    #[test]
    fn strong_distortion_does_not_fold_far_points_into_the_image() {
        // WILDTRACK's raw-lens coefficients fold back at a normalised radius of about 0.9.
        let cam = test_camera(Distortion {
            k1: -0.432,
            k2: 0.611,
            p1: 0.008,
            p2: 0.002,
            k3: -0.692,
        });
        let far_side = cam.centre_m() + cam.rotation().row(0) * 50.0 + cam.forward_world() * 1.0;
        assert!(!cam.sees(far_side));
    }

    #[test]
    fn rodrigues_matches_known_rotation() {
        let r = rodrigues(DVec3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2));
        let x = r * DVec3::X;
        assert!((x - DVec3::Y).length() < 1e-12);
    }

    #[test]
    fn looking_at_puts_the_target_at_the_principal_point() {
        let cam = test_camera(Distortion::default());
        let px = cam.project(DVec3::new(0.5, 0.2, 0.0)).unwrap();
        assert!((px - DVec2::new(370.0, 245.0)).length() < 1e-9);
        // Up in the world is up in the image.
        let above = cam.project(DVec3::new(0.5, 0.2, 1.0)).unwrap();
        assert!(above.y < px.y);
    }
}
