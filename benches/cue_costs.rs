//! Benchmarks of the cues beyond colour: each cue's feature images for one 752x480 camera
//! (the stage a frame set pays per camera) on the CPU and, for the cues with kernels
//! (edges, motion), on the GPU (`cue-prepare/gpu/...`: upload, segmentation, grey levels
//! and the cue's feature passes, to the queue's completion); and the score of hypotheses
//! as their box grows: one at a time on the CPU, 2000 per submission on the GPU (colour
//! alone, then colour with each cue: the difference is the cue's). Flat in the box size
//! by design (integral images, a fixed point grid). `cargo bench --bench cue_costs --
//! --test` runs each once (CI smoke mode).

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
            let Some(reference) = cue.reference(&cuetrack::cue::ReferenceAt {
                camera: 0,
                frames: Some(f),
                region: &r,
                seg: &seg,
                model: model.as_ref(),
            }) else {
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

/// The GPU kernels for one camera, with the frame state of two frames on them.
struct GpuRig {
    ctx: std::sync::Arc<cuetrack::gpu::GpuContext>,
    camera: cuetrack::geometry::Camera,
    segment: cuetrack::gpu::segment::SegmentKernel,
    score: cuetrack::gpu::score::ScoreKernel,
    features: cuetrack::gpu::features::FeatureKernel,
    cues: Vec<Box<dyn cuetrack::gpu::cues::GpuCue>>,
    segs: Vec<Segmentation>,
    images: [RgbImage; 2],
}

/// The GPU context with f64, or `None` (said why on stderr: the GPU benches skip).
fn gpu_context(what: &str) -> Option<std::sync::Arc<cuetrack::gpu::GpuContext>> {
    match cuetrack::gpu::shared_context() {
        Ok(ctx)
            if ctx
                .features
                .contains(wgpu::Features::SHADER_F64 | wgpu::Features::SHADER_INT64) =>
        {
            Some(ctx)
        }
        Ok(ctx) => {
            eprintln!(
                "{what} skipped: {} lacks f64 or 64-bit integers in shaders",
                ctx.adapter
            );
            None
        }
        Err(e) => {
            eprintln!("{what} skipped: {e}");
            None
        }
    }
}

impl GpuRig {
    /// A camera `distance_m` in front of a person standing at the origin, looking at them
    /// level (a box of about `900 / distance_m` pixels in height).
    fn new(ctx: std::sync::Arc<cuetrack::gpu::GpuContext>, distance_m: f64) -> GpuRig {
        use cuetrack::background::CameraBackground;
        use cuetrack::geometry::{Camera, Distortion, Intrinsics};
        use cuetrack::gpu::cues::CueLayouts;
        use cuetrack::gpu::segment::{CameraInput, SegmentKernel};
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
            glam::DVec3::new(-distance_m, 0.0, 0.9),
            glam::DVec3::new(0.0, 0.0, 0.9),
        );
        let n = (W * H) as usize;
        let background = CameraBackground {
            camera: "bench".into(),
            width_px: W,
            height_px: H,
            mean: vec![20; n * 3],
            spread: vec![8; n],
        };
        let input = CameraInput {
            background: &background,
            shadow_floor: &[],
            rows: &[],
        };
        let params = cuetrack::segment::SegmentParams::default();
        let segment = SegmentKernel::new(&ctx, &[input], &params).expect("segment kernel");
        let score = cuetrack::gpu::score::ScoreKernel::new(&ctx, std::slice::from_ref(&camera))
            .expect("score kernel");
        let features = cuetrack::gpu::features::FeatureKernel::new(&ctx, &segment, true)
            .expect("feature kernel");
        let layouts = CueLayouts::new(&ctx.device);
        let cues: Vec<Box<dyn cuetrack::gpu::cues::GpuCue>> = vec![
            Box::new(
                cuetrack::gpu::edges::EdgesKernel::new(&ctx, &layouts, &features)
                    .expect("edges kernel"),
            ),
            Box::new(
                cuetrack::gpu::motion::MotionKernel::new(
                    &ctx,
                    &layouts,
                    &features,
                    &Default::default(),
                )
                .expect("motion kernel"),
            ),
            Box::new(
                cuetrack::gpu::flow::FlowKernel::new(
                    &ctx,
                    &layouts,
                    &features,
                    &Default::default(),
                )
                .expect("flow kernel")
                .expect("the device has 64-bit integers and the default tolerance fits"),
            ),
        ];
        GpuRig {
            ctx,
            camera,
            segment,
            score,
            features,
            cues,
            segs: vec![Segmentation::default()],
            images: [frame(0), frame(3)],
        }
    }

    /// Frame `i`'s upload, segmentation, frame state and the feature passes of cue `k`
    /// (all cues: `None`), to the queue's completion.
    fn prepare(&mut self, i: usize, k: Option<usize>) {
        let ctx = &self.ctx;
        self.segment
            .label(ctx, &[Some(&self.images[i % 2])], &mut self.segs)
            .expect("segmentation");
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        self.features
            .encode(ctx, &mut encoder, &[true])
            .expect("frame state");
        let hypotheses = self.score.hypotheses();
        let at = cuetrack::gpu::cues::Submission {
            ctx,
            hypotheses: &hypotheses,
            features: &self.features,
        };
        for (q, cue) in self.cues.iter_mut().enumerate() {
            if k.is_none_or(|k| k == q) {
                cue.encode_features(&at, &mut encoder)
                    .expect("feature passes");
            }
        }
        ctx.queue.submit([encoder.finish()]);
        ctx.device
            .poll(wgpu::PollType::Wait {
                submission_index: None,
                timeout: None,
            })
            .expect("queue");
    }
}

