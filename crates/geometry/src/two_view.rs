//! Two-view reconstruction for monocular initialization, as ORB-SLAM2's `Initializer`: from
//! keypoint matches between two images of one calibrated camera, a homography and a fundamental
//! matrix are each found by RANSAC (the same 8-point samples, ORB-SLAM2's symmetric-transfer
//! scores), the homography is taken when `R_H = S_H / (S_H + S_F) > 0.40`, and the motion is
//! recovered from it (Faugeras' 8 solutions) or from the essential matrix (4 solutions) by
//! triangulating the inliers: the solution must see enough points in front of both cameras,
//! reproject them within 2σ, be clearly better than the others, and have enough parallax.
//!
//! The translation has unit length (the scale of a monocular map is free); the points are in
//! the first camera's frame at that scale. Pixels throughout; no distortion (undistort first).

use nalgebra::{
    DMatrix, Matrix3, Matrix3x4, Matrix4, Point3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3,
};

use crate::{Pinhole, Se3, SplitMix64};

/// Thresholds (ORB-SLAM2's defaults).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TwoViewConfig {
    /// Keypoint position noise, pixels (ORB-SLAM2: 1.0).
    pub sigma_px: f64,
    /// RANSAC iterations, each an 8-point sample shared by both models (200).
    pub iterations: usize,
    /// Parallax the chosen solution needs, degrees (1.0).
    pub min_parallax_deg: f64,
    /// Points the chosen solution must triangulate (50).
    pub min_triangulated: usize,
    /// Seed of the sample draws.
    pub seed: u64,
}

impl Default for TwoViewConfig {
    fn default() -> Self {
        Self { sigma_px: 1.0, iterations: 200, min_parallax_deg: 1.0, min_triangulated: 50, seed: 0 }
    }
}

/// Which model the motion came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TwoViewModel {
    /// A homography: a planar scene, or little parallax.
    Homography,
    /// The fundamental matrix: a general scene.
    Fundamental,
}

/// A two-view reconstruction.
#[derive(Clone, Debug, PartialEq)]
pub struct TwoView {
    /// Motion of the second camera, `second_from_first`; the translation has unit length.
    pub second_from_first: Se3,
    /// Per match: its point in the first camera's frame, when triangulated with parallax.
    pub points: Vec<Option<Point3<f64>>>,
    /// The model the motion came from.
    pub model: TwoViewModel,
    /// `S_H / (S_H + S_F)`.
    pub homography_ratio: f64,
    /// ORB-SLAM2's parallax of the solution (of the 50th-largest parallax), degrees.
    pub parallax_deg: f64,
}

/// Why two views did not give a reconstruction (ORB-SLAM2 then waits for another pair).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum TwoViewFailure {
    /// Fewer than 8 matches.
    #[error("fewer than 8 matches")]
    TooFewMatches,
    /// The chosen model decomposes into no usable motion (degenerate singular values).
    #[error("the model does not decompose into a motion")]
    Degenerate,
    /// Too few points triangulate for any motion.
    #[error("too few points triangulate in front of both cameras")]
    FewTriangulated,
    /// Several motions explain the matches about as well.
    #[error("several motions explain the matches")]
    Ambiguous,
    /// The best motion has too little parallax (a rotation without translation, say).
    #[error("too little parallax")]
    LowParallax,
}

/// Hartley normalization as ORB-SLAM2 does it: centred, scaled by the mean absolute deviation
/// per axis. Returns the points and `T` with `normalized = T · point`.
fn normalize(points: &[Vector2<f64>]) -> (Vec<Vector2<f64>>, Matrix3<f64>) {
    let n = points.len().max(1) as f64;
    let mean = points.iter().fold(Vector2::zeros(), |a, p| a + p) / n;
    let dev = points.iter().fold(Vector2::zeros(), |a, p| a + (p - mean).abs()) / n;
    let s = Vector2::new(1.0 / dev.x.max(1e-12), 1.0 / dev.y.max(1e-12));
    let normalized = points.iter().map(|p| (p - mean).component_mul(&s)).collect();
    let t = Matrix3::new(s.x, 0.0, -mean.x * s.x, 0.0, s.y, -mean.y * s.y, 0.0, 0.0, 1.0);
    (normalized, t)
}

