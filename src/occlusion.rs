//! The occlusion test: per camera, targets' image regions rendered from the farthest to the
//! nearest; a target whose region stays at least [`MIN_UNCOVERED_FRACTION`] uncovered by
//! nearer targets is visible in that camera.
//!
//! Regions are integer pixel spans (columns `u0..u1`, rows `v0..v1`) of the person box's
//! projected bounding rectangle, clipped to the image. A box that falls mostly outside the
//! image ([`MIN_IN_IMAGE_FRACTION`]) does not count as seen by that camera at all.

use glam::DVec3;

pub use crate::geometry::Solid;
use crate::geometry::{Camera, PersonBox};

/// Paper: a target that stays 70% uncovered counts as visible.
pub const MIN_UNCOVERED_FRACTION: f64 = 0.7;

/// A box region cut by the image border counts only if this much of it is inside.
pub const MIN_IN_IMAGE_FRACTION: f64 = 0.7;

/// Integer pixel span: columns `u0..u1`, rows `v0..v1`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize)]
pub struct Span {
    pub u0: u32,
    pub u1: u32,
    pub v0: u32,
    pub v1: u32,
}

impl Span {
    pub fn area_px(&self) -> u64 {
        (self.u1.saturating_sub(self.u0)) as u64 * (self.v1.saturating_sub(self.v0)) as u64
    }

    pub fn intersect(&self, other: &Span) -> Span {
        Span {
            u0: self.u0.max(other.u0),
            u1: self.u1.min(other.u1),
            v0: self.v0.max(other.v0),
            v1: self.v1.min(other.v1),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.u1 <= self.u0 || self.v1 <= self.v0
    }

    /// The span grown by `across` of its width on each side and by `up_down` of its
    /// height above and below (negative or NaN: not grown), clamped at 0; the far edges
    /// are clamped by whoever reads it.
    pub fn grown(&self, across: f64, up_down: f64) -> Span {
        let grow = |length: u32, by: f64| (length as f64 * by.max(0.0)).round() as u32;
        let grow_u = grow(self.u1.saturating_sub(self.u0), across);
        let grow_v = grow(self.v1.saturating_sub(self.v0), up_down);
        Span {
            u0: self.u0.saturating_sub(grow_u),
            u1: self.u1.saturating_add(grow_u),
            v0: self.v0.saturating_sub(grow_v),
            v1: self.v1.saturating_add(grow_v),
        }
    }
}

/// Horizontal bands of a region, bottom to top.
pub const BANDS: usize = 4;

/// A target's (or candidate's) region in one camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Region {
    /// Bounding span of the bands: what the occlusion test renders.
    pub span: Span,
    pub bands: [Span; BANDS],
    /// Distance from the camera centre to the box centre.
    pub depth_m: f64,
}

