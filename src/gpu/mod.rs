//! The GPU path: one wgpu context per process, and the compute kernels (WGSL, one per file
//! in `shaders/`), each owned by a struct that builds its pipeline and labelled bind group
//! layout once. Headless: no window, no surface.
//!
//! Adapter choice honours `WGPU_BACKEND` (which backends to try, through wgpu's
//! `InstanceDescriptor::new_without_display_handle_from_env`), `WGPU_ADAPTER_NAME` (a
//! case-insensitive substring of the adapter's name; an error, not a panic, when none
//! matches) and `WGPU_POWER_PREF`.
//!
//! Kernels: [`segment::SegmentKernel`] (background subtraction, shadow test, HSV bin per
//! pixel), [`score::ScoreKernel`] (the colour cue: every hypothesis of every target in
//! every scoring camera: projection, sampled histogram, Bhattacharyya), and for the cues
//! beyond colour [`features::FeatureKernel`] (the frame state), [`edges::EdgesKernel`],
//! [`motion::MotionKernel`] and [`flow::FlowKernel`], which share [`cues`];
//! [`labels`] keeps the labels on the GPU between segmentation and scoring. Every source
//! starts with the prelude of
//! [`prelude`]. The tracker drives them through `track::Backend`; `timestamps` times their
//! passes on the GPU's own clock.

pub mod cues;
pub mod edges;
pub mod features;
pub mod flow;
pub mod labels;
pub mod motion;
pub mod prelude;
pub mod score;
pub mod segment;
pub mod timestamps;

use std::fmt;

/// A compute-stage storage buffer binding (read-only or read-write), for the kernels'
/// explicit bind group layouts.
pub(crate) fn storage_entry(binding: u32, read_only: bool) -> wgpu::BindGroupLayoutEntry {
    buffer_entry(binding, wgpu::BufferBindingType::Storage { read_only })
}

/// A bind group of whole buffers, `buffers[i]` at binding `i`.
pub(crate) fn buffer_group(
    device: &wgpu::Device,
    label: &str,
    layout: &wgpu::BindGroupLayout,
    buffers: &[&wgpu::Buffer],
) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry> = buffers
        .iter()
        .enumerate()
        .map(|(i, b)| wgpu::BindGroupEntry {
            binding: i as u32,
            resource: b.as_entire_binding(),
        })
        .collect();
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some(label),
        layout,
        entries: &entries,
    })
}

/// The compute pipeline of `module`'s entry point `entry` with `layout`.
pub(crate) fn compute_pipeline(
    device: &wgpu::Device,
    label: &str,
    layout: &wgpu::PipelineLayout,
    module: &wgpu::ShaderModule,
    entry: &str,
) -> wgpu::ComputePipeline {
    device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(label),
        layout: Some(layout),
        module,
        entry_point: Some(entry),
        compilation_options: Default::default(),
        cache: None,
    })
}

/// A pipeline layout of the bind group layouts `groups` (groups 0, 1, ...).
pub(crate) fn pipeline_layout(
    device: &wgpu::Device,
    label: &str,
    groups: &[&wgpu::BindGroupLayout],
) -> wgpu::PipelineLayout {
    let groups: Vec<Option<&wgpu::BindGroupLayout>> = groups.iter().map(|g| Some(*g)).collect();
    device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(label),
        bind_group_layouts: &groups,
        immediate_size: 0,
    })
}

/// The WGSL shader module of `source`.
pub(crate) fn wgsl_module(device: &wgpu::Device, label: &str, source: &str) -> wgpu::ShaderModule {
    device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    })
}

/// A compute-stage binding of a 2D texture of unsigned integers (a frame, a background).
pub(crate) fn texture_entry(binding: u32) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Texture {
            sample_type: wgpu::TextureSampleType::Uint,
            view_dimension: wgpu::TextureViewDimension::D2,
            multisampled: false,
        },
        count: None,
    }
}

/// A command encoder labelled `label`.
pub(crate) fn encoder(device: &wgpu::Device, label: &str) -> wgpu::CommandEncoder {
    device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(label) })
}

/// A compute-stage uniform buffer binding.
pub(crate) fn uniform_entry(binding: u32) -> wgpu::BindGroupLayoutEntry {
    buffer_entry(binding, wgpu::BufferBindingType::Uniform)
}

fn buffer_entry(binding: u32, ty: wgpu::BufferBindingType) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty,
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

/// A storage buffer that grows when asked for more than it holds.
pub(crate) struct Growable {
    label: &'static str,
    usage: wgpu::BufferUsages,
    pub(crate) buffer: wgpu::Buffer,
    capacity: u64,
}

impl Growable {
    pub(crate) fn new(
        device: &wgpu::Device,
        label: &'static str,
        usage: wgpu::BufferUsages,
    ) -> Growable {
        let capacity = 256;
        Growable {
            label,
            usage,
            buffer: create(device, label, capacity, usage),
            capacity,
        }
    }

