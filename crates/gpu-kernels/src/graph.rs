//! The GPU extraction as a `vx-graph` dataflow graph.
//!
//! `gpu/detect` (GPU queue: upload, pyramid, FAST, cells with their moments, Gaussian — one
//! submission, then the corners read back), one `select/I/L` node per image `I` and level `L` on
//! the CPU workers (quadtree, angle, rotation — the levels in parallel), then `gpu/describe` (GPU
//! queue: the descriptors, the second submission). Each graph instance, i.e. each frame in flight
//! in a [`vx_graph::Pipeline`], owns its GPU buffers, so the uploads and readbacks of one frame
//! overlap the CPU selections and the GPU work of the others. The output equals
//! [`orb_features::OrbExtractor`]'s for each image. With a [`Profiler`], the passes' GPU times
//! (timestamp queries) go into the trace on a `gpu passes` track.

use std::sync::{Arc, Mutex};

use orb_features::quadtree::Quadtree;
use orb_features::{Features, GrayFrame, ImageView, OrbParams};
use vx_graph::{DataId, GraphBuilder, KernelError, Profiler, Target};

use crate::context::{GpuContext, GpuError};
use crate::extractor::{GpuOrbExtractor, GpuTimings, LevelCandidates, LevelSelection};

/// A frame's GPU extractor (made when the graph instance is), or why there is none.
pub struct GpuSlot(Mutex<(Result<GpuOrbExtractor, GpuError>, u64)>);

impl GpuSlot {
    /// Runs `f` on the extractor and the profiler time the detection ended (set by `f`).
    fn with<R>(
        &self,
        f: impl FnOnce(&mut GpuOrbExtractor, &mut u64) -> Result<R, GpuError>,
    ) -> Result<R, KernelError> {
        let mut guard = self.0.lock().map_err(|_| KernelError::failed(poisoned()))?;
        let (extractor, detect_end_ns) = &mut *guard;
        match extractor {
            Ok(extractor) => f(extractor, detect_end_ns).map_err(KernelError::failed),
            Err(e) => Err(KernelError::failed(e.clone())),
        }
    }

    /// Runs `f` on the frame's extractor after a run — to read its pyramid
    /// ([`GpuOrbExtractor::levels`], with `pyramid_readback`) — or says why there is none: the
    /// error that kept the instance from opening its extractor.
    pub fn inspect<R>(&self, f: impl FnOnce(&GpuOrbExtractor) -> R) -> Result<R, GpuError> {
        let guard = self.0.lock().map_err(|_| poisoned())?;
        match &guard.0 {
            Ok(extractor) => Ok(f(extractor)),
            Err(e) => Err(e.clone()),
        }
    }
}

/// The slot's lock after a node panicked while holding it.
fn poisoned() -> GpuError {
    GpuError::Lost("a GPU node panicked while it held the extractor".into())
}

/// The GPU extraction graph with the handles a caller feeds and reads.
pub struct BuiltGpuOrbGraph {
    /// The verified graph.
    pub graph: Arc<vx_graph::Graph>,
    /// One input per image of a call (left, right for a stereo pair).
    pub inputs: Vec<DataId<GrayFrame>>,
    /// One [`Features`] per image.
    pub output: DataId<Vec<Features>>,
    /// The instance's extractor, for [`GpuSlot::inspect`] after a run.
    pub gpu: DataId<GpuSlot>,
}

