//! Camera models: the pinhole and the rectified stereo rig.

use nalgebra::{Matrix2x3, Point3, Vector2};

/// A pinhole camera: `u = fx·x/z + cx`, `v = fy·y/z + cy`, pixels, with the camera looking along
/// +z, x right and y down.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pinhole {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
}

impl Pinhole {
    /// The pixel of `point_in_camera`, or `None` behind the camera (`z ≤ 0`).
    #[inline]
    pub fn project(&self, point_in_camera: &Point3<f64>) -> Option<Vector2<f64>> {
        let p = point_in_camera;
        (p.z > 0.0).then(|| Vector2::new(self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// The point at depth `z` (metres along the optical axis) seen at pixel `(u, v)`.
    #[inline]
    pub fn unproject(&self, u: f64, v: f64, z: f64) -> Point3<f64> {
        Point3::new((u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z)
    }

    /// `∂(u, v) / ∂point_in_camera` at a point in front of the camera.
    #[inline]
    pub fn projection_jacobian(&self, p: &Point3<f64>) -> Matrix2x3<f64> {
        let inv_z = 1.0 / p.z;
        let inv_z2 = inv_z * inv_z;
        Matrix2x3::new(
            self.fx * inv_z,
            0.0,
            -self.fx * p.x * inv_z2,
            0.0,
            self.fy * inv_z,
            -self.fy * p.y * inv_z2,
        )
    }
}

/// A rectified stereo pair: two identical pinholes, the right one `baseline_m` metres along the
/// left camera's +x axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoRig {
    /// The (left) camera.
    pub camera: Pinhole,
    /// Distance between the optical centres, metres.
    pub baseline_m: f64,
}

impl StereoRig {
    /// Baseline times focal length (ORB-SLAM2's `bf`), pixel·metres.
    #[inline]
    pub fn bf(&self) -> f64 {
        self.baseline_m * self.camera.fx
    }

    /// Depth (metres) of a disparity `u_left − u_right` (pixels); `None` for disparities ≤ 0.
    pub fn depth_from_disparity(&self, disparity_px: f64) -> Option<f64> {
        (disparity_px > 0.0).then(|| self.bf() / disparity_px)
    }

    /// The right image's column of a left-camera point (`u_r = u_l − bf / z`).
    #[inline]
    pub fn project_right_u(&self, point_in_left: &Point3<f64>) -> Option<f64> {
        self.camera.project(point_in_left).map(|uv| uv.x - self.bf() / point_in_left.z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const KITTI: Pinhole = Pinhole { fx: 718.856, fy: 718.856, cx: 607.1928, cy: 185.2157 };

    #[test]
    fn project_unproject_round_trip_and_jacobian() {
        let p = Point3::new(1.5, -0.4, 12.0);
        let uv = KITTI.project(&p).unwrap();
        let back = KITTI.unproject(uv.x, uv.y, p.z);
        assert!((back - p).norm() < 1e-12);
        assert!(KITTI.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
        let j = KITTI.projection_jacobian(&p);
        let h = 1e-6;
        for axis in 0..3 {
            let mut q = p;
            q[axis] += h;
            let numeric = (KITTI.project(&q).unwrap() - uv) / h;
            assert!((numeric - j.column(axis)).norm() < 1e-4, "axis {axis}");
        }
    }

    #[test]
    fn stereo_disparity_and_depth() {
        let rig = StereoRig { camera: KITTI, baseline_m: 0.537_165_7 };
        assert!((rig.bf() - 386.1448).abs() < 1e-3);
        let p = Point3::new(2.0, 0.5, 20.0);
        let ul = KITTI.project(&p).unwrap().x;
        let ur = rig.project_right_u(&p).unwrap();
        assert!((rig.depth_from_disparity(ul - ur).unwrap() - 20.0).abs() < 1e-9);
        assert!(rig.depth_from_disparity(0.0).is_none());
    }
}
