//! Live cameras: one capture thread per camera streams decoded frames into a latest-frame
//! slot, and the source hands the tracker each camera's newest frame, as the paper does
//! (older frames are overwritten, and counted). A camera is any [`CameraDevice`]: a V4L2
//! device (`v4l` feature), or a fake one in tests.
//!
//! Frames keep the driver's capture timestamp, not their arrival time, so that a user can
//! judge the cameras' synchronisation. A camera that fails drops out of the frame sets
//! (`None`, with the reason in [`FrameSet::missing`]) and the others go on:
//!
//! - gone (the device errs): out for good;
//! - a frame that does not decode: skipped; [`MAX_DECODE_ERRORS`] in a row, out for good;
//! - a frame whose capture time repeats or goes back: skipped as a duplicate or out of
//!   order (set timestamps never go back);
//! - a frame of another size than the rig calibrates: skipped while the size is wrong;
//! - stalled (no new frame within `frame_timeout`): left out, and not waited for again
//!   until it delivers, so that the rest keep their rate. The wait itself stalls the frame
//!   sets for `frame_timeout`, so the robot link's watchdog asserts the stop.
//!
//! With fewer than [`super::MIN_CAMERAS`] the source returns
//! [`SourceError::TooFewCameras`] and the caller (the robot link's watchdog) asserts the
//! safety stop.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use image::RgbImage;

pub use super::device::{CameraDevice, DeviceError, PixelFormat, RawFrame, decode, yuyv_to_rgb};
pub use super::slot::{Latest, LatestSlot};
use super::{FrameSet, FrameSource, SourceError};

/// A decoded frame and its capture time.
#[derive(Debug, Clone)]
pub struct Captured {
    pub image: Arc<RgbImage>,
    pub capture_s: f64,
}

/// Consecutive decode failures after which a camera counts as lost.
pub const MAX_DECODE_ERRORS: u32 = 10;

/// Cameras streaming into latest-frame slots; a [`FrameSource`].
pub struct LiveSource {
    names: Vec<String>,
    slots: Vec<Arc<LatestSlot<Captured>>>,
    seen: Vec<u64>,
    lost: Vec<Option<String>>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    /// How long `next_set` waits for a camera's next frame before leaving it out.
    pub frame_timeout: Duration,
    index: u64,
    first_capture_s: Option<f64>,
    /// The last set's timestamp: set timestamps never go back.
    last_timestamp_s: f64,
    /// Per camera: left out of the last set for want of a new frame (not waited for).
    stalled: Vec<Option<Instant>>,
    /// Per camera: the image size the rig calibrates (`None`: not checked).
    sizes_px: Vec<Option<(u32, u32)>>,
}

impl LiveSource {
    /// Starts one capture thread per device (in rig order).
    pub fn start(devices: Vec<Box<dyn CameraDevice>>) -> LiveSource {
        let stop = Arc::new(AtomicBool::new(false));
        let mut names = Vec::new();
        let mut slots = Vec::new();
        let mut threads = Vec::new();
        for mut device in devices {
            let name = device.name().to_string();
            let slot = Arc::new(LatestSlot::default());
            let (slot2, stop2) = (slot.clone(), stop.clone());
            threads.push(std::thread::spawn(move || {
                let mut errors = 0;
                let mut last_capture_s = f64::NEG_INFINITY;
                let mut out_of_order = 0u64;
                while !stop2.load(Ordering::Relaxed) {
                    match device.capture() {
                        Ok(raw) if raw.capture_s.is_nan() || raw.capture_s <= last_capture_s => {
                            out_of_order += 1;
                            let why = format!(
                                "frame captured at {:.3} s, not after the previous one ({:.3} s): skipped as a duplicate or out of order ({out_of_order} so far)",
                                raw.capture_s, last_capture_s
                            );
                            if out_of_order == 1 || out_of_order.is_power_of_two() {
                                tracing::warn!("camera {}: {why}", device.name());
                            }
                            slot2.skip(why);
                        }
                        Ok(raw) => match decode(&raw) {
                            Ok(image) => {
                                errors = 0;
                                last_capture_s = raw.capture_s;
                                slot2.put(Captured {
                                    image: Arc::new(image),
                                    capture_s: raw.capture_s,
                                });
                            }
                            Err(e) => {
                                errors += 1;
                                tracing::warn!("camera {}: {e}", device.name());
                                slot2.skip(format!("its last frame did not decode: {e}"));
                                if errors >= MAX_DECODE_ERRORS {
                                    slot2.end(format!(
                                        "{errors} frames in a row failed to decode ({e})"
                                    ));
                                    return;
                                }
                            }
                        },
                        Err(e) => {
                            tracing::warn!("camera {}: {e}", device.name());
                            slot2.end(e.to_string());
                            return;
                        }
                    }
                }
            }));
            names.push(name);
            slots.push(slot);
        }
        LiveSource {
            seen: vec![0; names.len()],
            lost: vec![None; names.len()],
            stalled: vec![None; names.len()],
            sizes_px: vec![None; names.len()],
            last_timestamp_s: 0.0,
            names,
            slots,
            stop,
            threads,
            frame_timeout: Duration::from_millis(500),
            index: 0,
            first_capture_s: None,
        }
    }

