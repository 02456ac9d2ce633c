//! The GPU extraction graph of a frame ([`gpu_orb_graph`]: detection and descriptors on the GPU
//! queue, the per-level selections on CPU workers) and its one instance. Without the crate's
//! `gpu` feature, [`GpuGraph`] cannot be opened and says so.

#[cfg(feature = "gpu")]
pub(super) use with_gpu::GpuGraph;
#[cfg(not(feature = "gpu"))]
pub(super) use without_gpu::GpuGraph;

#[cfg(feature = "gpu")]
mod with_gpu {
    use std::sync::Arc;

    use gpu_kernels::GpuContext;
    use gpu_kernels::graph::{BuiltGpuOrbGraph, gpu_orb_graph};
    use orb_features::{Features, GrayFrame, ImageView};
    use vx_graph::{Executor, Instance};

    use crate::system::{Mode, SequenceSetup};

    /// The GPU graph of a frame and its one instance.
    pub(in crate::extraction) struct GpuGraph {
        built: BuiltGpuOrbGraph,
        instance: Arc<Instance>,
    }

    impl GpuGraph {
        /// The graph for `mode`'s images (two in stereo) on the first Vulkan device, with the
        /// device's name.
        pub(in crate::extraction) fn open(
            setup: &SequenceSetup,
            mode: Mode,
        ) -> Result<(Self, String), String> {
            let images = if mode == Mode::Stereo { 2 } else { 1 };
            let ctx = GpuContext::new().map_err(|e| e.to_string())?;
            let built = gpu_orb_graph(&ctx, setup.orb, setup.camera.size, images, mode == Mode::Stereo, None)
                .map_err(|e| e.to_string())?;
            let instance = Arc::new(built.graph.instance());
            Ok((Self { built, instance }, ctx.name().to_string()))
        }

        /// How many images a run takes.
        pub(in crate::extraction) fn images(&self) -> usize {
            self.built.inputs.len()
        }

        /// Extracts `images` as frame `frame`: one feature set per image. On failure the images
        /// stay in the instance for [`GpuGraph::take_inputs`].
        pub(in crate::extraction) fn run(
            &self,
            executor: &Executor,
            frame: u64,
            images: Vec<GrayFrame>,
        ) -> Result<Vec<Features>, String> {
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

        /// Runs `f` on the pyramid levels (finest first) of the last run's left and right images.
        pub(in crate::extraction) fn with_stereo_levels<R>(
            &self,
            f: impl FnOnce(&[ImageView<'_>], &[ImageView<'_>]) -> R,
        ) -> Result<R, String> {
            let slot = self.instance.read(self.built.gpu).ok_or("the GPU graph has no extractor")?;
            slot.inspect(|e| f(&e.levels(0), &e.levels(1))).map_err(|e| e.to_string())
        }

        /// The images of the last run, back out of the instance (for the CPU after a failure).
        pub(in crate::extraction) fn take_inputs(&self) -> Vec<GrayFrame> {
            let take =
                |&input| self.instance.write(input).map(|mut i| std::mem::take(&mut *i)).unwrap_or_default();
            self.built.inputs.iter().map(take).collect()
        }
    }
}

#[cfg(not(feature = "gpu"))]
mod without_gpu {
    use orb_features::{Features, GrayFrame, ImageView};
    use vx_graph::Executor;

    use crate::system::{Mode, SequenceSetup};

    /// No GPU graph exists in a build without the `gpu` feature: the type has no values.
    pub(in crate::extraction) enum GpuGraph {}

    impl GpuGraph {
        /// Always the error that says the build has no GPU extraction.
        pub(in crate::extraction) fn open(_: &SequenceSetup, _: Mode) -> Result<(Self, String), String> {
            Err("this build of the slam crate has no GPU extraction (its `gpu` feature is off)".into())
        }

        pub(in crate::extraction) fn images(&self) -> usize {
            match *self {}
        }

        pub(in crate::extraction) fn run(
            &self,
            _: &Executor,
            _: u64,
            _: Vec<GrayFrame>,
        ) -> Result<Vec<Features>, String> {
            match *self {}
        }

        pub(in crate::extraction) fn with_stereo_levels<R>(
            &self,
            _: impl FnOnce(&[ImageView<'_>], &[ImageView<'_>]) -> R,
        ) -> Result<R, String> {
            match *self {}
        }

        pub(in crate::extraction) fn take_inputs(&self) -> Vec<GrayFrame> {
            match *self {}
        }
    }
}
