//! A dataflow graph runtime in the spirit of OpenVX.
//!
//! - [`GraphBuilder`] declares typed data objects ([`DataId`]) and nodes that read and write them,
//!   each with one or more implementations for a [`Target`] (CPU worker or GPU queue).
//!   [`GraphBuilder::build`] verifies the graph — every input produced exactly once or a graph
//!   input, no cycle, types and shapes agree — and chooses an implementation per node, with errors
//!   that name the node.
//! - A [`Graph`] is immutable; an [`Instance`] holds the data objects of one frame, allocated once.
//! - An [`Executor`] runs ready nodes on a pool of CPU threads, the oldest run's first and within
//!   a run the node declared first; GPU nodes go to one GPU queue thread, where nodes of a frame
//!   that become ready while a batch runs join that batch.
//! - A [`Pipeline`] keeps several instances in flight: frame k+1 runs while frame k is consumed;
//!   outputs come back in input order; a real-time source drops the older waiting frame.
//! - A [`Profiler`] records every node's start and end per worker track, as CSV or as a Chrome /
//!   Perfetto trace.
//!
//! The runtime knows nothing about images or features: kernels are closures over a [`Ctx`].

mod builder;
mod exec;
mod pipeline;
mod profile;
mod timeline;

pub use builder::{DataId, GraphBuilder, NodeBuilder, Target};
pub use exec::{Ctx, Executor, Graph, Instance};
pub use pipeline::{Offer, Pipeline};
pub use profile::{Event, Profiler};

/// Why a graph cannot be built or run. Every variant names the node or data object concerned.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum GraphError {
    /// Two nodes have the same name.
    #[error("two nodes are named `{0}`")]
    DuplicateNode(String),
    /// No node has this name.
    #[error("the graph has no node `{0}`")]
    UnknownNode(String),
    /// A node names a data object that does not exist.
    #[error("node `{node}` uses `{data}`, which is not a data object of the graph")]
    UnknownData {
        /// The node.
        node: String,
        /// The missing name.
        data: String,
    },
    /// A port's type differs from the data object's.
    #[error("node `{node}` expects `{data}` to be {expected}, it is {found}")]
    TypeMismatch {
        /// The node.
        node: String,
        /// The data object.
        data: String,
        /// The port's type.
        expected: String,
        /// The data object's type.
        found: String,
    },
    /// A port's shape differs from the data object's.
    #[error("node `{node}` expects `{data}` of shape {expected:?}, it has {found:?}")]
    ShapeMismatch {
        /// The node.
        node: String,
        /// The data object.
        data: String,
        /// The port's shape.
        expected: Vec<usize>,
        /// The data object's shape.
        found: Vec<usize>,
    },
    /// A node reads a data object that nothing produces.
    #[error("node `{node}` reads `{data}`, which no node produces and which is not a graph input")]
    MissingProducer {
        /// The node.
        node: String,
        /// The data object.
        data: String,
    },
    /// Two nodes write the same data object.
    #[error("`{data}` is written by both `{}` and `{}`", nodes[0], nodes[1])]
    MultipleProducers {
        /// The data object.
        data: String,
        /// The two writers.
        nodes: [String; 2],
    },
    /// A node writes a graph input.
    #[error("node `{node}` writes `{data}`, a graph input")]
    WritesInput {
        /// The node.
        node: String,
        /// The input.
        data: String,
    },
    /// The nodes listed form or depend on a cycle.
    #[error("the graph has a cycle through {0:?}")]
    Cycle(Vec<String>),
    /// A node has no implementation at all.
    #[error("node `{0}` has no implementation")]
    NoImplementation(String),
    /// A kernel reported an error.
    #[error("node `{node}` failed: {message}")]
    NodeFailed {
        /// The node.
        node: String,
        /// What it said.
        message: String,
    },
    /// A worker thread could not be started or stopped early.
    #[error("worker threads: {0}")]
    Thread(String),
}
