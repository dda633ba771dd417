//! What a camera node sends for one camera and one frame: the per-camera half of a
//! tracker step ([`crate::track::Tracker::front`]), everything the tracker's other half
//! ([`crate::track::Tracker::step`] on a set of feeds) reads of the camera's image.
//!
//! - the light gains measured against the background model;
//! - the first-pass labels (hue-saturation bin, shadow or background per pixel) before the
//!   cross-view shadow test, which needs every camera and so runs at the tracker, with the
//!   bin each shadow pixel takes if that test turns it into foreground;
//! - the feature images of the cues beyond colour (edges, motion history), in the cue's
//!   own encoding ([`crate::cue::Cue::export`]);
//! - the rating's thumb (every fourth pixel), from which the SVM features are computed.
//!
//! On the wire: postcard, then LZ4 with the decoded size in front. The labels are mostly
//! background and compress 20-50 times (see docs/NODES.md for measured sizes).

use serde::{Deserialize, Serialize};

use crate::cue::CueName;
use crate::rating::Thumb;
use crate::segment::{Light, Segmentation};

/// The wire format's version: a feed of another version is refused, not misread.
pub const FEED_VERSION: u16 = 1;

/// The largest feed the tracker accepts, decoded (a 4K camera's labels and features fit
/// well within it); a feed saying it is larger is refused before anything is allocated.
pub const MAX_FEED_BYTES: usize = 256 << 20;

/// One camera's per-frame data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraFeed {
    pub version: u16,
    /// The rig camera's name.
    pub camera: String,
    /// The frame's index at its node (a replay's frame number).
    pub frame: u64,
    /// Capture time, seconds: a replay's timestamp, or a live camera's capture time on the
    /// wall clock (Unix seconds), which the nodes are taken to share.
    pub capture_s: f64,
    pub light: [u32; 3],
    pub width_px: u32,
    pub height_px: u32,
    pub labels: Vec<u8>,
    /// The shadow candidates, ascending pixel indices, and the bin of each.
    pub shadow_px: Vec<u32>,
    pub shadow_bins: Vec<u8>,
    /// The cues' feature images, in cue order.
    pub cues: Vec<(CueName, Vec<u8>)>,
    pub thumb_width_px: u32,
    pub thumb_height_px: u32,
    pub thumb_rgb: Vec<u8>,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FeedError {
    #[error("not a feed: {0}")]
    Malformed(String),
    #[error("feed version {found}, this build reads version {FEED_VERSION}")]
    Version { found: u16 },
    #[error("feed of camera \"{camera}\": {message}")]
    Invalid { camera: String, message: String },
}

impl CameraFeed {
    /// The bytes its images and lists hold.
    pub fn heap_bytes(&self) -> usize {
        self.labels.len()
            + self.shadow_px.len() * 4
            + self.shadow_bins.len()
            + self.cues.iter().map(|(_, c)| c.len()).sum::<usize>()
            + self.thumb_rgb.len()
            + self.camera.len()
    }

    /// The feed's segmentation (labels and shadow candidates; the integral image is made
    /// at the tracker).
    pub fn segmentation(&self) -> Segmentation {
        Segmentation {
            width_px: self.width_px,
            height_px: self.height_px,
            labels: self.labels.clone(),
            integral: Vec::new(),
            shadow_px: self.shadow_px.clone(),
        }
    }

    pub fn light(&self) -> Light {
        Light { gain: self.light }
    }

    pub fn thumb(&self) -> Thumb {
        Thumb::from_rgb(
            self.thumb_width_px,
            self.thumb_height_px,
            self.thumb_rgb.clone(),
        )
    }

    pub fn encode(&self) -> Vec<u8> {
        // Serialising plain vectors and numbers into memory cannot fail.
        let plain = postcard::to_stdvec(self).unwrap_or_default();
        lz4_flex::compress_prepend_size(&plain)
    }

