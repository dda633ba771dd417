//! The whole tracker on the GPU backend against the CPU backend, through the command line:
//! the same scenes and seeds give the same tracks, byte for byte, where the device has f64
//! (then the kernel's regions are the CPU's, and its integer scores and means are the CPU's
//! to the bit, so the filters get identical weights); without f64 the projection is f32,
//! a region now and then is one pixel off, and the check is the same MOTA and IDF1 to
//! 0.01. The GPU's tracks meet the accuracy bar either way, under a white-balance drift too. Also `--backend auto` on a CPU
//! adapter and the GPU bench's output. Without a Vulkan adapter these skip outside CI and
//! fail under `CI=true`.

mod common;

use common::{assert_bar, metrics, ok, run, synth};

fn tracks_by_backend(ctx: &cuetrack::gpu::GpuContext, scenario: &str, seed: u64, frames: u32) {
    tracks_by_backend_with(ctx, scenario, seed, frames, &[]);
}

/// [`tracks_by_backend`] with more arguments to both runs.
fn tracks_by_backend_with(
    ctx: &cuetrack::gpu::GpuContext,
    scenario: &str,
    seed: u64,
    frames: u32,
    extra: &[&str],
) {
    let (_dir, scene) = synth(scenario, seed, frames);
    let gpu = same_on_both_backends(ctx, &format!("{scenario} seed {seed}"), &scene, extra);
    assert_bar(&format!("{scenario} seed {seed} on the GPU"), &gpu);
}

