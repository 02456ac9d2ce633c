//! Data Flow ORB-SLAM: the facade that composes the member crates.
//!
//! Each stage lives in its own crate and can be used alone; this crate re-exports them under one
//! name and owns the [`system`] that runs a sequence through extraction, tracking and local
//! mapping — pipelined, in real time, or with mapping on its own thread when asked — and the
//! [`vocabulary`] a run recognizes places with.
//!
//! # Features
//! - `gpu` (default): ORB extraction on the GPU ([`system::Backend::Gpu`]) through
//!   `gpu_kernels` (wgpu, Vulkan), re-exported as `slam::gpu_kernels`. Without it a GPU run
//!   extracts on the CPU and its summary says why; no wgpu is built.
//! - `synth` (default): the synthetic street renderer, re-exported as `slam::synth`, and the
//!   built-in vocabulary trained on its frames (`vocabulary::builtin`). Without it a run names a
//!   vocabulary file.

mod extraction;
mod keyframes;
pub mod map_file;
pub mod pose_graph_io;
pub mod system;
pub mod vocabulary;

pub use bundle_adjust;
pub use dataset_io;
pub use geometry;
#[cfg(feature = "gpu")]
pub use gpu_kernels;
pub use loop_closing;
pub use map;
pub use mapping;
pub use metrics;
pub use orb_features;
#[cfg(feature = "synth")]
pub use synth;
pub use tracking;
pub use vx_graph;

/// The README's example, compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
