//! The kernels of the cues beyond colour against their CPU twins, exactly (integers, or
//! f64 holding integers): the level-1 grey levels of the frame state, the edge cue's
//! gradient pixels and integral histogram, the motion history and its integral image over
//! a run of frames (one with a camera missing), and every hypothesis's mean score per cue
//! (edges, motion, flow), with the motion cue's evidence test deciding which views judge,
//! and every flow point the kernel tracked (Lucas-Kanade on the GPU) against the CPU's.
//!
//! Inputs: textured random frames at odd sizes (neither a multiple of 2, 4 nor 64), a
//! moving blob so that motion has something to see, hypotheses around two targets, boxes
//! cut by the border. The cue kernels need f64 and the flow kernel 64-bit integers: on a
//! device without them it skips outside CI and fails under `CI=true`, as it does without a
//! Vulkan adapter.

mod common;

use cuetrack::background::CameraBackground;
use cuetrack::cue::colour::Appearance;
use cuetrack::cue::edges::{self, Edges, EdgesParams};
use cuetrack::cue::flow::{self, Flow, FlowParams};
use cuetrack::cue::motion::{Motion, MotionParams};
use cuetrack::cue::score::{TargetJob, ViewJob};
use cuetrack::cue::{Cue, Model, Reference};
use cuetrack::features::CameraFrames;
use cuetrack::geometry::{Camera, Distortion, Intrinsics, PersonBox};
use cuetrack::gpu::cues::{CueLayouts, CueViewInput, GpuCue};
use cuetrack::gpu::edges::EdgesKernel;
use cuetrack::gpu::features::FeatureKernel;
use cuetrack::gpu::flow::FlowKernel;
use cuetrack::gpu::motion::MotionKernel;
use cuetrack::gpu::read_u32;
use cuetrack::gpu::score::ScoreKernel;
use cuetrack::gpu::segment::{CameraInput, SegmentKernel};
use cuetrack::occlusion;
use cuetrack::segment::{SegmentParams, Segmentation};
use glam::DVec3;
use image::RgbImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn intrinsics(w: u32, h: u32, f: f64) -> Intrinsics {
    Intrinsics {
        fx_px: f,
        fy_px: f * 1.01,
        cx_px: w as f64 / 2.0 - 3.2,
        cy_px: h as f64 / 2.0 + 1.7,
        skew_px: 0.0,
    }
}

/// A textured frame: stripes and noise, a bright blob at `blob_u` that moves between
/// frames.
fn frame(rng: &mut impl Rng, w: u32, h: u32, blob_u: u32) -> RgbImage {
    RgbImage::from_fn(w, h, |u, v| {
        let base = ((u * 7 + v * 3) % 40 + 60) as u8;
        let blob = u.abs_diff(blob_u) < w / 6 && v > h / 4;
        let value = if blob {
            180u8.saturating_add(((u / 3 + v / 4) % 3 * 20) as u8)
        } else {
            base
        };
        let n = rng.random_range(0..6u8);
        image::Rgb([value.saturating_add(n), value / 2 + n, 255 - value])
    })
}

/// A CPU cue, its references per camera, and the GPU's means for the same particles.
type CueCheck<'a> = (&'a dyn Cue, &'a Vec<Option<Reference>>, &'a [u32]);

fn split(all: &[u32], first: u32, n: usize) -> &[u32] {
    &all[first as usize..first as usize + n]
}

/// Equal, or a failure naming how many entries differ and the first.
fn same(gpu: &[u32], cpu: &[u32], what: String) {
    assert_eq!(gpu.len(), cpu.len(), "{what}: lengths");
    let diff: Vec<usize> = (0..gpu.len()).filter(|&i| gpu[i] != cpu[i]).collect();
    assert!(
        diff.is_empty(),
        "{what}: {} of {} differ; first at {} (gpu {}, cpu {})",
        diff.len(),
        gpu.len(),
        diff[0],
        gpu[diff[0]],
        cpu[diff[0]]
    );
}

