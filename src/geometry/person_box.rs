//! The person model: an axis-aligned box standing on the floor, and its image region.

use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

use super::Camera;
use super::camera::MIN_DEPTH_M;
use crate::params::Range;

/// Nair & Knoll (2010), section 3: a person is modelled as a 0.2 x 0.3 x 1.8 m box.
pub const PAPER_BOX_SIZE_M: [f64; 3] = [0.2, 0.3, 1.8];

/// An axis-aligned 3D box; its base is centred on the person's ground point.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PersonBox {
    /// Extent along world x, metres.
    pub size_x_m: f64,
    /// Extent along world y, metres.
    pub size_y_m: f64,
    pub height_m: f64,
}

impl Default for PersonBox {
    fn default() -> Self {
        let [size_x_m, size_y_m, height_m] = PAPER_BOX_SIZE_M;
        PersonBox {
            size_x_m,
            size_y_m,
            height_m,
        }
    }
}

impl PersonBox {
    /// The range of each field (`[shape]`).
    pub const RANGES: &'static [(&'static str, Range)] = &[
        ("size_x_m", Range::above(0.0, 2.0)),
        ("size_y_m", Range::above(0.0, 2.0)),
        ("height_m", Range::above(0.0, 3.0)),
    ];
}

/// A rectangle in pixel coordinates, `u0 <= u < u1`, `v0 <= v < v1` (see the module docs of
/// [`crate::geometry`] for where pixel centres lie).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PixelRect {
    pub u0: f64,
    pub v0: f64,
    pub u1: f64,
    pub v1: f64,
}

impl PixelRect {
    pub fn width_px(&self) -> f64 {
        self.u1 - self.u0
    }
    pub fn height_px(&self) -> f64 {
        self.v1 - self.v0
    }
    pub fn area_px(&self) -> f64 {
        self.width_px().max(0.0) * self.height_px().max(0.0)
    }

    /// The integer pixel columns and rows whose centres lie inside the rectangle.
    pub fn pixel_ranges(&self) -> (std::ops::Range<u32>, std::ops::Range<u32>) {
        let to_index = |x: f64| x.ceil().max(0.0) as u32;
        (
            to_index(self.u0)..to_index(self.u1),
            to_index(self.v0)..to_index(self.v1),
        )
    }

    fn intersect(&self, other: &PixelRect) -> PixelRect {
        PixelRect {
            u0: self.u0.max(other.u0),
            v0: self.v0.max(other.v0),
            u1: self.u1.min(other.u1),
            v1: self.v1.min(other.v1),
        }
    }
}

/// The image region of a person box in one camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BoxRegion {
    /// Part of the box is in the image: `clipped` is the bounding rectangle of its
    /// projected corners cut to the image, `full` the same rectangle before cutting.
    InImage { clipped: PixelRect, full: PixelRect },
    /// In front of the camera, but its bounding rectangle misses the image.
    OutsideImage,
    /// Entirely behind the camera.
    BehindCamera,
}

impl BoxRegion {
    pub fn clipped(&self) -> Option<PixelRect> {
        match self {
            BoxRegion::InImage { clipped, .. } => Some(*clipped),
            _ => None,
        }
    }
}

impl PersonBox {
    /// The 8 corners of the box standing with its base centre at `base_m`.
    pub fn corners(&self, base_m: DVec3) -> [DVec3; 8] {
        let (hx, hy) = (self.size_x_m / 2.0, self.size_y_m / 2.0);
        let mut corners = [DVec3::ZERO; 8];
        for (i, corner) in corners.iter_mut().enumerate() {
            let sx = if i & 1 == 0 { -hx } else { hx };
            let sy = if i & 2 == 0 { -hy } else { hy };
            let sz = if i & 4 == 0 { 0.0 } else { self.height_m };
            *corner = base_m + DVec3::new(sx, sy, sz);
        }
        corners
    }

    /// Projects the box into a camera as the bounding rectangle of its projected corners.
    ///
    /// Where the box straddles the camera plane, its edges are cut at the near plane and the
    /// cut points stand in for the corners behind it, so the rectangle still covers every
    /// visible part of the box.
    pub fn project(&self, camera: &Camera, base_m: DVec3) -> BoxRegion {
        let corners = self.corners(base_m);
        let in_camera = corners.map(|c| camera.world_to_camera(c));
        let depths = in_camera.map(|c| c.z);
        let mut full = PixelRect {
            u0: f64::INFINITY,
            v0: f64::INFINITY,
            u1: f64::NEG_INFINITY,
            v1: f64::NEG_INFINITY,
        };
        let mut include = |p: DVec2| {
            full.u0 = full.u0.min(p.x);
            full.v0 = full.v0.min(p.y);
            full.u1 = full.u1.max(p.x);
            full.v1 = full.v1.max(p.y);
        };
        let mut in_front = 0;
        for c in &in_camera {
            if c.z > MIN_DEPTH_M {
                include(camera.camera_to_pixel(*c));
                in_front += 1;
            }
        }
        if in_front == 0 {
            return BoxRegion::BehindCamera;
        }
        if in_front < 8 {
            // The 12 edges join corners that differ in exactly one bit of their index.
            for a in 0..8 {
                for bit in [1, 2, 4] {
                    let b = a | bit;
                    if b == a {
                        continue;
                    }
                    let (da, db) = (depths[a], depths[b]);
                    if (da > MIN_DEPTH_M) != (db > MIN_DEPTH_M) {
                        let cut_depth = 2.0 * MIN_DEPTH_M;
                        let s = (cut_depth - da) / (db - da);
                        include(
                            camera
                                .camera_to_pixel(in_camera[a] + (in_camera[b] - in_camera[a]) * s),
                        );
                    }
                }
            }
        }
        let image = PixelRect {
            u0: -0.5,
            v0: -0.5,
            u1: camera.width_px() as f64 - 0.5,
            v1: camera.height_px() as f64 - 0.5,
        };
        let clipped = full.intersect(&image);
        if clipped.u1 <= clipped.u0 || clipped.v1 <= clipped.v0 {
            return BoxRegion::OutsideImage;
        }
        BoxRegion::InImage { clipped, full }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Distortion, Intrinsics};

