//! Camera geometry and the person model.
//!
//! Conventions, used everywhere in cuetrack:
//! - **World frame**: metres, right-handed, z up; the floor is the plane z = 0 and the
//!   origin is a point on the floor (for a rig, usually the centre or a corner of the
//!   tracking area).
//! - **Camera frame** (OpenCV): x right, y down, z forward along the optical axis; a world
//!   point maps to it as `X_cam = R * X_world + t`, so the camera centre is `-R^T t`.
//! - **Pixels** (OpenCV): u to the right, v down; integer coordinates are pixel centres, so
//!   an image of `width_px` x `height_px` covers u in [-0.5, width_px - 0.5) and v in
//!   [-0.5, height_px - 0.5). Intrinsics are used exactly as OpenCV writes them.

mod camera;
mod person_box;
mod solid;

pub use camera::{Camera, Distortion, Intrinsics, MIN_DEPTH_M, Projection, rodrigues};
pub use person_box::{BoxRegion, PersonBox, PixelRect};
pub use solid::Solid;
