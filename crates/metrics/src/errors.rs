use geometry::nalgebra::Point3;
use geometry::{Se3, Trajectory, rotation_angle_rad};

/// What an error is measured on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PoseRelation {
    /// Translation error, metres (evo's `trans_part`).
    Translation,
    /// Rotation angle error, degrees (evo's `angle_deg`).
    RotationDeg,
}

/// How far apart the two poses of an RPE pair are.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Delta {
    /// Consecutive pairs of the frames `0, n, 2n, …` (evo's `--delta n --delta_unit f`).
    Frames(usize),
    /// Consecutive pairs `n` metres apart along the reference path (evo's `--delta_unit m`).
    Metres(f64),
}

fn error_of(relative: &Se3, relation: PoseRelation) -> f64 {
    match relation {
        PoseRelation::Translation => relative.translation.vector.norm(),
        PoseRelation::RotationDeg => {
            rotation_angle_rad(relative.rotation.to_rotation_matrix().matrix()).to_degrees()
        }
    }
}

/// Absolute pose error per paired pose: the translation distance or the angle of
/// `reference_i⁻¹ · estimate_i`. Both trajectories are paired already (same length).
pub fn ape(reference: &Trajectory, estimate: &Trajectory, relation: PoseRelation) -> Vec<f64> {
    reference
        .poses()
        .iter()
        .zip(estimate.poses())
        .map(|(r, e)| match relation {
            PoseRelation::Translation => (r.translation.vector - e.translation.vector).norm(),
            PoseRelation::RotationDeg => error_of(&(r.inverse() * e), relation),
        })
        .collect()
}

/// The index pairs an RPE compares, chosen on `trajectory` as evo 1.38 does: consecutive pairs of
/// the frames `0, n, 2n, …`, or for metres the frames where the travelled path (accumulated from the previous
/// chosen frame, starting at frame 0) first reaches `n`, paired consecutively.
///
/// evo chooses them on the (aligned) estimate unless told `--pairs_from_reference`.
pub fn rpe_pairs(trajectory: &Trajectory, delta: Delta) -> Vec<(usize, usize)> {
    let n = trajectory.len();
    match delta {
        Delta::Frames(step) => {
            let ids: Vec<usize> = (0..n).step_by(step.max(1)).collect();
            ids.windows(2).map(|w| (w[0], w[1])).collect()
        }
        Delta::Metres(metres) => {
            let poses = trajectory.poses();
            let mut ids = vec![0];
            let mut path = 0.0;
            for i in 1..n {
                path += (poses[i].translation.vector - poses[i - 1].translation.vector).norm();
                if path >= metres {
                    ids.push(i);
                    path = 0.0;
                }
            }
            if n == 0 {
                ids.clear();
            }
            ids.windows(2).map(|w| (w[0], w[1])).collect()
        }
    }
}

/// Relative pose error per pair: the error of `(ref_i⁻¹ ref_j)⁻¹ (est_i⁻¹ est_j)`.
pub fn rpe(
    reference: &Trajectory,
    estimate: &Trajectory,
    pairs: &[(usize, usize)],
    relation: PoseRelation,
) -> Vec<f64> {
    let (r, e) = (reference.poses(), estimate.poses());
    pairs
        .iter()
        .map(|&(i, j)| {
            let reference_delta = r[i].inverse() * r[j];
            let estimate_delta = e[i].inverse() * e[j];
            error_of(&(reference_delta.inverse() * estimate_delta), relation)
        })
        .collect()
}

/// The KITTI odometry devkit measure: mean translation error in % and rotation error in degrees
/// per 100 m, over segments of 100, 200, …, 800 m starting every 10th frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KittiSegmentErrors {
    /// Mean translation error over all segments, percent of segment length.
    pub t_rel_percent: f64,
    /// Mean rotation error over all segments, degrees per 100 m.
    pub r_rel_deg_per_100m: f64,
    /// Number of segments averaged.
    pub segments: usize,
}

/// The devkit's segment lengths, metres.
pub const KITTI_SEGMENT_LENGTHS_M: [f64; 8] = [100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0];

