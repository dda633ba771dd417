//! Articulated bodies built from capsules, and ray-capsule intersection.
//!
//! A body has a head with hair, a torso of two capsules (wider than deep), upper and lower
//! legs that swing and bend with the gait, upper arms and forearms that swing against the
//! legs, and shoes. Proportions scale with the person's height.

use glam::{DVec2, DVec3};

use super::people::{Appearance, Pose, Stripes};

/// A capsule: the points within `radius_m` of the segment `a`..`b`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Capsule {
    pub a: DVec3,
    pub b: DVec3,
    pub radius_m: f64,
    pub rgb: [f64; 3],
    /// Horizontal stripes of a second colour (shirts only).
    pub stripes: Option<Stripes>,
    /// Cloth gets a woven, folded texture; skin and hair stay smooth.
    pub cloth: bool,
}

impl Capsule {
    /// The surface colour at height `z_m` (before the cloth texture).
    pub fn albedo_at(&self, z_m: f64) -> [f64; 3] {
        match self.stripes {
            Some(s) if (z_m / s.period_m).floor().rem_euclid(2.0) == 1.0 => s.rgb,
            _ => self.rgb,
        }
    }
}

/// Leg swing amplitude at full stride, radians.
const LEG_SWING_RAD: f64 = 0.42;
const ARM_SWING_RAD: f64 = 0.35;

/// The capsules of one person in one frame.
pub fn body_capsules(a: &Appearance, pose: &Pose) -> Vec<Capsule> {
    let h = a.height_m;
    let body = BodyFrame {
        base: pose.position_m.extend(0.0),
        forward: DVec2::from_angle(pose.heading_rad).extend(0.0),
        left: DVec2::from_angle(pose.heading_rad).perp().extend(0.0),
        s: h / 1.75,
    };
    let shoulder_z = h - 0.23 * body.s;
    let hip_z = 0.50 * h;
    let mut parts = Vec::with_capacity(14);
    head_and_neck(&mut parts, &body, a, shoulder_z);
    torso(&mut parts, &body, a, hip_z, shoulder_z);
    let swing = pose.gait_phase.sin() * pose.stride;
    legs(&mut parts, &body, a, pose, swing, hip_z);
    arms(&mut parts, &body, a, swing, shoulder_z);
    parts
}

/// Where a person stands and faces, and the scale of their proportions.
struct BodyFrame {
    /// The ground point, metres.
    base: DVec3,
    /// Unit vector the person faces.
    forward: DVec3,
    /// Unit vector to the person's left.
    left: DVec3,
    /// Height relative to a nominal 1.75 m.
    s: f64,
}

impl BodyFrame {
    /// The point `fwd` ahead, `side` to the left and `up` above the ground point, metres.
    fn at(&self, fwd: f64, side: f64, up: f64) -> DVec3 {
        self.base + self.forward * fwd + self.left * side + DVec3::Z * up
    }
}

/// Head, hair and neck.
fn head_and_neck(parts: &mut Vec<Capsule>, body: &BodyFrame, a: &Appearance, shoulder_z: f64) {
    let (s, forward) = (body.s, body.forward);
    let head_r = 0.105 * s;
    let head_c = body.at(0.0, 0.0, a.height_m - head_r);
    parts.push(Capsule {
        a: head_c,
        b: head_c,
        radius_m: head_r,
        rgb: a.skin,
        stripes: None,
        cloth: false,
    });
    parts.push(Capsule {
        a: head_c + DVec3::Z * 0.03 * s - forward * 0.025 * s,
        b: head_c + DVec3::Z * 0.03 * s - forward * 0.025 * s,
        radius_m: head_r * 0.97,
        rgb: a.hair,
        stripes: None,
        cloth: false,
    });
    let neck_top = head_c - DVec3::Z * head_r * 0.8;
    parts.push(Capsule {
        a: neck_top,
        b: body.at(0.0, 0.0, shoulder_z),
        radius_m: 0.05 * s,
        rgb: a.skin,
        stripes: None,
        cloth: false,
    });
}

