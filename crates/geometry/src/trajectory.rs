use nalgebra::Point3;

use crate::{Alignment, Se3};

/// Why a trajectory could not be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// The timestamps and poses have different lengths.
    #[error("{timestamps} timestamps for {poses} poses")]
    LengthMismatch {
        /// Number of timestamps.
        timestamps: usize,
        /// Number of poses.
        poses: usize,
    },
    /// A timestamp is NaN or infinite.
    #[error("timestamp {index} is not finite")]
    NonFiniteTimestamp {
        /// Index of the bad timestamp.
        index: usize,
    },
}

/// A sequence of camera poses `world_from_camera`, optionally stamped with times in seconds.
///
/// KITTI trajectories carry no timestamps (frame `i` of one file pairs with frame `i` of another);
/// TUM and EuRoC ones do, and are paired by nearest time.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trajectory {
    timestamps_s: Option<Vec<f64>>,
    world_from_camera: Vec<Se3>,
}

impl Trajectory {
    /// A trajectory without timestamps.
    pub fn from_poses(world_from_camera: Vec<Se3>) -> Self {
        Self { timestamps_s: None, world_from_camera }
    }

    /// A trajectory with one timestamp (seconds) per pose.
    pub fn from_stamped(
        timestamps_s: Vec<f64>,
        world_from_camera: Vec<Se3>,
    ) -> Result<Self, TrajectoryError> {
        if timestamps_s.len() != world_from_camera.len() {
            return Err(TrajectoryError::LengthMismatch {
                timestamps: timestamps_s.len(),
                poses: world_from_camera.len(),
            });
        }
        if let Some(index) = timestamps_s.iter().position(|t| !t.is_finite()) {
            return Err(TrajectoryError::NonFiniteTimestamp { index });
        }
        Ok(Self { timestamps_s: Some(timestamps_s), world_from_camera })
    }

    /// Attaches timestamps (seconds) to an unstamped trajectory, e.g. a KITTI `times.txt`.
    pub fn with_timestamps(self, timestamps_s: Vec<f64>) -> Result<Self, TrajectoryError> {
        Self::from_stamped(timestamps_s, self.world_from_camera)
    }

    /// Number of poses.
    pub fn len(&self) -> usize {
        self.world_from_camera.len()
    }

    /// Whether there are no poses.
    pub fn is_empty(&self) -> bool {
        self.world_from_camera.is_empty()
    }

    /// The poses, `world_from_camera`.
    pub fn poses(&self) -> &[Se3] {
        &self.world_from_camera
    }

    /// The timestamps in seconds, if the trajectory has them.
    pub fn timestamps_s(&self) -> Option<&[f64]> {
        self.timestamps_s.as_deref()
    }

    /// Camera centres in the world frame, metres.
    pub fn positions(&self) -> Vec<Point3<f64>> {
        self.world_from_camera.iter().map(|p| Point3::from(p.translation.vector)).collect()
    }

    /// The sub-trajectory of the given indices, in that order.
    pub fn select(&self, indices: &[usize]) -> Self {
        Self {
            timestamps_s: self.timestamps_s.as_ref().map(|t| indices.iter().map(|&i| t[i]).collect()),
            world_from_camera: indices.iter().map(|&i| self.world_from_camera[i]).collect(),
        }
    }

    /// Moves every pose by a similarity: the camera centre `c` goes to `s R c + t` and the camera's
    /// orientation is rotated by `R` (scale does not apply to orientations).
    pub fn transformed(&self, alignment: &Alignment) -> Self {
        let world_from_camera = self
            .world_from_camera
            .iter()
            .map(|pose| {
                let centre = alignment.transform_point(&Point3::from(pose.translation.vector));
                Se3::from_parts(centre.coords.into(), alignment.rotation * pose.rotation)
            })
            .collect();
        Self { timestamps_s: self.timestamps_s.clone(), world_from_camera }
    }

    /// Length of the path through the camera centres, metres.
    pub fn path_length(&self) -> f64 {
        self.world_from_camera
            .windows(2)
            .map(|w| (w[1].translation.vector - w[0].translation.vector).norm())
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    fn line(n: usize) -> Vec<Se3> {
        (0..n).map(|i| Se3::translation(0.0, 0.0, i as f64)).collect()
    }

    #[test]
    fn stamped_lengths_must_agree() {
        assert!(Trajectory::from_stamped(vec![0.0, 1.0], line(2)).is_ok());
        assert_eq!(
            Trajectory::from_stamped(vec![0.0], line(2)),
            Err(TrajectoryError::LengthMismatch { timestamps: 1, poses: 2 })
        );
        assert_eq!(
            Trajectory::from_stamped(vec![0.0, f64::NAN], line(2)),
            Err(TrajectoryError::NonFiniteTimestamp { index: 1 })
        );
    }

    #[test]
    fn path_length_and_transform() {
        let t = Trajectory::from_poses(line(5));
        assert_eq!(t.path_length(), 4.0);
        let a = Alignment {
            rotation: UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2),
            translation: Vector3::new(1.0, 0.0, 0.0),
            scale: 2.0,
        };
        let moved = t.transformed(&a);
        assert!((moved.path_length() - 8.0).abs() < 1e-12);
        let last = moved.poses()[4].translation.vector;
        assert!((last - Vector3::new(9.0, 0.0, 0.0)).norm() < 1e-12);
        assert_eq!(t.select(&[3, 1]).poses()[0], line(5)[3]);
    }
}
