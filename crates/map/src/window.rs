//! Copies of part of the map for a bundle adjustment, and writing their result back.
//!
//! A [`Window`] holds the poses, points and keypoint measurements of a local BA (a keyframe's
//! covisible window) or of the global BA after a loop (the whole map), as plain data: whoever
//! optimizes it (`mapping`, `loop_closing::global`, through `bundle_adjust`) needs neither the
//! map nor its lock meanwhile, and [`Window::apply`] writes the optimized poses and positions
//! back, skipping what was erased in between.

use geometry::Se3;
use geometry::nalgebra::{Point3, Vector2};

use crate::{IdMap, IdSet, KeyFrameId, Map, MapPointId};

/// One keypoint measurement of a window point from a window pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WindowObservation {
    /// Index into [`Window::poses`].
    pub pose: usize,
    /// Index into [`Window::positions`].
    pub point: usize,
    /// Left-image pixel `(u, v)`.
    pub uv: Vector2<f64>,
    /// Right-image column of a stereo (or RGB-D virtual stereo) keypoint, pixels.
    pub u_right: Option<f64>,
    /// Inverse variance of the keypoint's level, 1/px² (ORB-SLAM2's `1 / scale²`).
    pub information: f64,
}

/// Poses, points and measurements copied out of the map.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Window {
    /// The keyframe of each pose.
    pub keyframes: Vec<KeyFrameId>,
    /// `camera_from_world` of each keyframe; an optimizer overwrites them.
    pub poses: Vec<Se3>,
    /// Per pose: held still (the neighbours that anchor a local window, the map's first keyframe).
    pub fixed: Vec<bool>,
    /// The map point of each position.
    pub points: Vec<MapPointId>,
    /// Point positions, world frame, metres; an optimizer overwrites them.
    pub positions: Vec<Point3<f64>>,
    /// Every observation of the window's points by the window's keyframes.
    pub observations: Vec<WindowObservation>,
}

/// What writing a window back changed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Applied {
    /// Free keyframes moved.
    pub keyframes: usize,
    /// Points moved.
    pub points: usize,
    /// Outlier observations erased.
    pub outliers: usize,
}

impl Window {
    /// ORB-SLAM2's local BA window of `keyframe`: it and all its covisible keyframes move, the
    /// other keyframes that see their points hold still, and so does the map's first keyframe,
    /// which anchors the world. `scales` are the pyramid's level scales. `None` when nothing
    /// would move.
    pub fn local(map: &Map, keyframe: KeyFrameId, scales: &[f32]) -> Option<Self> {
        let mut local: Vec<KeyFrameId> = vec![keyframe];
        local.extend(map.covisible(keyframe, usize::MAX));
        let free: IdSet = local.iter().copied().collect();
        let mut point_ids: Vec<MapPointId> = Vec::new();
        let mut seen = IdSet::default();
        for &k in &local {
            if let Some(kf) = map.keyframe(k) {
                for (_, p) in kf.points() {
                    if map.point(p).is_some() && seen.insert(p) {
                        point_ids.push(p);
                    }
                }
            }
        }
        Self::build(map, &point_ids, |k| free.contains(&k), scales)
    }

    /// The global BA window: every point of the map and every keyframe that sees one, all free
    /// but the map's first keyframe. `None` when nothing would move.
    pub fn global(map: &Map, scales: &[f32]) -> Option<Self> {
        let point_ids: Vec<MapPointId> = map.point_ids().collect();
        Self::build(map, &point_ids, |_| true, scales)
    }

    /// The window of `point_ids` with every keyframe that observes them; a keyframe moves when
    /// `free` says so and it is not the map's first.
    fn build(
        map: &Map,
        point_ids: &[MapPointId],
        free: impl Fn(KeyFrameId) -> bool,
        scales: &[f32],
    ) -> Option<Self> {
        let mut window = Self::default();
        let mut pose_index: IdMap<usize> = IdMap::default();
        for &p in point_ids {
            let Some(mp) = map.point(p) else { continue };
            let point = window.positions.len();
            window.positions.push(mp.position);
            window.points.push(p);
            for (&k, &i) in mp.observations() {
                let Some(kf) = map.keyframe(k) else { continue };
                let pose = *pose_index.entry(k).or_insert_with(|| {
                    window.poses.push(kf.camera_from_world);
                    window.fixed.push(!free(k) || map.is_anchor(k));
                    window.keyframes.push(k);
                    window.poses.len() - 1
                });
                let f = &kf.features[i];
                let scale = f64::from(scales.get(f.octave as usize).copied().unwrap_or(1.0));
                window.observations.push(WindowObservation {
                    pose,
                    point,
                    uv: Vector2::new(f64::from(f.x), f64::from(f.y)),
                    u_right: f.stereo.map(|(u_right, _)| f64::from(u_right)),
                    information: 1.0 / (scale * scale),
                });
            }
        }
        let moving = window.fixed.iter().filter(|f| !**f).count();
        (moving > 0 && !window.observations.is_empty()).then_some(window)
    }

    /// Writes the window back: the observations whose `inliers` entry is false are erased (pass
    /// an empty slice to keep them all), free poses and all positions are written. Keyframes or
    /// points erased meanwhile are skipped.
    pub fn apply(&self, map: &mut Map, inliers: &[bool]) -> Applied {
        let mut applied = Applied::default();
        for (o, inlier) in self.observations.iter().zip(inliers) {
            let (p, k) = (self.points[o.point], self.keyframes[o.pose]);
            if !inlier && map.point(p).is_some_and(|mp| mp.observations().contains_key(&k)) {
                let _ = map.erase_observation(p, k);
                applied.outliers += 1;
            }
        }
        for (index, &k) in self.keyframes.iter().enumerate() {
            if !self.fixed[index]
                && let Some(kf) = map.keyframe_mut(k)
            {
                kf.camera_from_world = self.poses[index];
                applied.keyframes += 1;
            }
        }
        for (&p, position) in self.points.iter().zip(&self.positions) {
            if map.set_position(p, *position).is_ok() {
                applied.points += 1;
            }
        }
        applied
    }
}
