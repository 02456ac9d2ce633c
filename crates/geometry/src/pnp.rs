//! Camera pose from 3-D–2-D correspondences: EPnP (Lepetit, Moreno-Noguer and Fua, 2009) and the
//! RANSAC around it that ORB-SLAM2's `PnPsolver` runs for relocalization.
//!
//! [`epnp`] expresses the points in four control points (their centroid and principal axes),
//! finds the control points in the camera frame from the null space of a 2n × 12 system (the
//! one-, two- and three-vector approximations, each refined by Gauss–Newton on the control
//! point distances), and keeps the solution that reprojects best. [`PnpRansac`] draws minimal
//! sets of four, counts inliers by squared reprojection error under a per-point bound
//! (ORB-SLAM2: χ²(2) 5.991 × σ² of the keypoint's level), and refines on the inliers of the
//! first set with enough of them. Four points (the minimal sets) leave EPnP a four-dimensional
//! null space that its approximations reach only roughly; from five points on it is exact on
//! exact data.

use nalgebra::{
    DMatrix, DVector, Matrix3, Point3, SymmetricEigen, Translation3, UnitQuaternion, Vector2, Vector3,
};

use crate::{Pinhole, Se3, SplitMix64};

/// One correspondence: a world point and where it was seen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Correspondence {
    /// The point, world frame, metres.
    pub point_in_world: Point3<f64>,
    /// Its keypoint, pixels.
    pub pixel: Vector2<f64>,
    /// Largest squared reprojection error (pixels²) for it to count as an inlier.
    pub max_error2: f64,
}

const PAIRS: [(usize, usize); 6] = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];

/// `camera_from_world` from at least four correspondences (None when they are degenerate).
pub fn epnp(camera: &Pinhole, points: &[Point3<f64>], pixels: &[Vector2<f64>]) -> Option<Se3> {
    let n = points.len();
    if n < 4 || pixels.len() != n {
        return None;
    }
    // Control points: the centroid and the principal axes scaled by their spread.
    let centroid = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n as f64;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p.coords - centroid;
        cov += d * d.transpose();
    }
    let eig = SymmetricEigen::new(cov);
    let mut control = [centroid; 4];
    for (i, c) in control.iter_mut().enumerate().skip(1) {
        let k = i - 1;
        let spread = (eig.eigenvalues[k].max(0.0) / n as f64).sqrt();
        *c = centroid + eig.eigenvectors.column(k) * spread;
    }
    let basis =
        Matrix3::from_columns(&[control[1] - control[0], control[2] - control[0], control[3] - control[0]]);
    let inverse = basis.try_inverse()?;
    let alphas: Vec<[f64; 4]> = points
        .iter()
        .map(|p| {
            let a = inverse * (p.coords - control[0]);
            [1.0 - a.x - a.y - a.z, a.x, a.y, a.z]
        })
        .collect();
    // M x = 0 for x = the control points in the camera frame.
    let mut mtm = DMatrix::<f64>::zeros(12, 12);
    for (a, px) in alphas.iter().zip(pixels) {
        let mut r1 = [0.0; 12];
        let mut r2 = [0.0; 12];
        for j in 0..4 {
            r1[3 * j] = a[j] * camera.fx;
            r1[3 * j + 2] = a[j] * (camera.cx - px.x);
            r2[3 * j + 1] = a[j] * camera.fy;
            r2[3 * j + 2] = a[j] * (camera.cy - px.y);
        }
        for r in [r1, r2] {
            for i in 0..12 {
                if r[i] == 0.0 {
                    continue;
                }
                for j in 0..12 {
                    mtm[(i, j)] += r[i] * r[j];
                }
            }
        }
    }
    let eig = SymmetricEigen::new(mtm);
    let mut order: Vec<usize> = (0..12).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    // v[0]: the eigenvector of the smallest eigenvalue.
    let v: Vec<[f64; 12]> =
        order.iter().take(4).map(|&c| std::array::from_fn(|i| eig.eigenvectors[(i, c)])).collect();
    let l = l_6x10(&v);
    let rho: [f64; 6] = std::array::from_fn(|j| {
        let (a, b) = PAIRS[j];
        (control[a] - control[b]).norm_squared()
    });
    let mut best: Option<(f64, Se3)> = None;
    for approx in [betas_1(&l, &rho), betas_2(&l, &rho), betas_3(&l, &rho)] {
        let Some(mut betas) = approx else { continue };
        gauss_newton(&l, &rho, &mut betas);
        let Some(pose) = pose_from_betas(&v, &betas, &alphas, points) else { continue };
        let error = reprojection_error(camera, &pose, points, pixels);
        if best.is_none_or(|(e, _)| error < e) {
            best = Some((error, pose));
        }
    }
    best.map(|(_, pose)| pose)
}

