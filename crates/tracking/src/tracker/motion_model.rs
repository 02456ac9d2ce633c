//! Tracking from the last frame: ORB-SLAM2's constant-velocity motion model, then the reference
//! keyframe, then a RANSAC search on it ([`Tracker::track_from_last`]); and the dead reckoning
//! that places a new map after a loss.

use geometry::{Se3, se3_exp, se3_log};
use map::MapPointId;
use orb_features::matching::TH_HIGH;

use super::relocalization::REFERENCE_RANSAC;
use super::{MIN_POSE_INLIERS, Tracker};
use crate::frame::Frame;
use crate::search::SearchParams;

impl Tracker {
    /// Steps 1 and 2 of tracking: the motion model from the last frame, else the reference
    /// keyframe; `None` when neither gives enough matches.
    pub(super) fn track_from_last(
        &mut self,
        frame: &mut Frame,
        last_frame: &Frame,
        last_matches: &[(usize, MapPointId)],
        last_pose: Se3,
    ) -> Option<(Se3, Vec<(usize, MapPointId)>)> {
        // 1. Motion model: 20 inliers of the pose accept it.
        let mut weak: Option<(Se3, Vec<(usize, MapPointId)>)> = None;
        if let Some(velocity) = self.velocity
            && let Some((pose, inliers)) =
                self.motion_model(frame, last_frame, last_matches, last_pose, velocity)
        {
            if inliers.len() >= self.config.min_motion_matches {
                return Some((pose, inliers));
            }
            weak = Some((pose, inliers));
        }
        // 2. Without a velocity, or when it is weak: the reference keyframe, by bag-of-words
        //    matches with a vocabulary (at least 15), else by exhaustive descriptor matching
        //    (ratio 0.7 and rotation consistency in both); 20 inliers accept it.
        self.compute_bow(frame);
        let (pose, inliers, rival) = self.track_reference_keyframe(frame, last_pose);
        self.rival_motions += usize::from(rival && inliers.len() >= MIN_POSE_INLIERS);
        if inliers.len() >= self.config.min_motion_matches {
            return Some((pose, inliers));
        }
        // 3. Neither holds (a turn or a jolt far from the prediction, where the optimization
        //    from the last pose cannot reach the right one): relocalization's RANSAC search, on
        //    the reference keyframe alone. Not in ORB-SLAM2, which would call the frame lost
        //    and relocalize from the next one, by then further from the keyframes it knows.
        if frame.bow.is_some()
            && let Some(reference) = self.reference
            && let Some(found) = self.place_among(frame, &[reference], REFERENCE_RANSAC)
        {
            return Some(found);
        }
        // 4. Neither reached 20: the better of the two when it has ORB-SLAM2's 10 inliers
        //    (ORB-SLAM2 accepts 10 from the motion model at once; asking the reference keyframe
        //    first keeps a motion model that predicts badly — at rest after a frozen stream —
        //    from winning with a handful of inliers).
        let best = match weak {
            Some(w) if w.1.len() > inliers.len() => w,
            _ => (pose, inliers),
        };
        (best.1.len() >= MIN_POSE_INLIERS).then_some(best)
    }

