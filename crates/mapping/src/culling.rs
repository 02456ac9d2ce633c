//! ORB-SLAM2's culling: recent map points that tracking rarely finds, and keyframes whose
//! points other keyframes already see.

use std::collections::VecDeque;

use map::{KeyFrameId, Map};

use crate::LocalMapper;

impl LocalMapper {
    /// ORB-SLAM2's `MapPointCulling`: a recent point goes when fewer than a quarter of the frames
    /// that had it in view matched it, or when two keyframes after its creation it is still seen
    /// by one keyframe only (observations ≤ 3, stereo counting twice); after three keyframes it is
    /// no longer on probation.
    pub(crate) fn cull_points(&mut self, map: &mut Map, current: KeyFrameId) -> usize {
        let mut culled = 0;
        let mut kept = VecDeque::with_capacity(self.recent.len());
        while let Some(p) = self.recent.pop_front() {
            let Some(mp) = map.point(p) else { continue };
            let age = current.saturating_sub(mp.reference);
            let found_ratio = f64::from(mp.found) / f64::from(mp.visible.max(1));
            let min_observations = if self.camera.monocular { 2 } else { 3 };
            if found_ratio < 0.25 || (age >= 2 && map.weighted_observations(p) <= min_observations) {
                let _ = map.erase_point(p);
                culled += 1;
            } else if age < 3 {
                kept.push_back(p);
            }
        }
        self.recent = kept;
        culled
    }

    /// ORB-SLAM2's `KeyFrameCulling`: a neighbour whose close points are, for 90 % of them, seen
    /// by at least three other keyframes at the same or a finer level is erased.
    pub(crate) fn cull_keyframes(&self, map: &mut Map, keyframe: KeyFrameId) -> usize {
        let first = map.keyframe_ids().next();
        let mut culled = 0;
        for k in map.covisible(keyframe, usize::MAX) {
            if Some(k) == first {
                continue;
            }
            let Some(kf) = map.keyframe(k) else { continue };
            let (mut total, mut redundant) = (0usize, 0usize);
            for (i, p) in kf.points() {
                let f = &kf.features[i];
                let far = f.stereo.is_none_or(|(_, depth)| f64::from(depth) > self.camera.close_depth_m);
                if far && !self.camera.monocular {
                    continue;
                }
                total += 1;
                let Some(mp) = map.point(p) else { continue };
                if mp.observations().len() <= 3 {
                    continue;
                }
                // Three other keyframes that see it at the same or a finer scale are enough
                // (ORB-SLAM2 stops counting there too).
                let others = mp
                    .observations()
                    .iter()
                    .filter(|&(&other, &j)| {
                        other != k
                            && map
                                .keyframe(other)
                                .and_then(|o| o.features.get(j))
                                .is_some_and(|g| g.octave <= f.octave + 1)
                    })
                    .take(3)
                    .count();
                if others >= 3 {
                    redundant += 1;
                }
            }
            if total > 0
                && redundant as f64 > self.config.redundancy * total as f64
                && map.erase_keyframe(k).is_ok()
            {
                culled += 1;
            }
        }
        culled
    }
}
