//! ORB extraction with every pixel stage on the GPU, equal to [`OrbExtractor`] byte for byte.
//!
//! [`OrbExtractor`]: orb_features::OrbExtractor

use std::borrow::Borrow;
use std::ops::Range;

use orb_features::descriptor::{PAIRS, rotation};
use orb_features::orientation::{circle_half_widths, fast_atan2_deg};
use orb_features::pyramid::{Tap, level_size, taps};
use orb_features::quadtree::{Candidate, Quadtree};
use orb_features::{
    CellGrid, ExtractError, Features, ImageView, LevelKeypoint, MIN_IMAGE_SIDE, OrbParams, blur,
    scale_keypoints,
};
use wgpu::util::DeviceExt;

use crate::context::{GpuContext, GpuError};
use crate::select::SelectPool;
use crate::shaders;
use crate::staging::Staging;

/// GPU time of each pass of the last extraction, milliseconds (timestamp queries).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GpuTimings {
    /// Pyramid levels 1.. resized from level 0.
    pub resize_ms: f64,
    /// FAST scores of every level.
    pub fast_ms: f64,
    /// Per-cell corners with the threshold fallback, and their moments.
    pub cells_ms: f64,
    /// 7×7 Gaussian of every level.
    pub blur_ms: f64,
    /// Rotated BRIEF of the kept keypoints.
    pub descriptors_ms: f64,
    /// From the start of the resize to the end of the cells: the GPU's wall time for the
    /// detection before the corners can be read back, gaps between passes included.
    pub detection_span_ms: f64,
}

impl GpuTimings {
    /// Sum of the passes.
    pub fn total_ms(&self) -> f64 {
        self.resize_ms + self.fast_ms + self.cells_ms + self.blur_ms + self.descriptors_ms
    }
}

/// Wall time of the three steps of the last call on the calling thread, milliseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CallTimings {
    /// Upload, the detection submission, the wait for its readback and the reading of the
    /// corners.
    pub detect_ms: f64,
    /// Of `detect_ms`: writing the images into wgpu's staging memory.
    pub upload_ms: f64,
    /// Of `detect_ms`: blocked from the detection's submission until its readback was mapped.
    pub detect_wait_ms: f64,
    /// Of `detect_ms`: reading the corners out of the mapped readback.
    pub read_ms: f64,
    /// The CPU's part: quadtree, angles (the levels spread over the selection threads).
    pub select_ms: f64,
    /// The descriptor submission and the wait for its readback (and the pyramid's, if asked).
    pub describe_ms: f64,
    /// Of `describe_ms`: blocked from the descriptors' submission until their readback was
    /// mapped.
    pub describe_wait_ms: f64,
}

/// The FAST corners one detection found in one level of one image, as the quadtree takes them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LevelCandidates {
    /// Corners in cell-grid coordinates, in ORB-SLAM2's cell order.
    pub candidates: Vec<Candidate>,
    /// Intensity-centroid moments `(m_10, m_01)` of each corner, from the unblurred level.
    pub moments: Vec<(i32, i32)>,
}

/// The keypoints the CPU kept in one level of one image, with their angles and the rotation of
/// the descriptor pattern.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LevelSelection {
    /// Kept keypoints in level coordinates, with their angle.
    pub keypoints: Vec<LevelKeypoint>,
    /// `(cos, sin)` of each keypoint's angle (`orb_features::descriptor::rotation`).
    pub rotations: Vec<(f32, f32)>,
}

/// What the CPU needs to select one level's keypoints: its cell grid and how many it wants.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LevelPlan {
    /// The level's cell grid; `None` when it has no full cell (no keypoints).
    pub grid: Option<CellGrid>,
    /// Keypoints wanted in the level (ORB-SLAM2's geometric series).
    pub wanted: usize,
}

impl LevelPlan {
    /// The CPU stage between the two GPU submissions: the quadtree keeps `wanted` of the
    /// candidates, each gets its intensity-centroid angle (`fastAtan2` of its moments) and the
    /// rotation of its pattern — the float steps whose rounding the GPU does not promise.
    pub fn select(&self, found: &LevelCandidates, tree: &mut Quadtree, out: &mut LevelSelection) {
        out.keypoints.clear();
        out.rotations.clear();
        let Some(grid) = self.grid else { return };
        grid.distribute(&found.candidates, self.wanted, tree, &mut out.keypoints);
        for (kp, &k) in out.keypoints.iter_mut().zip(tree.kept()) {
            let (m_10, m_01) = found.moments[k];
            kp.angle_deg = fast_atan2_deg(m_01 as f32, m_10 as f32);
            out.rotations.push(rotation(kp.angle_deg));
        }
    }
}

/// Where one pyramid level of one image lives in the image buffers.
#[derive(Clone, Copy, Debug)]
struct LevelLayout {
    /// First u32 word.
    offset: u32,
    width: usize,
    height: usize,
}

impl LevelLayout {
    fn words(&self) -> u32 {
        (self.width * self.height).div_ceil(4) as u32
    }
}

