//! Plots for people who would rather look than read: trajectories on the floor plan and
//! the metrics over time (`eval --plot`), and cost against a swept quantity
//! (`bench --sweep --plot`).
//!
//! Drawn with `plotters` into an RGB buffer that `image` encodes as PNG; text in DejaVu
//! Sans, embedded, so that plotting needs no system fonts. Floor coordinates are world
//! metres, x to the right and y up, with equal scales on both axes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use crate::eval::{self, Metrics, TrackTable};

#[derive(Debug, thiserror::Error)]
#[error("{path}: cannot draw the plot: {message}")]
pub struct PlotError {
    pub path: PathBuf,
    pub message: String,
}

/// A named line of (x, y) points.
#[derive(Clone, Debug)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

/// The family name the embedded font is registered under.
pub(crate) const FONT: &str = "sans-serif";

/// Registers the embedded font with plotters (once).
pub(crate) fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded font is a valid TrueType file; a failure would only lose the text.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
    });
}

/// Draws with `draw` on a `width` x `height` canvas and writes it to `path` as PNG.
pub(crate) fn render(
    path: &Path,
    (width, height): (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), String>,
) -> Result<(), PlotError> {
    register_font();
    let fail = |message: String| PlotError {
        path: path.to_owned(),
        message,
    };
    let mut buffer = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
        draw(&root).map_err(fail)?;
        root.present().map_err(|e| fail(e.to_string()))?;
    }
    let image = image::RgbImage::from_raw(width, height, buffer)
        .ok_or_else(|| fail("the canvas has the wrong size".into()))?;
    image.save(path).map_err(|e| fail(e.to_string()))
}

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

/// Each id's positions in frame order, split where the id is missing for a frame.
fn polylines(table: &TrackTable) -> BTreeMap<u64, Vec<Vec<(f64, f64)>>> {
    let mut last: BTreeMap<u64, u64> = BTreeMap::new();
    let mut out: BTreeMap<u64, Vec<Vec<(f64, f64)>>> = BTreeMap::new();
    for (&frame, rows) in &table.frames {
        for p in rows {
            let lines = out.entry(p.id).or_default();
            let continues = last.get(&p.id).is_some_and(|&f| f + 1 == frame);
            if !continues || lines.is_empty() {
                lines.push(Vec::new());
            }
            if let Some(line) = lines.last_mut() {
                line.push((p.position_m.x, p.position_m.y));
            }
            last.insert(p.id, frame);
        }
    }
    out
}

/// Square floor extent around every point, with a margin, in metres.
fn floor_extent(tables: &[&TrackTable]) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in tables
        .iter()
        .flat_map(|t| t.frames.values())
        .flatten()
        .map(|p| p.position_m)
    {
        lo = [lo[0].min(p.x), lo[1].min(p.y)];
        hi = [hi[0].max(p.x), hi[1].max(p.y)];
    }
    if !lo[0].is_finite() {
        return (-1.0..1.0, -1.0..1.0);
    }
    let half = ((hi[0] - lo[0]).max(hi[1] - lo[1]) / 2.0).max(0.5) + 0.5;
    let centre = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    (
        centre[0] - half..centre[0] + half,
        centre[1] - half..centre[1] + half,
    )
}

/// The truth's and the tracks' trajectories on the floor plan: truth in grey with its ids,
/// each track in a colour of its own with its id at its start.
pub fn trajectories(
    path: &Path,
    truth: &TrackTable,
    tracks: &TrackTable,
    title: &str,
) -> Result<(), PlotError> {
    let (xs, ys) = floor_extent(&[truth, tracks]);
    render(path, (900, 900), |root| {
        let mut chart = cartesian(root, (title, 22), 16, (40, 50), xs, ys)?;
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .label_style((FONT, 14))
            .draw()
            .map_err(err)?;
        let grey = RGBColor(150, 150, 150).to_rgba();
        // Every line first, then every label over them: no later line hides an id.
        // Truth ids below their start, track ids above theirs: where both start together
        // each stays readable.
        let mut labels: Vec<Label> = Vec::new();
        for (i, (id, lines)) in polylines(truth).into_iter().enumerate() {
            for (k, line) in lines.into_iter().enumerate() {
                let start = line.first().copied();
                let first = (i == 0 && k == 0).then_some("ground truth");
                draw_line(&mut chart, line, grey.stroke_width(5), first)?;
                if let (Some(at), 0) = (start, k) {
                    labels.push((format!("gt {id}"), at, grey, (5, 2)));
                }
            }
        }
        for (i, (id, lines)) in polylines(tracks).into_iter().enumerate() {
            let colour = Palette99::pick(i).to_rgba();
            for (k, line) in lines.into_iter().enumerate() {
                let start = line.first().copied();
                let first = (i == 0 && k == 0).then_some("tracks");
                draw_line(&mut chart, line, colour.stroke_width(2), first)?;
                if let Some(at) = start {
                    labels.push((format!("{id}"), at, colour, (5, -15)));
                }
            }
        }
        let starts = labels
            .iter()
            .map(|(_, at, c, _)| Circle::new(*at, 3, c.filled()));
        chart.draw_series(starts).map_err(err)?;
        for (text, at, colour, offset) in labels {
            draw_halo_text(&mut chart, text, at, offset, colour)?;
        }
        draw_legend(&mut chart, None)
    })
}

