//! A live camera as the source sees it: a device that blocks until its next frame, and the
//! decoding of what it delivers (YUYV, MJPEG) into RGB.

use image::RgbImage;

/// Pixel formats a camera may deliver.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelFormat {
    /// YUV 4:2:2, Y0 U Y1 V per pixel pair (V4L2's YUYV).
    Yuyv,
    /// One JPEG per frame (V4L2's MJPG).
    Mjpeg,
}

/// One captured frame as the device delivered it.
#[derive(Debug, Clone)]
pub struct RawFrame {
    pub format: PixelFormat,
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
    /// The driver's capture time, seconds on its clock.
    pub capture_s: f64,
}

/// Why a device stopped delivering.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeviceError {
    #[error("device gone: {0}")]
    Gone(String),
    #[error("capture failed: {0}")]
    Capture(String),
}

/// A camera that blocks until its next frame.
pub trait CameraDevice: Send {
    fn name(&self) -> &str;
    fn capture(&mut self) -> Result<RawFrame, DeviceError>;
}

/// YUYV to RGB with the BT.601 limited-range integer transform (as libv4l converts).
pub fn yuyv_to_rgb(data: &[u8], width: u32, height: u32) -> Result<RgbImage, String> {
    let (w, h) = (width as usize, height as usize);
    if w % 2 != 0 {
        return Err(format!("YUYV width {w} is odd"));
    }
    if data.len() < w * h * 2 {
        return Err(format!(
            "YUYV {w}x{h}: {} bytes, expected {}",
            data.len(),
            w * h * 2
        ));
    }
    let mut rgb = Vec::with_capacity(w * h * 3);
    let clamp = |x: i32| x.clamp(0, 255) as u8;
    for quad in data[..w * h * 2].chunks_exact(4) {
        let (u, v) = (quad[1] as i32 - 128, quad[3] as i32 - 128);
        for y in [quad[0], quad[2]] {
            let c = 298 * (y as i32 - 16);
            rgb.push(clamp((c + 409 * v + 128) >> 8));
            rgb.push(clamp((c - 100 * u - 208 * v + 128) >> 8));
            rgb.push(clamp((c + 516 * u + 128) >> 8));
        }
    }
    RgbImage::from_raw(width, height, rgb).ok_or_else(|| "YUYV: buffer size".into())
}

/// Decodes a raw frame to RGB; the error says what was wrong with it.
pub fn decode(frame: &RawFrame) -> Result<RgbImage, String> {
    let image = match frame.format {
        PixelFormat::Yuyv => yuyv_to_rgb(&frame.data, frame.width, frame.height)?,
        PixelFormat::Mjpeg => {
            image::load_from_memory_with_format(&frame.data, image::ImageFormat::Jpeg)
                .map_err(|e| format!("MJPEG: {e}"))?
                .to_rgb8()
        }
    };
    if image.width() != frame.width || image.height() != frame.height {
        return Err(format!(
            "frame is {}x{}, the device said {}x{}",
            image.width(),
            image.height(),
            frame.width,
            frame.height
        ));
    }
    Ok(image)
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    pub(in crate::source) fn yuyv(width: u32, height: u32, y: u8, u: u8, v: u8) -> Vec<u8> {
        [y, u, y, v].repeat((width * height / 2) as usize)
    }

    #[test]
    fn yuyv_decodes_with_bt601_and_rejects_bad_buffers() {
        let white = yuyv_to_rgb(&yuyv(4, 2, 235, 128, 128), 4, 2).unwrap();
        assert_eq!(white.get_pixel(3, 1).0, [255, 255, 255]);
        let black = yuyv_to_rgb(&yuyv(4, 2, 16, 128, 128), 4, 2).unwrap();
        assert_eq!(black.get_pixel(0, 0).0, [0, 0, 0]);
        let red = yuyv_to_rgb(&yuyv(2, 1, 81, 90, 240), 2, 1).unwrap();
        assert_eq!(red.get_pixel(1, 0).0, [255, 0, 0]);
        assert!(
            yuyv_to_rgb(&yuyv(4, 2, 0, 0, 0), 3, 2)
                .unwrap_err()
                .contains("odd")
        );
        assert!(
            yuyv_to_rgb(&[0; 10], 4, 2)
                .unwrap_err()
                .contains("expected 16")
        );
    }

    #[test]
    fn mjpeg_decodes_and_a_wrong_size_or_garbage_is_an_error() {
        let image = RgbImage::from_fn(32, 16, |u, v| {
            image::Rgb([(u * 8) as u8, (v * 16) as u8, 90])
        });
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95)
            .encode_image(&image)
            .unwrap();
        let frame = |width, data: Vec<u8>| RawFrame {
            format: PixelFormat::Mjpeg,
            width,
            height: 16,
            data,
            capture_s: 0.0,
        };
        let decoded = decode(&frame(32, jpeg.clone())).unwrap();
        let p = decoded.get_pixel(20, 10).0;
        assert!(
            (p[0] as i32 - 160).abs() < 12 && (p[2] as i32 - 90).abs() < 12,
            "{p:?}"
        );
        assert!(
            decode(&frame(64, jpeg))
                .unwrap_err()
                .contains("the device said 64x16")
        );
        assert!(
            decode(&frame(32, vec![1, 2, 3]))
                .unwrap_err()
                .starts_with("MJPEG")
        );
    }
}
