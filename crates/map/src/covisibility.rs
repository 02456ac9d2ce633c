//! The covisibility graph and the spanning tree: keyframes linked by the points they share, each
//! keyframe's parent the one it shares most with; erasing a keyframe reconnects its children.

use std::collections::BTreeMap;

use crate::{COVISIBILITY_THRESHOLD, KeyFrameId, Map, MapError};

impl Map {
    /// Recomputes `keyframe`'s covisibility from the points it shares, on both sides, as
    /// ORB-SLAM2's `UpdateConnections`; the first time it connects, its best neighbour becomes its
    /// spanning-tree parent.
    pub fn update_connections(&mut self, keyframe: KeyFrameId) -> Result<(), MapError> {
        let kf = self.keyframes.get(&keyframe).ok_or(MapError::UnknownKeyFrame(keyframe))?;
        // Every other keyframe seeing one of its points, once per point; once sorted, the length
        // of each run of one id is its count (cheaper than a map entry per observation, and the
        // map is built in one sorted pass).
        let mut seen: Vec<KeyFrameId> = Vec::new();
        for (_, p) in kf.points() {
            if let Some(mp) = self.points.get(&p) {
                seen.extend(mp.observations.keys().filter(|&&other| other != keyframe));
            }
        }
        seen.sort_unstable();
        let counts: BTreeMap<KeyFrameId, usize> =
            seen.chunk_by(|a, b| a == b).map(|run| (run[0], run.len())).collect();
        if counts.is_empty() {
            return Ok(());
        }
        let mut ordered: Vec<(KeyFrameId, usize)> =
            counts.iter().filter(|(_, c)| **c >= COVISIBILITY_THRESHOLD).map(|(k, c)| (*k, *c)).collect();
        if ordered.is_empty() {
            let best =
                counts.iter().max_by_key(|(k, c)| (**c, std::cmp::Reverse(**k))).map(|(k, c)| (*k, *c));
            ordered.extend(best);
        }
        ordered.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        for (&other, &count) in &counts {
            if let Some(o) = self.keyframes.get_mut(&other) {
                o.weights.insert(keyframe, count);
                o.ordered.retain(|(k, _)| *k != keyframe);
                if count >= COVISIBILITY_THRESHOLD || ordered.first().is_some_and(|(k, _)| *k == other) {
                    o.ordered.push((keyframe, count));
                    o.ordered.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
                }
            }
        }
        let parent = ordered.first().map(|(k, _)| *k);
        let is_root = self.is_root(keyframe);
        let kf = self.keyframes.get_mut(&keyframe).ok_or(MapError::UnknownKeyFrame(keyframe))?;
        kf.weights = counts;
        kf.ordered = ordered;
        let first_connection = kf.parent.is_none() && !is_root;
        if first_connection && let Some(parent) = parent {
            kf.parent = Some(parent);
            if let Some(p) = self.keyframes.get_mut(&parent) {
                p.children.insert(keyframe);
            }
        }
        Ok(())
    }

    /// The `n` best covisible keyframes of `keyframe`, by decreasing shared points.
    pub fn covisible(&self, keyframe: KeyFrameId, n: usize) -> Vec<KeyFrameId> {
        self.keyframes
            .get(&keyframe)
            .map_or_else(Vec::new, |kf| kf.ordered.iter().take(n).map(|(k, _)| *k).collect())
    }

    /// Removes a keyframe (keyframe culling): its observations go, its neighbours forget it, and its
    /// children are re-parented to its parent (ORB-SLAM2 picks among candidates by weight; here the
    /// parent inherits them, which keeps the tree connected).
    pub fn erase_keyframe(&mut self, keyframe: KeyFrameId) -> Result<(), MapError> {
        if self.is_root(keyframe) {
            // ORB-SLAM2 never erases the first keyframe: it anchors the world frame (here each
            // map's root, which anchors that map's).
            return Ok(());
        }
        let kf = self.keyframes.remove(&keyframe).ok_or(MapError::UnknownKeyFrame(keyframe))?;
        self.unindex_words(keyframe, &kf.bow);
        for (_, p) in kf.points() {
            if let Some(mp) = self.points.get_mut(&p) {
                mp.observations.remove(&keyframe);
            }
        }
        for other in kf.weights.keys() {
            if let Some(o) = self.keyframes.get_mut(other) {
                o.weights.remove(&keyframe);
                o.ordered.retain(|(k, _)| *k != keyframe);
            }
        }
        if let Some(parent) = kf.parent {
            if let Some(p) = self.keyframes.get(&parent) {
                self.erased.insert(keyframe, (parent, kf.camera_from_world * p.camera_from_world.inverse()));
            }
            if let Some(p) = self.keyframes.get_mut(&parent) {
                p.children.remove(&keyframe);
                p.children.extend(kf.children.iter().copied());
            }
            for child in &kf.children {
                if let Some(c) = self.keyframes.get_mut(child) {
                    c.parent = Some(parent);
                }
            }
        }
        Ok(())
    }
}
