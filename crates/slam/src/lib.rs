//! Data Flow ORB-SLAM: the facade that composes the member crates.
//!
//! Each stage lives in its own crate and can be used alone; this crate re-exports them under one
//! name and will own the `System` that wires the tracking, local mapping and loop closing threads.
//! Today it offers the data, synthetic-sequence and evaluation layers.

pub use dataset_io;
pub use geometry;
pub use metrics;
pub use orb_features;
pub use synth;
pub use vx_graph;