/// The region of `shape` standing at `base_m` in `camera`, or `None` when the camera does
/// not see enough of it.
///
/// The region is the box's silhouette as that camera sees it: a vertical rectangle through
/// the box's axis, facing the camera, as wide as the box's footprint measured across the
/// line of sight and as tall as the box, cut into [`BANDS`] horizontal bands, each the
/// bounding rectangle of its slice. The bands follow the lean that perspective gives a
/// vertical person seen from above; a single bounding rectangle of all eight corners would
/// also take in the box's top and side faces and the lean, and a person would fill barely a
/// third of it.
pub fn region(camera: &Camera, shape: &PersonBox, base_m: DVec3) -> Option<Region> {
    let centre_m = camera.centre_m();
    let sight = (base_m - centre_m).truncate();
    let across = if sight.length_squared() > 1e-12 {
        let d = sight.normalize();
        glam::DVec2::new(-d.y, d.x)
    } else {
        glam::DVec2::X
    };
    let width_m = shape.size_x_m * across.x.abs() + shape.size_y_m * across.y.abs();
    let half = (across * (width_m / 2.0)).extend(0.0);
    // Left and right edge points at each band boundary, bottom to top.
    let mut edges = [[glam::DVec2::ZERO; 2]; BANDS + 1];
    for (k, edge) in edges.iter_mut().enumerate() {
        let z = shape.height_m * k as f64 / BANDS as f64;
        let mid = base_m + DVec3::new(0.0, 0.0, z);
        for (side, point) in [mid - half, mid + half].into_iter().enumerate() {
            let p = camera.world_to_camera(point);
            if p.z <= crate::geometry::MIN_DEPTH_M {
                return None;
            }
            edge[side] = camera.camera_to_pixel(p);
        }
    }
    let (w, h) = (camera.width_px() as f64, camera.height_px() as f64);
    let mut bands = [Span::default(); BANDS];
    let (mut full_area, mut clipped_area) = (0.0, 0.0);
    for (k, band) in bands.iter_mut().enumerate() {
        let pts = [edges[k][0], edges[k][1], edges[k + 1][0], edges[k + 1][1]];
        let (mut u0, mut v0, mut u1, mut v1) = (
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        );
        for p in pts {
            u0 = u0.min(p.x);
            v0 = v0.min(p.y);
            u1 = u1.max(p.x);
            v1 = v1.max(p.y);
        }
        let full = crate::geometry::PixelRect { u0, v0, u1, v1 };
        let clipped = crate::geometry::PixelRect {
            u0: u0.max(-0.5),
            v0: v0.max(-0.5),
            u1: u1.min(w - 0.5),
            v1: v1.min(h - 0.5),
        };
        full_area += full.area_px();
        if clipped.u1 <= clipped.u0 || clipped.v1 <= clipped.v0 {
            continue;
        }
        clipped_area += clipped.area_px();
        let (cols, rows) = clipped.pixel_ranges();
        *band = Span {
            u0: cols.start,
            u1: cols.end.min(camera.width_px()),
            v0: rows.start,
            v1: rows.end.min(camera.height_px()),
        };
    }
    if clipped_area <= 0.0 || clipped_area < MIN_IN_IMAGE_FRACTION * full_area {
        return None;
    }
    let span = bands
        .iter()
        .filter(|b| !b.is_empty())
        .fold(None, |acc: Option<Span>, b| {
            Some(acc.map_or(*b, |a| Span {
                u0: a.u0.min(b.u0),
                u1: a.u1.max(b.u1),
                v0: a.v0.min(b.v0),
                v1: a.v1.max(b.v1),
            }))
        })?;
    let centre = base_m + DVec3::new(0.0, 0.0, shape.height_m / 2.0);
    Some(Region {
        span,
        bands,
        depth_m: (centre - centre_m).length(),
    })
}

impl Region {
    /// A region whose bands are all `span`, at 1 m: the unit tests' regions.
    #[cfg(test)]
    pub(crate) fn of_span(u0: u32, u1: u32, v0: u32, v1: u32) -> Region {
        let span = Span { u0, u1, v0, v1 };
        Region {
            span,
            bands: [span; BANDS],
            depth_m: 1.0,
        }
    }

    /// Pixels in the bands (bands overlap by at most a row at their boundaries).
    pub fn area_px(&self) -> u64 {
        self.bands.iter().map(Span::area_px).sum()
    }
}

/// The part of `span` covered by the union of `occluders`, as disjoint spans (by
/// coordinate compression; merged along rows where neighbours line up).
pub fn covered_spans(span: &Span, occluders: &[Span]) -> Vec<Span> {
    let clipped: Vec<Span> = occluders
        .iter()
        .map(|o| o.intersect(span))
        .filter(|o| !o.is_empty())
        .collect();
    let disjoint = |i: usize| {
        clipped[i + 1..]
            .iter()
            .all(|b| clipped[i].intersect(b).is_empty())
    };
    if (0..clipped.len()).all(disjoint) {
        return clipped;
    }
    union_by_rows(&clipped)
}

/// The union of `rects` as disjoint spans in row order: one row interval after another
/// (ascending, so both `v0` and `v1` never decrease along the list), each interval's runs
/// left to right. The row intervals are those between consecutive distinct row bounds; in
/// each, the rectangles spanning it are merged into maximal runs (touching runs join).
pub fn union_by_rows(rects: &[Span]) -> Vec<Span> {
    let mut clipped: Vec<Span> = rects.iter().copied().filter(|r| !r.is_empty()).collect();
    clipped.sort_unstable_by_key(|s| (s.u0, s.u1));
    let mut vs: Vec<u32> = clipped.iter().flat_map(|s| [s.v0, s.v1]).collect();
    vs.sort_unstable();
    vs.dedup();
    let mut out: Vec<Span> = Vec::new();
    for v in vs.windows(2) {
        let (v0, v1) = (v[0], v[1]);
        // The rectangles spanning this row interval, by their left edges.
        let mut run: Option<Span> = None;
        for s in clipped.iter().filter(|s| s.v0 <= v0 && v1 <= s.v1) {
            match &mut run {
                Some(r) if s.u0 <= r.u1 => r.u1 = r.u1.max(s.u1),
                _ => {
                    out.extend(run.take());
                    run = Some(Span {
                        u0: s.u0,
                        u1: s.u1,
                        v0,
                        v1,
                    });
                }
            }
        }
        out.extend(run);
    }
    out
}

