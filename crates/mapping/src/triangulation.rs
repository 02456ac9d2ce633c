//! New points of a monocular keyframe, triangulated with its neighbours' keypoints as ORB-SLAM2's
//! `CreateNewMapPoints` does: matches under the same vocabulary node that hold the epipolar
//! constraint, then DLT triangulation where the rays have parallax.

use geometry::nalgebra::{Matrix3, Matrix4, Point3, Vector3};
use geometry::{Pinhole, Se3};
use map::{Feature, KeyFrame, KeyFrameId, Map, MapEdit, MapPointId, hamming};

use crate::{LocalMapper, MapperCamera, TH_LOW};

impl LocalMapper {
    /// ORB-SLAM2's `CreateNewMapPoints` for a monocular keyframe: with each neighbour whose
    /// baseline is at least 1 % of its median scene depth, the keypoints of both without a point
    /// are matched through the direct index ([`epipolar_matches`]) and triangulated where the
    /// rays differ by more than 1.15° (cosine < 0.9998); a point must lie in front of both
    /// cameras, reproject within χ² 5.991 at its level, and be seen at levels that fit the
    /// ratio of its distances (within 1.5 × the scale factor). Returns the new points.
    pub(crate) fn triangulate_points(
        &self,
        edit: &mut impl MapEdit,
        keyframe: KeyFrameId,
        neighbours: &[KeyFrameId],
    ) -> Vec<MapPointId> {
        let mut created = Vec::new();
        let scales = &self.camera.scales;
        let ratio_factor = 1.5 * f64::from(scales.get(1).copied().unwrap_or(1.2));
        for (n, &other) in neighbours.iter().enumerate() {
            if n > 0 {
                edit.pause();
            }
            let map = edit.map();
            let (Some(kf1), Some(kf2)) = (map.keyframe(keyframe), map.keyframe(other)) else { continue };
            let (pose1, pose2) = (kf1.camera_from_world, kf2.camera_from_world);
            let (centre1, centre2) = (pose1.inverse().translation.vector, pose2.inverse().translation.vector);
            let Some(median) = median_depth(map, other) else { continue };
            if (centre2 - centre1).norm() / median < 0.01 {
                continue;
            }
            let matches = epipolar_matches(&self.camera, kf1, kf2);
            let mut points = Vec::new();
            for (i, j) in matches {
                let (f1, f2) = (&kf1.features[i], &kf2.features[j]);
                let Some(x) = triangulate(&self.camera.camera, &pose1, f1, &pose2, f2) else { continue };
                let (s1, s2) = (f64::from(scales[f1.octave as usize]), f64::from(scales[f2.octave as usize]));
                let reprojects = |pose: &Se3, f: &Feature, s: f64| {
                    let p = pose * x;
                    p.z > 0.0
                        && self.camera.camera.project(&p).is_some_and(|uv| {
                            let (ex, ey) = (uv.x - f64::from(f.x), uv.y - f64::from(f.y));
                            ex * ex + ey * ey <= bundle_adjust::pose::CHI2_MONO * s * s
                        })
                };
                if !reprojects(&pose1, f1, s1) || !reprojects(&pose2, f2, s2) {
                    continue;
                }
                let (d1, d2) = ((x.coords - centre1).norm(), (x.coords - centre2).norm());
                if d1 == 0.0 || d2 == 0.0 {
                    continue;
                }
                let (ratio_dist, ratio_octave) = (d2 / d1, s1 / s2);
                if ratio_dist * ratio_factor < ratio_octave || ratio_dist > ratio_octave * ratio_factor {
                    continue;
                }
                points.push((i, j, x, kf1.descriptors[i]));
            }
            for (i, j, x, descriptor) in points {
                let Ok(point) = map.add_point(x, descriptor, keyframe) else { continue };
                let _ = map.add_observation(point, keyframe, i);
                let _ = map.add_observation(point, other, j);
                created.push(point);
            }
        }
        created
    }
}

