//! The shared SLAM map.
//!
//! This crate will own keyframes, map points, observations, the covisibility graph, the spanning
//! tree, the essential graph and the keyframe database, safe to share between the tracking, local
//! mapping and loop closing threads.
//!
//! Not implemented yet: see the project issue for stereo and RGB-D SLAM.
