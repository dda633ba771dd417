//! The records score.wgsl reads and writes, byte for byte: the uniform and storage structs
//! it declares, the sizes of its `real`-typed records at either precision, and the
//! per-frame staging that lays target jobs out as them. `tests/shaders.rs` checks the sizes
//! against naga's layout of the shader.

use bytemuck::{Pod, Zeroable};

use super::super::GpuError;
use super::Precision;
use crate::cue::score::{self, TargetJob};
use crate::geometry::Camera;
use crate::occlusion::{BANDS, Region, Span};
use crate::segment::HS_BINS;

/// Mirrors `Params` in score.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct ScoreParams {
    pub particles: u32,
    pub cameras: u32,
    pub debug: u32,
    pub _pad: u32,
}

/// Bytes of one `Camera` in score.wgsl: 7 `vec4<real>` then 2 `vec4<u32>`, rounded up to
/// the struct's alignment (that of `vec4<real>`).
pub fn camera_bytes(precision: Precision) -> usize {
    let v = 4 * precision.bytes();
    (7 * v + 32).next_multiple_of(v)
}

/// Bytes of one `Target` in score.wgsl: a `vec4<real>` and a `vec4<u32>`, aligned.
pub fn target_bytes(precision: Precision) -> usize {
    let v = 4 * precision.bytes();
    (v + 16).next_multiple_of(v)
}

/// Mirrors `View` in score.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct ViewUniform {
    pub weight: u32,
    pub _pad: u32,
    pub exclude_first: u32,
    pub exclude_count: u32,
}

/// Mirrors `RegionOut` in score.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct RegionUniform {
    pub span: [u32; 4],
    pub bands: [[u32; 4]; BANDS],
}

/// One frame set's jobs as the kernel reads them, reused from frame set to frame set.
#[derive(Default)]
pub(super) struct Staging {
    /// `Target` records ([`target_bytes`] each).
    pub(super) targets: Vec<u8>,
    /// Per target and camera.
    pub(super) views: Vec<ViewUniform>,
    /// Per target and camera, the model's `HS_BINS` square-root bins.
    pub(super) models: Vec<u32>,
    /// The excluded spans every view points into.
    pub(super) excluded: Vec<[u32; 4]>,
    /// Per particle: x, y, z and its target, as `vec4<real>`.
    pub(super) particles: Vec<u8>,
    pub(super) particle_count: usize,
}

impl Staging {
    /// Lays `jobs` out for a kernel built for `cameras` cameras.
    pub(super) fn stage(
        &mut self,
        jobs: &[TargetJob<'_>],
        cameras: usize,
        precision: Precision,
    ) -> Result<(), GpuError> {
        self.targets.clear();
        self.views.clear();
        self.models.clear();
        self.excluded.clear();
        self.particles.clear();
        self.particle_count = 0;
        for (t, job) in jobs.iter().enumerate() {
            if job.views.len() != cameras {
                return Err(GpuError::not_per_camera(
                    "target job",
                    format!("target {t}: {} cameras", job.views.len()),
                ));
            }
            self.push_target(job, precision);
            self.push_views(job);
            for p in job.particles {
                for x in [p.x, p.y, p.z, t as f64] {
                    precision.push(&mut self.particles, x);
                }
            }
            self.particle_count += job.particles.len();
        }
        Ok(())
    }

    /// Appends the job's `Target`: its shape, its first particle and count, and the sum of
    /// its views' weights.
    fn push_target(&mut self, job: &TargetJob<'_>, precision: Precision) {
        let start = self.targets.len();
        for x in [
            job.shape.size_x_m,
            job.shape.size_y_m,
            job.shape.height_m,
            0.0,
        ] {
            precision.push(&mut self.targets, x);
        }
        let weights: u32 = job
            .views
            .iter()
            .flatten()
            .map(|v| score::weight_q10(v.weight))
            .sum();
        for x in [
            self.particle_count as u32,
            job.particles.len() as u32,
            weights,
            0,
        ] {
            self.targets.extend_from_slice(&x.to_le_bytes());
        }
        self.targets.resize(start + target_bytes(precision), 0);
    }

    /// Appends the job's view, model and excluded spans per camera; a camera that does not
    /// score the target gets a zero view and model.
    fn push_views(&mut self, job: &TargetJob<'_>) {
        for view in &job.views {
            match view {
                Some(v) => {
                    self.views.push(ViewUniform {
                        weight: score::weight_q10(v.weight),
                        _pad: 0,
                        exclude_first: self.excluded.len() as u32,
                        exclude_count: v.exclude.len() as u32,
                    });
                    self.models.extend_from_slice(&v.model.sqrt_bins_q14);
                    self.excluded
                        .extend(v.exclude.iter().map(|e| [e.u0, e.u1, e.v0, e.v1]));
                }
                None => {
                    self.views.push(ViewUniform::zeroed());
                    self.models.extend_from_slice(&[0; HS_BINS]);
                }
            }
        }
    }
}

/// Appends one camera as score.wgsl's `Camera` lays it out ([`camera_bytes`]).
pub(super) fn camera_record(out: &mut Vec<u8>, c: &Camera, first_word: u32, precision: Precision) {
    let start = out.len();
    let r = c.rotation();
    let t = c.translation_m();
    let centre = c.centre_m();
    let k = c.intrinsics();
    let d = c.distortion();
    let mono = c.monotonic_radius2();
    let reals = [
        [r.row(0).x, r.row(0).y, r.row(0).z, t.x],
        [r.row(1).x, r.row(1).y, r.row(1).z, t.y],
        [r.row(2).x, r.row(2).y, r.row(2).z, t.z],
        [
            centre.x,
            centre.y,
            centre.z,
            if mono.is_finite() {
                mono.min(precision.max())
            } else {
                precision.max()
            },
        ],
        [k.fx_px, k.fy_px, k.cx_px, k.cy_px],
        [d.k1, d.k2, d.p1, d.p2],
        [d.k3, k.skew_px, c.width_px() as f64, c.height_px() as f64],
    ];
    for x in reals.iter().flatten() {
        precision.push(out, *x);
    }
    for x in [c.width_px(), c.height_px(), first_word, 0, 0, 0, 0, 0] {
        out.extend_from_slice(&x.to_le_bytes());
    }
    out.resize(start + camera_bytes(precision), 0);
}

/// The region a debug run wrote back; an all-zero span is no region.
pub(super) fn to_region(r: &RegionUniform) -> Option<Region> {
    let span = |s: [u32; 4]| Span {
        u0: s[0],
        u1: s[1],
        v0: s[2],
        v1: s[3],
    };
    let s = span(r.span);
    if s == Span::default() {
        return None;
    }
    Some(Region {
        span: s,
        bands: r.bands.map(span),
        depth_m: 0.0,
    })
}