/// Threads for the CPU selection by default: three per image (level 0 is about a third of an
/// image's work, so more would not shorten the call), at most the cores the process may use.
fn default_select_threads(images: usize) -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get()).min(3 * images)
}

/// `groups` workgroups as a grid of at most 65535 in x (the kernels unfold `y · groups.x + x`).
fn folded(groups: u32) -> (u32, u32) {
    (groups.min(65535), groups.div_ceil(65535))
}

fn words_to_bytes(words: &[u32]) -> Vec<u8> {
    words.iter().flat_map(|w| w.to_le_bytes()).collect()
}

fn read_u32(bytes: &[u8], index: usize) -> u32 {
    let at = 4 * index;
    u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]])
}

const CANDIDATE_BYTES: u64 = 16;
const KEYPOINT_BYTES: u64 = 16;
const DESCRIPTOR_BYTES: u64 = 32;
/// Offset of the cell table in the first readback buffer (after the counter).
const CELLS_AT: u64 = 256;
/// Uniform slots are this far apart (wgpu's minimum uniform offset alignment).
const UNIFORM_SLOT: u64 = 256;
/// Timestamp queries: a begin and an end for each of the five passes.
const QUERIES: u32 = 10;
/// Offset of the keypoints in the keypoint staging buffer (after the descriptor parameters).
const KEYPOINTS_AT: u64 = 256;
/// Offset of the descriptors in the second readback buffer (after the pass times).
const DESCRIPTORS_AT: u64 = 256;

/// Buffers whose size depends on how many candidates or keypoints a frame has; grown on demand.
struct Growable {
    candidates: wgpu::Buffer,
    readback_a: wgpu::Buffer,
    candidate_capacity: u64,
    keypoints: wgpu::Buffer,
    /// The descriptor pass's parameters (first 16 bytes) and, from `KEYPOINTS_AT`, the keypoints.
    keypoint_staging: Staging,
    descriptors: wgpu::Buffer,
    /// The pass times (first `QUERIES` · 8 bytes) and, from `DESCRIPTORS_AT`, the descriptors.
    readback_b: wgpu::Buffer,
    keypoint_capacity: u64,
    cells_group: wgpu::BindGroup,
    descriptor_group: wgpu::BindGroup,
}

/// ORB-SLAM2's extractor with the pyramid, FAST, the cell threshold fallback with non-maximum
/// suppression, the orientation moments, the Gaussian and the descriptors on the GPU. The CPU
/// keeps the quadtree and, per kept keypoint, the angle and its cosine and sine (a few
/// microseconds a frame), so that every float operation whose rounding the GPU does not promise
/// stays where [`OrbExtractor`] does it. The output equals [`OrbExtractor::extract`]'s.
///
/// Built for a fixed image size and number of images per call (two for a stereo pair, which go
/// through the GPU together); every buffer is reused from one call to the next.
///
/// [`OrbExtractor`]: orb_features::OrbExtractor
/// [`OrbExtractor::extract`]: orb_features::OrbExtractor::extract
pub struct GpuOrbExtractor {
    ctx: GpuContext,
    params: OrbParams,
    scales: Vec<f32>,
    per_level: Vec<usize>,
    width: usize,
    height: usize,
    images: usize,
    /// Per image, per level (index `image · levels + level`).
    layout: Vec<LevelLayout>,
    grids: Vec<Option<CellGrid>>,
    /// Cells of each (image, level) in the cell table.
    cell_ranges: Vec<Range<usize>>,
    cell_count: usize,
    total_words: u32,
    pyramid: wgpu::Buffer,
    /// Level 0 of every image, one after the other, each padded to whole words.
    image_staging: Staging,
    scores: wgpu::Buffer,
    blurred: wgpu::Buffer,
    levels: wgpu::Buffer,
    cells: wgpu::Buffer,
    cells_params: wgpu::Buffer,
    counter: wgpu::Buffer,
    cell_out: wgpu::Buffer,
    pattern: wgpu::Buffer,
    descriptor_params: wgpu::Buffer,
    resize_pipeline: wgpu::ComputePipeline,
    fast_pipeline: wgpu::ComputePipeline,
    cells_pipeline: wgpu::ComputePipeline,
    blur_pipeline: wgpu::ComputePipeline,
    descriptor_pipeline: wgpu::ComputePipeline,
    resize_groups: Vec<wgpu::BindGroup>,
    fast_group: wgpu::BindGroup,
    blur_group: wgpu::BindGroup,
    grow: Growable,
    /// Timestamp queries and the buffer they resolve into.
    queries: Option<(wgpu::QuerySet, wgpu::Buffer)>,
    /// The pyramid read back with every call, for users that need the levels on the CPU (stereo
    /// matching); mapped from the end of a call to the start of the next.
    pyramid_readback: Option<wgpu::Buffer>,
    pyramid_view: Option<wgpu::BufferView>,
    /// Candidates copied back without waiting for the count: a little more than the last frame had.
    copy_hint: u64,
    timings: Option<GpuTimings>,
    call: CallTimings,
    // CPU scratch, reused.
    found: Vec<LevelCandidates>,
    selections: Vec<LevelSelection>,
    keypoint_bytes: Vec<u8>,
    /// Threads for the CPU selection of [`Self::extract`], the caller's included.
    select_threads: usize,
    /// Made on the first [`Self::extract`] (the stages alone need no threads).
    pool: Option<SelectPool>,
}

