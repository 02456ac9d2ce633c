//! Motion-only bundle adjustment: the camera pose that best explains fixed 3-D points, as
//! ORB-SLAM2's `Optimizer::PoseOptimization` — four rounds of ten Levenberg–Marquardt iterations,
//! each from the initial pose, Huber-robust until the third round, and after each round the
//! observations whose χ² exceeds the 95 % threshold (5.991 for 2 dof, 7.815 for 3) set aside.

use geometry::nalgebra::{Matrix3, Matrix6, Point3, Vector2, Vector3, Vector6};
use geometry::{Pinhole, Se3, se3_exp};

use crate::ba;

/// χ² at 95 % for 2 degrees of freedom (a monocular observation).
pub const CHI2_MONO: f64 = 5.991;
/// χ² at 95 % for 3 degrees of freedom (a stereo observation).
pub const CHI2_STEREO: f64 = 7.815;
const ROUNDS: usize = 4;
const ITERATIONS: usize = 10;

/// What was measured of a point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Measurement {
    /// Its pixel in the (left) image.
    Mono(Vector2<f64>),
    /// Its pixel in the left image and its column in the right image of a rectified pair.
    Stereo {
        /// Left pixel `(u, v)`.
        uv: Vector2<f64>,
        /// Right column.
        u_right: f64,
    },
}

/// One observation of a fixed point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// The point, world frame, metres.
    pub point_in_world: Point3<f64>,
    /// Its measurement.
    pub measurement: Measurement,
    /// Inverse variance of the measurement, 1/px² (ORB-SLAM2: `1 / scale²` of the keypoint level).
    pub information: f64,
}

/// The optimized pose and which observations it explains.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseEstimate {
    /// The pose, `camera_from_world`.
    pub camera_from_world: Se3,
    /// Per observation: whether it is an inlier at the end.
    pub inliers: Vec<bool>,
    /// Number of inliers.
    pub inlier_count: usize,
}

/// A pose as a rotation matrix and a translation: the form that maps many points cheaply.
struct RigidMatrix {
    rotation: Matrix3<f64>,
    translation: Vector3<f64>,
}

impl RigidMatrix {
    fn of(pose: &Se3) -> Self {
        Self {
            rotation: pose.rotation.to_rotation_matrix().into_inner(),
            translation: pose.translation.vector,
        }
    }

    fn apply(&self, point: &Point3<f64>) -> Point3<f64> {
        Point3::from(self.rotation * point.coords + self.translation)
    }
}

/// The observation's residual (`measurement − prediction`; zero third row for a monocular one)
/// at `pose`; `None` behind the camera.
fn residual(camera: &Pinhole, bf: f64, pose: &RigidMatrix, o: &Observation) -> Option<Vector3<f64>> {
    ba::residual_seen(camera, bf, &pose.apply(&o.point_in_world), &o.measurement)
}

fn chi2(camera: &Pinhole, bf: f64, pose: &RigidMatrix, o: &Observation) -> f64 {
    residual(camera, bf, pose, o).map_or(f64::INFINITY, |r| o.information * r.norm_squared())
}

fn threshold(o: &Observation) -> f64 {
    ba::threshold(&o.measurement)
}

/// Whether `camera_from_world` explains `o`: its χ² below the 95 % threshold (5.991 for a
/// monocular observation, 7.815 for a stereo one), as [`optimize_pose`] classifies inliers.
pub fn explains(camera: &Pinhole, bf: f64, camera_from_world: &Se3, o: &Observation) -> bool {
    chi2(camera, bf, &RigidMatrix::of(camera_from_world), o) <= threshold(o)
}

/// Total robust cost of the active observations at `pose`.
fn cost(camera: &Pinhole, bf: f64, pose: &Se3, obs: &[Observation], active: &[bool], robust: bool) -> f64 {
    let pose = RigidMatrix::of(pose);
    obs.iter()
        .zip(active)
        .filter(|(_, a)| **a)
        .map(|(o, _)| ba::huber(chi2(camera, bf, &pose, o), threshold(o), robust).0)
        .sum()
}