/// Pixels of `span` covered by the union of `occluders` (exact).
pub fn covered_px(span: &Span, occluders: &[Span]) -> u64 {
    covered_spans(span, occluders)
        .iter()
        .map(Span::area_px)
        .sum()
}

/// Fraction of the bands of `region` that `occluders` leave uncovered.
fn uncovered_bands(region: &Region, occluders: &[Span]) -> f64 {
    let area = region.area_px();
    if area == 0 {
        return 0.0;
    }
    if occluders.is_empty() {
        return 1.0;
    }
    let covered: u64 = region.bands.iter().map(|b| covered_px(b, occluders)).sum();
    1.0 - covered as f64 / area as f64
}

/// Visibility of every target in one camera: renders the regions far to near and keeps
/// those that stay at least [`MIN_UNCOVERED_FRACTION`] uncovered. Ties in depth are broken
/// by index, so the result does not depend on sort stability.
pub fn visibility(regions: &[Option<Region>]) -> Vec<bool> {
    uncovered_fractions(regions)
        .into_iter()
        .map(|f| f >= MIN_UNCOVERED_FRACTION)
        .collect()
}

/// The fraction of every target's region in one camera that nearer targets leave
/// uncovered, rendering far to near (0 where the target has no region there).
pub fn uncovered_fractions(regions: &[Option<Region>]) -> Vec<f64> {
    let order = far_to_near(regions);
    // Only targets whose spans share a column bucket can overlap: each target is listed
    // in the buckets its span's columns fall in, so a crowd spread across the image
    // costs about linear time, not a pass over every pair.
    let rank: Vec<usize> = {
        let mut rank = vec![0; regions.len()];
        for (k, &i) in order.iter().enumerate() {
            rank[i] = k;
        }
        rank
    };
    let bucket = |u: u32| (u / OCCLUSION_BUCKET_PX) as usize;
    let buckets = order
        .iter()
        .filter_map(|&i| regions[i].map(|r| bucket(r.span.u1.saturating_sub(1)) + 1))
        .max()
        .unwrap_or(0);
    let mut in_bucket: Vec<Vec<usize>> = vec![Vec::new(); buckets];
    for &i in &order {
        if let Some(r) = regions[i] {
            for list in &mut in_bucket[bucket(r.span.u0)..bucket(r.span.u1.saturating_sub(1)) + 1] {
                list.push(i);
            }
        }
    }
    let mut uncovered = vec![0.0; regions.len()];
    let mut seen = vec![usize::MAX; regions.len()];
    let mut nearer: Vec<Span> = Vec::new();
    for (k, &i) in order.iter().enumerate() {
        let Some(region) = regions[i] else { continue };
        // Everything later in the far-to-near order is painted over this target.
        nearer.clear();
        let (first, last) = (
            bucket(region.span.u0),
            bucket(region.span.u1.saturating_sub(1)),
        );
        for list in &in_bucket[first..=last] {
            for &j in list {
                if rank[j] <= k || seen[j] == i {
                    continue;
                }
                seen[j] = i;
                if let Some(r) = regions[j]
                    && !r.span.intersect(&region.span).is_empty()
                {
                    nearer.extend(r.bands.iter().filter(|b| !b.is_empty()));
                }
            }
        }
        uncovered[i] = uncovered_bands(&region, &nearer);
    }
    uncovered
}

/// The indices of the targets with a region, farthest first; ties in depth by index.
fn far_to_near(regions: &[Option<Region>]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..regions.len())
        .filter(|&i| regions[i].is_some())
        .collect();
    order.sort_by(|&a, &b| {
        let (da, db) = (regions[a].map(|r| r.depth_m), regions[b].map(|r| r.depth_m));
        db.partial_cmp(&da)
            .unwrap_or(std::cmp::Ordering::Equal)
            .then(a.cmp(&b))
    });
    order
}

/// Columns per bucket of the occlusion test's index.
const OCCLUSION_BUCKET_PX: u32 = 32;

