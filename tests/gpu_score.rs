//! The particle-scoring kernel against the CPU path (`cue::score`), per stage:
//! - regions: where the device has f64 the GPU projects as the CPU does and every region
//!   must agree; in f32 all but a rare few (an edge within ~1e-4 px of a pixel centre, at
//!   most 1%) must, and those by one pixel;
//! - histograms: on the region the GPU projected, the CPU's sampled histogram gives the
//!   same integer score (fixed-point sum, foreground and counted samples), exactly;
//! - means: the packed u32 per particle equals the CPU's exactly, for every hypothesis
//!   (against the CPU's combination of the GPU's regions, and against the CPU's own
//!   `score::hypothesis` wherever the regions agree).
//!
//! Inputs: random labels and hypotheses over cameras of odd sizes (one with lens
//! distortion, one standing inside the scene so that boxes fall behind it), boxes cut by
//! the image border, excluded spans, partial-view weights, a target with one camera, particle
//! counts that are not multiples of the workgroup; and hypotheses around the people of a
//! rendered `four-people` scene. Every test compares GPU output; without a Vulkan adapter
//! it skips outside CI and fails under `CI=true`.

mod common;

use cuetrack::cue::colour::{self, Appearance, Score};
use cuetrack::cue::score::{self, Means, TargetJob, ViewJob};
use cuetrack::geometry::{Camera, Distortion, Intrinsics, PersonBox};
use cuetrack::gpu::score::{Precision, ScoreKernel};
use cuetrack::occlusion::{self, Region, Span};
use cuetrack::segment::{LABEL_BACKGROUND, LABEL_SHADOW, LABEL_SKIPPED, Segmentation};
use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn same_region(a: &Region, b: &Region) -> bool {
    a.span == b.span && a.bands == b.bands
}

fn off_by_at_most_one(a: &Region, b: &Region) -> bool {
    let close = |x: &Span, y: &Span| {
        x.u0.abs_diff(y.u0) <= 1
            && x.u1.abs_diff(y.u1) <= 1
            && x.v0.abs_diff(y.v0) <= 1
            && x.v1.abs_diff(y.v1) <= 1
    };
    close(&a.span, &b.span) && a.bands.iter().zip(&b.bands).all(|(x, y)| close(x, y))
}

/// What a comparison saw, for the coverage assertions.
#[derive(Default, Debug)]
struct Seen {
    views: usize,
    with_region: usize,
    region_mismatch: usize,
    none_some_mismatch: usize,
    cut_by_border: usize,
    no_region: usize,
    exclusion_mattered: usize,
    particles: usize,
    exact_particles: usize,
}