/// An id at a trajectory's start: its text, the start, its colour, its offset in pixels.
type Label = (String, (f64, f64), RGBAColor, (i32, i32));

/// `text` `offset_px` from the point `at`, in `colour` over a white halo, so that it
/// reads over the lines under it.
fn draw_halo_text<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    text: String,
    at: (f64, f64),
    offset_px: (i32, i32),
    colour: RGBAColor,
) -> Result<(), String> {
    let font = (FONT, 13).into_font();
    for (dx, dy) in [
        (-1, -1),
        (-1, 1),
        (1, -1),
        (1, 1),
        (-2, 0),
        (2, 0),
        (0, -2),
        (0, 2),
    ] {
        let style = font.clone().color(&WHITE);
        let offset = (offset_px.0 + dx, offset_px.1 + dy);
        chart
            .draw_series(std::iter::once(
                EmptyElement::at(at) + Text::new(text.clone(), offset, style),
            ))
            .map_err(err)?;
    }
    chart
        .draw_series(std::iter::once(
            EmptyElement::at(at) + Text::new(text, offset_px, font.color(&colour)),
        ))
        .map_err(err)?;
    Ok(())
}

/// The metrics over time: MOTA, IDF1 and HOTA over the frames up to each point (top), and
/// each frame's misses, false positives and identity switches (bottom).
pub fn metrics_over_time(
    path: &Path,
    truth: &TrackTable,
    tracks: &TrackTable,
    threshold_m: f64,
    title: &str,
) -> Result<(), PlotError> {
    let fail = |message: String| PlotError {
        path: path.to_owned(),
        message,
    };
    let frames = eval::frames_of(truth, tracks);
    let (Some(&first), Some(&last)) = (frames.first(), frames.last()) else {
        return Err(fail("no frames to plot".into()));
    };
    let cumulative = cumulative_metrics(truth, tracks, &frames, threshold_m).map_err(fail)?;
    let scores = score_lines(&cumulative);
    let events = event_lines(truth, tracks, &frames, threshold_m);

    let x_range = first as f64..(last as f64).max(first as f64 + 1.0);
    render(path, (1000, 800), |root| {
        let root = root.titled(title, (FONT, 22)).map_err(err)?;
        let (top, bottom) = root.split_vertically(460);
        let upper = score_chart(&scores, threshold_m);
        draw_frame_chart(&top, scores, x_range.clone(), upper)?;
        let lower = event_chart(&events);
        draw_frame_chart(&bottom, events, x_range, lower)
    })
}

