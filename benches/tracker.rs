//! Benchmarks of the tracker on both backends: each CPU stage of the per-frame step on a
//! rendered scene (4 cameras at 752x480, 8 people); the whole step on the CPU and the GPU
//! for 1, 8 and 32 targets; particle scoring on the CPU and the GPU at 500 / 2000 / 8000 /
//! 32000 hypotheses in 4 and 8 cameras (throughput: particle-camera evaluations); the cost
//! of one hypothesis as its box grows (flat: a fixed sample grid) against the pixel loop it
//! replaces; and segmentation on the CPU against the GPU kernel. Without a GPU adapter the
//! GPU benches are skipped with a printed reason (a failure under `CI=true`).
//! `cargo bench --bench tracker -- --test` runs each once (CI smoke mode).

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use cuetrack::bench::{BenchConfig, BenchScene, prepare};
use cuetrack::cue::colour::{self, Appearance};
use cuetrack::cue::score::{self, TargetJob};
use cuetrack::detect::{DetectParams, DetectionGrid, OccupancyMap};
use cuetrack::geometry::PersonBox;
use cuetrack::gpu::score::{Precision, ScoreKernel};
use cuetrack::occlusion::{self, BANDS, Region, Span};
use cuetrack::segment::{FloorViews, SegmentParams, Segmentation, integrate, label_pixels};
use cuetrack::track::{Backend, Tracker, TrackerConfig};
use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

fn scene() -> BenchScene {
    scene_with(4, 8)
}

/// The bench scene with `cameras` cameras on a ring and `targets` people.
fn scene_with(cameras: usize, targets: usize) -> BenchScene {
    let config = BenchConfig {
        cameras,
        targets,
        rendered_frames: 4,
        ..BenchConfig::default()
    };
    prepare(&config).expect("bench scene renders")
}

fn segmentations(scene: &BenchScene) -> Vec<Option<Segmentation>> {
    let views = FloorViews::new(&scene.rig, SegmentParams::default().shadow_margin_m);
    let set = &scene.frames[0];
    let mut segs: Vec<Option<Segmentation>> = vec![Some(Segmentation::default()); set.images.len()];
    for (c, seg) in segs.iter_mut().enumerate() {
        let seg = seg.as_mut().unwrap();
        label_pixels(
            set.images[c].as_ref().unwrap(),
            &scene.background.cameras[c],
            &views.eligible[c],
            &[],
            &SegmentParams::default(),
            &cuetrack::segment::Light::UNCHANGED,
            None,
            seg,
        );
    }
    views.confirm_shadows(&mut segs, &set.images, &[]);
    segs.iter_mut().flatten().for_each(integrate);
    segs
}

fn stages(c: &mut Criterion) {
    let scene = scene();
    let set = &scene.frames[0];
    let params = SegmentParams::default();
    let views = FloorViews::new(&scene.rig, params.shadow_margin_m);
    let mut group = c.benchmark_group("stage");
    let pixels = 752 * 480;
    group.throughput(Throughput::Elements(pixels));
    let mut seg = Segmentation::default();
    group.bench_function("segment/label/752x480", |b| {
        b.iter(|| {
            label_pixels(
                set.images[0].as_ref().unwrap(),
                &scene.background.cameras[0],
                &views.eligible[0],
                &[],
                &params,
                &cuetrack::segment::Light::UNCHANGED,
                None,
                &mut seg,
            )
        })
    });
    // What the tracker does: only the rows' columns a target's region can reach.
    let rows = cuetrack::segment::relevant_columns(
        &scene.rig.cameras()[0],
        scene.rig.area(),
        &PersonBox::default(),
        1.0,
        0.1,
        12,
    );
    // As trained, and under a changed light (the background scaled, the foreground binned
    // in the background's light).
    let dimmer = cuetrack::segment::Light {
        gain: [180, 170, 150],
    };
    for (name, light) in [
        (
            "segment/label-relevant/752x480",
            cuetrack::segment::Light::UNCHANGED,
        ),
        ("segment/label-relevant-lit/752x480", dimmer),
    ] {
        group.bench_function(name, |b| {
            b.iter(|| {
                label_pixels(
                    set.images[0].as_ref().unwrap(),
                    &scene.background.cameras[0],
                    &views.eligible[0],
                    &rows,
                    &params,
                    &light,
                    None,
                    &mut seg,
                )
            })
        });
    }
    // The light's estimate, taken every frame set.
    group.bench_function("segment/light-estimate/752x480", |b| {
        b.iter(|| {
            cuetrack::segment::light::estimate(
                set.images[0].as_ref().unwrap(),
                &scene.background.cameras[0],
                &rows,
                params.light_deadband,
            )
        })
    });
    group.bench_function("segment/integral/752x480", |b| {
        b.iter(|| integrate(&mut seg))
    });
    let mut segs = segmentations(&scene);
    group.throughput(Throughput::Elements(4 * pixels));
    group.bench_function("segment/shadows/4cams", |b| {
        b.iter(|| views.confirm_shadows(&mut segs, &set.images, &[]))
    });
    let segs = segmentations(&scene);
    let grid = DetectionGrid::new(&scene.rig, &PersonBox::default(), 0.1);
    let mut map = OccupancyMap::default();
    group.throughput(Throughput::Elements((grid.cols * grid.rows) as u64));
    group.bench_function("detect/scan/4cams/0.1m", |b| {
        b.iter(|| black_box(grid.scan(&segs, &[], &DetectParams::default(), &mut map)))
    });
    let shape = PersonBox::default();
    let regions: Vec<Option<Region>> = scene
        .start_m
        .iter()
        .map(|p| occlusion::region(&scene.rig.cameras()[0], &shape, *p))
        .collect();
    group.throughput(Throughput::Elements(regions.len() as u64));
    group.bench_function("occlusion/8targets/1cam", |b| {
        b.iter(|| black_box(occlusion::visibility(&regions)))
    });
    group.finish();

    group_step(c);
}

