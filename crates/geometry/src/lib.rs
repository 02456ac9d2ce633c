//! Geometry shared by every stage: rigid and similarity transforms, trajectories and alignment.
//!
//! Transforms are nalgebra types in `f64`, named for what they map: a `world_from_camera` pose takes
//! a `point_in_camera` to a `point_in_world`. Positions are in metres, times in seconds.
//!
//! Camera models ([`Pinhole`], [`StereoRig`]) are here; triangulation, PnP and SE(3)/Sim(3)
//! exponentials arrive with the SLAM issue.

mod align;
mod camera;
mod rotation;
mod trajectory;

pub use align::{AlignError, Alignment, umeyama};
pub use camera::{Pinhole, StereoRig};
pub use rotation::{rotation_angle_rad, rotation_from_matrix};
pub use trajectory::{Trajectory, TrajectoryError};

/// Re-exported so that callers name the same nalgebra types as this crate.
pub use nalgebra;

/// A rigid transform (rotation and translation in metres).
pub type Se3 = nalgebra::Isometry3<f64>;
