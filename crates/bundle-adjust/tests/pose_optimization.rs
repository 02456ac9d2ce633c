//! Motion-only BA recovers a perturbed pose from noisy observations with outliers.

use bundle_adjust::pose::{Measurement, Observation, optimize_pose};
use geometry::nalgebra::{Point3, Translation3, UnitQuaternion, Vector2};
use geometry::{Pinhole, Se3};

const CAMERA: Pinhole = Pinhole { fx: 718.856, fy: 718.856, cx: 607.1928, cy: 185.2157 };
const BF: f64 = 386.1448;

/// A deterministic standard normal sample (Box–Muller on a hash).
fn normal(i: u64) -> f64 {
    // SplitMix64's finalizer: consecutive inputs give independent-looking outputs.
    let h = |x: u64| {
        let mut z = x.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    let (u1, u2) = (h(2 * i + 1).max(1e-12), h(2 * i + 2));
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn scene(stereo: bool) -> (Se3, Vec<Observation>, Vec<bool>) {
    let truth = Se3::from_parts(
        Translation3::new(0.3, -0.1, 2.0),
        UnitQuaternion::from_euler_angles(0.02, -0.05, 0.01),
    );
    let mut obs = Vec::new();
    let mut is_outlier = Vec::new();
    for i in 0..300u64 {
        let p_cam = Point3::new(
            normal(10 * i) * 6.0,
            normal(10 * i + 1) * 1.5,
            5.0 + (normal(10 * i + 2).abs() * 15.0),
        );
        let Some(uv) = CAMERA.project(&p_cam) else { continue };
        if !(0.0..1241.0).contains(&uv.x) || !(0.0..376.0).contains(&uv.y) {
            continue;
        }
        let outlier = i % 7 == 3;
        let noise = Vector2::new(normal(10 * i + 3), normal(10 * i + 4));
        let offset = if outlier {
            Vector2::new(25.0 + 40.0 * normal(10 * i + 5).abs(), -30.0)
        } else {
            Vector2::zeros()
        };
        let measured = uv + noise + offset;
        let measurement = if stereo && i % 2 == 0 {
            Measurement::Stereo { uv: measured, u_right: uv.x - BF / p_cam.z + normal(10 * i + 6) + offset.x }
        } else {
            Measurement::Mono(measured)
        };
        obs.push(Observation { point_in_world: truth.inverse() * p_cam, measurement, information: 1.0 });
        is_outlier.push(outlier);
    }
    (truth, obs, is_outlier)
}

fn check(stereo: bool) {
    let (truth, obs, is_outlier) = scene(stereo);
    let initial = Se3::from_parts(
        Translation3::new(0.1, 0.05, -0.08),
        UnitQuaternion::from_euler_angles(0.0, 0.03, 0.0),
    ) * truth;
    let estimate = optimize_pose(&CAMERA, BF, initial, &obs);
    let error = estimate.camera_from_world * truth.inverse();
    assert!(
        error.translation.vector.norm() < 0.02,
        "translation error {} m",
        error.translation.vector.norm()
    );
    assert!(
        error.rotation.angle().to_degrees() < 0.05,
        "rotation error {}°",
        error.rotation.angle().to_degrees()
    );
    let outliers_kept =
        estimate.inliers.iter().zip(&is_outlier).filter(|(inlier, out)| **inlier && **out).count();
    let inliers_lost =
        estimate.inliers.iter().zip(&is_outlier).filter(|(inlier, out)| !**inlier && !**out).count();
    let good = is_outlier.iter().filter(|o| !**o).count();
    assert_eq!(outliers_kept, 0, "every gross outlier is rejected");
    // With unit-variance noise the χ² test at 95 % drops about 5 % of the good observations.
    assert!(inliers_lost * 100 <= good * 10, "{inliers_lost} of {good} good observations rejected");
    assert_eq!(estimate.inlier_count, estimate.inliers.iter().filter(|i| **i).count());
}

#[test]
fn recovers_the_pose_from_monocular_observations() {
    check(false);
}

#[test]
fn recovers_the_pose_from_stereo_and_monocular_observations() {
    check(true);
}

#[test]
fn degenerate_input_does_not_fail() {
    let (truth, obs, _) = scene(false);
    let few = optimize_pose(&CAMERA, BF, truth, &obs[..3]);
    assert!(few.inlier_count <= 3 && few.inliers.len() == 3);
    let nothing = optimize_pose(&CAMERA, BF, truth, &[]);
    assert_eq!((nothing.camera_from_world, nothing.inlier_count), (truth, 0));
}
