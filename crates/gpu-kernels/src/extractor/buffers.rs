//! The GPU buffers of an extractor: those sized by the image shape, made once, and those sized
//! by how many candidates and keypoints a frame has, made again larger when a frame needs more.
//! Also the byte layout of the records and readbacks the kernels and the CPU share.

use orb_features::OrbParams;
use orb_features::blur;
use orb_features::descriptor::PAIRS;
use orb_features::orientation::circle_half_widths;
use wgpu::util::DeviceExt;

use crate::context::GpuContext;
use crate::staging::Staging;

use super::GpuOrbExtractor;
use super::layout::{Layout, resize_tables};
use super::pipelines::Pipelines;

pub(super) const CANDIDATE_BYTES: u64 = 16;
pub(super) const KEYPOINT_BYTES: u64 = 16;
pub(super) const DESCRIPTOR_BYTES: u64 = 32;
/// Offset of the cell table in the first readback buffer (after the counter).
pub(super) const CELLS_AT: u64 = 256;
/// Uniform slots are this far apart (wgpu's minimum uniform offset alignment).
pub(super) const UNIFORM_SLOT: u64 = 256;
/// Offset of the keypoints in the keypoint staging buffer (after the descriptor parameters).
pub(super) const KEYPOINTS_AT: u64 = 256;
/// Offset of the descriptors in the second readback buffer (after the pass times).
pub(super) const DESCRIPTORS_AT: u64 = 256;

/// Offset of the candidates in the first readback buffer (after the cell table of `cell_count`
/// cells).
pub(super) fn candidates_at(cell_count: usize) -> u64 {
    (CELLS_AT + cell_count.max(1) as u64 * 8).next_multiple_of(256)
}

/// The buffers whose size follows from the image shape and the parameters alone.
pub(super) struct Buffers {
    /// Every level of every image, four pixels a word, as [`Layout`] places them.
    pub(super) pyramid: wgpu::Buffer,
    /// Level 0 of every image, one after the other, each padded to whole words.
    pub(super) image_staging: Staging,
    pub(super) scores: wgpu::Buffer,
    pub(super) blurred: wgpu::Buffer,
    /// The level table ([`Layout::level_words`]).
    pub(super) levels: wgpu::Buffer,
    pub(super) taps: wgpu::Buffer,
    pub(super) resize_params: wgpu::Buffer,
    pub(super) fast_params: wgpu::Buffer,
    pub(super) blur_params: wgpu::Buffer,
    /// The cell table ([`Layout::cell_words`]).
    pub(super) cells: wgpu::Buffer,
    /// The FAST thresholds, the candidate capacity (word 2) and the circle's half widths.
    pub(super) cells_params: wgpu::Buffer,
    pub(super) counter: wgpu::Buffer,
    pub(super) cell_out: wgpu::Buffer,
    pub(super) pattern: wgpu::Buffer,
    pub(super) descriptor_params: wgpu::Buffer,
}

impl Buffers {
    /// The buffers for `images` images of `pixels` pixels each, whose levels have the sizes
    /// `sizes` and lie as `layout` says.
    pub(super) fn new(
        ctx: &GpuContext,
        params: &OrbParams,
        layout: &Layout,
        sizes: &[(usize, usize)],
        pixels: usize,
        images: usize,
    ) -> Self {
        let (tap_words, resize_params) = resize_tables(sizes);
        let mut cells_params = vec![u32::from(params.ini_th_fast), u32::from(params.min_th_fast), 0, 0];
        cells_params.extend(circle_half_widths().iter().map(|&u| u as u32));
        let mut blur_params: Vec<u32> = blur::gaussian_taps_q8(2.0).to_vec();
        blur_params.push(0);
        let pattern: Vec<u32> = PAIRS.iter().flat_map(|p| p.map(|v| i32::from(v) as u32)).collect();

        let uniform = wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST;
        let read = wgpu::BufferUsages::STORAGE;
        let level_bytes = u64::from(layout.total_words) * 4;
        let copies = wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC;
        let image_bytes = pixels.next_multiple_of(4) as u64;
        let cell_bytes = layout.cell_count.max(1) as u64 * 8;
        Self {
            pyramid: storage(ctx, "pyramid", level_bytes, copies),
            image_staging: Staging::new(ctx, "image staging", images as u64 * image_bytes),
            scores: storage(ctx, "scores", level_bytes, wgpu::BufferUsages::empty()),
            blurred: storage(ctx, "blurred", level_bytes, wgpu::BufferUsages::empty()),
            levels: init(ctx, "levels", &words_to_bytes(&layout.level_words()), read),
            taps: init(ctx, "taps", &words_to_bytes(&tap_words), read),
            resize_params: init(ctx, "resize params", &resize_params, uniform),
            fast_params: init(ctx, "fast params", &words_to_bytes(&[u32::from(params.min_th_fast)]), uniform),
            blur_params: init(ctx, "blur params", &words_to_bytes(&blur_params), uniform),
            cells: init(ctx, "cells", &words_to_bytes(&layout.cell_words()), read),
            cells_params: init(ctx, "cell params", &words_to_bytes(&cells_params), uniform),
            counter: storage(ctx, "counter", 16, copies),
            cell_out: storage(ctx, "cell out", cell_bytes, wgpu::BufferUsages::COPY_SRC),
            pattern: init(ctx, "pattern", &words_to_bytes(&pattern), read),
            descriptor_params: init(ctx, "descriptor params", &[0; 16], uniform),
        }
    }
}

