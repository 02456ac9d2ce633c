//! The description stage: the Gaussian of every level (submitted right after the detection),
//! the rotated-BRIEF pass over the keypoints the CPU kept, and the readback of the descriptors,
//! the pass times and, when asked for, the pyramid.

use std::borrow::Borrow;

use orb_features::{Features, scale_keypoints};

use crate::context::GpuError;

use super::buffers::{DESCRIPTOR_BYTES, DESCRIPTORS_AT, KEYPOINT_BYTES, KEYPOINTS_AT, words_to_bytes};
use super::timings::QUERIES;
use super::{GpuOrbExtractor, GpuTimings, LevelSelection};

impl GpuOrbExtractor {
    /// Submits the blur and, with a pyramid readback, the pyramid's copy into it.
    pub(super) fn submit_blur(&mut self) {
        let mut encoder = self.ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = self.begin_pass(&mut encoder, "blur", 3);
            pass.set_pipeline(&self.pipelines.blur);
            pass.set_bind_group(0, &self.groups.blur, &[]);
            let (x, y) = self.layout.all_words_grid();
            pass.dispatch_workgroups(x, y, 1);
        }
        if let Some(buffer) = &self.pyramid_readback {
            let size = u64::from(self.layout.total_words) * 4;
            encoder.copy_buffer_to_buffer(&self.buffers.pyramid, 0, buffer, 0, size);
        }
        self.ctx.queue.submit([encoder.finish()]);
    }

    /// Packs the keypoints of `selections` for the GPU (level index, `x | y << 16`, cosine,
    /// sine), image by image and level by level, and puts them in level-0 pixels into `out`
    /// (one [`Features`] per image, descriptors cleared). Returns how many there are.
    pub(super) fn pack_keypoints<S: Borrow<LevelSelection>>(
        &mut self,
        selections: &[S],
        out: &mut Vec<Features>,
    ) -> u64 {
        let n_levels = self.params.n_levels;
        out.resize_with(self.images, Features::default);
        self.keypoint_bytes.clear();
        for (image, features) in out.iter_mut().enumerate() {
            features.keypoints.clear();
            features.descriptors.clear();
            for level in 0..n_levels {
                let li = image * n_levels + level;
                let selection = selections[li].borrow();
                for (kp, &(cos, sin)) in selection.keypoints.iter().zip(&selection.rotations) {
                    let xy = kp.x as u32 | (kp.y as u32) << 16;
                    for word in [li as u32, xy, cos.to_bits(), sin.to_bits()] {
                        self.keypoint_bytes.extend_from_slice(&word.to_le_bytes());
                    }
                }
                scale_keypoints(&selection.keypoints, level, self.scales[level], &mut features.keypoints);
            }
        }
        self.keypoint_bytes.len() as u64 / KEYPOINT_BYTES
    }

    /// Submits the upload of the `n` packed keypoints, the descriptor pass and the copies of the
    /// descriptors and the pass times into the second readback buffer.
    pub(super) fn submit_descriptors(&mut self, n: u64) -> Result<wgpu::SubmissionIndex, GpuError> {
        let mut encoder = self.ctx.device.create_command_encoder(&Default::default());
        let bytes = &self.keypoint_bytes;
        let params = words_to_bytes(&[n as u32, 0, 0, 0]);
        let copies = [
            (0, &self.buffers.descriptor_params, 0, 16),
            (KEYPOINTS_AT, &self.grow.keypoints, 0, n * KEYPOINT_BYTES),
        ];
        self.grow.keypoint_staging.write(
            &self.ctx,
            &mut encoder,
            KEYPOINTS_AT + n * KEYPOINT_BYTES,
            &copies[..if n > 0 { 2 } else { 1 }],
            |dst| {
                dst.slice(..16).copy_from_slice(&params);
                dst.slice(KEYPOINTS_AT as usize..).copy_from_slice(bytes);
            },
        )?;
        {
            let mut pass = self.begin_pass(&mut encoder, "descriptors", 4);
            pass.set_pipeline(&self.pipelines.descriptor);
            pass.set_bind_group(0, &self.grow.descriptor_group, &[]);
            pass.dispatch_workgroups(((n * 8) as u32).div_ceil(64).max(1), 1, 1);
        }
        if n > 0 {
            let size = n * DESCRIPTOR_BYTES;
            encoder.copy_buffer_to_buffer(
                &self.grow.descriptors,
                0,
                &self.grow.readback_b,
                DESCRIPTORS_AT,
                size,
            );
        }
        if let Some(queries) = &self.queries {
            queries.resolve(&mut encoder, &self.grow.readback_b);
        }
        let submission = self.ctx.queue.submit([encoder.finish()]);
        self.grow.keypoint_staging.remap();
        Ok(submission)
    }

    /// Waits for `submission`, appends the `n` descriptors to `out` (each image's as many as its
    /// keypoints) and takes the pass times.
    pub(super) fn read_descriptors(
        &mut self,
        n: u64,
        submission: wgpu::SubmissionIndex,
        out: &mut [Features],
    ) -> Result<(), GpuError> {
        let waiting = std::time::Instant::now();
        // The pass times and the descriptors come back in one mapping.
        let mapped = DESCRIPTORS_AT + n * DESCRIPTOR_BYTES;
        self.ctx.map_read(&self.grow.readback_b, mapped, Some(submission))?;
        self.call.describe_wait_ms = waiting.elapsed().as_secs_f64() * 1e3;
        let ticks: Vec<u64> = {
            let view =
                self.grow.readback_b.get_mapped_range(..mapped).map_err(|e| GpuError::Lost(e.to_string()))?;
            let (descriptors, _) = view[DESCRIPTORS_AT as usize..].as_chunks::<32>();
            let mut descriptors = descriptors.iter();
            for features in out.iter_mut() {
                features.descriptors.extend(descriptors.by_ref().take(features.keypoints.len()));
            }
            view[..QUERIES as usize * 8].as_chunks::<8>().0.iter().map(|c| u64::from_le_bytes(*c)).collect()
        };
        self.grow.readback_b.unmap();
        self.timings =
            self.queries.as_ref().map(|_| GpuTimings::from_ticks(&ticks, self.ctx.timestamp_period() * 1e-6));
        Ok(())
    }

    /// With a pyramid readback, maps it for [`Self::levels`] (copied in the blur's submission,
    /// which came before the descriptors' and has completed).
    pub(super) fn map_pyramid(&mut self) -> Result<(), GpuError> {
        if let Some(buffer) = &self.pyramid_readback {
            let size = u64::from(self.layout.total_words) * 4;
            self.ctx.map_read(buffer, size, None)?;
            self.pyramid_view =
                Some(buffer.get_mapped_range(..size).map_err(|e| GpuError::Lost(e.to_string()))?);
        }
        Ok(())
    }
}