    /// Makes room for `bytes`; true when the buffer was replaced.
    pub(crate) fn reserve(&mut self, device: &wgpu::Device, bytes: u64) -> bool {
        if bytes <= self.capacity {
            return false;
        }
        self.capacity = bytes.max(2 * self.capacity).next_multiple_of(256);
        self.buffer = create(device, self.label, self.capacity, self.usage);
        true
    }
}

pub(crate) fn create(
    device: &wgpu::Device,
    label: &str,
    size: u64,
    usage: wgpu::BufferUsages,
) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size,
        usage,
        mapped_at_creation: false,
    })
}

/// A mapped buffer's contents as `T`s; unmaps it.
pub(crate) fn read_pod<T: bytemuck::Pod>(buffer: &wgpu::Buffer) -> Result<Vec<T>, GpuError> {
    let out = {
        let view = buffer
            .slice(..)
            .get_mapped_range()
            .map_err(|e| GpuError::Readback(e.to_string()))?;
        bytemuck::pod_collect_to_vec(&view)
    };
    buffer.unmap();
    Ok(out)
}

/// Runs `f` inside wgpu's validation and out-of-memory error scopes, so that an error
/// wgpu reports while `f` runs comes back as [`GpuError::Wgpu`] (the tracker then falls
/// back to the CPU path) instead of panicking in wgpu's default handler.
pub(crate) fn scoped<T>(
    ctx: &GpuContext,
    what: &'static str,
    f: impl FnOnce() -> Result<T, GpuError>,
) -> Result<T, GpuError> {
    let out_of_memory = ctx.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
    let validation = ctx.device.push_error_scope(wgpu::ErrorFilter::Validation);
    let out = f();
    let invalid = pollster::block_on(validation.pop());
    let oom = pollster::block_on(out_of_memory.pop());
    match invalid.or(oom) {
        Some(e) => Err(GpuError::Wgpu {
            what,
            why: e.to_string(),
        }),
        None => out,
    }
}

/// A whole storage buffer's contents as u32s, copied out and waited for: for tests and
/// debugging (it allocates a staging buffer per call).
pub fn read_u32(ctx: &GpuContext, buffer: &wgpu::Buffer) -> Result<Vec<u32>, GpuError> {
    let staging = create(
        &ctx.device,
        "read_u32 staging",
        buffer.size(),
        wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
    );
    let mut encoder = crate::gpu::encoder(&ctx.device, "read_u32");
    encoder.copy_buffer_to_buffer(buffer, 0, &staging, 0, None);
    ctx.queue.submit([encoder.finish()]);
    staging.slice(..).map_async(wgpu::MapMode::Read, |_| {});
    ctx.wait()?;
    read_pod(&staging)
}

/// How long a submission may take before the GPU counts as hung (lavapipe's slowest
/// frame set here takes well under a second).
pub const WAIT_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(20);

/// Storage buffers per stage asked of the device (where the adapter has them).
pub const MAX_STORAGE_BUFFERS: u32 = 16;

/// What went wrong on the GPU path: no context could be made, an input does not fit a
/// kernel, or a submission failed.
#[derive(Debug, Clone, thiserror::Error)]
pub enum GpuError {
    #[error("no GPU adapter found (WGPU_BACKEND={backend}): {why}")]
    NoAdapter { backend: String, why: String },
    #[error("WGPU_ADAPTER_NAME={wanted}: no adapter matches; found: {found}")]
    NoMatchingAdapter { wanted: String, found: String },
    #[error("GPU device request failed on {adapter}: {why}")]
    Device { adapter: String, why: String },
    #[error("GPU readback failed: {0}")]
    Readback(String),
    /// wgpu rejected a call (validation) or ran out of memory: an input past a device
    /// limit that no earlier check caught.
    #[error("{what}: wgpu reported an error: {why}")]
    Wgpu { what: &'static str, why: String },
    /// A kernel was dispatched before its buffers were bound (a bug, not a device fault).
    #[error("{kernel}: dispatched without a bind group")]
    Unbound { kernel: &'static str },
    #[error("{what}: {got} does not fit this kernel ({why})")]
    Input {
        what: &'static str,
        got: String,
        why: &'static str,
    },
}

impl GpuError {
    /// A per-camera input whose length is not the kernel's camera count.
    pub(crate) fn not_per_camera(what: &'static str, got: String) -> GpuError {
        GpuError::Input {
            what,
            got,
            why: "one entry per camera the kernel was built for",
        }
    }
}

/// The adapter in words: what the log line and the benches report.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AdapterSummary {
    pub name: String,
    pub backend: wgpu::Backend,
    pub device_type: wgpu::DeviceType,
    pub driver: String,
}

impl fmt::Display for AdapterSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} ({:?}, {:?}{})",
            self.name,
            self.backend,
            self.device_type,
            if self.driver.is_empty() {
                String::new()
            } else {
                format!(", {}", self.driver)
            }
        )
    }
}

/// The process's GPU: device and queue, and what the adapter is.
pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub adapter: AdapterSummary,
    pub features: wgpu::Features,
}