/// The median depth of the points keyframe `k` observes, in its camera (ORB-SLAM2's
/// `ComputeSceneMedianDepth(2)`); `None` without points.
pub(crate) fn median_depth(map: &Map, k: KeyFrameId) -> Option<f64> {
    let kf = map.keyframe(k)?;
    let mut depths: Vec<f64> = kf
        .points()
        .filter_map(|(_, p)| map.point(p).map(|mp| (kf.camera_from_world * mp.position).z))
        .collect();
    depths.sort_by(f64::total_cmp);
    depths.get(depths.len().checked_sub(1)? / 2).copied()
}

/// ORB-SLAM2's `SearchForTriangulation`: pairs `(keypoint of kf1, keypoint of kf2)`, neither with
/// a point, under the same vocabulary node, the closest descriptor within `TH_LOW` whose keypoint
/// lies within χ²(1 dof, 95 %) = 3.84 of the epipolar line at its level and not near the
/// epipole; each keypoint of `kf2` is taken once. Needs the keyframes' direct indices (a
/// vocabulary).
pub(crate) fn epipolar_matches(camera: &MapperCamera, kf1: &KeyFrame, kf2: &KeyFrame) -> Vec<(usize, usize)> {
    let k = Matrix3::new(
        camera.camera.fx,
        0.0,
        camera.camera.cx,
        0.0,
        camera.camera.fy,
        camera.camera.cy,
        0.0,
        0.0,
        1.0,
    );
    let Some(k_inv) = k.try_inverse() else { return Vec::new() };
    // x1ᵀ F12 x2 = 0 for a point seen at x1 in kf1 and x2 in kf2.
    let one_from_two = kf1.camera_from_world * kf2.camera_from_world.inverse();
    let r12 = one_from_two.rotation.to_rotation_matrix().into_inner();
    let t12 = one_from_two.translation.vector;
    let fundamental = k_inv.transpose() * t12.cross_matrix() * r12 * k_inv;
    // kf1's centre seen from kf2.
    let epipole = camera
        .camera
        .project(&(kf2.camera_from_world * Point3::from(kf1.camera_from_world.inverse().translation.vector)));
    let scales = &camera.scales;
    let mut taken = vec![false; kf2.features.len()];
    let mut matches = Vec::new();
    for (in1, in2) in kf1.feature_vector().common(kf2.feature_vector()) {
        for &i in in1 {
            let i = i as usize;
            if kf1.point(i).is_some() {
                continue;
            }
            let f1 = &kf1.features[i];
            let (x1, y1) = (f64::from(f1.x), f64::from(f1.y));
            let a = x1 * fundamental[(0, 0)] + y1 * fundamental[(1, 0)] + fundamental[(2, 0)];
            let b = x1 * fundamental[(0, 1)] + y1 * fundamental[(1, 1)] + fundamental[(2, 1)];
            let c = x1 * fundamental[(0, 2)] + y1 * fundamental[(1, 2)] + fundamental[(2, 2)];
            let den = a * a + b * b;
            if den == 0.0 {
                continue;
            }
            let mut best: Option<(u32, usize)> = None;
            for &j in in2 {
                let j = j as usize;
                if taken[j] || kf2.point(j).is_some() {
                    continue;
                }
                let d = hamming(&kf1.descriptors[i], &kf2.descriptors[j]);
                if d > TH_LOW || best.is_some_and(|(bd, _)| d > bd) {
                    continue;
                }
                let f2 = &kf2.features[j];
                let s2 = f64::from(scales.get(f2.octave as usize).copied().unwrap_or(1.0));
                let (x2, y2) = (f64::from(f2.x), f64::from(f2.y));
                if let Some(e) = epipole
                    && (e.x - x2).powi(2) + (e.y - y2).powi(2) < 100.0 * s2
                {
                    continue;
                }
                let num = a * x2 + b * y2 + c;
                if num * num / den < 3.84 * s2 * s2 {
                    best = Some((d, j));
                }
            }
            if let Some((_, j)) = best {
                taken[j] = true;
                matches.push((i, j));
            }
        }
    }
    matches
}

