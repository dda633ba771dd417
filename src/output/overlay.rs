//! Overlay frames: every camera's view tiled into one image, foreground tinted, each
//! target's projected box drawn in its own colour with its ID; a box drawn dashed with
//! `?` after the ID where the target is occluded in that view, a tile marked `NO FRAME`
//! where the camera was dropped from the frame set. A header strip gives the frame set,
//! its capture time and a legend. [`render_overlay_with_truth`] also draws the ground
//! truth: a cross at each person's feet, labelled `gt ID`, grey where the row is ignored.
//!
//! Pixels and boxes are drawn straight into the image; text goes through `plotters` with
//! the embedded DejaVu Sans (see [`super::plot`]).

use image::{Rgb, RgbImage};
use plotters::prelude::*;

use crate::geometry::{BoxRegion, Camera};
use crate::segment::{LABEL_SHADOW, Segmentation, is_foreground};
use crate::source::FrameSet;
use crate::track::Tracker;

/// Tiles are shrunk until they are at most this wide.
pub const MAX_TILE_WIDTH_PX: u32 = 800;

/// Height of the header strip at scale 1, for one line.
const HEADER_PX: f64 = 30.0;
/// Lines of a wrapped header, apart by this many text sizes...
const LINE_SPACING: f64 = 1.35;
/// ...and its entries by this.
const HEADER_GAP: &str = "   ";

const FOREGROUND_TINT: fn(Rgb<u8>) -> Rgb<u8> = |p| Rgb([p[0] / 2, p[1] / 2 + 100, p[2] / 2]);
const SHADOW_TINT: fn(Rgb<u8>) -> Rgb<u8> = |p| Rgb([p[0] / 2, p[1] / 2, p[2] / 2 + 90]);
/// Foreground outside every box, counting towards absorption into the background...
const WAITING_TINT: fn(Rgb<u8>) -> Rgb<u8> = |p| Rgb([p[0] / 2 + 120, p[1] / 2 + 60, p[2] / 3]);
/// ...and what was absorbed in the last second.
const ABSORBED_TINT: fn(Rgb<u8>) -> Rgb<u8> = |p| Rgb([p[0] / 2 + 120, p[1] / 3, p[2] / 2 + 120]);
/// The outline of a tile where the light is followed locally.
const LOCAL_LIGHT: Rgb<u8> = Rgb([255, 230, 0]);
/// Pixels absorbed this long ago or less are shown as absorbed.
const ABSORBED_SHOWN_S: f32 = 1.0;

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

/// A piece of text to draw once the pixels are done.
struct Label {
    at: (i32, i32),
    text: String,
    size_px: f64,
    colour: Rgb<u8>,
}

/// The overlay of `set` after `tracker` has stepped on it, each camera's view at `scale`
/// times its size (at most `MAX_TILE_WIDTH_PX` wide; scale in (0, 1]).
pub fn render_overlay(set: &FrameSet, tracker: &Tracker, scale: f64) -> RgbImage {
    render_overlay_with_truth(set, tracker, scale, &[])
}

/// A ground-truth person to draw: the row, and whether it is ignored (MOT flag 0).
pub type TruthMark = (crate::eval::TrackPoint, bool);

