//! Per-frame tracking, after ORB-SLAM2's `Tracking`: [`stereo::match_stereo`] (stereo matching
//! of a rectified pair: row band, descriptor distance, SAD refinement with a parabola fit,
//! median-based rejection); [`frame::Frame`] (stereo, RGB-D and monocular construction with a
//! feature grid; [`frame::StereoExtractor`] makes one of a rectified pair);
//! [`search::search_by_projection`] and [`search::search_by_bow`], guided matching of known
//! points into a frame; [`monocular::Initializer`], the two-view start; and
//! [`tracker::Tracker`] — initialization, the motion model, the reference keyframe, the local
//! map, the keyframe decision, relocalization confirmed by the frames after it, and new maps
//! of the atlas after a loss. Local mapping and loop closing are other crates' (`mapping`,
//! `loop-closing`): the tracker owns the map and lends it to them.

pub mod frame;
pub mod mapping_status;
pub mod monocular;
pub mod search;
pub mod stereo;
pub mod tracker;

/// The README's example, compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