/// The residual rows of `o` at `pose` and their Jacobians with respect to a left perturbation
/// `exp(δ)·pose`, `δ = (ω, v)`; `None` behind the camera (as `ba::linearize`, without the
/// point's Jacobian). A row of the prediction `a·p` has `∂/∂δ = (p × a, a)`, negated for the
/// residual.
fn pose_rows(
    camera: &Pinhole,
    bf: f64,
    pose: &RigidMatrix,
    o: &Observation,
) -> Option<(Vector3<f64>, [Vector6<f64>; 3], usize)> {
    let p = pose.apply(&o.point_in_world);
    // `None` behind the camera (z ≤ 1e-6), as the full linearization.
    let r = ba::residual_seen(camera, bf, &p, &o.measurement)?;
    let inv_z = 1.0 / p.z;
    let inv_z2 = inv_z * inv_z;
    let du = Vector3::new(camera.fx * inv_z, 0.0, -camera.fx * p.x * inv_z2);
    let dv = Vector3::new(0.0, camera.fy * inv_z, -camera.fy * p.y * inv_z2);
    let row = |a: Vector3<f64>| {
        let w = a.cross(&p.coords);
        Vector6::new(w.x, w.y, w.z, -a.x, -a.y, -a.z)
    };
    Some(match o.measurement {
        Measurement::Mono(_) => (r, [row(du), row(dv), Vector6::zeros()], 2),
        Measurement::Stereo { .. } => {
            (r, [row(du), row(dv), row(du + Vector3::new(0.0, 0.0, bf * inv_z2))], 3)
        }
    })
}

/// Gauss–Newton normal equations `(JᵀWJ, JᵀWr)` of the active observations at `pose`.
fn normal_equations(
    camera: &Pinhole,
    bf: f64,
    pose: &Se3,
    obs: &[Observation],
    active: &[bool],
    robust: bool,
) -> (Matrix6<f64>, Vector6<f64>) {
    let pose = RigidMatrix::of(pose);
    let mut h = Matrix6::<f64>::zeros();
    let mut g = Vector6::<f64>::zeros();
    for (o, _) in obs.iter().zip(active).filter(|(_, a)| **a) {
        let Some((r, rows, n)) = pose_rows(camera, bf, &pose, o) else { continue };
        let e2 = o.information * r.norm_squared();
        let weight = o.information * ba::huber(e2, threshold(o), robust).1;
        for (j, &ri) in rows.iter().zip(r.iter()).take(n) {
            let wj = weight * j;
            g += wj * ri;
            // The lower triangle; the upper one is its mirror.
            for a in 0..6 {
                for b in 0..=a {
                    h[(a, b)] += wj[a] * j[b];
                }
            }
        }
    }
    h.fill_upper_triangle_with_lower_triangle();
    (h, g)
}

