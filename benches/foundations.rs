//! Benchmarks of the foundations: box projection (the tracker's inner loop will call it
//! once per particle per camera), undistortion, CLEAR-MOT/IDF1 evaluation, and synthetic
//! rendering. `cargo bench --bench foundations -- --test` runs each once (CI smoke mode).

use std::hint::black_box;
use std::path::Path;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use cuetrack::eval::{self, TrackPoint, TrackTable};
use cuetrack::geometry::PersonBox;
use cuetrack::rig::Rig;
use cuetrack::synth::{self, Scenario};
use glam::{DVec2, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn ceiling4() -> Rig {
    Rig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("calibration/ceiling4.toml")).unwrap()
}

fn projection(c: &mut Criterion) {
    let rig = ceiling4();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut group = c.benchmark_group("project");
    for n in [500usize, 2000, 8000] {
        let bases: Vec<DVec3> = (0..n)
            .map(|_| {
                DVec3::new(
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                    0.0,
                )
            })
            .collect();
        let person = PersonBox::default();
        group.throughput(Throughput::Elements((n * rig.cameras().len()) as u64));
        group.bench_with_input(BenchmarkId::new("box/4cams", n), &bases, |b, bases| {
            b.iter(|| {
                let mut area = 0.0;
                for base in bases {
                    for cam in rig.cameras() {
                        if let Some(r) = person.project(cam, *base).clipped() {
                            area += r.area_px();
                        }
                    }
                }
                black_box(area)
            })
        });
    }
    let cam = &rig.cameras()[0];
    let pixels: Vec<DVec2> = (0..1000)
        .map(|_| DVec2::new(rng.random_range(0.0..752.0), rng.random_range(0.0..480.0)))
        .collect();
    group.throughput(Throughput::Elements(pixels.len() as u64));
    group.bench_function("undistort/1000px", |b| {
        b.iter(|| {
            pixels
                .iter()
                .map(|p| cam.pixel_to_normalized(*p).x)
                .sum::<f64>()
        })
    });
    group.finish();
}

fn evaluation(c: &mut Criterion) {
    let mut group = c.benchmark_group("eval");
    group.sample_size(10);
    for people in [8u64, 32] {
        let mut rng = ChaCha8Rng::seed_from_u64(people);
        let (mut gt, mut tr) = (TrackTable::default(), TrackTable::default());
        for frame in 0..300 {
            for id in 0..people {
                let p = DVec3::new((id % 8) as f64 + frame as f64 * 0.01, (id / 8) as f64, 0.0);
                gt.insert(frame, TrackPoint { id, position_m: p });
                if rng.random_bool(0.9) {
                    let q = p + DVec3::new(
                        rng.random_range(-0.3..0.3),
                        rng.random_range(-0.3..0.3),
                        0.0,
                    );
                    tr.insert(
                        frame,
                        TrackPoint {
                            id: id + 1000 * (frame / 100),
                            position_m: q,
                        },
                    );
                }
            }
        }
        group.throughput(Throughput::Elements(gt.len() as u64));
        group.bench_function(
            BenchmarkId::new("clear-mot+idf1/300frames", format!("{people}people")),
            |b| b.iter(|| eval::evaluate(&gt, &tr, 1.0).unwrap().mota),
        );
    }
    group.finish();
}

fn synthesis(c: &mut Criterion) {
    let mut scenario = Scenario::builtin("four-people").unwrap();
    scenario.background_frames = 0;
    let frames = 4;
    let dir = tempfile::tempdir().unwrap();
    let mut group = c.benchmark_group("synth");
    group.sample_size(10);
    group.throughput(Throughput::Elements(frames as u64 * 4));
    group.bench_function("four-people/4cams/752x480/4frames", |b| {
        b.iter(|| {
            synth::generate(&scenario, 3, frames, dir.path(), &|_| {})
                .unwrap()
                .gt_rows
        })
    });
    group.finish();
}

criterion_group!(benches, projection, evaluation, synthesis);
criterion_main!(benches);
