//! The segmentation kernel against the CPU path, label for label: random inputs (odd
//! sizes, pixels near the background so that the threshold and shadow tests are exercised
//! at their boundaries) and rendered frames of a synthetic scene with its background model.
//! Every test here compares GPU output; without a Vulkan adapter it skips outside CI and
//! fails under `CI=true`.

mod common;

use cuetrack::background::{BackgroundModel, CameraBackground};
use cuetrack::gpu::segment::{CameraInput, SegmentKernel};
use cuetrack::segment::light::TILE_PX;
use cuetrack::segment::{
    LABEL_BACKGROUND, LABEL_SHADOW, LABEL_SKIPPED, Light, LocalLight, SegmentParams, Segmentation,
    label_pixels,
};
use image::RgbImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn compare(name: &str, cpu: &Segmentation, gpu: &Segmentation) {
    assert_eq!((cpu.width_px, cpu.height_px), (gpu.width_px, gpu.height_px));
    let diff: Vec<usize> = (0..cpu.labels.len())
        .filter(|&p| cpu.labels[p] != gpu.labels[p])
        .collect();
    assert!(
        diff.is_empty(),
        "{name}: {} of {} labels differ; first at pixel {} (cpu {}, gpu {})",
        diff.len(),
        cpu.labels.len(),
        diff[0],
        cpu.labels[diff[0]],
        gpu.labels[diff[0]]
    );
    assert_eq!(cpu.shadow_px, gpu.shadow_px, "{name}: shadow pixel lists");
}

#[test]
fn random_inputs_label_for_label() {
    let Some(ctx) = common::gpu() else { return };
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let params = SegmentParams::default();
    // Widths that are not multiples of 4 (pixels per invocation) or 64 (workgroup).
    for (w, h) in [(37u32, 19u32), (64, 5), (1, 7), (129, 33)] {
        let n = (w * h) as usize;
        let mean: Vec<u8> = (0..n * 3).map(|_| rng.random_range(0..=255)).collect();
        let spread: Vec<u8> = (0..n).map(|_| rng.random_range(2..=12)).collect();
        let background = CameraBackground {
            camera: format!("random-{w}x{h}"),
            width_px: w,
            height_px: h,
            mean: mean.clone(),
            spread,
        };
        let floor: Vec<bool> = (0..n).map(|_| rng.random_bool(0.7)).collect();
        let rows: Vec<(u32, u32)> = (0..h)
            .map(|_| {
                let a = rng.random_range(0..=w / 3);
                (a, rng.random_range(a..=w + 2))
            })
            .collect();
        // Pixels: the background scaled (shadow-like), shifted, or anything.
        let mut image = RgbImage::new(w, h);
        for (p, px) in image.pixels_mut().enumerate() {
            let m = [mean[p * 3], mean[p * 3 + 1], mean[p * 3 + 2]];
            px.0 = match rng.random_range(0..3) {
                0 => {
                    let a: f32 = rng.random_range(0.3..1.1);
                    m.map(|v| (v as f32 * a + rng.random_range(-3.0..3.0)).clamp(0.0, 255.0) as u8)
                }
                1 => m.map(|v| v.saturating_add_signed(rng.random_range(-40..40))),
                _ => [rng.random(), rng.random(), rng.random()],
            };
        }
        let input = CameraInput {
            background: &background,
            shadow_floor: &floor,
            rows: &rows,
        };
        let mut kernel = SegmentKernel::new(&ctx, &[input], &params).unwrap();
        // As trained, then under a light the background is scaled to per channel
        // (dimmer, brighter, saturating), and back.
        let gain = [
            rng.random_range(40..256),
            rng.random_range(256..900),
            rng.random_range(100..400),
        ];
        // Light followed per tile: every tile its own gains.
        let (tiles_x, tiles_y) = (w.div_ceil(TILE_PX), h.div_ceil(TILE_PX));
        let local = LocalLight {
            tiles_x,
            tiles_y,
            gains: (0..tiles_x * tiles_y)
                .map(|_| Light {
                    gain: std::array::from_fn(|_| rng.random_range(60..700)),
                })
                .collect(),
        };
        let mut cpu = Segmentation::default();
        for (light, local) in [
            (Light::UNCHANGED, None),
            (Light { gain }, None),
            (Light { gain }, Some(local)),
            (Light::UNCHANGED, None),
        ] {
            label_pixels(
                &image,
                &background,
                &floor,
                &rows,
                &params,
                &light,
                local.as_ref(),
                &mut cpu,
            );
            let mut gpu = vec![Segmentation::default()];
            kernel
                .set_lights(&ctx, &[light], std::slice::from_ref(&local))
                .unwrap();
            kernel.label(&ctx, &[Some(&image)], &mut gpu).unwrap();
            let what = if local.is_some() { "per tile" } else { "" };
            compare(&format!("{w}x{h} under {light:?} {what}"), &cpu, &gpu[0]);
        }
        // `cpu` holds the labels as trained (the last light). Every kind of label occurs, so the comparison covers each branch.
        for kind in [LABEL_BACKGROUND, LABEL_SHADOW, LABEL_SKIPPED] {
            assert!(
                w * h < 100 || cpu.labels.contains(&kind),
                "{w}x{h}: no label {kind}"
            );
        }
        assert!(
            cpu.labels.iter().any(|&l| l < 100),
            "{w}x{h}: no foreground"
        );
    }
}

