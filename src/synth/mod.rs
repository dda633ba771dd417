//! A synthetic multi-camera world with ground truth: `cuetrack synth`.
//!
//! The rig's cameras (with their lens distortion) ray-cast a room with a tiled floor,
//! panelled walls, posters, a door and furniture; articulated people walk in it under a
//! lighting timeline; sensor noise is added per pixel. The output folder holds:
//!
//! - `rig.toml`: the rig, in the native format;
//! - `background/<camera>/NNNNNN.png`: empty-scene frames for background training;
//! - `frames/<camera>/NNNNNN.png`: the sequence, 8-bit sRGB;
//! - `gt.csv`: `frame,id,x,y,z`, the ground point of every person inside the tracking area;
//! - `lighting.csv`: the lighting parameters of every frame;
//! - `objects.csv`: the furniture's boxes in every state of the room (what hides people
//!   besides other people: the truth's visibility counts them);
//! - `scenario.toml`: the resolved scenario with its seed and frame count.
//!
//! Same scenario and seed, byte-identical output: all randomness is seeded, and per-pixel
//! noise is a hash of (seed, camera, frame, pixel), independent of thread scheduling.

mod body;
mod builtin;
pub mod camera_events;
mod changes;
mod events;
mod lighting;
mod local;
mod noise;
mod people;
mod render;
mod rigs;
mod scenario;
mod scene;

use std::path::{Path, PathBuf};

use image::ImageEncoder;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use rayon::prelude::*;
use serde::Serialize;

pub use builtin::{BUILTIN, hall_crowd};
pub use camera_events::{CameraEvent, Cameras};
pub use lighting::{LightingFrame, lighting_at, sun_direction};
pub use people::{Appearance, Pose};
pub use rigs::{
    BUILTIN_RIGS, CEILING4_TOML, HALL_HALF_M, HALL16_TOML, builtin_rig, ceiling4_rig, hall16_file,
    hall16_layout, hall16_rig, sees_whole,
};
pub use scenario::{LightEvent, Lighting, People, Scenario, Scene};

use crate::eval::{TrackPoint, TrackTable};
use crate::files::FileError;
use crate::rig::{Rig, RigError};

pub const DEFAULT_SEED: u64 = 1;

/// The generator's revision: raised whenever the same scenario and seed render a different
/// scene, so that cached scenes (`cuetrack demo`) are rendered again.
pub const GENERATOR_REVISION: u32 = 2;

