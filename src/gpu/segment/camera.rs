//! One camera's resources for the labelling pass, built once: the frame texture (rewritten
//! every frame set), the background model as one texture (mean in rgb, spread in alpha),
//! the threshold table, the relevant columns per row, the shadow-floor mask, the label
//! buffer and its readback, and the bind group that ties them together.

use image::RgbImage;

use super::super::{GpuContext, GpuError};
use super::{SegmentUniform, label_words};
use crate::background::CameraBackground;
use crate::segment::light::TILE_PX;
use crate::segment::{Light, LocalLight, SegmentParams};

/// What one camera needs on the GPU.
pub struct CameraInput<'a> {
    pub background: &'a CameraBackground,
    /// Per pixel: shadow may be here (empty: everywhere).
    pub shadow_floor: &'a [bool],
    /// Per row: the columns to look at (empty: every column).
    pub rows: &'a [(u32, u32)],
}

/// One camera's resources, and the state the per-frame path rewrites.
pub(super) struct CameraSlot {
    pub(super) width: u32,
    pub(super) height: u32,
    pub(super) frame: wgpu::Texture,
    /// The background model: rewritten where the tracker keeps it up to date.
    background: wgpu::Texture,
    /// Per tile, the local light's gains (rgb, pad), rewritten when it is followed.
    tiles: wgpu::Buffer,
    tiles_staging: Vec<[u32; 4]>,
    pub(super) labels: wgpu::Buffer,
    pub(super) readback: wgpu::Buffer,
    pub(super) bind_group: wgpu::BindGroup,
    /// The frame as RGBA, reused.
    staging: Vec<u8>,
    /// Its `Params`, as last written.
    pub(super) uniform: wgpu::Buffer,
    pub(super) params: SegmentUniform,
}

/// The buffers a camera's bind group holds besides its textures.
struct SlotBuffers {
    uniform: wgpu::Buffer,
    thresholds: wgpu::Buffer,
    rows: wgpu::Buffer,
    floor: wgpu::Buffer,
    labels: wgpu::Buffer,
    tiles: wgpu::Buffer,
}

/// Tiles per row and column of an image (as `segment::light::estimate_local` makes them).
fn tiles_of(width: u32, height: u32) -> (u32, u32) {
    (width.div_ceil(TILE_PX), height.div_ceil(TILE_PX))
}

impl CameraSlot {
    /// Camera `c`'s resources, bound with `layout`; `thresholds2` is the CPU's threshold
    /// table for `params`.
    pub(super) fn new(
        ctx: &GpuContext,
        layout: &wgpu::BindGroupLayout,
        c: usize,
        input: &CameraInput<'_>,
        params: &SegmentParams,
        thresholds2: &[u32; 256],
    ) -> Result<CameraSlot, GpuError> {
        check_input(input)?;
        let device = &ctx.device;
        let (width, height) = (input.background.width_px, input.background.height_px);
        let n = width as usize * height as usize;
        let [frame, background] = ["segment: frame", "segment: background"]
            .map(|label| texture(device, label, width, height));
        write_rgba(
            ctx,
            &background,
            &background_rgba(input.background),
            width,
            height,
        );
        let params = initial_params(params, width, height);
        let buffers = slot_buffers(device, input, &params, thresholds2);
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("segment: labels readback"),
            size: label_words(width, height) * 4,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bind_group = bind_group(device, layout, &frame, &background, &buffers);
        tracing::debug!("segment kernel: camera {c} {width}x{height}");
        Ok(CameraSlot {
            width,
            height,
            frame,
            background,
            tiles: buffers.tiles,
            tiles_staging: Vec::new(),
            labels: buffers.labels,
            readback,
            bind_group,
            staging: Vec::with_capacity(n * 4),
            uniform: buffers.uniform,
            params,
        })
    }