/// The GPU side of `cue-prepare`: the frame's upload and segmentation, the frame state's
/// grey levels and each cue kernel's feature passes for the same camera, timed to the
/// queue's completion. Skips (with a message) without an f64-capable adapter.
fn prepare_gpu(c: &mut Criterion) {
    let Some(ctx) = gpu_context("cue-prepare/gpu") else {
        return;
    };
    let mut rig = GpuRig::new(ctx, 4.0);
    let mut group = c.benchmark_group("cue-prepare");
    group.throughput(Throughput::Elements((W * H) as u64));
    for (k, name) in ["edges", "motion"].into_iter().enumerate() {
        group.bench_function(format!("gpu/{name}/{W}x{H}"), |b| {
            b.iter_custom(|iterations| {
                let start = std::time::Instant::now();
                for i in 0..iterations {
                    rig.prepare(i as usize, Some(k));
                }
                start.elapsed()
            })
        });
    }
    group.finish();
}

/// The GPU side of `cue-hypothesis`: 2000 hypotheses of one target scored by the colour
/// kernel alone, and by the colour kernel with one cue kernel in the same submission, with
/// the camera at three distances (boxes of about 80, 240 and 400 pixels in height). The
/// cue's own cost is the difference; it should not grow with the box.
fn box_size_gpu(c: &mut Criterion) {
    use cuetrack::cue::colour::Appearance;
    use cuetrack::cue::score::{TargetJob, ViewJob};
    use cuetrack::geometry::PersonBox;
    use cuetrack::gpu::cues::{CueViewInput, GpuCue};
    use rand::{Rng, SeedableRng};
    let Some(ctx) = gpu_context("cue-hypothesis/gpu") else {
        return;
    };
    const PARTICLES: usize = 2000;
    let mut group = c.benchmark_group("cue-hypothesis");
    group.throughput(Throughput::Elements(PARTICLES as u64));
    let mut cpu_cues = all_cues().build(1);
    for (distance_m, label) in [(11.25, "80px"), (3.75, "240px"), (2.25, "400px")] {
        let mut rig = GpuRig::new(ctx.clone(), distance_m);
        rig.prepare(0, None);
        rig.prepare(1, None);
        // The CPU cues on the same frames, for the references.
        let mut frames = vec![Some(CameraFrames::first(&rig.images[0]))];
        if let Some(f) = frames[0].as_mut() {
            f.advance(&rig.images[1]);
        }
        let shape = PersonBox::default();
        let Some(region) = cuetrack::occlusion::region(&rig.camera, &shape, glam::DVec3::ZERO)
        else {
            continue;
        };
        let seg = rig.segs[0].clone();
        rig.score
            .upload_labels(&ctx, &[Some(seg.clone())])
            .expect("labels");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let particles: Vec<glam::DVec3> = (0..PARTICLES)
            .map(|_| {
                glam::DVec3::new(
                    rng.random_range(-0.2..0.2),
                    rng.random_range(-0.2..0.2),
                    0.0,
                )
            })
            .collect();
        let appearance = Appearance::from_sqrt_bins([0.1; 100], 1000);
        let exclude = Vec::new();
        let jobs = [TargetJob {
            shape,
            particles: &particles,
            views: vec![Some(ViewJob {
                weight: 1.0,
                model: &appearance,
                exclude: &exclude,
            })],
        }];
        let mut out = Vec::new();
        group.bench_function(BenchmarkId::new("gpu/colour-only", label), |b| {
            b.iter(|| rig.score.score(&ctx, &jobs, &mut out).expect("scoring"))
        });
        for (k, cue) in cpu_cues.iter_mut().enumerate() {
            cue.prepare(&frames);
            let model = cue.model(0, &region, &seg);
            let Some(data) = rig.cues[k].view_data(&region, model.as_ref()) else {
                continue;
            };
            let job = vec![vec![Some(CueViewInput {
                weight_q10: 1024,
                data,
            })]];
            rig.cues[k].stage(&job, 1).expect("cue stage");
            let name = format!("gpu/colour+{}", cue.name());
            let GpuRig {
                score,
                cues,
                features,
                ..
            } = &mut rig;
            group.bench_function(BenchmarkId::new(name, label), |b| {
                b.iter(|| {
                    let mut one: Vec<&mut dyn GpuCue> = vec![cues[k].as_mut()];
                    score
                        .score_with_cues(&ctx, &jobs, &mut out, &mut one, features)
                        .expect("scoring")
                })
            });
        }
    }
    group.finish();
}