/// Builds the GPU extraction graph for `images` images of `width × height` per frame. The
/// parameters and size are checked here, with a clear error; each instance then opens its own
/// buffers on `ctx`. With `pyramid_readback` each run also maps the pyramid back (what stereo
/// matching reads: [`GpuSlot::inspect`]). An executor for it needs its GPU queue
/// (`Executor::new(_, true, _)`).
pub fn gpu_orb_graph(
    ctx: &GpuContext,
    params: OrbParams,
    (width, height): (usize, usize),
    images: usize,
    pyramid_readback: bool,
    profiler: Option<Arc<Profiler>>,
) -> Result<BuiltGpuOrbGraph, GpuError> {
    // Fails here, once, on what every instance would fail on.
    let probe = GpuOrbExtractor::new(ctx, params, width, height, images)?;
    let plans = probe.plans();
    drop(probe);
    let n_levels = params.n_levels;
    let mut g = GraphBuilder::new();
    let inputs: Vec<DataId<GrayFrame>> = (0..images)
        .map(|i| {
            let input = g.input(&format!("image/{i}"), GrayFrame::default);
            g.set_shape(input, &[width, height]);
            input
        })
        .collect();
    let ctx_for_init = ctx.clone();
    let gpu = g.data("gpu", move || {
        let extractor = GpuOrbExtractor::new(&ctx_for_init, params, width, height, images);
        let extractor =
            if pyramid_readback { extractor.map(GpuOrbExtractor::with_pyramid_readback) } else { extractor };
        GpuSlot(Mutex::new((extractor, 0)))
    });
    let found = g.data("candidates", Vec::<LevelCandidates>::new);
    let output = g.data("features", Vec::<Features>::new);

    let mut detect = g.node("gpu/detect");
    for &input in &inputs {
        detect = detect.reads_shaped(input, &[width, height]);
    }
    let detect_inputs = inputs.clone();
    let detect_profiler = profiler.clone();
    detect
        .writes(gpu)
        .writes(found)
        .kernel(Target::Gpu, move |c| {
            let frames: Vec<_> = detect_inputs.iter().map(|&i| c.read(i)).collect::<Result<_, _>>()?;
            let views: Vec<ImageView<'_>> = frames
                .iter()
                .map(|f| ImageView::packed(&f.data, f.width, f.height))
                .collect::<Result<_, _>>()
                .map_err(KernelError::failed)?;
            let slot = c.write(gpu)?;
            let mut out = c.write(found)?;
            slot.with(|e, detect_end_ns| {
                e.detect(&views, &mut out)?;
                *detect_end_ns = detect_profiler.as_ref().map_or(0, |p| p.now_ns());
                Ok(())
            })
        })
        .add();

    let mut selections = Vec::with_capacity(images * n_levels);
    for image in 0..images {
        for (level, plan) in plans.iter().copied().enumerate() {
            let li = image * n_levels + level;
            let selection = g.data(&format!("selection/{image}/{level}"), LevelSelection::default);
            // The quadtree's working memory, one per node and frame in flight (written, never read).
            let tree = g.data(&format!("tree/{image}/{level}"), Quadtree::default);
            g.node(&format!("select/{image}/{level}"))
                .reads(found)
                .writes(selection)
                .writes(tree)
                .kernel(Target::Cpu, move |c| {
                    let found = c.read(found)?;
                    let level = found.get(li).ok_or("no candidates for the level")?;
                    let mut out = c.write(selection)?;
                    plan.select(level, &mut *c.write(tree)?, &mut out);
                    Ok(())
                })
                .add();
            selections.push(selection);
        }
    }

    let mut describe = g.node("gpu/describe").reads(gpu);
    for &s in &selections {
        describe = describe.reads(s);
    }
    describe
        .writes(output)
        .kernel(Target::Gpu, move |c| {
            let slot = c.read(gpu)?;
            let guards: Vec<_> = selections.iter().map(|&s| c.read(s)).collect::<Result<_, _>>()?;
            let chosen: Vec<&LevelSelection> = guards.iter().map(|g| &**g).collect();
            let mut out = c.write(output)?;
            slot.with(|e, detect_end_ns| {
                e.describe(&chosen, &mut out)?;
                if let (Some(p), Some(t)) = (&profiler, e.timings()) {
                    record_passes(p, c.frame(), t, *detect_end_ns);
                }
                Ok(())
            })
        })
        .add();

    let graph = g.build(Target::Gpu).map_err(|e| GpuError::Input(e.to_string()))?;
    Ok(BuiltGpuOrbGraph { graph: Arc::new(graph), inputs, output, gpu })
}

/// Puts the GPU passes of a frame on the `gpu passes` track: the four detection passes back to
/// back, ending when their readback returned (`detect_end_ns`), and the descriptor pass ending
/// now. The durations are the GPU's own (timestamp queries); the placement is the host's view.
fn record_passes(profiler: &Profiler, frame: u64, t: GpuTimings, detect_end_ns: u64) {
    let ns = |ms: f64| (ms * 1e6) as u64;
    let detection =
        [("resize", t.resize_ms), ("fast", t.fast_ms), ("cells", t.cells_ms), ("blur", t.blur_ms)];
    let mut start = detect_end_ns.saturating_sub(detection.iter().map(|&(_, ms)| ns(ms)).sum());
    for (name, ms) in detection {
        profiler.record_span("gpu passes", name, Target::Gpu, frame, start, start + ns(ms));
        start += ns(ms);
    }
    let end = profiler.now_ns();
    let start = end.saturating_sub(ns(t.descriptors_ms));
    profiler.record_span("gpu passes", "descriptors", Target::Gpu, frame, start, end);
}