/// [`render_overlay`] with the ground truth of the frame set drawn on top.
pub fn render_overlay_with_truth(
    set: &FrameSet,
    tracker: &Tracker,
    scale: f64,
    truth: &[TruthMark],
) -> RgbImage {
    let cameras = tracker.rig().cameras();
    let mut grid = Grid::new(cameras, scale);
    let header = header_lines(set, tracker, truth, &grid);
    // One line's strip, taller by a line for each further line.
    let first_line_px = grid.header_px;
    grid.header_px +=
        (header.len().saturating_sub(1) as f64 * grid.text_px * LINE_SPACING).round() as u32;
    let mut out = RgbImage::from_pixel(
        grid.cols * grid.tile_w_px,
        grid.rows * grid.tile_h_px + grid.header_px,
        Rgb([20, 20, 20]),
    );
    let mut labels: Vec<Label> = header
        .into_iter()
        .enumerate()
        .map(|(k, text)| Label {
            at: (
                8,
                (first_line_px as f64 * 0.2 + k as f64 * grid.text_px * LINE_SPACING) as i32,
            ),
            text,
            size_px: grid.text_px,
            colour: Rgb([255, 255, 255]),
        })
        .collect();
    for (c, camera) in cameras.iter().enumerate() {
        let tile = grid.tile(c);
        let seg = tracker.segmentations().get(c).and_then(|s| s.as_ref());
        match (set.images.get(c).and_then(|i| i.as_ref()), seg) {
            (Some(image), Some(seg)) => {
                let marks = tracker.upkeep_marks(c, ABSORBED_SHOWN_S);
                draw_view(&mut out, &grid, tile, image, seg, &marks);
                let light = tracker.lights().get(c).copied().unwrap_or_default();
                if let Some(local) = tracker.local_lights().get(c).and_then(Option::as_ref) {
                    let size = (image.width(), image.height());
                    for span in local.followed_spans(&light, size) {
                        draw_tile_outline(&mut out, &grid, tile, span);
                    }
                }
            }
            _ => labels.push(Label {
                at: (
                    (tile.0 + grid.tile_w_px / 3) as i32,
                    (tile.1 + grid.tile_h_px / 2) as i32,
                ),
                text: "NO FRAME".into(),
                size_px: grid.text_px * 2.0,
                colour: Rgb([255, 80, 80]),
            }),
        }
        labels.push(Label {
            at: (tile.0 as i32 + 6, tile.1 as i32 + 4),
            text: camera.name().to_owned(),
            size_px: grid.text_px,
            colour: Rgb([255, 255, 255]),
        });
        draw_targets(&mut out, &mut labels, &grid, tile, tracker, c);
        draw_truth(&mut out, &mut labels, &grid, tile, camera, truth);
    }
    draw_labels(out, &labels)
}

/// How the overlay is laid out: tiles in a near-square grid below the header strip.
struct Grid {
    cols: u32,
    rows: u32,
    /// Image pixels per camera pixel.
    scale: f64,
    tile_w_px: u32,
    tile_h_px: u32,
    header_px: u32,
    /// Text size, following the tiles within readable bounds.
    text_px: f64,
}

impl Grid {
    /// The layout for `cameras` at `scale` (clamped to (0, 1] and to tiles at most
    /// [`MAX_TILE_WIDTH_PX`] wide).
    fn new(cameras: &[Camera], scale: f64) -> Grid {
        let n = cameras.len().max(1);
        let cols = (n as f64).sqrt().ceil() as u32;
        let rows = (n as u32).div_ceil(cols);
        let max_w = cameras.iter().map(|c| c.width_px()).max().unwrap_or(1);
        let max_h = cameras.iter().map(|c| c.height_px()).max().unwrap_or(1);
        let scale = scale
            .clamp(0.01, 1.0)
            .min(MAX_TILE_WIDTH_PX as f64 / max_w as f64);
        let (tile_w_px, tile_h_px) = (
            ((max_w as f64 * scale).round() as u32).max(1),
            ((max_h as f64 * scale).round() as u32).max(1),
        );
        let text_px = (tile_w_px as f64 / 40.0).clamp(10.0, 18.0);
        let header_px = (HEADER_PX * text_px / 16.0).round() as u32;
        Grid {
            cols,
            rows,
            scale,
            tile_w_px,
            tile_h_px,
            header_px,
            text_px,
        }
    }

    /// The top-left corner of camera `c`'s tile, pixels.
    fn tile(&self, c: usize) -> (u32, u32) {
        (
            (c as u32 % self.cols) * self.tile_w_px,
            (c as u32 / self.cols) * self.tile_h_px + self.header_px,
        )
    }

    /// Whether `(x, y)` lies in the tile at `(ox, oy)`.
    fn in_tile(&self, (ox, oy): (u32, u32), (x, y): (i64, i64)) -> bool {
        x >= ox as i64
            && y >= oy as i64
            && x < (ox + self.tile_w_px) as i64
            && y < (oy + self.tile_h_px) as i64
    }
}