/// The right singular vector of the smallest singular value of `a` (rows × 9, rows ≥ 8), as a
/// row-major 3×3 matrix. `a` is padded to square so that the null vector is always computed.
fn null_vector_3x3(mut a: DMatrix<f64>) -> Option<Matrix3<f64>> {
    if a.nrows() < a.ncols() {
        let cols = a.ncols();
        a = a.resize_vertically(cols, 0.0);
    }
    let svd = a.svd(false, true);
    let v_t = svd.v_t?;
    let (k, _) = svd.singular_values.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
    let h = v_t.row(k);
    Some(Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]))
}

fn homography(p1: &[Vector2<f64>], p2: &[Vector2<f64>]) -> Option<Matrix3<f64>> {
    let mut a = DMatrix::zeros(2 * p1.len(), 9);
    for (i, (x1, x2)) in p1.iter().zip(p2).enumerate() {
        let (u1, v1, u2, v2) = (x1.x, x1.y, x2.x, x2.y);
        let rows = [
            [0.0, 0.0, 0.0, -u1, -v1, -1.0, v2 * u1, v2 * v1, v2],
            [u1, v1, 1.0, 0.0, 0.0, 0.0, -u2 * u1, -u2 * v1, -u2],
        ];
        for (r, row) in rows.iter().enumerate() {
            for (c, &v) in row.iter().enumerate() {
                a[(2 * i + r, c)] = v;
            }
        }
    }
    null_vector_3x3(a)
}

fn fundamental(p1: &[Vector2<f64>], p2: &[Vector2<f64>]) -> Option<Matrix3<f64>> {
    let mut a = DMatrix::zeros(p1.len(), 9);
    for (i, (x1, x2)) in p1.iter().zip(p2).enumerate() {
        let (u1, v1, u2, v2) = (x1.x, x1.y, x2.x, x2.y);
        for (c, v) in [u2 * u1, u2 * v1, u2, v2 * u1, v2 * v1, v2, u1, v1, 1.0].into_iter().enumerate() {
            a[(i, c)] = v;
        }
    }
    let f = null_vector_3x3(a)?;
    // Rank 2.
    let svd = f.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut w = svd.singular_values;
    w[2] = 0.0;
    Some(u * Matrix3::from_diagonal(&w) * v_t)
}

fn apply_h(h: &Matrix3<f64>, p: &Vector2<f64>) -> Option<Vector2<f64>> {
    let q = h * Vector3::new(p.x, p.y, 1.0);
    (q.z.abs() > 1e-12).then(|| Vector2::new(q.x / q.z, q.y / q.z))
}

/// ORB-SLAM2's `CheckHomography`: symmetric transfer error, χ² 5.991 each way.
fn score_homography(
    h21: &Matrix3<f64>,
    p1: &[Vector2<f64>],
    p2: &[Vector2<f64>],
    inv_sigma2: f64,
) -> (f64, Vec<bool>) {
    const TH: f64 = 5.991;
    let Some(h12) = h21.try_inverse() else { return (0.0, vec![false; p1.len()]) };
    let mut score = 0.0;
    let inliers = p1
        .iter()
        .zip(p2)
        .map(|(x1, x2)| {
            let mut good = true;
            for (from, to, h) in [(x2, x1, &h12), (x1, x2, h21)] {
                let chi2 = apply_h(h, from).map_or(f64::INFINITY, |q| (to - q).norm_squared() * inv_sigma2);
                if chi2 > TH {
                    good = false;
                } else {
                    score += TH - chi2;
                }
            }
            good
        })
        .collect();
    (score, inliers)
}

/// ORB-SLAM2's `CheckFundamental`: distance to the epipolar line each way, χ² 3.841, scored
/// against 5.991 (as the homography's, so that the two scores compare).
fn score_fundamental(
    f21: &Matrix3<f64>,
    p1: &[Vector2<f64>],
    p2: &[Vector2<f64>],
    inv_sigma2: f64,
) -> (f64, Vec<bool>) {
    const TH: f64 = 3.841;
    const TH_SCORE: f64 = 5.991;
    let mut score = 0.0;
    let inliers = p1
        .iter()
        .zip(p2)
        .map(|(x1, x2)| {
            let (h1, h2) = (Vector3::new(x1.x, x1.y, 1.0), Vector3::new(x2.x, x2.y, 1.0));
            let mut good = true;
            for (line, point) in [(f21 * h1, h2), (f21.transpose() * h2, h1)] {
                let num = line.dot(&point);
                let chi2 = num * num / (line.x * line.x + line.y * line.y).max(1e-300) * inv_sigma2;
                if chi2 > TH {
                    good = false;
                } else {
                    score += TH_SCORE - chi2;
                }
            }
            good
        })
        .collect();
    (score, inliers)
}

