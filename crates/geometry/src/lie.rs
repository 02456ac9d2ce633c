//! Exponential and logarithm of SO(3) and SE(3), with ORB-SLAM2's (g2o's) tangent order:
//! a twist is `(ω, υ)`, rotation first, and poses are perturbed on the left, `exp(δ) · T`.

use nalgebra::{Matrix3, Translation3, UnitQuaternion, Vector3, Vector6};

use crate::Se3;

/// `[v]ₓ`, the cross-product matrix: `[v]ₓ w = v × w`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// `V(ω)`, which maps the translational part of a twist to the translation of its exponential.
fn left_jacobian_so3(omega: &Vector3<f64>) -> Matrix3<f64> {
    let theta2 = omega.norm_squared();
    let w = skew(omega);
    if theta2 < 1e-10 {
        return Matrix3::identity() + 0.5 * w + w * w / 6.0;
    }
    let theta = theta2.sqrt();
    Matrix3::identity() + (1.0 - theta.cos()) / theta2 * w + (theta - theta.sin()) / (theta2 * theta) * w * w
}

/// The rigid transform of a twist `(ω, υ)`: rotation `exp([ω]ₓ)`, translation `V(ω) υ`.
pub fn se3_exp(twist: &Vector6<f64>) -> Se3 {
    let omega = Vector3::new(twist[0], twist[1], twist[2]);
    let upsilon = Vector3::new(twist[3], twist[4], twist[5]);
    let rotation = UnitQuaternion::from_scaled_axis(omega);
    Se3::from_parts(Translation3::from(left_jacobian_so3(&omega) * upsilon), rotation)
}

/// The twist `(ω, υ)` of a rigid transform, the inverse of [`se3_exp`] for rotations below π.
pub fn se3_log(pose: &Se3) -> Vector6<f64> {
    let omega = pose.rotation.scaled_axis();
    let v = left_jacobian_so3(&omega);
    let upsilon = v.try_inverse().unwrap_or_else(Matrix3::identity) * pose.translation.vector;
    Vector6::new(omega.x, omega.y, omega.z, upsilon.x, upsilon.y, upsilon.z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_log_round_trip() {
        for twist in [
            Vector6::new(0.1, -0.2, 0.3, 1.0, 2.0, -0.5),
            Vector6::new(1e-9, 0.0, 0.0, 0.3, 0.0, 0.0),
            Vector6::new(0.0, 2.5, 0.0, -4.0, 1.0, 0.2),
        ] {
            let pose = se3_exp(&twist);
            assert!((se3_log(&pose) - twist).norm() < 1e-9, "{twist:?}");
        }
        // A pure translation twist is the translation itself.
        let t = se3_exp(&Vector6::new(0.0, 0.0, 0.0, 1.0, 2.0, 3.0));
        assert!((t.translation.vector - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-12);
        assert!(
            skew(&Vector3::new(1.0, 2.0, 3.0)) * Vector3::new(-1.0, 0.5, 2.0)
                == Vector3::new(1.0, 2.0, 3.0).cross(&Vector3::new(-1.0, 0.5, 2.0))
        );
    }
}
