//! Keeping the background model up to date while tracking. A pixel that has differed from
//! the model (foreground or shadow) for [`UpkeepParams::absorb_s`] seconds in a row, while
//! no guard covered it, takes its present colour, in the model's light, as its mean. The
//! guards are the tracker's: every target's and detection's projected box, widened by
//! [`UpkeepParams::guard_margin`]. So an object put down, carried in or moved becomes part
//! of the background within `absorb_s`, and the place a removed object leaves (a ghost:
//! in the model, no longer in the image) goes the same way; a tracked person, however long
//! they stand, is never absorbed. What the tracker never registers, it absorbs:
//! docs/DESIGN.md ("A background that keeps up") says what that means for safety.
//!
//! A guard starts a pixel's count over, so that only `absorb_s` seconds with no guard at
//! all absorb it: a person whose box is missed for a frame set now and then is not eaten
//! away, and an object a person walks past is absorbed `absorb_s` after they have gone. A
//! pixel that segmentation did not look at keeps its count. The spread is kept.

use image::RgbImage;

use super::{LABEL_BACKGROUND, LABEL_SKIPPED, Light, Segmentation};
use crate::background::CameraBackground;
use crate::occlusion::Span;
use crate::params::Range;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UpkeepParams {
    /// Keep the model up to date at all (off: the trained model is used throughout).
    pub keep_up: bool,
    /// Seconds a pixel must differ from the model, unguarded, before it is absorbed.
    pub absorb_s: f64,
    /// Each guard is its box's region widened by this fraction of its width on each side
    /// and of its height above and below: arms, a stride, a person's shadow at the feet.
    pub guard_margin: f64,
}

impl Default for UpkeepParams {
    fn default() -> Self {
        UpkeepParams {
            keep_up: true,
            absorb_s: 5.0,
            guard_margin: 0.5,
        }
    }
}

impl UpkeepParams {
    /// The range of each field (`[background]`).
    pub const RANGES: &'static [(&'static str, Range)] = &[
        ("absorb_s", Range::above(0.0, 1e9)),
        ("guard_margin", Range::closed(0.0, 10.0)),
    ];
}

/// Marks a pixel that does not differ from the model (or has just been absorbed).
const AGREES: f32 = f32::NAN;

/// Pixels looked at together: a run of them that agrees with the model and has nothing
/// counting is passed over at once.
const CHUNK_PX: usize = 64;

/// [`Upkeep::marks`]: the pixel differs from the model, unguarded, and is counting.
pub const MARK_WAITING: u8 = 1;
/// [`Upkeep::marks`]: the pixel was absorbed a moment ago.
pub const MARK_ABSORBED: u8 = 2;

/// One camera's upkeep state.
#[derive(Debug, Clone, Default)]
pub struct Upkeep {
    /// Per pixel, since when (seconds after `origin_s`) it has differed from the model;
    /// [`AGREES`] where it does not.
    since_s: Vec<f32>,
    /// Per pixel, when (seconds after `origin_s`) it was last absorbed; [`AGREES`] where
    /// it never was.
    absorbed_s: Vec<f32>,
    /// The last frame set's time, seconds after `origin_s`.
    now_s: f32,
    /// Per pixel, whether a guard covers it this frame set (reused).
    guarded: Vec<bool>,
    /// Per run of [`CHUNK_PX`] pixels, whether any of them is counting.
    counting: Vec<bool>,
    /// The timestamp the counts are kept against (the first frame set's), so that `f32`
    /// keeps millisecond steps for days.
    origin_s: Option<f64>,
}

/// What one camera's upkeep did in one frame set.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct UpkeepReport {
    /// Pixels whose mean was replaced.
    pub absorbed_px: u32,
    /// Pixels that differ from the model, unguarded, and are counting towards absorption.
    pub waiting_px: u32,
}

