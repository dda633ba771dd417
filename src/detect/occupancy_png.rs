//! The occupancy map as a heat map PNG over the floor: x to the right, y up, one square
//! per grid cell; black where scored as empty, through red and yellow to white at full
//! occupancy; dark blue outside the area, grey where fewer than two cameras saw the cell,
//! dark green near an existing target. Detections are marked with a cyan square.

use std::path::Path;

use image::{Rgb, RgbImage};

use super::{Detection, DetectionGrid, OCCUPANCY_NEAR_TARGET, OCCUPANCY_OUTSIDE, OccupancyMap};

/// Pixels per grid cell in the PNG.
pub const CELL_PX: u32 = 6;

pub fn write_occupancy_png(
    path: &Path,
    grid: &DetectionGrid,
    map: &OccupancyMap,
    detections: &[Detection],
    min_occupancy: f64,
) -> image::ImageResult<()> {
    let (w, h) = (map.cols as u32 * CELL_PX, map.rows as u32 * CELL_PX);
    let mut image = RgbImage::new(w.max(1), h.max(1));
    for (i, &value) in map.values.iter().enumerate() {
        let (col, row) = ((i % map.cols) as u32, (i / map.cols) as u32);
        let colour = if value == OCCUPANCY_OUTSIDE {
            Rgb([10, 10, 40])
        } else if value == OCCUPANCY_NEAR_TARGET {
            Rgb([20, 70, 30])
        } else if value < 0.0 {
            Rgb([60, 60, 60])
        } else {
            heat(value as f64, min_occupancy)
        };
        let y0 = (map.rows as u32 - 1 - row) * CELL_PX;
        for dy in 0..CELL_PX {
            for dx in 0..CELL_PX {
                image.put_pixel(col * CELL_PX + dx, y0 + dy, colour);
            }
        }
    }
    for d in detections {
        let c = ((d.position_m - grid.origin_m) / grid.cell_m).floor();
        if c.x < 0.0 || c.y < 0.0 || c.x >= map.cols as f64 || c.y >= map.rows as f64 {
            continue;
        }
        let (x, y) = (
            c.x as u32 * CELL_PX,
            (map.rows as u32 - 1 - c.y as u32) * CELL_PX,
        );
        for k in 0..CELL_PX * 2 {
            for (px, py) in [(k, 0), (k, CELL_PX * 2 - 1), (0, k), (CELL_PX * 2 - 1, k)] {
                let (u, v) = (
                    (x + px).saturating_sub(CELL_PX / 2),
                    (y + py).saturating_sub(CELL_PX / 2),
                );
                if u < w && v < h {
                    image.put_pixel(u, v, Rgb([0, 255, 255]));
                }
            }
        }
    }
    image.save(path)
}

/// Black to red to yellow below the threshold, yellow to white above it.
fn heat(value: f64, threshold: f64) -> Rgb<u8> {
    let v = value.clamp(0.0, 1.0);
    if v < threshold {
        let t = v / threshold;
        let r = (t * 2.0).min(1.0) * 200.0;
        let g = ((t * 2.0 - 1.0).max(0.0)) * 160.0;
        Rgb([r as u8, g as u8, 0])
    } else {
        let t = (v - threshold) / (1.0 - threshold).max(1e-9);
        Rgb([255, (200.0 + 55.0 * t) as u8, (t * 255.0) as u8])
    }
}
