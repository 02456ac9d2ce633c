//! The local mapping thread.
//!
//! This crate will own keyframe insertion, map point culling, triangulation of new points, local
//! bundle adjustment and keyframe culling.
//!
//! Not implemented yet: see the project issue for stereo and RGB-D SLAM.