    /// Checks every frame against its rig camera's image size (in rig order): a frame of
    /// another size is left out of its set, saying so.
    pub fn expect_sizes(mut self, sizes_px: Vec<(u32, u32)>) -> LiveSource {
        for (slot, size) in self.sizes_px.iter_mut().zip(sizes_px) {
            *slot = Some(size);
        }
        self
    }

    /// Per camera, why it dropped out for good (`None`: live).
    pub fn lost(&self) -> &[Option<String>] {
        &self.lost
    }

    /// Per camera, frames overwritten before the tracker took them.
    pub fn overwritten(&self) -> Vec<u64> {
        self.slots.iter().map(|s| s.overwritten()).collect()
    }
}

impl FrameSource for LiveSource {
    fn cameras(&self) -> &[String] {
        &self.names
    }

    /// Each camera's newest frame newer than the last one returned (waiting up to
    /// `frame_timeout` for it); the set's timestamp is the latest capture time in it.
    fn next_set(&mut self) -> Result<Option<FrameSet>, SourceError> {
        let mut images = Vec::with_capacity(self.slots.len());
        let mut missing = Vec::with_capacity(self.slots.len());
        let mut capture_s = f64::NEG_INFINITY;
        for c in 0..self.slots.len() {
            if let Some(why) = &self.lost[c] {
                images.push(None);
                missing.push(Some(why.clone()));
                continue;
            }
            // A camera that stalled is not waited for again until it delivers.
            let wait = match self.stalled[c] {
                Some(_) => Duration::ZERO,
                None => self.frame_timeout,
            };
            match self.slots[c].newer_than(self.seen[c], wait) {
                Latest::New(sequence, frame) => {
                    self.seen[c] = sequence;
                    if let Some(since) = self.stalled[c].take() {
                        tracing::info!(
                            "camera {} delivers again after {:.1} s",
                            self.names[c],
                            since.elapsed().as_secs_f64()
                        );
                    }
                    let found = frame.image.dimensions();
                    match self.sizes_px[c] {
                        Some(size) if size != found => {
                            images.push(None);
                            missing.push(Some(format!(
                                "frame is {}x{}, the rig calibrates this camera at {}x{}",
                                found.0, found.1, size.0, size.1
                            )));
                        }
                        _ => {
                            capture_s = capture_s.max(frame.capture_s);
                            images.push(Some(RgbImage::clone(&frame.image)));
                            missing.push(None);
                        }
                    }
                }
                Latest::Stale => {
                    let since = *self.stalled[c].get_or_insert_with(|| {
                        tracing::warn!(
                            "camera {}: no new frame within {} ms: stalled",
                            self.names[c],
                            self.frame_timeout.as_millis()
                        );
                        Instant::now()
                    });
                    let why = self.slots[c].skipped().unwrap_or_else(|| {
                        format!(
                            "stalled: no new frame for {:.1} s",
                            (since.elapsed() + self.frame_timeout).as_secs_f64()
                        )
                    });
                    images.push(None);
                    missing.push(Some(why));
                }
                Latest::Ended(why) => {
                    tracing::warn!("camera {} lost: {why}", self.names[c]);
                    self.lost[c] = Some(why.clone());
                    images.push(None);
                    missing.push(Some(why));
                }
            }
        }
        let reasons: Vec<String> = self
            .names
            .iter()
            .zip(&missing)
            .filter_map(|(name, why)| why.as_ref().map(|w| format!("{name}: {w}")))
            .collect();
        let index = self.index;
        self.index += 1;
        let available = images.iter().filter(|i| i.is_some()).count();
        if available < super::min_cameras(self.slots.len()) {
            return Err(SourceError::TooFewCameras {
                index,
                available,
                cameras: self.slots.len(),
                reasons: reasons.join("; "),
            });
        }
        let first = *self.first_capture_s.get_or_insert(capture_s);
        let timestamp_s = (capture_s - first).max(self.last_timestamp_s);
        self.last_timestamp_s = timestamp_s;
        Ok(Some(FrameSet {
            index,
            timestamp_s,
            images,
            missing,
        }))
    }

