use nalgebra::{Matrix3, Rotation3, UnitQuaternion};

/// The rotation angle of a rotation matrix, in radians, in `[0, π]`.
///
/// Computed as `atan2(|sin θ|, cos θ)` from the skew and trace parts, which stays accurate for tiny
/// angles where `acos((trace - 1) / 2)` loses half its digits.
pub fn rotation_angle_rad(r: &Matrix3<f64>) -> f64 {
    let cos = (r.trace() - 1.0) * 0.5;
    let sin = 0.5
        * ((r[(2, 1)] - r[(1, 2)]).powi(2)
            + (r[(0, 2)] - r[(2, 0)]).powi(2)
            + (r[(1, 0)] - r[(0, 1)]).powi(2))
        .sqrt();
    sin.atan2(cos)
}

/// The rotation nearest to a matrix read from a file, whose entries carry only a few digits.
///
/// Returns `None` when the matrix is far from a rotation (entries not finite, or not orthonormal
/// to 1e-2), so that readers can report the line instead of silently fixing garbage.
pub fn rotation_from_matrix(m: &Matrix3<f64>) -> Option<UnitQuaternion<f64>> {
    if m.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let defect = (m.transpose() * m - Matrix3::identity()).amax();
    if defect > 1e-2 || m.determinant() <= 0.0 {
        return None;
    }
    let rotation = Rotation3::from_matrix_eps(m, 1e-15, 100, Rotation3::identity());
    Some(UnitQuaternion::from_rotation_matrix(&rotation))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn angle_is_accurate_for_small_and_large_rotations() {
        for angle in [1e-9, 1e-4, 0.3, 2.0, 3.1] {
            let r = Rotation3::from_axis_angle(&Vector3::y_axis(), angle);
            let got = rotation_angle_rad(r.matrix());
            assert!((got - angle).abs() < 1e-12 * angle.max(1.0), "{angle} vs {got}");
        }
    }

    #[test]
    fn nearly_orthonormal_matrix_is_accepted_and_garbage_is_not() {
        let r = Rotation3::from_euler_angles(0.1, -0.2, 0.3);
        let rounded = r.matrix().map(|v: f64| (v * 1e6).round() / 1e6);
        let q = rotation_from_matrix(&rounded).expect("close to a rotation");
        assert!(q.angle_to(&UnitQuaternion::from_rotation_matrix(&r)) < 1e-5);
        assert!(rotation_from_matrix(&(rounded * 2.0)).is_none());
        assert!(rotation_from_matrix(&-Matrix3::identity()).is_none());
        assert!(rotation_from_matrix(&Matrix3::from_element(f64::NAN)).is_none());
    }
}
