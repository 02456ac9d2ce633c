//! ORB-SLAM2's `TrackLocalMap`: the local keyframes of a placed frame, their points searched
//! around their projections, the pose optimized on all the matches, and the visible / found
//! counters.

use geometry::Se3;
use map::{IdMap, IdSet, KeyFrameId, MapPointId};
use orb_features::matching::TH_HIGH;

use super::Tracker;
use crate::frame::Frame;
use crate::search::SearchParams;

impl Tracker {
    /// Step 3 of tracking, from the `pose` and `inliers` steps 1–2 (or a relocalization) gave:
    /// ORB-SLAM2's `UpdateLocalKeyFrames` — every keyframe that sees a tracked point, most shared
    /// points first; then, while there are at most 80, for each of them its best covisible
    /// keyframe not in yet, one child and its parent in the spanning tree — and their points
    /// searched around their projections (3 × scale, ratio 0.8). With `min_inliers` after the
    /// pose optimization on all the matches, the pose and its inliers; the sightings are
    /// counted and the reference keyframe becomes the one sharing most of them.
    pub(super) fn track_local_map(
        &mut self,
        frame: &Frame,
        pose: Se3,
        inliers: &[(usize, MapPointId)],
        min_inliers: usize,
    ) -> Option<(Se3, Vec<(usize, MapPointId)>)> {
        let local = self.local_keyframes(inliers);
        let mut sources = Vec::new();
        let mut seen: IdSet = inliers.iter().map(|&(_, p)| p).collect();
        for &k in &local {
            if let Some(kf) = self.map.keyframe(k) {
                for (i, p) in kf.points() {
                    if seen.insert(p) {
                        sources.push((p, kf.features[i].octave, kf.features[i].angle_deg));
                    }
                }
            }
        }
        let (points, ids) = self.projected(sources.into_iter());
        let local_params = SearchParams {
            radius_factor: 3.0,
            ratio: Some(0.8),
            check_rotation: false,
            max_distance: TH_HIGH,
        };
        let (pose, inliers) = self.search_and_optimize(frame, pose, &points, &ids, local_params, inliers);
        if inliers.len() < min_inliers {
            return None;
        }
        self.count_sightings(frame, &pose, &ids, &inliers);
        self.reference = self.best_keyframe(&inliers).or(self.reference);
        Some((pose, inliers))
    }

    /// The local keyframes of a frame with these matches, as ORB-SLAM2's
    /// `UpdateLocalKeyFrames`: all that observe a matched point (most shared first), then, until
    /// there are more than 80, one new neighbour of each — its best covisible keyframe not in
    /// yet, one child, its parent.
    pub(super) fn local_keyframes(&self, inliers: &[(usize, MapPointId)]) -> Vec<KeyFrameId> {
        let mut direct: Vec<(KeyFrameId, usize)> = self.shared_points(inliers).into_iter().collect();
        direct.sort_by_key(|&(k, c)| (std::cmp::Reverse(c), k));
        let mut local: Vec<KeyFrameId> = direct.iter().map(|&(k, _)| k).collect();
        let mut included: IdSet = local.iter().copied().collect();
        for &(k, _) in &direct {
            if local.len() > 80 {
                break;
            }
            let Some(kf) = self.map.keyframe(k) else { continue };
            let neighbour = self.map.covisible(k, 10).into_iter().find(|n| !included.contains(n));
            let child = kf.children().iter().copied().find(|c| !included.contains(c));
            let parent = kf.parent().filter(|p| !included.contains(p));
            for n in [neighbour, child, parent].into_iter().flatten() {
                if included.insert(n) {
                    local.push(n);
                }
            }
        }
        local
    }

    /// For each keyframe that observes a matched point, how many of the matched points it observes.
    pub(super) fn shared_points(&self, inliers: &[(usize, MapPointId)]) -> IdMap<usize> {
        let mut counts: IdMap<usize> = IdMap::default();
        for &(_, p) in inliers {
            if let Some(mp) = self.map.point(p) {
                for &k in mp.observations().keys() {
                    *counts.entry(k).or_default() += 1;
                }
            }
        }
        counts
    }

    /// The keyframe that observes most of the matched points.
    pub(super) fn best_keyframe(&self, inliers: &[(usize, MapPointId)]) -> Option<KeyFrameId> {
        self.shared_points(inliers)
            .into_iter()
            .max_by_key(|&(k, c)| (c, std::cmp::Reverse(k)))
            .map(|(k, _)| k)
    }

    /// ORB-SLAM2's visible / found counters: every local point in view of the tracked frame was
    /// visible, the inliers were found.
    pub(super) fn count_sightings(
        &mut self,
        frame: &Frame,
        pose: &Se3,
        local: &[MapPointId],
        inliers: &[(usize, MapPointId)],
    ) {
        let found: IdSet = inliers.iter().map(|&(_, p)| p).collect();
        let (w, h) = (frame.setup.size.0 as f64, frame.setup.size.1 as f64);
        for &p in local {
            if found.contains(&p) {
                continue;
            }
            // `project` is `None` behind the camera.
            let in_view = self.map.point(p).and_then(|mp| frame.camera().project(&(pose * mp.position)));
            if in_view.is_some_and(|uv| uv.x >= 0.0 && uv.y >= 0.0 && uv.x < w && uv.y < h) {
                self.map.count_sighting(p, false);
            }
        }
        for p in found {
            self.map.count_sighting(p, true);
        }
    }
}