/// Linear triangulation (DLT) of one match with the projection matrices of both cameras.
fn triangulate(
    x1: &Vector2<f64>,
    x2: &Vector2<f64>,
    p1: &Matrix3x4<f64>,
    p2: &Matrix3x4<f64>,
) -> Option<Point3<f64>> {
    let mut a = Matrix4::zeros();
    a.set_row(0, &(x1.x * p1.row(2) - p1.row(0)));
    a.set_row(1, &(x1.y * p1.row(2) - p1.row(1)));
    a.set_row(2, &(x2.x * p2.row(2) - p2.row(0)));
    a.set_row(3, &(x2.y * p2.row(2) - p2.row(1)));
    let svd = a.svd(false, true);
    let v_t = svd.v_t?;
    let (k, _) = svd.singular_values.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
    let x = v_t.row(k);
    (x[3].abs() > 1e-12)
        .then(|| Point3::new(x[0] / x[3], x[1] / x[3], x[2] / x[3]))
        .filter(|p| p.coords.iter().all(|v| v.is_finite()))
}

/// A candidate motion checked by triangulating the inliers (ORB-SLAM2's `CheckRT`).
struct Checked {
    good: usize,
    parallax_deg: f64,
    points: Vec<Option<Point3<f64>>>,
}

fn check_motion(
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    camera: &Pinhole,
    p1: &[Vector2<f64>],
    p2: &[Vector2<f64>],
    inliers: &[bool],
    th2: f64,
) -> Checked {
    let k = Matrix3::new(camera.fx, 0.0, camera.cx, 0.0, camera.fy, camera.cy, 0.0, 0.0, 1.0);
    let mut rt = Matrix3x4::zeros();
    rt.fixed_view_mut::<3, 3>(0, 0).copy_from(r);
    rt.set_column(3, t);
    let proj1 = k * Matrix3x4::identity();
    let proj2 = k * rt;
    let centre2 = -r.transpose() * t;
    let mut cos_parallax = Vec::new();
    let mut points = vec![None; p1.len()];
    let mut good = 0;
    for i in (0..p1.len()).filter(|&i| inliers[i]) {
        let Some(x) = triangulate(&p1[i], &p2[i], &proj1, &proj2) else { continue };
        let (n1, n2) = (x.coords, x.coords - centre2);
        let cos = n1.dot(&n2) / (n1.norm() * n2.norm());
        let in_second = r * x.coords + t;
        if (x.z <= 0.0 || in_second.z <= 0.0) && cos < 0.99998 {
            continue;
        }
        let reprojects = |p: &Vector3<f64>, observed: &Vector2<f64>| {
            let z = p.z;
            let u = Vector2::new(camera.fx * p.x / z + camera.cx, camera.fy * p.y / z + camera.cy);
            (u - observed).norm_squared() <= th2
        };
        if !reprojects(&x.coords, &p1[i]) || !reprojects(&in_second, &p2[i]) {
            continue;
        }
        cos_parallax.push(cos);
        good += 1;
        if cos < 0.99998 {
            points[i] = Some(x);
        }
    }
    let parallax_deg = if cos_parallax.is_empty() {
        0.0
    } else {
        cos_parallax.sort_by(f64::total_cmp);
        cos_parallax[50.min(cos_parallax.len() - 1)].clamp(-1.0, 1.0).acos().to_degrees()
    };
    Checked { good, parallax_deg, points }
}

/// The four motions of an essential matrix.
fn motions_from_essential(e: &Matrix3<f64>) -> Option<Vec<(Matrix3<f64>, Vector3<f64>)>> {
    let svd = e.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let t = u.column(2).normalize();
    let w = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let proper = |r: Matrix3<f64>| if r.determinant() < 0.0 { -r } else { r };
    let (r1, r2) = (proper(u * w * v_t), proper(u * w.transpose() * v_t));
    Some(vec![(r1, t), (r2, t), (r1, -t), (r2, -t)])
}

