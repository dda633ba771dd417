//! Step 1 of [`Tracker::step`]: each camera's light against its background, the labels
//! (foreground with its hue-saturation bin, shadow, background) on the CPU or the GPU, the
//! cross-view shadow test and the integral images.

use rayon::prelude::*;

use super::{InputRef, Tracker};
use crate::geometry::PersonBox;
use crate::occlusion::{Region, Span};
use crate::rig::Rig;
use crate::segment::{ShadowColours, integrate, label_pixels, light};
use crate::source::FrameSet;

/// Segmentation looks only where a box within this distance of the tracking area can
/// project (targets are kept until 3 frame sets outside, particles spread beyond them).
const RELEVANT_MARGIN_M: f64 = 1.0;

/// ...widened by this many pixels (the z range of particles, rounding).
const RELEVANT_PAD_PX: u32 = 12;

/// Per camera and image row, the columns the tracker's segmentation looks at: where the
/// region of a `shape` standing within `RELEVANT_MARGIN_M` of the area can reach.
pub fn relevant_rows(rig: &Rig, shape: &PersonBox) -> Vec<Vec<(u32, u32)>> {
    rig.cameras()
        .par_iter()
        .map(|c| {
            crate::segment::relevant_columns(
                c,
                rig.area(),
                shape,
                RELEVANT_MARGIN_M,
                0.1,
                RELEVANT_PAD_PX,
            )
        })
        .collect()
}

impl Tracker {
    /// Labels the frame set. On the CPU path the segmentations are complete on return; on
    /// the GPU path the labels are only submitted, and [`Tracker::await_labels`] reads
    /// them back in the scoring's wait (one readback per frame set).
    pub(super) fn segment(&mut self, set: &FrameSet) {
        self.in_set = set.images.iter().map(Option::is_some).collect();
        self.measure_light(set);
        self.measure_local_light(set);
        match self
            .scorer
            .submit_labels(&set.images, &self.lights, &self.local_lights)
        {
            Ok(true) => {
                self.labels_pending = true;
                return;
            }
            Ok(false) => {}
            Err(e) => self.gpu_failed("segmentation", e),
        }
        self.label_cpu(set);
        self.finish_labels(InputRef::Images(set));
    }

    /// The GPU's labels of this frame set, when they are still on their way: after the
    /// scoring's wait, or waiting for them here. A GPU that fails here is given up, and
    /// the CPU labels the frame set.
    pub(super) fn await_labels(&mut self, set: &FrameSet) {
        if !std::mem::take(&mut self.labels_pending) {
            return;
        }
        // Without the GPU (it failed since the labels were submitted) nothing comes back.
        match self.scorer.collect_labels(&mut self.segmentations) {
            Ok(true) => {}
            Ok(false) => self.label_cpu(set),
            Err(e) => {
                self.gpu_failed("segmentation", e);
                self.label_cpu(set);
            }
        }
        self.finish_labels(InputRef::Images(set));
    }

    /// The shadow confirmation (where the GPU did not make it) and the integral images.
    /// A turned shadow pixel's bin comes from the image, or from its camera node's feed.
    pub(super) fn finish_labels(&mut self, input: InputRef<'_>) {
        // The GPU confirms shadows in its segmentation's submission.
        if !self.scorer.confirms_shadows() {
            let bins: Vec<Option<&[u8]>> = match input {
                InputRef::Images(_) => Vec::new(),
                InputRef::Feeds(set) => set
                    .feeds
                    .iter()
                    .map(|f| f.as_deref().map(|f| &f.shadow_bins[..]))
                    .collect(),
            };
            let colours = match input {
                InputRef::Images(set) => {
                    ShadowColours::Images(&set.images, &self.lights, &self.local_lights)
                }
                InputRef::Feeds(_) => ShadowColours::Bins(&bins),
            };
            self.floor_views
                .confirm_shadows_with(&mut self.segmentations, colours);
        }
        self.segmentations
            .par_iter_mut()
            .flatten()
            .for_each(integrate);
    }

    /// Each delivered camera's light against its background model (kept as it was for a
    /// camera missing from the set or a frame that cannot say, such as a blackout;
    /// unchanged throughout without `follow_light`).
    pub(super) fn measure_light(&mut self, set: &FrameSet) {
        let params = self.config.segment;
        if !params.follow_light {
            return;
        }
        self.lights
            .par_iter_mut()
            .zip(set.images.par_iter())
            .zip(self.background.cameras.par_iter())
            .zip(self.relevant_rows.par_iter())
            .for_each(|(((light, image), background), rows)| {
                if let Some(image) = image
                    && let Some(measured) =
                        light::estimate(image, background, rows, params.light_deadband)
                {
                    *light = measured;
                }
            });
    }

    /// Each delivered camera's light per tile, away from the targets' and the last
    /// detections' boxes (`None` where it is the camera's light everywhere, or
    /// `follow_light` or `follow_local_light` is off). Camera nodes, which know no targets, do not follow
    /// light locally.
    fn measure_local_light(&mut self, set: &FrameSet) {
        let params = self.config.segment;
        let cameras = self.rig.cameras().len();
        self.local_lights.resize(cameras, None);
        if !(params.follow_light && params.follow_local_light) {
            self.local_lights.iter_mut().for_each(|l| *l = None);
            return;
        }
        // The targets' boxes at their estimates and, while tracking starts (everyone in
        // the room is yet to be registered), the last frame set's detections'. Later a
        // detection may be the light itself, and guarding it would keep it.
        let margin = self.config.background.guard_margin;
        let shape = self.config.shape;
        let detected: Vec<Vec<Option<Region>>> = if self.starting_up() {
            let pending = self.pending.iter();
            pending
                .map(|(p, _)| self.project(&shape, p.extend(0.0)))
                .collect()
        } else {
            Vec::new()
        };
        let boxes: Vec<Vec<Span>> = (0..cameras)
            .map(|c| {
                self.projected
                    .iter()
                    .chain(&detected)
                    .filter_map(|regions| regions.get(c).copied().flatten())
                    .map(|r| r.span.grown(margin, margin))
                    .collect()
            })
            .collect();
        self.local_lights
            .par_iter_mut()
            .zip(set.images.par_iter())
            .zip(self.background.cameras.par_iter())
            .zip(self.lights.par_iter().zip(boxes.par_iter()))
            .for_each(|(((local, image), background), (light, boxes))| {
                *local = image.as_ref().and_then(|image| {
                    light::estimate_local(image, background, light, boxes, params.light_deadband)
                });
            });
    }

    pub(super) fn label_cpu(&mut self, set: &FrameSet) {
        let params = self.config.segment;
        self.segmentations
            .par_iter_mut()
            .zip(set.images.par_iter())
            .zip(self.background.cameras.par_iter())
            .zip(self.floor_views.eligible.par_iter())
            .zip(self.relevant_rows.par_iter().zip(self.lights.par_iter()))
            .zip(self.local_lights.par_iter())
            .for_each(
                |(((((slot, image), background), floor), (rows, light)), local)| match image {
                    Some(image) => {
                        let mut seg = slot.take().unwrap_or_default();
                        let local = local.as_ref();
                        label_pixels(
                            image, background, floor, rows, &params, light, local, &mut seg,
                        );
                        *slot = Some(seg);
                    }
                    None => *slot = None,
                },
            );
    }
}
