//! GPU implementations of the ORB extraction nodes, on wgpu compute.
//!
//! This crate will own wgpu device setup and the GPU nodes of the extraction graph (WGSL sources in
//! the top-level `shaders/` folder). It is the only crate that touches wgpu.
//!
//! Not implemented yet: see the project issue for `gpu-kernels`.
