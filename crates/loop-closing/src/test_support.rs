//! What the unit tests' small maps share: a KITTI-like camera and a straight path.

use geometry::nalgebra::Translation3;
use geometry::{Pinhole, Se3};

/// The rectified left camera of the test maps (KITTI's intrinsics).
pub(crate) const CAMERA: Pinhole = Pinhole { fx: 718.0, fy: 718.0, cx: 607.0, cy: 185.0 };
/// Stereo baseline times focal length, metres × pixels (KITTI's 0.54 m).
pub(crate) const BF: f64 = 718.0 * 0.54;

/// True pose (`camera_from_world`) of camera `i`: 0.5 m along x from the last, looking down +z.
pub(crate) fn truth(i: usize) -> Se3 {
    Se3::from_parts(Translation3::new(0.5 * i as f64, 0.0, 0.0), Default::default()).inverse()
}
