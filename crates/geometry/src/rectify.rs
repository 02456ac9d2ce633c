//! Lens distortion and stereo rectification: an unrectified calibrated pair (such as EuRoC's
//! radial-tangential cameras) becomes a rectified [`StereoRig`] with per-pixel lookup maps, so that
//! everything downstream sees ideal pinhole images with horizontal epipolar lines.
//!
//! Rectification follows Bouguet's construction (as OpenCV's `stereoRectify`): each camera turns
//! by half the relative rotation so the two become parallel, then both turn together so the
//! baseline lies along the new x axis. The rectified focal length is the smaller of the two
//! original `fy`, and the principal point is where the original principal points land, averaged.

use nalgebra::{Matrix3, Point3, Rotation3, UnitQuaternion, Vector2, Vector3};

use crate::{Pinhole, Se3, StereoRig};

/// Radial-tangential (Brown–Conrady, OpenCV's first four coefficients) distortion.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RadTan {
    /// Radial `k1`.
    pub k1: f64,
    /// Radial `k2`.
    pub k2: f64,
    /// Tangential `p1`.
    pub p1: f64,
    /// Tangential `p2`.
    pub p2: f64,
}

impl RadTan {
    /// Distorts normalized image coordinates `(x/z, y/z)`.
    pub fn distort(&self, p: Vector2<f64>) -> Vector2<f64> {
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
        Vector2::new(
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// Undoes [`RadTan::distort`] by fixed-point iteration (20 rounds, as OpenCV's
    /// `undistortPoints` does by default at most).
    pub fn undistort(&self, distorted: Vector2<f64>) -> Vector2<f64> {
        let mut p = distorted;
        for _ in 0..20 {
            let error = self.distort(p) - distorted;
            if error.norm() < 1e-12 {
                break;
            }
            p -= error;
        }
        p
    }
}

/// A camera as calibrated: pinhole intrinsics and distortion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibratedCamera {
    /// Intrinsics of the raw image.
    pub pinhole: Pinhole,
    /// Its lens distortion.
    pub distortion: RadTan,
}

/// Where each rectified pixel of one camera samples its raw image: `(x, y)` raw pixel
/// coordinates, row-major over the rectified image.
#[derive(Clone, Debug, PartialEq)]
pub struct RemapTable {
    /// Width and height, pixels (the same for raw and rectified images).
    pub size: (usize, usize),
    /// One raw position per rectified pixel.
    pub source: Vec<[f32; 2]>,
}

impl RemapTable {
    /// Resamples `raw` (row-major gray, `size`) into `out` with bilinear interpolation; pixels
    /// whose source falls outside the raw image are black.
    pub fn remap(&self, raw: &[u8], out: &mut Vec<u8>) {
        let (w, h) = self.size;
        out.clear();
        out.resize(w * h, 0);
        if raw.len() < w * h {
            return;
        }
        for (o, &[x, y]) in out.iter_mut().zip(&self.source) {
            if !(x >= 0.0 && y >= 0.0 && x <= (w - 1) as f32 && y <= (h - 1) as f32) {
                continue;
            }
            let (x0, y0) = (x.floor() as usize, y.floor() as usize);
            let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
            let (fx, fy) = (x - x0 as f32, y - y0 as f32);
            let at = |xx: usize, yy: usize| f32::from(raw[yy * w + xx]);
            let top = at(x0, y0) + fx * (at(x1, y0) - at(x0, y0));
            let bottom = at(x0, y1) + fx * (at(x1, y1) - at(x0, y1));
            *o = (top + fy * (bottom - top)).round().clamp(0.0, 255.0) as u8;
        }
    }
}

/// A rectified stereo pair: the ideal rig it becomes and the maps that make its images.
#[derive(Clone, Debug, PartialEq)]
pub struct StereoRectification {
    /// The rectified rig (both cameras share its pinhole; the right one sits `baseline_m` along x).
    pub rig: StereoRig,
    /// `rectified_left_from_left`: the rotation of the left camera into its rectified frame.
    pub rectified_from_left: Rotation3<f64>,
    /// The same for the right camera.
    pub rectified_from_right: Rotation3<f64>,
    /// Sampling map of the left image.
    pub left: RemapTable,
    /// Sampling map of the right image.
    pub right: RemapTable,
}

impl StereoRectification {
    /// Rectifies `left` and `right`, with `right_from_left` the pose of the left camera in the
    /// right one's frame, for images of `size` (width, height) pixels.
    pub fn new(
        left: &CalibratedCamera,
        right: &CalibratedCamera,
        right_from_left: &Se3,
        size: (usize, usize),
    ) -> Self {
        // Half rotations: afterwards the two cameras are parallel.
        let omega = right_from_left.rotation.scaled_axis();
        let half_left = UnitQuaternion::from_scaled_axis(omega * 0.5);
        let half_right = UnitQuaternion::from_scaled_axis(omega * -0.5);
        // In the half-turned frames, x_right = x_left + t_half.
        let t_half = half_right * right_from_left.translation.vector;
        // The new x axis points from the left camera to the right one (the right centre is at
        // −t_half in left coordinates), y is kept as close to the old one as possible.
        let e1 = -t_half / t_half.norm().max(1e-12);
        let e2 = Vector3::new(t_half.y, -t_half.x, 0.0) / t_half.xy().norm().max(1e-12);
        let e3 = e1.cross(&e2);
        let align = Rotation3::from_matrix_unchecked(Matrix3::from_rows(&[
            e1.transpose(),
            e2.transpose(),
            e3.transpose(),
        ]));
        let rectified_from_left = align * half_left.to_rotation_matrix();
        let rectified_from_right = align * half_right.to_rotation_matrix();
        let f = left.pinhole.fy.min(right.pinhole.fy);
        // The principal point: where the raw principal points land in the rectified images.
        let landed = |camera: &CalibratedCamera, rotation: &Rotation3<f64>| {
            let ray = camera.distortion.undistort(Vector2::zeros());
            let p = rotation * Vector3::new(ray.x, ray.y, 1.0);
            Vector2::new(p.x / p.z, p.y / p.z)
        };
        let (a, b) = (landed(left, &rectified_from_left), landed(right, &rectified_from_right));
        let (cx, cy) = (
            0.5 * (left.pinhole.cx + right.pinhole.cx) - f * 0.5 * (a.x + b.x),
            0.5 * (left.pinhole.cy + right.pinhole.cy) - f * 0.5 * (a.y + b.y),
        );
        let rectified = Pinhole { fx: f, fy: f, cx, cy };
        let table = |camera: &CalibratedCamera, rectified_from_raw: &Rotation3<f64>| {
            let raw_from_rectified = rectified_from_raw.inverse();
            let mut source = Vec::with_capacity(size.0 * size.1);
            for v in 0..size.1 {
                for u in 0..size.0 {
                    let ray = raw_from_rectified * rectified.unproject(u as f64, v as f64, 1.0).coords;
                    let projected = if ray.z > 0.0 {
                        let d = camera.distortion.distort(Vector2::new(ray.x / ray.z, ray.y / ray.z));
                        let p = &camera.pinhole;
                        [(p.fx * d.x + p.cx) as f32, (p.fy * d.y + p.cy) as f32]
                    } else {
                        [-1.0, -1.0]
                    };
                    source.push(projected);
                }
            }
            RemapTable { size, source }
        };
        Self {
            rig: StereoRig { camera: rectified, baseline_m: t_half.norm() },
            left: table(left, &rectified_from_left),
            right: table(right, &rectified_from_right),
            rectified_from_left,
            rectified_from_right,
        }
    }

