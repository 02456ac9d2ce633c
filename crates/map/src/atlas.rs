//! Several maps in one [`Map`], as ORB-SLAM3's Atlas keeps them: when tracking is lost for good,
//! a new map starts from a new root keyframe ([`Map::start_map`]) beside the old ones, sharing no
//! points or covisibility with them; when place recognition later joins a keyframe of one map to
//! a keyframe of another, the loop correction moves the newer map into the older one's world and
//! [`Map::merge`] records that they are one map from then on.
//!
//! Keyframe ids grow with time, so a map is the run of ids from its root to the next map's root;
//! a merged map answers with the map it was merged into ([`Map::map_of`]). The root of a map not
//! merged into another anchors that map's world: it is never erased, gets no spanning-tree
//! parent, and stays fixed in bundle adjustment ([`Map::is_anchor`]).

use geometry::nalgebra::{UnitQuaternion, Vector3};
use geometry::sim3::Sim3;

use crate::{KeyFrameId, Map};

/// Index of a map in [`Map::maps`]: 0 for the run's first map, in the order they started.
pub type MapIndex = usize;

/// One map of the atlas.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MapRecord {
    /// Its first keyframe.
    pub root: KeyFrameId,
    /// The map it was merged into and the keyframe whose loop merged them, once merged.
    pub merged_into: Option<(MapIndex, KeyFrameId)>,
}

impl Map {
    /// Makes the next keyframe added the root of a new map (the first keyframe of an empty map
    /// is one without this).
    pub fn start_map(&mut self) {
        self.new_map_pending = true;
    }

    /// The maps, in the order they started.
    pub fn maps(&self) -> &[MapRecord] {
        &self.maps
    }

    /// The map keyframe `keyframe` belongs to now: the one its root's map was merged into, if it
    /// was (`None` for an id before the first root).
    pub fn map_of(&self, keyframe: KeyFrameId) -> Option<MapIndex> {
        self.started_in(keyframe).map(|m| self.representative(m))
    }

    /// The map keyframe `keyframe` was made in, merged since or not (`None` for an id before the
    /// first root).
    pub fn started_in(&self, keyframe: KeyFrameId) -> Option<MapIndex> {
        self.maps.partition_point(|m| m.root <= keyframe).checked_sub(1)
    }

    /// Keyframes of the map `keyframe` belongs to now ([`Self::map_of`]; every keyframe for an
    /// id before the first root): what ORB-SLAM3 counts in its active map where ORB-SLAM2
    /// counts the whole map.
    pub fn keyframes_in_map_of(&self, keyframe: KeyFrameId) -> usize {
        if self.maps.len() <= 1 {
            return self.keyframes.len();
        }
        let map = self.map_of(keyframe);
        self.keyframes.keys().filter(|&&k| self.map_of(k) == map).count()
    }

    /// The map `map` is part of after every merge (itself if never merged).
    pub fn representative(&self, mut map: MapIndex) -> MapIndex {
        while let Some((into, _)) = self.maps.get(map).and_then(|m| m.merged_into) {
            map = into;
        }
        map
    }

    /// Whether `keyframe` is the root of a map that was not merged into another: it anchors that
    /// map's world.
    pub fn is_anchor(&self, keyframe: KeyFrameId) -> bool {
        self.maps.iter().any(|m| m.root == keyframe && m.merged_into.is_none())
    }

    /// Whether `keyframe` is the root of a map (merged or not): roots are never erased.
    pub fn is_root(&self, keyframe: KeyFrameId) -> bool {
        self.maps.binary_search_by_key(&keyframe, |m| m.root).is_ok()
    }

    /// Records that map `merged` (as it is now, with whatever was merged into it) is part of map
    /// `into` from keyframe `at` on; the caller has moved its keyframes and points into `into`'s
    /// world. Nothing happens when the two are already one map.
    pub fn merge(&mut self, merged: MapIndex, into: MapIndex, at: KeyFrameId) {
        let (merged, into) = (self.representative(merged), self.representative(into));
        if merged != into
            && let Some(m) = self.maps.get_mut(merged)
        {
            m.merged_into = Some((into, at));
        }
    }

    /// Moves map `map` (every keyframe and point in it now) by `new_from_old`, a similarity of
    /// its world (scale 1 for a stereo or RGB-D map, a monocular one's scale otherwise): a point
    /// `p` becomes `new_from_old · p`, and a keyframe keeps a rigid `camera_from_world` in the
    /// new world's units, `s · camera_from_world · new_from_old⁻¹` (`s` the scale, so the
    /// product's is 1). What a merge does first, so that the loop correction after it only
    /// removes the residual error.
    pub fn move_map(&mut self, map: MapIndex, new_from_old: &Sim3) {
        let old_from_new = new_from_old.inverse();
        let rescale = Sim3::new(UnitQuaternion::identity(), Vector3::zeros(), new_from_old.scale);
        let ids: Vec<KeyFrameId> =
            self.keyframes.keys().copied().filter(|&k| self.map_of(k) == Some(map)).collect();
        for k in ids {
            if let Some(kf) = self.keyframes.get_mut(&k) {
                let moved = rescale.compose(&Sim3::from_se3(&kf.camera_from_world)).compose(&old_from_new);
                kf.camera_from_world = moved.to_se3();
                kf.camera_from_world.rotation.renormalize();
            }
        }
        let maps: Vec<Option<MapIndex>> = self.points.values().map(|p| self.map_of(p.reference)).collect();
        for (point, m) in self.points.values_mut().zip(maps) {
            if m == Some(map) {
                point.position = new_from_old.transform_point(&point.position);
            }
        }
    }