impl Upkeep {
    /// One frame set: counts, and absorbs the pixels that have differed for long enough.
    /// `guards` are spans in this camera's image. A frame or segmentation of another size
    /// than the model changes nothing.
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        background: &mut CameraBackground,
        image: &RgbImage,
        seg: &Segmentation,
        guards: &[Span],
        light: &Light,
        timestamp_s: f64,
        params: &UpkeepParams,
    ) -> UpkeepReport {
        let (w, h) = (background.width_px, background.height_px);
        let n = w as usize * h as usize;
        if image.width() != w
            || image.height() != h
            || seg.width_px != w
            || seg.height_px != h
            || seg.labels.len() != n
            || background.mean.len() != n * 3
        {
            return UpkeepReport::default();
        }
        if self.since_s.len() != n {
            self.since_s = vec![AGREES; n];
            self.absorbed_s = vec![AGREES; n];
        }
        let origin_s = *self.origin_s.get_or_insert(timestamp_s);
        let now_s = (timestamp_s - origin_s) as f32;
        self.now_s = now_s;
        self.mark_guards(guards, w, h);
        let absorb_s = params.absorb_s as f32;
        let rgb = image.as_raw();
        let mut report = UpkeepReport::default();
        self.counting.resize(n.div_ceil(CHUNK_PX), false);
        for (k, labels) in seg.labels.chunks(CHUNK_PX).enumerate() {
            // Most of an image agrees with the model and has nothing counting: skipped
            // 64 pixels at a time.
            let quiet = labels.iter().fold(true, |q, &l| {
                q & (l == LABEL_BACKGROUND || l == LABEL_SKIPPED)
            });
            if quiet && !self.counting[k] {
                continue;
            }
            let first = k * CHUNK_PX;
            let range = first..first + labels.len();
            self.counting[k] = self.step_pixels(
                range,
                seg,
                background,
                rgb,
                light,
                now_s,
                absorb_s,
                &mut report,
            );
        }
        report
    }

    /// [`Upkeep::step`] on the pixels `range`; whether any of them is counting after it.
    #[allow(clippy::too_many_arguments)]
    fn step_pixels(
        &mut self,
        range: std::ops::Range<usize>,
        seg: &Segmentation,
        background: &mut CameraBackground,
        rgb: &[u8],
        light: &Light,
        now_s: f32,
        absorb_s: f32,
        report: &mut UpkeepReport,
    ) -> bool {
        let mut counting = false;
        for p in range {
            let label = seg.labels[p];
            let since = &mut self.since_s[p];
            if label == LABEL_SKIPPED {
                counting |= !since.is_nan();
                continue;
            }
            if label == LABEL_BACKGROUND || self.guarded[p] {
                *since = AGREES;
                continue;
            }
            if since.is_nan() {
                *since = now_s;
            }
            if now_s - *since >= absorb_s {
                let pixel = [rgb[p * 3], rgb[p * 3 + 1], rgb[p * 3 + 2]];
                background.mean[p * 3..p * 3 + 3].copy_from_slice(&light.unlit(pixel));
                *since = AGREES;
                self.absorbed_s[p] = now_s;
                report.absorbed_px += 1;
            } else {
                report.waiting_px += 1;
                counting = true;
            }
        }
        counting
    }

    /// Per pixel, what the upkeep is doing there, for display: [`MARK_ABSORBED`] where it
    /// was absorbed within the last `recent_s` seconds, [`MARK_WAITING`] where it differs
    /// from the model unguarded and counts towards absorption, 0 elsewhere (empty before
    /// the first frame set).
    pub fn marks(&self, recent_s: f32) -> Vec<u8> {
        self.since_s
            .iter()
            .zip(&self.absorbed_s)
            .map(|(since, absorbed)| {
                if self.now_s - absorbed <= recent_s {
                    MARK_ABSORBED
                } else if !since.is_nan() {
                    MARK_WAITING
                } else {
                    0
                }
            })
            .collect()
    }

    fn mark_guards(&mut self, guards: &[Span], w: u32, h: u32) {
        self.guarded.clear();
        self.guarded.resize(w as usize * h as usize, false);
        for g in guards {
            let (u0, u1) = (g.u0.min(w) as usize, g.u1.min(w) as usize);
            for v in g.v0.min(h)..g.v1.min(h) {
                let row = v as usize * w as usize;
                self.guarded[row + u0..row + u1.max(u0)].fill(true);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::segment::{SegmentParams, is_foreground, label_pixels};

    const W: u32 = 40;
    const H: u32 = 30;

    fn grey_background() -> CameraBackground {
        CameraBackground {
            camera: "c".into(),
            width_px: W,
            height_px: H,
            mean: vec![100; (W * H * 3) as usize],
            spread: vec![2; (W * H) as usize],
        }
    }

    /// The background with a block of another colour at columns 10..20, rows 5..15.
    fn with_block(rgb: [u8; 3]) -> RgbImage {
        RgbImage::from_fn(W, H, |x, y| {
            if (10..20).contains(&x) && (5..15).contains(&y) {
                image::Rgb(rgb)
            } else {
                image::Rgb([100, 100, 100])
            }
        })
    }

    fn labels(image: &RgbImage, bg: &CameraBackground) -> Segmentation {
        let mut seg = Segmentation::default();
        let params = SegmentParams::default();
        label_pixels(
            image,
            bg,
            &[],
            &[],
            &params,
            &Light::UNCHANGED,
            None,
            &mut seg,
        );
        seg
    }

    fn fg(seg: &Segmentation) -> usize {
        seg.labels.iter().filter(|&&l| is_foreground(l)).count()
    }

    fn run(
        frames: usize,
        image: &RgbImage,
        bg: &mut CameraBackground,
        upkeep: &mut Upkeep,
        guards: &[Span],
        from_s: f64,
    ) -> u32 {
        let params = UpkeepParams::default();
        let mut absorbed = 0;
        for i in 0..frames {
            let seg = labels(image, bg);
            let t = from_s + i as f64 * 0.04;
            let r = upkeep.step(bg, image, &seg, guards, &Light::UNCHANGED, t, &params);
            absorbed += r.absorbed_px;
        }
        absorbed
    }

    #[test]
    fn an_object_that_stays_is_absorbed_after_absorb_s_and_its_ghost_too() {
        let (mut bg, mut upkeep) = (grey_background(), Upkeep::default());
        let placed = with_block([30, 60, 160]);
        // 4.96 s: not yet.
        assert_eq!(run(125, &placed, &mut bg, &mut upkeep, &[], 0.0), 0);
        assert_eq!(fg(&labels(&placed, &bg)), 100);
        // The next frame set is 5 s after the first.
        assert_eq!(run(1, &placed, &mut bg, &mut upkeep, &[], 5.0), 100);
        assert_eq!(fg(&labels(&placed, &bg)), 0);
        assert_eq!(&bg.mean[((7 * W + 12) * 3) as usize..][..3], &[30, 60, 160]);
        // Taken away: its ghost differs from the model, and goes the same way.
        let empty = with_block([100, 100, 100]);
        assert_eq!(fg(&labels(&empty, &bg)), 100);
        assert_eq!(run(126, &empty, &mut bg, &mut upkeep, &[], 10.0), 100);
        assert_eq!(fg(&labels(&empty, &bg)), 0);
    }

    #[test]
    fn a_guarded_pixel_is_never_absorbed_and_starts_over() {
        let (mut bg, mut upkeep) = (grey_background(), Upkeep::default());
        let person = with_block([200, 40, 40]);
        let guard = [Span {
            u0: 11,
            u1: 19,
            v0: 6,
            v1: 14,
        }
        .grown(0.25, 0.25)];
        // Sixty seconds under a guard that covers the block.
        assert_eq!(run(1500, &person, &mut bg, &mut upkeep, &guard, 0.0), 0);
        assert_eq!(fg(&labels(&person, &bg)), 100);
        // A box missed now and then does not add up: 4 s unguarded, one guarded frame set,
        // 4 s unguarded again.
        let mut upkeep = Upkeep::default();
        assert_eq!(run(100, &person, &mut bg, &mut upkeep, &[], 0.0), 0);
        assert_eq!(run(1, &person, &mut bg, &mut upkeep, &guard, 4.0), 0);
        assert_eq!(run(100, &person, &mut bg, &mut upkeep, &[], 4.04), 0);
        // 5 s after the guard went, it is absorbed.
        assert_eq!(run(1, &person, &mut bg, &mut upkeep, &[], 9.04), 100);
    }

    #[test]
    fn a_pixel_that_agrees_again_starts_over() {
        let (mut bg, mut upkeep) = (grey_background(), Upkeep::default());
        let passing = with_block([200, 40, 40]);
        let empty = with_block([100, 100, 100]);
        assert_eq!(run(100, &passing, &mut bg, &mut upkeep, &[], 0.0), 0);
        assert_eq!(run(1, &empty, &mut bg, &mut upkeep, &[], 4.0), 0);
        assert_eq!(run(100, &passing, &mut bg, &mut upkeep, &[], 4.04), 0);
        assert_eq!(fg(&labels(&passing, &bg)), 100);
    }

    #[test]
    fn a_frame_of_another_size_changes_nothing() {
        let (mut bg, mut upkeep) = (grey_background(), Upkeep::default());
        let small = RgbImage::new(W - 1, H);
        let seg = labels(&with_block([0, 0, 0]), &bg);
        let params = UpkeepParams::default();
        let r = upkeep.step(&mut bg, &small, &seg, &[], &Light::UNCHANGED, 0.0, &params);
        assert_eq!(r, UpkeepReport::default());
        assert_eq!(bg, grey_background());
    }

    #[test]
    fn absorbed_colour_is_taken_in_the_models_light() {
        let (mut bg, mut upkeep) = (grey_background(), Upkeep::default());
        let image = with_block([60, 120, 200]);
        let light = Light {
            gain: [512, 512, 512],
        };
        let params = UpkeepParams::default();
        for i in 0..=130 {
            let mut seg = Segmentation::default();
            label_pixels(
                &image,
                &bg,
                &[],
                &[],
                &SegmentParams::default(),
                &light,
                None,
                &mut seg,
            );
            upkeep.step(
                &mut bg,
                &image,
                &seg,
                &[],
                &light,
                i as f64 * 0.04 + 0.001,
                &params,
            );
        }
        assert_eq!(&bg.mean[((7 * W + 12) * 3) as usize..][..3], &[30, 60, 100]);
    }
}
