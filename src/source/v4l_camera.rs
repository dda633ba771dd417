//! A USB camera through V4L2 (the `v4l` crate, feature `v4l`): memory-mapped streaming in
//! YUYV or MJPEG at a requested size, with the driver's capture timestamp. There are no
//! cameras on the development machine: this is built in CI (`--features v4l`) but only
//! the decoding and the latest-frame logic behind it are tested, with fake devices.

use v4l::buffer::Type;
use v4l::io::traits::CaptureStream;
use v4l::prelude::*;
use v4l::video::Capture;
use v4l::{Format, FourCC};

use super::live::{CameraDevice, DeviceError, PixelFormat, RawFrame};

pub struct V4lCamera {
    name: String,
    format: PixelFormat,
    width: u32,
    height: u32,
    // Declared before the device: dropped (streaming stopped) first.
    stream: MmapStream<'static>,
    _device: Device,
}

impl V4lCamera {
    /// Opens `path` (such as /dev/video0) at `width` x `height`, MJPEG if the camera has it
    /// at that size, else YUYV.
    pub fn open(path: &str, width: u32, height: u32) -> Result<V4lCamera, DeviceError> {
        let gone = |e: std::io::Error| DeviceError::Gone(format!("{path}: {e}"));
        let device = Device::with_path(path).map_err(gone)?;
        let mut chosen = None;
        for (fourcc, format) in [(b"MJPG", PixelFormat::Mjpeg), (b"YUYV", PixelFormat::Yuyv)] {
            let asked = Format::new(width, height, FourCC::new(fourcc));
            if let Ok(got) = device.set_format(&asked)
                && got.fourcc == asked.fourcc
                && got.width == width
                && got.height == height
            {
                chosen = Some(format);
                break;
            }
        }
        let format = chosen.ok_or_else(|| {
            DeviceError::Capture(format!(
                "{path}: neither MJPEG nor YUYV at {width}x{height}"
            ))
        })?;
        let stream = MmapStream::with_buffers(&device, Type::VideoCapture, 4).map_err(gone)?;
        Ok(V4lCamera {
            name: path.to_string(),
            format,
            width,
            height,
            stream,
            _device: device,
        })
    }
}

impl CameraDevice for V4lCamera {
    fn name(&self) -> &str {
        &self.name
    }

    fn capture(&mut self) -> Result<RawFrame, DeviceError> {
        let (data, meta) = self
            .stream
            .next()
            .map_err(|e| DeviceError::Gone(format!("{}: {e}", self.name)))?;
        let used = (meta.bytesused as usize).min(data.len());
        Ok(RawFrame {
            format: self.format,
            width: self.width,
            height: self.height,
            data: data[..used].to_vec(),
            capture_s: meta.timestamp.sec as f64 + meta.timestamp.usec as f64 * 1e-6,
        })
    }
}