    /// Writes `image` (camera `c`'s frame) into the frame texture as RGBA.
    pub(super) fn upload(
        &mut self,
        ctx: &GpuContext,
        c: usize,
        image: &RgbImage,
    ) -> Result<(), GpuError> {
        if image.width() != self.width || image.height() != self.height {
            return Err(GpuError::Input {
                what: "frame",
                got: format!("camera {c}: {}x{}", image.width(), image.height()),
                why: "not the size of the camera's background model",
            });
        }
        self.staging.clear();
        for p in image.as_raw().chunks_exact(3) {
            self.staging.extend_from_slice(&[p[0], p[1], p[2], 0]);
        }
        write_rgba(ctx, &self.frame, &self.staging, self.width, self.height);
        Ok(())
    }
}

impl CameraSlot {
    /// Writes `local`'s tile gains (camera `c`'s local light) into the tile buffer.
    pub(super) fn write_tiles(
        &mut self,
        ctx: &GpuContext,
        c: usize,
        local: &LocalLight,
    ) -> Result<(), GpuError> {
        let (tiles_x, tiles_y) = tiles_of(self.width, self.height);
        if (local.tiles_x, local.tiles_y) != (tiles_x, tiles_y)
            || local.gains.len() != (tiles_x * tiles_y) as usize
        {
            return Err(GpuError::Input {
                what: "local light",
                got: format!("camera {c}: {}x{} tiles", local.tiles_x, local.tiles_y),
                why: "not the tiles of the camera's image",
            });
        }
        self.tiles_staging.clear();
        for g in &local.gains {
            let [r, gr, b] = g.clamped().gain;
            self.tiles_staging.push([r, gr, b, 0]);
        }
        ctx.queue
            .write_buffer(&self.tiles, 0, bytemuck::cast_slice(&self.tiles_staging));
        Ok(())
    }

    /// Rewrites the background texture from `background` (camera `c`'s model, updated).
    pub(super) fn write_background(
        &self,
        ctx: &GpuContext,
        c: usize,
        background: &CameraBackground,
    ) -> Result<(), GpuError> {
        let n = self.width as usize * self.height as usize;
        if background.width_px != self.width
            || background.height_px != self.height
            || background.mean.len() != n * 3
            || background.spread.len() != n
        {
            return Err(GpuError::Input {
                what: "background model",
                got: format!(
                    "camera {c}: {}x{}",
                    background.width_px, background.height_px
                ),
                why: "not the size of the camera's labelling",
            });
        }
        let rgba = background_rgba(background);
        write_rgba(ctx, &self.background, &rgba, self.width, self.height);
        Ok(())
    }
}

/// Refuses a background model that does not cover its image and a row table that is not
/// one entry per row.
fn check_input(input: &CameraInput<'_>) -> Result<(), GpuError> {
    let bg = input.background;
    let (width, height) = (bg.width_px, bg.height_px);
    let n = width as usize * height as usize;
    if width == 0 || height == 0 || bg.mean.len() != n * 3 || bg.spread.len() != n {
        return Err(GpuError::Input {
            what: "background model",
            got: format!("camera {} ({width}x{height})", bg.camera),
            why: "mean and spread must cover every pixel",
        });
    }
    if !input.rows.is_empty() && input.rows.len() != height as usize {
        return Err(GpuError::Input {
            what: "relevant rows",
            got: format!("{} rows for camera {}", input.rows.len(), bg.camera),
            why: "one entry per image row",
        });
    }
    Ok(())
}

/// An RGBA8 texture of the camera's size that the pass reads and the queue writes.
fn texture(device: &wgpu::Device, label: &'static str, width: u32, height: u32) -> wgpu::Texture {
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rgba8Uint,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    })
}

/// The background model as the background texture holds it: mean in rgb, spread in alpha.
fn background_rgba(bg: &CameraBackground) -> Vec<u8> {
    let mut rgba = Vec::with_capacity(bg.spread.len() * 4);
    for (m, s) in bg.mean.chunks_exact(3).zip(&bg.spread) {
        rgba.extend_from_slice(&[m[0], m[1], m[2], *s]);
    }
    rgba
}