/// The torso: two upright capsules side by side, so that it is wider than deep.
fn torso(parts: &mut Vec<Capsule>, body: &BodyFrame, a: &Appearance, hip_z: f64, shoulder_z: f64) {
    let s = body.s;
    let torso_half = 0.075 * s * a.build;
    for side in [-1.0, 1.0] {
        parts.push(Capsule {
            a: body.at(0.0, side * torso_half, hip_z + 0.05 * s),
            b: body.at(0.0, side * torso_half, shoulder_z - 0.05 * s),
            radius_m: 0.115 * s * a.build,
            rgb: a.shirt,
            stripes: a.shirt_stripes,
            cloth: true,
        });
    }
}

/// Thighs, shins and shoes, swinging in opposite phase with the gait.
fn legs(
    parts: &mut Vec<Capsule>,
    body: &BodyFrame,
    a: &Appearance,
    pose: &Pose,
    swing: f64,
    hip_z: f64,
) {
    let (s, forward) = (body.s, body.forward);
    let leg_len = hip_z - 0.04 * s;
    for (side, phase_sign) in [(-1.0, 1.0), (1.0, -1.0)] {
        let angle = LEG_SWING_RAD * swing * phase_sign;
        // The knee bends as the leg passes under the body on its way forward.
        let bend = 0.5
            * pose.stride
            * (pose.gait_phase * phase_sign).cos().max(0.0)
            * (angle < 0.3) as u8 as f64;
        let hip = body.at(0.0, side * 0.085 * s, hip_z);
        let thigh_dir = forward * angle.sin() - DVec3::Z * angle.cos();
        let knee = hip + thigh_dir * (leg_len * 0.5);
        let shin_angle = angle - bend;
        let shin_dir = forward * shin_angle.sin() - DVec3::Z * shin_angle.cos();
        let ankle = knee + shin_dir * (leg_len * 0.5);
        parts.push(Capsule {
            a: hip,
            b: knee,
            radius_m: 0.075 * s,
            rgb: a.trousers,
            stripes: None,
            cloth: true,
        });
        parts.push(Capsule {
            a: knee,
            b: ankle,
            radius_m: 0.058 * s,
            rgb: a.trousers,
            stripes: None,
            cloth: true,
        });
        parts.push(Capsule {
            a: ankle,
            b: ankle + forward * 0.12 * s,
            radius_m: 0.045 * s,
            rgb: a.shoes,
            stripes: None,
            cloth: true,
        });
    }
}

/// Upper arms and forearms, swinging against the legs; bare forearms with short sleeves.
fn arms(parts: &mut Vec<Capsule>, body: &BodyFrame, a: &Appearance, swing: f64, shoulder_z: f64) {
    let (s, forward, left) = (body.s, body.forward, body.left);
    for (side, phase_sign) in [(-1.0, -1.0), (1.0, 1.0)] {
        let angle = ARM_SWING_RAD * swing * phase_sign;
        let shoulder = body.at(0.0, side * (0.18 * s * a.build), shoulder_z - 0.02 * s);
        let out = left * side * 0.06;
        let upper_dir = (forward * angle.sin() - DVec3::Z * angle.cos() + out).normalize();
        let elbow = shoulder + upper_dir * 0.29 * s;
        let fore_angle = angle + 0.25;
        let fore_dir =
            (forward * fore_angle.sin() - DVec3::Z * fore_angle.cos() + out * 0.5).normalize();
        let hand = elbow + fore_dir * 0.27 * s;
        parts.push(Capsule {
            a: shoulder,
            b: elbow,
            radius_m: 0.047 * s,
            rgb: a.shirt,
            stripes: a.shirt_stripes,
            cloth: true,
        });
        let forearm = if a.short_sleeves { a.skin } else { a.shirt };
        parts.push(Capsule {
            a: elbow,
            b: hand,
            radius_m: 0.038 * s,
            rgb: forearm,
            stripes: if a.short_sleeves {
                None
            } else {
                a.shirt_stripes
            },
            cloth: !a.short_sleeves,
        });
    }
}