/// The whole step (every stage, the lifecycle and the detection scan included) on both
/// backends, 4 cameras, 2000 particles shared by 1, 8 or 32 targets.
fn group_step(c: &mut Criterion) {
    let gpu = gpu_context("step/gpu");
    let mut group = c.benchmark_group("step");
    group.throughput(Throughput::Elements(1));
    for targets in [1usize, 8, 32] {
        let scene = scene_with(4, targets);
        let mut backends = vec![("cpu", Backend::Cpu)];
        if gpu.is_some() {
            backends.push(("gpu", Backend::Gpu));
        }
        for (name, backend) in backends {
            let mut tracker = Tracker::with_backend(
                scene.rig.clone(),
                scene.background.clone(),
                TrackerConfig::default(),
                1,
                backend,
            )
            .expect("tracker on this backend");
            tracker.segment_only(&scene.frames[0]);
            for p in &scene.start_m {
                tracker.register_at(p.truncate());
            }
            let mut i = 0;
            let id = format!("{name}/4cams/{targets}targets/2000p");
            group.bench_function(id, |b| {
                b.iter(|| {
                    i += 1;
                    black_box(tracker.step(&scene.frames[i % scene.frames.len()]))
                })
            });
        }
    }
    group.finish();
}

/// The GPU context for a GPU bench: `None` (skipped with a printed reason) without an
/// adapter; under `CI=true` a missing adapter fails the bench.
fn gpu_context(what: &str) -> Option<std::sync::Arc<cuetrack::gpu::GpuContext>> {
    match cuetrack::gpu::shared_context() {
        Ok(ctx) => Some(ctx),
        Err(e) => {
            if std::env::var("CI").is_ok_and(|v| v == "true") {
                panic!("no GPU adapter ({e}), and CI=true requires it");
            }
            eprintln!("SKIPPED {what}: no GPU adapter ({e})");
            None
        }
    }
}

/// Hypotheses around the scene's people, scored in every camera as a filter does: the CPU
/// path (targets and particles in parallel, as the tracker runs it) against the GPU kernel
/// (upload, both passes, readback of one u32 per particle). Throughput counts
/// particle-camera evaluations.
fn scoring(c: &mut Criterion) {
    let gpu = gpu_context("score/gpu");
    let mut group = c.benchmark_group("score");
    for cams in [4usize, 8] {
        let scene = scene_with(cams, 8);
        let segs = segmentations(&scene);
        let shape = PersonBox::default();
        let cameras = scene.rig.cameras();
        let models: Vec<Vec<Option<Appearance>>> = scene
            .start_m
            .iter()
            .map(|p| {
                cameras
                    .iter()
                    .zip(&segs)
                    .map(|(cam, seg)| {
                        Appearance::from_region(seg.as_ref()?, &occlusion::region(cam, &shape, *p)?)
                    })
                    .collect()
            })
            .collect();
        let mut kernel = gpu.as_ref().map(|ctx| {
            let k = ScoreKernel::new(ctx, cameras).expect("score kernel");
            k.upload_labels(ctx, &segs).expect("labels upload");
            k
        });
        // The f32 projection (devices without f64) beside it, 4 cameras only.
        let mut kernel_f32 = gpu.as_ref().filter(|_| cams == 4).map(|ctx| {
            let k =
                ScoreKernel::with_precision(ctx, cameras, Precision::F32).expect("score kernel");
            k.upload_labels(ctx, &segs).expect("labels upload");
            k
        });
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for n in [500usize, 2000, 8000, 32000] {
            let per_target = n / scene.start_m.len();
            let particles: Vec<Vec<DVec3>> = scene
                .start_m
                .iter()
                .map(|p| {
                    (0..per_target)
                        .map(|_| {
                            *p + DVec3::new(
                                rng.random_range(-0.2..0.2),
                                rng.random_range(-0.2..0.2),
                                0.0,
                            )
                        })
                        .collect()
                })
                .collect();
            let jobs: Vec<TargetJob> = particles
                .iter()
                .zip(&models)
                .map(|(particles, models)| TargetJob::unoccluded(shape, particles, models))
                .collect();
            let evaluations: usize = jobs
                .iter()
                .map(|j| j.particles.len() * j.views.iter().flatten().count())
                .sum();
            group.throughput(Throughput::Elements(evaluations as u64));
            let id = format!("{n}p");
            group.bench_function(BenchmarkId::new(format!("cpu/{cams}cams"), &id), |b| {
                b.iter(|| {
                    let out: Vec<Vec<u32>> = jobs
                        .par_iter()
                        .map(|job| {
                            let mut out = Vec::new();
                            score::score_cpu(cameras, &segs, job, &mut out);
                            out
                        })
                        .collect();
                    black_box(out)
                })
            });
            for (name, kernel) in [("gpu", kernel.as_mut()), ("gpu-f32", kernel_f32.as_mut())] {
                let (Some(ctx), Some(kernel)) = (&gpu, kernel) else {
                    continue;
                };
                let mut out = Vec::new();
                let label = format!("{name}/{cams}cams");
                group.bench_function(BenchmarkId::new(label, &id), |b| {
                    b.iter(|| {
                        kernel
                            .score(ctx, &jobs, &mut out)
                            .expect("scoring on the GPU");
                        black_box(&out);
                    })
                });
            }
        }
    }
    group.finish();
}

