//! Bundle adjustment and pose-graph optimization.
//!
//! - [`pose::optimize_pose`]: the motion-only bundle adjustment of ORB-SLAM2's tracking
//!   (monocular and stereo observations, Huber, 4 × 10 iterations with χ² outlier rejection).
//! - [`ba::solve`]: poses and points together (local and global BA), Levenberg–Marquardt with the
//!   Schur complement, fixed poses anchoring the window.
//!
//! Still to come: the Sim(3) pose graph. The crate knows nothing of the map: callers pass points,
//! observations and poses and read the result back.

pub mod ba;
pub mod pose;
