//! ORB extraction on the GPU with wgpu compute, equal byte for byte to the CPU extractor.
//!
//! [`GpuContext`] opens a Vulkan device (or says there is none: [`GpuError::NoAdapter`]);
//! [`GpuOrbExtractor`] runs ORB-SLAM2's extraction with the pyramid, FAST scores, the per-cell
//! threshold fallback with non-maximum suppression, the orientation moments, the Gaussian and the
//! rotated-BRIEF descriptors as WGSL kernels (sources in the top-level `shaders/` folder, see
//! [`shaders`]). Only the quadtree and the per-keypoint angle stay on the CPU. Integer stages use
//! the CPU's fixed-point arithmetic, and the one float stage (the rotated pattern) rounds each
//! product as the CPU does, so [`GpuOrbExtractor::extract`] returns what
//! [`orb_features::OrbExtractor::extract`] returns.
//!
//! [`graph::gpu_orb_graph`] runs the same stages as a `vx-graph` dataflow graph (two GPU nodes,
//! one CPU selection node per level), for pipelines that keep several frames in flight.
//!
//! This crate is the only one that touches wgpu.

mod context;
mod extractor;
pub mod graph;
mod select;
pub mod shaders;
mod staging;

pub use context::{GpuContext, GpuError};
pub use extractor::{CallTimings, GpuOrbExtractor, GpuTimings, LevelCandidates, LevelPlan, LevelSelection};

/// The README's example, compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
