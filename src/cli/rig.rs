//! `cuetrack rig`: import, show, project.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Subcommand, ValueEnum};
use glam::DVec3;

use cuetrack::rig::{self, Rig};

pub(crate) fn rig_command(command: RigCommand) -> Result<()> {
    match command {
        RigCommand::Import {
            format,
            from,
            out,
            intrinsics,
            image_size,
            area,
            area_from_truth,
            area_margin_m,
        } => {
            if image_size.is_some() && !matches!(format, ImportFormat::Tsai) {
                anyhow::bail!("--image-size applies to --format tsai only");
            }
            let given_area =
                tracking_area(area.as_deref(), area_from_truth.as_deref(), area_margin_m)?;
            let rig = match format {
                ImportFormat::Wildtrack => {
                    let which = match intrinsics {
                        WildtrackIntrinsics::Zero => rig::wildtrack::Intrinsic::Zero,
                        WildtrackIntrinsics::Original => rig::wildtrack::Intrinsic::Original,
                    };
                    rig::wildtrack::import(&from, which)?
                }
                ImportFormat::Qualisys => rig::qualisys::import(&from)?,
                ImportFormat::Tsai => {
                    let size = image_size.as_deref().map(parse_image_size).transpose()?;
                    let imported = rig::tsai::import(&from, size)?;
                    for i in &imported {
                        tracing::info!(
                            "{}: Tsai's radial distortion as OpenCV's k1..k3 within {:.4} px",
                            i.camera.name(),
                            i.fit.max_error_px
                        );
                    }
                    let cameras: Vec<_> = imported.into_iter().map(|i| i.camera).collect();
                    let area = rig::tsai::seen_area(&cameras);
                    if given_area.is_none() {
                        tracing::warn!(
                            "a Tsai file names no tracking area: using the floor the cameras see \
                             ({:.0} m^2); --area or --area-from-truth gives a tighter one",
                            area.area_m2()
                        );
                    }
                    Rig::new(cameras, area)
                }
            };
            let rig = match given_area {
                Some(area) => Rig::new(rig.cameras().to_vec(), area),
                None => rig,
            };
            rig.save(&out)?;
            tracing::info!("wrote {} cameras to {}", rig.cameras().len(), out.display());
            Ok(())
        }
        RigCommand::Refine(a) => super::refine::refine_command(
            &a.input,
            a.rig.as_deref(),
            a.background.as_deref(),
            a.config.as_deref(),
            &a.out,
            a.json,
        ),
        RigCommand::Show { rig } => {
            let rig = Rig::load(&rig)?;
            out!("{}", show_rig(&rig))?;
            Ok(())
        }
        RigCommand::Project { rig, points } => {
            let rig = Rig::load(&rig)?;
            let points = read_points(&points)?;
            let stdout = std::io::stdout();
            let mut out = std::io::BufWriter::new(stdout.lock());
            writeln!(out, "point,camera,u,v,visible")?;
            for (i, p) in points.iter().enumerate() {
                for camera in rig.cameras() {
                    let proj = camera.projection(*p);
                    if proj.in_front {
                        writeln!(
                            out,
                            "{i},{},{:.3},{:.3},{}",
                            camera.name(),
                            proj.pixel.x,
                            proj.pixel.y,
                            u8::from(proj.visible)
                        )?;
                    } else {
                        writeln!(out, "{i},{},,,0", camera.name())?;
                    }
                }
            }
            out.flush()?;
            Ok(())
        }
    }
}

#[derive(Subcommand)]
pub(crate) enum RigCommand {
    /// Convert another calibration format into a cuetrack rig file.
    Import {
        /// The calibration's format.
        #[arg(long, value_enum)]
        format: ImportFormat,
        /// WILDTRACK: the calibrations folder; Qualisys: the Calib.qca.txt file; Tsai: one
        /// XML file or a folder of them.
        #[arg(long)]
        from: PathBuf,
        /// The rig file to write (TOML).
        #[arg(long)]
        out: PathBuf,
        /// WILDTRACK only: which intrinsics to use.
        #[arg(long, value_enum, default_value = "zero")]
        intrinsics: WildtrackIntrinsics,
        /// Tsai only: the frames' size, WIDTHxHEIGHT, where it differs from the file's (the
        /// intrinsics are scaled to it). Default: the file's size.
        #[arg(long, value_name = "WxH")]
        image_size: Option<String>,
        /// The tracking area as a floor polygon, x1,y1,x2,y2,... in metres (at least 3
        /// vertices). Default (and without --area-from-truth): the format's area, WILDTRACK's
        /// grid, the floor that the cameras see for the others.
        #[arg(
            long,
            value_name = "X,Y,...",
            allow_hyphen_values = true,
            conflicts_with = "area_from_truth"
        )]
        area: Option<String>,
        /// The tracking area as the bounding rectangle of a ground truth's positions
        /// (frame,id,x,y,z CSV or MOTChallenge 3D rows), grown by --area-margin-m.
        /// Default (and without --area): the format's area.
        #[arg(long, value_name = "GT")]
        area_from_truth: Option<PathBuf>,
        /// How far --area-from-truth grows the truth's rectangle on each side, metres.
        #[arg(long, default_value_t = 0.5)]
        area_margin_m: f64,
    },
    /// Re-seat knocked cameras: track through the input, and turn each camera the run
    /// flags `drifted` back to where its image moved against the background it was
    /// calibrated with (the others held fixed); prints each camera's correction and its
    /// residual against the tracked people before and after.
    Refine(super::refine::RefineArgs),
    /// Print one line per camera: resolution, focal length, position, where it looks.
    Show {
        /// Rig file (TOML).
        rig: PathBuf,
    },
    /// Project world points (CSV x,y,z in metres) into every camera; CSV to stdout.
    #[command(long_about = "Project world points into every camera of a rig.\n\n\