/// Levenberg–Marquardt on the 6-dof pose over the active observations.
fn levenberg_marquardt(
    camera: &Pinhole,
    bf: f64,
    initial: Se3,
    obs: &[Observation],
    active: &[bool],
    robust: bool,
) -> Se3 {
    // An observation of a point behind the camera at the start has no residual (an infinite
    // cost): it would make every step look no better and freeze the round. It sits the round out,
    // and its χ² afterwards marks it an outlier (g2o, projecting through z < 0, gives it a huge
    // error and the same fate).
    let start = RigidMatrix::of(&initial);
    let usable: Vec<bool> =
        obs.iter().zip(active).map(|(o, &a)| a && chi2(camera, bf, &start, o).is_finite()).collect();
    let active = &usable[..];
    let mut pose = initial;
    let mut current = cost(camera, bf, &pose, obs, active, robust);
    let mut lambda: Option<f64> = None;
    let mut nu = 2.0;
    for _ in 0..ITERATIONS {
        let (h, g) = normal_equations(camera, bf, &pose, obs, active, robust);
        let lambda_now =
            *lambda.get_or_insert_with(|| 1e-5 * (0..6).map(|i| h[(i, i)]).fold(0.0, f64::max).max(1e-12));
        // Solve (H + λI) δ = −g, growing λ until the step lowers the cost.
        let mut improved = false;
        let mut lam = lambda_now;
        for _ in 0..10 {
            let damped = h + Matrix6::identity() * lam;
            let Some(chol) = damped.cholesky() else {
                lam *= nu;
                nu *= 2.0;
                continue;
            };
            let step = chol.solve(&(-g));
            let mut candidate = se3_exp(&step) * pose;
            candidate.rotation.renormalize();
            let new_cost = cost(camera, bf, &candidate, obs, active, robust);
            let predicted = step.dot(&(lam * step - g));
            let rho = (current - new_cost) / predicted.max(1e-300);
            if new_cost < current && rho > 0.0 {
                pose = candidate;
                current = new_cost;
                lam *= (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3));
                nu = 2.0;
                improved = true;
                break;
            }
            lam *= nu;
            nu *= 2.0;
        }
        lambda = Some(lam);
        if !improved {
            break;
        }
    }
    pose
}

/// Optimizes `camera_from_world` starting at `initial` against `observations` of fixed points,
/// with the rectified-stereo `bf` (pixel·metres) for stereo measurements.
pub fn optimize_pose(camera: &Pinhole, bf: f64, initial: Se3, observations: &[Observation]) -> PoseEstimate {
    let n = observations.len();
    let mut active = vec![true; n];
    let mut pose = initial;
    for round in 0..ROUNDS {
        // Every round restarts from the initial pose with the current inlier set.
        pose = levenberg_marquardt(camera, bf, initial, observations, &active, round < 2);
        let at = RigidMatrix::of(&pose);
        for (o, a) in observations.iter().zip(active.iter_mut()) {
            *a = chi2(camera, bf, &at, o) <= threshold(o);
        }
        if active.iter().filter(|a| **a).count() < 10 {
            break;
        }
    }
    let inlier_count = active.iter().filter(|a| **a).count();
    PoseEstimate { camera_from_world: pose, inliers: active, inlier_count }
}

#[cfg(test)]
mod tests {
    use geometry::nalgebra::{Translation3, UnitQuaternion};

    use super::*;

    #[test]
    fn pose_rows_are_the_full_linearization_without_the_point() {
        let camera = Pinhole { fx: 718.9, fy: 715.2, cx: 607.2, cy: 185.2 };
        let bf = 386.1;
        let pose = Se3::from_parts(
            Translation3::new(0.3, -0.2, 1.5),
            UnitQuaternion::from_euler_angles(0.1, -0.3, 0.05),
        );
        let point_in_world = Point3::new(1.0, 0.5, 9.0);
        for measurement in [
            Measurement::Mono(Vector2::new(650.0, 190.0)),
            Measurement::Stereo { uv: Vector2::new(650.0, 190.0), u_right: 610.0 },
        ] {
            let o = Observation { point_in_world, measurement, information: 1.0 };
            let full = ba::linearize(&camera, bf, &pose, &point_in_world, &measurement).expect("in front");
            let (r, rows, n) = pose_rows(&camera, bf, &RigidMatrix::of(&pose), &o).expect("in front");
            assert!((r - full.residual).norm() < 1e-9, "{r} vs {}", full.residual);
            for (i, row) in rows.iter().enumerate() {
                let expected = full.d_pose.row(i).transpose();
                let tolerance = 1e-9 * expected.norm().max(1.0);
                assert!((row - expected).norm() < tolerance, "row {i} of {n}: {row} vs {expected}");
            }
        }
    }
}