#[test]
fn feature_images_and_hypothesis_scores_match_the_cpu() {
    let Some(ctx) = common::gpu() else { return };
    if !ctx
        .features
        .contains(wgpu::Features::SHADER_F64 | wgpu::Features::SHADER_INT64)
    {
        common::skip_or_fail(
            "the cue kernels need SHADER_F64 and SHADER_INT64, which this device lacks",
        );
        return;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let centre = DVec3::new(3.0, 2.0, 0.9);
    let cameras = vec![
        Camera::looking_at(
            "odd",
            203,
            131,
            intrinsics(203, 131, 150.0),
            Distortion {
                k1: -0.1,
                ..Default::default()
            },
            DVec3::new(-2.0, -3.0, 2.8),
            centre,
        ),
        Camera::looking_at(
            "small",
            151,
            97,
            intrinsics(151, 97, 110.0),
            Distortion::default(),
            DVec3::new(7.0, 6.0, 2.5),
            centre,
        ),
    ];
    let backgrounds: Vec<CameraBackground> = cameras
        .iter()
        .map(|c| {
            let n = (c.width_px() * c.height_px()) as usize;
            CameraBackground {
                camera: c.name().to_string(),
                width_px: c.width_px(),
                height_px: c.height_px(),
                mean: vec![90; n * 3],
                spread: vec![8; n],
            }
        })
        .collect();
    let inputs: Vec<CameraInput> = backgrounds
        .iter()
        .map(|b| CameraInput {
            background: b,
            shadow_floor: &[],
            rows: &[],
        })
        .collect();
    let seg_params = SegmentParams::default();
    let mut segment = SegmentKernel::new(&ctx, &inputs, &seg_params).unwrap();
    let mut score = ScoreKernel::new(&ctx, &cameras).unwrap();
    let mut features = FeatureKernel::new(&ctx, &segment, true).unwrap();
    let layouts = CueLayouts::new(&ctx.device);
    let motion_params = MotionParams::default();
    let mut edges_gpu = EdgesKernel::new(&ctx, &layouts, &features).unwrap();
    let mut motion_gpu = MotionKernel::new(&ctx, &layouts, &features, &motion_params).unwrap();
    let mut flow_gpu = FlowKernel::new(&ctx, &layouts, &features, &FlowParams::default())
        .unwrap()
        .expect("the default tolerance fits the flow kernel");
    let mut compared_points = 0;
    let mut kept_points = 0;
    let flow_cpu = Flow::new(FlowParams::default(), cameras.len());
    let mut judged_flow_views = 0;
    let mut edges_cpu = Edges::new(EdgesParams::default(), cameras.len());
    let mut motion_cpu = Motion::new(motion_params, cameras.len());
    let mut frames: Vec<Option<CameraFrames>> = vec![None; cameras.len()];
    let mut segs = vec![Segmentation::default(); cameras.len()];
    let shape = PersonBox::default();

    let mut scored_particles = 0;
    let mut judged_motion_views = 0;
    let mut silent_motion_views = 0;
    // Frame 3 misses camera 1: its history restarts.
    for step in 0..6u32 {
        let images: Vec<Option<RgbImage>> = cameras
            .iter()
            .enumerate()
            .map(|(c, cam)| {
                (step != 3 || c == 0).then(|| {
                    frame(
                        &mut rng,
                        cam.width_px(),
                        cam.height_px(),
                        30 + step * 6 + c as u32 * 9,
                    )
                })
            })
            .collect();
        let views: Vec<Option<&RgbImage>> = images.iter().map(Option::as_ref).collect();
        segment.label(&ctx, &views, &mut segs).unwrap();
        let delivered: Vec<bool> = images.iter().map(Option::is_some).collect();
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        features.encode(&ctx, &mut encoder, &delivered).unwrap();
        let hyp = score.hypotheses();
        let submission = cuetrack::gpu::cues::Submission {
            ctx: &ctx,
            hypotheses: &hyp,
            features: &features,
        };
        edges_gpu
            .encode_features(&submission, &mut encoder)
            .unwrap();
        motion_gpu
            .encode_features(&submission, &mut encoder)
            .unwrap();
        ctx.queue.submit([encoder.finish()]);

        cuetrack::features::advance_all(&mut frames, &images);
        edges_cpu.prepare(&frames);
        motion_cpu.prepare(&frames);

        let grey = read_u32(&ctx, features.current()).unwrap();
        let (edge_pixels, edge_integral) = edges_gpu.buffers();
        let (edge_pixels, edge_integral) = (
            read_u32(&ctx, edge_pixels).unwrap(),
            read_u32(&ctx, edge_integral).unwrap(),
        );
        let (history, motion_integral) = motion_gpu.buffers();
        let (history, motion_integral) = (
            read_u32(&ctx, history).unwrap(),
            read_u32(&ctx, motion_integral).unwrap(),
        );
        let full = read_u32(&ctx, features.full_current()).unwrap();
        for (c, f) in features.cameras().iter().enumerate() {
            let Some(state) = &frames[c] else { continue };
            let n = (f.width * f.height) as usize;
            let level0 = &state.current.levels[0];
            let packed: Vec<u32> = level0
                .pixels
                .chunks(4)
                .map(|b| {
                    b.iter()
                        .enumerate()
                        .fold(0, |w, (k, &g)| w | (g as u32) << (8 * k))
                })
                .collect();
            same(
                split(&full, f.full_first, packed.len()),
                &packed,
                format!("step {step} camera {c}: level-0 grey"),
            );
            let level = &state.current.levels[1];
            assert_eq!((level.width_px, level.height_px), (f.width, f.height));
            let cpu_grey: Vec<u32> = level.pixels.iter().map(|&g| g as u32).collect();
            same(
                split(&grey, f.pixel_first, n),
                &cpu_grey,
                format!("step {step} camera {c}: grey"),
            );
            let e = edges_cpu.image(c).unwrap();
            let cpu_pixels: Vec<u32> = e
                .orientation
                .iter()
                .zip(&e.magnitude)
                .map(|(&o, &m)| (o as u32) << 16 | m as u32)
                .collect();
            same(
                split(&edge_pixels, f.pixel_first, n),
                &cpu_pixels,
                format!("step {step} camera {c}: gradient pixels"),
            );
            let entries = ((f.width + 1) * (f.height + 1)) as usize;
            same(
                split(
                    &edge_integral,
                    f.integral_first * edges::ORIENTATIONS as u32,
                    entries * edges::ORIENTATIONS,
                ),
                &e.integral,
                format!("step {step} camera {c}: integral histogram"),
            );
            let m = motion_cpu.image(c).unwrap();
            let cpu_history: Vec<u32> = m.history.iter().map(|&h| h as u32).collect();
            same(
                split(&history, f.pixel_first, n),
                &cpu_history,
                format!("step {step} camera {c}: motion history"),
            );
            same(
                split(&motion_integral, f.integral_first, entries),
                &m.integral,
                format!("step {step} camera {c}: motion integral"),
            );
        }
        if step < 2 {
            continue;
        }

        // Hypotheses around two targets, scored by every cue on both sides.
        let seg_views: Vec<Option<Segmentation>> = images
            .iter()
            .zip(&segs)
            .map(|(i, s)| i.as_ref().map(|_| s.clone()))
            .collect();
        score.upload_labels(&ctx, &seg_views).unwrap();
        let estimates = [DVec3::new(2.7, 2.2, 0.0), DVec3::new(3.6, 1.5, 0.0)];
        let particles: Vec<Vec<DVec3>> = estimates
            .iter()
            .map(|e| {
                (0..97)
                    .map(|_| {
                        *e + DVec3::new(
                            rng.random_range(-0.6..0.6),
                            rng.random_range(-0.6..0.6),
                            rng.random_range(-0.05..0.05),
                        )
                    })
                    .collect()
            })
            .collect();
        let appearance = Appearance::from_sqrt_bins([0.1; 100], 1000);
        let excluded = Vec::new();
        let mut jobs = Vec::new();
        let mut edge_jobs = Vec::new();
        let mut motion_jobs = Vec::new();
        let mut flow_jobs = Vec::new();
        let mut cpu_means = Vec::new();
        // Per view (target-major): the CPU's tracked place of each grid point.
        let mut flow_expected: Vec<Option<Vec<[i32; 2]>>> = Vec::new();
        let max_fb = flow::max_fb_q8(&FlowParams::default());
        for (t, e) in estimates.iter().enumerate() {
            let mut edge_refs = Vec::new();
            let mut motion_refs = Vec::new();
            let mut flow_refs = Vec::new();
            let mut edge_job = Vec::new();
            let mut motion_job = Vec::new();
            let mut flow_job = Vec::new();
            for (c, cam) in cameras.iter().enumerate() {
                let region = occlusion::region(cam, &shape, *e);
                let state = frames[c].as_ref();
                let (Some(region), Some(state), Some(seg)) = (region, state, &seg_views[c]) else {
                    edge_refs.push(None);
                    motion_refs.push(None);
                    flow_refs.push(None);
                    flow_expected.push(None);
                    edge_job.push(None);
                    motion_job.push(None);
                    flow_job.push(None);
                    continue;
                };
                let f: Option<Reference> = flow_cpu.reference(&at(c, state, &region, seg, None));
                judged_flow_views += f.is_some() as usize;
                let start = flow_gpu.view_data(&region, None);
                // Where the CPU tracks each grid point (LOST: lost, or not on the person).
                let lost = [flow::LOST, flow::LOST];
                flow_expected.push(start.as_ref().map(|points| {
                    points
                        .chunks_exact(4)
                        .map(|p| match &state.previous {
                            Some(previous) => flow::track(previous, &state.current, seg, p, max_fb)
                                .map_or(lost, |(x, y)| [x, y]),
                            None => lost,
                        })
                        .collect::<Vec<_>>()
                }));
                flow_job.push(start.map(|data| CueViewInput {
                    weight_q10: 1024,
                    data,
                }));
                flow_refs.push(f);
                let model: Option<Model> = edges_cpu.model(c, &region, seg);
                edge_refs.push(edges_cpu.reference(&at(c, state, &region, seg, model.as_ref())));
                edge_job.push(edges_gpu.view_data(&region, model.as_ref()).map(|data| {
                    CueViewInput {
                        weight_q10: 1024,
                        data,
                    }
                }));
                let r: Option<Reference> = motion_cpu.reference(&at(c, state, &region, seg, None));
                judged_motion_views += r.is_some() as usize;
                silent_motion_views += r.is_none() as usize;
                motion_refs.push(r);
                motion_job.push(
                    motion_gpu
                        .view_data(&region, None)
                        .map(|data| CueViewInput {
                            weight_q10: 1024,
                            data,
                        }),
                );
            }
            cpu_means.push((edge_refs, motion_refs, flow_refs));
            edge_jobs.push(edge_job);
            motion_jobs.push(motion_job);
            flow_jobs.push(flow_job);
            jobs.push(t);
        }
        let target_jobs: Vec<TargetJob> = jobs
            .iter()
            .map(|&t| TargetJob {
                shape,
                particles: &particles[t],
                views: (0..cameras.len())
                    .map(|c| {
                        seg_views[c].as_ref().map(|_| ViewJob {
                            weight: 1.0,
                            model: &appearance,
                            exclude: &excluded,
                        })
                    })
                    .collect(),
            })
            .collect();
        edges_gpu.stage(&edge_jobs, cameras.len()).unwrap();
        motion_gpu.stage(&motion_jobs, cameras.len()).unwrap();
        flow_gpu.stage(&flow_jobs, cameras.len()).unwrap();
        let mut colour = Vec::new();
        {
            let mut cues: Vec<&mut dyn GpuCue> =
                vec![&mut edges_gpu, &mut motion_gpu, &mut flow_gpu];
            score
                .score_with_cues(&ctx, &target_jobs, &mut colour, &mut cues, &features)
                .unwrap();
        }
        let tracked = read_u32(&ctx, flow_gpu.tracked()).unwrap();
        for (v, expected) in flow_expected.iter().enumerate() {
            let Some(expected) = expected else { continue };
            for (k, want) in expected.iter().enumerate() {
                let at = 4 * (v * flow::POINTS as usize + k);
                let got = [tracked[at + 2] as i32, tracked[at + 3] as i32];
                assert_eq!(got, *want, "step {step} view {v} point {k}: tracked place");
                compared_points += 1;
                kept_points += (want[0] != flow::LOST) as usize;
            }
        }
        let mut at = 0;
        for (t, (edge_refs, motion_refs, flow_refs)) in cpu_means.iter().enumerate() {
            let n = particles[t].len();
            let cues: [CueCheck; 3] = [
                (&edges_cpu, edge_refs, &edges_gpu.scoring().out[at..at + n]),
                (
                    &motion_cpu,
                    motion_refs,
                    &motion_gpu.scoring().out[at..at + n],
                ),
                (&flow_cpu, flow_refs, &flow_gpu.scoring().out[at..at + n]),
            ];
            for (cue, refs, gpu) in cues {
                let speaks = refs.iter().any(Option::is_some);
                for (p, particle) in particles[t].iter().enumerate() {
                    let (mut sum, mut weight) = (0u64, 0u64);
                    for (c, cam) in cameras.iter().enumerate() {
                        let Some(r) = &refs[c] else { continue };
                        let s = occlusion::region(cam, &shape, *particle)
                            .map(|region| cue.score(c, &region, r))
                            .unwrap_or(0);
                        sum += r.weight_q10 as u64 * s as u64;
                        weight += r.weight_q10 as u64;
                    }
                    let cpu = if speaks {
                        (sum / weight) as u32
                    } else {
                        u32::MAX
                    };
                    assert_eq!(
                        gpu[p],
                        cpu,
                        "step {step} target {t} particle {p}: {} mean",
                        cue.name()
                    );
                }
            }
            at += n;
            scored_particles += n;
        }
    }
    assert!(scored_particles > 0);
    assert!(
        judged_flow_views > 0,
        "no flow reference: the agreement was not compared"
    );
    assert!(
        kept_points > 0 && kept_points < compared_points,
        "flow points: {kept_points} of {compared_points} kept; both outcomes must occur"
    );
    assert!(
        judged_motion_views > 0 && silent_motion_views > 0,
        "the evidence test decided both ways: {judged_motion_views} judged, \
         {silent_motion_views} silent"
    );
}

/// Where a CPU cue takes its reference: camera `c` with its frame state.
fn at<'a>(
    c: usize,
    state: &'a cuetrack::features::CameraFrames,
    region: &'a cuetrack::occlusion::Region,
    seg: &'a cuetrack::segment::Segmentation,
    model: Option<&'a cuetrack::cue::Model>,
) -> cuetrack::cue::ReferenceAt<'a> {
    cuetrack::cue::ReferenceAt {
        camera: c,
        frames: Some(state),
        region,
        seg,
        model,
    }
}