    fn ceiling_camera() -> Camera {
        Camera::looking_at(
            "c",
            752,
            480,
            Intrinsics {
                fx_px: 400.0,
                fy_px: 400.0,
                cx_px: 376.0,
                cy_px: 240.0,
                skew_px: 0.0,
            },
            Distortion {
                k1: -0.05,
                ..Default::default()
            },
            DVec3::new(-3.0, -3.0, 2.8),
            DVec3::ZERO,
        )
    }

    #[test]
    fn region_contains_every_corner() {
        let cam = ceiling_camera();
        let person = PersonBox::default();
        let base = DVec3::new(0.4, -0.3, 0.0);
        let BoxRegion::InImage { full, clipped } = person.project(&cam, base) else {
            panic!("box should be in the image");
        };
        assert_eq!(full, clipped);
        for c in person.corners(base) {
            let p = cam.project(c).unwrap();
            assert!(p.x >= full.u0 && p.x <= full.u1 && p.y >= full.v0 && p.y <= full.v1);
        }
        assert!(full.height_px() > full.width_px());
    }

    #[test]
    fn box_behind_the_camera_is_reported() {
        let cam = ceiling_camera();
        let region = PersonBox::default().project(&cam, DVec3::new(-8.0, -8.0, 0.0));
        assert_eq!(region, BoxRegion::BehindCamera);
    }

    #[test]
    fn box_beside_the_view_is_outside_the_image() {
        let cam = ceiling_camera();
        // Far to the camera's right: in front, but out of the field of view.
        let right = cam.rotation().row(0);
        let base = cam.centre_m() + right * 30.0 + cam.forward_world() * 2.0;
        let region = PersonBox::default().project(&cam, DVec3::new(base.x, base.y, 0.0));
        assert_eq!(region, BoxRegion::OutsideImage);
    }

    #[test]
    fn box_cut_by_the_border_is_clipped() {
        let cam = ceiling_camera();
        // Walk along the camera's right axis until the box's region crosses the border.
        let right = cam.rotation().row(0);
        let mut found = false;
        for step in 0..400 {
            let p = DVec3::new(0.0, 0.0, 0.0) + right * (step as f64 * 0.02);
            if let BoxRegion::InImage { clipped, full } =
                PersonBox::default().project(&cam, DVec3::new(p.x, p.y, 0.0))
                && full.u1 > clipped.u1
            {
                assert!((clipped.u1 - 751.5).abs() < 1e-9);
                assert!(clipped.area_px() < full.area_px());
                found = true;
                break;
            }
        }
        assert!(found);
    }

    #[test]
    fn box_straddling_the_camera_plane_is_cut_at_the_near_plane() {
        // A camera at head height looking along +x, with the box half behind it.
        let cam = Camera::looking_at(
            "h",
            640,
            480,
            Intrinsics {
                fx_px: 300.0,
                fy_px: 300.0,
                cx_px: 320.0,
                cy_px: 240.0,
                skew_px: 0.0,
            },
            Distortion::default(),
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::new(5.0, 0.0, 1.0),
        );
        let person = PersonBox {
            size_x_m: 2.0,
            size_y_m: 0.3,
            height_m: 1.8,
        };
        let BoxRegion::InImage { clipped, .. } = person.project(&cam, DVec3::new(0.0, 0.0, 0.0))
        else {
            panic!("straddling box must still have a region");
        };
        // Its near parts fill the image from top to bottom.
        assert_eq!(clipped.v0, -0.5);
        assert_eq!(clipped.v1, 479.5);
    }

    #[test]
    fn pixel_ranges_take_centres_inside() {
        let r = PixelRect {
            u0: 1.2,
            v0: -0.5,
            u1: 4.0,
            v1: 2.0,
        };
        let (cols, rows) = r.pixel_ranges();
        assert_eq!(cols, 2..4);
        assert_eq!(rows, 0..2);
    }
}
