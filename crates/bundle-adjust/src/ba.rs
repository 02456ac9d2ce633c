//! Full bundle adjustment: camera poses and 3-D points refined together by Levenberg–Marquardt
//! with the Schur complement (points eliminated per point, the reduced camera system solved by
//! sparse Cholesky), Huber-robust as ORB-SLAM2's local BA.
//!
//! The reduced camera system has a 6×6 block for each pair of free poses that see a common
//! point: dense for a small local window, banded for the long windows after a loop closure and
//! for global BA. Its pattern and symbolic factorization are made once per solve.

use geometry::nalgebra::{Matrix3, Matrix3x6, Point3, Vector2, Vector3};
use geometry::{Pinhole, Se3, skew};

use crate::pose::{CHI2_MONO, CHI2_STEREO, Measurement};

/// One measurement of point `point` from pose `pose`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaObservation {
    /// Index into [`Problem::poses`].
    pub pose: usize,
    /// Index into [`Problem::points`].
    pub point: usize,
    /// What was measured.
    pub measurement: Measurement,
    /// Inverse variance, 1/px² (ORB-SLAM2: `1 / scale²` of the keypoint level).
    pub information: f64,
}

/// A bundle-adjustment problem; [`solve`] refines `poses` and `points` in place.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Problem {
    /// Camera poses, `camera_from_world`.
    pub poses: Vec<Se3>,
    /// Per pose: held fixed (the neighbours that anchor a local window).
    pub fixed: Vec<bool>,
    /// Points, world frame, metres.
    pub points: Vec<Point3<f64>>,
    /// Measurements.
    pub observations: Vec<BaObservation>,
    /// Per observation: whether it takes part (outliers are switched off between rounds).
    pub active: Vec<bool>,
}

/// How a solve went.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Summary {
    /// Robust cost before, Σ ρ(information · |r|²).
    pub initial_cost: f64,
    /// Robust cost after.
    pub final_cost: f64,
    /// Iterations that lowered the cost.
    pub accepted: usize,
}

/// Residual `measurement − prediction` (2 or 3 rows) and its Jacobians with respect to a left
/// perturbation `(ω, υ)` of the pose and to the world point; `None` behind the camera.
pub(crate) struct Linearized {
    /// Zero in the third row for a monocular measurement (so are the Jacobians' third rows).
    pub(crate) residual: Vector3<f64>,
    pub(crate) d_pose: Matrix3x6<f64>,
    pub(crate) d_point: Matrix3<f64>,
}

/// Linearizes one measurement of `point_in_world` seen from `camera_from_world` (the reference
/// the solvers' specialized linearizations are tested against).
#[cfg(test)]
pub(crate) fn linearize(
    camera: &Pinhole,
    bf: f64,
    camera_from_world: &Se3,
    point_in_world: &Point3<f64>,
    measurement: &Measurement,
) -> Option<Linearized> {
    let rotation = camera_from_world.rotation.to_rotation_matrix().into_inner();
    linearize_seen(camera, bf, &(camera_from_world * point_in_world), &rotation, measurement)
}

/// [`linearize`] of the point `p` in the camera frame, seen by a camera of rotation
/// `rotation` (`camera_from_world`'s).
pub(crate) fn linearize_seen(
    camera: &Pinhole,
    bf: f64,
    p: &Point3<f64>,
    rotation: &Matrix3<f64>,
    measurement: &Measurement,
) -> Option<Linearized> {
    if p.z <= 1e-6 {
        return None;
    }
    let uv = camera.project(p)?;
    let j_proj = camera.projection_jacobian(p);
    // ∂p/∂δ for p = exp(δ)·T·X: [−[p]ₓ | I]; ∂p/∂X = R.
    let mut dp = Matrix3x6::zeros();
    dp.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-skew(&p.coords)));
    dp.fixed_view_mut::<3, 3>(0, 3).copy_from(&Matrix3::identity());
    // Rows of ∂(prediction)/∂p: u, v and, for stereo, u_r = u − bf / z.
    let mut d_pred = Matrix3::zeros();
    d_pred.fixed_view_mut::<2, 3>(0, 0).copy_from(&j_proj);
    let residual = match *measurement {
        Measurement::Mono(obs) => Vector3::new(obs.x - uv.x, obs.y - uv.y, 0.0),
        Measurement::Stereo { uv: obs, u_right } => {
            let ur = uv.x - bf / p.z;
            let mut row = j_proj.row(0).clone_owned();
            row[2] += bf / (p.z * p.z);
            d_pred.set_row(2, &row);
            Vector3::new(obs.x - uv.x, obs.y - uv.y, u_right - ur)
        }
    };
    // The residual is measurement − prediction: its Jacobians are the negated prediction's.
    Some(Linearized { residual, d_pose: -(d_pred * dp), d_point: -(d_pred * rotation) })
}

