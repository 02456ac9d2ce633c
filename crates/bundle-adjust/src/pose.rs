//! Motion-only bundle adjustment: the camera pose that best explains fixed 3-D points, as
//! ORB-SLAM2's `Optimizer::PoseOptimization` — four rounds of ten Levenberg–Marquardt iterations,
//! each from the initial pose, Huber-robust until the third round, and after each round the
//! observations whose χ² exceeds the 95 % threshold (5.991 for 2 dof, 7.815 for 3) set aside.

use geometry::nalgebra::{Matrix6, Point3, Vector2, Vector6};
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

fn chi2(camera: &Pinhole, bf: f64, pose: &Se3, o: &Observation) -> f64 {
    ba::residual(camera, bf, pose, &o.point_in_world, &o.measurement)
        .map_or(f64::INFINITY, |r| o.information * r.norm_squared())
}

fn threshold(o: &Observation) -> f64 {
    ba::threshold(&o.measurement)
}

/// Total robust cost of the active observations at `pose`.
fn cost(camera: &Pinhole, bf: f64, pose: &Se3, obs: &[Observation], active: &[bool], robust: bool) -> f64 {
    obs.iter()
        .zip(active)
        .filter(|(_, a)| **a)
        .map(|(o, _)| ba::huber(chi2(camera, bf, pose, o), threshold(o), robust).0)
        .sum()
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
    let usable: Vec<bool> =
        obs.iter().zip(active).map(|(o, &a)| a && chi2(camera, bf, &initial, o).is_finite()).collect();
    let active = &usable[..];
    let mut pose = initial;
    let mut current = cost(camera, bf, &pose, obs, active, robust);
    let mut lambda: Option<f64> = None;
    let mut nu = 2.0;
    for _ in 0..ITERATIONS {
        let mut h = Matrix6::<f64>::zeros();
        let mut g = Vector6::<f64>::zeros();
        for (o, _) in obs.iter().zip(active).filter(|(_, a)| **a) {
            // The full BA's linearization; its point Jacobian goes unused here.
            let Some(l) = ba::linearize(camera, bf, &pose, &o.point_in_world, &o.measurement) else {
                continue;
            };
            let e2 = o.information * l.residual.norm_squared();
            let weight = o.information * ba::huber(e2, threshold(o), robust).1;
            h += weight * l.d_pose.transpose() * l.d_pose;
            g += weight * l.d_pose.transpose() * l.residual;
        }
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
        for (o, a) in observations.iter().zip(active.iter_mut()) {
            *a = chi2(camera, bf, &pose, o) <= threshold(o);
        }
        if active.iter().filter(|a| **a).count() < 10 {
            break;
        }
    }
    let inlier_count = active.iter().filter(|a| **a).count();
    PoseEstimate { camera_from_world: pose, inliers: active, inlier_count }
}
