//! The detection scan's occupancy map as a picture of the floor: one square per grid
//! cell, black where scored as empty, through red and yellow to white at full occupancy
//! (the colour bar marks the registration threshold); dark blue outside the tracking
//! area, grey where fewer than two cameras judge the cell, dark green near a tracked
//! target. The tracking area is outlined, detections are cyan squares, and the axes are
//! world metres (x to the right, y up).

use std::ops::Range;
use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::plot::{FONT, PlotError, render};
use crate::detect::{
    Detection, DetectionGrid, OCCUPANCY_NEAR_TARGET, OCCUPANCY_OUTSIDE, OccupancyMap,
};
use crate::rig::TrackingArea;

const OUTSIDE: RGBColor = RGBColor(10, 10, 40);
const TOO_FEW_CAMERAS: RGBColor = RGBColor(60, 60, 60);
const NEAR_TARGET: RGBColor = RGBColor(20, 70, 30);
const DETECTION: RGBColor = RGBColor(0, 255, 255);

/// Black to red to yellow below the threshold, yellow to white above it.
fn heat(value: f64, threshold: f64) -> RGBColor {
    let v = value.clamp(0.0, 1.0);
    if v < threshold {
        let t = v / threshold.max(1e-9);
        let r = (t * 2.0).min(1.0) * 200.0;
        let g = ((t * 2.0 - 1.0).max(0.0)) * 160.0;
        RGBColor(r as u8, g as u8, 0)
    } else {
        let t = (v - threshold) / (1.0 - threshold).max(1e-9);
        RGBColor(255, (200.0 + 55.0 * t) as u8, (t * 255.0) as u8)
    }
}

fn colour_of(value: f32, threshold: f64) -> RGBColor {
    if value == OCCUPANCY_OUTSIDE {
        OUTSIDE
    } else if value == OCCUPANCY_NEAR_TARGET {
        NEAR_TARGET
    } else if value < 0.0 {
        TOO_FEW_CAMERAS
    } else {
        heat(value as f64, threshold)
    }
}

/// Writes the occupancy map of frame set `frame` to `path` as PNG.
pub fn write_occupancy_png(
    path: &Path,
    grid: &DetectionGrid,
    map: &OccupancyMap,
    detections: &[Detection],
    min_occupancy: f64,
    area: &TrackingArea,
    frame: u64,
) -> Result<(), PlotError> {
    let (x0, y0) = (grid.origin_m.x, grid.origin_m.y);
    let (x1, y1) = (
        x0 + map.cols as f64 * grid.cell_m,
        y0 + map.rows as f64 * grid.cell_m,
    );
    // Square metres on the page: the plot's size follows the grid's aspect.
    let aspect = ((y1 - y0) / (x1 - x0).max(1e-9)).clamp(0.25, 4.0);
    let plot_w = 640u32;
    let plot_h = ((plot_w as f64 - 80.0) * aspect + 110.0).round() as u32;
    render(path, (plot_w + 130, plot_h), |root| {
        let (main, side) = root.split_horizontally(plot_w);
        let floor = Floor {
            grid,
            map,
            detections,
            min_occupancy,
            area,
        };
        draw_floor(&main, &floor, (x0..x1, y0..y1), frame)?;
        let (bar, codes) = side.split_vertically(plot_h as i32 * 3 / 5);
        draw_colour_bar(&bar, min_occupancy)?;
        draw_codes(&codes, min_occupancy)
    })
}

/// What the floor chart shows.
struct Floor<'a> {
    grid: &'a DetectionGrid,
    map: &'a OccupancyMap,
    detections: &'a [Detection],
    min_occupancy: f64,
    area: &'a TrackingArea,
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

fn err(e: &dyn std::fmt::Display) -> String {
    e.to_string()
}

