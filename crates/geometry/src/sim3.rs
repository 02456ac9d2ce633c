//! Similarity transforms Sim(3) — rotation, translation and scale, `p ↦ s R p + t` — with their
//! exponential and logarithm in g2o's tangent order `(ω, υ, σ)` (rotation, translation, log
//! scale), as ORB-SLAM2's monocular loop closing uses them to correct scale drift.

use nalgebra::{Matrix3, Point3, Translation3, UnitQuaternion, Vector3};

use crate::Se3;
use crate::lie::skew;

/// The tangent of Sim(3): `(ω, υ, σ)`, rotation first, `σ = ln s` last (g2o's order).
pub type Vector7 = nalgebra::SVector<f64, 7>;

/// A similarity `p ↦ s R p + t`, named like poses for what it maps (`world_from_camera`…).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sim3 {
    /// Rotation `R`.
    pub rotation: UnitQuaternion<f64>,
    /// Translation `t`, in the target frame's units.
    pub translation: Vector3<f64>,
    /// Scale `s` (> 0).
    pub scale: f64,
}

impl Default for Sim3 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Sim3 {
    /// The identity.
    pub fn identity() -> Self {
        Self { rotation: UnitQuaternion::identity(), translation: Vector3::zeros(), scale: 1.0 }
    }

    /// `s R p + t` from its parts.
    pub fn new(rotation: UnitQuaternion<f64>, translation: Vector3<f64>, scale: f64) -> Self {
        Self { rotation, translation, scale }
    }

    /// A rigid transform as a similarity of scale 1.
    pub fn from_se3(pose: &Se3) -> Self {
        Self::new(pose.rotation, pose.translation.vector, 1.0)
    }

    /// The rigid part of a similarity as ORB-SLAM2 turns a corrected keyframe's Sim(3) back into a
    /// pose: the rotation, and the translation divided by the scale (`[R | t/s]`).
    pub fn to_se3(&self) -> Se3 {
        Se3::from_parts(Translation3::from(self.translation / self.scale), self.rotation)
    }

    /// `s R p + t`.
    pub fn transform_point(&self, p: &Point3<f64>) -> Point3<f64> {
        Point3::from(self.scale * (self.rotation * p.coords) + self.translation)
    }

    /// The inverse: `p ↦ (1/s) Rᵀ (p − t)`.
    pub fn inverse(&self) -> Self {
        let rotation = self.rotation.inverse();
        let scale = 1.0 / self.scale;
        Self { rotation, translation: -(scale * (rotation * self.translation)), scale }
    }

    /// `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Self) -> Self {
        Self {
            rotation: self.rotation * other.rotation,
            translation: self.scale * (self.rotation * other.translation) + self.translation,
            scale: self.scale * other.scale,
        }
    }

    /// The exponential of a tangent `(ω, υ, σ)`: `R = exp([ω]ₓ)`, `s = e^σ`, `t = W(ω, σ) υ`.
    pub fn exp(tangent: &Vector7) -> Self {
        let omega = Vector3::new(tangent[0], tangent[1], tangent[2]);
        let upsilon = Vector3::new(tangent[3], tangent[4], tangent[5]);
        let sigma = tangent[6];
        Self {
            rotation: UnitQuaternion::from_scaled_axis(omega),
            translation: translation_jacobian(&omega, sigma) * upsilon,
            scale: sigma.exp(),
        }
    }

    /// The tangent `(ω, υ, σ)` of a similarity, the inverse of [`Sim3::exp`] for rotations below π.
    pub fn log(&self) -> Vector7 {
        let omega = self.rotation.scaled_axis();
        let sigma = self.scale.ln();
        let w = translation_jacobian(&omega, sigma);
        let upsilon = w.try_inverse().unwrap_or_else(Matrix3::identity) * self.translation;
        Vector7::from_column_slice(&[omega.x, omega.y, omega.z, upsilon.x, upsilon.y, upsilon.z, sigma])
    }

    /// The adjoint: `self · exp(δ) = exp(Ad · δ) · self` for tangents in `(ω, υ, σ)` order.
    pub fn adjoint(&self) -> nalgebra::SMatrix<f64, 7, 7> {
        let r = *self.rotation.to_rotation_matrix().matrix();
        let mut ad = nalgebra::SMatrix::<f64, 7, 7>::zeros();
        ad.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        ad.fixed_view_mut::<3, 3>(3, 0).copy_from(&(skew(&self.translation) * r));
        ad.fixed_view_mut::<3, 3>(3, 3).copy_from(&(self.scale * r));
        ad.fixed_view_mut::<3, 1>(3, 6).copy_from(&(-self.translation));
        ad[(6, 6)] = 1.0;
        ad
    }
}