/// A rendered scene and what segmenting it takes.
struct Synthetic {
    _dir: tempfile::TempDir,
    scene: std::path::PathBuf,
    rig: cuetrack::rig::Rig,
    model: BackgroundModel,
    params: SegmentParams,
    floor: cuetrack::segment::FloorViews,
    rows: Vec<Vec<(u32, u32)>>,
}

impl Synthetic {
    fn new(scenario: &str, seed: u64, frames: u32) -> Synthetic {
        let (_dir, scene) = common::synth(scenario, seed, frames);
        let rig = cuetrack::rig::Rig::load(&scene.join("rig.toml")).unwrap();
        let model = BackgroundModel::open(&scene.join("background"), &rig).unwrap();
        let params = SegmentParams::default();
        let floor = cuetrack::segment::FloorViews::new(&rig, params.shadow_margin_m);
        let rows = cuetrack::track::relevant_rows(&rig, &cuetrack::geometry::PersonBox::default());
        Synthetic {
            _dir,
            scene,
            rig,
            model,
            params,
            floor,
            rows,
        }
    }
}

/// The kernel's inputs for every camera of a model.
fn inputs<'a>(
    model: &'a BackgroundModel,
    floor: &'a cuetrack::segment::FloorViews,
    rows: &'a [Vec<(u32, u32)>],
) -> Vec<CameraInput<'a>> {
    (0..model.cameras.len())
        .map(|c| CameraInput {
            background: &model.cameras[c],
            shadow_floor: &floor.eligible[c],
            rows: &rows[c],
        })
        .collect()
}

#[test]
fn synthetic_frames_label_for_label() {
    let Some(ctx) = common::gpu() else { return };
    let Synthetic {
        _dir,
        scene,
        rig,
        model,
        params,
        floor,
        rows,
    } = Synthetic::new("four-people", 4, 3);
    let mut kernel = SegmentKernel::new(&ctx, &inputs(&model, &floor, &rows), &params).unwrap();
    let mut source = cuetrack::source::open(&scene, &rig).unwrap();
    let mut gpu = vec![Segmentation::default(); rig.cameras().len()];
    let mut sets = 0;
    while let Some(set) = source.next_set().unwrap() {
        let images: Vec<Option<&RgbImage>> = set.images.iter().map(|i| i.as_ref()).collect();
        kernel.label(&ctx, &images, &mut gpu).unwrap();
        for c in 0..rig.cameras().len() {
            let mut cpu = Segmentation::default();
            let image = set.images[c].as_ref().unwrap();
            label_pixels(
                image,
                &model.cameras[c],
                &floor.eligible[c],
                &rows[c],
                &params,
                &Light::UNCHANGED,
                None,
                &mut cpu,
            );
            assert!(
                cpu.labels.iter().filter(|&&l| l < 100).count() > 1000,
                "people in view"
            );
            compare(&format!("frame {} camera {c}", set.index), &cpu, &gpu[c]);
        }
        sets += 1;
    }
    assert_eq!(sets, 3);
}

