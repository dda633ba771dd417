//! The cross-view shadow test. A shadow lies on the floor, so every camera that sees its
//! floor point sees it dimmed; a person standing on the floor hides a different floor
//! point from each camera. A shadow candidate whose floor point looks like plain, lit
//! background in another camera is therefore not shadow but a person in colours close to
//! the floor's (grey clothes over a grey floor), and becomes foreground.

use glam::{DVec2, DVec3};
use image::RgbImage;
use rayon::prelude::*;

use super::{LABEL_BACKGROUND, LABEL_SHADOW, Light, LocalLight, Segmentation};
use crate::rig::Rig;

/// No pixel: the floor point is outside that camera's image or behind it.
pub const NO_PIXEL: u32 = u32::MAX;
const NONE: u32 = NO_PIXEL;

/// Where the bin of a shadow candidate that turns into foreground comes from.
#[derive(Clone, Copy)]
pub enum ShadowColours<'a> {
    /// Each camera's frame, binned in its light (per tile, where the camera's local light
    /// is given).
    Images(
        &'a [Option<RgbImage>],
        &'a [Light],
        &'a [Option<LocalLight>],
    ),
    /// Per camera, the bin of every shadow candidate, in the order of its segmentation's
    /// `shadow_px` (as a camera node sends them).
    Bins(&'a [Option<&'a [u8]>]),
}

/// Per camera and pixel: whether shadow may be there, and where the same floor point is
/// in every other camera.
pub struct FloorViews {
    cameras: usize,
    /// `eligible[c][p]`: the pixel's ray meets the floor near the tracking area.
    pub eligible: Vec<Vec<bool>>,
    /// `links[c][p * (cameras - 1) + k]`: the pixel index in the k-th other camera.
    links: Vec<Vec<u32>>,
}

impl FloorViews {
    pub fn new(rig: &Rig, margin_m: f64) -> FloorViews {
        let cameras = rig.cameras();
        let n = cameras.len();
        let (min, max) = rig.area().bounds_m();
        let (min, max) = (min - DVec2::splat(margin_m), max + DVec2::splat(margin_m));
        let per_camera: Vec<(Vec<bool>, Vec<u32>)> = cameras
            .par_iter()
            .enumerate()
            .map(|(c, camera)| {
                let (w, h) = (camera.width_px() as usize, camera.height_px() as usize);
                let mut eligible = vec![false; w * h];
                let mut links = vec![NONE; w * h * n.saturating_sub(1)];
                for p in 0..w * h {
                    let pixel = DVec2::new((p % w) as f64, (p / w) as f64);
                    let Some(floor) = camera.pixel_to_plane(pixel, 0.0) else {
                        continue;
                    };
                    if floor.x < min.x || floor.y < min.y || floor.x > max.x || floor.y > max.y {
                        continue;
                    }
                    eligible[p] = true;
                    for (k, other) in cameras
                        .iter()
                        .enumerate()
                        .filter(|(o, _)| *o != c)
                        .map(|(_, o)| o)
                        .enumerate()
                    {
                        links[p * (n - 1) + k] = pixel_of(other, floor);
                    }
                }
                (eligible, links)
            })
            .collect();
        let (eligible, links) = per_camera.into_iter().unzip();
        FloorViews {
            cameras: n,
            eligible,
            links,
        }
    }

    /// Cameras the views were built for.
    pub fn cameras(&self) -> usize {
        self.cameras
    }

    /// Camera `c`'s links: per pixel `p`, entry `p * (cameras - 1) + k` is the pixel of
    /// the same floor point in the `k`-th other camera (cameras in order, `c` left out),
    /// or [`NO_PIXEL`].
    pub fn links(&self, c: usize) -> &[u32] {
        &self.links[c]
    }

