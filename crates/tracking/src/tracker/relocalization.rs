//! Finding the place again: ORB-SLAM2's relocalization, the resumption from the keyframe
//! tracking was lost from, and the probation that holds a relocalization's pose until the frames
//! after it confirm it.

use geometry::Se3;
use geometry::pnp::{PnpRansac, RansacParams};
use map::{IdSet, KeyFrameId, MapPointId};
use orb_features::matching::TH_HIGH;

use super::{ConfirmedFrame, Tracker, TrackingState};
use crate::frame::Frame;
use crate::search::{SearchParams, search_by_bow};

/// Frames after the last tracked one within which [`Tracker::resume`] still searches the
/// reference keyframe (1 s at KITTI's 10 Hz).
pub(super) const RESUME_FRAMES: usize = 10;

/// RANSAC of the search on the reference keyframe (when the motion model and the optimization
/// from the last pose both fail, and in [`Tracker::resume`]): relocalization's, expecting 30 %
/// inliers rather than 50 % (the frame is known to be near the keyframe, and the 50 inliers the
/// search then needs, and the local map after it, still stand between a wrong pose and the
/// trajectory).
pub(super) const REFERENCE_RANSAC: RansacParams =
    RansacParams { probability: 0.99, min_inliers: 10, max_iterations: 300, epsilon: 0.3 };

/// A relocalization the frames after it have not confirmed yet.
pub(super) struct Probation {
    /// The last tracked frame before the loss, with its matches: where tracking goes on from
    /// when the relocalization is refused.
    pub(super) before: Option<(Frame, Vec<(usize, MapPointId)>)>,
    /// The frames placed since, the relocalized one first, awaiting confirmation.
    pub(super) held: Vec<ConfirmedFrame>,
}

impl Tracker {
    /// After a relocalization (or a resumption) placed `index`: the count, or the probation that
    /// holds its pose until the frames after it confirm it ([`TrackerConfig::confirm_relocalization`]).
    /// A resumption is not held to relocalization's probation (50 inliers, no keyframe for a
    /// while): it is placed where tracking was lost, and on a first pass the car must make
    /// keyframes to stay tracked.
    pub(super) fn begin_probation(
        &mut self,
        index: usize,
        resumed: bool,
        before: Option<&(Frame, Vec<(usize, MapPointId)>)>,
    ) {
        self.last_relocalization = Some(index).filter(|_| !resumed);
        if resumed || self.config.confirm_relocalization <= 1 {
            self.relocalizations += 1;
        } else {
            self.probation = Some(Probation { before: before.cloned(), held: Vec::new() });
        }
    }

    /// The tracked frame `index` on probation: held (state [`TrackingState::Relocalizing`]) until
    /// [`TrackerConfig::confirm_relocalization`] frames are tracked; the last one confirms them,
    /// and the frames it held are returned.
    pub(super) fn continue_probation(&mut self, index: usize) -> Vec<ConfirmedFrame> {
        let Some(probation) = self.probation.as_mut() else { return Vec::new() };
        if probation.held.len() + 1 < self.config.confirm_relocalization {
            if let Some((reference, frame_from_reference)) = self.last_relative {
                probation.held.push(ConfirmedFrame { index, reference, frame_from_reference });
            }
            self.state = TrackingState::Relocalizing;
            return Vec::new();
        }
        let confirmed = std::mem::take(&mut probation.held);
        self.probation = None;
        self.relocalizations += 1;
        confirmed
    }

    /// ORB-SLAM2's `Relocalization`: candidates from the inverted file, bag-of-words matches,
    /// EPnP RANSAC on each candidate in turn, then pose optimization and guided searches in the
    /// candidate's points until 50 inliers.
    pub(super) fn relocalize(&self, frame: &mut Frame) -> Option<(Se3, Vec<(usize, MapPointId)>)> {
        self.compute_bow(frame);
        let mut candidates = self.map.relocalization_candidates(&frame.bow.as_ref()?.0);
        // Within the map tracking was lost in (ORB-SLAM3's too): another map is joined only by
        // a merge, which loop closing verifies.
        if let Some(active) = self.reference.and_then(|r| self.map.map_of(r)) {
            candidates.retain(|&k| self.map.map_of(k) == Some(active));
        }
        self.place_among(frame, &candidates, RansacParams::default())
    }

    /// Lost for at most [`RESUME_FRAMES`] frames and not relocalized (the frames since are new
    /// ground, which no other keyframe knows yet: bad images on a first pass): relocalization's
    /// search on the reference keyframe tracking was lost from, with [`REFERENCE_RANSAC`]. Not
    /// in ORB-SLAM2, which waits for a relocalization and, on a first pass, stays lost.
    pub(super) fn resume(
        &self,
        frame: &Frame,
        last: Option<&(Frame, Vec<(usize, MapPointId)>)>,
    ) -> Option<(Se3, Vec<(usize, MapPointId)>)> {
        let (last_frame, _) = last?;
        if frame.index > last_frame.index + RESUME_FRAMES {
            return None;
        }
        self.place_among(frame, &[self.reference?], REFERENCE_RANSAC)
    }