    /// Registers keyframe `id`, just added, as a map's root when it starts one.
    pub(crate) fn register_root(&mut self, id: KeyFrameId) {
        if self.maps.is_empty() || std::mem::take(&mut self.new_map_pending) {
            self.maps.push(MapRecord { root: id, merged_into: None });
        }
    }
}

#[cfg(test)]
mod tests {
    use geometry::Se3;
    use geometry::nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};

    use super::*;
    use crate::{Feature, KeyFrame};

    fn keyframe(x: f64) -> KeyFrame {
        let features =
            (0..4).map(|i| Feature { x: i as f32, y: 0.0, octave: 0, angle_deg: 0.0, stereo: None });
        let pose = Se3::from_parts(Translation3::new(-x, 0.0, 0.0), UnitQuaternion::identity());
        KeyFrame::new(0, 0.0, pose, features.collect(), vec![[0; 32]; 4])
    }

    /// Keyframes 0–2 in the first map, 3–4 in a second, 5 in a third; each keyframe sees one
    /// point of its own.
    fn atlas() -> (Map, Vec<crate::MapPointId>) {
        let mut map = Map::new();
        let mut points = Vec::new();
        for k in 0..6 {
            if k == 3 || k == 5 {
                map.start_map();
            }
            let id = map.add_keyframe(keyframe(k as f64));
            let p = map.add_point(Point3::new(k as f64, 0.0, 10.0), [0; 32], id).expect("point");
            map.add_observation(p, id, 0).expect("observation");
            points.push(p);
        }
        (map, points)
    }

    #[test]
    fn keyframes_belong_to_the_map_their_root_starts() {
        let (mut map, _) = atlas();
        let roots: Vec<KeyFrameId> = map.maps().iter().map(|m| m.root).collect();
        assert_eq!(roots, [0, 3, 5]);
        let of: Vec<Option<MapIndex>> = (0..6).map(|k| map.map_of(k)).collect();
        assert_eq!(of, [Some(0), Some(0), Some(0), Some(1), Some(1), Some(2)]);
        assert!((0..6).filter(|&k| map.is_anchor(k)).eq([0, 3, 5]));
        let counts: Vec<usize> = (0..6).map(|k| map.keyframes_in_map_of(k)).collect();
        assert_eq!(counts, [3, 3, 3, 2, 2, 1]);
        // A root is never culled, nor given a parent.
        map.erase_keyframe(3).expect("erase");
        assert!(map.keyframe(3).is_some());
        map.update_connections(3).expect("connections");
        assert_eq!(map.keyframe(3).and_then(KeyFrame::parent), None);
    }

    #[test]
    fn merges_follow_through_and_free_the_merged_roots() {
        let (mut map, _) = atlas();
        map.merge(2, 1, 5);
        map.merge(1, 0, 4);
        assert!((0..6).all(|k| map.map_of(k) == Some(0)), "one map");
        assert_eq!(map.keyframes_in_map_of(5), 6);
        assert!((0..6).filter(|&k| map.is_anchor(k)).eq([0]));
        assert_eq!(map.maps()[2].merged_into, Some((1, 5)));
        // Merging a map into itself does nothing.
        map.merge(2, 0, 5);
        assert_eq!(map.maps()[2].merged_into, Some((1, 5)));
    }

    #[test]
    fn moving_a_map_moves_its_keyframes_and_points_only() {
        let (mut map, points) = atlas();
        // A monocular map's move: rotated, shifted and twice as large.
        let new_from_old = Sim3::new(
            UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.3, 0.0)),
            Vector3::new(1.0, 2.0, 3.0),
            2.0,
        );
        let before: Vec<Se3> = (0..6).filter_map(|k| map.keyframe_pose(k)).collect();
        map.move_map(1, &new_from_old);
        for k in 0..6u64 {
            let pose = map.keyframe_pose(k).expect("keyframe");
            let old = before[k as usize];
            let moved = (3..5).contains(&k);
            let (centre, rotation, depth) = if moved {
                let centre = new_from_old.transform_point(&Point3::from(old.inverse().translation.vector));
                (centre, old.rotation * new_from_old.rotation.inverse(), 20.0)
            } else {
                (Point3::from(old.inverse().translation.vector), old.rotation, 10.0)
            };
            assert!(
                (pose.inverse().translation.vector - centre.coords).norm() < 1e-12,
                "keyframe {k}'s centre"
            );
            assert!(pose.rotation.angle_to(&rotation) < 1e-12, "keyframe {k}'s rotation");
            // Each keyframe still sees its point where it saw it, at the new scale.
            let p = map.point(points[k as usize]).expect("point").position;
            assert!(((pose * p) - Point3::new(0.0, 0.0, depth)).norm() < 1e-9, "point of keyframe {k}");
        }
    }
}
