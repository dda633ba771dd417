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
        } => {
            let rig = match format {
                ImportFormat::Wildtrack => {
                    let which = match intrinsics {
                        WildtrackIntrinsics::Zero => rig::wildtrack::Intrinsic::Zero,
                        WildtrackIntrinsics::Original => rig::wildtrack::Intrinsic::Original,
                    };
                    rig::wildtrack::import(&from, which)?
                }
                ImportFormat::Qualisys => rig::qualisys::import(&from)?,
            };
            rig.save(&out)?;
            tracing::info!("wrote {} cameras to {}", rig.cameras().len(), out.display());
            Ok(())
        }
        RigCommand::Show { rig } => {
            let rig = Rig::load(&rig)?;
            print!("{}", show_rig(&rig));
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
        /// WILDTRACK: the calibrations folder; Qualisys: the Calib.qca.txt file.
        #[arg(long)]
        from: PathBuf,
        /// The rig file to write (TOML).
        #[arg(long)]
        out: PathBuf,
        /// WILDTRACK only: which intrinsics to use.
        #[arg(long, value_enum, default_value = "zero")]
        intrinsics: WildtrackIntrinsics,
    },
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
