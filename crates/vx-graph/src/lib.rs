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
mod error;
mod exec;
mod pipeline;
mod profile;
mod timeline;

pub use builder::{DataId, GraphBuilder, NodeBuilder, Target};
pub use error::{Direction, GraphError, KernelError};
pub use exec::{Ctx, Executor, Graph, Instance};
pub use pipeline::{Offer, Pipeline};
pub use profile::{Event, Profiler};

/// The README's example, compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
