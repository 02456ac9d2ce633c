//! The detection stage: level 0 of every image uploaded, the pyramid, FAST scores and the cells
//! with their moments in one submission, then the cell table and the corners read back into
//! [`LevelCandidates`] per image and level.

use orb_features::ImageView;

use crate::context::GpuError;

use super::buffers::{CANDIDATE_BYTES, CELLS_AT, candidates_at};
use super::pipelines::folded;
use super::{GpuOrbExtractor, LevelCandidates};

impl GpuOrbExtractor {
    /// Fails unless `images` are as many, and each of the size, as the extractor was built for.
    pub(super) fn check_images(&self, images: &[ImageView<'_>]) -> Result<(), GpuError> {
        if images.len() != self.images {
            return Err(GpuError::Input(format!(
                "the GPU extractor was built for {} image(s) per call, got {}",
                self.images,
                images.len()
            )));
        }
        for image in images {
            if (image.width(), image.height()) != (self.width, self.height) {
                return Err(GpuError::Input(format!(
                    "the GPU extractor was built for {}×{} images, got {}×{}",
                    self.width,
                    self.height,
                    image.width(),
                    image.height()
                )));
            }
        }
        Ok(())
    }

    /// Writes level 0 of every image into the staging buffer and records its copy into the
    /// pyramid.
    fn upload(
        &mut self,
        images: &[ImageView<'_>],
        encoder: &mut wgpu::CommandEncoder,
    ) -> Result<(), GpuError> {
        let uploading = std::time::Instant::now();
        let levels = self.params.n_levels;
        let size = (self.width * self.height).next_multiple_of(4);
        let pyramid = &self.buffers.pyramid;
        let level_0 = |i: usize| u64::from(self.layout.levels[i * levels].offset) * 4;
        let copies: Vec<(u64, &wgpu::Buffer, u64, u64)> =
            (0..images.len()).map(|i| ((i * size) as u64, pyramid, level_0(i), size as u64)).collect();
        let bytes = (images.len() * size) as u64;
        self.buffers
            .image_staging
            .write(&self.ctx, encoder, bytes, &copies, |dst| fill_images(dst, images, size))?;
        self.call.upload_ms = uploading.elapsed().as_secs_f64() * 1e3;
        Ok(())
    }

    /// Pyramid, FAST, cells and moments in one submission, the blur (and the pyramid's copy for
    /// its readback) in the next; reads back the cell table and the candidates of the first.
    /// Returns the number of candidates the GPU found and, when they all fit, the mapped length
    /// of the readback buffer (left mapped for [`Self::read_candidates`]).
    pub(super) fn run_detection(&mut self, images: &[ImageView<'_>]) -> Result<(u64, u64), GpuError> {
        let candidates_at = candidates_at(self.layout.cell_count);
        let copied = self.copy_hint.min(self.grow.candidate_capacity);
        let submission = self.submit_detection(images, copied)?;
        // The Gaussian only feeds the descriptors: a submission of its own, which the GPU runs
        // while the corners travel back and the CPU selects.
        self.submit_blur();
        let mapped = (candidates_at + copied * CANDIDATE_BYTES).next_multiple_of(8);
        self.map_corners(mapped, submission)?;
        let count = {
            let view =
                self.grow.readback_a.get_mapped_range(..8).map_err(|e| GpuError::Lost(e.to_string()))?;
            u64::from(read_u32(&view, 0))
        };
        if count <= copied {
            // The usual case: everything is here and stays mapped for `read_candidates`.
            return Ok((count, mapped));
        }
        self.grow.readback_a.unmap();
        if count > self.grow.candidate_capacity {
            return Ok((count, 0));
        }
        // More than the guess: copy the rest.
        let mut encoder = self.ctx.device.create_command_encoder(&Default::default());
        encoder.copy_buffer_to_buffer(
            &self.grow.candidates,
            copied * CANDIDATE_BYTES,
            &self.grow.readback_a,
            candidates_at + copied * CANDIDATE_BYTES,
            (count - copied) * CANDIDATE_BYTES,
        );
        let submission = self.ctx.queue.submit([encoder.finish()]);
        let mapped = (candidates_at + count * CANDIDATE_BYTES).next_multiple_of(8);
        self.map_corners(mapped, submission)?;
        Ok((count, mapped))
    }

    /// Submits the upload, the resize, FAST and cells passes and the copies of the counter, the
    /// cell table and the first `copied` candidates into the first readback buffer.
    fn submit_detection(
        &mut self,
        images: &[ImageView<'_>],
        copied: u64,
    ) -> Result<wgpu::SubmissionIndex, GpuError> {
        let n_levels = self.params.n_levels;
        let mut encoder = self.ctx.device.create_command_encoder(&Default::default());
        self.upload(images, &mut encoder)?;
        encoder.clear_buffer(&self.buffers.counter, 0, None);
        {
            let mut pass = self.begin_pass(&mut encoder, "resize", 0);
            pass.set_pipeline(&self.pipelines.resize);
            for level in 1..n_levels {
                pass.set_bind_group(0, &self.groups.resize[level - 1], &[]);
                pass.dispatch_workgroups(
                    self.layout.levels[level].words().div_ceil(64),
                    1,
                    self.images as u32,
                );
            }
        }
        {
            let mut pass = self.begin_pass(&mut encoder, "fast", 1);
            pass.set_pipeline(&self.pipelines.fast);
            pass.set_bind_group(0, &self.groups.fast, &[]);
            let (x, y) = self.layout.all_words_grid();
            pass.dispatch_workgroups(x, y, 1);
        }
        {
            let mut pass = self.begin_pass(&mut encoder, "cells", 2);
            pass.set_pipeline(&self.pipelines.cells);
            pass.set_bind_group(0, &self.grow.cells_group, &[]);
            let (x, y) = folded(self.layout.cell_count.max(1) as u32);
            pass.dispatch_workgroups(x, y, 1);
        }
        let readback = &self.grow.readback_a;
        encoder.copy_buffer_to_buffer(&self.buffers.counter, 0, readback, 0, 4);
        let cell_bytes = self.layout.cell_count.max(1) as u64 * 8;
        encoder.copy_buffer_to_buffer(&self.buffers.cell_out, 0, readback, CELLS_AT, cell_bytes);
        if copied > 0 {
            let at = candidates_at(self.layout.cell_count);
            encoder.copy_buffer_to_buffer(&self.grow.candidates, 0, readback, at, copied * CANDIDATE_BYTES);
        }
        let submission = self.ctx.queue.submit([encoder.finish()]);
        self.buffers.image_staging.remap();
        Ok(submission)
    }

    /// Waits for `submission` and maps the first `mapped` bytes of the first readback buffer.
    fn map_corners(&mut self, mapped: u64, submission: wgpu::SubmissionIndex) -> Result<(), GpuError> {
        let waiting = std::time::Instant::now();
        self.ctx.map_read(&self.grow.readback_a, mapped, Some(submission))?;
        self.call.detect_wait_ms += waiting.elapsed().as_secs_f64() * 1e3;
        Ok(())
    }

    /// Copies the corners of every cell out of the mapped readback buffer, per image and level.
    pub(super) fn read_candidates(
        &mut self,
        mapped: u64,
        found: &mut Vec<LevelCandidates>,
    ) -> Result<(), GpuError> {
        let view =
            self.grow.readback_a.get_mapped_range(..mapped).map_err(|e| GpuError::Lost(e.to_string()))?;
        let bytes: &[u8] = &view;
        let cells = bytes.get(CELLS_AT as usize..).unwrap_or_default();
        let candidates = bytes.get(candidates_at(self.layout.cell_count) as usize..).unwrap_or_default();
        let n_levels = self.params.n_levels;
        found.resize_with(self.images * n_levels, LevelCandidates::default);
        for (li, level) in found.iter_mut().enumerate() {
            level.candidates.clear();
            level.moments.clear();
            let Some(grid) = self.layout.grids[li % n_levels] else { continue };
            let range = self.layout.cell_ranges[li].clone();
            let Some(table) = cells.get(8 * range.start..8 * range.end) else { continue };
            let (table, _) = table.as_chunks::<8>();
            let count = |e: &[u8; 8]| u32::from_le_bytes([e[4], e[5], e[6], e[7]]) as usize;
            let total: usize = table.iter().map(count).sum();
            level.candidates.reserve(total);
            level.moments.reserve(total);
            for entry in table {
                let base = u32::from_le_bytes([entry[0], entry[1], entry[2], entry[3]]) as usize;
                let Some(slots) = candidates.get(16 * base..16 * (base + count(entry))) else {
                    return Err(GpuError::Lost("the corner readback is shorter than its cell table".into()));
                };
                for c in slots.as_chunks::<16>().0 {
                    let word =
                        |k: usize| u32::from_le_bytes([c[4 * k], c[4 * k + 1], c[4 * k + 2], c[4 * k + 3]]);
                    let xy = word(0);
                    level.candidates.push(grid.candidate((xy & 0xffff) as usize, (xy >> 16) as usize, c[4]));
                    level.moments.push((word(2) as i32, word(3) as i32));
                }
            }
        }
        drop(view);
        self.grow.readback_a.unmap();
        Ok(())
    }
}

/// Writes every image's pixels into `dst`, `size` bytes apart, each padded with zeros.
fn fill_images(dst: &mut wgpu::WriteOnly<'_, [u8]>, images: &[ImageView<'_>], size: usize) {
    for (i, image) in images.iter().enumerate() {
        let (w, h) = (image.width(), image.height());
        let mut dst = dst.slice(i * size..(i + 1) * size);
        if image.stride() == w {
            dst.slice(..w * h).copy_from_slice(&image.data()[..w * h]);
        } else {
            for y in 0..h {
                dst.slice(y * w..(y + 1) * w).copy_from_slice(image.row(y));
            }
        }
        dst.slice(w * h..).copy_from_slice(&[0; 3][..size - w * h]);
    }
}

fn read_u32(bytes: &[u8], index: usize) -> u32 {
    let at = 4 * index;
    u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]])
}