/// The online rating of all four cues on four 752x480 cameras: one camera's thumbnail, the
/// flow cue's quality grid, a frame set between ratings (the thumbnails and V histograms
/// every frame set pays) and a rating frame set (features and the four built-in SVMs per
/// camera as well).
fn rating(c: &mut Criterion) {
    use cuetrack::rating::{Rater, RatingParams, load_models};
    let images: Vec<Option<RgbImage>> = (0..4).map(|k| Some(frame(k * 3))).collect();
    let state: Vec<Option<CameraFrames>> = (0..4).flat_map(|_| frames()).collect();
    let mut group = c.benchmark_group("rating");
    let rater = || {
        let models = load_models(&CueName::ALL, None).expect("the built-in models load");
        Rater::new(RatingParams::default(), CueName::ALL.to_vec(), models, 4)
    };
    group.bench_function("cpu/thumb/752x480", |b| {
        b.iter(|| cuetrack::rating::features::Thumb::of(black_box(images[0].as_ref().unwrap())))
    });
    group.bench_function("cpu/flow-grid/752x480", |b| {
        b.iter(|| cuetrack::cue::flow::quality_of(black_box(state[0].as_ref())))
    });
    let mut between = rater();
    between.observe(0, &images, &state);
    group.bench_function("cpu/between-ratings/4x752x480", |b| {
        b.iter(|| between.observe(black_box(1), &images, &state))
    });
    let mut rating = rater();
    group.bench_function("cpu/rating/4x752x480", |b| {
        b.iter(|| rating.observe(black_box(0), &images, &state))
    });
    group.finish();
}

criterion_group!(
    benches,
    prepare,
    prepare_gpu,
    box_size,
    box_size_gpu,
    rating
);
criterion_main!(benches);
