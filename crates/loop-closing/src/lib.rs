//! Place recognition and loop closing.
//!
//! This crate will own the bag-of-words vocabulary (DBoW2-compatible), the keyframe database queries,
//! loop detection with covisibility consistency, Sim(3) estimation, loop fusion, essential-graph
//! optimization and global bundle adjustment.
//!
//! Not implemented yet: see the project issue for loop closing.
