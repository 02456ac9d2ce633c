use nalgebra::{Matrix3, Point3, UnitQuaternion, Vector3};

use crate::Sim3;

/// A least-squares alignment: the similarity `p ↦ s R p + t` from the source frame to the target
/// frame (scale exactly 1 when asked without scale).
pub type Alignment = Sim3;

/// Why an alignment could not be computed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum AlignError {
    /// The two point sets have different lengths.
    #[error("cannot align {source_len} points to {target_len} points")]
    LengthMismatch {
        /// Number of source points.
        source_len: usize,
        /// Number of target points.
        target_len: usize,
    },
    /// Fewer points than the alignment needs, or all source points coincide.
    #[error("alignment needs at least 3 distinct points, got {0}")]
    Degenerate(usize),
}

/// Least-squares rigid (or, with `with_scale`, similarity) alignment of `source` onto `target`
/// (Umeyama 1991), the closed form used by evo and by Horn's absolute orientation.
///
/// Minimizes `Σ |target_i - (s R source_i + t)|²`. The reflection case is corrected, so `R` is
/// always a proper rotation.
pub fn umeyama(
    source: &[Point3<f64>],
    target: &[Point3<f64>],
    with_scale: bool,
) -> Result<Alignment, AlignError> {
    if source.len() != target.len() {
        return Err(AlignError::LengthMismatch { source_len: source.len(), target_len: target.len() });
    }
    let n = source.len();
    if n < 3 {
        return Err(AlignError::Degenerate(n));
    }
    let inv_n = 1.0 / n as f64;
    let mean_source = source.iter().map(|p| p.coords).sum::<Vector3<f64>>() * inv_n;
    let mean_target = target.iter().map(|p| p.coords).sum::<Vector3<f64>>() * inv_n;

    let mut covariance = Matrix3::zeros();
    let mut source_variance = 0.0;
    for (s, t) in source.iter().zip(target) {
        let ds = s.coords - mean_source;
        let dt = t.coords - mean_target;
        covariance += dt * ds.transpose();
        source_variance += ds.norm_squared();
    }
    covariance *= inv_n;
    source_variance *= inv_n;
    if source_variance <= f64::MIN_POSITIVE {
        return Err(AlignError::Degenerate(n));
    }

    let svd = covariance.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(AlignError::Degenerate(n));
    };
    let mut sign = Vector3::new(1.0, 1.0, 1.0);
    if u.determinant() * v_t.determinant() < 0.0 {
        sign.z = -1.0;
    }
    let rotation_matrix = u * Matrix3::from_diagonal(&sign) * v_t;
    let scale = if with_scale { svd.singular_values.dot(&sign) / source_variance } else { 1.0 };
    let rotation = UnitQuaternion::from_matrix(&rotation_matrix);
    let translation = mean_target - scale * (rotation * mean_source);
    Ok(Alignment { rotation, translation, scale })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud() -> Vec<Point3<f64>> {
        (0..20)
            .map(|i| {
                let f = i as f64;
                Point3::new(f.sin() * 3.0, (0.7 * f).cos(), 0.1 * f * f)
            })
            .collect()
    }

    #[test]
    fn recovers_a_known_similarity() {
        let truth = Alignment {
            rotation: UnitQuaternion::from_euler_angles(0.3, -1.1, 2.0),
            translation: Vector3::new(4.0, -2.0, 0.5),
            scale: 2.5,
        };
        let source = cloud();
        let target: Vec<_> = source.iter().map(|p| truth.transform_point(p)).collect();
        let found = umeyama(&source, &target, true).unwrap();
        assert!(found.rotation.angle_to(&truth.rotation) < 1e-12);
        assert!((found.translation - truth.translation).norm() < 1e-11);
        assert!((found.scale - truth.scale).abs() < 1e-12);

        let rigid = umeyama(&source, &target, false).unwrap();
        assert_eq!(rigid.scale, 1.0);
        assert!(rigid.rotation.angle_to(&truth.rotation) < 1e-12);
    }

    #[test]
    fn mirrored_points_still_give_a_rotation() {
        let source = cloud();
        let target: Vec<_> = source.iter().map(|p| Point3::new(-p.x, p.y, p.z)).collect();
        let found = umeyama(&source, &target, false).unwrap();
        assert!((found.rotation.to_rotation_matrix().matrix().determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn rejects_degenerate_input() {
        let p = Point3::new(1.0, 2.0, 3.0);
        assert_eq!(umeyama(&[p; 2], &[p; 2], false), Err(AlignError::Degenerate(2)));
        assert_eq!(umeyama(&[p; 5], &[p; 5], true), Err(AlignError::Degenerate(5)));
        assert!(matches!(umeyama(&[p; 4], &[p; 3], true), Err(AlignError::LengthMismatch { .. })));
    }
}
