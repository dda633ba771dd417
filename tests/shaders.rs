//! Every WGSL kernel parses and validates with naga (no GPU needed), every file in
//! `shaders/` is one the crate builds, and every Rust struct mirrored in WGSL has the size
//! naga lays the WGSL struct out with.

use std::collections::BTreeSet;

use cuetrack::gpu::score::{self, Precision};
use cuetrack::gpu::{INCLUDES, SHADERS, shader_variants};

fn module(name: &str) -> naga::Module {
    let source = shader_variants()
        .into_iter()
        .find(|(n, _)| n == name)
        .unwrap_or_else(|| panic!("{name} is not in gpu::shader_variants"))
        .1;
    naga::front::wgsl::parse_str(&source)
        .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(&source)))
}

#[test]
fn every_shader_validates() {
    for (name, source) in shader_variants() {
        let module = module(&name);
        // f64 is used only where the device has it (the scoring kernel's f64 variant).
        naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::FLOAT64 | naga::valid::Capabilities::SHADER_INT64,
        )
        .validate(&module)
        .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(&source)));
    }
    // The f32 variant must not need f64.
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::default(),
    )
    .validate(&module("score.wgsl [F32]"))
    .expect("the f32 variant needs no f64");
}

#[test]
fn every_shader_file_is_built() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let files: BTreeSet<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".wgsl"))
        .collect();
    let built: BTreeSet<String> = SHADERS.iter().map(|(n, _)| n.to_string()).collect();
    assert_eq!(files, built);
    let mut variants: BTreeSet<String> = shader_variants()
        .into_iter()
        .map(|(n, _)| n.split(' ').next().unwrap().to_string())
        .collect();
    variants.extend(INCLUDES.iter().map(|n| n.to_string()));
    assert_eq!(files, variants);
}

/// The size naga gives the WGSL struct `name` in `shader`.
fn wgsl_size(shader: &str, name: &str) -> u32 {
    let module = module(shader);
    module
        .types
        .iter()
        .find(|(_, t)| t.name.as_deref() == Some(name))
        .map(|(_, t)| match t.inner {
            naga::TypeInner::Struct { span, .. } => span,
            _ => panic!("{shader}: {name} is not a struct"),
        })
        .unwrap_or_else(|| panic!("{shader}: no struct {name}"))
}

#[test]
fn mirrored_structs_have_the_wgsl_size() {
    use std::mem::size_of;
    let pairs = [
        (
            size_of::<cuetrack::gpu::segment::SegmentUniform>(),
            "segment.wgsl",
            "Params",
        ),
        (
            size_of::<score::ScoreParams>(),
            "score.wgsl [F32]",
            "Params",
        ),
        (size_of::<score::ViewUniform>(), "score.wgsl [F32]", "View"),
        (
            size_of::<score::RegionUniform>(),
            "score.wgsl [F32]",
            "RegionOut",
        ),
        (
            score::camera_bytes(Precision::F32),
            "score.wgsl [F32]",
            "Camera",
        ),
        (
            score::camera_bytes(Precision::F64),
            "score.wgsl [F64]",
            "Camera",
        ),
        (
            score::target_bytes(Precision::F32),
            "score.wgsl [F32]",
            "Target",
        ),
        (
            score::target_bytes(Precision::F64),
            "score.wgsl [F64]",
            "Target",
        ),
    ];
    let pairs = pairs.into_iter().chain([
        (
            size_of::<cuetrack::gpu::cues::FeatureCamera>(),
            "edges.wgsl",
            "FeatureCamera",
        ),
        (
            size_of::<cuetrack::gpu::cues::CueView>(),
            "edges.wgsl",
            "CueView",
        ),
        (
            size_of::<cuetrack::gpu::motion::MotionUniform>(),
            "motion.wgsl",
            "MotionParams",
        ),
        (
            size_of::<cuetrack::gpu::segment::ConfirmUniform>(),
            "segment.wgsl",
            "ConfirmParams",
        ),
        (
            size_of::<cuetrack::gpu::flow::FlowUniform>(),
            "flow.wgsl",
            "FlowParams",
        ),
        (
            size_of::<cuetrack::gpu::features::GreyUniform>(),
            "features.wgsl",
            "GreyParams",
        ),
    ]);
    for (rust, shader, name) in pairs {
        assert_eq!(rust as u32, wgsl_size(shader, name), "{shader}: {name}");
    }
}

/// No WGSL file defines by hand a constant that the prelude generates from Rust.
#[test]
fn no_shader_copies_a_generated_constant() {
    let generated: BTreeSet<String> = cuetrack::gpu::prelude::constants()
        .lines()
        .filter_map(|l| l.strip_prefix("const "))
        .map(|l| l.split([':', ' ', '=']).next().unwrap().to_string())
        .collect();
    assert!(generated.contains("HS_BINS"), "{generated:?}");
    for (name, source) in SHADERS {
        for line in source.lines() {
            if let Some(rest) = line.trim().strip_prefix("const ") {
                let constant = rest.split([':', ' ', '=']).next().unwrap();
                assert!(
                    !generated.contains(constant),
                    "{name} defines {constant}, which the prelude generates"
                );
            }
        }
    }
}