fn dot3(a: &[f64], b: &[f64]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Rows: the six control-point distances as quadratic forms in the betas
/// `[b11 b12 b22 b13 b23 b33 b14 b24 b34 b44]`.
fn l_6x10(v: &[[f64; 12]]) -> [[f64; 10]; 6] {
    std::array::from_fn(|j| {
        let (a, b) = PAIRS[j];
        let dv: [[f64; 3]; 4] =
            std::array::from_fn(|i| std::array::from_fn(|k| v[i][3 * a + k] - v[i][3 * b + k]));
        [
            dot3(&dv[0], &dv[0]),
            2.0 * dot3(&dv[0], &dv[1]),
            dot3(&dv[1], &dv[1]),
            2.0 * dot3(&dv[0], &dv[2]),
            2.0 * dot3(&dv[1], &dv[2]),
            dot3(&dv[2], &dv[2]),
            2.0 * dot3(&dv[0], &dv[3]),
            2.0 * dot3(&dv[1], &dv[3]),
            2.0 * dot3(&dv[2], &dv[3]),
            dot3(&dv[3], &dv[3]),
        ]
    })
}

fn least_squares(l: &[[f64; 10]; 6], columns: &[usize], rho: &[f64; 6]) -> Option<DVector<f64>> {
    let a = DMatrix::from_fn(6, columns.len(), |r, c| l[r][columns[c]]);
    let b = DVector::from_column_slice(rho);
    a.svd(true, true).solve(&b, 1e-12).ok()
}

fn betas_1(l: &[[f64; 10]; 6], rho: &[f64; 6]) -> Option<[f64; 4]> {
    let b = least_squares(l, &[0, 1, 3, 6], rho)?;
    let b0 = b[0].abs().sqrt();
    if b0 == 0.0 {
        return None;
    }
    let s = if b[0] < 0.0 { -1.0 } else { 1.0 };
    Some([b0, s * b[1] / b0, s * b[2] / b0, s * b[3] / b0])
}

/// β₁ and β₂ from the linearized `β₁₁, β₁₂, β₂₂` (the signs EPnP takes: β₂₂ with β₁₁'s sign, β₁
/// negated when β₁₂ is negative).
fn first_two_betas(b11: f64, b12: f64, b22: f64) -> (f64, f64) {
    let (b0, b1) = if b11 < 0.0 {
        ((-b11).sqrt(), if b22 < 0.0 { (-b22).sqrt() } else { 0.0 })
    } else {
        (b11.sqrt(), if b22 > 0.0 { b22.sqrt() } else { 0.0 })
    };
    (if b12 < 0.0 { -b0 } else { b0 }, b1)
}

fn betas_2(l: &[[f64; 10]; 6], rho: &[f64; 6]) -> Option<[f64; 4]> {
    let b = least_squares(l, &[0, 1, 2], rho)?;
    let (b0, b1) = first_two_betas(b[0], b[1], b[2]);
    Some([b0, b1, 0.0, 0.0])
}

fn betas_3(l: &[[f64; 10]; 6], rho: &[f64; 6]) -> Option<[f64; 4]> {
    let b = least_squares(l, &[0, 1, 2, 3, 4], rho)?;
    let (b0, b1) = first_two_betas(b[0], b[1], b[2]);
    if b0 == 0.0 {
        return None;
    }
    Some([b0, b1, b[3] / b0, 0.0])
}

/// Five Gauss–Newton steps on the betas so that the control points keep their distances.
fn gauss_newton(l: &[[f64; 10]; 6], rho: &[f64; 6], betas: &mut [f64; 4]) {
    for _ in 0..5 {
        let [b0, b1, b2, b3] = *betas;
        let a = DMatrix::from_fn(6, 4, |i, c| {
            let r = &l[i];
            match c {
                0 => 2.0 * r[0] * b0 + r[1] * b1 + r[3] * b2 + r[6] * b3,
                1 => r[1] * b0 + 2.0 * r[2] * b1 + r[4] * b2 + r[7] * b3,
                2 => r[3] * b0 + r[4] * b1 + 2.0 * r[5] * b2 + r[8] * b3,
                _ => r[6] * b0 + r[7] * b1 + r[8] * b2 + 2.0 * r[9] * b3,
            }
        });
        let b = DVector::from_fn(6, |i, _| {
            let r = &l[i];
            rho[i]
                - (r[0] * b0 * b0
                    + r[1] * b0 * b1
                    + r[2] * b1 * b1
                    + r[3] * b0 * b2
                    + r[4] * b1 * b2
                    + r[5] * b2 * b2
                    + r[6] * b0 * b3
                    + r[7] * b1 * b3
                    + r[8] * b2 * b3
                    + r[9] * b3 * b3)
        });
        let Some(step) = a.svd(true, true).solve(&b, 1e-12).ok() else { return };
        for (beta, s) in betas.iter_mut().zip(step.iter()) {
            *beta += s;
        }
    }
}

/// The control points in the camera frame from the betas, then the rigid motion that takes the
/// world points onto the camera points (Procrustes).
fn pose_from_betas(
    v: &[[f64; 12]],
    betas: &[f64; 4],
    alphas: &[[f64; 4]],
    points: &[Point3<f64>],
) -> Option<Se3> {
    let mut control: [Vector3<f64>; 4] =
        std::array::from_fn(|i| Vector3::from_fn(|k, _| (0..4).map(|j| betas[j] * v[j][3 * i + k]).sum()));
    let in_camera = |control: &[Vector3<f64>; 4]| -> Vec<Vector3<f64>> {
        alphas.iter().map(|a| (0..4).map(|j| control[j] * a[j]).sum()).collect()
    };
    let mut pc = in_camera(&control);
    if pc[0].z < 0.0 {
        for c in &mut control {
            *c = -*c;
        }
        pc = in_camera(&control);
    }
    let n = points.len() as f64;
    let c_cam = pc.iter().sum::<Vector3<f64>>() / n;
    let c_world = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let mut h = Matrix3::zeros();
    for (c, w) in pc.iter().zip(points) {
        h += (c - c_cam) * (w.coords - c_world).transpose();
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut r = u * vt;
    if r.determinant() < 0.0 {
        let mut d = Matrix3::identity();
        d[(2, 2)] = -1.0;
        r = u * d * vt;
    }
    if !r.iter().all(|x| x.is_finite()) {
        return None;
    }
    let rotation = UnitQuaternion::from_matrix(&r);
    let t = c_cam - rotation * c_world;
    Some(Se3::from_parts(Translation3::from(t), rotation))
}

fn reprojection_error(camera: &Pinhole, pose: &Se3, points: &[Point3<f64>], pixels: &[Vector2<f64>]) -> f64 {
    points
        .iter()
        .zip(pixels)
        .map(|(p, px)| {
            let q = pose * p;
            if q.z <= 0.0 {
                return f64::INFINITY;
            }
            let uv = Vector2::new(camera.fx * q.x / q.z + camera.cx, camera.fy * q.y / q.z + camera.cy);
            (uv - px).norm()
        })
        .sum::<f64>()
        / points.len() as f64
}

/// RANSAC parameters (ORB-SLAM2's relocalization: 0.99, 10, 300, 4, 0.5).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RansacParams {
    /// Probability of drawing at least one all-inlier set.
    pub probability: f64,
    /// Inliers a pose needs.
    pub min_inliers: usize,
    /// Most minimal sets drawn.
    pub max_iterations: usize,
    /// Expected inlier ratio.
    pub epsilon: f64,
}

impl Default for RansacParams {
    fn default() -> Self {
        Self { probability: 0.99, min_inliers: 10, max_iterations: 300, epsilon: 0.5 }
    }
}

/// What [`PnpRansac::iterate`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct PnpResult {
    /// `camera_from_world`.
    pub camera_from_world: Se3,
    /// One flag per correspondence.
    pub inliers: Vec<bool>,
}

