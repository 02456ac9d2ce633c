//! Place recognition and loop closing.
//!
//! Built: the bag-of-words [`vocabulary`] (DBoW2-compatible tree of ORB words: training, ORB-SLAM2's
//! text format, a compact binary form, and the [`map::bow::BowEncoder`] that tracking and the
//! keyframe database use). The keyframe database itself (the inverted file and its queries)
//! lives in the map, which owns the keyframes it indexes.
//!
//! Built: loop [`detect`]ion — bag-of-words candidates with covisibility consistency, verified by
//! a rigid motion (stereo: SE(3)) found by RANSAC on keyframe-to-keyframe matches and a guided
//! projection of the candidate's neighbourhood.
//!
//! Built: loop [`correct`]ion in Sim(3) — the loop's group moved, matched points fused, the
//! loop's neighbourhood fused into the moved keyframes, the essential graph optimized
//! (`bundle_adjust::pose_graph`) without the map, points following their keyframes.
//!
//! Built: finding where the route crosses the [`seam`] a merge of two maps leaves open (away from
//! the merge place), where a global BA then closes it.
//!
//! Built: the [`global`] bundle adjustment after a loop, on its own thread, its result carried
//! to the keyframes and points made meanwhile.

pub mod correct;
pub mod detect;
pub mod global;
pub mod seam;
#[cfg(test)]
mod test_support;
pub mod vocabulary;

pub use correct::{LoopCorrection, LoopCorrector, PendingCorrection};
pub use detect::{DetectedLoop, LoopConfig, LoopDetector, LoopSearch, NEIGHBOURS_CHECKED, RefusedLoop};
pub use global::{GLOBAL_BA_ITERATIONS, GlobalBa, GlobalBaReport, OptimizedMap};
pub use seam::{
    OpenSeam, SEAM_BA_ITERATIONS, SEAM_POINTS, SeamCrossing, SeamWatch, find_crossing, loop_crossing,
};
pub use vocabulary::{TrainParams, Vocabulary, VocabularyError, Weighting};

/// The README's example, compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
