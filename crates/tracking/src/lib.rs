//! Per-frame tracking.
//!
//! This crate will own frame construction, stereo and RGB-D matching, motion-model, reference-keyframe
//! and local-map tracking, relocalization, the keyframe decision and monocular initialization.
//!
//! Not implemented yet: see the project issue for stereo and RGB-D SLAM.