/// One hypothesis's histogram cost against its box's height in pixels: the sample grid
/// stays flat, the pixel loop (the reference-model builder) grows with the area.
fn box_size(c: &mut Criterion) {
    let (w, h) = (1600u32, 1200u32);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let labels: Vec<u8> = (0..w * h)
        .map(|_| {
            if rng.random_bool(0.6) {
                rng.random_range(0..100)
            } else {
                255
            }
        })
        .collect();
    let mut seg = Segmentation {
        width_px: w,
        height_px: h,
        labels,
        integral: Vec::new(),
        shadow_px: Vec::new(),
    };
    integrate(&mut seg);
    let mut group = c.benchmark_group("histogram");
    for height in [60u32, 120, 240, 480, 960] {
        let span = Span {
            u0: 100,
            u1: 100 + height / 3,
            v0: 100,
            v1: 100 + height,
        };
        let region = Region {
            span,
            bands: [span; BANDS],
            depth_m: 3.0,
        };
        let model = Appearance::from_region(&seg, &region).unwrap();
        group.throughput(Throughput::Elements(1));
        group.bench_with_input(BenchmarkId::new("sampled", height), &region, |b, r| {
            b.iter(|| black_box(colour::bhattacharyya(&seg, r, &model, &[])))
        });
        group.bench_with_input(BenchmarkId::new("pixel-loop", height), &region, |b, r| {
            b.iter(|| black_box(Appearance::from_region(&seg, r)))
        });
    }
    group.finish();
}

/// Segmentation of one frame set, 4 cameras at 752x480, relevant columns only: the CPU
/// path (cameras in parallel, as the tracker runs it) against the GPU kernel (upload,
/// dispatch, readback of the labels). Without a GPU adapter the GPU half is skipped with a
/// printed reason, and fails under `CI=true`.
fn segment_backends(c: &mut Criterion) {
    use cuetrack::gpu::segment::{CameraInput, SegmentKernel};
    let scene = scene();
    let set = &scene.frames[0];
    let params = SegmentParams::default();
    let views = FloorViews::new(&scene.rig, params.shadow_margin_m);
    let rows = cuetrack::track::relevant_rows(&scene.rig, &PersonBox::default());
    let cameras = set.images.len();
    let mut group = c.benchmark_group("segment");
    group.throughput(Throughput::Elements(cameras as u64 * 752 * 480));
    let mut cpu = vec![Segmentation::default(); cameras];
    group.bench_function("cpu/4cams/752x480", |b| {
        b.iter(|| {
            cpu.par_iter_mut().enumerate().for_each(|(i, seg)| {
                label_pixels(
                    set.images[i].as_ref().unwrap(),
                    &scene.background.cameras[i],
                    &views.eligible[i],
                    &rows[i],
                    &params,
                    &cuetrack::segment::Light::UNCHANGED,
                    None,
                    seg,
                )
            })
        })
    });
    let Some(ctx) = gpu_context("segment/gpu") else {
        return;
    };
    let inputs: Vec<CameraInput> = (0..cameras)
        .map(|i| CameraInput {
            background: &scene.background.cameras[i],
            shadow_floor: &views.eligible[i],
            rows: &rows[i],
        })
        .collect();
    let mut kernel = SegmentKernel::new(&ctx, &inputs, &params).expect("segment kernel");
    let images: Vec<Option<&image::RgbImage>> = set.images.iter().map(|i| i.as_ref()).collect();
    let mut gpu = vec![Segmentation::default(); cameras];
    eprintln!("segment/gpu runs on {}", ctx.adapter);
    let name = "gpu/4cams/752x480";
    group.bench_function(name, |b| {
        b.iter(|| {
            kernel
                .label(&ctx, &images, &mut gpu)
                .expect("segment on the GPU")
        })
    });
    group.finish();
}

criterion_group!(benches, stages, scoring, box_size, segment_backends);
criterion_main!(benches);
