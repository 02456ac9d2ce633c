//! Place recognition and loop closing.
//!
//! Built: the bag-of-words [`vocabulary`] (DBoW2-compatible tree of ORB words: training, ORB-SLAM2's
//! text format, a compact binary form, and the [`map::bow::BowEncoder`] that tracking and the
//! keyframe database use). The keyframe database itself (the inverted file and its queries)
//! lives in the map, which owns the keyframes it indexes.
//!
//! Planned (the loop closing issue): loop detection with covisibility consistency, Sim(3)
//! estimation, loop fusion, essential-graph optimization and global bundle adjustment.

pub mod vocabulary;

pub use vocabulary::{TrainParams, Vocabulary, VocabularyError, Weighting};
