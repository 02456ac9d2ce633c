//! The system's ORB extraction as `vx-graph` dataflow graphs, one run per frame.
//!
//! On the CPU a stereo pair is one graph of two declarations of [`OrbGraph`] (`left/…` and
//! `right/…`, 130 nodes): the executor's workers take the two images' pyramid levels in
//! parallel, and stereo matching then reads the levels the graph left in its instance. A single
//! image (RGB-D, or a stereo frame whose right image is unusable) runs a one-image graph. On the
//! GPU the frame runs [`gpu_orb_graph`] (detection and descriptors on the GPU queue, the
//! per-level selections on the CPU workers), whose output equals the CPU graph's; when the GPU
//! fails, that frame and every later one go to the CPU graph, with a warning. With an enabled
//! [`Profiler`], every node of every frame lands in the trace.

use std::sync::Arc;
use std::time::Instant;

use gpu_kernels::GpuContext;
use gpu_kernels::graph::{BuiltGpuOrbGraph, gpu_orb_graph};
use orb_features::graph::{LevelImage, OrbHandles};
use orb_features::{ExtractError, Features, GrayFrame, ImageView, OrbGraph, OrbParams};
use tracking::frame::Frame;
use tracking::stereo::StereoView;
use vx_graph::{Executor, Graph, GraphBuilder, Instance, Profiler, Target};

use crate::system::{Backend, Mode, SequenceSetup, SystemError};

/// A decoded frame turned into a tracking frame, with the time its extraction took.
pub(crate) struct Extracted {
    pub(crate) frame: Frame,
    pub(crate) extract_ms: f64,
    pub(crate) warnings: Vec<String>,
}

/// What became of a frame read from the sequence.
pub(crate) enum Outcome {
    /// A frame ready to track.
    Frame(Box<Extracted>),
    /// A frame that cannot be used (unreadable left image, wrong size): reported, then skipped.
    Unusable(usize, String),
}

/// A CPU extraction graph of one or two images and its one instance.
struct CpuGraph {
    graph: Arc<Graph>,
    instance: Arc<Instance>,
    images: Vec<OrbHandles>,
}

impl CpuGraph {
    fn new(setup: &SequenceSetup, orb: OrbParams, prefixes: &[&str]) -> Result<Self, SystemError> {
        let (w, h) = setup.camera.size;
        let mut g = GraphBuilder::new();
        let images = prefixes
            .iter()
            .map(|prefix| OrbGraph::declare(&mut g, prefix, orb, w, h))
            .collect::<Result<Vec<_>, ExtractError>>()?;
        let graph = Arc::new(g.build(Target::Cpu)?);
        let instance = Arc::new(graph.instance());
        Ok(Self { graph, instance, images })
    }

    /// Extracts `images` (one per declared image, moved in) as frame `frame`.
    fn run(&self, executor: &Executor, frame: u64, images: Vec<GrayFrame>) -> Result<(), SystemError> {
        for (handles, image) in self.images.iter().zip(images) {
            *self.instance.write(handles.input).ok_or_else(|| missing("input"))? = image;
        }
        Ok(executor.run(&self.graph, &self.instance, frame)?)
    }

    /// The features of image `i` of the last run (taken out of the instance).
    fn take_features(&self, i: usize) -> Result<Features, SystemError> {
        let mut out = self.instance.write(self.images[i].output).ok_or_else(|| missing("features"))?;
        Ok(std::mem::take(&mut *out))
    }

    /// The pyramid levels of image `i` of the last run, finest first.
    fn levels(&self, i: usize) -> Result<Vec<impl std::ops::Deref<Target = LevelImage> + '_>, SystemError> {
        self.images[i]
            .levels
            .iter()
            .map(|&l| self.instance.read(l).ok_or_else(|| missing("pyramid level")))
            .collect()
    }
}

fn missing(what: &str) -> SystemError {
    SystemError::Config(format!("the extraction graph has no {what}"))
}