/// With the cross-view shadow confirmation on the GPU, the labels are the CPU's after
/// `FloorViews::confirm_shadows`, also in a frame set that misses a camera (which then
/// gives no evidence); some shadow candidates must have been turned into foreground.
#[test]
fn shadows_confirmed_on_the_gpu_match_the_cpu() {
    let Some(ctx) = common::gpu() else { return };
    let Synthetic {
        _dir,
        scene,
        rig,
        model,
        params,
        floor,
        rows,
    } = Synthetic::new("similar-clothes", 7, 4);
    let n = rig.cameras().len();
    let mut kernel = SegmentKernel::new(&ctx, &inputs(&model, &floor, &rows), &params).unwrap();
    kernel.confirm_shadows(&ctx, &floor).unwrap();
    assert!(kernel.confirms_shadows());
    let mut source = cuetrack::source::open(&scene, &rig).unwrap();
    let mut gpu = vec![Segmentation::default(); n];
    let mut flipped = 0;
    while let Some(mut set) = source.next_set().unwrap() {
        // The third frame set misses camera 1.
        if set.index == 2 {
            set.images[1] = None;
        }
        // Odd frame sets under a slightly warmer light, a different one per camera: the
        // flipped shadows are binned in the background's light on both sides.
        let lights: Vec<Light> = (0..n as u32)
            .map(|c| match set.index % 2 {
                0 => Light::UNCHANGED,
                _ => Light {
                    gain: [266 + c, 256, 246 - c],
                },
            })
            .collect();
        let images: Vec<Option<&RgbImage>> = set.images.iter().map(|i| i.as_ref()).collect();
        kernel.set_lights(&ctx, &lights, &[]).unwrap();
        kernel.label(&ctx, &images, &mut gpu).unwrap();
        let mut cpu: Vec<Option<Segmentation>> = (0..n)
            .map(|c| {
                let image = set.images[c].as_ref()?;
                let mut s = Segmentation::default();
                label_pixels(
                    image,
                    &model.cameras[c],
                    &floor.eligible[c],
                    &rows[c],
                    &params,
                    &lights[c],
                    None,
                    &mut s,
                );
                Some(s)
            })
            .collect();
        let changed = floor.confirm_shadows(&mut cpu, &set.images, &lights);
        flipped += changed.iter().map(Vec::len).sum::<usize>();
        for (c, cpu) in cpu.iter().enumerate() {
            let Some(cpu) = cpu else { continue };
            compare(&format!("frame {} camera {c}", set.index), cpu, &gpu[c]);
        }
    }
    assert!(
        flipped > 0,
        "no shadow candidate was confirmed as foreground"
    );
}