/// Named, coloured lines of (frame, value) points.
type Lines = [(&'static str, Vec<(f64, f64)>, RGBColor); 3];

/// Cumulative scores at up to 100 evenly spaced frames (and the last).
fn cumulative_metrics(
    truth: &TrackTable,
    tracks: &TrackTable,
    frames: &[u64],
    threshold_m: f64,
) -> Result<Vec<(u64, Metrics)>, String> {
    const POINTS: usize = 100;
    let step = frames.len().div_ceil(POINTS).max(1);
    let prefix = |table: &TrackTable, end: u64| TrackTable {
        frames: table
            .frames
            .range(..=end)
            .map(|(k, v)| (*k, v.clone()))
            .collect(),
        ignored: table
            .ignored
            .range(..=end)
            .map(|(k, v)| (*k, v.clone()))
            .collect(),
    };
    let mut cumulative: Vec<(u64, Metrics)> = Vec::new();
    for (i, &frame) in frames.iter().enumerate() {
        if (i + 1) % step == 0 || i + 1 == frames.len() {
            let m = eval::evaluate(&prefix(truth, frame), &prefix(tracks, frame), threshold_m)
                .map_err(|e| e.to_string())?;
            cumulative.push((frame, m));
        }
    }
    Ok(cumulative)
}

/// MOTA, IDF1 and HOTA as lines over the frames (frames without a score left out).
fn score_lines(cumulative: &[(u64, Metrics)]) -> Lines {
    let line = |f: &dyn Fn(&Metrics) -> Option<f64>| -> Vec<(f64, f64)> {
        cumulative
            .iter()
            .filter_map(|(frame, m)| f(m).map(|v| (*frame as f64, v)))
            .collect()
    };
    [
        ("MOTA", line(&|m| m.mota), RGBColor(31, 119, 180)),
        ("IDF1", line(&|m| m.idf1), RGBColor(255, 127, 14)),
        ("HOTA", line(&|m| Some(m.hota.hota)), RGBColor(44, 160, 44)),
    ]
}

/// Misses, false positives and ID switches in each frame, from one pass of the
/// CLEAR-MOT accumulator.
fn event_lines(truth: &TrackTable, tracks: &TrackTable, frames: &[u64], threshold_m: f64) -> Lines {
    let mut acc = eval::Accumulator::new(threshold_m);
    let (mut misses, mut false_pos, mut switches) = (Vec::new(), Vec::new(), Vec::new());
    let empty = Vec::new();
    for &frame in frames {
        let before = (acc.misses, acc.false_positives, acc.switches);
        acc.update(
            truth.frames.get(&frame).unwrap_or(&empty),
            tracks.frames.get(&frame).unwrap_or(&empty),
        );
        let x = frame as f64;
        misses.push((x, (acc.misses - before.0) as f64));
        false_pos.push((x, (acc.false_positives - before.1) as f64));
        switches.push((x, (acc.switches - before.2) as f64));
    }
    [
        ("misses", misses, RGBColor(214, 39, 40)),
        ("false positives", false_pos, RGBColor(148, 103, 189)),
        ("ID switches", switches, RGBColor(0, 0, 0)),
    ]
}

/// The upper chart: the scores so far, from the lowest (but not below -1) to 1.
fn score_chart(scores: &Lines, threshold_m: f64) -> FrameChart {
    let lowest = values(scores).fold(0.0f64, f64::min).max(-1.0);
    FrameChart {
        caption: format!("scores over the frames so far (match within {threshold_m} m)"),
        y_range: lowest..1.0,
        y_desc: "score",
        counts: false,
        stroke: 2,
        legend: Some(SeriesLabelPosition::LowerRight),
    }
}

/// The lower chart: the events per frame, from 0 to the most in any frame (at least 1).
fn event_chart(events: &Lines) -> FrameChart {
    FrameChart {
        caption: "events per frame".into(),
        y_range: 0.0..values(events).fold(1.0f64, f64::max) + 0.5,
        y_desc: "count",
        counts: true,
        stroke: 1,
        legend: None,
    }
}

/// Every value of every line.
fn values(lines: &Lines) -> impl Iterator<Item = f64> + '_ {
    lines.iter().flat_map(|(_, p, _)| p.iter().map(|(_, v)| *v))
}

/// One chart of lines over the frames.
struct FrameChart {
    caption: String,
    y_range: std::ops::Range<f64>,
    y_desc: &'static str,
    /// Whole numbers on the y axis.
    counts: bool,
    /// The lines' width in pixels.
    stroke: u32,
    /// Where the legend goes (`None`: plotters' default, the upper right).
    legend: Option<SeriesLabelPosition>,
}

/// Draws `lines` against the frames `x_range` as `chart` says, with a legend.
fn draw_frame_chart(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    lines: Lines,
    x_range: std::ops::Range<f64>,
    chart: FrameChart,
) -> Result<(), String> {
    fn frame_number(x: &f64) -> String {
        format!("{x:.0}")
    }
    // A count's axis names whole numbers only: a tick between two says nothing.
    fn count(y: &f64) -> String {
        if (y - y.round()).abs() < 1e-6 {
            format!("{y:.0}")
        } else {
            String::new()
        }
    }
    let mut plot = cartesian(
        area,
        (&chart.caption, 16),
        12,
        (36, 50),
        x_range,
        chart.y_range,
    )?;
    let mut mesh = plot.configure_mesh();
    mesh.x_desc("frame")
        .x_label_formatter(&frame_number)
        .y_desc(chart.y_desc);
    if chart.counts {
        mesh.y_label_formatter(&count);
    }
    mesh.label_style((FONT, 14)).draw().map_err(err)?;
    // Each line narrower than the one before it, drawn over it: lines that coincide (MOTA
    // and HOTA, counts at 0) show as nested stripes, none hidden.
    let n = lines.len() as u32;
    for (k, (name, points, colour)) in lines.into_iter().enumerate() {
        let width = chart.stroke + 2 * (n - 1 - k as u32);
        plot.draw_series(LineSeries::new(points, colour.stroke_width(width)))
            .map_err(err)?
            .label(name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
    }
    draw_legend(&mut plot, chart.legend)
}

/// Draws `chart`'s legend in the style of every chart here, at `position` (`None`:
/// plotters' default, the upper right).
/// A chart with metre (or frame) axes on `area`: its caption and caption size, margin,
/// and the heights of the x and the widths of the y label areas, in pixels.
fn cartesian<'a, 'b>(
    area: &'a DrawingArea<BitMapBackend<'b>, Shift>,
    (caption, caption_px): (&str, u32),
    margin_px: u32,
    (x_labels_px, y_labels_px): (u32, u32),
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
) -> Result<ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>, String>
{
    ChartBuilder::on(area)
        .caption(caption, (FONT, caption_px))
        .margin(margin_px)
        .x_label_area_size(x_labels_px)
        .y_label_area_size(y_labels_px)
        .build_cartesian_2d(x, y)
        .map_err(err)
}

/// One polyline of a trajectory; `legend` names it in the legend (the first of its kind).
fn draw_line<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    line: Vec<(f64, f64)>,
    style: ShapeStyle,
    legend: Option<&'static str>,
) -> Result<(), String> {
    let series = chart
        .draw_series(LineSeries::new(line, style))
        .map_err(err)?;
    if let Some(label) = legend {
        series
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
    }
    Ok(())
}

fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: Option<SeriesLabelPosition>,
) -> Result<(), String> {
    let mut legend = chart.configure_series_labels();
    if let Some(position) = position {
        legend.position(position);
    }
    legend
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 14))
        .draw()
        .map_err(err)
}

