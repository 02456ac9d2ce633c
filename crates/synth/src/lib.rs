//! Synthetic stereo and RGB-D sequences with exact ground truth.
//!
//! This crate will own a multi-threaded renderer of a textured street world along a trajectory and
//! write the result in KITTI and TUM layouts, so that it is read back by `dataset-io`.
//!
//! Not implemented yet: see the project issue for `synth`.