    /// Decodes a feed and checks it against itself: sizes agree, shadow pixels ascend and
    /// are in the image. Whether it fits the rig is [`CameraFeed::check_camera`]'s.
    pub fn decode(bytes: &[u8]) -> Result<CameraFeed, FeedError> {
        let size = bytes
            .get(..4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
            .ok_or_else(|| FeedError::Malformed(format!("{} bytes", bytes.len())))?;
        if size > MAX_FEED_BYTES {
            return Err(FeedError::Malformed(format!(
                "says it holds {size} bytes, more than the {MAX_FEED_BYTES} accepted"
            )));
        }
        let plain = lz4_flex::decompress_size_prepended(bytes)
            .map_err(|e| FeedError::Malformed(format!("LZ4: {e}")))?;
        // The version comes first (a varint): read it alone so that another version's
        // layout is reported as such.
        let (version, _) = postcard::take_from_bytes::<u16>(&plain)
            .map_err(|e| FeedError::Malformed(format!("version: {e}")))?;
        if version != FEED_VERSION {
            return Err(FeedError::Version { found: version });
        }
        let feed: CameraFeed =
            postcard::from_bytes(&plain).map_err(|e| FeedError::Malformed(e.to_string()))?;
        feed.check()?;
        Ok(feed)
    }

    fn invalid(&self, message: impl Into<String>) -> FeedError {
        FeedError::Invalid {
            camera: self.camera.clone(),
            message: message.into(),
        }
    }

    /// Refuses `len` entries (`what.0`) for a `w`x`h` `what.1` of `per_px` entries a pixel.
    fn check_size(
        &self,
        len: usize,
        (w, h): (u32, u32),
        per_px: u128,
        what: (&str, &str),
    ) -> Result<(), FeedError> {
        if len as u128 == w as u128 * h as u128 * per_px {
            return Ok(());
        }
        Err(self.invalid(format!("{len} {} for a {w}x{h} {}", what.0, what.1)))
    }

    fn check(&self) -> Result<(), FeedError> {
        let pixels = self.width_px as u64 * self.height_px as u64;
        let image = (self.width_px, self.height_px);
        self.check_size(self.labels.len(), image, 1, ("labels", "image"))?;
        if self.shadow_bins.len() != self.shadow_px.len() {
            return Err(self.invalid(format!(
                "{} shadow bins for {} shadow pixels",
                self.shadow_bins.len(),
                self.shadow_px.len()
            )));
        }
        if self.shadow_px.windows(2).any(|w| w[0] >= w[1])
            || self.shadow_px.last().is_some_and(|&p| p as u64 >= pixels)
        {
            return Err(self.invalid("shadow pixels out of order or outside the image"));
        }
        let thumb = (self.thumb_width_px, self.thumb_height_px);
        self.check_size(self.thumb_rgb.len(), thumb, 3, ("thumb bytes", "thumb"))?;
        if !self.capture_s.is_finite() {
            return Err(self.invalid("capture time is not a number"));
        }
        Ok(())
    }

    /// Checks that the feed fits the rig camera it names: its image size, and its thumb's.
    pub fn check_camera(&self, width_px: u32, height_px: u32) -> Result<(), FeedError> {
        if (self.width_px, self.height_px) != (width_px, height_px) {
            return Err(self.invalid(format!(
                "{}x{} labels, the rig's camera is {width_px}x{height_px}",
                self.width_px, self.height_px
            )));
        }
        let step = crate::rating::features::THUMB_STEP;
        if (self.thumb_width_px, self.thumb_height_px)
            != (width_px.div_ceil(step), height_px.div_ceil(step))
        {
            return Err(self.invalid("its thumb does not fit the camera's image size"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feed() -> CameraFeed {
        CameraFeed {
            version: FEED_VERSION,
            camera: "c0".into(),
            frame: 7,
            capture_s: 0.28,
            light: [256, 250, 260],
            width_px: 8,
            height_px: 4,
            labels: (0..32).map(|i| if i % 5 == 0 { 3 } else { 255 }).collect(),
            shadow_px: vec![1, 9],
            shadow_bins: vec![4, 5],
            cues: vec![(CueName::Edges, vec![1, 2, 3])],
            thumb_width_px: 2,
            thumb_height_px: 1,
            thumb_rgb: vec![10, 20, 30, 40, 50, 60],
        }
    }

    #[test]
    fn a_feed_comes_back_as_it_went() {
        let f = feed();
        assert_eq!(CameraFeed::decode(&f.encode()), Ok(f.clone()));
        // The fuzz target's seed: CUETRACK_WRITE_FEED_SEED=1 cargo test a_feed_comes_back.
        if std::env::var_os("CUETRACK_WRITE_FEED_SEED").is_some() {
            let path = concat!(env!("CARGO_MANIFEST_DIR"), "/fuzz/seeds/camera_feed/small");
            std::fs::write(path, f.encode()).expect("writing the seed");
        }
        assert!(f.check_camera(8, 4).is_ok());
        assert!(f.check_camera(8, 5).is_err());
    }

    #[test]
    fn bad_feeds_are_refused_with_a_reason() {
        assert!(matches!(
            CameraFeed::decode(&[1, 2]),
            Err(FeedError::Malformed(_))
        ));
        let mut huge = feed().encode();
        huge[..4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(
            CameraFeed::decode(&huge),
            Err(FeedError::Malformed(m)) if m.contains("more than")
        ));
        let mut other = feed();
        other.version = 9;
        assert_eq!(
            CameraFeed::decode(&other.encode()),
            Err(FeedError::Version { found: 9 })
        );
        let mut short = feed();
        short.labels.pop();
        assert!(matches!(
            CameraFeed::decode(&short.encode()),
            Err(FeedError::Invalid { message, .. }) if message.contains("31 labels")
        ));
        let mut unordered = feed();
        unordered.shadow_px = vec![9, 1];
        assert!(CameraFeed::decode(&unordered.encode()).is_err());
        // Every truncation of a good feed is refused, none panics.
        let good = feed().encode();
        for n in 0..good.len() {
            assert!(CameraFeed::decode(&good[..n]).is_err(), "{n} bytes");
        }
    }
}