#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error(transparent)]
    File(#[from] crate::files::FileError),
    #[error("unknown scenario \"{0}\" (see `cuetrack synth --list`)")]
    UnknownScenario(String),
    #[error(transparent)]
    Rig(#[from] RigError),
    #[error("{path}: cannot encode PNG: {message}")]
    Encode { path: PathBuf, message: String },
}

/// Resolves `--scenario`: a built-in name or a TOML file.
pub fn resolve_scenario(name_or_path: &str) -> Result<Scenario, SynthError> {
    if let Some(s) = Scenario::builtin(name_or_path) {
        return Ok(s);
    }
    let path = Path::new(name_or_path);
    if path.extension().is_some_and(|e| e == "toml") || path.exists() {
        return Scenario::load(path);
    }
    Err(SynthError::UnknownScenario(name_or_path.to_owned()))
}

fn load_rig(scenario: &Scenario) -> Result<Rig, SynthError> {
    match scenario.rig.as_str() {
        name if name.starts_with("builtin:") => rigs::builtin_rig(name).ok_or_else(|| {
            SynthError::File(FileError::content(
                PathBuf::from(&scenario.name),
                format!(
                    "rig \"{name}\": the built-in rigs are {}",
                    rigs::BUILTIN_RIGS.join(", ")
                ),
            ))
        }),
        path => Ok(Rig::load(Path::new(path))?),
    }
}

/// What a run produced.
#[derive(Debug, Serialize)]
pub struct Summary {
    pub frames: u32,
    pub cameras: usize,
    pub people: usize,
    pub gt_rows: usize,
    pub seconds: f64,
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), SynthError> {
    Ok(std::fs::write(path, bytes).map_err(FileError::write(path))?)
}

/// Per-camera buffers, reused from frame to frame.
#[derive(Default)]
struct Scratch {
    rgb: Vec<u8>,
    png: Vec<u8>,
    lens: render::LensBuffers,
}

fn write_png(
    path: &Path,
    rgb: &[u8],
    width: usize,
    height: usize,
    png: &mut Vec<u8>,
) -> Result<(), SynthError> {
    png.clear();
    PngEncoder::new_with_quality(&mut *png, CompressionType::Fast, FilterType::Sub)
        .write_image(
            rgb,
            width as u32,
            height as u32,
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| SynthError::Encode {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
    write_file(path, png)
}

fn create_dir(path: &Path) -> Result<(), SynthError> {
    Ok(std::fs::create_dir_all(path).map_err(FileError::write(path))?)
}

/// One frame set to render: which folder, which frame, who is in it, under what light.
struct FrameSet<'a> {
    kind: &'static str,
    index: u32,
    people: &'a [render::PersonRender],
    light: &'a LightingFrame,
    /// Each camera's troubles (none where empty).
    cameras: &'a [camera_events::CameraState],
    /// Seeds the sensor noise; mixed with the camera and frame index per image.
    noise_key: u64,
}

/// Renders every camera's image of a frame set in parallel and writes the PNGs.
fn write_frame_set(
    rig: &Rig,
    views: &[render::CameraView],
    scratch: &mut [Scratch],
    out: &Path,
    set: &FrameSet,
) -> Result<(), SynthError> {
    rig.cameras()
        .par_iter()
        .zip(views)
        .zip(scratch.par_iter_mut())
        .enumerate()
        .try_for_each(|(ci, ((camera, view), buffers))| {
            let key = noise::hash4(set.noise_key, ci as u64, set.index as u64, 0);
            let clear = camera_events::Lens::default();
            let lens = set.cameras.get(ci).map_or(&clear, |c| &c.lens);
            view.render_through(
                camera,
                (set.people, set.light, set.light.camera_gain[ci], key),
                (lens, &mut buffers.lens),
                &mut buffers.rgb,
            );
            let path = out
                .join(set.kind)
                .join(camera.name())
                .join(format!("{:06}.png", set.index));
            write_png(
                &path,
                &buffers.rgb,
                view.width,
                view.height,
                &mut buffers.png,
            )
        })
}

/// Renders `frames` frames of `scenario` with `seed` into `out`. `on_frame` is called after
/// each frame set is written (for progress reporting).
pub fn generate(
    scenario: &Scenario,
    seed: u64,
    frames: u32,
    out: &Path,
    on_frame: &(dyn Fn(u32) + Sync),
) -> Result<Summary, SynthError> {
    let started = std::time::Instant::now();
    scenario.validate().map_err(|message| {
        SynthError::File(FileError::content(PathBuf::from(&scenario.name), message))
    })?;
    let rig = load_rig(scenario)?;
    let names: Vec<&str> = rig.cameras().iter().map(|c| c.name()).collect();
    scenario
        .validate_camera_events(Some(&names))
        .map_err(|(i, why)| {
            SynthError::File(FileError::content(
                PathBuf::from(&scenario.name),
                format!("cameras.events[{i}]: {why}"),
            ))
        })?;
    let to_sun = sun_direction(&scenario.lighting);
    let room = scene::Room::new(
        &scenario.scene,
        &rig,
        scenario.lighting.specular_spots,
        seed,
    );
    let (states, obstacles) = room
        .furniture_states(&scenario.scene.changes, scenario.fps)
        .map_err(|(i, why)| {
            SynthError::File(FileError::content(
                PathBuf::from(&scenario.name),
                format!("scene.changes[{i}]: {why}"),
            ))
        })?;
    let lamps = local::lamp_positions(&scenario.lighting);
    let views_of = |state: &scene::FurnitureState, rig: &Rig| {
        let room = room.with_furniture(state.furniture.clone());
        camera_views(&room, rig, to_sun, lamps.as_deref())
    };
    let mut views = views_of(&states[0], &rig);
    prepare_output(scenario, &rig, seed, frames, out, &names)?;

    let mut scratch: Vec<Scratch> = rig.cameras().iter().map(|_| Scratch::default()).collect();
    write_background(scenario, seed, &names, (&rig, &views), &mut scratch, out)?;

    let mut crowd = people::Crowd::new(
        &scenario.people,
        rig.area(),
        scenario.scene.floor_rgb,
        scenario.scene.wall_rgb,
        seed,
        &obstacles,
    );
    let appearances = crowd.appearances();
    let mut gt = TrackTable::default();
    let mut lighting_csv = lighting::csv_header(&names, &scenario.lighting);
    lighting_csv.push('\n');
    let mut cameras_csv = format!("{}\n", camera_events::CSV_HEADER);
    // The cameras where they truly are: the rig's, moved by the knocks so far.
    let mut true_rig = rig.clone();
    let mut knocks = vec![0; names.len()];
    let mut furniture = &states[0];
    let dt = 1.0 / scenario.fps;
    for f in 0..frames {
        let troubles: Vec<camera_events::CameraState> = names
            .iter()
            .map(|name| {
                camera_events::CameraState::at(&scenario.cameras.events, name, f as f64 * dt)
            })
            .collect();
        camera_events::csv_rows(f, &names, &troubles, &mut cameras_csv);
        let knocked = troubles.iter().zip(&knocks).any(|(t, &k)| t.bumps != k);
        if knocked {
            let moved = rig.cameras().iter().zip(&troubles);
            true_rig = Rig::new(
                moved.map(|(c, t)| t.true_camera(c)).collect(),
                rig.area().clone(),
            );
            knocks = troubles.iter().map(|t| t.bumps).collect();
        }
        let refurnished = states.iter().skip(1).find(|s| s.first_frame == f);
        if let Some(state) = refurnished {
            furniture = state;
        }
        if knocked || refurnished.is_some() {
            views = views_of(furniture, &true_rig);
        }
        let light = lighting_at(&scenario.lighting, &names, seed, f, scenario.fps);
        lighting_csv.push_str(&light.csv_row());
        lighting_csv.push('\n');
        let poses = crowd.poses();
        let people = people_to_render(&poses, &appearances, seed, to_sun);
        record_truth(&mut gt, rig.area(), f, &poses);
        let set = FrameSet {
            kind: "frames",
            index: f,
            people: &people,
            light: &light,
            cameras: &troubles,
            noise_key: noise::hash4(seed, 0xF4A3E, 0, 0),
        };
        write_frame_set(&true_rig, &views, &mut scratch, out, &set)?;
        on_frame(f);
        crowd.step(dt);
    }
    let mut gt_bytes = Vec::new();
    gt.write(&mut gt_bytes)
        .map_err(FileError::write(out.join("gt.csv")))?;
    write_file(&out.join("gt.csv"), &gt_bytes)?;
    write_file(&out.join("lighting.csv"), lighting_csv.as_bytes())?;
    write_file(&out.join(camera_events::CSV_FILE), cameras_csv.as_bytes())?;
    let mut objects_bytes = Vec::new();
    objects_table(&states)
        .write(&mut objects_bytes)
        .map_err(FileError::write(out.join(crate::eval::OBJECTS_FILE)))?;
    write_file(&out.join(crate::eval::OBJECTS_FILE), &objects_bytes)?;
    Ok(Summary {
        frames,
        cameras: rig.cameras().len(),
        people: appearances.len(),
        gt_rows: gt.len(),
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// Every camera's view of `room`, with what `lamps_m` need where the scene has local light.
fn camera_views(
    room: &scene::Room,
    rig: &Rig,
    to_sun: glam::DVec3,
    lamps_m: Option<&[glam::DVec3]>,
) -> Vec<render::CameraView> {
    rig.cameras()
        .par_iter()
        .map(|c| render::CameraView::new(c, room, to_sun, lamps_m))
        .collect()
}

/// Writes the rig and the resolved scenario into `out`, and empty `background` and
/// `frames` folders for the cameras `names`.
fn prepare_output(
    scenario: &Scenario,
    rig: &Rig,
    seed: u64,
    frames: u32,
    out: &Path,
    names: &[&str],
) -> Result<(), SynthError> {
    create_dir(out)?;
    rig.save(&out.join("rig.toml"))?;
    // The resolved scenario regenerates this output: seed and frame count filled in, and
    // a file rig replaced by its copy beside it.
    let mut resolved = scenario.clone();
    resolved.seed = Some(seed);
    resolved.frames = frames;
    if !resolved.rig.starts_with("builtin:") {
        resolved.rig = "rig.toml".into();
    }
    let resolved_text = toml::to_string(&resolved).unwrap_or_default();
    write_file(&out.join("scenario.toml"), resolved_text.as_bytes())?;
    for kind in ["background", "frames"] {
        // A previous, longer run into the same folder would leave stale frames behind.
        let dir = out.join(kind);
        if dir.exists() {
            tracing::info!("replacing {}", dir.display());
            std::fs::remove_dir_all(&dir).map_err(FileError::write(&dir))?;
        }
        for name in names {
            create_dir(&out.join(kind).join(name))?;
        }
    }
    Ok(())
}

/// The background frames: the empty room under the first frame's light, fresh noise each
/// frame.
fn write_background(
    scenario: &Scenario,
    seed: u64,
    names: &[&str],
    (rig, views): (&Rig, &[render::CameraView]),
    scratch: &mut [Scratch],
    out: &Path,
) -> Result<(), SynthError> {
    let steady = lighting_at(&scenario.lighting, names, seed, 0, scenario.fps);
    for b in 0..scenario.background_frames {
        let set = FrameSet {
            kind: "background",
            index: b,
            people: &[],
            light: &steady,
            cameras: &[],
            noise_key: noise::hash4(seed, 0xBAC6, 0, 0),
        };
        write_frame_set(rig, views, scratch, out, &set)?;
    }
    Ok(())
}

/// The people of `poses` as the renderer draws them: body capsules in their pose, each
/// with its own cloth texture seed.
fn people_to_render(
    poses: &[(u64, Pose)],
    appearances: &[(u64, Appearance)],
    seed: u64,
    to_sun: glam::DVec3,
) -> Vec<render::PersonRender> {
    poses
        .iter()
        .filter_map(|(id, pose)| {
            let (_, appearance) = appearances.iter().find(|(i, _)| i == id)?;
            Some(render::PersonRender::new(
                pose.position_m,
                appearance.height_m,
                pose.heading_rad,
                noise::hash4(seed, *id, 0xC107, 0),
                body::body_capsules(appearance, pose),
                to_sun,
            ))
        })
        .collect()
}

/// The room's furniture in every state, by the state's first frame: what hides people
/// from the cameras besides other people.
fn objects_table(states: &[scene::FurnitureState]) -> crate::eval::ObjectTable {
    let mut table = crate::eval::ObjectTable::default();
    for state in states {
        let solids = (state.furniture.iter().zip(&state.numbers))
            .map(|(f, &number)| {
                let solid = crate::geometry::Solid {
                    min_m: f.min_m,
                    max_m: f.max_m,
                };
                (number as u64, solid)
            })
            .collect();
        table.insert(state.first_frame as u64, solids);
    }
    table
}

/// Adds frame `f`'s ground truth to `gt`: the ground point of everyone inside `area`.
fn record_truth(
    gt: &mut TrackTable,
    area: &crate::rig::TrackingArea,
    f: u32,
    poses: &[(u64, Pose)],
) {
    for (id, pose) in poses {
        if area.contains(pose.position_m) {
            gt.insert(
                f as u64,
                TrackPoint {
                    id: *id,
                    position_m: pose.position_m.extend(0.0),
                },
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placed_moved_and_removed_furniture_shows_in_the_frames_and_not_in_the_background() {
        let mut s = Scenario::builtin("single").unwrap();
        s.fps = 1.0;
        s.background_frames = 1;
        s.lighting.noise_sigma = 0.0;
        // The one person far away in a corner, standing still.
        s.people.speed_m_s = [0.05, 0.05];
        s.scene.changes = vec![
            scenario::SceneChange::Place {
                at_s: 1.0,
                position_m: [0.5, 0.5],
                size_m: [0.6, 0.6, 0.8],
                rgb: [0.1, 0.2, 0.8],
            },
            scenario::SceneChange::Move {
                at_s: 2.0,
                object: s.scene.clutter_objects as usize,
                to_m: [-0.8, 0.5],
            },
            scenario::SceneChange::Remove {
                at_s: 3.0,
                object: s.scene.clutter_objects as usize,
            },
        ];
        let dir = tempfile::tempdir().unwrap();
        generate(&s, 4, 4, dir.path(), &|_| {}).unwrap();
        let rig = ceiling4_rig();
        let camera = &rig.cameras()[0];
        let pixel = |kind: &str, frame: u32, at: [f64; 2]| {
            let path = dir
                .path()
                .join(kind)
                .join(camera.name())
                .join(format!("{frame:06}.png"));
            let image = image::open(path).unwrap().to_rgb8();
            let p = camera.project(glam::DVec3::new(at[0], at[1], 0.8)).unwrap();
            let px = image.get_pixel(p.x as u32, p.y as u32).0;
            px[2] as i32 - px[0] as i32
        };
        // The box is blue; the floor is not.
        let (here, there) = ([0.5, 0.5], [-0.8, 0.5]);
        assert!(pixel("background", 0, here) < 10, "the room at frame 0");
        assert!(pixel("frames", 0, here) < 10);
        assert!(pixel("frames", 1, here) > 60, "placed");
        assert!(
            pixel("frames", 2, here) < 10 && pixel("frames", 2, there) > 60,
            "moved"
        );
        assert!(pixel("frames", 3, there) < 10, "removed");
        // The truth lists the box where it stands in each state, for the visibility.
        let objects =
            crate::eval::ObjectTable::read(&dir.path().join(crate::eval::OBJECTS_FILE)).unwrap();
        let boxes_at = |frame: u64, at: [f64; 2]| {
            objects
                .at(frame)
                .iter()
                .filter(|o| {
                    o.min_m.x <= at[0]
                        && at[0] <= o.max_m.x
                        && o.min_m.y <= at[1]
                        && at[1] <= o.max_m.y
                })
                .count()
        };
        assert_eq!(objects.states().len(), 4);
        assert_eq!((boxes_at(0, here), boxes_at(1, here)), (0, 1));
        assert_eq!((boxes_at(2, here), boxes_at(2, there)), (0, 1));
        assert_eq!(boxes_at(3, there), 0);
    }

    #[test]
    fn a_cameras_troubles_show_only_in_its_images_and_the_rig_keeps_its_calibration() {
        let mut s = Scenario::builtin("single").unwrap();
        s.fps = 1.0;
        s.background_frames = 1;
        let calm = tempfile::tempdir().unwrap();
        generate(&s, 4, 3, calm.path(), &|_| {}).unwrap();
        s.cameras.events = vec![
            CameraEvent::Haze {
                camera: "north-west".into(),
                start_s: 0.0,
                end_s: 1.0,
                amount: 0.5,
            },
            CameraEvent::Bump {
                camera: "south-east".into(),
                at_s: 1.0,
                rotation_deg: [2.0, -1.0, 0.0],
                translation_m: [0.0; 3],
            },
        ];
        let troubled = tempfile::tempdir().unwrap();
        generate(&s, 4, 3, troubled.path(), &|_| {}).unwrap();
        let same = |path: &str| {
            std::fs::read(calm.path().join(path)).unwrap()
                == std::fs::read(troubled.path().join(path)).unwrap()
        };
        assert!(
            same("rig.toml"),
            "the rig is the calibration from before the knock"
        );
        for (frame, changed) in [(0, "north-west"), (1, "south-east"), (2, "south-east")] {
            for camera in ["north-east", "north-west", "south-west", "south-east"] {
                let image = format!("frames/{camera}/{frame:06}.png");
                assert_eq!(same(&image), camera != changed, "{image}");
            }
        }
        for camera in ["north-west", "south-east"] {
            assert!(same(&format!("background/{camera}/000000.png")));
        }
        let csv = std::fs::read_to_string(troubled.path().join(camera_events::CSV_FILE)).unwrap();
        assert!(
            csv.contains("\n0,north-west,0,0,0,0,0,0,0,0,0.5\n"),
            "{csv}"
        );
        assert!(csv.contains("\n1,north-west,0,0,0,0,0,0,0,0,0\n"), "{csv}");
        assert!(csv.contains("\n2,south-east,2,-1,0,0,0,0,0,0,0\n"), "{csv}");
        // A camera the rig does not have is named.
        s.cameras.events[0] = CameraEvent::Blur {
            camera: "attic".into(),
            start_s: 0.0,
            end_s: 1.0,
            sigma_px: 2.0,
        };
        let e = generate(&s, 4, 1, troubled.path(), &|_| {})
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("cameras.events[0]") && e.contains("attic"),
            "{e}"
        );
    }

    #[test]
    fn unknown_builtin_rig_is_named() {
        let mut s = Scenario::builtin("single").unwrap();
        s.rig = "builtin:nope".into();
        let err = load_rig(&s).unwrap_err().to_string();
        assert!(err.contains("builtin:nope"), "{err}");
    }
}
