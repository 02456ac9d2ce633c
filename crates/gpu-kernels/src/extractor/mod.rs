//! ORB extraction with every pixel stage on the GPU, equal to [`OrbExtractor`] byte for byte:
//! the [`GpuOrbExtractor`] type and its public methods. The submodules hold what they drive: the
//! level layout, the buffers, the pipelines, the detection and description passes, the CPU
//! selection's types and the timings.
//!
//! [`OrbExtractor`]: orb_features::OrbExtractor

mod buffers;
mod describe;
mod detect;
mod layout;
mod pipelines;
mod selection;
mod timings;

use std::borrow::Borrow;

use orb_features::pyramid::level_size;
use orb_features::{ExtractError, Features, ImageView, MIN_IMAGE_SIDE, OrbParams};

use crate::context::{GpuContext, GpuError};
use crate::select::SelectPool;

use buffers::{Buffers, Growable, readback};
use layout::Layout;
use pipelines::{FixedGroups, Pipelines};
pub use selection::{LevelCandidates, LevelPlan, LevelSelection};
use timings::Queries;
pub use timings::{CallTimings, GpuTimings};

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
    layout: Layout,
    buffers: Buffers,
    pipelines: Pipelines,
    groups: FixedGroups,
    grow: Growable,
    /// Timestamp queries, when the adapter has them.
    queries: Option<Queries>,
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

/// Threads for the CPU selection by default: three per image (level 0 is about a third of an
/// image's work, so more would not shorten the call), at most the cores the process may use.
fn default_select_threads(images: usize) -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get()).min(3 * images)
}

/// Fails unless `params` are valid and `images` images of `width × height` pixels fit the
/// kernels.
fn check_shape(params: &OrbParams, width: usize, height: usize, images: usize) -> Result<(), GpuError> {
    params.validate().map_err(|e| GpuError::Input(e.to_string()))?;
    if width < MIN_IMAGE_SIDE || height < MIN_IMAGE_SIDE || width > 0xffff || height > 0xffff {
        return Err(GpuError::Input(
            ExtractError::TooSmall { width, height, min: MIN_IMAGE_SIDE }.to_string(),
        ));
    }
    if images == 0 {
        return Err(GpuError::Input("the GPU extractor needs at least one image per call".into()));
    }
    Ok(())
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
        check_shape(&params, width, height, images)?;
        let ctx = ctx.clone();
        let scales = params.scales();
        let n_levels = params.n_levels;
        let sizes: Vec<(usize, usize)> = scales.iter().map(|&s| level_size(width, height, s)).collect();
        let layout = Layout::new(&sizes, images);
        let buffers = Buffers::new(&ctx, &params, &layout, &sizes, width * height, images);
        let pipelines = Pipelines::new(&ctx);
        let groups = FixedGroups::new(&ctx, &pipelines, &buffers, n_levels);
        let queries = Queries::new(&ctx);
        // A first guess for the buffers that grow: a sixth of the level pixels as candidates.
        let candidate_capacity = (u64::from(layout.total_words) * 4 / 6).max(4096);
        let keypoint_capacity = (images * (params.n_features + 64 * n_levels)) as u64;
        let grow = Growable::new(
            &ctx,
            &pipelines,
            &buffers,
            layout.cell_count,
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
            buffers,
            pipelines,
            groups,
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

    /// Also reads the pyramid back with every call, for [`Self::levels`] (stereo matching needs
    /// the levels on the CPU). Costs one copy of all levels (about 1.5 bytes per input pixel).
    pub fn with_pyramid_readback(mut self) -> Self {
        let size = u64::from(self.layout.total_words) * 4;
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
        self.select_threads.min(self.layout.levels.len()).max(1)
    }

    /// The selection's work in each level grows with its area.
    fn pool_weights(&self) -> Vec<u64> {
        let n_levels = self.params.n_levels;
        self.layout
            .levels
            .iter()
            .enumerate()
            .map(
                |(li, l)| {
                    if self.layout.grids[li % n_levels].is_some() { (l.width * l.height) as u64 } else { 0 }
                },
            )
            .collect()
    }

    /// The unblurred pyramid levels of image `image` of the last call, finest first, when built
    /// [`with_pyramid_readback`](Self::with_pyramid_readback); empty otherwise.
    pub fn levels(&self, image: usize) -> Vec<ImageView<'_>> {
        let Some(view) = &self.pyramid_view else { return Vec::new() };
        let n = self.params.n_levels;
        self.layout.levels[image * n..(image + 1) * n]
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
        self.layout
            .grids
            .iter()
            .zip(&self.per_level)
            .map(|(&grid, &wanted)| LevelPlan { grid, wanted })
            .collect()
    }

    /// Stage 1: uploads `images`, runs the pyramid, FAST and the cells with their moments in one
    /// submission and the Gaussian in a second one (it runs while the corners are read back
    /// into `found`, one entry per image and level, `image · levels + level`).
    pub fn detect(
        &mut self,
        images: &[ImageView<'_>],
        found: &mut Vec<LevelCandidates>,
    ) -> Result<(), GpuError> {
        self.check_images(images)?;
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
        let n = self.pack_keypoints(selections, out);
        if n > self.grow.keypoint_capacity {
            self.regrow(self.grow.candidate_capacity, n.next_power_of_two());
        }
        let submission = self.submit_descriptors(n)?;
        self.read_descriptors(n, submission, out)?;
        self.map_pyramid()
    }
}
