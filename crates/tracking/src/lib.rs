//! Per-frame tracking.
//!
//! Built so far: [`stereo::match_stereo`], ORB-SLAM2's stereo matching of a rectified pair (row
//! band, descriptor distance, SAD refinement with a parabola fit, median-based rejection);
//! [`frame::Frame`] (stereo, RGB-D and monocular construction with a feature grid); and
//! [`search::search_by_projection`], guided matching of known points into a frame.
//!
//! Still to come with the SLAM issue: frame construction, RGB-D depth association, motion-model,
//! reference-keyframe and local-map tracking, relocalization, the keyframe decision and monocular
//! initialization.

pub mod frame;
pub mod search;
pub mod stereo;
