//! Geometry shared by every stage: rigid and similarity transforms, trajectories and alignment.
//!
//! Transforms are nalgebra types in `f64`, named for what they map: a `world_from_camera` pose takes
//! a `point_in_camera` to a `point_in_world`. Positions are in metres, times in seconds.
//!
//! Camera models ([`Pinhole`], [`StereoRig`], radial-tangential [`RadTan`] distortion and
//! [`StereoRectification`] of a calibrated pair) and the SE(3) exponential ([`se3_exp`],
//! [`se3_log`], twists `(ω, υ)` with left perturbations as g2o) are here, and camera pose from
//! 3-D–2-D correspondences ([`pnp`]: EPnP and its RANSAC), and the two-view reconstruction of
//! monocular initialization ([`two_view`]: homography or fundamental matrix by RANSAC, motion by
//! triangulation checks). [`Sim3`] similarities, with their exponential and logarithm, carry the
//! scale of monocular loop correction.

mod align;
mod camera;
mod lie;
pub mod pnp;
mod random;
mod rectify;
mod rotation;
pub mod sim3;
mod trajectory;
pub mod two_view;

pub use align::{AlignError, Alignment, umeyama};
pub use camera::{Pinhole, StereoRig};
pub use lie::{se3_exp, se3_log, skew};
pub use random::SplitMix64;
pub use rectify::{CalibratedCamera, RadTan, RemapTable, StereoRectification};
pub use rotation::{rotation_angle_rad, rotation_from_matrix};
pub use sim3::Sim3;
pub use trajectory::{Trajectory, TrajectoryError};

/// Re-exported so that callers name the same nalgebra types as this crate.
pub use nalgebra;

/// A rigid transform (rotation and translation in metres).
pub type Se3 = nalgebra::Isometry3<f64>;

/// The README's example, compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