/// The pixel rectangle that holds `solid`'s image in `camera` (the whole image where a corner
/// is behind the camera), or `None` where it is wholly outside the image.
fn solid_span(solid: &Solid, camera: &Camera) -> Option<Span> {
    let (w, h) = (camera.width_px(), camera.height_px());
    let mut rect = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for k in 0..8 {
        let corner = DVec3::new(
            if k & 1 == 0 {
                solid.min_m.x
            } else {
                solid.max_m.x
            },
            if k & 2 == 0 {
                solid.min_m.y
            } else {
                solid.max_m.y
            },
            if k & 4 == 0 {
                solid.min_m.z
            } else {
                solid.max_m.z
            },
        );
        let p = camera.world_to_camera(corner);
        if p.z <= crate::geometry::MIN_DEPTH_M {
            return Some(Span {
                u0: 0,
                u1: w,
                v0: 0,
                v1: h,
            });
        }
        let px = camera.camera_to_pixel(p);
        rect = [
            rect[0].min(px.x),
            rect[1].min(px.y),
            rect[2].max(px.x),
            rect[3].max(px.y),
        ];
    }
    let clamp = |x: f64, n: u32| x.clamp(0.0, n as f64) as u32;
    let span = Span {
        u0: clamp(rect[0].floor(), w),
        v0: clamp(rect[1].floor(), h),
        u1: clamp(rect[2].ceil() + 1.0, w),
        v1: clamp(rect[3].ceil() + 1.0, h),
    };
    (!span.is_empty()).then_some(span)
}

/// Pixel step of the sampling by which [`uncovered_fractions_with_solids`] finds the part
/// of a region that solids hide.
pub const SOLID_SAMPLE_STEP_PX: u32 = 2;