    /// Turns shadow candidates into foreground where another camera sees their floor point
    /// as background. `segs[c]` holds first-pass labels and the list of its shadow pixels
    /// (from [`super::label_pixels`]; afterwards it lists only the shadow left); cameras
    /// missing from the frame set are `None` and give no evidence. A pixel turned into
    /// foreground gets its bin in the background's light (`lights[c]`, unchanged where
    /// missing). Returns, per camera, the pixels it turned into foreground.
    pub fn confirm_shadows(
        &self,
        segs: &mut [Option<Segmentation>],
        images: &[Option<RgbImage>],
        lights: &[Light],
    ) -> Vec<Vec<u32>> {
        self.confirm_shadows_with(segs, ShadowColours::Images(images, lights, &[]))
    }

    /// [`FloorViews::confirm_shadows`], the bins of the pixels it turns into foreground
    /// taken from `colours`.
    pub fn confirm_shadows_with(
        &self,
        segs: &mut [Option<Segmentation>],
        colours: ShadowColours<'_>,
    ) -> Vec<Vec<u32>> {
        let n = self.cameras;
        let flips: Vec<Vec<u32>> = (0..n)
            .into_par_iter()
            .map(|c| {
                let Some(seg) = segs.get(c).and_then(|s| s.as_ref()) else {
                    return Vec::new();
                };
                let others: Vec<Option<&Segmentation>> = (0..n)
                    .filter(|&o| o != c)
                    .map(|o| segs.get(o).and_then(|s| s.as_ref()))
                    .collect();
                let links = &self.links[c];
                seg.shadow_px
                    .iter()
                    .copied()
                    .filter(|&p| seg.labels.get(p as usize) == Some(&LABEL_SHADOW))
                    .filter(|&p| {
                        let p = p as usize;
                        others.iter().enumerate().any(|(k, other)| {
                            let link = links[p * (n - 1) + k];
                            link != NONE
                                && other.is_some_and(|o| {
                                    o.labels.get(link as usize) == Some(&LABEL_BACKGROUND)
                                })
                        })
                    })
                    .collect()
            })
            .collect();
        let mut applied = vec![Vec::new(); n];
        for (c, ((seg, flips), out)) in segs.iter_mut().zip(flips).zip(&mut applied).enumerate() {
            let Some(seg) = seg.as_mut() else {
                continue;
            };
            match colours {
                ShadowColours::Images(images, lights, locals) => {
                    let Some(image) = images.get(c).and_then(Option::as_ref) else {
                        continue;
                    };
                    let light = lights.get(c).copied().unwrap_or_default();
                    let local = locals.get(c).and_then(Option::as_ref);
                    let (rgb, w) = (image.as_raw(), image.width());
                    for &p in &flips {
                        let here = local.map_or(&light, |l| l.at(p % w, p / w));
                        seg.labels[p as usize] = here.pixel_bin(rgb, p);
                    }
                }
                ShadowColours::Bins(bins) => {
                    let Some(bins) = bins.get(c).copied().flatten() else {
                        continue;
                    };
                    // The flips are shadow candidates, so each is found in the (ascending)
                    // list the bins follow.
                    for &p in &flips {
                        if let Ok(j) = seg.shadow_px.binary_search(&p)
                            && let Some(&bin) = bins.get(j)
                        {
                            seg.labels[p as usize] = bin;
                        }
                    }
                }
            }
            if !flips.is_empty() {
                let labels = &seg.labels;
                seg.shadow_px
                    .retain(|&p| labels.get(p as usize) == Some(&LABEL_SHADOW));
            }
            *out = flips;
        }
        applied
    }
}

fn pixel_of(camera: &crate::geometry::Camera, point: DVec3) -> u32 {
    let proj = camera.projection(point);
    if !proj.visible {
        return NONE;
    }
    let (u, v) = (proj.pixel.x.round(), proj.pixel.y.round());
    let (w, h) = (camera.width_px() as f64, camera.height_px() as f64);
    if u < 0.0 || v < 0.0 || u >= w || v >= h {
        return NONE;
    }
    (v as u32) * camera.width_px() + u as u32
}