impl std::fmt::Debug for GpuOrbExtractor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuOrbExtractor")
            .field("device", &self.ctx.name())
            .field("params", &self.params)
            .field("size", &(self.width, self.height))
            .field("images", &self.images)
            .finish_non_exhaustive()
    }
}

fn storage(ctx: &GpuContext, label: &str, size: u64, extra: wgpu::BufferUsages) -> wgpu::Buffer {
    ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: size.max(16),
        usage: wgpu::BufferUsages::STORAGE | extra,
        mapped_at_creation: false,
    })
}

fn readback(ctx: &GpuContext, label: &str, size: u64) -> wgpu::Buffer {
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

fn pipeline(ctx: &GpuContext, name: &str, source: &str) -> wgpu::ComputePipeline {
    let module = ctx.device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(name),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    });
    ctx.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(name),
        layout: None,
        module: &module,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    })
}

fn group(
    ctx: &GpuContext,
    pipeline: &wgpu::ComputePipeline,
    resources: &[wgpu::BindingResource<'_>],
) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry<'_>> = resources
        .iter()
        .enumerate()
        .map(|(i, r)| wgpu::BindGroupEntry { binding: i as u32, resource: r.clone() })
        .collect();
    ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &pipeline.get_bind_group_layout(0),
        entries: &entries,
    })
}

fn uniform_slot(buffer: &wgpu::Buffer, slot: u64, size: u64) -> wgpu::BindingResource<'_> {
    wgpu::BindingResource::Buffer(wgpu::BufferBinding {
        buffer,
        offset: slot * UNIFORM_SLOT,
        size: wgpu::BufferSize::new(size),
    })
}