/// [`KittiSegmentErrors`] of paired trajectories, or `None` when the path is shorter than 100 m.
pub fn kitti_segment_errors(reference: &Trajectory, estimate: &Trajectory) -> Option<KittiSegmentErrors> {
    let (r, e) = (reference.poses(), estimate.poses());
    let positions: Vec<Point3<f64>> = reference.positions();
    let mut distance = vec![0.0; positions.len()];
    for i in 1..positions.len() {
        distance[i] = distance[i - 1] + (positions[i] - positions[i - 1]).norm();
    }
    let (mut t_sum, mut r_sum, mut count) = (0.0, 0.0, 0usize);
    for first in (0..r.len()).step_by(10) {
        for length in KITTI_SEGMENT_LENGTHS_M {
            let Some(last) = (first..r.len()).find(|&i| distance[i] > distance[first] + length) else {
                continue;
            };
            let reference_delta = r[first].inverse() * r[last];
            let estimate_delta = e[first].inverse() * e[last];
            let error = estimate_delta.inverse() * reference_delta;
            t_sum += error.translation.vector.norm() / length;
            r_sum += rotation_angle_rad(error.rotation.to_rotation_matrix().matrix()) / length;
            count += 1;
        }
    }
    (count > 0).then(|| KittiSegmentErrors {
        t_rel_percent: 100.0 * t_sum / count as f64,
        r_rel_deg_per_100m: (r_sum / count as f64).to_degrees() * 100.0,
        segments: count,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use geometry::nalgebra::{UnitQuaternion, Vector3};

    fn straight(n: usize, step: f64) -> Trajectory {
        Trajectory::from_poses((0..n).map(|i| Se3::translation(0.0, 0.0, step * i as f64)).collect())
    }

    #[test]
    fn metre_pairs_start_at_zero_and_reset_the_path() {
        let t = straight(11, 1.0);
        assert_eq!(rpe_pairs(&t, Delta::Metres(3.0)), vec![(0, 3), (3, 6), (6, 9)]);
        assert_eq!(rpe_pairs(&t, Delta::Frames(4)), vec![(0, 4), (4, 8)]);
        assert!(rpe_pairs(&Trajectory::default(), Delta::Metres(3.0)).is_empty());
    }

    #[test]
    fn errors_of_a_scaled_and_rotated_estimate() {
        let reference = straight(101, 10.0);
        // 1% too long: RPE translation over 1 frame is 0.1 m, t_rel 1%.
        let scaled = |yaw_deg: f64| {
            let rotation = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw_deg.to_radians());
            let poses = reference
                .poses()
                .iter()
                .map(|p| Se3::from_parts((p.translation.vector * 1.01).into(), rotation));
            Trajectory::from_poses(poses.collect())
        };
        let estimate = scaled(0.0);
        let ape_t = ape(&reference, &estimate, PoseRelation::Translation);
        assert!((ape_t[100] - 10.0).abs() < 1e-9);
        let ape_r = ape(&reference, &scaled(0.5), PoseRelation::RotationDeg);
        assert!(ape_r.iter().all(|e| (e - 0.5).abs() < 1e-9));
        let pairs = rpe_pairs(&reference, Delta::Frames(1));
        let rpe_t = rpe(&reference, &estimate, &pairs, PoseRelation::Translation);
        assert!(rpe_t.iter().all(|e| (e - 0.1).abs() < 1e-9));
        // The devkit ends a segment at the first frame *past* its length and divides by the nominal
        // length: 10 m steps make a 100 m segment 110 m long, so its error is 1.1 m, 1.1%.
        let kitti = kitti_segment_errors(&reference, &estimate).unwrap();
        // Every segment's error lies between 1.0125% (810 m / 800 m) and 1.1%.
        assert!(kitti.t_rel_percent > 1.0125 && kitti.t_rel_percent < 1.1, "{kitti:?}");
        assert_eq!(kitti.segments, 44);
        assert!(kitti.r_rel_deg_per_100m.abs() < 1e-9);
        assert!(kitti_segment_errors(&straight(5, 1.0), &straight(5, 1.0)).is_none());
    }
}
