//! A solid box in the scene: what hides a person behind it from a camera.

use glam::DVec3;

/// A solid box standing in the scene (a table, a cabinet, a crate): it hides whoever is
/// behind it from a camera, as a nearer person does. Lower and upper corners, world metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Solid {
    pub min_m: DVec3,
    pub max_m: DVec3,
}

impl Solid {
    /// How far along the ray from `origin` in the unit direction `dir` it enters the box,
    /// if it does ahead of `origin` (0 where `origin` is inside).
    pub fn entry_m(&self, origin: DVec3, dir: DVec3) -> Option<f64> {
        let (mut near, mut far) = (0.0f64, f64::INFINITY);
        for k in 0..3 {
            let (o, d, lo, hi) = (origin[k], dir[k], self.min_m[k], self.max_m[k]);
            if d.abs() < 1e-12 {
                if o < lo || o > hi {
                    return None;
                }
                continue;
            }
            let (a, b) = ((lo - o) / d, (hi - o) / d);
            near = near.max(a.min(b));
            far = far.min(a.max(b));
            if near > far {
                return None;
            }
        }
        Some(near)
    }
}