    /// Where a raw left pixel lands in the rectified left image.
    pub fn rectify_left_pixel(&self, camera: &CalibratedCamera, pixel: Vector2<f64>) -> Option<Vector2<f64>> {
        let p = &camera.pinhole;
        let normalized =
            camera.distortion.undistort(Vector2::new((pixel.x - p.cx) / p.fx, (pixel.y - p.cy) / p.fy));
        let ray = self.rectified_from_left * Point3::new(normalized.x, normalized.y, 1.0);
        self.rig.camera.project(&ray)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Translation3;

    fn euroc_like() -> (CalibratedCamera, CalibratedCamera, Se3) {
        let left = CalibratedCamera {
            pinhole: Pinhole { fx: 458.654, fy: 457.296, cx: 367.215, cy: 248.375 },
            distortion: RadTan { k1: -0.28340811, k2: 0.07395907, p1: 0.00019359, p2: 1.76187114e-05 },
        };
        let right = CalibratedCamera {
            pinhole: Pinhole { fx: 457.587, fy: 456.134, cx: 379.999, cy: 255.238 },
            distortion: RadTan { k1: -0.28368365, k2: 0.07451284, p1: -0.00010473, p2: -3.55590700e-05 },
        };
        let right_from_left = Se3::from_parts(
            Translation3::new(-0.110074, 0.000399, -0.000853),
            UnitQuaternion::from_euler_angles(0.0025, -0.0018, 0.0140),
        );
        (left, right, right_from_left)
    }

    #[test]
    fn undistort_inverts_distort() {
        let (left, ..) = euroc_like();
        for p in [Vector2::new(0.3, -0.2), Vector2::new(-0.5, 0.4), Vector2::new(0.0, 0.0)] {
            let back = left.distortion.undistort(left.distortion.distort(p));
            assert!((back - p).norm() < 1e-9, "{p} -> {back}");
        }
    }

    #[test]
    fn a_point_lands_on_the_same_row_in_both_rectified_images_at_the_right_disparity() {
        let (left, right, right_from_left) = euroc_like();
        let r = StereoRectification::new(&left, &right, &right_from_left, (752, 480));
        assert!((r.rig.baseline_m - 0.11008).abs() < 1e-3);
        for point in [Point3::new(0.5, -0.3, 3.0), Point3::new(-1.0, 0.6, 5.0), Point3::new(0.1, 0.2, 1.5)] {
            // Raw pixels of the point in each camera, through each lens.
            let raw = |camera: &CalibratedCamera, p: Point3<f64>| {
                let d = camera.distortion.distort(Vector2::new(p.x / p.z, p.y / p.z));
                Vector2::new(
                    camera.pinhole.fx * d.x + camera.pinhole.cx,
                    camera.pinhole.fy * d.y + camera.pinhole.cy,
                )
            };
            let raw_left = raw(&left, point);
            let raw_right = raw(&right, right_from_left * point);
            let l = r.rectify_left_pixel(&left, raw_left).unwrap();
            // The right image: undistort, rotate into the rectified right frame, project.
            let p = &right.pinhole;
            let n = right
                .distortion
                .undistort(Vector2::new((raw_right.x - p.cx) / p.fx, (raw_right.y - p.cy) / p.fy));
            let ray = r.rectified_from_right * Point3::new(n.x, n.y, 1.0);
            let rr = r.rig.camera.project(&ray).unwrap();
            assert!((l.y - rr.y).abs() < 1e-6, "rows {} vs {}", l.y, rr.y);
            // Depth in the rectified left frame from the disparity equals the true depth.
            let depth = (r.rectified_from_left * point).z;
            let from_disparity = r.rig.bf() / (l.x - rr.x);
            assert!((from_disparity - depth).abs() < 1e-6 * depth, "{from_disparity} vs {depth}");
        }
    }

    #[test]
    fn remap_samples_where_the_table_says() {
        let (w, h) = (8, 6);
        let raw: Vec<u8> = (0..w * h).map(|i| (i * 5) as u8).collect();
        // A table that shifts by half a pixel to the right.
        let source = (0..h).flat_map(|y| (0..w).map(move |x| [x as f32 + 0.5, y as f32])).collect();
        let table = RemapTable { size: (w, h), source };
        let mut out = Vec::new();
        table.remap(&raw, &mut out);
        assert_eq!(
            out[2 * w + 3],
            ((f32::from(raw[2 * w + 3]) + f32::from(raw[2 * w + 4])) / 2.0).round() as u8
        );
        assert_eq!(out[w - 1], 0, "beyond the right edge");
    }
}
