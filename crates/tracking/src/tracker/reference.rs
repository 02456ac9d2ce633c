//! ORB-SLAM2's `TrackReferenceKeyFrame`: the frame matched with its reference keyframe (bag of
//! words, or exhaustively without a vocabulary) and the pose optimized from the last one —
//! weighed against a second rigid motion among the matches ([`super::rival`]).

use geometry::Se3;
use geometry::nalgebra::Point3;
use map::MapPointId;

use super::Tracker;
use super::rival::rival_motion;
use crate::frame::Frame;
use crate::search::search_by_bow;

impl Tracker {
    /// ORB-SLAM2's `TrackReferenceKeyFrame`; the flag says the pose came from a second motion
    /// ([`rival_motion`]).
    pub(super) fn track_reference_keyframe(
        &self,
        frame: &Frame,
        last_pose: Se3,
    ) -> (Se3, Vec<(usize, MapPointId)>, bool) {
        let Some(kf) = self.reference.and_then(|r| self.map.keyframe(r)) else {
            return (last_pose, Vec::new(), false);
        };
        if let Some((_, index)) = &frame.bow
            && !kf.feature_vector().entries().is_empty()
        {
            // ORB-SLAM2's `TrackReferenceKeyFrame`: at least 15 bag-of-words matches.
            let pairs = search_by_bow(&self.map, kf, frame, index, 0.7, true);
            if pairs.len() < 15 {
                return (last_pose, Vec::new(), false);
            }
            return self.optimize_with_rival(frame, last_pose, pairs);
        }
        let with_points: Vec<(usize, MapPointId)> = kf.points().collect();
        let descriptors: Vec<[u8; 32]> = with_points.iter().map(|&(i, _)| kf.descriptors[i]).collect();
        let raw = orb_features::matching::match_brute_force(
            &descriptors,
            &frame.features.descriptors,
            orb_features::matching::TH_LOW,
            Some(0.7),
        );
        let query: Vec<orb_features::Keypoint> = with_points
            .iter()
            .map(|&(i, _)| {
                let f = &kf.features[i];
                orb_features::Keypoint {
                    x: f.x,
                    y: f.y,
                    octave: f.octave,
                    angle_deg: f.angle_deg,
                    response: 0.0,
                    size: 0.0,
                }
            })
            .collect();
        let matches = orb_features::matching::filter_by_rotation(&raw, &query, &frame.features.keypoints);
        let mut taken = vec![false; frame.len()];
        let pairs: Vec<(usize, MapPointId)> = matches
            .iter()
            .filter(|m| !std::mem::replace(&mut taken[m.train], true))
            .map(|m| (m.train, with_points[m.query].1))
            .collect();
        self.optimize_with_rival(frame, last_pose, pairs)
    }

    /// The pose optimized on `pairs` from `last_pose`, unless a second rigid motion among them
    /// covers more of the image ([`rival_motion`]): then the pose optimized from that motion on
    /// the matches it explains, flagged.
    pub(super) fn optimize_with_rival(
        &self,
        frame: &Frame,
        last_pose: Se3,
        pairs: Vec<(usize, MapPointId)>,
    ) -> (Se3, Vec<(usize, MapPointId)>, bool) {
        let (pose, inliers) = self.optimize_matches(frame, last_pose, pairs.clone());
        if !self.config.weigh_rival_motions {
            return (pose, inliers, false);
        }
        let pairs: Vec<(usize, MapPointId)> =
            pairs.into_iter().filter(|&(_, p)| self.map.point(p).is_some()).collect();
        let matched: Vec<(usize, Point3<f64>)> =
            pairs.iter().filter_map(|&(i, p)| self.map.point(p).map(|mp| (i, mp.position))).collect();
        let seed = (frame.index as u64) << 32 ^ self.reference.unwrap_or_default();
        match rival_motion(frame, &matched, &pose, seed) {
            Some((rival, explained)) => {
                let (pose, inliers) =
                    self.optimize_matches(frame, rival, explained.into_iter().map(|j| pairs[j]).collect());
                (pose, inliers, true)
            }
            None => (pose, inliers, false),
        }
    }
}
