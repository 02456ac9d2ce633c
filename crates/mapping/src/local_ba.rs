//! ORB-SLAM2's `LocalBundleAdjustment`: the new keyframe's covisible window optimized with the
//! keyframes that see its points held fixed, outlier observations dropped.

use std::sync::atomic::Ordering;

use bundle_adjust::ba::{BaObservation, Problem, solve_rejecting_outliers};
use map::{KeyFrameId, Map, Window};

use crate::LocalMapper;

impl LocalMapper {
    /// ORB-SLAM2's `LocalBundleAdjustment` on a map it may write at once. Returns free
    /// keyframes, points and dropped observations.
    pub(crate) fn local_ba(&self, map: &mut Map, keyframe: KeyFrameId) -> (usize, usize, usize) {
        let Some(mut window) = Window::local(map, keyframe, &self.camera.scales) else { return (0, 0, 0) };
        let inliers = self.optimize(&mut window);
        Self::apply(map, &window, &inliers)
    }

    /// Local BA's schedule on a window (needs no map); returns which observations are inliers.
    pub(crate) fn optimize(&self, window: &mut Window) -> Vec<bool> {
        let observations = window.observations.iter();
        let mut problem = Problem::new(
            window.poses.clone(),
            window.fixed.clone(),
            window.positions.clone(),
            observations
                .map(|o| BaObservation::new(o.pose, o.point, o.uv, o.u_right, o.information))
                .collect(),
        );
        let abort = || self.aborts.iter().any(|f| f.load(Ordering::Relaxed));
        let (camera, bf) = (&self.camera.camera, self.camera.bf);
        let inliers = solve_rejecting_outliers(
            &mut problem,
            camera,
            bf,
            self.config.ba_iterations,
            self.config.ba_threads,
            &abort,
        );
        window.poses = problem.poses;
        window.positions = problem.points;
        inliers
    }

    /// Writes a window back; returns its free keyframes, points and dropped observations.
    pub(crate) fn apply(map: &mut Map, window: &Window, inliers: &[bool]) -> (usize, usize, usize) {
        let applied = window.apply(map, inliers);
        (applied.keyframes, window.points.len(), applied.outliers)
    }
}
