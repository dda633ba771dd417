//! Benchmarks of the cues beyond colour: each cue's feature images for one 752x480 camera
//! (the stage a frame set pays per camera) on the CPU and, for the cues with kernels
//! (edges, motion), on the GPU (`cue-prepare/gpu/...`: upload, segmentation, grey levels
//! and the cue's feature passes, to the queue's completion); and one hypothesis's score as
//! its box grows on the CPU (flat: integral images and a fixed point grid). `cargo bench
//! --bench cue_costs -- --test` runs each once (CI smoke mode).

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use cuetrack::cue::{CueConfig, CueName};
use cuetrack::features::CameraFrames;
use cuetrack::occlusion::{BANDS, Region, Span};
use cuetrack::segment::Segmentation;
use image::RgbImage;

const W: u32 = 752;
const H: u32 = 480;

/// A textured frame, shifted by `dx` pixels (so that consecutive frames have motion).
fn frame(dx: u32) -> RgbImage {
    RgbImage::from_fn(W, H, |u, v| {
        let x = u + dx;
        let g = (128.0 + 60.0 * ((x as f32) * 0.21).sin() * ((v as f32) * 0.17).cos()) as u8;
        image::Rgb([g, g.wrapping_add(20), g / 2])
    })
}

fn frames() -> Vec<Option<CameraFrames>> {
    let mut f = CameraFrames::first(&frame(0));
    f.advance(&frame(3));
    vec![Some(f)]
}

fn region(width: u32, height: u32) -> Region {
    let (u0, v0) = (200, 40);
    let span = Span {
        u0,
        u1: u0 + width,
        v0,
        v1: v0 + height,
    };
    let h = height / BANDS as u32;
    let bands = std::array::from_fn(|i| Span {
        v0: v0 + height - (i as u32 + 1) * h,
        v1: v0 + height - i as u32 * h,
        ..span
    });
    Region {
        span,
        bands,
        depth_m: 3.0,
    }
}

fn all_cues() -> CueConfig {
    CueConfig {
        enabled: CueName::ALL.to_vec(),
        ..CueConfig::default()
    }
}

fn prepare(c: &mut Criterion) {
    let frames = frames();
    let mut group = c.benchmark_group("cue-prepare");
    group.throughput(Throughput::Elements((W * H) as u64));
    for mut cue in all_cues().build(1) {
        let id = format!("cpu/{}/752x480", cue.name());
        group.bench_function(&id, |b| b.iter(|| cue.prepare(black_box(&frames))));
    }
    group.finish();
}

fn box_size(c: &mut Criterion) {
    let frames = frames();
    let seg = Segmentation {
        width_px: W,
        height_px: H,
        labels: vec![7; (W * H) as usize],
        integral: Vec::new(),
        shadow_px: Vec::new(),
    };
    let mut group = c.benchmark_group("cue-hypothesis");
    group.throughput(Throughput::Elements(1));
    for mut cue in all_cues().build(1) {
        cue.prepare(&frames);
        let f = frames[0].as_ref().unwrap();
        for (w, h) in [(20u32, 80u32), (60, 240), (120, 400)] {
            let r = region(w, h);
            let model = cue.model(0, &r, &seg);
            let Some(reference) = cue.reference(0, f, &r, &seg, model.as_ref()) else {
                continue;
            };
            let shifted = region(w, h);
            let id = BenchmarkId::new(format!("cpu/{}", cue.name()), format!("{w}x{h}px"));
            group.bench_function(id, |b| {
                b.iter(|| cue.score(0, black_box(&shifted), black_box(&reference)))
            });
        }
    }
    group.finish();
}

/// The GPU side of `cue-prepare`: the frame's upload and segmentation, the frame state's
/// grey levels and each cue kernel's feature passes for the same camera, timed to the
/// queue's completion. Skips (with a message) without an f64-capable adapter.
fn prepare_gpu(c: &mut Criterion) {
    use cuetrack::background::CameraBackground;
    use cuetrack::geometry::{Camera, Distortion, Intrinsics};
    use cuetrack::gpu::cues::{CueLayouts, GpuCue};
    use cuetrack::gpu::edges::EdgesKernel;
    use cuetrack::gpu::features::FeatureKernel;
    use cuetrack::gpu::motion::MotionKernel;
    use cuetrack::gpu::score::ScoreKernel;
    use cuetrack::gpu::segment::{CameraInput, SegmentKernel};
    let ctx = match cuetrack::gpu::shared_context() {
        Ok(ctx) if ctx.features.contains(wgpu::Features::SHADER_F64) => ctx,
        Ok(ctx) => {
            eprintln!(
                "cue-prepare/gpu skipped: {} has no f64 in shaders",
                ctx.adapter
            );
            return;
        }
        Err(e) => {
            eprintln!("cue-prepare/gpu skipped: {e}");
            return;
        }
    };
    let camera = Camera::looking_at(
        "bench",
        W,
        H,
        Intrinsics {
            fx_px: 500.0,
            fy_px: 500.0,
            cx_px: W as f64 / 2.0,
            cy_px: H as f64 / 2.0,
            skew_px: 0.0,
        },
        Distortion::default(),
        glam::DVec3::new(-3.0, -3.0, 2.5),
        glam::DVec3::new(2.0, 2.0, 0.9),
    );
    let n = (W * H) as usize;
    let background = CameraBackground {
        camera: "bench".into(),
        width_px: W,
        height_px: H,
        mean: vec![100; n * 3],
        spread: vec![8; n],
    };
    let input = CameraInput {
        background: &background,
        shadow_floor: &[],
        rows: &[],
    };
    let params = cuetrack::segment::SegmentParams::default();
    let mut segment = SegmentKernel::new(&ctx, &[input], &params).expect("segment kernel");
    let score = ScoreKernel::new(&ctx, std::slice::from_ref(&camera)).expect("score kernel");
    let mut features = FeatureKernel::new(&ctx, &segment).expect("feature kernel");
    let layouts = CueLayouts::new(&ctx.device);
    let mut edges = EdgesKernel::new(&ctx, &layouts, &features).expect("edges kernel");
    let mut motion =
        MotionKernel::new(&ctx, &layouts, &features, &Default::default()).expect("motion kernel");
    let images = [frame(0), frame(3)];
    let mut segs = vec![Segmentation::default()];
    let mut group = c.benchmark_group("cue-prepare");
    group.throughput(Throughput::Elements((W * H) as u64));
    for name in ["edges", "motion"] {
        group.bench_function(format!("gpu/{name}/{W}x{H}"), |b| {
            b.iter_custom(|iterations| {
                let start = std::time::Instant::now();
                for i in 0..iterations {
                    segment
                        .label(&ctx, &[Some(&images[i as usize % 2])], &mut segs)
                        .expect("segmentation");
                    let mut encoder = ctx.device.create_command_encoder(&Default::default());
                    features
                        .encode(&ctx, &mut encoder, &[true])
                        .expect("frame state");
                    let cue: &mut dyn GpuCue = if name == "edges" {
                        &mut edges
                    } else {
                        &mut motion
                    };
                    cue.encode_features(&ctx, &mut encoder, &score.hypotheses(), &features)
                        .expect("feature passes");
                    ctx.queue.submit([encoder.finish()]);
                    ctx.device
                        .poll(wgpu::PollType::Wait {
                            submission_index: None,
                            timeout: None,
                        })
                        .expect("queue");
                }
                start.elapsed()
            })
        });
    }
    group.finish();
}

criterion_group!(benches, prepare, prepare_gpu, box_size);
criterion_main!(benches);