    /// The constant-velocity prediction from the last tracked frame: its tracked points searched
    /// in a window of 7 (then 14) × scale (15, then 30, monocular) around where `velocity`
    /// (`current_from_previous` over `dt` camera frames) puts them; with at least 20 matches,
    /// the optimized pose and its inliers.
    pub(super) fn motion_model(
        &self,
        frame: &Frame,
        last_frame: &Frame,
        last_matches: &[(usize, MapPointId)],
        last_pose: Se3,
        (velocity, dt): (Se3, f64),
    ) -> Option<(Se3, Vec<(usize, MapPointId)>)> {
        // Constant velocity per camera frame: when frames were dropped in between, the motion is
        // extrapolated over the gap in frame numbers (ORB-SLAM2 assumes one frame). Frame
        // numbers, not timestamps: a duplicated or out-of-order timestamp must not throw the
        // prediction off.
        let gap = frame.index as f64 - last_frame.index as f64;
        let factor = if dt > 0.0 && gap > 0.0 { gap / dt } else { 1.0 };
        let mut motion =
            if (factor - 1.0).abs() < 1e-6 { velocity } else { se3_exp(&(se3_log(&velocity) * factor)) };
        motion.rotation.renormalize();
        let predicted = motion * last_pose;
        let (points, ids) = self.projected(last_matches.iter().map(|&(i, p)| {
            let kp = &last_frame.features.keypoints[i];
            (p, kp.octave, kp.angle_deg)
        }));
        let radius_factor = if self.config.monocular { 15.0 } else { 7.0 };
        let mut params =
            SearchParams { radius_factor, ratio: None, check_rotation: true, max_distance: TH_HIGH };
        let mut pairs = self.search_pairs(frame, predicted, &points, &ids, params, &[]);
        if pairs.len() < self.config.min_motion_matches {
            params.radius_factor = 2.0 * radius_factor;
            pairs = self.search_pairs(frame, predicted, &points, &ids, params, &[]);
        }
        (pairs.len() >= self.config.min_motion_matches)
            .then(|| self.optimize_matches(frame, predicted, pairs))
    }

    /// Where a new map after a loss starts: the last tracked pose moved on by the velocity it had,
    /// over the frames since (the last pose itself without one).
    pub(super) fn dead_reckoned(&self, frame: &Frame) -> Se3 {
        let Some((last_frame, _)) = &self.last else { return Se3::identity() };
        let last_pose = last_frame.camera_from_world.unwrap_or_else(Se3::identity);
        let Some((velocity, dt)) = self.velocity_at_loss.filter(|(_, dt)| *dt > 0.0) else {
            return last_pose;
        };
        let gap = frame.index as f64 - last_frame.index as f64;
        let mut pose = se3_exp(&(se3_log(&velocity) * (gap / dt))) * last_pose;
        pose.rotation.renormalize();
        pose
    }
}

#[cfg(test)]
mod tests {
    use geometry::nalgebra::{Translation3, UnitQuaternion};
    use geometry::{Pinhole, StereoRig};
    use orb_features::Features;

    use super::*;
    use crate::frame::CameraSetup;
    use crate::tracker::TrackerConfig;

    fn frame(index: usize, camera_from_world: Option<Se3>) -> Frame {
        let camera = Pinhole { fx: 718.856, fy: 718.856, cx: 607.1928, cy: 185.2157 };
        let setup = CameraSetup {
            rig: StereoRig { camera, baseline_m: 0.54 },
            close_depth_m: 21.6,
            size: (1241, 376),
        };
        let mut frame = Frame::monocular(index, index as f64 * 0.1, Features::default(), &[1.0], setup);
        frame.camera_from_world = camera_from_world;
        frame
    }

    #[test]
    fn a_new_map_starts_where_the_motion_before_the_loss_puts_it() {
        let mut tracker = Tracker::new(TrackerConfig::default());
        // Lost after frame 10, moving 1 m forward a frame with a slight turn, measured over two
        // camera frames; frame 14 is 4 frames on.
        let step = Se3::from_parts(
            Translation3::new(0.0, 0.0, -1.0),
            UnitQuaternion::from_euler_angles(0.0, 0.01, 0.0),
        );
        let two = step * step;
        let last_pose = Se3::translation(0.0, 0.0, -10.0);
        tracker.last = Some((frame(10, Some(last_pose)), Vec::new()));
        assert_eq!(tracker.dead_reckoned(&frame(14, None)), last_pose, "no velocity: where it was lost");
        tracker.velocity_at_loss = Some((two, 2.0));
        let expected = step * step * step * step * last_pose;
        let placed = tracker.dead_reckoned(&frame(14, None));
        assert!((placed.translation.vector - expected.translation.vector).norm() < 1e-9);
        assert!(placed.rotation.angle_to(&expected.rotation) < 1e-9);
    }
}
