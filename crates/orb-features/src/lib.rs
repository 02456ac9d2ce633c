//! ORB feature extraction faithful to ORB-SLAM2, on the CPU.
//!
//! This crate will own the image pyramid, FAST-9 on cells with the threshold fallback, the quadtree
//! distribution, intensity-centroid orientation and rotated BRIEF descriptors, each stage a public
//! function on borrowed buffers, plus Hamming matching helpers and the extraction graph.
//!
//! Not implemented yet: see the project issue for `orb-features`.