/// The residual `measurement − prediction` alone (for cost evaluations); `None` behind the camera.
pub(crate) fn residual(
    camera: &Pinhole,
    bf: f64,
    camera_from_world: &Se3,
    point_in_world: &Point3<f64>,
    measurement: &Measurement,
) -> Option<Vector3<f64>> {
    residual_seen(camera, bf, &(camera_from_world * point_in_world), measurement)
}

/// [`residual`] of the point `p` in the camera frame.
pub(crate) fn residual_seen(
    camera: &Pinhole,
    bf: f64,
    p: &Point3<f64>,
    measurement: &Measurement,
) -> Option<Vector3<f64>> {
    if p.z <= 1e-6 {
        return None;
    }
    let uv = camera.project(p)?;
    Some(match *measurement {
        Measurement::Mono(obs) => Vector3::new(obs.x - uv.x, obs.y - uv.y, 0.0),
        Measurement::Stereo { uv: obs, u_right } => {
            Vector3::new(obs.x - uv.x, obs.y - uv.y, u_right - (uv.x - bf / p.z))
        }
    })
}

/// χ² at 95 % for the measurement's degrees of freedom.
pub(crate) fn threshold(measurement: &Measurement) -> f64 {
    match measurement {
        Measurement::Mono(_) => CHI2_MONO,
        Measurement::Stereo { .. } => CHI2_STEREO,
    }
}

/// Huber-robust cost of a squared weighted error `e2` with threshold `delta2`, and its weight.
pub(crate) fn huber(e2: f64, delta2: f64, robust: bool) -> (f64, f64) {
    if robust && e2 > delta2 {
        // One root for both: 2·√(δ²e²) = 2e²·√(δ²/e²).
        let weight = (delta2 / e2).sqrt();
        (2.0 * e2 * weight - delta2, weight)
    } else {
        (e2, 1.0)
    }
}

impl Problem {
    /// A problem of these poses (`camera_from_world`, `fixed` per pose), points (world frame,
    /// metres) and observations, every observation active.
    pub fn new(
        poses: Vec<Se3>,
        fixed: Vec<bool>,
        points: Vec<Point3<f64>>,
        observations: Vec<BaObservation>,
    ) -> Self {
        let active = vec![true; observations.len()];
        Self { poses, fixed, points, observations, active }
    }

    /// χ² (`information · |r|²`) of observation `i` at the current estimate; infinite behind the
    /// camera.
    pub fn chi2(&self, camera: &Pinhole, bf: f64, i: usize) -> f64 {
        let o = &self.observations[i];
        residual(camera, bf, &self.poses[o.pose], &self.points[o.point], &o.measurement)
            .map_or(f64::INFINITY, |r| o.information * r.norm_squared())
    }

    /// Whether observation `i` is within its χ² threshold (and in front of the camera).
    pub fn is_inlier(&self, camera: &Pinhole, bf: f64, i: usize) -> bool {
        self.chi2(camera, bf, i) <= threshold(&self.observations[i].measurement)
    }

    /// The cost of the active observations, Σ ρ(information · |r|²): ρ is Huber's with
    /// `robust`, else the identity (plain least squares).
    pub fn cost(&self, camera: &Pinhole, bf: f64, robust: bool) -> f64 {
        (0..self.observations.len())
            .filter(|&i| self.active[i])
            .map(|i| huber(self.chi2(camera, bf, i), threshold(&self.observations[i].measurement), robust).0)
            .sum()
    }
}

impl BaObservation {
    /// The observation of point `point` from pose `pose` at left pixel `uv`, with the right
    /// column `u_right` of a stereo keypoint; `information` in 1/px².
    pub fn new(pose: usize, point: usize, uv: Vector2<f64>, u_right: Option<f64>, information: f64) -> Self {
        let measurement = match u_right {
            Some(u_right) => Measurement::Stereo { uv, u_right },
            None => Measurement::Mono(uv),
        };
        Self { pose, point, measurement, information }
    }
}

/// ORB-SLAM2's local BA schedule: `iterations.0` Huber-robust iterations, the observations
/// then outside their χ² threshold switched off, `iterations.1` plain iterations; both rounds
/// end early once `stop` returns true (ORB-SLAM2's abort flag). Returns, per observation,
/// whether it ends within its threshold (the caller drops the others). `threads` as
/// [`solve_until`]'s.
pub fn solve_rejecting_outliers(
    problem: &mut Problem,
    camera: &Pinhole,
    bf: f64,
    iterations: (usize, usize),
    threads: usize,
    stop: &dyn Fn() -> bool,
) -> Vec<bool> {
    solve_until(problem, camera, bf, iterations.0, true, threads, stop);
    for i in 0..problem.observations.len() {
        problem.active[i] = problem.is_inlier(camera, bf, i);
    }
    solve_until(problem, camera, bf, iterations.1, false, threads, stop);
    (0..problem.observations.len()).map(|i| problem.is_inlier(camera, bf, i)).collect()
}