/// The camera's `Params` before any light change.
fn initial_params(params: &SegmentParams, width: u32, height: u32) -> SegmentUniform {
    SegmentUniform {
        width,
        height,
        shadow_lo: params.shadow_brightness[0],
        shadow_hi: params.shadow_brightness[1],
        shadow_chroma: params.shadow_chroma,
        sigmas: params.sigmas,
        sigmas_floor: params.sigmas.max(1.0),
        tiles_x: tiles_of(width, height).0,
        gain: Light::UNCHANGED.gain,
        local: 0,
    }
}

/// The uniform, the constant tables (uploaded once) and the label buffer of one camera:
/// the relevant columns per row (every column where none are given, clipped to the
/// width) and the shadow floor as one bit per pixel (everywhere where none is given).
fn slot_buffers(
    device: &wgpu::Device,
    input: &CameraInput<'_>,
    params: &SegmentUniform,
    thresholds2: &[u32; 256],
) -> SlotBuffers {
    use wgpu::util::DeviceExt;
    let (width, height) = (params.width, params.height);
    let n = width as usize * height as usize;
    let rows: Vec<[u32; 2]> = if input.rows.is_empty() {
        vec![[0, width]; height as usize]
    } else {
        input
            .rows
            .iter()
            .map(|&(a, b)| [a.min(width), b.min(width)])
            .collect()
    };
    let mut floor = vec![0u32; n.div_ceil(32)];
    for p in 0..n {
        if input.shadow_floor.get(p).copied().unwrap_or(true) {
            floor[p / 32] |= 1 << (p % 32);
        }
    }
    let init = |label: &'static str, contents: &[u8], usage: wgpu::BufferUsages| {
        device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents,
            usage,
        })
    };
    SlotBuffers {
        uniform: init(
            "segment: params",
            bytemuck::bytes_of(params),
            wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        ),
        thresholds: init(
            "segment: thresholds",
            bytemuck::cast_slice(thresholds2),
            wgpu::BufferUsages::STORAGE,
        ),
        rows: init(
            "segment: rows",
            bytemuck::cast_slice(&rows),
            wgpu::BufferUsages::STORAGE,
        ),
        floor: init(
            "segment: shadow floor",
            bytemuck::cast_slice(&floor),
            wgpu::BufferUsages::STORAGE,
        ),
        labels: device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("segment: labels"),
            size: label_words(width, height) * 4,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        }),
        tiles: device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("segment: tile gains"),
            size: {
                let (x, y) = tiles_of(width, height);
                x as u64 * y as u64 * 16
            },
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        }),
    }
}

/// The labelling pass's group 0 for one camera: its two textures, then its buffers.
fn bind_group(
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
    frame: &wgpu::Texture,
    background: &wgpu::Texture,
    buffers: &SlotBuffers,
) -> wgpu::BindGroup {
    let frame_view = frame.create_view(&Default::default());
    let background_view = background.create_view(&Default::default());
    fn buffer(binding: u32, b: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
        wgpu::BindGroupEntry {
            binding,
            resource: b.as_entire_binding(),
        }
    }
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("segment"),
        layout,
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::TextureView(&frame_view),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: wgpu::BindingResource::TextureView(&background_view),
            },
            buffer(2, &buffers.uniform),
            buffer(3, &buffers.thresholds),
            buffer(4, &buffers.rows),
            buffer(5, &buffers.floor),
            buffer(6, &buffers.labels),
            buffer(7, &buffers.tiles),
        ],
    })
}

/// Writes a whole RGBA8 texture of `width` x `height`.
fn write_rgba(ctx: &GpuContext, texture: &wgpu::Texture, rgba: &[u8], width: u32, height: u32) {
    ctx.queue.write_texture(
        wgpu::TexelCopyTextureInfo {
            texture,
            mip_level: 0,
            origin: wgpu::Origin3d::ZERO,
            aspect: wgpu::TextureAspect::All,
        },
        rgba,
        wgpu::TexelCopyBufferLayout {
            offset: 0,
            bytes_per_row: Some(width * 4),
            rows_per_image: Some(height),
        },
        wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        },
    );
}