/// The header's lines: frame set, time, number of targets and the legend, wrapped
/// between its entries to the overlay's width (one camera's view is narrower than the
/// legend).
fn header_lines(
    set: &FrameSet,
    tracker: &Tracker,
    truth: &[TruthMark],
    grid: &Grid,
) -> Vec<String> {
    let mut entries = vec![
        format!("frame set {}", set.index),
        format!("t = {:.2} s", set.timestamp_s),
        format!("{} targets", tracker.reported_targets().count()),
        "green: foreground".to_owned(),
        "blue: shadow".to_owned(),
        "orange: waiting to become background".to_owned(),
        "magenta: just absorbed".to_owned(),
        "yellow: light followed locally".to_owned(),
        "dashed box, id?: occluded in that view".to_owned(),
    ];
    if !truth.is_empty() {
        entries.push("white cross: ground truth (grey: ignored)".to_owned());
    }
    super::plot::register_font();
    let font = (super::plot::FONT, grid.text_px).into_font();
    let room = (grid.cols * grid.tile_w_px).saturating_sub(16) as i64;
    // A text's width in pixels; where the font cannot say, a generous estimate.
    let width = |text: &str| -> i64 {
        font.box_size(text).map_or(
            (text.chars().count() as f64 * grid.text_px * 0.62) as i64,
            |(w, _)| w as i64,
        )
    };
    let mut lines: Vec<String> = Vec::new();
    for entry in entries {
        match lines.last_mut() {
            Some(line) if width(&format!("{line}{HEADER_GAP}{entry}")) <= room => {
                line.push_str(HEADER_GAP);
                line.push_str(&entry);
            }
            _ => lines.push(entry),
        }
    }
    lines
}

/// One camera's image, scaled into its tile at `(ox, oy)`, foreground and shadow tinted,
/// and the background upkeep's `marks` over them (empty: none).
fn draw_view(
    out: &mut RgbImage,
    grid: &Grid,
    (ox, oy): (u32, u32),
    image: &RgbImage,
    seg: &Segmentation,
    marks: &[u8],
) {
    use crate::segment::upkeep::{MARK_ABSORBED, MARK_WAITING};
    let scale = grid.scale;
    let (w, h) = (
        (image.width() as f64 * scale) as u32,
        (image.height() as f64 * scale) as u32,
    );
    for y in 0..h.min(grid.tile_h_px) {
        for x in 0..w.min(grid.tile_w_px) {
            let sx = ((x as f64 / scale) as u32).min(image.width() - 1);
            let sy = ((y as f64 / scale) as u32).min(image.height() - 1);
            let mut p = *image.get_pixel(sx, sy);
            let at = (sy * seg.width_px + sx) as usize;
            let label = seg.labels[at];
            let mark = marks.get(at).copied();
            if mark == Some(MARK_ABSORBED) {
                p = ABSORBED_TINT(p);
            } else if mark == Some(MARK_WAITING) && is_foreground(label) {
                p = WAITING_TINT(p);
            } else if is_foreground(label) {
                p = FOREGROUND_TINT(p);
            } else if label == LABEL_SHADOW {
                p = SHADOW_TINT(p);
            }
            out.put_pixel(ox + x, oy + y, p);
        }
    }
}

/// The outline of the image span `[u0, v0, u1, v1]` in the tile at `(ox, oy)`.
fn draw_tile_outline(out: &mut RgbImage, grid: &Grid, (ox, oy): (u32, u32), span: [u32; 4]) {
    let at = |v: u32| (v as f64 * grid.scale) as u32;
    let (x0, y0, x1, y1) = (at(span[0]), at(span[1]), at(span[2]), at(span[3]));
    let (x1, y1) = (
        x1.saturating_sub(1).min(grid.tile_w_px - 1),
        y1.saturating_sub(1).min(grid.tile_h_px - 1),
    );
    for x in x0..=x1 {
        for y in [y0, y1] {
            if x < grid.tile_w_px && y < grid.tile_h_px {
                out.put_pixel(ox + x, oy + y, LOCAL_LIGHT);
            }
        }
    }
    for y in y0..=y1 {
        for x in [x0, x1] {
            if x < grid.tile_w_px && y < grid.tile_h_px {
                out.put_pixel(ox + x, oy + y, LOCAL_LIGHT);
            }
        }
    }
}