Reads CSV rows x,y,z (metres, world frame; a header line is optional) and writes CSV\n\
point,camera,u,v,visible to stdout: one row per point and camera, point = 0-based row\n\
index, u,v in pixels (empty when the point is behind the camera), visible = 1 when the\n\
point is in front of the camera and inside its image.")]
    Project {
        /// Rig file (TOML).
        #[arg(long)]
        rig: PathBuf,
        /// CSV of x,y,z rows in metres.
        #[arg(long)]
        points: PathBuf,
    },
}

#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum ImportFormat {
    Wildtrack,
    Qualisys,
    /// Tsai XML (PETS 2009, EPFL): one file, or a folder of one file per camera.
    Tsai,
}

/// `WIDTHxHEIGHT` in pixels.
fn parse_image_size(text: &str) -> Result<(u32, u32)> {
    let parsed = text
        .split_once(['x', 'X'])
        .and_then(|(w, h)| Some((w.trim().parse().ok()?, h.trim().parse().ok()?)))
        .filter(|&(w, h): &(u32, u32)| w > 0 && h > 0);
    parsed.with_context(|| {
        format!(
            "--image-size \"{text}\": expected WIDTHxHEIGHT in whole pixels above 0, e.g. 768x576"
        )
    })
}

/// The tracking area the user gave: a polygon, or a ground truth's extent.
fn tracking_area(
    polygon: Option<&str>,
    truth: Option<&Path>,
    margin_m: f64,
) -> Result<Option<rig::TrackingArea>> {
    if let Some(text) = polygon {
        let numbers = text
            .split(',')
            .map(|t| t.trim().parse::<f64>())
            .collect::<Result<Vec<f64>, _>>()
            .ok()
            .with_context(|| format!("--area \"{text}\": expected x1,y1,x2,y2,... in metres"))?;
        if numbers.len() % 2 != 0 {
            anyhow::bail!(
                "--area \"{text}\": {} numbers; vertices need an x and a y each",
                numbers.len()
            );
        }
        let vertices = numbers
            .chunks_exact(2)
            .map(|p| glam::DVec2::new(p[0], p[1]))
            .collect();
        let area = rig::TrackingArea::polygon(vertices)
            .map_err(|m| anyhow::anyhow!("--area \"{text}\": the polygon {m}"))?;
        return Ok(Some(area));
    }
    let Some(path) = truth else {
        return Ok(None);
    };
    if !(margin_m.is_finite() && margin_m >= 0.0) {
        anyhow::bail!("--area-margin-m must be a non-negative number of metres, not {margin_m}");
    }
    let table = cuetrack::eval::TrackTable::read(path)?;
    let (mut lo, mut hi) = (
        glam::DVec2::splat(f64::INFINITY),
        glam::DVec2::splat(f64::NEG_INFINITY),
    );
    for p in table
        .frames
        .values()
        .chain(table.ignored.values())
        .flatten()
    {
        lo = lo.min(p.position_m.truncate());
        hi = hi.max(p.position_m.truncate());
    }
    let (lo, hi) = (lo - margin_m, hi + margin_m);
    if !(lo.x < hi.x && lo.y < hi.y) {
        anyhow::bail!("{}: the positions span no area", path.display());
    }
    tracing::info!(
        "tracking area from {}: ({:.2}, {:.2}) to ({:.2}, {:.2})",
        path.display(),
        lo.x,
        lo.y,
        hi.x,
        hi.y
    );
    Ok(Some(rig::TrackingArea::rectangle(lo, hi)))
}

#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum WildtrackIntrinsics {
    /// intrinsic_zero: undistorted images (the annotations belong to these).
    Zero,
    /// intrinsic_original: the raw lens with distortion.
    Original,
}

pub(crate) fn show_rig(rig: &Rig) -> String {
    let mut s = format!(
        "{:<12} {:>10} {:>15} {:>24} {:>18}\n",
        "camera", "size px", "focal px", "centre m (x, y, z)", "looks at floor m"
    );
    for c in rig.cameras() {
        let k = c.intrinsics();
        let p = c.centre_m();
        let looks = c
            .floor_point_of_view()
            .map_or("(above horizon)".to_owned(), |q| {
                format!("({:.2}, {:.2})", q.x, q.y)
            });
        s.push_str(&format!(
            "{:<12} {:>10} {:>15} {:>24} {:>18}\n",
            c.name(),
            format!("{}x{}", c.width_px(), c.height_px()),
            format!("{:.1}/{:.1}", k.fx_px, k.fy_px),
            format!("({:.2}, {:.2}, {:.2})", p.x, p.y, p.z),
            looks
        ));
    }
    let (min, max) = rig.area().bounds_m();
    s.push_str(&format!(
        "tracking area: {} vertices, {:.1} m^2, bounds ({:.2}, {:.2}) to ({:.2}, {:.2})\n",
        rig.area().vertices_m().len(),
        rig.area().area_m2(),
        min.x,
        min.y,
        max.x,
        max.y
    ));
    s
}

/// Reads a points CSV (see [`rig::points::parse_points`]).
pub(crate) fn read_points(path: &Path) -> Result<Vec<DVec3>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    rig::points::parse_points(&text, path).map_err(anyhow::Error::msg)
}
