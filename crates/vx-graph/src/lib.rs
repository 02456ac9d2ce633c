//! Generic dataflow runtime in the spirit of OpenVX.
//!
//! This crate will own typed data objects allocated once per graph instance, nodes with CPU and GPU
//! implementations, graph verification, a scheduler over a worker pool that batches consecutive GPU
//! nodes, pipelining of several frames in flight, and per-node profiling. It knows nothing about ORB.
//!
//! Not implemented yet: see the project issue for `vx-graph`.