/// EPnP in RANSAC, resumable: [`PnpRansac::iterate`] draws a few sets at a time so that several
/// candidate keyframes can be tried in turn, as ORB-SLAM2 does.
pub struct PnpRansac {
    camera: Pinhole,
    data: Vec<Correspondence>,
    min_inliers: usize,
    max_iterations: usize,
    done: usize,
    rng: SplitMix64,
    best: Option<(usize, PnpResult)>,
}

impl PnpRansac {
    /// A solver over `data`; `seed` fixes the draws.
    pub fn new(camera: Pinhole, data: Vec<Correspondence>, params: RansacParams, seed: u64) -> Self {
        let n = data.len();
        let min_inliers = params.min_inliers.max(4).max((params.epsilon * n as f64) as usize);
        let epsilon = params.epsilon.max(min_inliers as f64 / n.max(1) as f64);
        let iterations = if min_inliers >= n {
            1
        } else {
            ((1.0 - params.probability).ln() / (1.0 - epsilon.powi(3)).ln()).ceil() as usize
        };
        Self {
            camera,
            data,
            min_inliers,
            max_iterations: iterations.clamp(1, params.max_iterations.max(1)),
            done: 0,
            rng: SplitMix64::new(seed),
            best: None,
        }
    }

    /// Whether every set has been drawn.
    pub fn exhausted(&self) -> bool {
        self.done >= self.max_iterations || self.data.len() < self.min_inliers
    }