/// The GPU graph of a frame and its one instance.
struct GpuGraph {
    built: BuiltGpuOrbGraph,
    instance: Arc<Instance>,
}

impl GpuGraph {
    /// Extracts `images` as frame `frame`: one feature set per image. On failure the images stay
    /// in the instance for [`GpuGraph::take_inputs`].
    fn run(&self, executor: &Executor, frame: u64, images: Vec<GrayFrame>) -> Result<Vec<Features>, String> {
        for (&input, image) in self.built.inputs.iter().zip(images) {
            *self.instance.write(input).ok_or("the GPU graph has no input")? = image;
        }
        executor.run(&self.built.graph, &self.instance, frame).map_err(|e| e.to_string())?;
        let mut out = self.instance.write(self.built.output).ok_or("the GPU graph has no output")?;
        let features = std::mem::take(&mut *out);
        if features.len() == self.built.inputs.len() {
            Ok(features)
        } else {
            Err(format!("{} feature sets for {} images", features.len(), self.built.inputs.len()))
        }
    }

    /// Runs `f` on the instance's extractor (its pyramid, after a run with readback).
    fn inspect<R>(&self, f: impl FnOnce(&gpu_kernels::GpuOrbExtractor) -> R) -> Result<R, String> {
        let slot = self.instance.read(self.built.gpu).ok_or("the GPU graph has no extractor")?;
        slot.inspect(f)
    }

    /// The images of the last run, back out of the instance (for the CPU after a failure).
    fn take_inputs(&self) -> Vec<GrayFrame> {
        let take =
            |&input| self.instance.write(input).map(|mut i| std::mem::take(&mut *i)).unwrap_or_default();
        self.built.inputs.iter().map(take).collect()
    }
}

/// The extraction graphs of a run, the executor that runs them, and what the run said about
/// its backend.
pub(crate) struct Extraction {
    executor: Executor,
    /// `left/…` + `right/…` in stereo mode, else `None`.
    stereo: Option<CpuGraph>,
    /// One image: RGB-D, monocular, and stereo frames without a usable right image.
    single: CpuGraph,
    /// Monocular: the one-image graph with twice the features, for the frames offered to the
    /// initializer (ORB-SLAM2's `mpIniORBextractor`).
    initial: Option<CpuGraph>,
    gpu: Option<GpuGraph>,
    scales: Vec<f32>,
    /// What ran, e.g. `gpu (NVIDIA H100 …)` or `cpu`.
    pub(crate) backend: String,
    /// Said once, with the next frame's warnings (the GPU fallback).
    notes: Vec<String>,
    setup: SequenceSetup,
    mode: Mode,
}

impl Extraction {
    /// The graphs for `mode` on `backend`, run by as many CPU workers as the process may use
    /// (and the GPU queue for the GPU backend), recording into `profiler`.
    pub(crate) fn new(
        setup: SequenceSetup,
        mode: Mode,
        backend: Backend,
        profiler: Arc<Profiler>,
    ) -> Result<Self, SystemError> {
        let workers = std::thread::available_parallelism().map_or(2, |n| n.get()).max(2);
        let (mut gpu, mut notes, mut name) = (None, Vec::new(), "cpu".to_string());
        if backend == Backend::Gpu {
            let images = if mode == Mode::Stereo { 2 } else { 1 };
            let opened = GpuContext::new().and_then(|ctx| {
                let built =
                    gpu_orb_graph(&ctx, setup.orb, setup.camera.size, images, mode == Mode::Stereo, None)?;
                Ok((ctx.name().to_string(), built))
            });
            match opened {
                Ok((device, built)) => {
                    name = format!("gpu ({device})");
                    let instance = Arc::new(built.graph.instance());
                    gpu = Some(GpuGraph { built, instance });
                }
                Err(e) => notes.push(format!("GPU extraction unavailable ({e}); extracting on the CPU")),
            }
        }
        let executor = Executor::new(workers, gpu.is_some(), profiler)?;
        let stereo = if mode == Mode::Stereo {
            Some(CpuGraph::new(&setup, setup.orb, &["left/", "right/"])?)
        } else {
            None
        };
        let initial = if mode == Mode::Monocular {
            let orb = OrbParams { n_features: 2 * setup.orb.n_features, ..setup.orb };
            Some(CpuGraph::new(&setup, orb, &[""])?)
        } else {
            None
        };
        Ok(Self {
            executor,
            stereo,
            single: CpuGraph::new(&setup, setup.orb, &[""])?,
            initial,
            gpu,
            scales: setup.orb.scales(),
            backend: name,
            notes,
            setup,
            mode,
        })
    }

