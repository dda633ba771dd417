//! The GUI's image endpoints: a camera's frame (JPEG) and its foreground mask (PNG) of one
//! of the last few frame sets, or of the latest.

use std::sync::Arc;

use super::*;
use crate::sync::lock;

/// The value of `key=<u64>` in a query string, if present and a number.
pub(super) fn query_u64(query: &str, key: &str) -> Option<u64> {
    query
        .split('&')
        .find_map(|kv| kv.strip_prefix(key)?.strip_prefix('='))
        .and_then(|v| v.parse().ok())
}

/// The camera index of `/api/<kind>/<index>.<ext>`; `Err` is the 404.
pub(super) fn camera_index(
    shared: &Shared,
    path: &str,
    kind: &str,
    ext: &str,
) -> Result<usize, Reply> {
    let prefix = format!("/api/{kind}/");
    let Some(index) = path
        .strip_prefix(&prefix)
        .and_then(|name| name.strip_suffix(ext))
        .and_then(|i| i.parse::<usize>().ok())
    else {
        return Err(error(404, format!("{path}: expected {prefix}<index>{ext}")));
    };
    if index >= shared.cameras {
        return Err(error(
            404,
            format!("{path}: no camera {index} (the rig has {})", shared.cameras),
        ));
    }
    Ok(index)
}

/// What `pick` takes of frame set `frame` (default: the latest), if it is still kept.
fn kept<R>(shared: &Shared, frame: Option<u64>, pick: impl FnOnce(&Images) -> R) -> Option<R> {
    let kept = lock(&shared.images);
    let set = match frame {
        Some(f) => kept.iter().find(|s| s.frame == f),
        None => kept.back(),
    };
    set.map(pick)
}

/// Camera `index`'s foreground mask of frame set `frame` (default: the latest), as a PNG.
pub(super) fn mask(shared: &Shared, path: &str, frame: Option<u64>) -> Reply {
    let index = match camera_index(shared, path, "mask", ".png") {
        Ok(i) => i,
        Err(reply) => return reply,
    };
    let found = kept(shared, frame, |s| {
        (
            s.masks.get(index).cloned().flatten(),
            s.mask_pngs.get(index).cloned().flatten(),
            s.frame,
        )
    });
    let (mask, frame) = match found {
        Some((_, Some(png), frame)) => return mask_reply(png.to_vec(), frame),
        Some((Some(mask), None, frame)) => (mask, frame),
        Some((None, None, frame)) => {
            return error(
                503,
                format!(
                    "camera {index}: no foreground mask in frame set {frame} (camera lost, or segmented on the GPU)"
                ),
            );
        }
        None => {
            return match frame {
                Some(f) => error(410, format!("{path}: frame set {f} is no longer kept")),
                None => error(503, format!("camera {index}: no frame set yet")),
            };
        }
    };
    let rgba = mask_rgba(&mask);
    let Some(image) = image::RgbaImage::from_raw(mask.width_px, mask.height_px, rgba) else {
        return error(500, format!("{path}: the mask does not match its size"));
    };
    let mut data = Vec::new();
    let encoder = image::codecs::png::PngEncoder::new_with_quality(
        &mut data,
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::NoFilter,
    );
    if let Err(e) = image.write_with_encoder(encoder) {
        return error(500, format!("{path}: cannot encode: {e}"));
    }
    let mut kept = lock(&shared.images);
    if let Some(entry) = kept
        .iter_mut()
        .find(|s| s.frame == frame)
        .and_then(|s| s.mask_pngs.get_mut(index))
    {
        *entry = Some(Arc::new(data.clone()));
    }
    mask_reply(data, frame)
}

fn mask_reply(png: Vec<u8>, frame: u64) -> Reply {
    let mut reply = body(200, "image/png", png);
    reply.headers.push(("X-Cuetrack-Frame", frame.to_string()));
    reply
}

