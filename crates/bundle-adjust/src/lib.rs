//! Bundle adjustment and pose-graph optimization.
//!
//! - [`pose::optimize_pose`]: the motion-only bundle adjustment of ORB-SLAM2's tracking
//!   (monocular and stereo observations, Huber, 4 × 10 iterations with χ² outlier rejection).
//! - [`ba::solve`]: poses and points together (local and global BA), Levenberg–Marquardt with the
//!   Schur complement, fixed poses anchoring the window.
//! - [`pose_graph::optimize`]: SE(3) pose graphs (the essential graph, g2o files), cost as
//!   GTSAM's `BetweenFactor<Pose3>`, Levenberg–Marquardt with faer's sparse Cholesky, and
//!   [`pose_graph::optimize_sim3`]: Sim(3) graphs, whose similarities correct the scale drift of
//!   monocular loops.
//!
//! The crate knows nothing of the map: callers pass points, observations and poses and read the
//! result back.

pub mod ba;
pub mod pose;
pub mod pose_graph;
mod schur;
mod sparse;

/// The README's example, compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