    fn len_hint(&self) -> Option<u64> {
        None
    }
}

impl Drop for LiveSource {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for s in &self.slots {
            s.end("source closed".into());
        }
        // Capture threads blocked in a device return with its next frame; do not wait.
        for t in self.threads.drain(..) {
            drop(t);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::source::device::tests::yuyv;

    /// Frames of one colour every `period`, then (optionally) the device disappears.
    struct FakeCamera {
        name: String,
        frames: u32,
        gone_after: Option<u32>,
        period: Duration,
    }

    impl CameraDevice for FakeCamera {
        fn name(&self) -> &str {
            &self.name
        }
        fn capture(&mut self) -> Result<RawFrame, DeviceError> {
            if self.gone_after.is_some_and(|n| self.frames >= n) {
                return Err(DeviceError::Gone(format!("{} unplugged", self.name)));
            }
            std::thread::sleep(self.period);
            self.frames += 1;
            Ok(RawFrame {
                format: PixelFormat::Yuyv,
                width: 8,
                height: 4,
                data: yuyv(8, 4, 128, 128, 128),
                capture_s: 100.0 + self.frames as f64 * self.period.as_secs_f64(),
            })
        }
    }

    fn fake(name: &str, gone_after: Option<u32>) -> Box<dyn CameraDevice> {
        Box::new(FakeCamera {
            name: name.into(),
            frames: 0,
            gone_after,
            period: Duration::from_millis(2),
        })
    }

    #[test]
    fn a_camera_that_disappears_drops_out_and_too_few_end_tracking() {
        let mut source = LiveSource::start(vec![
            fake("a", None),
            fake("b", Some(20)),
            fake("c", Some(60)),
        ]);
        source.frame_timeout = Duration::from_millis(200);
        let first = source.next_set().unwrap().unwrap();
        assert_eq!(first.available(), 3);
        assert_eq!(first.timestamp_s, 0.0);
        // Camera b goes after 20 frames (about 40 ms): the sets go on with a and c.
        let mut after_b = None;
        for _ in 0..200 {
            match source.next_set() {
                Ok(Some(set)) if set.images[1].is_none() => {
                    assert!(set.images[0].is_some() && set.images[2].is_some());
                    after_b = Some(set);
                    break;
                }
                Ok(Some(_)) => std::thread::sleep(Duration::from_millis(1)),
                other => panic!("{other:?}"),
            }
        }
        let set = after_b.expect("camera b dropped out");
        assert!(set.timestamp_s > 0.0, "capture time, not arrival");
        assert!(source.lost()[1].as_deref().unwrap().contains("unplugged"));
        // Camera c goes too: one camera left is an error naming both.
        let err = loop {
            match source.next_set() {
                Ok(Some(_)) => std::thread::sleep(Duration::from_millis(1)),
                Ok(None) => panic!("a live source does not end"),
                Err(e) => break e.to_string(),
            }
        };
        assert!(
            err.contains("only 1 of 3") && err.contains("b: device gone"),
            "{err}"
        );
    }

    /// What a faulty camera does next.
    #[derive(Clone, Copy)]
    enum Fault {
        Good,
        RepeatTime,
        Corrupt,
        WrongSize,
        Stall,
    }

    /// A camera that runs through `script` (each entry: what, how many frames, ms apart),
    /// then delivers good frames for ever.
    struct FaultyCamera {
        script: Vec<(Fault, u32, u64)>,
        step: usize,
        done: u32,
        t: f64,
    }

    impl CameraDevice for FaultyCamera {
        fn name(&self) -> &str {
            "faulty"
        }
        fn capture(&mut self) -> Result<RawFrame, DeviceError> {
            let (fault, count, ms) =
                self.script
                    .get(self.step)
                    .copied()
                    .unwrap_or((Fault::Good, 1, 2));
            self.done += 1;
            if self.done >= count {
                (self.step, self.done) = (self.step + 1, 0);
            }
            std::thread::sleep(Duration::from_millis(ms));
            let good = |t: f64| RawFrame {
                format: PixelFormat::Yuyv,
                width: 8,
                height: 4,
                data: yuyv(8, 4, 90, 128, 128),
                capture_s: t,
            };
            Ok(match fault {
                Fault::Good | Fault::Stall => {
                    self.t += ms as f64 / 1e3;
                    good(self.t)
                }
                Fault::RepeatTime => good(self.t),
                Fault::Corrupt => {
                    self.t += ms as f64 / 1e3;
                    RawFrame {
                        format: PixelFormat::Mjpeg,
                        data: b"\xff\xd8 not a JPEG".to_vec(),
                        ..good(self.t)
                    }
                }
                Fault::WrongSize => {
                    self.t += ms as f64 / 1e3;
                    RawFrame {
                        width: 16,
                        data: yuyv(16, 4, 90, 128, 128),
                        ..good(self.t)
                    }
                }
            })
        }
    }

    #[test]
    fn a_faulty_camera_is_left_out_saying_why_and_the_others_go_on() {
        let faulty = FaultyCamera {
            script: vec![
                (Fault::Good, 10, 10),
                (Fault::RepeatTime, 20, 10),
                (Fault::Good, 10, 10),
                (Fault::Corrupt, 5, 40),
                (Fault::Good, 10, 10),
                (Fault::WrongSize, 20, 10),
                (Fault::Good, 10, 10),
                // One frame 1.5 s late: the camera stalls.
                (Fault::Stall, 1, 1500),
            ],
            step: 0,
            done: 0,
            t: 50.0,
        };
        let mut source =
            LiveSource::start(vec![fake("a", None), Box::new(faulty), fake("c", None)])
                .expect_sizes(vec![(8, 4); 3]);
        source.frame_timeout = Duration::from_millis(100);
        let (mut reasons, mut last_t, mut stalled_sets) = (Vec::<String>::new(), 0.0, 0);
        let started = Instant::now();
        let mut back_after_stall = false;
        while !back_after_stall {
            assert!(started.elapsed() < Duration::from_secs(30), "{reasons:?}");
            let set = source
                .next_set()
                .expect("two good cameras are enough")
                .unwrap();
            assert!(
                set.images[0].is_some() && set.images[2].is_some(),
                "the others go on"
            );
            assert!(set.timestamp_s >= last_t, "set timestamps never go back");
            last_t = set.timestamp_s;
            match &set.missing[1] {
                Some(why) => {
                    assert!(set.images[1].is_none());
                    if why.starts_with("stalled") {
                        stalled_sets += 1;
                    }
                    if !reasons.contains(why) {
                        reasons.push(why.clone());
                    }
                }
                None => back_after_stall = stalled_sets > 0,
            }
        }
        let saw = |what: &str| reasons.iter().any(|r| r.contains(what));
        assert!(saw("not after the previous one"), "{reasons:?}");
        assert!(saw("did not decode"), "{reasons:?}");
        assert!(
            saw("frame is 16x4, the rig calibrates this camera at 8x4"),
            "{reasons:?}"
        );
        assert!(saw("stalled: no new frame"), "{reasons:?}");
        // While it is stalled, the sets come at the other cameras' rate, not one per wait.
        assert!(stalled_sets > 20, "{stalled_sets} sets while stalled");
        assert!(
            source.lost()[1].is_none(),
            "a fault that passes is not a loss"
        );
    }
}
