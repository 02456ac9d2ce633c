//! Per-frame tracking.
//!
//! Built so far: [`stereo::match_stereo`], ORB-SLAM2's stereo matching of a rectified pair (row
//! band, descriptor distance, SAD refinement with a parabola fit, median-based rejection);
//! [`frame::Frame`] (stereo, RGB-D and monocular construction with a feature grid); and
//! [`search::search_by_projection`], guided matching of known points into a frame; and a first
//! [`tracker::Tracker`] (stereo initialization, motion model, reference keyframe, local map,
//! keyframe decision), which still loses track in turns without local mapping.
//!
//! Still to come with the SLAM issue: relocalization, robust tracking through turns (with local
//! mapping), and monocular initialization.

pub mod frame;
pub mod mapping_status;
pub mod monocular;
pub mod search;
pub mod stereo;
pub mod tracker;
