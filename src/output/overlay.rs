//! Overlay frames: every camera's view tiled into one image, foreground tinted, each
//! target's projected box drawn in its own colour with its ID; a box drawn dashed with
//! `?` after the ID where the target is occluded in that view, a tile marked `NO FRAME`
//! where the camera was dropped from the frame set.

use image::{Rgb, RgbImage};

use super::font::draw_text;
use crate::geometry::BoxRegion;
use crate::segment::{LABEL_SHADOW, is_foreground};
use crate::source::FrameSet;
use crate::track::Tracker;

/// Tiles are shrunk by an integer factor until they are at most this wide.
pub const MAX_TILE_WIDTH_PX: u32 = 800;

fn colour_of(id: u64) -> Rgb<u8> {
    const PALETTE: [[u8; 3]; 8] = [
        [255, 80, 80],
        [80, 200, 255],
        [255, 220, 40],
        [120, 255, 120],
        [255, 120, 255],
        [255, 160, 60],
        [160, 140, 255],
        [40, 255, 220],
    ];
    Rgb(PALETTE[(id as usize) % PALETTE.len()])
}

/// The overlay of `set` after `tracker` has stepped on it.
pub fn render_overlay(set: &FrameSet, tracker: &Tracker) -> RgbImage {
    let cameras = tracker.rig().cameras();
    let n = cameras.len().max(1);
    let cols = (n as f64).sqrt().ceil() as u32;
    let rows = (n as u32).div_ceil(cols);
    let max_w = cameras.iter().map(|c| c.width_px()).max().unwrap_or(1);
    let max_h = cameras.iter().map(|c| c.height_px()).max().unwrap_or(1);
    let shrink = max_w.div_ceil(MAX_TILE_WIDTH_PX).max(1);
    let (tile_w, tile_h) = (max_w.div_ceil(shrink), max_h.div_ceil(shrink));
    let mut out = RgbImage::from_pixel(cols * tile_w, rows * tile_h, Rgb([20, 20, 20]));
    let text_scale = 2;
    for (c, camera) in cameras.iter().enumerate() {
        let (ox, oy) = ((c as u32 % cols) * tile_w, (c as u32 / cols) * tile_h);
        let seg = tracker.segmentations().get(c).and_then(|s| s.as_ref());
        match (set.images.get(c).and_then(|i| i.as_ref()), seg) {
            (Some(image), Some(seg)) => {
                for y in 0..image.height() / shrink {
                    for x in 0..image.width() / shrink {
                        let (sx, sy) = (x * shrink, y * shrink);
                        let mut p = *image.get_pixel(sx, sy);
                        let label = seg.labels[(sy * seg.width_px + sx) as usize];
                        if is_foreground(label) {
                            p = Rgb([p[0] / 2, p[1] / 2 + 100, p[2] / 2]);
                        } else if label == LABEL_SHADOW {
                            p = Rgb([p[0] / 2, p[1] / 2, p[2] / 2 + 90]);
                        }
                        out.put_pixel(ox + x, oy + y, p);
                    }
                }
            }
            _ => draw_text(
                &mut out,
                (ox + tile_w / 3) as i64,
                (oy + tile_h / 2) as i64,
                "NO FRAME",
                4,
                Rgb([255, 80, 80]),
            ),
        }
        draw_text(
            &mut out,
            ox as i64 + 6,
            oy as i64 + 6,
            camera.name(),
            text_scale,
            Rgb([255, 255, 255]),
        );
        for target in tracker.reported_targets() {
            let BoxRegion::InImage { clipped, .. } =
                target.shape.project(camera, target.position_m)
            else {
                continue;
            };
            let visible = target.visible.get(c).copied().unwrap_or(false);
            let colour = colour_of(target.id);
            let s = shrink as f64;
            let (x0, y0) = (
                (clipped.u0 / s) as i64 + ox as i64,
                (clipped.v0 / s) as i64 + oy as i64,
            );
            let (x1, y1) = (
                (clipped.u1 / s) as i64 + ox as i64,
                (clipped.v1 / s) as i64 + oy as i64,
            );
            let bounds = (
                ox as i64,
                oy as i64,
                (ox + tile_w) as i64,
                (oy + tile_h) as i64,
            );
            draw_rect(&mut out, [x0, y0, x1, y1], bounds, colour, !visible);
            let label = if visible {
                format!("{}", target.id)
            } else {
                format!("{}?", target.id)
            };
            draw_text(
                &mut out,
                x0,
                (y0 - 14).max(oy as i64 + 2),
                &label,
                text_scale,
                colour,
            );
        }
    }
    out
}

fn draw_rect(
    out: &mut RgbImage,
    r: [i64; 4],
    bounds: (i64, i64, i64, i64),
    colour: Rgb<u8>,
    dashed: bool,
) {
    let mut put = |x: i64, y: i64| {
        if x >= bounds.0 && y >= bounds.1 && x < bounds.2 && y < bounds.3 {
            out.put_pixel(x as u32, y as u32, colour);
        }
    };
    let on = |k: i64| !dashed || (k / 6) % 2 == 0;
    for t in 0..2 {
        for x in r[0]..=r[2] {
            if on(x) {
                put(x, r[1] + t);
                put(x, r[3] - t);
            }
        }
        for y in r[1]..=r[3] {
            if on(y) {
                put(r[0] + t, y);
                put(r[2] - t, y);
            }
        }
    }
}
