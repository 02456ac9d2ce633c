//! The system's ORB extraction as `vx-graph` dataflow graphs, one run per frame.
//!
//! On the CPU a stereo pair is one graph of two declarations of [`OrbGraph`] (`left/…` and
//! `right/…`, 130 nodes): the executor's workers take the two images' pyramid levels in
//! parallel, and stereo matching then reads the levels the graph left in its instance. A single
//! image (RGB-D, or a stereo frame whose right image is unusable) runs a one-image graph
//! ([`cpu`]). On the GPU the frame runs `gpu_kernels::graph::gpu_orb_graph` ([`gpu`]: detection
//! and descriptors on the GPU queue, the per-level selections on the CPU workers), whose output
//! equals the CPU graph's; when the GPU fails, that frame and every later one go to the CPU
//! graph, with a warning. With an enabled
//! [`Profiler`], every node of every frame lands in the trace.

mod cpu;
mod gpu;

use std::sync::Arc;
use std::time::Instant;

use orb_features::graph::LevelImage;
use orb_features::{GrayFrame, ImageView, OrbParams};
use tracking::frame::Frame;
use tracking::stereo::StereoView;
use vx_graph::{Executor, Profiler};

use crate::system::{Backend, Mode, SequenceSetup, SystemError};
use cpu::{CpuGraph, missing};
use gpu::GpuGraph;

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
            match GpuGraph::open(&setup, mode) {
                Ok((graph, device)) => {
                    name = format!("gpu ({device})");
                    gpu = Some(graph);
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
        let mut warnings: Vec<String> = input.warnings.iter().map(ToString::to_string).collect();
        warnings.append(&mut self.notes);
        let (input, right) = self.checked(input, &mut warnings)?;
        let (w, h) = self.setup.camera.size;
        let gray = |image: dataset_io::GrayImage| GrayFrame { data: image.into_raw(), width: w, height: h };
        let (index, timestamp_s) = (input.index, input.timestamp_s);
        let frame = match right {
            Some(right) => {
                self.stereo_frame(index, timestamp_s, [gray(input.left), gray(right)], &mut warnings)?
            }
            None => {
                let features = self.single_features(index, gray(input.left), initializing, &mut warnings)?;
                self.single_frame(index, timestamp_s, features, input.depth.as_ref(), &mut warnings)
            }
        };
        Ok(Extracted { frame, extract_ms: start.elapsed().as_secs_f64() * 1e3, warnings })
    }

    /// `input` at the sequence's image size and rectified (when the sequence is), with its right
    /// image taken out when stereo tracking can use it. A wrong left image size is an error; a
    /// missing or wrong-sized right image is a warning, and the frame is tracked from its left
    /// image alone.
    fn checked(
        &self,
        mut input: dataset_io::Frame,
        warnings: &mut Vec<String>,
    ) -> Result<(dataset_io::Frame, Option<dataset_io::GrayImage>), SystemError> {
        let (w, h) = self.setup.camera.size;
        let size_of = |image: &dataset_io::GrayImage| (image.width() as usize, image.height() as usize);
        if size_of(&input.left) != (w, h) {
            return Err(SystemError::Config(format!(
                "frame {}: left image is {}×{}, the sequence's is {w}×{h}",
                input.index,
                input.left.width(),
                input.left.height()
            )));
        }
        if let Some(rectification) = &self.setup.rectification {
            let index = input.index;
            let rectify = |table: &geometry::RemapTable, image: &dataset_io::GrayImage| {
                let mut out = Vec::new();
                table.remap(image.as_raw(), &mut out);
                dataset_io::GrayImage::from_raw(w as u32, h as u32, out)
                    .ok_or_else(|| SystemError::Config(format!("frame {index}: rectification failed")))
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
        Ok((input, right))
    }

    /// A stereo frame from its left and right images: features of both on the GPU (when it
    /// works) or the CPU stereo graph, then stereo matching on the pyramid levels they were
    /// extracted from.
    fn stereo_frame(
        &mut self,
        index: usize,
        timestamp_s: f64,
        images: [GrayFrame; 2],
        warnings: &mut Vec<String>,
    ) -> Result<Frame, SystemError> {
        let (camera, frame_no) = (self.setup.camera, index as u64);
        let mut images = Vec::from(images);
        let mut gpu_error = None;
        if let Some(gpu) = &self.gpu {
            let scales = &self.scales;
            let on_gpu = gpu.run(&self.executor, frame_no, images).and_then(|mut features| {
                let right_features = features.pop().unwrap_or_default();
                let left_features = features.pop().unwrap_or_default();
                gpu.with_stereo_levels(|left_levels, right_levels| {
                    Frame::stereo(
                        index,
                        timestamp_s,
                        left_features,
                        left_levels,
                        StereoView { features: &right_features, levels: right_levels },
                        scales,
                        camera,
                    )
                })
            });
            match on_gpu {
                Ok(frame) => return Ok(frame),
                Err(e) => {
                    images = gpu.take_inputs();
                    gpu_error = Some(e);
                }
            }
        }
        if let Some(e) = gpu_error {
            self.drop_gpu(index, &e, warnings);
        }
        let graph = self.stereo.as_ref().ok_or_else(|| missing("stereo graph"))?;
        graph.run(&self.executor, frame_no, images)?;
        let (left_levels, right_levels) = (graph.levels(0)?, graph.levels(1)?);
        Ok(Frame::stereo(
            index,
            timestamp_s,
            graph.take_features(0)?,
            &interiors(&left_levels),
            StereoView { features: &graph.take_features(1)?, levels: &interiors(&right_levels) },
            &self.scales,
            camera,
        ))
    }

    /// The features of a single image: the initializer's graph for a monocular frame offered to
    /// the initializer, else the GPU (when it works) or the CPU one-image graph.
    fn single_features(
        &mut self,
        index: usize,
        image: GrayFrame,
        initializing: bool,
        warnings: &mut Vec<String>,
    ) -> Result<orb_features::Features, SystemError> {
        let frame_no = index as u64;
        let mut images = vec![image];
        if initializing && let Some(graph) = &self.initial {
            graph.run(&self.executor, frame_no, images)?;
            return graph.take_features(0);
        }
        let mut gpu_error = None;
        if let Some(gpu) = self.gpu.as_ref().filter(|g| g.images() == 1) {
            match gpu.run(&self.executor, frame_no, std::mem::take(&mut images)).map(|mut f| f.pop()) {
                Ok(Some(features)) => return Ok(features),
                failed => {
                    images = gpu.take_inputs();
                    gpu_error = Some(failed.err().unwrap_or_else(|| "no features".into()));
                }
            }
        }
        if let Some(e) = gpu_error {
            self.drop_gpu(index, &e, warnings);
        }
        self.single.run(&self.executor, frame_no, images)?;
        self.single.take_features(0)
    }

    /// The tracking frame of a single image's features: with depth from the depth image in
    /// RGB-D mode (when it is usable), else monocular.
    fn single_frame(
        &self,
        index: usize,
        timestamp_s: f64,
        features: orb_features::Features,
        depth: Option<&dataset_io::DepthImage>,
        warnings: &mut Vec<String>,
    ) -> Frame {
        let (camera, scales) = (self.setup.camera, &self.scales);
        let (w, h) = camera.size;
        match (self.mode, depth, self.setup.depth_per_metre) {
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
        }
    }
}

/// The levels' interiors (no border), as stereo matching reads them.
fn interiors<L: std::ops::Deref<Target = LevelImage>>(levels: &[L]) -> Vec<ImageView<'_>> {
    levels.iter().map(|l| l.image.interior()).collect()
}