/// Lines of `series` against a swept quantity, each point marked.
pub fn sweep(
    path: &Path,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[Series],
) -> Result<(), PlotError> {
    let all = || series.iter().flat_map(|s| s.points.iter());
    let (x_lo, x_hi) = all().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
        (lo.min(p.0), hi.max(p.0))
    });
    let y_hi = all().map(|p| p.1).fold(0.0f64, f64::max);
    if !x_lo.is_finite() {
        return Err(PlotError {
            path: path.to_owned(),
            message: "no points to plot".into(),
        });
    }
    let pad = ((x_hi - x_lo) * 0.05).max(0.5);
    render(path, (900, 600), |root| {
        let mut chart = cartesian(
            root,
            (title, 15),
            16,
            (40, 60),
            x_lo - pad..x_hi + pad,
            // Headroom above the lines for the legend.
            0.0..(y_hi * 1.7).max(1e-3),
        )?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .x_label_formatter(&|x| {
                if (x - x.round()).abs() < 1e-9 {
                    format!("{x:.0}")
                } else {
                    String::new()
                }
            })
            .y_desc(y_desc)
            .label_style((FONT, 14))
            .draw()
            .map_err(err)?;
        for (i, s) in series.iter().enumerate() {
            let colour = Palette99::pick(i).to_rgba();
            let width = if i == 0 { 3 } else { 1 };
            chart
                .draw_series(LineSeries::new(
                    s.points.iter().copied(),
                    colour.stroke_width(width),
                ))
                .map_err(err)?
                .label(s.name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            chart
                .draw_series(s.points.iter().map(|&p| Circle::new(p, 4, colour.filled())))
                .map_err(err)?;
        }
        draw_legend(&mut chart, Some(SeriesLabelPosition::UpperLeft))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::TrackPoint;
    use glam::DVec3;

    fn walk(id: u64, frames: std::ops::Range<u64>, y: f64) -> TrackTable {
        let mut t = TrackTable::default();
        for f in frames {
            t.insert(
                f,
                TrackPoint {
                    id,
                    position_m: DVec3::new(f as f64 * 0.05, y, 0.0),
                },
            );
        }
        t
    }

    #[test]
    fn plots_are_drawn_with_text_and_lines() {
        let dir = tempfile::tempdir().unwrap();
        let truth = walk(1, 0..40, 0.0);
        let tracks = walk(7, 2..40, 0.1);
        let a = dir.path().join("trajectories.png");
        trajectories(&a, &truth, &tracks, "t").unwrap();
        let b = dir.path().join("metrics.png");
        metrics_over_time(&b, &truth, &tracks, 1.0, "m").unwrap();
        let c = dir.path().join("sweep.png");
        let s = Series {
            name: "total".into(),
            points: vec![(1.0, 2.0), (2.0, 3.5), (4.0, 7.0)],
        };
        sweep(&c, "s", "targets", "ms", &[s]).unwrap();
        for path in [a, b, c] {
            let img = image::open(&path).unwrap().to_rgb8();
            // Not a blank canvas: more than 1% of the pixels are drawn on.
            let drawn = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
            assert!(
                drawn * 100 > (img.width() * img.height()) as usize,
                "{}: {drawn} drawn pixels",
                path.display()
            );
        }
    }

    #[test]
    fn nothing_to_plot_is_an_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.png");
        let e = metrics_over_time(
            &path,
            &TrackTable::default(),
            &TrackTable::default(),
            1.0,
            "m",
        )
        .unwrap_err();
        assert!(e.to_string().contains("m.png"), "{e}");
    }
}
