//! Benchmarks of the cues beyond colour on the CPU: each cue's feature images for one
//! 752x480 camera (the stage a frame set pays per camera), and one hypothesis's score as
//! its box grows (flat: integral images and a fixed point grid). The cues have no GPU
//! kernels yet, so there is no GPU side to compare. `cargo bench --bench cue_costs -- --test`
//! runs each once (CI smoke mode).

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

criterion_group!(benches, prepare, box_size);
criterion_main!(benches);
