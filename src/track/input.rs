//! What the tracker steps on: a frame set of images, or a frame set of camera feeds (the
//! per-camera half of a step, made on camera nodes: [`super::feed`]).

use std::sync::Arc;

use super::feed::CameraFeed;
use crate::source::{FrameSet, FrameSource, SourceError};

/// One synchronised frame set from camera nodes: per rig camera, what its node sent in
/// place of the image.
#[derive(Debug, Clone)]
pub struct FeedSet {
    /// 0-based frame index in the sequence.
    pub index: u64,
    /// Seconds since the start of the sequence (or capture time on the nodes' clock).
    pub timestamp_s: f64,
    /// One entry per rig camera, in rig order; `None` where the camera was dropped.
    pub feeds: Vec<Option<Arc<CameraFeed>>>,
    /// Per rig camera: why it has no feed in this set (`None` where it has one).
    pub missing: Vec<Option<String>>,
}

impl FeedSet {
    /// Per rig camera, whether it delivered a feed.
    pub fn delivered(&self) -> Vec<bool> {
        self.feeds.iter().map(Option::is_some).collect()
    }

    pub fn available(&self) -> usize {
        self.feeds.iter().filter(|f| f.is_some()).count()
    }
}

/// A frame set as the tracker takes it.
#[derive(Debug, Clone)]
pub enum Input {
    Images(FrameSet),
    Feeds(FeedSet),
}

impl Input {
    pub fn index(&self) -> u64 {
        self.as_ref().index()
    }

    pub fn timestamp_s(&self) -> f64 {
        self.as_ref().timestamp_s()
    }

    /// Per rig camera, whether it delivered an image or a feed.
    pub fn delivered(&self) -> Vec<bool> {
        self.as_ref().delivered()
    }

    pub fn available(&self) -> usize {
        self.as_ref().available()
    }

    /// Per rig camera: why it has no image or feed in this set.
    pub fn missing(&self) -> &[Option<String>] {
        match self {
            Input::Images(set) => &set.missing,
            Input::Feeds(set) => &set.missing,
        }
    }

    /// The images, where they are here (not on camera nodes).
    pub fn images(&self) -> Option<&FrameSet> {
        match self {
            Input::Images(set) => Some(set),
            Input::Feeds(_) => None,
        }
    }

    pub fn as_ref(&self) -> InputRef<'_> {
        match self {
            Input::Images(set) => InputRef::Images(set),
            Input::Feeds(set) => InputRef::Feeds(set),
        }
    }
}

/// [`Input`], borrowed.
#[derive(Debug, Clone, Copy)]
pub enum InputRef<'a> {
    Images(&'a FrameSet),
    Feeds(&'a FeedSet),
}

impl<'a> From<&'a FrameSet> for InputRef<'a> {
    fn from(set: &'a FrameSet) -> Self {
        InputRef::Images(set)
    }
}

impl<'a> From<&'a FeedSet> for InputRef<'a> {
    fn from(set: &'a FeedSet) -> Self {
        InputRef::Feeds(set)
    }
}

impl<'a> From<&'a Input> for InputRef<'a> {
    fn from(input: &'a Input) -> Self {
        input.as_ref()
    }
}

impl InputRef<'_> {
    pub fn index(&self) -> u64 {
        match self {
            InputRef::Images(set) => set.index,
            InputRef::Feeds(set) => set.index,
        }
    }

    pub fn timestamp_s(&self) -> f64 {
        match self {
            InputRef::Images(set) => set.timestamp_s,
            InputRef::Feeds(set) => set.timestamp_s,
        }
    }

    pub fn delivered(&self) -> Vec<bool> {
        match self {
            InputRef::Images(set) => set.delivered(),
            InputRef::Feeds(set) => set.delivered(),
        }
    }

    pub fn available(&self) -> usize {
        match self {
            InputRef::Images(set) => set.available(),
            InputRef::Feeds(set) => set.available(),
        }
    }
}

/// Yields the tracker's input until the sequence ends: frame sets of images from a
/// [`FrameSource`] ([`ImageInput`]), or of feeds from camera nodes.
pub trait InputSource: Send {
    /// The next frame set, `Ok(None)` once the sequence has ended (see
    /// [`FrameSource::next_set`]).
    fn next_input(&mut self) -> Result<Option<Input>, SourceError>;
}

/// A [`FrameSource`]'s frame sets, as input.
pub struct ImageInput(pub Box<dyn FrameSource>);

impl InputSource for ImageInput {
    fn next_input(&mut self) -> Result<Option<Input>, SourceError> {
        Ok(self.0.next_set()?.map(Input::Images))
    }
}