/// [`uncovered_fractions`] with `solids` as occluders too: a region's pixel is also covered
/// where the ray through it meets a solid before the region's plane (the vertical plane
/// through the axis of the target standing at `bases_m[i]`, facing the camera). The share
/// that solids hide, beyond what nearer targets already cover, is sampled every
/// [`SOLID_SAMPLE_STEP_PX`] pixels and taken off the exact fraction; a region no solid's
/// image overlaps keeps its exact fraction.
pub fn uncovered_fractions_with_solids(
    camera: &Camera,
    regions: &[Option<Region>],
    bases_m: &[DVec3],
    solids: &[Solid],
) -> Vec<f64> {
    let mut uncovered = uncovered_fractions(regions);
    let spans: Vec<Option<Span>> = solids.iter().map(|s| solid_span(s, camera)).collect();
    let order = far_to_near(regions);
    let centre_m = camera.centre_m();
    for (k, &i) in order.iter().enumerate() {
        let Some(region) = regions[i] else { continue };
        let in_view: Vec<&Solid> = solids
            .iter()
            .zip(&spans)
            .filter(|(_, s)| s.is_some_and(|s| !s.intersect(&region.span).is_empty()))
            .map(|(solid, _)| solid)
            .collect();
        if in_view.is_empty() {
            continue;
        }
        // Later in the far-to-near order is nearer.
        let nearer: Vec<Span> = order[k + 1..]
            .iter()
            .filter_map(|&j| regions[j])
            .filter(|r| !r.span.intersect(&region.span).is_empty())
            .flat_map(|r| r.bands.into_iter().filter(|b| !b.is_empty()))
            .collect();
        let sight = (bases_m[i] - centre_m).truncate();
        let normal = if sight.length_squared() > 1e-12 {
            sight.normalize().extend(0.0)
        } else {
            DVec3::X
        };
        let plane = normal.dot(bases_m[i] - centre_m);
        let (mut samples, mut hidden) = (0u64, 0u64);
        for band in region.bands.iter().filter(|b| !b.is_empty()) {
            for v in (band.v0..band.v1).step_by(SOLID_SAMPLE_STEP_PX as usize) {
                for u in (band.u0..band.u1).step_by(SOLID_SAMPLE_STEP_PX as usize) {
                    samples += 1;
                    let inside = |s: &Span| s.u0 <= u && u < s.u1 && s.v0 <= v && v < s.v1;
                    if nearer.iter().any(inside) {
                        continue;
                    }
                    let (origin, dir) = camera.ray(glam::DVec2::new(u as f64, v as f64));
                    let along = normal.dot(dir);
                    if along <= 1e-9 {
                        continue;
                    }
                    let behind_m = plane / along;
                    if in_view
                        .iter()
                        .any(|s| s.entry_m(origin, dir).is_some_and(|t| t < behind_m))
                    {
                        hidden += 1;
                    }
                }
            }
        }
        if samples > 0 {
            uncovered[i] = (uncovered[i] - hidden as f64 / samples as f64).max(0.0);
        }
    }
    uncovered
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference: every pair tested.
    fn uncovered_fractions_pairwise(regions: &[Option<Region>]) -> Vec<f64> {
        let order = far_to_near(regions);
        let mut uncovered = vec![0.0; regions.len()];
        for (k, &i) in order.iter().enumerate() {
            let Some(region) = regions[i] else { continue };
            let nearer: Vec<Span> = order[k + 1..]
                .iter()
                .filter_map(|&j| regions[j])
                .filter(|r| !r.span.intersect(&region.span).is_empty())
                .flat_map(|r| r.bands)
                .filter(|b| !b.is_empty())
                .collect();
            uncovered[i] = uncovered_bands(&region, &nearer);
        }
        uncovered
    }

    #[test]
    fn the_bucketed_occlusion_test_equals_every_pair_tested() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for round in 0..40 {
            let n = rng.random_range(0..120);
            let regions: Vec<Option<Region>> = (0..n)
                .map(|_| {
                    if rng.random_bool(0.1) {
                        return None;
                    }
                    let (u0, v0) = (rng.random_range(0..740), rng.random_range(0..400));
                    let (w, h) = (rng.random_range(1..90), rng.random_range(4..80));
                    let bands = std::array::from_fn(|k| {
                        let k = k as u32;
                        span(u0 + k, u0 + k + w, v0 + k * h / 4, v0 + (k + 1) * h / 4 + 1)
                    });
                    Some(Region {
                        span: span(u0, u0 + w + 3, v0, v0 + h + 1),
                        bands,
                        depth_m: rng.random_range(1.0..30.0),
                    })
                })
                .collect();
            assert_eq!(
                uncovered_fractions(&regions),
                uncovered_fractions_pairwise(&regions),
                "round {round}"
            );
        }
    }

    #[test]
    fn a_solid_between_camera_and_person_hides_them_and_one_behind_does_not() {
        use crate::geometry::{Distortion, Intrinsics};
        let camera = Camera::looking_at(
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
            Distortion::default(),
            DVec3::new(-3.0, 0.0, 2.5),
            DVec3::new(0.0, 0.0, 0.9),
        );
        let shape = PersonBox::default();
        let base = DVec3::ZERO;
        let regions = [region(&camera, &shape, base)];
        assert!(regions[0].is_some());
        let fraction = |solids: &[Solid]| {
            uncovered_fractions_with_solids(&camera, &regions, &[base], solids)[0]
        };
        assert_eq!(fraction(&[]), 1.0);
        // A waist-high cabinet (0.9 m of 1.8 m) just in front of the person hides
        // the lower part; the same cabinet behind the person hides nothing.
        let cabinet = |x: f64| Solid {
            min_m: DVec3::new(x - 0.3, -0.6, 0.0),
            max_m: DVec3::new(x + 0.3, 0.6, 0.9),
        };
        let in_front = fraction(&[cabinet(-0.45)]);
        assert!((0.35..0.75).contains(&in_front), "{in_front}");
        assert_eq!(fraction(&[cabinet(1.0)]), 1.0);
        // A wall-high one in front hides all of them.
        let wall = Solid {
            min_m: DVec3::new(-1.2, -2.0, 0.0),
            max_m: DVec3::new(-1.0, 2.0, 3.0),
        };
        assert_eq!(fraction(&[wall]), 0.0);
        // Beside a nearer person who covers one side, the cabinet takes off only what it
        // hides that the nearer person does not: less than it hides alone.
        let two = [
            region(&camera, &shape, base),
            region(&camera, &shape, DVec3::new(-1.5, 0.15, 0.0)),
        ];
        let people = uncovered_fractions(&two)[0];
        let both = uncovered_fractions_with_solids(
            &camera,
            &two,
            &[base, DVec3::new(-1.5, 0.15, 0.0)],
            &[cabinet(-0.45)],
        );
        assert!(
            both[0] < people && both[0] > people - (1.0 - in_front) + 0.05,
            "{both:?} {people}"
        );
        assert_eq!(both[1], 1.0);
    }

    /// The reference: coordinate compression. The union of `rects` as disjoint spans in row order: one row interval after another
    /// (ascending, so both `v0` and `v1` never decrease along the list), each interval's runs
    /// left to right, by coordinate compression.
    fn union_by_rows_compressed(rects: &[Span]) -> Vec<Span> {
        let clipped: Vec<Span> = rects.iter().copied().filter(|r| !r.is_empty()).collect();
        let mut us: Vec<u32> = clipped.iter().flat_map(|s| [s.u0, s.u1]).collect();
        let mut vs: Vec<u32> = clipped.iter().flat_map(|s| [s.v0, s.v1]).collect();
        us.sort_unstable();
        us.dedup();
        vs.sort_unstable();
        vs.dedup();
        let mut out: Vec<Span> = Vec::new();
        let mut active: Vec<(u32, u32)> = Vec::with_capacity(clipped.len());
        for v in vs.windows(2) {
            // The occluders spanning this row interval, by columns.
            active.clear();
            active.extend(
                clipped
                    .iter()
                    .filter(|s| s.v0 <= v[0] && v[1] <= s.v1)
                    .map(|s| (s.u0, s.u1)),
            );
            if active.is_empty() {
                continue;
            }
            let mut run: Option<Span> = None;
            for u in us.windows(2) {
                let covered = active.iter().any(|&(a, b)| a <= u[0] && u[1] <= b);
                match (&mut run, covered) {
                    (Some(r), true) => r.u1 = u[1],
                    (None, true) => {
                        run = Some(Span {
                            u0: u[0],
                            u1: u[1],
                            v0: v[0],
                            v1: v[1],
                        })
                    }
                    (Some(_), false) => out.extend(run.take()),
                    (None, false) => {}
                }
            }
            out.extend(run);
        }
        out
    }

    fn span(u0: u32, u1: u32, v0: u32, v1: u32) -> Span {
        Span { u0, u1, v0, v1 }
    }

    /// The compressed union agrees with a pixel count on overlapping rectangles.
    #[test]
    fn covered_matches_pixel_count() {
        let target = span(10, 50, 5, 40);
        let occluders = [
            span(0, 20, 0, 20),
            span(15, 30, 10, 60),
            span(45, 90, 35, 38),
            span(70, 80, 0, 5),
        ];
        let mut direct = 0;
        for v in target.v0..target.v1 {
            for u in target.u0..target.u1 {
                if occluders
                    .iter()
                    .any(|o| o.u0 <= u && u < o.u1 && o.v0 <= v && v < o.v1)
                {
                    direct += 1;
                }
            }
        }
        assert_eq!(covered_px(&target, &occluders), direct);
    }

    /// The union in row order: disjoint, exactly the covered pixels, rows never going back
    /// (what the detection scan's binary search relies on), on random rectangles.
    #[test]
    fn union_by_rows_is_exact_disjoint_and_row_ordered() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for _ in 0..50 {
            let rects: Vec<Span> = (0..rng.random_range(1..12))
                .map(|_| {
                    let (u0, v0) = (rng.random_range(0..60), rng.random_range(0..60));
                    span(
                        u0,
                        u0 + rng.random_range(1..30),
                        v0,
                        v0 + rng.random_range(1..30),
                    )
                })
                .collect();
            let union = union_by_rows(&rects);
            let inside = |r: &Span, u: u32, v: u32| r.u0 <= u && u < r.u1 && r.v0 <= v && v < r.v1;
            for v in 0..90 {
                for u in 0..90 {
                    let covered = rects.iter().any(|r| inside(r, u, v));
                    let hits = union.iter().filter(|r| inside(r, u, v)).count();
                    assert_eq!(hits, covered as usize, "pixel ({u}, {v})");
                }
            }
            assert!(
                union
                    .windows(2)
                    .all(|w| w[0].v0 <= w[1].v0 && w[0].v1 <= w[1].v1)
            );
            assert_eq!(union, union_by_rows_compressed(&rects), "{rects:?}");
        }
    }

    #[test]
    fn far_target_behind_near_one_is_occluded() {
        let near = Some(Region {
            span: span(0, 100, 0, 100),
            bands: [span(0, 100, 0, 100); BANDS],
            depth_m: 2.0,
        });
        let far = Some(Region {
            span: span(10, 60, 10, 60),
            bands: [span(10, 60, 10, 60); BANDS],
            depth_m: 5.0,
        });
        let beside = Some(Region {
            span: span(80, 180, 0, 100),
            bands: [span(80, 180, 0, 100); BANDS],
            depth_m: 6.0,
        });
        // `beside` is 20% covered: still visible.
        assert_eq!(
            visibility(&[far, near, None, beside]),
            vec![false, true, false, true]
        );
    }
}
