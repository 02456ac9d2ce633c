//! From matches to a pose: the points to search for, the guided search by projection, the
//! motion-only BA on `(keypoint, map point)` pairs, and a frame's bag of words.

use bundle_adjust::pose::{Observation, optimize_pose};
use geometry::Se3;
use map::{IdSet, MapPointId};

use super::Tracker;
use crate::frame::Frame;
use crate::search::{ProjectedPoint, SearchParams, search_by_projection};

impl Tracker {
    /// Computes the frame's bag of words once, when there is a vocabulary.
    pub(super) fn compute_bow(&self, frame: &mut Frame) {
        if frame.bow.is_none()
            && let Some(v) = &self.vocabulary
        {
            frame.bow = Some(v.encode(&frame.features.descriptors));
        }
    }

    /// Points to search for: each with the octave and angle of a keypoint that saw it.
    pub(super) fn projected(
        &self,
        sources: impl Iterator<Item = (MapPointId, u8, f32)>,
    ) -> (Vec<ProjectedPoint>, Vec<MapPointId>) {
        let mut points = Vec::new();
        let mut ids = Vec::new();
        for (id, octave, angle_deg) in sources {
            if let Some(mp) = self.map.point(id) {
                points.push(ProjectedPoint {
                    position: mp.position,
                    descriptor: mp.descriptor,
                    octave,
                    angle_deg,
                });
                ids.push(id);
            }
        }
        (points, ids)
    }

    /// Searches `points` in `frame` at `pose`, then optimizes the pose on the matches; returns the
    /// pose and the inlier `(keypoint, point)` pairs.
    pub(super) fn search_and_optimize(
        &self,
        frame: &Frame,
        pose: Se3,
        points: &[ProjectedPoint],
        ids: &[MapPointId],
        params: SearchParams,
        already: &[(usize, MapPointId)],
    ) -> (Se3, Vec<(usize, MapPointId)>) {
        let pairs = self.search_pairs(frame, pose, points, ids, params, already);
        self.optimize_matches(frame, pose, pairs)
    }

    /// The matches of `points` in `frame` seen from `pose` (after `already`), not optimized.
    pub(super) fn search_pairs(
        &self,
        frame: &Frame,
        pose: Se3,
        points: &[ProjectedPoint],
        ids: &[MapPointId],
        params: SearchParams,
        already: &[(usize, MapPointId)],
    ) -> Vec<(usize, MapPointId)> {
        let mut taken = vec![false; frame.len()];
        let mut pairs: Vec<(usize, MapPointId)> = already.to_vec();
        let known: IdSet = already.iter().map(|&(_, p)| p).collect();
        for &(i, _) in already {
            taken[i] = true;
        }
        for (k, m) in search_by_projection(frame, &pose, points, params, &mut taken).into_iter().enumerate() {
            if let Some(i) = m
                && !known.contains(&ids[k])
            {
                pairs.push((i, ids[k]));
            }
        }
        pairs
    }

    /// Motion-only BA of `frame` from `pose` on `(keypoint, map point)` matches; returns the pose
    /// and the inlier matches (none when fewer than 10 matches remain to start from).
    pub(super) fn optimize_matches(
        &self,
        frame: &Frame,
        pose: Se3,
        pairs: Vec<(usize, MapPointId)>,
    ) -> (Se3, Vec<(usize, MapPointId)>) {
        let (pairs, observations): (Vec<(usize, MapPointId)>, Vec<Observation>) = pairs
            .into_iter()
            .filter_map(|(i, p)| self.map.point(p).map(|mp| ((i, p), frame.observation(i, mp.position))))
            .unzip();
        if observations.len() < 10 {
            return (pose, Vec::new());
        }
        let estimate = optimize_pose(&frame.setup.rig.camera, frame.setup.rig.bf(), pose, &observations);
        let inliers = pairs.into_iter().zip(estimate.inliers).filter(|(_, ok)| *ok).map(|(p, _)| p).collect();
        (estimate.camera_from_world, inliers)
    }
}