/// Faugeras' eight motions of a calibrated homography `A = K⁻¹ H K`.
fn motions_from_homography(a: &Matrix3<f64>) -> Option<Vec<(Matrix3<f64>, Vector3<f64>)>> {
    // nalgebra's `svd` sorts the singular values in decreasing order, with their vectors.
    let svd = a.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let w = svd.singular_values;
    let s = u.determinant() * v_t.determinant();
    let (d1, d2, d3) = (w[0], w[1], w[2]);
    if d1 / d2 < 1.00001 || d2 / d3 < 1.00001 {
        return None;
    }
    let (a1, a3) = ((d1 * d1 - d2 * d2) / (d1 * d1 - d3 * d3), (d2 * d2 - d3 * d3) / (d1 * d1 - d3 * d3));
    let (x1, x3) = (a1.sqrt(), a3.sqrt());
    let xs1 = [x1, x1, -x1, -x1];
    let xs3 = [x3, -x3, x3, -x3];
    let root = ((d1 * d1 - d2 * d2) * (d2 * d2 - d3 * d3)).sqrt();
    let mut out = Vec::with_capacity(8);
    // d' = d2.
    let (st, ct) = (root / ((d1 + d3) * d2), (d2 * d2 + d1 * d3) / ((d1 + d3) * d2));
    for (i, sign) in [1.0, -1.0, -1.0, 1.0].into_iter().enumerate() {
        let rp = Matrix3::new(ct, 0.0, -sign * st, 0.0, 1.0, 0.0, sign * st, 0.0, ct);
        let tp = Vector3::new(xs1[i], 0.0, -xs3[i]) * (d1 - d3);
        out.push((s * u * rp * v_t, (u * tp).normalize()));
    }
    // d' = −d2.
    let (sp, cp) = (root / ((d1 - d3) * d2), (d1 * d3 - d2 * d2) / ((d1 - d3) * d2));
    for (i, sign) in [1.0, -1.0, -1.0, 1.0].into_iter().enumerate() {
        let rp = Matrix3::new(cp, 0.0, sign * sp, 0.0, -1.0, 0.0, sign * sp, 0.0, -cp);
        let tp = Vector3::new(xs1[i], 0.0, xs3[i]) * (d1 + d3);
        out.push((s * u * rp * v_t, (u * tp).normalize()));
    }
    Some(out)
}

/// The best-scoring model over the samples: fitted on the normalized points, denormalized,
/// scored on all matches. Returns its score, the model and its inliers.
fn ransac(
    samples: &[[usize; 8]],
    normalized: (&[Vector2<f64>], &[Vector2<f64>]),
    fit: impl Fn(&[Vector2<f64>], &[Vector2<f64>]) -> Option<Matrix3<f64>>,
    denormalize: impl Fn(Matrix3<f64>) -> Matrix3<f64>,
    score: impl Fn(&Matrix3<f64>) -> (f64, Vec<bool>),
) -> Option<(f64, Matrix3<f64>, Vec<bool>)> {
    let mut best: Option<(f64, Matrix3<f64>, Vec<bool>)> = None;
    for sample in samples {
        let (s1, s2): (Vec<_>, Vec<_>) = sample.iter().map(|&i| (normalized.0[i], normalized.1[i])).unzip();
        let Some(m) = fit(&s1, &s2).map(&denormalize) else { continue };
        let (s, inliers) = score(&m);
        if best.as_ref().is_none_or(|b| s > b.0) {
            best = Some((s, m, inliers));
        }
    }
    best
}