/// `W(ω, σ)`, which takes the translational tangent to the translation of the exponential:
/// `W = A [ω]ₓ + B [ω]ₓ² + C I`, with the limits for small rotations and small scale changes.
fn translation_jacobian(omega: &Vector3<f64>, sigma: f64) -> Matrix3<f64> {
    const EPS: f64 = 1e-6;
    let theta2 = omega.norm_squared();
    let theta = theta2.sqrt();
    let w = skew(omega);
    let scale = sigma.exp();
    let (a, b, c);
    if sigma.abs() < EPS {
        c = 1.0;
        if theta < EPS {
            (a, b) = (0.5, 1.0 / 6.0);
        } else {
            a = (1.0 - theta.cos()) / theta2;
            b = (theta - theta.sin()) / (theta2 * theta);
        }
    } else {
        c = (scale - 1.0) / sigma;
        if theta < EPS {
            let sigma2 = sigma * sigma;
            a = ((sigma - 1.0) * scale + 1.0) / sigma2;
            b = (scale * 0.5 * sigma2 + scale - 1.0 - sigma * scale) / (sigma2 * sigma);
        } else {
            let (sa, sb) = (scale * theta.sin(), scale * theta.cos());
            let denominator = theta2 + sigma * sigma;
            a = (sa * sigma + (1.0 - sb) * theta) / (theta * denominator);
            b = (c - ((sb - 1.0) * sigma + sa * theta) / denominator) / theta2;
        }
    }
    a * w + b * w * w + c * Matrix3::identity()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::se3_exp;

    fn tangents() -> Vec<Vector7> {
        [
            [0.1, -0.2, 0.3, 1.0, 2.0, -0.5, 0.4],
            [0.0, 0.0, 0.0, 0.3, -0.1, 0.2, -0.7],
            [1e-9, 0.0, 0.0, 0.3, 0.0, 0.0, 1e-9],
            [0.0, 2.5, 0.0, -4.0, 1.0, 0.2, 0.0],
            [0.5, 0.1, -0.3, 0.0, 0.0, 0.0, 2.0],
        ]
        .iter()
        .map(|t| Vector7::from_column_slice(t))
        .collect()
    }

    #[test]
    fn exp_log_round_trip() {
        for t in tangents() {
            let s = Sim3::exp(&t);
            assert!((s.log() - t).norm() < 1e-9, "{t:?}: {:?}", s.log());
        }
    }

    #[test]
    fn exp_is_the_flow_of_the_generator() {
        // exp(δ) = lim (I + δ/n)ⁿ: compose n small steps of the first-order map and compare.
        for t in tangents() {
            let n = 200_000;
            let step = t / n as f64;
            let omega = Vector3::new(step[0], step[1], step[2]);
            let small = Sim3::new(
                UnitQuaternion::from_scaled_axis(omega),
                Vector3::new(step[3], step[4], step[5]),
                step[6].exp(),
            );
            let mut flow = Sim3::identity();
            for _ in 0..n {
                flow = small.compose(&flow);
            }
            let exact = Sim3::exp(&t);
            assert!((flow.translation - exact.translation).norm() < 1e-4, "{t:?}");
            assert!((flow.scale - exact.scale).abs() < 1e-9 * exact.scale.max(1.0), "{t:?}");
            assert!(flow.rotation.angle_to(&exact.rotation) < 1e-9, "{t:?}");
        }
    }

    #[test]
    fn without_scale_it_is_se3() {
        let twist = nalgebra::Vector6::new(0.2, -0.1, 0.4, 1.0, -2.0, 0.5);
        let mut t = Vector7::zeros();
        t.fixed_rows_mut::<6>(0).copy_from(&twist);
        let s = Sim3::exp(&t);
        let pose = se3_exp(&twist);
        assert!((s.translation - pose.translation.vector).norm() < 1e-12);
        assert!(s.rotation.angle_to(&pose.rotation) < 1e-12);
        assert!((s.to_se3().translation.vector - pose.translation.vector).norm() < 1e-12);
    }

    #[test]
    fn composition_inverse_and_points_agree() {
        let ts = tangents();
        let (a, b) = (Sim3::exp(&ts[0]), Sim3::exp(&ts[1]));
        let p = Point3::new(0.3, -1.2, 4.0);
        let ab = a.compose(&b);
        assert!((ab.transform_point(&p) - a.transform_point(&b.transform_point(&p))).norm() < 1e-12);
        let back = a.inverse().transform_point(&a.transform_point(&p));
        assert!((back - p).norm() < 1e-12);
        let id = a.compose(&a.inverse());
        assert!(id.translation.norm() < 1e-12 && (id.scale - 1.0).abs() < 1e-12);
    }

    #[test]
    fn the_adjoint_moves_a_perturbation_across() {
        let ts = tangents();
        let x = Sim3::exp(&ts[0]);
        let delta = Vector7::from_column_slice(&[1e-3, -2e-3, 5e-4, 2e-3, 1e-3, -1e-3, 3e-3]);
        let right = x.compose(&Sim3::exp(&delta));
        let left = Sim3::exp(&(x.adjoint() * delta)).compose(&x);
        assert!((right.translation - left.translation).norm() < 1e-9);
        assert!((right.scale - left.scale).abs() < 1e-12);
        assert!(right.rotation.angle_to(&left.rotation) < 1e-12);
    }
}