/// Runs the kernel in debug mode on `jobs` and checks every stage against the CPU, in
/// every precision the device has.
fn compare(
    ctx: &cuetrack::gpu::GpuContext,
    cameras: &[Camera],
    segs: &[Option<Segmentation>],
    jobs: &[TargetJob<'_>],
) -> Seen {
    let mut precisions = vec![Precision::F32];
    if ctx.features.contains(wgpu::Features::SHADER_F64) {
        precisions.push(Precision::F64);
    } else {
        eprintln!("no SHADER_F64 on {}: f32 projection only", ctx.adapter);
    }
    let mut seen = Seen::default();
    for precision in precisions {
        seen = compare_in(ctx, cameras, segs, jobs, precision);
    }
    seen
}

fn compare_in(
    ctx: &cuetrack::gpu::GpuContext,
    cameras: &[Camera],
    segs: &[Option<Segmentation>],
    jobs: &[TargetJob<'_>],
    precision: Precision,
) -> Seen {
    let mut kernel = ScoreKernel::with_precision(ctx, cameras, precision).unwrap();
    kernel.upload_labels(ctx, segs).unwrap();
    let mut gpu = Vec::new();
    let debug = kernel.score_debug(ctx, jobs, &mut gpu).unwrap();
    let total: usize = jobs.iter().map(|j| j.particles.len()).sum();
    assert_eq!(gpu.len(), total, "one value per particle");
    assert_eq!(debug.regions.len(), total);
    let mut seen = Seen::default();
    let mut p = 0;
    for (t, job) in jobs.iter().enumerate() {
        for &position in job.particles {
            let mut on_gpu_regions = Vec::new();
            let mut all_exact = true;
            for (c, view) in job.views.iter().enumerate() {
                let Some(view) = view else { continue };
                let seg = segs[c].as_ref().unwrap();
                seen.views += 1;
                let cpu_region = occlusion::region(&cameras[c], &job.shape, position);
                let gpu_region = debug.regions[p][c];
                match (&cpu_region, &gpu_region) {
                    (Some(a), Some(b)) if !same_region(a, b) => {
                        seen.region_mismatch += 1;
                        all_exact = false;
                        assert!(
                            off_by_at_most_one(a, b),
                            "target {t} particle {position} camera {c}: cpu {a:?} gpu {b:?}"
                        );
                    }
                    (None, Some(_)) | (Some(_), None) => {
                        seen.none_some_mismatch += 1;
                        all_exact = false;
                    }
                    _ => {}
                }
                let cpu_score = match &gpu_region {
                    Some(region) => {
                        seen.with_region += 1;
                        let w = cameras[c].width_px();
                        let h = cameras[c].height_px();
                        if region.span.u0 == 0
                            || region.span.u1 == w
                            || region.span.v0 == 0
                            || region.span.v1 == h
                        {
                            seen.cut_by_border += 1;
                        }
                        let s = colour::bhattacharyya(seg, region, view.model, view.exclude);
                        if s != colour::bhattacharyya(seg, region, view.model, &[]) {
                            seen.exclusion_mattered += 1;
                        }
                        s
                    }
                    None => {
                        seen.no_region += 1;
                        Score::default()
                    }
                };
                assert_eq!(
                    debug.scores[p][c], cpu_score,
                    "target {t} particle {position} camera {c}: integer score"
                );
                on_gpu_regions.push((score::weight_q10(view.weight), cpu_score));
            }
            assert_eq!(
                Means::unpack(gpu[p]),
                Means::of(on_gpu_regions),
                "target {t} particle {position}: means"
            );
            if all_exact {
                let cpu = score::hypothesis(cameras, segs, job, position);
                assert_eq!(
                    Means::unpack(gpu[p]),
                    cpu.means,
                    "target {t} particle {position}: means against the CPU path"
                );
                seen.exact_particles += 1;
            }
            seen.particles += 1;
            p += 1;
        }
    }
    eprintln!("{:?} projection: {seen:?}", kernel.precision());
    let mismatched = seen.region_mismatch + seen.none_some_mismatch;
    match kernel.precision() {
        // The CPU's precision and order of operations: every region agrees.
        Precision::F64 => assert_eq!(mismatched, 0, "{seen:?}"),
        // An f32 edge differs from the f64 one only where it meets a pixel centre.
        Precision::F32 => assert!(
            mismatched * 100 <= seen.views,
            "more than 1% of regions differ: {seen:?}"
        ),
    }
    seen
}

fn intrinsics(w: u32, h: u32, f: f64) -> Intrinsics {
    Intrinsics {
        fx_px: f,
        fy_px: f * 1.01,
        cx_px: w as f64 / 2.0 - 3.2,
        cy_px: h as f64 / 2.0 + 1.7,
        skew_px: 0.0,
    }
}

fn random_segmentation(rng: &mut impl Rng, w: u32, h: u32) -> Segmentation {
    // Blobs of one bin on a noisy background, so that histograms are neither uniform nor
    // empty.
    let labels = (0..w * h)
        .map(|p| {
            let (u, v) = (p % w, p / w);
            let blob = ((u / 9) * 7 + (v / 13) * 3) % 100;
            match rng.random_range(0..10) {
                0..=4 => blob as u8,
                5 => rng.random_range(0..100),
                6 => LABEL_SHADOW,
                7 => LABEL_SKIPPED,
                _ => LABEL_BACKGROUND,
            }
        })
        .collect();
    Segmentation {
        width_px: w,
        height_px: h,
        labels,
        integral: Vec::new(),
        shadow_px: Vec::new(),
    }
}

fn random_model(rng: &mut impl Rng) -> Appearance {
    let raw: Vec<f32> = (0..100)
        .map(|_| {
            if rng.random_bool(0.4) {
                rng.random::<f32>()
            } else {
                0.0
            }
        })
        .collect();
    let total: f32 = raw.iter().sum::<f32>().max(1e-6);
    let mut sqrt_bins = [0f32; 100];
    for (s, r) in sqrt_bins.iter_mut().zip(&raw) {
        *s = (r / total).sqrt();
    }
    Appearance::from_sqrt_bins(sqrt_bins, 1000)
}

#[test]
fn random_hypotheses_match_the_cpu() {
    let Some(ctx) = common::gpu() else { return };
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let centre = DVec3::new(3.0, 2.0, 0.9);
    let cameras = vec![
        Camera::looking_at(
            "wide",
            752,
            480,
            intrinsics(752, 480, 520.0),
            Distortion {
                k1: -0.21,
                k2: 0.05,
                p1: 0.001,
                p2: -0.0007,
                k3: -0.004,
            },
            DVec3::new(-2.0, -3.0, 2.8),
            centre,
        ),
        // Odd sizes: neither a multiple of 4 (labels per word) nor of 64 (workgroup).
        Camera::looking_at(
            "odd",
            101,
            77,
            intrinsics(101, 77, 90.0),
            Distortion::default(),
            DVec3::new(8.0, -1.0, 3.1),
            centre,
        ),
        // Inside the scene: many hypotheses are behind it or cut by its border.
        Camera::looking_at(
            "inside",
            333,
            250,
            intrinsics(333, 250, 240.0),
            Distortion::default(),
            DVec3::new(3.2, 2.1, 1.6),
            DVec3::new(6.0, 5.0, 0.6),
        ),
    ];
    let segs: Vec<Option<Segmentation>> = cameras
        .iter()
        .map(|c| Some(random_segmentation(&mut rng, c.width_px(), c.height_px())))
        .collect();
    let models: Vec<Vec<Appearance>> = (0..6)
        .map(|_| (0..cameras.len()).map(|_| random_model(&mut rng)).collect())
        .collect();
    let particles: Vec<Vec<DVec3>> = (0..6)
        .map(|t| {
            let n = [1, 63, 200, 257, 300, 150][t];
            (0..n)
                .map(|_| {
                    DVec3::new(
                        rng.random_range(-1.0..7.0),
                        rng.random_range(-1.0..5.5),
                        rng.random_range(-0.1..0.15),
                    )
                })
                .collect()
        })
        .collect();
    let excludes: Vec<Vec<Vec<Span>>> = (0..6)
        .map(|_| {
            cameras
                .iter()
                .map(|c| {
                    (0..rng.random_range(0..4))
                        .map(|_| {
                            let u0 = rng.random_range(0..c.width_px());
                            let v0 = rng.random_range(0..c.height_px());
                            Span {
                                u0,
                                u1: (u0 + rng.random_range(5..120)).min(c.width_px()),
                                v0,
                                v1: (v0 + rng.random_range(5..200)).min(c.height_px()),
                            }
                        })
                        .collect()
                })
                .collect()
        })
        .collect();
    let shapes = [
        PersonBox::default(),
        PersonBox {
            size_x_m: 0.35,
            size_y_m: 0.25,
            height_m: 1.6,
        },
    ];
    let jobs: Vec<TargetJob> = (0..6)
        .map(|t| TargetJob {
            shape: shapes[t % 2],
            particles: &particles[t],
            views: (0..cameras.len())
                .map(|c| {
                    // Target 0 and 3 score in one camera only; the rest in a random subset,
                    // some as partial views.
                    let on = match t {
                        0 | 3 => c == 1,
                        _ => rng.random_bool(0.8),
                    };
                    on.then(|| ViewJob {
                        weight: if rng.random_bool(0.7) {
                            1.0
                        } else {
                            rng.random_range(0.15..0.7)
                        },
                        model: &models[t][c],
                        exclude: &excludes[t][c],
                    })
                })
                .collect(),
        })
        .collect();
    let seen = compare(&ctx, &cameras, &segs, &jobs);
    assert!(seen.with_region > 500, "{seen:?}");
    assert!(seen.cut_by_border > 20, "{seen:?}");
    assert!(seen.no_region > 20, "{seen:?}");
    assert!(seen.exclusion_mattered > 20, "{seen:?}");
    assert!(
        seen.exact_particles * 100 >= seen.particles * 99,
        "{seen:?}"
    );
}

#[test]
fn rendered_scene_hypotheses_match_the_cpu() {
    let Some(ctx) = common::gpu() else { return };
    let (_dir, scene) = common::synth("four-people", 6, 2);
    let rig = cuetrack::rig::Rig::load(&scene.join("rig.toml")).unwrap();
    let model =
        cuetrack::background::BackgroundModel::open(&scene.join("background"), &rig).unwrap();
    let truth = std::fs::read_to_string(scene.join("gt.csv")).unwrap();
    let mut tracker = cuetrack::track::Tracker::new(
        rig.clone(),
        model,
        cuetrack::track::TrackerConfig::default(),
        1,
    );
    let mut source = cuetrack::source::open(&scene, &rig).unwrap();
    let set = source.next_set().unwrap().unwrap();
    tracker.segment_only(&set);
    let segs = tracker.segmentations().to_vec();
    // Ground-truth positions of the first frame (frame,id,x,y[,z]).
    let people: Vec<DVec3> = truth
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f.first()? == &set.index.to_string())
                .then(|| DVec3::new(f[2].parse().unwrap(), f[3].parse().unwrap(), 0.0))
        })
        .collect();
    assert_eq!(people.len(), 4, "four people in the first frame");
    let shape = PersonBox::default();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let models: Vec<Vec<Option<Appearance>>> = people
        .iter()
        .map(|p| {
            rig.cameras()
                .iter()
                .zip(&segs)
                .map(|(c, s)| {
                    Appearance::from_region(s.as_ref()?, &occlusion::region(c, &shape, *p)?)
                })
                .collect()
        })
        .collect();
    let particles: Vec<Vec<DVec3>> = people
        .iter()
        .map(|p| {
            (0..500)
                .map(|_| {
                    *p + DVec3::new(
                        rng.random_range(-0.3..0.3),
                        rng.random_range(-0.3..0.3),
                        rng.random_range(-0.05..0.05),
                    )
                })
                .collect()
        })
        .collect();
    let jobs: Vec<TargetJob> = (0..people.len())
        .map(|t| TargetJob::unoccluded(shape, &particles[t], &models[t]))
        .collect();
    assert!(jobs.iter().all(|j| j.views.iter().flatten().count() >= 2));
    let seen = compare(&ctx, rig.cameras(), &segs, &jobs);
    assert!(seen.with_region >= 4 * 500 * 2, "{seen:?}");
}
