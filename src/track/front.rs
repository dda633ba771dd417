//! The camera-node half of a step: [`Tracker::front`] makes a camera's [`CameraFeed`] on
//! its node, and the tracker installs the feeds of a [`FeedSet`] in place of segmenting
//! the images.

use std::time::Instant;

use rayon::prelude::*;

use super::times::{StageTimes, ms};
use super::{CameraFeed, FEED_VERSION, FeedSet, InputRef, Tracker};
use crate::features;
use crate::source::FrameSet;

impl Tracker {
    /// The per-camera half of a step, as a camera node runs it on its cameras' frames
    /// (the other cameras `None` in `set`), on the CPU: each camera's light, first-pass
    /// labels, frame state, cue features and thumb, as [`CameraFeed`]s. A tracker given
    /// these in a [`FeedSet`] steps exactly as on the images.
    pub fn front(&mut self, set: &FrameSet) -> Vec<Option<CameraFeed>> {
        self.measure_light(set);
        self.label_cpu(set);
        if !self.cues.is_empty() {
            features::advance_all(&mut self.frames, &set.images);
            for cue in &mut self.cues {
                cue.prepare(&self.frames);
            }
        }
        let (cameras, segs, lights, locals, cues) = (
            self.rig.cameras(),
            &self.segmentations,
            &self.lights,
            &self.local_lights,
            &self.cues,
        );
        (0..cameras.len())
            .into_par_iter()
            .map(|c| {
                let image = set.images.get(c)?.as_ref()?;
                let seg = segs.get(c)?.as_ref()?;
                let light = lights.get(c).copied().unwrap_or_default();
                let local = locals.get(c).and_then(Option::as_ref);
                let (rgb, w) = (image.as_raw(), image.width());
                let shadow_bins = seg
                    .shadow_px
                    .iter()
                    .map(|&p| {
                        local
                            .map_or(&light, |l| l.at(p % w, p / w))
                            .pixel_bin(rgb, p)
                    })
                    .collect();
                let thumb = crate::rating::Thumb::of(image);
                Some(CameraFeed {
                    version: FEED_VERSION,
                    camera: cameras[c].name().to_string(),
                    frame: set.index,
                    capture_s: set.timestamp_s,
                    light: light.gain,
                    width_px: seg.width_px,
                    height_px: seg.height_px,
                    labels: seg.labels.clone(),
                    shadow_px: seg.shadow_px.clone(),
                    shadow_bins,
                    cues: cues
                        .iter()
                        .filter_map(|q| Some((q.name(), q.export(c)?)))
                        .collect(),
                    thumb_width_px: thumb.width_px,
                    thumb_height_px: thumb.height_px,
                    thumb_rgb: thumb.rgb,
                })
            })
            .collect()
    }

    /// The per-camera half of a step from camera nodes' feeds ([`Tracker::front`]): their
    /// lights, labels and cue features are installed, and the cross-view shadow test and
    /// the integral images are made here, as [`Tracker::segment`] does on the images.
    pub(super) fn take_feeds(&mut self, set: &FeedSet, times: &mut StageTimes) {
        if !self.scorer.takes_feeds() {
            let why = "camera nodes send labels, which the GPU path does not take";
            tracing::warn!("{why}; the CPU tracks");
            self.scorer = Box::new(super::scorer::CpuScorer);
            self.gpu_failure = Some(why.into());
        }
        let t = Instant::now();
        let n = self.rig.cameras().len();
        let cameras = self.rig.cameras();
        // A feed that does not fit its camera is that camera lost (the node side checks
        // this too: `node::NodeSource`).
        let feeds: Vec<Option<&CameraFeed>> = (0..n)
            .map(|c| {
                let feed = set.feeds.get(c).and_then(|f| f.as_deref())?;
                let camera = &cameras[c];
                match feed.check_camera(camera.width_px(), camera.height_px()) {
                    Ok(()) => Some(feed),
                    Err(e) => {
                        tracing::warn!("frame set {}: {e}; camera left out", set.index);
                        None
                    }
                }
            })
            .collect();
        self.in_set = feeds.iter().map(Option::is_some).collect();
        for (c, feed) in feeds.iter().enumerate() {
            if let Some(feed) = feed {
                self.lights[c] = feed.light();
            }
            self.segmentations[c] = feed.map(CameraFeed::segmentation);
        }
        self.finish_labels(InputRef::Feeds(set));
        times.segment = ms(t);
        let cameras = self.rig.cameras();
        for cue in &mut self.cues {
            let t = Instant::now();
            for (c, feed) in feeds.iter().enumerate() {
                let data = feed.and_then(|f| {
                    f.cues
                        .iter()
                        .find(|(name, _)| *name == cue.name())
                        .map(|(_, d)| &d[..])
                });
                let size = (cameras[c].width_px(), cameras[c].height_px());
                if let Err(e) = cue.import(c, data, size) {
                    tracing::warn!(
                        "frame set {}, camera {}: {e}; the cue does not judge there",
                        set.index,
                        cameras[c].name()
                    );
                }
            }
            times.add_cue(cue.name(), ms(t));
        }
    }
}
