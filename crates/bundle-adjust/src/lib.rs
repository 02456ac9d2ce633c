//! Bundle adjustment and pose-graph optimization.
//!
//! Built so far: [`pose::optimize_pose`], the motion-only bundle adjustment of ORB-SLAM2's
//! tracking (monocular and stereo observations, Huber, 4 × 10 iterations with χ² outlier
//! rejection). Still to come: the sparse Levenberg–Marquardt with Schur complement for local and
//! global BA and the Sim(3) pose graph. The crate knows nothing of the map: callers pass points,
//! observations and poses and read the result back.

pub mod pose;