/// Runs up to `iterations` Levenberg–Marquardt iterations on `problem` (Huber-robust when
/// `robust`), moving its free poses and its points, on the calling thread.
pub fn solve(problem: &mut Problem, camera: &Pinhole, bf: f64, iterations: usize, robust: bool) -> Summary {
    solve_until(problem, camera, bf, iterations, robust, 1, &|| false)
}

/// [`solve`] on up to `threads` threads that also ends, keeping the last accepted step, as soon
/// as `stop` returns true; it is asked before each iteration (a global BA abandoned for a newer
/// loop asks an atomic flag).
///
/// The passes over the points (linearization, Schur complement, back-substitution, cost) are
/// split into chunks of points by the problem alone and their sums added in chunk order, so the
/// result is the same to the last bit for any `threads`.
pub fn solve_until(
    problem: &mut Problem,
    camera: &Pinhole,
    bf: f64,
    iterations: usize,
    robust: bool,
    threads: usize,
    stop: &dyn Fn() -> bool,
) -> Summary {
    if problem.active.len() != problem.observations.len() {
        problem.active = vec![true; problem.observations.len()];
    }
    if problem.fixed.len() != problem.poses.len() {
        problem.fixed.resize(problem.poses.len(), false);
    }
    crate::schur::solve(problem, camera, bf, iterations, robust, threads, stop)
}

#[cfg(test)]
mod tests {
    use super::*;
    use geometry::nalgebra::{Translation3, UnitQuaternion, Vector2, Vector6};
    use geometry::se3_exp;

    fn camera() -> Pinhole {
        Pinhole { fx: 718.856, fy: 718.856, cx: 607.19, cy: 185.22 }
    }

    /// A stereo rig driving forward past a cloud of points: six poses, 300 points.
    fn scene(noise: f64) -> (Problem, Vec<Se3>, Vec<Point3<f64>>) {
        let bf = 386.1;
        let cam = camera();
        let truth_poses: Vec<Se3> = (0..6)
            .map(|k| {
                let world_from_camera = Se3::from_parts(
                    Translation3::new(0.1 * k as f64, 0.0, 1.0 * k as f64),
                    UnitQuaternion::from_euler_angles(0.0, 0.02 * k as f64, 0.0),
                );
                world_from_camera.inverse()
            })
            .collect();
        let mut seed = 12345u64;
        let mut rand = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let truth_points: Vec<Point3<f64>> = (0..300)
            .map(|_| Point3::new(30.0 * rand(), 6.0 * rand(), 15.0 + 30.0 * (rand() + 0.5)))
            .collect();
        let mut observations = Vec::new();
        for (k, pose) in truth_poses.iter().enumerate() {
            for (j, x) in truth_points.iter().enumerate() {
                let p = pose * x;
                let Some(uv) = cam.project(&p) else { continue };
                if !(0.0..1241.0).contains(&uv.x) || !(0.0..376.0).contains(&uv.y) {
                    continue;
                }
                let measurement = if j % 3 == 0 {
                    Measurement::Mono(Vector2::new(uv.x + noise * rand(), uv.y + noise * rand()))
                } else {
                    Measurement::Stereo {
                        uv: Vector2::new(uv.x + noise * rand(), uv.y + noise * rand()),
                        u_right: uv.x - bf / p.z + noise * rand(),
                    }
                };
                observations.push(BaObservation { pose: k, point: j, measurement, information: 1.0 });
            }
        }
        let problem = Problem {
            poses: truth_poses.clone(),
            fixed: (0..6).map(|k| k == 0).collect(),
            points: truth_points.clone(),
            active: vec![true; observations.len()],
            observations,
        };
        (problem, truth_poses, truth_points)
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let (problem, ..) = scene(0.0);
        let cam = camera();
        for o in problem.observations.iter().step_by(97).take(6) {
            let pose = problem.poses[o.pose];
            let x = problem.points[o.point];
            let l = linearize(&cam, 386.1, &pose, &x, &o.measurement).unwrap();
            let h = 1e-6;
            for k in 0..6 {
                let mut d = Vector6::zeros();
                d[k] = h;
                let l2 = linearize(&cam, 386.1, &(se3_exp(&d) * pose), &x, &o.measurement).unwrap();
                let numeric = (l2.residual - l.residual) / h;
                for r in 0..3 {
                    assert!((numeric[r] - l.d_pose[(r, k)]).abs() < 1e-3 * (1.0 + numeric[r].abs()));
                }
            }
            for k in 0..3 {
                let mut x2 = x;
                x2[k] += h;
                let l2 = linearize(&cam, 386.1, &pose, &x2, &o.measurement).unwrap();
                let numeric = (l2.residual - l.residual) / h;
                for r in 0..3 {
                    assert!((numeric[r] - l.d_point[(r, k)]).abs() < 1e-3 * (1.0 + numeric[r].abs()));
                }
            }
        }
    }