/// The nearest hit of a ray with a capsule: distance along the (unit) ray and the
/// outward normal there.
pub fn intersect_capsule(origin: DVec3, dir: DVec3, c: &Capsule) -> Option<(f64, DVec3)> {
    let ba = c.b - c.a;
    // Cheap rejection against the bounding sphere first; most rays miss most limbs.
    let bound = ba.length() * 0.5 + c.radius_m;
    let to_mid = origin - (c.a + c.b) * 0.5;
    let half_b = to_mid.dot(dir);
    if half_b * half_b - (to_mid.length_squared() - bound * bound) < 0.0 {
        return None;
    }
    let oa = origin - c.a;
    let baba = ba.dot(ba);
    let r = c.radius_m;
    let sphere = |centre: DVec3| -> Option<f64> {
        let oc = origin - centre;
        let b = oc.dot(dir);
        let cc = oc.dot(oc) - r * r;
        let h = b * b - cc;
        (h >= 0.0).then(|| -b - h.sqrt())
    };
    if baba < 1e-12 {
        let t = sphere(c.a)?;
        return (t > 0.0).then(|| (t, (origin + dir * t - c.a) / r));
    }
    let bard = ba.dot(dir);
    let baoa = ba.dot(oa);
    let rdoa = dir.dot(oa);
    let oaoa = oa.dot(oa);
    let a = baba - bard * bard;
    let b = baba * rdoa - baoa * bard;
    let cc = baba * oaoa - baoa * baoa - r * r * baba;
    let h = b * b - a * cc;
    if h < 0.0 {
        return None;
    }
    let t = (-b - h.sqrt()) / a;
    let y = baoa + t * bard;
    let t = if a > 1e-12 && y > 0.0 && y < baba {
        t
    } else {
        // The caps.
        sphere(if y <= 0.0 { c.a } else { c.b })?
    };
    if t <= 0.0 {
        return None;
    }
    let p = origin + dir * t;
    let along = ((p - c.a).dot(ba) / baba).clamp(0.0, 1.0);
    let normal = (p - (c.a + ba * along)) / r;
    Some((t, normal))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_hits_capsule_side_and_caps() {
        let c = Capsule {
            a: DVec3::ZERO,
            b: DVec3::new(0.0, 0.0, 1.0),
            radius_m: 0.1,
            rgb: [0.0; 3],
            stripes: None,
            cloth: false,
        };
        let (t, n) = intersect_capsule(DVec3::new(-1.0, 0.0, 0.5), DVec3::X, &c).unwrap();
        assert!((t - 0.9).abs() < 1e-12 && (n - DVec3::NEG_X).length() < 1e-9);
        let (t, n) = intersect_capsule(DVec3::new(0.0, 0.0, 3.0), DVec3::NEG_Z, &c).unwrap();
        assert!((t - 1.9).abs() < 1e-12 && (n - DVec3::Z).length() < 1e-9);
        assert!(intersect_capsule(DVec3::new(-1.0, 0.2, 0.5), DVec3::X, &c).is_none());
        assert!(
            intersect_capsule(DVec3::new(1.0, 0.0, 0.5), DVec3::X, &c).is_none(),
            "behind the ray"
        );
    }

    #[test]
    fn body_spans_the_persons_height() {
        let a = Appearance {
            height_m: 1.8,
            build: 1.0,
            shirt: [0.5; 3],
            trousers: [0.2; 3],
            skin: [0.7; 3],
            hair: [0.1; 3],
            shoes: [0.05; 3],
            short_sleeves: false,
            shirt_stripes: None,
        };
        let pose = Pose {
            position_m: DVec2::new(1.0, 2.0),
            heading_rad: 0.3,
            gait_phase: 1.0,
            stride: 1.0,
        };
        let parts = body_capsules(&a, &pose);
        let top = parts
            .iter()
            .map(|c| c.a.z.max(c.b.z) + c.radius_m)
            .fold(0.0, f64::max);
        let bottom = parts
            .iter()
            .map(|c| c.a.z.min(c.b.z) - c.radius_m)
            .fold(9.0, f64::min);
        assert!((top - 1.8).abs() < 0.03, "top {top}");
        assert!(bottom.abs() < 0.04, "bottom {bottom}");
        for c in &parts {
            assert!((c.a.truncate() - pose.position_m).length() < 0.6);
        }
    }
}