    /// Relocalization's search on the given keyframes: bag-of-words matches with each (at least
    /// 15), EPnP RANSAC on each in turn, pose optimization and guided searches in the keyframe's
    /// points; the first pose with 50 inliers. Needs the frame's bag of words.
    pub(super) fn place_among(
        &self,
        frame: &Frame,
        candidates: &[KeyFrameId],
        ransac: RansacParams,
    ) -> Option<(Se3, Vec<(usize, MapPointId)>)> {
        let (_, index) = frame.bow.as_ref()?;
        let camera = *frame.camera();
        let mut solvers = Vec::new();
        for &k in candidates {
            let Some(kf) = self.map.keyframe(k) else { continue };
            let matches = search_by_bow(&self.map, kf, frame, index, 0.75, true);
            if matches.len() < 15 {
                continue;
            }
            let data = matches
                .iter()
                .filter_map(|&(i, p)| self.map.point(p).map(|mp| frame.correspondence(i, mp.position)))
                .collect();
            // Seeded by frame and keyframe: the same run relocalizes the same way every time.
            let seed = (frame.index as u64) << 32 ^ k;
            solvers.push((k, matches, PnpRansac::new(camera, data, ransac, seed)));
        }
        while solvers.iter().any(|(_, _, s)| !s.exhausted()) {
            for (k, matches, solver) in &mut solvers {
                if solver.exhausted() {
                    continue;
                }
                let Some(found) = solver.iterate(5) else { continue };
                let pairs: Vec<(usize, MapPointId)> =
                    matches.iter().zip(&found.inliers).filter(|(_, ok)| **ok).map(|(m, _)| *m).collect();
                let (mut pose, mut good) = self.optimize_matches(frame, found.camera_from_world, pairs);

                if good.len() < 10 {
                    continue;
                }
                if good.len() < 50 {
                    (pose, good) = self.search_keyframe(frame, *k, pose, &good, 10.0, TH_HIGH);
                    if good.len() > 30 && good.len() < 50 {
                        (pose, good) = self.search_keyframe(frame, *k, pose, &good, 3.0, 64);
                    }
                }
                if good.len() >= 50 {
                    return Some((pose, good));
                }
            }
        }
        None
    }

    /// Searches the points of keyframe `k` not matched yet around their projections (rotation
    /// check, no ratio test), then optimizes the pose on all matches.
    pub(super) fn search_keyframe(
        &self,
        frame: &Frame,
        k: KeyFrameId,
        pose: Se3,
        already: &[(usize, MapPointId)],
        radius_factor: f32,
        max_distance: u32,
    ) -> (Se3, Vec<(usize, MapPointId)>) {
        let Some(kf) = self.map.keyframe(k) else { return (pose, already.to_vec()) };
        let known: IdSet = already.iter().map(|&(_, p)| p).collect();
        let (points, ids) = self.projected(
            kf.points()
                .filter(|(_, p)| !known.contains(p))
                .map(|(i, p)| (p, kf.features[i].octave, kf.features[i].angle_deg)),
        );
        let params = SearchParams { radius_factor, ratio: None, check_rotation: true, max_distance };
        self.search_and_optimize(frame, pose, &points, &ids, params, already)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tracker::TrackerConfig;

    #[test]
    fn a_relocalization_is_held_until_the_frames_after_it_confirm_it() {
        let mut tracker =
            Tracker::new(TrackerConfig { confirm_relocalization: 3, ..TrackerConfig::default() });
        let at = |k: usize| Se3::translation(k as f64, 0.0, 0.0);
        tracker.begin_probation(40, false, None);
        assert_eq!(tracker.last_relocalization, Some(40));
        for index in 40..42 {
            tracker.last_relative = Some((7, at(index)));
            tracker.state = TrackingState::Ok;
            assert!(tracker.continue_probation(index).is_empty(), "frame {index} is held");
            assert_eq!(tracker.state, TrackingState::Relocalizing);
        }
        tracker.state = TrackingState::Ok;
        let confirmed = tracker.continue_probation(42);
        assert_eq!(tracker.state, TrackingState::Ok, "the third frame confirms");
        let held: Vec<(usize, KeyFrameId, Se3)> =
            confirmed.iter().map(|c| (c.index, c.reference, c.frame_from_reference)).collect();
        assert_eq!(held, vec![(40, 7, at(40)), (41, 7, at(41))]);
        assert_eq!((tracker.relocalizations, tracker.probation.is_none()), (1, true));
    }

    #[test]
    fn a_resumption_and_orbslam2s_setting_are_accepted_at_once() {
        for (confirm, resumed) in [(3, true), (1, false)] {
            let mut tracker =
                Tracker::new(TrackerConfig { confirm_relocalization: confirm, ..TrackerConfig::default() });
            tracker.begin_probation(40, resumed, None);
            assert!(tracker.probation.is_none());
            assert_eq!(tracker.relocalizations, 1);
            // A resumption is not a relocalization: no keyframe pause after it.
            assert_eq!(tracker.last_relocalization, (!resumed).then_some(40));
        }
    }
}