impl GpuOrbExtractor {
    /// An extractor for `images` images of `width × height` pixels per call.
    pub fn new(
        ctx: &GpuContext,
        params: OrbParams,
        width: usize,
        height: usize,
        images: usize,
    ) -> Result<Self, GpuError> {
        params.validate().map_err(|e| GpuError::Input(e.to_string()))?;
        if width < MIN_IMAGE_SIDE || height < MIN_IMAGE_SIDE || width > 0xffff || height > 0xffff {
            return Err(GpuError::Input(
                ExtractError::TooSmall { width, height, min: MIN_IMAGE_SIDE }.to_string(),
            ));
        }
        if images == 0 {
            return Err(GpuError::Input("the GPU extractor needs at least one image per call".into()));
        }
        let ctx = ctx.clone();
        let scales = params.scales();
        let n_levels = params.n_levels;
        let sizes: Vec<(usize, usize)> = scales.iter().map(|&s| level_size(width, height, s)).collect();

        let mut layout = Vec::with_capacity(images * n_levels);
        let mut offset = 0u32;
        for _ in 0..images {
            for &(w, h) in &sizes {
                let level = LevelLayout { offset, width: w, height: h };
                offset += level.words();
                layout.push(level);
            }
        }
        let total_words = u64::from(offset);
        let level_words: Vec<u32> =
            layout.iter().flat_map(|l| [l.offset, l.width as u32, l.height as u32, 0]).collect();

        // Resize taps of every level, and one uniform slot per resized level.
        let mut tap_words = Vec::new();
        let mut resize_params = vec![0u8; (UNIFORM_SLOT as usize) * n_levels.max(1)];
        let mut scratch: Vec<Tap> = Vec::new();
        for level in 1..n_levels {
            let ((sw, sh), (dw, dh)) = (sizes[level - 1], sizes[level]);
            let x_taps = (tap_words.len() / 2) as u32;
            taps(sw, dw, true, &mut scratch);
            tap_words
                .extend(scratch.iter().flat_map(|t| [t.index as u32, t.w0 as u32 | (t.w1 as u32) << 16]));
            let y_taps = (tap_words.len() / 2) as u32;
            taps(sh, dh, false, &mut scratch);
            tap_words
                .extend(scratch.iter().flat_map(|t| [t.index as u32, t.w0 as u32 | (t.w1 as u32) << 16]));
            let words = [level as u32, level as u32 - 1, x_taps, y_taps, n_levels as u32];
            let at = level * UNIFORM_SLOT as usize;
            resize_params[at..at + 20].copy_from_slice(&words_to_bytes(&words));
        }

        // The cell table: every image's levels, cells in ORB-SLAM2's order.
        let grids: Vec<Option<CellGrid>> = sizes.iter().map(|&(w, h)| CellGrid::new(w, h)).collect();
        let mut cell_words = Vec::new();
        let mut cell_ranges = Vec::with_capacity(images * n_levels);
        let mut cell_count = 0;
        for image in 0..images {
            for (level, grid) in grids.iter().enumerate() {
                let start = cell_count;
                for window in grid.iter().flat_map(CellGrid::windows) {
                    let index = (image * n_levels + level) as u32;
                    cell_words.extend([
                        index,
                        window.x0 as u32,
                        window.y0 as u32,
                        window.x1 as u32,
                        window.y1 as u32,
                        0,
                        0,
                        0,
                    ]);
                    cell_count += 1;
                }
                cell_ranges.push(start..cell_count);
            }
        }
        if cell_count == 0 {
            cell_words.extend([0u32; 8]);
        }

        let umax = circle_half_widths();
        let mut cells_params = vec![u32::from(params.ini_th_fast), u32::from(params.min_th_fast), 0, 0];
        cells_params.extend(umax.iter().map(|&u| u as u32));
        let gaussian = blur::gaussian_taps_q8(2.0);
        let mut blur_params: Vec<u32> = gaussian.to_vec();
        blur_params.push(0);
        let pattern: Vec<u32> = PAIRS.iter().flat_map(|p| p.map(|v| i32::from(v) as u32)).collect();

        let usage = wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST;
        let read = wgpu::BufferUsages::STORAGE;
        let pyramid = storage(
            &ctx,
            "pyramid",
            total_words * 4,
            wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC,
        );
        let image_bytes = (width * height).next_multiple_of(4) as u64;
        let image_staging = Staging::new(&ctx, "image staging", images as u64 * image_bytes);
        let scores = storage(&ctx, "scores", total_words * 4, wgpu::BufferUsages::empty());
        let blurred = storage(&ctx, "blurred", total_words * 4, wgpu::BufferUsages::empty());
        let levels = init(&ctx, "levels", &words_to_bytes(&level_words), read);
        let tap_buffer = init(&ctx, "taps", &words_to_bytes(&tap_words), read);
        let resize_uniform = init(&ctx, "resize params", &resize_params, usage);
        let fast_uniform =
            init(&ctx, "fast params", &words_to_bytes(&[u32::from(params.min_th_fast)]), usage);
        let blur_uniform = init(&ctx, "blur params", &words_to_bytes(&blur_params), usage);
        let cells = init(&ctx, "cells", &words_to_bytes(&cell_words), read);
        let cells_params_buffer = init(&ctx, "cell params", &words_to_bytes(&cells_params), usage);
        let counter =
            storage(&ctx, "counter", 16, wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST);
        let cell_out = storage(&ctx, "cell out", cell_count.max(1) as u64 * 8, wgpu::BufferUsages::COPY_SRC);
        let pattern = init(&ctx, "pattern", &words_to_bytes(&pattern), read);
        let descriptor_params = init(&ctx, "descriptor params", &[0; 16], usage);

        let resize_pipeline = pipeline(&ctx, "orb_resize", shaders::RESIZE);
        let fast_pipeline = pipeline(&ctx, "orb_fast", shaders::FAST);
        let cells_pipeline = pipeline(&ctx, "orb_cells", shaders::CELLS);
        let blur_pipeline = pipeline(&ctx, "orb_blur", shaders::BLUR);
        let descriptor_pipeline = pipeline(&ctx, "orb_descriptor", shaders::DESCRIPTOR);

        let resize_groups = (1..n_levels)
            .map(|level| {
                group(
                    &ctx,
                    &resize_pipeline,
                    &[
                        pyramid.as_entire_binding(),
                        levels.as_entire_binding(),
                        tap_buffer.as_entire_binding(),
                        uniform_slot(&resize_uniform, level as u64, 32),
                    ],
                )
            })
            .collect();
        let fast_group = group(
            &ctx,
            &fast_pipeline,
            &[
                pyramid.as_entire_binding(),
                scores.as_entire_binding(),
                levels.as_entire_binding(),
                fast_uniform.as_entire_binding(),
            ],
        );
        let blur_group = group(
            &ctx,
            &blur_pipeline,
            &[
                pyramid.as_entire_binding(),
                blurred.as_entire_binding(),
                levels.as_entire_binding(),
                blur_uniform.as_entire_binding(),
            ],
        );
        let queries = ctx.has_timestamps().then(|| {
            let set = ctx.device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("orb passes"),
                ty: wgpu::QueryType::Timestamp,
                count: QUERIES,
            });
            let resolve = ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timestamps"),
                size: u64::from(QUERIES) * 8,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            });
            (set, resolve)
        });

        // A first guess for the buffers that grow: a sixth of the level pixels as candidates.
        let candidate_capacity = (total_words * 4 / 6).max(4096);
        let keypoint_capacity = (images * (params.n_features + 64 * n_levels)) as u64;
        let grow = Self::make_growable(
            &ctx,
            [&pyramid, &scores, &levels, &cells, &cells_params_buffer, &counter, &cell_out],
            [&blurred, &levels, &pattern, &descriptor_params],
            [&cells_pipeline, &descriptor_pipeline],
            cell_count as u64,
            candidate_capacity,
            keypoint_capacity,
        );
        let this = Self {
            params,
            per_level: params.features_per_level(),
            scales,
            width,
            height,
            images,
            layout,
            grids,
            cell_ranges,
            cell_count,
            total_words: offset,
            pyramid,
            image_staging,
            scores,
            blurred,
            levels,
            cells,
            cells_params: cells_params_buffer,
            counter,
            cell_out,
            pattern,
            descriptor_params,
            resize_pipeline,
            fast_pipeline,
            cells_pipeline,
            blur_pipeline,
            descriptor_pipeline,
            resize_groups,
            fast_group,
            blur_group,
            grow,
            queries,
            pyramid_readback: None,
            pyramid_view: None,
            copy_hint: candidate_capacity,
            timings: None,
            call: CallTimings::default(),
            found: Vec::new(),
            selections: Vec::new(),
            keypoint_bytes: Vec::new(),
            select_threads: default_select_threads(images),
            pool: None,
            ctx,
        };
        this.write_capacity();
        Ok(this)
    }

    #[allow(clippy::too_many_arguments)]
    fn make_growable(
        ctx: &GpuContext,
        [pyramid, scores, levels, cells, cells_params, counter, cell_out]: [&wgpu::Buffer; 7],
        [blurred, levels_b, pattern, descriptor_params]: [&wgpu::Buffer; 4],
        [cells_pipeline, descriptor_pipeline]: [&wgpu::ComputePipeline; 2],
        cell_count: u64,
        candidate_capacity: u64,
        keypoint_capacity: u64,
    ) -> Growable {
        let candidates =
            storage(ctx, "candidates", candidate_capacity * CANDIDATE_BYTES, wgpu::BufferUsages::COPY_SRC);
        let candidates_at = (CELLS_AT + cell_count.max(1) * 8).next_multiple_of(256);
        let readback_a =
            readback(ctx, "candidates readback", candidates_at + candidate_capacity * CANDIDATE_BYTES);
        let keypoints =
            storage(ctx, "keypoints", keypoint_capacity * KEYPOINT_BYTES, wgpu::BufferUsages::COPY_DST);
        let descriptors =
            storage(ctx, "descriptors", keypoint_capacity * DESCRIPTOR_BYTES, wgpu::BufferUsages::COPY_SRC);
        let keypoint_staging =
            Staging::new(ctx, "keypoints staging", KEYPOINTS_AT + keypoint_capacity * KEYPOINT_BYTES);
        let readback_b =
            readback(ctx, "descriptors readback", DESCRIPTORS_AT + keypoint_capacity * DESCRIPTOR_BYTES);
        let cells_group = group(
            ctx,
            cells_pipeline,
            &[
                pyramid.as_entire_binding(),
                scores.as_entire_binding(),
                levels.as_entire_binding(),
                cells.as_entire_binding(),
                wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: cells_params,
                    offset: 0,
                    size: wgpu::BufferSize::new(80),
                }),
                counter.as_entire_binding(),
                cell_out.as_entire_binding(),
                candidates.as_entire_binding(),
            ],
        );
        let descriptor_group = group(
            ctx,
            descriptor_pipeline,
            &[
                blurred.as_entire_binding(),
                levels_b.as_entire_binding(),
                keypoints.as_entire_binding(),
                pattern.as_entire_binding(),
                descriptor_params.as_entire_binding(),
                descriptors.as_entire_binding(),
            ],
        );
        Growable {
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

    fn regrow(&mut self, candidate_capacity: u64, keypoint_capacity: u64) {
        self.grow = Self::make_growable(
            &self.ctx,
            [
                &self.pyramid,
                &self.scores,
                &self.levels,
                &self.cells,
                &self.cells_params,
                &self.counter,
                &self.cell_out,
            ],
            [&self.blurred, &self.levels, &self.pattern, &self.descriptor_params],
            [&self.cells_pipeline, &self.descriptor_pipeline],
            self.cell_count as u64,
            candidate_capacity,
            keypoint_capacity,
        );
        self.write_capacity();
    }

    fn write_capacity(&self) {
        let capacity = self.grow.candidate_capacity.min(u64::from(u32::MAX)) as u32;
        self.ctx.queue.write_buffer(&self.cells_params, 8, &capacity.to_le_bytes());
    }

    /// Also reads the pyramid back with every call, for [`Self::levels`] (stereo matching needs
    /// the levels on the CPU). Costs one copy of all levels (about 1.5 bytes per input pixel).
    pub fn with_pyramid_readback(mut self) -> Self {
        let size = u64::from(self.total_words) * 4;
        self.pyramid_readback = Some(readback(&self.ctx, "pyramid readback", size));
        self
    }

    /// Runs the CPU selection on `threads` threads in all, the calling thread included
    /// (default: three per image, at most the cores the process may use). The output does not
    /// depend on it.
    pub fn with_select_threads(mut self, threads: usize) -> Self {
        self.select_threads = threads.max(1);
        self.pool = None;
        self
    }

    /// Threads the CPU selection runs on, the calling thread included.
    pub fn select_threads(&self) -> usize {
        // A group per thread, at most one per level of every image.
        self.select_threads.min(self.layout.len()).max(1)
    }

    /// The selection's work in each level grows with its area.
    fn pool_weights(&self) -> Vec<u64> {
        let n_levels = self.params.n_levels;
        self.layout
            .iter()
            .enumerate()
            .map(|(li, l)| if self.grids[li % n_levels].is_some() { (l.width * l.height) as u64 } else { 0 })
            .collect()
    }

    /// The unblurred pyramid levels of image `image` of the last call, finest first, when built
    /// [`with_pyramid_readback`](Self::with_pyramid_readback); empty otherwise.
    pub fn levels(&self, image: usize) -> Vec<ImageView<'_>> {
        let Some(view) = &self.pyramid_view else { return Vec::new() };
        let n = self.params.n_levels;
        self.layout[image * n..(image + 1) * n]
            .iter()
            .filter_map(|l| {
                let start = l.offset as usize * 4;
                let data = view.get(start..start + l.width * l.height)?;
                ImageView::packed(data, l.width, l.height).ok()
            })
            .collect()
    }

    /// The device this extractor runs on.
    pub fn context(&self) -> &GpuContext {
        &self.ctx
    }

    /// The parameters.
    pub fn params(&self) -> &OrbParams {
        &self.params
    }

    /// Image size and images per call this extractor was built for.
    pub fn shape(&self) -> (usize, usize, usize) {
        (self.width, self.height, self.images)
    }

    /// GPU time per pass of the last call, when the adapter has timestamp queries.
    pub fn timings(&self) -> Option<GpuTimings> {
        self.timings
    }

    /// Wall time of the steps of the last call.
    pub fn call_timings(&self) -> CallTimings {
        self.call
    }

    /// Workgroups of 64 covering every word of every level, folded into 2-D past 65535.
    fn all_words_grid(&self) -> (u32, u32) {
        folded(self.total_words.div_ceil(64).max(1))
    }

    fn candidates_at(&self) -> u64 {
        (CELLS_AT + self.cell_count.max(1) as u64 * 8).next_multiple_of(256)
    }

    /// A compute pass whose GPU time lands in timestamp slot `pass` (when there are timestamps).
    fn begin_pass<'e>(
        &self,
        encoder: &'e mut wgpu::CommandEncoder,
        label: &str,
        pass: u32,
    ) -> wgpu::ComputePass<'e> {
        let timestamp_writes = self.queries.as_ref().map(|(set, ..)| wgpu::ComputePassTimestampWrites {
            query_set: set,
            beginning_of_pass_write_index: Some(2 * pass),
            end_of_pass_write_index: Some(2 * pass + 1),
        });
        encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(label), timestamp_writes })
    }

    /// Extracts keypoints and descriptors of each of `images` (as many as the extractor was
    /// built for, each of its size) into `out` (resized to match, each cleared first): the same
    /// keypoints, in the same order, with the same descriptors as [`OrbExtractor::extract`].
    /// The three stages in a row: [`detect`](Self::detect), [`LevelPlan::select`] for every
    /// level (the levels spread over the selection threads, see [`Self::with_select_threads`]),
    /// [`describe`](Self::describe).
    ///
    /// [`OrbExtractor::extract`]: orb_features::OrbExtractor::extract
    pub fn extract(&mut self, images: &[ImageView<'_>], out: &mut Vec<Features>) -> Result<(), GpuError> {
        let start = std::time::Instant::now();
        let mut found = std::mem::take(&mut self.found);
        let mut selections = std::mem::take(&mut self.selections);
        // The selection threads get ready while the GPU detects.
        let mut pool = match self.pool.take() {
            Some(pool) => pool,
            None => SelectPool::new(&self.pool_weights(), self.select_threads),
        };
        pool.wake();
        let result = self.detect(images, &mut found).and_then(|()| {
            let detected = std::time::Instant::now();
            let plans = self.plans();
            selections.resize_with(found.len(), LevelSelection::default);
            pool.run(&plans, &mut found, &mut selections)?;
            let selected = std::time::Instant::now();
            self.describe(&selections, out)?;
            let ms = |a: std::time::Instant, b: std::time::Instant| (b - a).as_secs_f64() * 1e3;
            self.call.detect_ms = ms(start, detected);
            self.call.select_ms = ms(detected, selected);
            self.call.describe_ms = ms(selected, std::time::Instant::now());
            Ok(())
        });
        (self.found, self.selections) = (found, selections);
        self.pool = Some(pool);
        result
    }

    /// The selection plan of each level (the same for every image).
    pub fn plans(&self) -> Vec<LevelPlan> {
        self.grids.iter().zip(&self.per_level).map(|(&grid, &wanted)| LevelPlan { grid, wanted }).collect()
    }

    /// Stage 1: uploads `images`, runs the pyramid, FAST and the cells with their moments in one
    /// submission and the Gaussian in a second one (it runs while the corners are read back
    /// into `found`, one entry per image and level, `image · levels + level`).
    pub fn detect(
        &mut self,
        images: &[ImageView<'_>],
        found: &mut Vec<LevelCandidates>,
    ) -> Result<(), GpuError> {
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
        self.ctx.check()?;
        self.call.detect_wait_ms = 0.0;
        if self.pyramid_view.take().is_some()
            && let Some(buffer) = &self.pyramid_readback
        {
            buffer.unmap();
        }
        let mapped = loop {
            let (count, mapped) = self.run_detection(images)?;
            if count <= self.grow.candidate_capacity {
                self.copy_hint = (count + count / 4 + 1024).min(self.grow.candidate_capacity);
                break mapped;
            }
            // More candidates than the buffer holds: grow it and run the frame again.
            self.regrow(count.next_power_of_two(), self.grow.keypoint_capacity);
        };
        let reading = std::time::Instant::now();
        self.read_candidates(mapped, found)?;
        self.call.read_ms = reading.elapsed().as_secs_f64() * 1e3;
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
        let (w, h) = (self.width, self.height);
        let size = (w * h).next_multiple_of(4);
        let copies: Vec<(u64, &wgpu::Buffer, u64, u64)> = (0..images.len())
            .map(|i| {
                ((i * size) as u64, &self.pyramid, u64::from(self.layout[i * levels].offset) * 4, size as u64)
            })
            .collect();
        self.image_staging.write(&self.ctx, encoder, (images.len() * size) as u64, &copies, |dst| {
            for (i, image) in images.iter().enumerate() {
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
        })?;
        self.call.upload_ms = uploading.elapsed().as_secs_f64() * 1e3;
        Ok(())
    }

    /// Pyramid, FAST, cells and moments in one submission, the blur (and the pyramid's copy for
    /// its readback) in the next; reads back the cell table and the candidates of the first.
    /// Returns the number of candidates the GPU found and, when they all fit, the mapped length
    /// of the readback buffer (left mapped for [`Self::select`]).
    fn run_detection(&mut self, images: &[ImageView<'_>]) -> Result<(u64, u64), GpuError> {
        let n_levels = self.params.n_levels;
        let mut encoder = self.ctx.device.create_command_encoder(&Default::default());
        self.upload(images, &mut encoder)?;
        encoder.clear_buffer(&self.counter, 0, None);
        {
            let mut pass = self.begin_pass(&mut encoder, "resize", 0);
            pass.set_pipeline(&self.resize_pipeline);
            for level in 1..n_levels {
                pass.set_bind_group(0, &self.resize_groups[level - 1], &[]);
                pass.dispatch_workgroups(self.layout[level].words().div_ceil(64), 1, self.images as u32);
            }
        }
        {
            let mut pass = self.begin_pass(&mut encoder, "fast", 1);
            pass.set_pipeline(&self.fast_pipeline);
            pass.set_bind_group(0, &self.fast_group, &[]);
            let (x, y) = self.all_words_grid();
            pass.dispatch_workgroups(x, y, 1);
        }
        {
            let mut pass = self.begin_pass(&mut encoder, "cells", 2);
            pass.set_pipeline(&self.cells_pipeline);
            pass.set_bind_group(0, &self.grow.cells_group, &[]);
            let (x, y) = folded(self.cell_count.max(1) as u32);
            pass.dispatch_workgroups(x, y, 1);
        }
        let candidates_at = self.candidates_at();
        let copied = self.copy_hint.min(self.grow.candidate_capacity);
        encoder.copy_buffer_to_buffer(&self.counter, 0, &self.grow.readback_a, 0, 4);
        encoder.copy_buffer_to_buffer(
            &self.cell_out,
            0,
            &self.grow.readback_a,
            CELLS_AT,
            self.cell_count.max(1) as u64 * 8,
        );
        if copied > 0 {
            encoder.copy_buffer_to_buffer(
                &self.grow.candidates,
                0,
                &self.grow.readback_a,
                candidates_at,
                copied * CANDIDATE_BYTES,
            );
        }
        let submission = self.ctx.queue.submit([encoder.finish()]);
        self.image_staging.remap();
        // The Gaussian only feeds the descriptors: a submission of its own, which the GPU runs
        // while the corners travel back and the CPU selects.
        let mut encoder = self.ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = self.begin_pass(&mut encoder, "blur", 3);
            pass.set_pipeline(&self.blur_pipeline);
            pass.set_bind_group(0, &self.blur_group, &[]);
            let (x, y) = self.all_words_grid();
            pass.dispatch_workgroups(x, y, 1);
        }
        if let Some(buffer) = &self.pyramid_readback {
            encoder.copy_buffer_to_buffer(&self.pyramid, 0, buffer, 0, u64::from(self.total_words) * 4);
        }
        self.ctx.queue.submit([encoder.finish()]);
        let mapped = (candidates_at + copied * CANDIDATE_BYTES).next_multiple_of(8);
        let waiting = std::time::Instant::now();
        self.ctx.map_read(&self.grow.readback_a, mapped, Some(submission))?;
        self.call.detect_wait_ms += waiting.elapsed().as_secs_f64() * 1e3;
        let count = {
            let view =
                self.grow.readback_a.get_mapped_range(..8).map_err(|e| GpuError::Lost(e.to_string()))?;
            u64::from(read_u32(&view, 0))
        };
        if count <= copied {
            // The usual case: everything is here and stays mapped for `select`.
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
        let waiting = std::time::Instant::now();
        self.ctx.map_read(&self.grow.readback_a, mapped, Some(submission))?;
        self.call.detect_wait_ms += waiting.elapsed().as_secs_f64() * 1e3;
        Ok((count, mapped))
    }

    /// Copies the corners of every cell out of the mapped readback buffer, per image and level.
    fn read_candidates(&mut self, mapped: u64, found: &mut Vec<LevelCandidates>) -> Result<(), GpuError> {
        let view =
            self.grow.readback_a.get_mapped_range(..mapped).map_err(|e| GpuError::Lost(e.to_string()))?;
        let bytes: &[u8] = &view;
        let cells = bytes.get(CELLS_AT as usize..).unwrap_or_default();
        let candidates = bytes.get(self.candidates_at() as usize..).unwrap_or_default();
        let n_levels = self.params.n_levels;
        found.resize_with(self.images * n_levels, LevelCandidates::default);
        for (li, level) in found.iter_mut().enumerate() {
            level.candidates.clear();
            level.moments.clear();
            let Some(grid) = self.grids[li % n_levels] else { continue };
            let range = self.cell_ranges[li].clone();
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

    /// Stage 3: the descriptors of the keypoints of `selections` (one per image and level, as
    /// [`detect`](Self::detect) returned them) in a second submission; fills `out` (one
    /// [`Features`] per image, keypoints in level-0 pixels, in ORB-SLAM2's order). With
    /// [`with_pyramid_readback`](Self::with_pyramid_readback), the pyramid is mapped afterwards
    /// for [`levels`](Self::levels).
    pub fn describe<S: Borrow<LevelSelection>>(
        &mut self,
        selections: &[S],
        out: &mut Vec<Features>,
    ) -> Result<(), GpuError> {
        let n_levels = self.params.n_levels;
        if selections.len() != self.images * n_levels {
            return Err(GpuError::Input(format!(
                "{} level selections given, {} expected ({} image(s) × {n_levels} levels)",
                selections.len(),
                self.images * n_levels,
                self.images
            )));
        }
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
        let n = self.keypoint_bytes.len() as u64 / KEYPOINT_BYTES;
        if n > self.grow.keypoint_capacity {
            self.regrow(self.grow.candidate_capacity, n.next_power_of_two());
        }
        let mut encoder = self.ctx.device.create_command_encoder(&Default::default());
        let bytes = &self.keypoint_bytes;
        let params = words_to_bytes(&[n as u32, 0, 0, 0]);
        let copies = [
            (0, &self.descriptor_params, 0, 16),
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
            pass.set_pipeline(&self.descriptor_pipeline);
            pass.set_bind_group(0, &self.grow.descriptor_group, &[]);
            pass.dispatch_workgroups(((n * 8) as u32).div_ceil(64).max(1), 1, 1);
        }
        if n > 0 {
            encoder.copy_buffer_to_buffer(
                &self.grow.descriptors,
                0,
                &self.grow.readback_b,
                DESCRIPTORS_AT,
                n * DESCRIPTOR_BYTES,
            );
        }
        if let Some((set, resolve)) = &self.queries {
            encoder.resolve_query_set(set, 0..QUERIES, resolve, 0);
            encoder.copy_buffer_to_buffer(resolve, 0, &self.grow.readback_b, 0, u64::from(QUERIES) * 8);
        }
        let submission = self.ctx.queue.submit([encoder.finish()]);
        self.grow.keypoint_staging.remap();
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
        self.timings = self.queries.as_ref().map(|_| {
            let period = self.ctx.timestamp_period() * 1e-6;
            let ms = |pass: usize| ticks[2 * pass + 1].saturating_sub(ticks[2 * pass]) as f64 * period;
            GpuTimings {
                resize_ms: ms(0),
                fast_ms: ms(1),
                cells_ms: ms(2),
                blur_ms: ms(3),
                descriptors_ms: ms(4),
                detection_span_ms: ticks[5].saturating_sub(ticks[0]) as f64 * period,
            }
        });
        if let Some(buffer) = &self.pyramid_readback {
            // Copied in the blur's submission, which came before the descriptors' and has completed.
            let size = u64::from(self.total_words) * 4;
            self.ctx.map_read(buffer, size, None)?;
            self.pyramid_view =
                Some(buffer.get_mapped_range(..size).map_err(|e| GpuError::Lost(e.to_string()))?);
        }
        Ok(())
    }
}