/// Reconstructs the motion between two views of `camera` from `matches` (pairs of pixel
/// positions in the first and second image); see the module documentation.
pub fn reconstruct(
    camera: &Pinhole,
    matches: &[(Vector2<f64>, Vector2<f64>)],
    config: &TwoViewConfig,
) -> Result<TwoView, TwoViewFailure> {
    let n = matches.len();
    if n < 8 {
        return Err(TwoViewFailure::TooFewMatches);
    }
    let p1: Vec<Vector2<f64>> = matches.iter().map(|m| m.0).collect();
    let p2: Vec<Vector2<f64>> = matches.iter().map(|m| m.1).collect();
    let (n1, t1) = normalize(&p1);
    let (n2, t2) = normalize(&p2);
    let (t2_inv, t2_t) = (t2.try_inverse().unwrap_or_else(Matrix3::identity), t2.transpose());
    // The same 8-point samples for both models.
    let mut rng = SplitMix64::new(config.seed);
    let samples: Vec<[usize; 8]> = (0..config.iterations)
        .map(|_| {
            let mut pool: Vec<usize> = (0..n).collect();
            std::array::from_fn(|_| pool.swap_remove(rng.below(pool.len())))
        })
        .collect();
    let inv_sigma2 = 1.0 / (config.sigma_px * config.sigma_px);
    let (h, f) = std::thread::scope(|scope| {
        let h = scope.spawn(|| {
            ransac(
                &samples,
                (&n1, &n2),
                homography,
                |m| t2_inv * m * t1,
                |m| score_homography(m, &p1, &p2, inv_sigma2),
            )
        });
        let f = ransac(
            &samples,
            (&n1, &n2),
            fundamental,
            |m| t2_t * m * t1,
            |m| score_fundamental(m, &p1, &p2, inv_sigma2),
        );
        (h.join().ok().flatten(), f)
    });
    let (s_h, s_f) = (h.as_ref().map_or(0.0, |b| b.0), f.as_ref().map_or(0.0, |b| b.0));
    let ratio = if s_h + s_f > 0.0 { s_h / (s_h + s_f) } else { 0.0 };
    let k = Matrix3::new(camera.fx, 0.0, camera.cx, 0.0, camera.fy, camera.cy, 0.0, 0.0, 1.0);
    let k_inv = k.try_inverse().ok_or(TwoViewFailure::Degenerate)?;
    let th2 = 4.0 * config.sigma_px * config.sigma_px;
    let (model, matrix, inliers) = match (h, f) {
        (Some(h), _) if ratio > 0.40 => (TwoViewModel::Homography, h.1, h.2),
        (_, Some(f)) => (TwoViewModel::Fundamental, f.1, f.2),
        (Some(h), None) => (TwoViewModel::Homography, h.1, h.2),
        (None, None) => return Err(TwoViewFailure::Degenerate),
    };
    let inlier_count = inliers.iter().filter(|&&b| b).count();
    let motions = match model {
        TwoViewModel::Homography => motions_from_homography(&(k_inv * matrix * k)),
        TwoViewModel::Fundamental => motions_from_essential(&(k.transpose() * matrix * k)),
    }
    .ok_or(TwoViewFailure::Degenerate)?;
    let checked: Vec<Checked> =
        motions.iter().map(|(r, t)| check_motion(r, t, camera, &p1, &p2, &inliers, th2)).collect();
    let order = {
        let mut o: Vec<usize> = (0..checked.len()).collect();
        o.sort_by(|&a, &b| checked[b].good.cmp(&checked[a].good).then(a.cmp(&b)));
        o
    };
    let best = &checked[order[0]];
    let min_good = ((0.9 * inlier_count as f64) as usize).max(config.min_triangulated);
    match model {
        TwoViewModel::Fundamental => {
            // ORB-SLAM2: every other motion must triangulate under 70 % as many points.
            if best.good < min_good {
                return Err(TwoViewFailure::FewTriangulated);
            }
            if checked.iter().filter(|c| c.good as f64 > 0.7 * best.good as f64).count() > 1 {
                return Err(TwoViewFailure::Ambiguous);
            }
        }
        TwoViewModel::Homography => {
            // ORB-SLAM2: the second best under 75 % of the best.
            if best.good <= config.min_triangulated || (best.good as f64) <= 0.9 * inlier_count as f64 {
                return Err(TwoViewFailure::FewTriangulated);
            }
            if checked[order[1]].good as f64 >= 0.75 * best.good as f64 {
                return Err(TwoViewFailure::Ambiguous);
            }
        }
    }
    if best.parallax_deg < config.min_parallax_deg {
        return Err(TwoViewFailure::LowParallax);
    }
    let (r, t) = motions[order[0]];
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok(TwoView {
        second_from_first: Se3::from_parts(Translation3::from(t), rotation),
        points: best.points.clone(),
        model,
        homography_ratio: ratio,
        parallax_deg: best.parallax_deg,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const CAMERA: Pinhole = Pinhole { fx: 718.856, fy: 718.856, cx: 607.1928, cy: 185.2157 };

    /// Matches of `points` (first camera's frame) seen from the identity and from `motion`,
    /// with uniform noise of ±`noise` px; points out of either image are left out.
    fn matches(
        points: &[Point3<f64>],
        motion: &Se3,
        noise: f64,
        seed: u64,
    ) -> Vec<(Vector2<f64>, Vector2<f64>)> {
        let mut rng = SplitMix64::new(seed);
        let mut jitter = || Vector2::new(rng.next_unit() - 0.5, rng.next_unit() - 0.5) * 2.0 * noise;
        let in_image = |p: &Vector2<f64>| p.x >= 0.0 && p.y >= 0.0 && p.x < 1241.0 && p.y < 376.0;
        points
            .iter()
            .filter_map(|p| {
                let a = CAMERA.project(p)?;
                let b = CAMERA.project(&(motion * p))?;
                (in_image(&a) && in_image(&b)).then(|| (a + jitter(), b + jitter()))
            })
            .collect()
    }

    /// 400 points: spread over 6–46 m of depth, or on the road plane 1.65 m below the camera.
    fn scene(seed: u64, road: bool) -> Vec<Point3<f64>> {
        let mut rng = SplitMix64::new(seed);
        (0..400)
            .map(|_| {
                let x = (rng.next_unit() - 0.5) * 30.0;
                if road {
                    Point3::new(x * 0.5, 1.65, 4.0 + rng.next_unit() * 30.0)
                } else {
                    Point3::new(x, (rng.next_unit() - 0.5) * 8.0, 6.0 + rng.next_unit() * 40.0)
                }
            })
            .collect()
    }

    /// A car-like step: 1 m forward, a little sideways, turning 2°.
    fn step() -> Se3 {
        let first_from_second = Se3::from_parts(
            Translation3::new(0.15, 0.02, 1.0),
            UnitQuaternion::from_euler_angles(0.002, 0.035, 0.001),
        );
        first_from_second.inverse()
    }

    /// The bounds the issue sets on real KITTI frames: rotation within 0.5°, translation direction
    /// within 3° (the 8-point models are not refined; the BA after initialization does that).
    fn check(view: &TwoView, truth: &Se3) {
        let rotation_error =
            (view.second_from_first.rotation.inverse() * truth.rotation).angle().to_degrees();
        let direction = truth.translation.vector.normalize();
        let angle = view.second_from_first.translation.vector.angle(&direction).to_degrees();
        assert!(rotation_error < 0.5, "rotation off by {rotation_error}°");
        assert!(angle < 3.0, "translation direction off by {angle}°");
    }

    #[test]
    fn a_general_scene_takes_the_fundamental_matrix() {
        let truth = step();
        let m = matches(&scene(1, false), &truth, 0.5, 2);
        let view = reconstruct(&CAMERA, &m, &TwoViewConfig::default()).expect("reconstructs");
        assert_eq!(view.model, TwoViewModel::Fundamental);
        assert!(view.homography_ratio < 0.40, "R_H {}", view.homography_ratio);
        check(&view, &truth);
        assert!(view.parallax_deg >= 1.0);
        // Points near the epipole (straight ahead) see too little parallax to be triangulated.
        let triangulated = view.points.iter().flatten().count();
        assert!(triangulated as f64 > 0.6 * m.len() as f64, "{triangulated} of {}", m.len());
        // Each point is in front and reprojects near its keypoints.
        for ((a, b), p) in m.iter().zip(&view.points) {
            if let Some(p) = p {
                let (u1, u2) = (CAMERA.project(p), CAMERA.project(&(view.second_from_first * p)));
                assert!(u1.is_some_and(|u| (u - a).norm() < 2.0) && u2.is_some_and(|u| (u - b).norm() < 2.0));
                assert!(p.z > 0.0);
            }
        }
    }

    /// The road alone: a homography explains the matches (R_H > 0.40), and its two-fold
    /// decomposition leaves two motions with every point in front of both cameras — ORB-SLAM2's
    /// rule (second best under 75 % of the best) refuses rather than pick one: no wrong map.
    #[test]
    fn a_planar_scene_does_not_initialize_a_wrong_map() {
        let truth = step();
        let m = matches(&scene(3, true), &truth, 0.5, 4);
        match reconstruct(&CAMERA, &m, &TwoViewConfig::default()) {
            Ok(view) => {
                assert_eq!(view.model, TwoViewModel::Homography, "R_H {}", view.homography_ratio);
                check(&view, &truth);
            }
            Err(failure) => assert_eq!(failure, TwoViewFailure::Ambiguous),
        }
    }

    #[test]
    fn a_pure_rotation_does_not_initialize() {
        let rotation =
            Se3::from_parts(Translation3::identity(), UnitQuaternion::from_euler_angles(0.01, 0.05, 0.0));
        let m = matches(&scene(5, false), &rotation, 0.5, 6);
        let result = reconstruct(&CAMERA, &m, &TwoViewConfig::default());
        assert!(result.is_err(), "initialized from a pure rotation: {result:?}");
    }

    #[test]
    fn too_few_matches_do_not_initialize() {
        let m = matches(&scene(7, false), &step(), 0.5, 8);
        assert_eq!(
            reconstruct(&CAMERA, &m[..7], &TwoViewConfig::default()),
            Err(TwoViewFailure::TooFewMatches)
        );
        assert!(
            reconstruct(&CAMERA, &m[..30], &TwoViewConfig::default()).is_err(),
            "30 matches triangulate < 50 points"
        );
    }
}