/// The mask layer of one camera, RGBA: foreground and shadow, the upkeep's waiting and
/// just absorbed pixels over them, and the outlines of the tiles where light is followed.
fn mask_rgba(mask: &ForegroundMask) -> Vec<u8> {
    use crate::segment::upkeep::{MARK_ABSORBED, MARK_WAITING};
    let mut rgba: Vec<u8> = mask
        .labels
        .iter()
        .enumerate()
        .flat_map(|(p, &l)| match mask.upkeep.get(p).copied() {
            Some(MARK_ABSORBED) => MASK_ABSORBED_RGBA,
            Some(MARK_WAITING) if crate::segment::is_foreground(l) => MASK_WAITING_RGBA,
            _ if crate::segment::is_foreground(l) => MASK_FOREGROUND_RGBA,
            _ if l == crate::segment::LABEL_SHADOW => MASK_SHADOW_RGBA,
            _ => [0; 4],
        })
        .collect();
    let (w, h) = (mask.width_px, mask.height_px);
    let mut paint = |u: u32, v: u32| {
        if u < w && v < h {
            let p = (v as usize * w as usize + u as usize) * 4;
            rgba[p..p + 4].copy_from_slice(&MASK_LOCAL_LIGHT_RGBA);
        }
    };
    for &[u0, v0, u1, v1] in &mask.local_light_tiles {
        for u in u0..u1 {
            paint(u, v0);
            paint(u, v1.saturating_sub(1));
        }
        for v in v0..v1 {
            paint(u0, v);
            paint(u1.saturating_sub(1), v);
        }
    }
    rgba
}

/// Camera `index`'s image of frame set `frame` (default: the latest).
pub(super) fn camera(shared: &Shared, path: &str, frame: Option<u64>) -> Reply {
    let index = match camera_index(shared, path, "camera", ".jpg") {
        Ok(i) => i,
        Err(reply) => return reply,
    };
    let found = kept(shared, frame, |s| {
        (
            s.images.get(index).cloned().flatten(),
            s.jpegs.get(index).cloned().flatten(),
            s.frame,
        )
    });
    let Some((image, cached, frame)) = found else {
        return match frame {
            Some(f) => error(410, format!("{path}: frame set {f} is no longer kept")),
            None => error(503, format!("camera {index}: no frame set yet")),
        };
    };
    let jpeg = match (cached, image) {
        (Some(jpeg), _) => jpeg,
        (None, Some(image)) => {
            let mut data = Vec::new();
            let encoder =
                image::codecs::jpeg::JpegEncoder::new_with_quality(&mut data, JPEG_QUALITY);
            if let Err(e) = image.write_with_encoder(encoder) {
                return error(500, format!("{path}: cannot encode: {e}"));
            }
            let data = Arc::new(data);
            let mut kept = lock(&shared.images);
            if let Some(entry) = kept
                .iter_mut()
                .find(|s| s.frame == frame)
                .and_then(|s| s.jpegs.get_mut(index))
            {
                *entry = Some(data.clone());
            }
            data
        }
        (None, None) => {
            return error(
                503,
                format!("camera {index}: no frame in frame set {frame} (camera lost)"),
            );
        }
    };
    let mut reply = body(200, "image/jpeg", jpeg.as_ref().clone());
    reply.headers.push(("X-Cuetrack-Frame", frame.to_string()));
    reply
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mask_is_encoded_once_per_frame_set_whoever_asks() {
        let routes = Routes::new("t", 1).unwrap();
        let shared = &routes.shared;
        let labels = vec![crate::segment::LABEL_BACKGROUND; 8];
        lock(&shared.images).push_back(Images {
            frame: 7,
            images: vec![None],
            jpegs: vec![None],
            masks: vec![Some(Arc::new(ForegroundMask {
                width_px: 4,
                height_px: 2,
                labels,
                upkeep: Vec::new(),
                local_light_tiles: Vec::new(),
            }))],
            mask_pngs: vec![None],
        });
        let first = mask(shared, "/api/mask/0.png", None);
        assert_eq!(first.status, 200);
        // With the mask itself gone, only its encoding kept from the first request can
        // answer the next ones.
        lock(&shared.images)[0].masks[0] = None;
        for _ in 0..3 {
            let again = mask(shared, "/api/mask/0.png", Some(7));
            assert_eq!(again.status, 200);
            assert_eq!(again.body, first.body);
        }
    }
}