/// The floor chart over x and y in metres: the cells, the area's outline, the detections.
fn draw_floor(
    main: &Area<'_>,
    floor: &Floor<'_>,
    (x_m, y_m): (Range<f64>, Range<f64>),
    frame: u64,
) -> Result<(), String> {
    let (x0, y0) = (x_m.start, y_m.start);
    let mut chart = ChartBuilder::on(main)
        .caption(
            format!("frame set {frame}: occupancy of foreground no target explains"),
            (FONT, 16),
        )
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(44)
        .build_cartesian_2d(x_m, y_m)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .label_style((FONT, 13))
        .draw()
        .map_err(|e| err(&e))?;
    let (map, cell) = (floor.map, floor.grid.cell_m);
    chart
        .draw_series(map.values.iter().enumerate().map(|(i, &v)| {
            let (col, row) = ((i % map.cols) as f64, (i / map.cols) as f64);
            let (cx, cy) = (x0 + col * cell, y0 + row * cell);
            Rectangle::new(
                [(cx, cy), (cx + cell, cy + cell)],
                colour_of(v, floor.min_occupancy).filled(),
            )
        }))
        .map_err(|e| err(&e))?;
    let mut outline: Vec<(f64, f64)> = floor.area.vertices_m().iter().map(|v| (v.x, v.y)).collect();
    if let Some(&first) = outline.first() {
        outline.push(first);
    }
    chart
        .draw_series(std::iter::once(PathElement::new(
            outline,
            RGBColor(120, 170, 255).stroke_width(2),
        )))
        .map_err(|e| err(&e))?;
    chart
        .draw_series(floor.detections.iter().map(|d| {
            let (x, y) = (d.position_m.x, d.position_m.y);
            Rectangle::new(
                [(x - cell, y - cell), (x + cell, y + cell)],
                DETECTION.stroke_width(2),
            )
        }))
        .map_err(|e| err(&e))?;
    Ok(())
}

/// The colour bar from 0 to 1, with the threshold marked.
fn draw_colour_bar(bar: &Area<'_>, min_occupancy: f64) -> Result<(), String> {
    let mut scale = ChartBuilder::on(bar)
        .margin_top(40)
        .margin_right(70)
        .margin_left(6)
        .y_label_area_size(0)
        .right_y_label_area_size(40)
        .build_cartesian_2d(0.0..1.0, 0.0..1.0)
        .map_err(|e| err(&e))?;
    scale
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(6)
        .label_style((FONT, 12))
        .draw()
        .map_err(|e| err(&e))?;
    const STEPS: usize = 100;
    scale
        .draw_series((0..STEPS).map(|k| {
            let (a, b) = (k as f64 / STEPS as f64, (k + 1) as f64 / STEPS as f64);
            Rectangle::new(
                [(0.0, a), (1.0, b)],
                heat((a + b) / 2.0, min_occupancy).filled(),
            )
        }))
        .map_err(|e| err(&e))?;
    scale
        .draw_series(std::iter::once(PathElement::new(
            vec![(0.0, min_occupancy), (1.0, min_occupancy)],
            DETECTION.stroke_width(2),
        )))
        .map_err(|e| err(&e))?;
    let text = (FONT, 12).into_font();
    bar.draw(&Text::new("occupancy", (4, 18), text))
        .map_err(|e| err(&e))?;
    Ok(())
}

/// The legend of the colour codes, below the colour bar.
fn draw_codes(codes: &Area<'_>, min_occupancy: f64) -> Result<(), String> {
    let text = (FONT, 12).into_font();
    let rows = [
        (format!("threshold {min_occupancy:.2}"), DETECTION),
        ("detection".to_owned(), DETECTION),
        ("near a target".to_owned(), NEAR_TARGET),
        ("< 2 cameras".to_owned(), TOO_FEW_CAMERAS),
        ("outside".to_owned(), OUTSIDE),
    ];
    for (k, (label, colour)) in rows.iter().enumerate() {
        let y = 8 + k as i32 * 20;
        codes
            .draw(&Rectangle::new([(4, y), (16, y + 12)], colour.filled()))
            .map_err(|e| err(&e))?;
        codes
            .draw(&Text::new(label.as_str(), (22, y), text.clone()))
            .map_err(|e| err(&e))?;
    }
    Ok(())
}
