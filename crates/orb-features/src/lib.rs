//! ORB feature extraction faithful to ORB-SLAM2, on the CPU.
//!
//! [`OrbExtractor`] reproduces ORB-SLAM2's `ORBextractor` — pyramid by chained bilinear resize with
//! reflected borders, FAST-9 on 30-pixel cells with a threshold fallback, quadtree distribution,
//! intensity-centroid orientation, 7×7 Gaussian, rotated BRIEF — with OpenCV's fixed-point
//! arithmetic, so that keypoints and descriptors match ORB-SLAM2's bit for bit nearly everywhere.
//! Each stage is also a public function on borrowed buffers ([`Pyramid::build`], [`detect_level`],
//! [`compute_orientations`], [`blur_level`], [`compute_descriptors`]) so that a dataflow graph or
//! a GPU implementation can run or replace any of them.
//!
//! [`matching`] has ORB-SLAM2's matcher helpers: Hamming distance, ratio test, window search
//! on a feature grid, and the rotation-consistency histogram.
//!
//! [`graph`] builds the same extraction as a `vx-graph` dataflow graph of 65 nodes (per level:
//! resize, FAST, cell filter, quadtree, angle, Gaussian, descriptor, scale; then a merge), whose
//! output equals [`OrbExtractor`]'s bit for bit.
//!
//! Coordinates are pixels with `(0, 0)` the centre of the top-left pixel, x right, y down.

pub mod blur;
pub mod descriptor;
mod extractor;
pub mod fast;
pub mod graph;
mod image;
pub mod matching;
pub mod orientation;
mod params;
mod pattern;
pub mod pyramid;
pub mod quadtree;
pub mod simd;

pub use descriptor::{Descriptor, distance};
pub use extractor::{
    CELL_SIZE, CellGrid, CellWindow, DetectScratch, ExtractError, Features, Keypoint, LevelKeypoint,
    MIN_IMAGE_SIDE, OrbExtractor, PATCH_SIZE, blur_level, cell_candidates, compute_descriptors,
    compute_orientations, detect_level, distribute_candidates, fast_scores, scale_keypoints,
};
pub use graph::{GrayFrame, OrbGraph};
pub use image::{ImageError, ImageView, PaddedImage, reflect101};
pub use params::{OrbParams, ParamsError};
pub use pyramid::{EDGE_THRESHOLD, Pyramid};

/// The README's example, compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