/// Each reported target's box in camera `c`'s tile, dashed where it is occluded there,
/// with its ID above.
fn draw_targets(
    out: &mut RgbImage,
    labels: &mut Vec<Label>,
    grid: &Grid,
    (ox, oy): (u32, u32),
    tracker: &Tracker,
    c: usize,
) {
    let camera = &tracker.rig().cameras()[c];
    let (scale, text_px) = (grid.scale, grid.text_px);
    for target in tracker.reported_targets() {
        let BoxRegion::InImage { clipped, .. } = target.shape.project(camera, target.position_m)
        else {
            continue;
        };
        let visible = target.visible.get(c).copied().unwrap_or(false);
        let colour = colour_of(target.id);
        let (x0, y0) = (
            (clipped.u0 * scale) as i64 + ox as i64,
            (clipped.v0 * scale) as i64 + oy as i64,
        );
        let (x1, y1) = (
            (clipped.u1 * scale) as i64 + ox as i64,
            (clipped.v1 * scale) as i64 + oy as i64,
        );
        let bounds = (
            ox as i64,
            oy as i64,
            (ox + grid.tile_w_px) as i64,
            (oy + grid.tile_h_px) as i64,
        );
        draw_rect(out, [x0, y0, x1, y1], bounds, colour, !visible);
        labels.push(Label {
            at: (
                x0 as i32,
                (y0 - text_px as i64 - 2).max(oy as i64 + 2) as i32,
            ),
            text: if visible {
                format!("{}", target.id)
            } else {
                format!("{}?", target.id)
            },
            size_px: text_px,
            colour,
        });
    }
}

/// A cross at the feet of each ground-truth person `camera` sees, labelled `gt ID`, grey
/// where the row is ignored.
fn draw_truth(
    out: &mut RgbImage,
    labels: &mut Vec<Label>,
    grid: &Grid,
    tile: (u32, u32),
    camera: &Camera,
    truth: &[TruthMark],
) {
    let (ox, oy) = tile;
    for (point, ignored) in truth {
        let Some(feet) = camera.project(point.position_m) else {
            continue;
        };
        if !camera.contains_pixel(feet) {
            continue;
        }
        let colour = if *ignored {
            Rgb([150, 150, 150])
        } else {
            Rgb([255, 255, 255])
        };
        let (x, y) = (
            (feet.x * grid.scale) as i64 + ox as i64,
            (feet.y * grid.scale) as i64 + oy as i64,
        );
        let arm = (grid.text_px * 0.5) as i64;
        for k in -arm..=arm {
            for (px, py) in [(x + k, y + k), (x + k, y - k)] {
                if grid.in_tile(tile, (px, py)) {
                    out.put_pixel(px as u32, py as u32, colour);
                }
            }
        }
        labels.push(Label {
            at: ((x - arm) as i32, (y + arm + 1) as i32),
            text: format!("gt {}", point.id),
            size_px: grid.text_px * 0.8,
            colour,
        });
    }
}

/// Draws `labels` on `image` in the embedded font; the image comes back unchanged where
/// text cannot be drawn.
fn draw_labels(image: RgbImage, labels: &[Label]) -> RgbImage {
    super::plot::register_font();
    let (w, h) = image.dimensions();
    let mut raw = image.into_raw();
    {
        let root = BitMapBackend::with_buffer(&mut raw, (w, h)).into_drawing_area();
        for l in labels {
            let style = (super::plot::FONT, l.size_px).into_font().color(&RGBColor(
                l.colour[0],
                l.colour[1],
                l.colour[2],
            ));
            // A failed label loses only its text.
            let _ = root.draw(&Text::new(l.text.as_str(), l.at, style));
        }
        let _ = root.present();
    }
    RgbImage::from_raw(w, h, raw).unwrap_or_else(|| RgbImage::new(w, h))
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