impl GpuContext {
    /// Opens the adapter the environment asks for (see the module docs) and logs it.
    pub fn new() -> Result<GpuContext, GpuError> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let backend = std::env::var("WGPU_BACKEND").unwrap_or_else(|_| "all".into());
        let adapter = match std::env::var("WGPU_ADAPTER_NAME") {
            Ok(wanted) => {
                let adapters =
                    pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
                let needle = wanted.to_lowercase();
                let found: Vec<String> = adapters.iter().map(|a| a.get_info().name).collect();
                adapters
                    .into_iter()
                    .find(|a| a.get_info().name.to_lowercase().contains(&needle))
                    .ok_or_else(|| GpuError::NoMatchingAdapter {
                        wanted,
                        found: if found.is_empty() {
                            "none".into()
                        } else {
                            found.join(", ")
                        },
                    })?
            }
            Err(_) => pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::from_env().unwrap_or_default(),
                ..Default::default()
            }))
            .map_err(|e| GpuError::NoAdapter {
                backend,
                why: e.to_string(),
            })?,
        };
        let info = adapter.get_info();
        let summary = AdapterSummary {
            name: info.name.clone(),
            backend: info.backend,
            device_type: info.device_type,
            driver: [info.driver, info.driver_info]
                .into_iter()
                .filter(|s| !s.is_empty())
                .collect::<Vec<_>>()
                .join(" "),
        };
        // Used where the adapter has them, never required: timestamps for the benches, f64
        // for the scoring kernel's projection (the CPU's precision), 64-bit integers for
        // the flow kernel's solve.
        let features = adapter.features()
            & (wgpu::Features::TIMESTAMP_QUERY
                | wgpu::Features::SHADER_F64
                | wgpu::Features::SHADER_INT64);
        let (device, queue) = pollster::block_on(
            adapter.request_device(&wgpu::DeviceDescriptor {
                label: Some("cuetrack"),
                required_features: features,
                required_limits: wgpu::Limits {
                    // The flow kernel binds 14 storage buffers; every desktop Vulkan driver
                    // (lavapipe included) allows far more than the default 8.
                    max_storage_buffers_per_shader_stage: adapter
                        .limits()
                        .max_storage_buffers_per_shader_stage
                        .min(MAX_STORAGE_BUFFERS),
                    ..wgpu::Limits::default().using_resolution(adapter.limits())
                },
                ..Default::default()
            }),
        )
        .map_err(|e| GpuError::Device {
            adapter: summary.to_string(),
            why: e.to_string(),
        })?;
        tracing::info!("GPU adapter: {summary}");
        Ok(GpuContext {
            device,
            queue,
            adapter: summary,
            features,
        })
    }

    /// A real GPU (discrete or integrated), as opposed to a CPU rasteriser such as
    /// lavapipe: what `--backend auto` will choose the GPU path for.
    pub fn is_real_gpu(&self) -> bool {
        matches!(
            self.adapter.device_type,
            wgpu::DeviceType::DiscreteGpu | wgpu::DeviceType::IntegratedGpu
        )
    }

    /// Blocks until the queue's work is done, or fails after [`WAIT_TIMEOUT`] (a hung or
    /// lost device: the tracker then carries on on the CPU path).
    pub(crate) fn wait(&self) -> Result<(), GpuError> {
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: None,
                timeout: Some(WAIT_TIMEOUT),
            })
            .map(|_| ())
            .map_err(|e| GpuError::Readback(e.to_string()))
    }
}

/// Every kernel as the device compiles it, by file name and variant (what the validation
/// test walks): the scoring kernel in both precisions.
pub fn shader_variants() -> Vec<(String, String)> {
    let mut out = Vec::new();
    for precision in [score::Precision::F32, score::Precision::F64] {
        out.push((
            format!("score.wgsl [{precision:?}]"),
            score::shader_source(precision),
        ));
    }
    out.push(("segment.wgsl".into(), segment::shader_source()));
    out.push(("features.wgsl".into(), features::shader_source()));
    out.push(("edges.wgsl".into(), cues::shader_source(edges::SHADER)));
    out.push(("motion.wgsl".into(), cues::shader_source(motion::SHADER)));
    out.push(("flow.wgsl".into(), flow::source()));
    out
}

/// The WGSL files that kernels include rather than run on their own.
pub const INCLUDES: &[&str] = &["project.wgsl", "cue.wgsl"];

/// The WGSL file of every kernel and include, by file name.
pub const SHADERS: &[(&str, &str)] = &[
    ("project.wgsl", prelude::PROJECT),
    ("cue.wgsl", cues::SHADER),
    ("features.wgsl", features::SHADER),
    ("edges.wgsl", edges::SHADER),
    ("motion.wgsl", motion::SHADER),
    ("flow.wgsl", flow::SHADER),
    ("score.wgsl", score::SHADER),
    ("segment.wgsl", segment::SHADER),
];

/// The process's one GPU context, opened on first use and shared after that; the error of
/// a failed first attempt is kept and returned to every later caller.
pub fn shared_context() -> Result<std::sync::Arc<GpuContext>, GpuError> {
    static CONTEXT: std::sync::OnceLock<Result<std::sync::Arc<GpuContext>, GpuError>> =
        std::sync::OnceLock::new();
    CONTEXT
        .get_or_init(|| GpuContext::new().map(std::sync::Arc::new))
        .clone()
}
