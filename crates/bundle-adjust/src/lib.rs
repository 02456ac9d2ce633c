//! Sparse bundle adjustment and pose-graph optimization.
//!
//! This crate will own a sparse Levenberg-Marquardt solver with the Schur complement: motion-only,
//! local and global bundle adjustment and the Sim(3) pose graph. It knows nothing of the map: callers
//! build a problem of poses, points and observations and read the result back.
//!
//! Not implemented yet: see the project issue for stereo and RGB-D SLAM.