    /// The GPU failed on frame `index`: say so and use the CPU from now on.
    fn drop_gpu(&mut self, index: usize, error: &str, warnings: &mut Vec<String>) {
        warnings.push(format!(
            "frame {index}: GPU extraction failed ({error}); extracting on the CPU from now on"
        ));
        self.gpu = None;
    }

    /// Extracts a decoded frame; a frame that cannot be read or used becomes `Unusable`. With
    /// `initializing` a monocular frame gets the initializer's twice-the-features extraction
    /// (on the CPU).
    pub(crate) fn outcome(
        &mut self,
        index: usize,
        frame: Result<dataset_io::Frame, dataset_io::Error>,
        initializing: bool,
    ) -> Outcome {
        match frame.map_err(SystemError::from).and_then(|f| self.extract(f, initializing)) {
            Ok(extracted) => Outcome::Frame(Box::new(extracted)),
            Err(error) => Outcome::Unusable(index, error.to_string()),
        }
    }

    fn extract(&mut self, input: dataset_io::Frame, initializing: bool) -> Result<Extracted, SystemError> {
        let start = Instant::now();
        let camera = self.setup.camera;
        let (w, h) = camera.size;
        let mut warnings: Vec<String> = input.warnings.iter().map(ToString::to_string).collect();
        warnings.append(&mut self.notes);
        let size_of = |image: &dataset_io::GrayImage| (image.width() as usize, image.height() as usize);
        if size_of(&input.left) != (w, h) {
            return Err(SystemError::Config(format!(
                "frame {}: left image is {}×{}, the sequence's is {w}×{h}",
                input.index,
                input.left.width(),
                input.left.height()
            )));
        }
        let mut input = input;
        if let Some(rectification) = &self.setup.rectification {
            let rectify = |table: &geometry::RemapTable, image: &dataset_io::GrayImage| {
                let mut out = Vec::new();
                table.remap(image.as_raw(), &mut out);
                dataset_io::GrayImage::from_raw(w as u32, h as u32, out).ok_or_else(|| {
                    SystemError::Config(format!("frame {}: rectification failed", input.index))
                })
            };
            input.left = rectify(&rectification.left, &input.left)?;
            if let Some(right) = input.right.take() {
                input.right = Some(if size_of(&right) == (w, h) {
                    rectify(&rectification.right, &right)?
                } else {
                    right
                });
            }
        }
        let right = match (self.mode, input.right.take()) {
            (Mode::Stereo, Some(right)) if size_of(&right) == (w, h) => Some(right),
            (Mode::Stereo, Some(right)) => {
                warnings.push(format!(
                    "frame {}: right image is {}×{}, not {w}×{h}; tracked from the left image alone",
                    input.index,
                    right.width(),
                    right.height()
                ));
                None
            }
            (Mode::Stereo, None) => {
                // The reader said why (a missing or unreadable file); add what happens next.
                let why = warnings.pop().unwrap_or_else(|| format!("frame {}: no right image", input.index));
                warnings.push(format!("{why}; tracked from the left image alone"));
                None
            }
            (Mode::Rgbd | Mode::Monocular, _) => None,
        };
        let (index, timestamp_s, frame_no) = (input.index, input.timestamp_s, input.index as u64);
        let gray = |image: dataset_io::GrayImage| GrayFrame { data: image.into_raw(), width: w, height: h };
        let left = gray(input.left);
        let scales = &self.scales;
        let done =
            |frame, warnings| Extracted { frame, extract_ms: start.elapsed().as_secs_f64() * 1e3, warnings };
        let mut gpu_error = None;
        if let Some(right) = right {
            let mut images = vec![left, gray(right)];
            if let Some(gpu) = &self.gpu {
                let on_gpu = gpu.run(&self.executor, frame_no, images).and_then(|mut features| {
                    let right_features = features.pop().unwrap_or_default();
                    let left_features = features.pop().unwrap_or_default();
                    gpu.inspect(|e| {
                        Frame::stereo(
                            index,
                            timestamp_s,
                            left_features,
                            &e.levels(0),
                            StereoView { features: &right_features, levels: &e.levels(1) },
                            scales,
                            camera,
                        )
                    })
                });
                match on_gpu {
                    Ok(frame) => return Ok(done(frame, warnings)),
                    Err(e) => {
                        images = gpu.take_inputs();
                        gpu_error = Some(e);
                    }
                }
            }
            if let Some(e) = gpu_error {
                self.drop_gpu(index, &e, &mut warnings);
            }
            let graph = self.stereo.as_ref().ok_or_else(|| missing("stereo graph"))?;
            graph.run(&self.executor, frame_no, images)?;
            let (left_levels, right_levels) = (graph.levels(0)?, graph.levels(1)?);
            let frame = Frame::stereo(
                index,
                timestamp_s,
                graph.take_features(0)?,
                &interiors(&left_levels),
                StereoView { features: &graph.take_features(1)?, levels: &interiors(&right_levels) },
                &self.scales,
                camera,
            );
            return Ok(done(frame, warnings));
        }
        let mut images = vec![left];
        let mut features = None;
        if initializing && let Some(graph) = &self.initial {
            graph.run(&self.executor, frame_no, std::mem::take(&mut images))?;
            features = Some(graph.take_features(0)?);
        } else if let Some(gpu) = self.gpu.as_ref().filter(|g| g.built.inputs.len() == 1) {
            match gpu.run(&self.executor, frame_no, std::mem::take(&mut images)).map(|mut f| f.pop()) {
                Ok(Some(f)) => features = Some(f),
                failed => {
                    images = gpu.take_inputs();
                    gpu_error = Some(failed.err().unwrap_or_else(|| "no features".into()));
                }
            }
        }
        if let Some(e) = gpu_error {
            self.drop_gpu(index, &e, &mut warnings);
        }
        let features = match features {
            Some(f) => f,
            None => {
                self.single.run(&self.executor, frame_no, images)?;
                self.single.take_features(0)?
            }
        };
        let scales = &self.scales;
        let frame = match (self.mode, &input.depth, self.setup.depth_per_metre) {
            (Mode::Rgbd, Some(depth), Some(per_metre))
                if (depth.width() as usize, depth.height() as usize) == (w, h) =>
            {
                let metres: Vec<f32> =
                    depth.as_raw().iter().map(|&d| (f64::from(d) / per_metre) as f32).collect();
                Frame::rgbd(index, timestamp_s, features, &metres, scales, camera)
            }
            (Mode::Rgbd, _, _) => {
                warnings
                    .push(format!("frame {index}: no usable depth image; tracked from the gray image alone"));
                Frame::monocular(index, timestamp_s, features, scales, camera)
            }
            (Mode::Stereo | Mode::Monocular, _, _) => {
                Frame::monocular(index, timestamp_s, features, scales, camera)
            }
        };
        Ok(done(frame, warnings))
    }
}

/// The levels' interiors (no border), as stereo matching reads them.
fn interiors<L: std::ops::Deref<Target = LevelImage>>(levels: &[L]) -> Vec<ImageView<'_>> {
    levels.iter().map(|l| l.image.interior()).collect()
}