/// Runs `scene` on both backends (with `extra` arguments) and checks that they agree:
/// byte for byte where the device has f64, and MOTA and IDF1 to 0.01 either way. Returns
/// the GPU run's metrics.
fn same_on_both_backends(
    ctx: &cuetrack::gpu::GpuContext,
    label: &str,
    scene: &std::path::Path,
    extra: &[&str],
) -> serde_json::Value {
    let cpu = scene.join("cpu.csv");
    let gpu = scene.join("gpu.csv");
    let with = |args: &[&'static str]| -> Vec<&str> { args.iter().chain(extra).copied().collect() };
    run(scene, &cpu, &with(&["--backend", "cpu"]));
    // --no-fallback: a GPU failure mid-run fails the run, so that this never compares the
    // CPU path with itself.
    run(scene, &gpu, &with(&["--backend", "gpu", "--no-fallback"]));
    let (c, g) = (metrics(scene, &cpu), metrics(scene, &gpu));
    if ctx.features.contains(wgpu::Features::SHADER_F64) {
        let (a, b) = (std::fs::read(&cpu).unwrap(), std::fs::read(&gpu).unwrap());
        assert!(a == b, "{label}: tracks differ between the backends");
    }
    for key in ["mota", "idf1"] {
        let (a, b) = (c[key].as_f64().unwrap(), g[key].as_f64().unwrap());
        assert!(
            (a - b).abs() <= 0.01,
            "{label}: {key} cpu {a:.4} gpu {b:.4}"
        );
    }
    g
}

#[test]
fn pair_crossing_same_tracks_on_both_backends() {
    let Some(ctx) = common::gpu() else { return };
    tracks_by_backend(&ctx, "pair-crossing", 7, 150);
}

#[test]
fn four_people_same_tracks_on_both_backends() {
    let Some(ctx) = common::gpu() else { return };
    tracks_by_backend(&ctx, "four-people", 21, 150);
}

/// The white balance drifts from frame 50 on: both backends scale the background by the
/// same measured light, per channel, and bin the foreground in the background's light.
#[test]
fn warm_light_same_tracks_on_both_backends() {
    let Some(ctx) = common::gpu() else { return };
    tracks_by_backend(&ctx, "warm-light", 4, 90);
}

/// Adaptive fusion with every cue: both backends rate the cues from the same frames, so
/// the weights, and the tracks, are the same; through a light outage and in steady light.
#[test]
fn adaptive_fusion_same_tracks_on_both_backends() {
    let Some(ctx) = common::gpu() else { return };
    let adaptive = ["--cues", "colour,edges,motion,flow", "--fusion", "adaptive"];
    tracks_by_backend_with(&ctx, "lights-out", 5, 150, &adaptive);
    tracks_by_backend_with(&ctx, "four-people", 21, 90, &adaptive);
}

#[test]
fn auto_takes_the_cpu_on_a_cpu_adapter_and_gpu_forces_it() {
    let Some(ctx) = common::gpu() else { return };
    let (_dir, scene) = synth("single", 3, 5);
    let out = scene.join("t.csv");
    let (rig, background) = (scene.join("rig.toml"), scene.join("background"));
    let log = |backend: &str| {
        let args = [
            "run",
            "--input",
            scene.to_str().unwrap(),
            "--rig",
            rig.to_str().unwrap(),
            "--background",
            background.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--backend",
            backend,
        ];
        let o = common::cuetrack(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let auto = log("auto");
    if ctx.is_real_gpu() {
        assert!(auto.contains("backend: gpu"), "{auto}");
    } else {
        assert!(auto.contains("backend: cpu"), "{auto}");
    }
    let forced = log("gpu");
    assert!(forced.contains("backend: gpu"), "{forced}");
}

/// `cuetrack bench --backend gpu --json` on a small scene (2 targets, 200 particles, 3
/// frame sets) with `extra` arguments, its JSON.
fn small_gpu_bench(extra: &[&str]) -> serde_json::Value {
    let mut args = vec![
        "bench",
        "--backend",
        "gpu",
        "--json",
        "--targets",
        "2",
        "--particles",
        "200",
        "--iterations",
        "3",
    ];
    args.extend_from_slice(extra);
    serde_json::from_str(&ok(&args)).unwrap()
}

#[test]
fn gpu_bench_reports_the_kernels() {
    let Some(ctx) = common::gpu() else { return };
    let v = small_gpu_bench(&[]);
    assert!(v["backend"].as_str().unwrap().starts_with("gpu"), "{v}");
    assert!(v["stages_ms"]["filters"].as_f64().is_some(), "{v}");
    // The frames go up once and the labels come down once per frame set, in the same
    // wait as the scores; the GPU confirms shadows itself and scores on its own labels,
    // so no label goes back up.
    let bytes = &v["gpu_transfer_bytes_per_frame_set"];
    let (frames_up, labels_down) = (
        bytes["frames_up"].as_f64().unwrap(),
        bytes["labels_down"].as_f64().unwrap(),
    );
    assert_eq!(frames_up, (4 * 752 * 480 * 4) as f64, "{v}");
    assert_eq!(labels_down, (4 * 752 * 480) as f64, "{v}");
    assert!(bytes.get("labels_up").is_none(), "{v}");
    assert_eq!(v["gpu_readbacks_per_frame_set"].as_f64(), Some(1.0), "{v}");
    if ctx.features.contains(wgpu::Features::TIMESTAMP_QUERY) {
        for kernel in ["segment", "segment/confirm", "score/views", "score/combine"] {
            let ms = v["gpu_kernels_ms"][kernel].as_f64();
            assert!(ms.is_some_and(|ms| ms > 0.0), "no {kernel} time in {v}");
        }
    }
    // With every cue, each cue beyond colour scores on a device that has f64 and 64-bit
    // integers (flow's Lucas-Kanade included), and the frames still go up once.
    let v = small_gpu_bench(&["--cues", "colour,edges,motion,flow"]);
    let on_gpu: Vec<&str> = v["gpu_cues"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap())
        .collect();
    if ctx
        .features
        .contains(wgpu::Features::SHADER_F64 | wgpu::Features::SHADER_INT64)
    {
        assert_eq!(on_gpu, ["edges", "motion", "flow"], "{v}");
    } else {
        common::skip_or_fail("the cue kernels need SHADER_F64 and SHADER_INT64");
    }
    let frames_up = v["gpu_transfer_bytes_per_frame_set"]["frames_up"].as_f64();
    assert_eq!(frames_up, Some((4 * 752 * 480 * 4) as f64), "{v}");
}

/// `--backend gpu` without a usable adapter is a clean error naming what was asked for and
/// what was found; `auto` falls back to the CPU and says so. Needs no GPU.
#[test]
fn gpu_without_a_matching_adapter_is_a_clean_error_and_auto_falls_back() {
    let (_dir, scene) = synth("single", 3, 3);
    let out = scene.join("t.csv");
    let run = |backend: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_cuetrack"))
            .args(["run", "--input"])
            .arg(&scene)
            .arg("--rig")
            .arg(scene.join("rig.toml"))
            .arg("--background")
            .arg(scene.join("background"))
            .arg("--out")
            .arg(&out)
            .args(["--backend", backend])
            .env("WGPU_ADAPTER_NAME", "no-such-adapter-anywhere")
            .output()
            .unwrap()
    };
    let forced = run("gpu");
    let err = String::from_utf8_lossy(&forced.stderr);
    assert_eq!(forced.status.code(), Some(1), "a clean error exit: {err}");
    assert!(
        err.contains("--backend gpu") && err.contains("no-such-adapter-anywhere"),
        "{err}"
    );
    let auto = run("auto");
    let log = String::from_utf8_lossy(&auto.stderr);
    assert!(auto.status.success(), "{log}");
    assert!(log.contains("backend: cpu"), "{log}");
}

/// A background swapped in mid-run (what the GUI's retraining does) restarts the frame
/// state on both paths alike, so that the motion cue's history stays in step and the
/// tracks stay the same.
#[test]
fn a_new_background_mid_run_keeps_the_backends_in_step() {
    use cuetrack::background::BackgroundModel;
    use cuetrack::cue::CueName;
    use cuetrack::rig::Rig;
    use cuetrack::track::{Backend, Tracker, TrackerConfig};
    let Some(ctx) = common::gpu() else { return };
    if !ctx.features.contains(wgpu::Features::SHADER_F64) {
        common::skip_or_fail("byte-identical tracks need SHADER_F64, which this device lacks");
        return;
    }
    let (_dir, scene) = synth("four-people", 13, 50);
    let track = |backend: Backend| -> Vec<String> {
        let rig = Rig::load(&scene.join("rig.toml")).unwrap();
        let background = BackgroundModel::open(&scene.join("background"), &rig).unwrap();
        let mut config = TrackerConfig::default();
        config.cue.enabled = vec![CueName::Colour, CueName::Motion];
        let mut tracker =
            Tracker::with_backend(rig.clone(), background, config, 1, backend).unwrap();
        let mut source = cuetrack::source::open(&scene, &rig).unwrap();
        let mut out = Vec::new();
        while let Some(set) = source.next_set().unwrap() {
            if set.index == 25 {
                let background = BackgroundModel::open(&scene.join("background"), &rig).unwrap();
                tracker.set_background(background).unwrap();
            }
            tracker.step(&set);
            assert!(
                tracker.gpu_failure().is_none(),
                "{:?}",
                tracker.gpu_failure()
            );
            for t in tracker.reported_targets() {
                out.push(format!(
                    "{},{},{:.4},{:.4}",
                    set.index, t.id, t.position_m.x, t.position_m.y
                ));
            }
        }
        out
    };
    let (cpu, gpu) = (track(Backend::Cpu), track(Backend::Gpu));
    assert!(!cpu.is_empty());
    let first = cpu.iter().zip(&gpu).position(|(a, b)| a != b);
    assert!(
        cpu == gpu,
        "tracks differ after the background swap, first at row {first:?}"
    );
}

/// A camera past the device's texture limit is an error from `--backend gpu` (wgpu's
/// validation error caught in an error scope), not a panic in wgpu's default handler.
#[test]
fn a_camera_past_the_device_limits_is_an_error_not_a_panic() {
    use cuetrack::background::{BackgroundModel, CameraBackground, Method};
    use cuetrack::geometry::{Camera, Distortion, Intrinsics};
    use cuetrack::rig::{Rig, TrackingArea};
    use cuetrack::track::{Backend, Tracker, TrackerConfig};
    use glam::{DVec2, DVec3};
    let Some(ctx) = common::gpu() else { return };
    let (w, h) = (ctx.device.limits().max_texture_dimension_2d + 2, 4);
    let cameras: Vec<Camera> = (0..2)
        .map(|i| {
            Camera::looking_at(
                format!("wide{i}"),
                w,
                h,
                Intrinsics {
                    fx_px: 500.0,
                    fy_px: 500.0,
                    cx_px: w as f64 / 2.0,
                    cy_px: h as f64 / 2.0,
                    skew_px: 0.0,
                },
                Distortion::default(),
                DVec3::new(-5.0 + 10.0 * i as f64, -5.0, 2.5),
                DVec3::new(0.0, 0.0, 0.9),
            )
        })
        .collect();
    let background = BackgroundModel {
        method: Method::Median,
        frames: 1,
        cameras: cameras
            .iter()
            .map(|c| CameraBackground {
                camera: c.name().to_string(),
                width_px: w,
                height_px: h,
                mean: vec![50; (w * h * 3) as usize],
                spread: vec![8; (w * h) as usize],
            })
            .collect(),
    };
    let rig = Rig::new(
        cameras,
        TrackingArea::rectangle(DVec2::new(-2.0, -2.0), DVec2::new(2.0, 2.0)),
    );
    let config = TrackerConfig::default();
    match Tracker::with_backend(rig, background, config, 1, Backend::Gpu) {
        Ok(_) => panic!("a {w}-pixel-wide camera was accepted by the GPU path"),
        Err(e) => {
            let message = e.to_string();
            assert!(message.contains("wgpu reported an error"), "{message}");
        }
    }
}

/// The hall: 16 cameras, a crowd, the coarse-to-fine scan; the same tracks on both
/// backends.
#[test]
fn hall_crowd_same_tracks_on_both_backends() {
    let Some(ctx) = common::gpu() else { return };
    let (_dir, scene) = synth("hall-crowd-25", 31, 20);
    same_on_both_backends(&ctx, "hall-crowd-25 seed 31", &scene, &[]);
}