/// Buffers whose size depends on how many candidates or keypoints a frame has; grown on demand.
pub(super) struct Growable {
    pub(super) candidates: wgpu::Buffer,
    /// The counter (first 4 bytes), from `CELLS_AT` the cell table and from [`candidates_at`]
    /// the candidates.
    pub(super) readback_a: wgpu::Buffer,
    pub(super) candidate_capacity: u64,
    pub(super) keypoints: wgpu::Buffer,
    /// The descriptor pass's parameters (first 16 bytes) and, from `KEYPOINTS_AT`, the keypoints.
    pub(super) keypoint_staging: Staging,
    pub(super) descriptors: wgpu::Buffer,
    /// The pass times (first `QUERIES` · 8 bytes) and, from `DESCRIPTORS_AT`, the descriptors.
    pub(super) readback_b: wgpu::Buffer,
    pub(super) keypoint_capacity: u64,
    pub(super) cells_group: wgpu::BindGroup,
    pub(super) descriptor_group: wgpu::BindGroup,
}

impl Growable {
    /// Room for `candidate_capacity` candidates and `keypoint_capacity` keypoints, with the bind
    /// groups of the two kernels that use them.
    pub(super) fn new(
        ctx: &GpuContext,
        pipelines: &Pipelines,
        buffers: &Buffers,
        cell_count: usize,
        candidate_capacity: u64,
        keypoint_capacity: u64,
    ) -> Self {
        let candidates =
            storage(ctx, "candidates", candidate_capacity * CANDIDATE_BYTES, wgpu::BufferUsages::COPY_SRC);
        let readback_a = readback(
            ctx,
            "candidates readback",
            candidates_at(cell_count) + candidate_capacity * CANDIDATE_BYTES,
        );
        let keypoints =
            storage(ctx, "keypoints", keypoint_capacity * KEYPOINT_BYTES, wgpu::BufferUsages::COPY_DST);
        let descriptors =
            storage(ctx, "descriptors", keypoint_capacity * DESCRIPTOR_BYTES, wgpu::BufferUsages::COPY_SRC);
        let keypoint_staging =
            Staging::new(ctx, "keypoints staging", KEYPOINTS_AT + keypoint_capacity * KEYPOINT_BYTES);
        let readback_b =
            readback(ctx, "descriptors readback", DESCRIPTORS_AT + keypoint_capacity * DESCRIPTOR_BYTES);
        let cells_group = pipelines.cells_group(ctx, buffers, &candidates);
        let descriptor_group = pipelines.descriptor_group(ctx, buffers, &keypoints, &descriptors);
        Self {
            candidates,
            readback_a,
            candidate_capacity,
            keypoints,
            keypoint_staging,
            descriptors,
            readback_b,
            keypoint_capacity,
            cells_group,
            descriptor_group,
        }
    }
}

impl GpuOrbExtractor {
    /// Replaces the growable buffers with ones of the given capacities.
    pub(super) fn regrow(&mut self, candidate_capacity: u64, keypoint_capacity: u64) {
        self.grow = Growable::new(
            &self.ctx,
            &self.pipelines,
            &self.buffers,
            self.layout.cell_count,
            candidate_capacity,
            keypoint_capacity,
        );
        self.write_capacity();
    }

    /// Tells the cells kernel how many candidates the candidate buffer holds.
    pub(super) fn write_capacity(&self) {
        let capacity = self.grow.candidate_capacity.min(u64::from(u32::MAX)) as u32;
        self.ctx.queue.write_buffer(&self.buffers.cells_params, 8, &capacity.to_le_bytes());
    }
}

pub(super) fn words_to_bytes(words: &[u32]) -> Vec<u8> {
    words.iter().flat_map(|w| w.to_le_bytes()).collect()
}

fn storage(ctx: &GpuContext, label: &str, size: u64, extra: wgpu::BufferUsages) -> wgpu::Buffer {
    ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: size.max(16),
        usage: wgpu::BufferUsages::STORAGE | extra,
        mapped_at_creation: false,
    })
}

pub(super) fn readback(ctx: &GpuContext, label: &str, size: u64) -> wgpu::Buffer {
    ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: size.max(16),
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

fn init(ctx: &GpuContext, label: &str, contents: &[u8], usage: wgpu::BufferUsages) -> wgpu::Buffer {
    let mut padded = contents.to_vec();
    padded.resize(contents.len().max(16).next_multiple_of(16), 0);
    ctx.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: &padded,
        usage,
    })
}
