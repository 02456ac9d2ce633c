//! Data Flow ORB-SLAM: the facade that composes the member crates.
//!
//! Each stage lives in its own crate and can be used alone; this crate re-exports them under one
//! name and owns the [`system`] that runs a sequence through extraction, tracking and local
//! mapping — pipelined, in real time, or with mapping on its own thread when asked — and the
//! [`vocabulary`] a run recognizes places with.

mod extraction;
mod keyframes;
pub mod map_file;
pub mod pose_graph_io;
pub mod system;
pub mod vocabulary;

pub use bundle_adjust;
pub use dataset_io;
pub use geometry;
pub use gpu_kernels;
pub use loop_closing;
pub use map;
pub use mapping;
pub use metrics;
pub use orb_features;
pub use synth;
pub use tracking;
pub use vx_graph;
