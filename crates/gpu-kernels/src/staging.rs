//! Host-visible buffers the CPU fills and the GPU copies from, kept for the extractor's life.
//!
//! `Queue::write_buffer` allocates fresh staging memory on every call (and the first touch of
//! fresh pages faults); a [`Staging`] buffer is mapped again as soon as the submission that read
//! it completes, which the extractor waits for anyway, so a call writes into memory that is
//! already mapped and warm.

use std::sync::mpsc::{Receiver, channel};

use crate::context::{GpuContext, GpuError};

/// One staging buffer and the mapping in flight, if any.
pub(crate) struct Staging {
    buffer: wgpu::Buffer,
    /// The result of the last `map_async`, when it has not been collected yet.
    pending: Option<Receiver<Result<(), wgpu::BufferAsyncError>>>,
}

impl Staging {
    /// A buffer of `size` bytes (a multiple of 4), mapped from the start.
    pub(crate) fn new(ctx: &GpuContext, label: &str, size: u64) -> Self {
        let buffer = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: size.max(16).next_multiple_of(wgpu::COPY_BUFFER_ALIGNMENT),
            usage: wgpu::BufferUsages::MAP_WRITE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: true,
        });
        Self { buffer, pending: None }
    }

    /// Lets `fill` write the first `size` bytes, then records their copy to `dst` at `offset`.
    /// Waits for the mapping requested by [`Self::remap`] if it has not landed yet.
    pub(crate) fn write(
        &mut self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        size: u64,
        copies: &[(u64, &wgpu::Buffer, u64, u64)],
        fill: impl FnOnce(&mut wgpu::WriteOnly<'_, [u8]>),
    ) -> Result<(), GpuError> {
        if let Some(rx) = self.pending.take() {
            let result = match rx.try_recv() {
                Ok(result) => result,
                Err(_) => {
                    ctx.device
                        .poll(wgpu::PollType::Wait { submission_index: None, timeout: None })
                        .map_err(|e| GpuError::Lost(e.to_string()))?;
                    rx.recv().map_err(|_| GpuError::Lost("a staging buffer never mapped".into()))?
                }
            };
            result.map_err(|e| GpuError::Lost(e.to_string()))?;
        }
        {
            let mut view =
                self.buffer.get_mapped_range_mut(..size).map_err(|e| GpuError::Lost(e.to_string()))?;
            fill(&mut view.slice(..));
        }
        self.buffer.unmap();
        for &(from, dst, at, bytes) in copies {
            encoder.copy_buffer_to_buffer(&self.buffer, from, dst, at, bytes);
        }
        Ok(())
    }

    /// Asks for the buffer to be mapped again once the submission that copies from it completes
    /// (call right after that submission).
    pub(crate) fn remap(&mut self) {
        let (tx, rx) = channel();
        self.buffer.map_async(wgpu::MapMode::Write, .., move |r| {
            let _ = tx.send(r);
        });
        self.pending = Some(rx);
    }
}
