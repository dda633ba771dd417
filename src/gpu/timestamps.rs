//! The GPU's own clock around each compute pass, where the adapter has timestamp queries:
//! what `cuetrack bench --backend gpu` reports per kernel. Built once per kernel; the
//! per-frame path only writes the queries, resolves them and reads them back with the
//! kernel's own readback.

use super::{GpuContext, GpuError};

/// One begin/end pair of timestamps per named pass.
pub struct PassTimer {
    names: &'static [&'static str],
    query_set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    readback: wgpu::Buffer,
    period_ns: f32,
}

impl PassTimer {
    /// `None` where the device was opened without timestamp queries.
    pub fn new(ctx: &GpuContext, names: &'static [&'static str]) -> Option<PassTimer> {
        if !ctx.features.contains(wgpu::Features::TIMESTAMP_QUERY) {
            return None;
        }
        let count = 2 * names.len() as u32;
        let query_set = ctx.device.create_query_set(&wgpu::QuerySetDescriptor {
            label: Some("pass timestamps"),
            ty: wgpu::QueryType::Timestamp,
            count,
        });
        let size = count as u64 * 8;
        let resolve = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("pass timestamps: resolve"),
            size,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let readback = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("pass timestamps: readback"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Some(PassTimer {
            names,
            query_set,
            resolve,
            readback,
            period_ns: ctx.queue.get_timestamp_period(),
        })
    }

    /// The timestamp writes for pass `index` (in `names` order).
    pub fn writes(&self, index: usize) -> wgpu::ComputePassTimestampWrites<'_> {
        wgpu::ComputePassTimestampWrites {
            query_set: &self.query_set,
            beginning_of_pass_write_index: Some(2 * index as u32),
            end_of_pass_write_index: Some(2 * index as u32 + 1),
        }
    }

    /// Resolves the queries and copies them for reading; call after the passes.
    pub fn resolve(&self, encoder: &mut wgpu::CommandEncoder) {
        let count = 2 * self.names.len() as u32;
        encoder.resolve_query_set(&self.query_set, 0..count, &self.resolve, 0);
        encoder.copy_buffer_to_buffer(&self.resolve, 0, &self.readback, 0, None);
    }

    /// Starts mapping the readback; the caller waits for the queue.
    pub fn map(&self) {
        self.readback
            .slice(..)
            .map_async(wgpu::MapMode::Read, |_| {});
    }

    /// Gives back a readback [`Self::map`] asked for and nobody read.
    pub fn abandon(&self) {
        self.readback.unmap();
    }

    /// Milliseconds per pass, by name, once the queue is done.
    pub fn read(&self) -> Result<Vec<(&'static str, f64)>, GpuError> {
        let times: Vec<u64> = {
            let view = self
                .readback
                .slice(..)
                .get_mapped_range()
                .map_err(|e| GpuError::Readback(e.to_string()))?;
            view.chunks_exact(8)
                .map(|b| u64::from_le_bytes(b.try_into().unwrap_or_default()))
                .collect()
        };
        self.readback.unmap();
        Ok(self
            .names
            .iter()
            .enumerate()
            .map(|(i, name)| {
                let ticks = times[2 * i + 1].saturating_sub(times[2 * i]);
                (*name, ticks as f64 * self.period_ns as f64 * 1e-6)
            })
            .collect())
    }
}