    fn inliers(&self, pose: &Se3) -> Vec<bool> {
        self.data
            .iter()
            .map(|c| {
                let q = pose * c.point_in_world;
                q.z > 0.0 && {
                    let uv = Vector2::new(
                        self.camera.fx * q.x / q.z + self.camera.cx,
                        self.camera.fy * q.y / q.z + self.camera.cy,
                    );
                    (uv - c.pixel).norm_squared() < c.max_error2
                }
            })
            .collect()
    }

    fn solve(&self, indices: impl Iterator<Item = usize>) -> Option<Se3> {
        let (points, pixels): (Vec<Point3<f64>>, Vec<Vector2<f64>>) =
            indices.map(|i| (self.data[i].point_in_world, self.data[i].pixel)).unzip();
        epnp(&self.camera, &points, &pixels)
    }

    /// Draws up to `n` more minimal sets. Returns the pose refined on all inliers of the first
    /// set that had enough of them; after the last set, the best unrefined one if it had enough.
    pub fn iterate(&mut self, n: usize) -> Option<PnpResult> {
        let count = self.data.len();
        if count < self.min_inliers || count < 4 {
            self.done = self.max_iterations;
            return None;
        }
        let mut available: Vec<usize> = (0..count).collect();
        for _ in 0..n {
            if self.done >= self.max_iterations {
                break;
            }
            self.done += 1;
            // Four distinct correspondences.
            let mut set = [0usize; 4];
            for (k, s) in set.iter_mut().enumerate() {
                let j = k + self.rng.below(count - k);
                available.swap(k, j);
                *s = available[k];
            }
            let Some(pose) = self.solve(set.into_iter()) else { continue };
            let inliers = self.inliers(&pose);
            let found = inliers.iter().filter(|&&b| b).count();
            if found < self.min_inliers {
                continue;
            }
            if self.best.as_ref().is_none_or(|(b, _)| found > *b) {
                self.best = Some((found, PnpResult { camera_from_world: pose, inliers: inliers.clone() }));
            }
            // Refine on every inlier of this set.
            if let Some(refined) = self.solve((0..count).filter(|&i| inliers[i])) {
                let refined_inliers = self.inliers(&refined);
                if refined_inliers.iter().filter(|&&b| b).count() > self.min_inliers {
                    return Some(PnpResult { camera_from_world: refined, inliers: refined_inliers });
                }
            }
        }
        if self.exhausted() { self.best.take().map(|(_, r)| r) } else { None }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> Pinhole {
        Pinhole { fx: 718.856, fy: 718.856, cx: 607.1928, cy: 185.2157 }
    }

    fn scene(n: usize) -> Vec<Point3<f64>> {
        (0..n)
            .map(|i| {
                let f = i as f64;
                Point3::new(
                    (f * 0.37).sin() * 8.0,
                    (f * 0.71).cos() * 2.0,
                    6.0 + (f * 0.13).sin().abs() * 20.0,
                )
            })
            .collect()
    }

    fn truth() -> Se3 {
        Se3::from_parts(
            Translation3::new(0.4, -0.2, 1.5),
            UnitQuaternion::from_euler_angles(0.05, -0.3, 0.02),
        )
    }

    fn project(pose: &Se3, p: &Point3<f64>) -> Vector2<f64> {
        let c = camera();
        let q = pose * p;
        Vector2::new(c.fx * q.x / q.z + c.cx, c.fy * q.y / q.z + c.cy)
    }

    #[test]
    fn epnp_recovers_an_exact_pose() {
        let points = scene(30);
        let pixels: Vec<Vector2<f64>> = points.iter().map(|p| project(&truth(), p)).collect();
        // Four points leave a four-dimensional null space, which the three approximations reach
        // only roughly (EPnP's known weak case; RANSAC refines on all inliers): five and more are
        // exact.
        for n in [5, 6, 12, 30] {
            let pose = epnp(&camera(), &points[..n], &pixels[..n]).unwrap();
            let error = (pose.inverse() * truth()).translation.vector.norm();
            assert!(error < 1e-9, "{n} points: {error} m");
        }
        assert!(epnp(&camera(), &points[..3], &pixels[..3]).is_none());
    }

    #[test]
    fn ransac_rejects_outliers() {
        let points = scene(200);
        let mut data: Vec<Correspondence> = points
            .iter()
            .enumerate()
            .map(|(i, p)| {
                // Half a pixel of noise, 40 % wild outliers.
                let noise = Vector2::new((i as f64 * 1.7).sin() * 0.5, (i as f64 * 2.3).cos() * 0.5);
                let pixel = project(&truth(), p) + noise;
                Correspondence { point_in_world: *p, pixel, max_error2: 5.991 }
            })
            .collect();
        for (i, c) in data.iter_mut().enumerate().filter(|(i, _)| i % 5 < 2) {
            c.pixel = Vector2::new((i * 37 % 1241) as f64, (i * 91 % 376) as f64);
        }
        let mut ransac = PnpRansac::new(camera(), data.clone(), RansacParams::default(), 7);
        let mut result = None;
        while result.is_none() && !ransac.exhausted() {
            result = ransac.iterate(5);
        }
        let result = result.unwrap();
        let error = (result.camera_from_world.inverse() * truth()).translation.vector.norm();
        assert!(error < 0.05, "{error} m");
        let inliers = result.inliers.iter().filter(|&&b| b).count();
        assert!((115..=120).contains(&inliers), "{inliers} inliers");
        assert!(result.inliers.iter().enumerate().all(|(i, &b)| !b || i % 5 >= 2), "an outlier was kept");
        // Too few correspondences: no pose.
        let mut few = PnpRansac::new(camera(), data[..8].to_vec(), RansacParams::default(), 7);
        assert!(few.iterate(300).is_none() && few.exhausted());
    }
}