    #[test]
    fn recovers_poses_and_points_from_a_perturbed_start() {
        let (mut problem, truth_poses, truth_points) = scene(0.0);
        let cam = camera();
        // Perturb every free pose by ~0.5° and 10 cm, every point by ~20 cm.
        for (k, pose) in problem.poses.iter_mut().enumerate().skip(1) {
            let d = Vector6::new(0.008, -0.006, 0.004, 0.1, -0.05, 0.08 * k as f64 / 5.0);
            *pose = se3_exp(&d) * *pose;
        }
        for (j, p) in problem.points.iter_mut().enumerate() {
            let s = if j % 2 == 0 { 1.0 } else { -1.0 };
            *p += Vector3::new(0.2 * s, -0.1 * s, 0.3 * s);
        }
        let summary = solve(&mut problem, &cam, 386.1, 30, false);
        assert!(summary.final_cost < 1e-6 * summary.initial_cost, "{summary:?}");
        for (est, truth) in problem.poses.iter().zip(&truth_poses) {
            let e = est * truth.inverse();
            assert!(e.translation.vector.norm() < 1e-4 && e.rotation.angle() < 1e-6, "{e:?}");
        }
        // Points without a stereo measurement or a second view are not determined: skip them.
        let mut views = vec![(0, false); problem.points.len()];
        for o in &problem.observations {
            views[o.point].0 += 1;
            views[o.point].1 |= matches!(o.measurement, Measurement::Stereo { .. });
        }
        let seen: Vec<usize> = (0..views.len()).filter(|&j| views[j].1 || views[j].0 >= 2).collect();
        let worst = seen.iter().map(|&j| (problem.points[j] - truth_points[j]).norm()).fold(0.0, f64::max);
        assert!(seen.len() > 200);
        assert!(worst < 1e-3, "worst point error {worst} m");
    }

    #[test]
    fn threads_do_not_change_the_result() {
        // Enough observations for several chunks, each summed apart and added in order.
        let (mut start, ..) = scene(1.0);
        for (k, pose) in start.poses.iter_mut().enumerate().skip(1) {
            *pose = se3_exp(&Vector6::new(0.004, 0.0, -0.003, 0.05, 0.02, 0.01 * k as f64)) * *pose;
        }
        assert!(crate::schur::chunk_count(&start) >= 2);
        let cam = camera();
        let run = |threads: usize| {
            let mut problem = start.clone();
            let inliers = solve_rejecting_outliers(&mut problem, &cam, 386.1, (5, 10), threads, &|| false);
            (problem, inliers)
        };
        let (one, one_inliers) = run(1);
        assert!(one.poses.iter().zip(&start.poses).any(|(a, b)| a != b), "the solve moved nothing");
        for threads in [2, 3, 7] {
            let (many, many_inliers) = run(threads);
            assert_eq!(many.poses, one.poses, "{threads} threads");
            assert_eq!(many.points, one.points, "{threads} threads");
            assert_eq!(many_inliers, one_inliers);
        }
    }

    #[test]
    fn noisy_measurements_end_at_the_noise_floor() {
        let (mut problem, ..) = scene(1.0);
        let cam = camera();
        let start = problem.cost(&cam, 386.1, true);
        let summary = solve(&mut problem, &cam, 386.1, 10, true);
        // Uniform noise of ±0.5 px: E r² = 1/12 per row at the truth; the optimum lies a little below.
        assert!(summary.final_cost <= start);
        let rows: usize = problem
            .observations
            .iter()
            .map(|o| if threshold(&o.measurement) == CHI2_MONO { 2 } else { 3 })
            .sum();
        let expected = rows as f64 / 12.0;
        assert!(
            summary.final_cost < expected && summary.final_cost > 0.7 * expected,
            "cost {} for {rows} rows (truth ≈ {expected})",
            summary.final_cost
        );
        let inliers = (0..problem.observations.len()).filter(|&i| problem.is_inlier(&cam, 386.1, i)).count();
        assert_eq!(inliers, problem.observations.len());
    }
}