/// The GPU's shadow confirmation on cameras of different, odd sizes (the links and the
/// first-pass labels of each camera at their own offsets): shadow-like patches at random
/// places in each camera, so that many floor points are shadow in one camera and plain
/// background in another.
#[test]
fn shadows_confirmed_on_cameras_of_different_sizes() {
    use cuetrack::geometry::{Camera, Distortion, Intrinsics};
    use glam::{DVec2, DVec3};
    let Some(ctx) = common::gpu() else { return };
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let centre = DVec3::new(3.0, 2.0, 0.0);
    let camera = |name: &str, w: u32, h: u32, at: DVec3| {
        let f = w as f64 * 0.8;
        let intrinsics = Intrinsics {
            fx_px: f,
            fy_px: f,
            cx_px: w as f64 / 2.0,
            cy_px: h as f64 / 2.0,
            skew_px: 0.0,
        };
        Camera::looking_at(name, w, h, intrinsics, Distortion::default(), at, centre)
    };
    let cameras = vec![
        camera("a", 203, 131, DVec3::new(-2.0, -3.0, 3.5)),
        camera("b", 151, 97, DVec3::new(8.0, 6.0, 3.0)),
        camera("c", 97, 61, DVec3::new(8.0, -3.0, 4.0)),
    ];
    let area = cuetrack::rig::TrackingArea::rectangle(DVec2::new(1.0, 0.5), DVec2::new(5.0, 3.5));
    let rig = cuetrack::rig::Rig::new(cameras, area);
    let params = SegmentParams::default();
    let floor = cuetrack::segment::FloorViews::new(&rig, params.shadow_margin_m);
    let backgrounds: Vec<CameraBackground> = rig
        .cameras()
        .iter()
        .map(|c| {
            let n = (c.width_px() * c.height_px()) as usize;
            CameraBackground {
                camera: c.name().to_string(),
                width_px: c.width_px(),
                height_px: c.height_px(),
                mean: (0..n * 3).map(|i| 120 + (i % 7) as u8 * 9).collect(),
                spread: vec![5; n],
            }
        })
        .collect();
    let inputs: Vec<CameraInput> = backgrounds
        .iter()
        .enumerate()
        .map(|(c, b)| CameraInput {
            background: b,
            shadow_floor: &floor.eligible[c],
            rows: &[],
        })
        .collect();
    let mut kernel = SegmentKernel::new(&ctx, &inputs, &params).unwrap();
    kernel.confirm_shadows(&ctx, &floor).unwrap();
    let n = rig.cameras().len();
    let mut gpu = vec![Segmentation::default(); n];
    let mut flipped = 0;
    for step in 0..3 {
        let mut images: Vec<Option<RgbImage>> = backgrounds
            .iter()
            .map(|b| {
                let (w, h) = (b.width_px, b.height_px);
                let patches: Vec<(u32, u32, u32, u32)> = (0..6)
                    .map(|_| {
                        let (u, v) = (rng.random_range(0..w), rng.random_range(0..h));
                        (
                            u,
                            v,
                            u + rng.random_range(4..w / 3),
                            v + rng.random_range(4..h / 3),
                        )
                    })
                    .collect();
                Some(RgbImage::from_fn(w, h, |u, v| {
                    let p = ((v * w + u) * 3) as usize;
                    let dark = patches
                        .iter()
                        .any(|&(u0, v0, u1, v1)| u >= u0 && u < u1 && v >= v0 && v < v1);
                    let m = &b.mean[p..p + 3];
                    let scale = |x: u8| if dark { (x as f32 * 0.7) as u8 } else { x };
                    image::Rgb([scale(m[0]), scale(m[1]), scale(m[2])])
                }))
            })
            .collect();
        if step == 1 {
            images[2] = None;
        }
        let views: Vec<Option<&RgbImage>> = images.iter().map(|i| i.as_ref()).collect();
        kernel.label(&ctx, &views, &mut gpu).unwrap();
        let mut cpu: Vec<Option<Segmentation>> = (0..n)
            .map(|c| {
                let image = images[c].as_ref()?;
                let mut s = Segmentation::default();
                label_pixels(
                    image,
                    &backgrounds[c],
                    &floor.eligible[c],
                    &[],
                    &params,
                    &Light::UNCHANGED,
                    None,
                    &mut s,
                );
                Some(s)
            })
            .collect();
        flipped += floor
            .confirm_shadows(&mut cpu, &images, &[])
            .iter()
            .map(Vec::len)
            .sum::<usize>();
        for (c, cpu) in cpu.iter().enumerate() {
            let Some(cpu) = cpu else { continue };
            compare(&format!("step {step} camera {c}"), cpu, &gpu[c]);
        }
    }
    assert!(
        flipped > 0,
        "no shadow candidate was confirmed as foreground"
    );
}
