//! The CPU extraction graph of one or two images: [`OrbGraph`] declared once per image, built
//! for CPU workers, with the one instance every frame runs in.

use std::sync::Arc;

use orb_features::graph::{LevelImage, OrbHandles};
use orb_features::{ExtractError, Features, GrayFrame, OrbGraph, OrbParams};
use vx_graph::{Executor, Graph, GraphBuilder, Instance, Target};

use crate::system::{SequenceSetup, SystemError};

/// A CPU extraction graph of one or two images and its one instance.
pub(super) struct CpuGraph {
    graph: Arc<Graph>,
    instance: Arc<Instance>,
    images: Vec<OrbHandles>,
}

impl CpuGraph {
    /// One declaration of [`OrbGraph`] per prefix (`""`, or `"left/"` and `"right/"`).
    pub(super) fn new(setup: &SequenceSetup, orb: OrbParams, prefixes: &[&str]) -> Result<Self, SystemError> {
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
    pub(super) fn run(
        &self,
        executor: &Executor,
        frame: u64,
        images: Vec<GrayFrame>,
    ) -> Result<(), SystemError> {
        for (handles, image) in self.images.iter().zip(images) {
            *self.instance.write(handles.input).ok_or_else(|| missing("input"))? = image;
        }
        Ok(executor.run(&self.graph, &self.instance, frame)?)
    }

    /// The features of image `i` of the last run (taken out of the instance).
    pub(super) fn take_features(&self, i: usize) -> Result<Features, SystemError> {
        let mut out = self.instance.write(self.images[i].output).ok_or_else(|| missing("features"))?;
        Ok(std::mem::take(&mut *out))
    }

    /// The pyramid levels of image `i` of the last run, finest first.
    pub(super) fn levels(
        &self,
        i: usize,
    ) -> Result<Vec<impl std::ops::Deref<Target = LevelImage> + '_>, SystemError> {
        self.images[i]
            .levels
            .iter()
            .map(|&l| self.instance.read(l).ok_or_else(|| missing("pyramid level")))
            .collect()
    }
}

/// The error of a graph that lacks a data object the system reads.
pub(super) fn missing(what: &str) -> SystemError {
    SystemError::Config(format!("the extraction graph has no {what}"))
}
