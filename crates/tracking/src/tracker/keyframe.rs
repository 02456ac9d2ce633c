//! ORB-SLAM2's keyframe decision and insertion: when a tracked frame becomes a keyframe, with the
//! points it adds from its stereo depths.

use geometry::Se3;
use map::{Feature, KeyFrame, KeyFrameId, MapPointId};

use super::Tracker;
use crate::frame::Frame;

impl Tracker {
    /// Step 4 of tracking, ORB-SLAM2's stereo / RGB-D keyframe decision for a frame tracked with
    /// `inliers`: c2 — fewer inliers than a ratio (0.4 while the map has one keyframe, 0.75,
    /// monocular 0.9) of the reference keyframe's points seen three times (twice while the map has
    /// at most two keyframes; a stereo observation counts twice), or close points wanted (fewer
    /// than 100 tracked, more than 70 not) — with more than 15 inliers; then c1 and a busy
    /// mapping's answer ([`Self::mapping_accepts`]). None right after a relocalization (once the
    /// map has more keyframes than [`TrackerConfig::relocalization_frames`]), during a probation,
    /// or in localization mode.
    pub(super) fn needs_keyframe(
        &self,
        frame: &Frame,
        inliers: &[(usize, MapPointId)],
        recently_relocalized: bool,
    ) -> bool {
        let mut tracked = vec![false; frame.len()];
        for &(i, _) in inliers {
            tracked[i] = true;
        }
        let (mut tracked_close, mut untracked_close) = (0, 0);
        for (i, &tracked) in tracked.iter().enumerate() {
            if frame.is_close(i) {
                if tracked { tracked_close += 1 } else { untracked_close += 1 }
            }
        }
        let need_close = tracked_close < 100 && untracked_close > 70;
        let keyframes = self.active_keyframes();
        let min_obs = if keyframes <= 2 { 2 } else { 3 };
        let reference_matches = self.reference.and_then(|r| self.map.keyframe(r)).map_or(0, |kf| {
            kf.points().filter(|(_, p)| self.map.weighted_observations(*p) >= min_obs).count()
        });
        let ratio = if self.config.monocular {
            0.9
        } else if keyframes < 2 {
            0.4
        } else {
            0.75
        };
        let n = inliers.len() as f64;
        let blocked = (recently_relocalized && keyframes > self.config.relocalization_frames)
            || self.probation.is_some();
        let c2 = (n < reference_matches as f64 * ratio || need_close) && n > 15.0;
        let wanted = c2 && !blocked && !self.config.localization_only;
        wanted && self.mapping_accepts(frame.index, n < reference_matches as f64 * 0.25 || need_close)
    }

    /// Makes `frame` a keyframe and creates map points from its stereo keypoints that observe none
    /// yet: every close one, and far ones while there are fewer than 100 (ORB-SLAM2's rule), or
    /// all of them for the first keyframe (`all`).
    pub(super) fn insert_keyframe(
        &mut self,
        frame: &Frame,
        pose: Se3,
        matched: &[(usize, MapPointId)],
        all: bool,
    ) -> KeyFrameId {
        self.last_keyframe_frame = Some(frame.index);
        let features = frame
            .features
            .keypoints
            .iter()
            .zip(&frame.stereo)
            .map(|(k, s)| Feature {
                x: k.x,
                y: k.y,
                octave: k.octave,
                angle_deg: k.angle_deg,
                stereo: s.map(|m| (m.u_right, m.depth_m)),
            })
            .collect();
        let mut keyframe =
            KeyFrame::new(frame.index, frame.timestamp_s, pose, features, frame.features.descriptors.clone());
        if let Some((bow, index)) = &frame.bow {
            keyframe = keyframe.with_bow(bow.clone(), index.clone());
        }
        let id = self.map.add_keyframe(keyframe);
        let mut observed = vec![false; frame.len()];
        for &(i, p) in matched {
            if self.map.add_observation(p, id, i).is_ok() {
                observed[i] = true;
            }
        }
        let mut by_depth: Vec<(f32, usize)> = frame
            .stereo
            .iter()
            .enumerate()
            .filter_map(|(i, s)| s.map(|m| (m.depth_m, i)))
            .filter(|&(_, i)| !observed[i])
            .collect();
        by_depth.sort_by(|a, b| a.0.total_cmp(&b.0));
        let world_from_camera = pose.inverse();
        let mut created = 0;
        for (depth, i) in by_depth {
            if !all && f64::from(depth) > frame.setup.close_depth_m && created > 100 {
                break;
            }
            let Some(p) = frame.unproject(i) else { continue };
            let Ok(point) = self.map.add_point(world_from_camera * p, frame.features.descriptors[i], id)
            else {
                continue;
            };
            if self.map.add_observation(point, id, i).is_ok() {
                created += 1;
            }
        }
        let _ = self.map.update_connections(id);
        self.reference = Some(id);
        id
    }

    /// Keyframes of the map tracking is in (the reference keyframe's, [`Map::keyframes_in_map_of`]):
    /// the counts ORB-SLAM2's rules read are those of the map being tracked, not of the atlas.
    pub(super) fn active_keyframes(&self) -> usize {
        self.reference.map_or(self.map.keyframe_count(), |r| self.map.keyframes_in_map_of(r))
    }

    /// ORB-SLAM2's c1 and its answer to a busy local mapping, for a frame whose c2 holds:
    /// `weak` is its c1c (few inliers or close points wanted; stereo / RGB-D only).
    pub(super) fn mapping_accepts(&self, frame_index: usize, weak: bool) -> bool {
        let Some(status) = &self.mapping else { return true };
        let idle = status.idle();
        let c1a =
            self.last_keyframe_frame.is_none_or(|k| frame_index >= k + self.config.relocalization_frames);
        let c1c = !self.config.monocular && weak;
        if !(c1a || idle || c1c) {
            return false;
        }
        if idle {
            return true;
        }
        status.interrupt();
        !self.config.monocular && status.waiting() < 3
    }
}