/// Linear (DLT) triangulation of keypoints `f1` and `f2` seen from `pose1` and `pose2`
/// (`camera_from_world`), when their rays have parallax (cosine in (0, 0.9998)); world frame.
pub(crate) fn triangulate(
    camera: &Pinhole,
    pose1: &Se3,
    f1: &Feature,
    pose2: &Se3,
    f2: &Feature,
) -> Option<Point3<f64>> {
    let ray = |f: &Feature| {
        Vector3::new((f64::from(f.x) - camera.cx) / camera.fx, (f64::from(f.y) - camera.cy) / camera.fy, 1.0)
    };
    let (n1, n2) = (ray(f1), ray(f2));
    let (w1, w2) = (pose1.rotation.inverse() * n1, pose2.rotation.inverse() * n2);
    let cos = w1.dot(&w2) / (w1.norm() * w2.norm());
    if cos <= 0.0 || cos >= 0.9998 {
        return None;
    }
    let rows = |pose: &Se3| pose.to_homogeneous().fixed_view::<3, 4>(0, 0).into_owned();
    let (p1, p2) = (rows(pose1), rows(pose2));
    let mut a = Matrix4::zeros();
    a.set_row(0, &(p1.row(2) * n1.x - p1.row(0)));
    a.set_row(1, &(p1.row(2) * n1.y - p1.row(1)));
    a.set_row(2, &(p2.row(2) * n2.x - p2.row(0)));
    a.set_row(3, &(p2.row(2) * n2.y - p2.row(1)));
    let svd = a.svd(false, true);
    let v_t = svd.v_t?;
    let (k, _) = svd.singular_values.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
    let x = v_t.row(k);
    (x[3] != 0.0).then(|| Point3::new(x[0] / x[3], x[1] / x[3], x[2] / x[3]))
}

#[cfg(test)]
mod tests {
    use geometry::nalgebra::{Translation3, UnitQuaternion};

    use super::*;

    fn camera() -> Pinhole {
        Pinhole { fx: 718.856, fy: 718.856, cx: 607.1928, cy: 185.2157 }
    }

    fn seen(pose: &Se3, point: &Point3<f64>) -> Feature {
        let c = camera();
        let q = pose * point;
        let (x, y) = (c.fx * q.x / q.z + c.cx, c.fy * q.y / q.z + c.cy);
        Feature { x: x as f32, y: y as f32, octave: 0, angle_deg: 0.0, stereo: None }
    }

    #[test]
    fn two_rays_with_parallax_meet_at_the_point() {
        let pose1 = Se3::identity();
        // 1 m to the right and turned slightly towards the point (`camera_from_world`).
        let pose2 = Se3::from_parts(
            Translation3::new(-1.0, 0.0, 0.0),
            UnitQuaternion::from_euler_angles(0.0, -0.05, 0.0),
        );
        let point = Point3::new(0.7, -0.4, 12.0);
        let found = triangulate(&camera(), &pose1, &seen(&pose1, &point), &pose2, &seen(&pose2, &point))
            .expect("parallax of about 5°");
        // Keypoints are rounded to f32 pixels: millimetres at 12 m.
        assert!((found - point).norm() < 5e-3, "{found} vs {point}");
    }

    #[test]
    fn rays_without_parallax_give_no_point() {
        let pose1 = Se3::identity();
        let pose2 = Se3::translation(-0.001, 0.0, 0.0);
        let point = Point3::new(0.7, -0.4, 30.0);
        assert_eq!(
            triangulate(&camera(), &pose1, &seen(&pose1, &point), &pose2, &seen(&pose2, &point)),
            None
        );
    }
}
