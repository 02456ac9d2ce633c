//! The shared SLAM map: keyframes, map points, their observations, the covisibility graph and
//! the spanning tree, as ORB-SLAM2 keeps them.
//!
//! [`Map`] is plain data with methods that keep it consistent (an observation is recorded on both
//! sides; erasing a point removes its observations; erasing a keyframe hands its children to
//! another parent). [`SharedMap`] wraps it in a `parking_lot::RwLock` for the tracking, local
//! mapping and loop closing threads, which take the lock for short critical sections only.
//! Features are stored as plain data ([`Feature`], 32-byte descriptors) so the map depends on no
//! extractor. Each keyframe may carry its bag of words ([`bow`]); the map keeps the inverted file
//! over them (ORB-SLAM2's `KeyFrameDatabase`) and answers relocalization and loop queries.
//!
//! This file holds the types and the keyframe store; the map's operations are split by concern:
//! `points` (points and their observations), `covisibility` (the covisibility graph and the
//! spanning tree), `database` (the inverted file and its queries); [`atlas`] the maps of the
//! atlas, [`window`] a local window for bundle adjustment, [`file`](mod@file) the map file.

pub mod atlas;
pub mod bow;
pub mod checksum;
mod covisibility;
mod database;
pub mod file;
pub mod grid;
pub mod ids;
mod observations;
mod points;
pub mod window;

pub use atlas::{MapIndex, MapRecord};
pub use file::{MapFileError, MapFileInfo};
pub use grid::KeyFrameGrid;
pub use ids::{IdMap, IdSet};
pub use observations::Observations;
pub use window::{Applied, Window, WindowObservation};

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

use geometry::Se3;
use geometry::nalgebra::{Point3, Vector3};

use crate::bow::{BowVector, FeatureVector, WordId};

/// Identifier of a keyframe; never reused.
pub type KeyFrameId = u64;
/// Identifier of a map point; never reused.
pub type MapPointId = u64;

/// A keypoint of a keyframe, with its stereo measurement when it has one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Feature {
    /// Column, level-0 pixels.
    pub x: f32,
    /// Row, level-0 pixels.
    pub y: f32,
    /// Pyramid level.
    pub octave: u8,
    /// Orientation, degrees.
    pub angle_deg: f32,
    /// Column in the right image and depth (metres), for stereo / RGB-D keypoints.
    pub stereo: Option<(f32, f32)>,
}

/// A keyframe: a frame kept in the map.
#[derive(Clone, Debug, PartialEq)]
pub struct KeyFrame {
    /// Sequence index of the frame it was made from.
    pub frame_index: usize,
    /// Capture time, seconds.
    pub timestamp_s: f64,
    /// Pose, `camera_from_world`.
    pub camera_from_world: Se3,
    /// Its keypoints.
    pub features: Vec<Feature>,
    /// One descriptor per keypoint.
    pub descriptors: Vec<[u8; 32]>,
    /// The map point each keypoint observes, if any.
    points: Vec<Option<MapPointId>>,
    /// Covisibility: shared map points with every other keyframe.
    weights: BTreeMap<KeyFrameId, usize>,
    /// Neighbours with at least [`COVISIBILITY_THRESHOLD`] shared points (or the best one), by
    /// decreasing weight.
    ordered: Vec<(KeyFrameId, usize)>,
    parent: Option<KeyFrameId>,
    children: BTreeSet<KeyFrameId>,
    bow: BowVector,
    feature_vector: FeatureVector,
}

impl KeyFrame {
    /// A keyframe with no map points yet.
    pub fn new(
        frame_index: usize,
        timestamp_s: f64,
        camera_from_world: Se3,
        features: Vec<Feature>,
        descriptors: Vec<[u8; 32]>,
    ) -> Self {
        let n = features.len();
        Self {
            frame_index,
            timestamp_s,
            camera_from_world,
            features,
            descriptors,
            points: vec![None; n],
            weights: BTreeMap::new(),
            ordered: Vec::new(),
            parent: None,
            children: BTreeSet::new(),
            bow: BowVector::default(),
            feature_vector: FeatureVector::default(),
        }
    }

    /// The same keyframe with its bag of words and direct index (before it enters the map, which
    /// indexes its words then; afterwards use [`Map::set_bow`]).
    pub fn with_bow(mut self, bow: BowVector, feature_vector: FeatureVector) -> Self {
        self.bow = bow;
        self.feature_vector = feature_vector;
        self
    }

    /// Its bag of words (empty without a vocabulary).
    pub fn bow(&self) -> &BowVector {
        &self.bow
    }

    /// Its direct index (empty without a vocabulary).
    pub fn feature_vector(&self) -> &FeatureVector {
        &self.feature_vector
    }

    /// Every keyframe it shares a point with (ORB-SLAM2's `GetConnectedKeyFrames`).
    pub fn connected(&self) -> impl Iterator<Item = KeyFrameId> + '_ {
        self.weights.keys().copied()
    }

    /// The map point observed by keypoint `index`.
    #[inline]
    pub fn point(&self, index: usize) -> Option<MapPointId> {
        self.points.get(index).copied().flatten()
    }

    /// Every `(keypoint index, map point)` of this keyframe.
    pub fn points(&self) -> impl Iterator<Item = (usize, MapPointId)> + '_ {
        self.points.iter().enumerate().filter_map(|(i, p)| p.map(|p| (i, p)))
    }

    /// Covisibility weight (shared points) with another keyframe.
    pub fn weight(&self, other: KeyFrameId) -> usize {
        self.weights.get(&other).copied().unwrap_or(0)
    }

    /// The spanning-tree parent (`None` for the first keyframe).
    pub fn parent(&self) -> Option<KeyFrameId> {
        self.parent
    }

    /// The spanning-tree children.
    pub fn children(&self) -> &BTreeSet<KeyFrameId> {
        &self.children
    }
}

/// A 3-D point of the map.
#[derive(Clone, Debug, PartialEq)]
pub struct MapPoint {
    /// Position in the world frame, metres.
    pub position: Point3<f64>,
    /// Representative descriptor.
    pub descriptor: [u8; 32],
    /// The keyframe that created it.
    pub reference: KeyFrameId,
    /// Frames whose view it fell in when tracked (ORB-SLAM2's `mnVisible`).
    pub visible: u32,
    /// Frames that matched it (ORB-SLAM2's `mnFound`).
    pub found: u32,
    observations: Observations,
}

impl MapPoint {
    /// The keyframes that observe it, with the keypoint index in each.
    pub fn observations(&self) -> &Observations {
        &self.observations
    }
}

/// From where a map point can be matched: ORB-SLAM2's mean viewing direction and the range of
/// distances over which its descriptor stays valid (`UpdateNormalAndDepth`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointViewing {
    /// Mean of the unit vectors from the observing cameras' centres to the point, normalized.
    pub normal: Vector3<f64>,
    /// Distance at which it was seen by its reference keyframe times that keypoint's level
    /// scale, metres (the farthest it can be matched from is 1.2 times that).
    pub max_distance_m: f64,
    /// `max_distance_m` over the coarsest level's scale (the nearest is 0.8 times that).
    pub min_distance_m: f64,
}

impl PointViewing {
    /// ORB-SLAM2's `PredictScale`: the pyramid level a point `distance_m` away should be found
    /// at, for level `scales`.
    pub fn predicted_level(&self, distance_m: f64, scales: &[f32]) -> usize {
        let top = scales.len().saturating_sub(1);
        let factor = scales.get(1).map_or(1.2, |s| f64::from(*s));
        let ratio = self.max_distance_m / distance_m;
        ((ratio.ln() / factor.ln()).ceil().max(0.0) as usize).min(top)
    }
}

/// Hamming distance of two ORB descriptors, bits (popcount on 64-bit words).
pub fn hamming(a: &[u8; 32], b: &[u8; 32]) -> u32 {
    a.chunks_exact(8)
        .zip(b.chunks_exact(8))
        .map(|(x, y)| {
            let x = u64::from_le_bytes(x.try_into().unwrap_or([0; 8]));
            let y = u64::from_le_bytes(y.try_into().unwrap_or([0; 8]));
            (x ^ y).count_ones()
        })
        .sum()
}

/// Shared points above which two keyframes are covisibility neighbours (ORB-SLAM2: 15).
pub const COVISIBILITY_THRESHOLD: usize = 15;

/// Why a map operation was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum MapError {
    /// No keyframe with this id.
    #[error("no keyframe {0} in the map")]
    UnknownKeyFrame(KeyFrameId),
    /// No map point with this id.
    #[error("no map point {0} in the map")]
    UnknownPoint(MapPointId),
    /// The keypoint index is out of range for the keyframe.
    #[error("keyframe {0} has no keypoint {1}")]
    NoSuchKeypoint(KeyFrameId, usize),
}

/// The map.
#[derive(Clone, Debug, Default)]
pub struct Map {
    keyframes: IdMap<KeyFrame>,
    points: IdMap<MapPoint>,
    /// The maps of the atlas ([`atlas`]), each from its root keyframe.
    maps: Vec<MapRecord>,
    /// The next keyframe added starts a new map ([`Map::start_map`]).
    new_map_pending: bool,
    next_keyframe: KeyFrameId,
    next_point: MapPointId,
    /// The inverted file: for each word, the keyframes whose bag of words has it, oldest first.
    inverted: BTreeMap<WordId, Vec<KeyFrameId>>,
    /// Erased keyframes: their spanning-tree parent then and `erased_from_parent`, so a frame
    /// whose reference keyframe was culled still has a pose (ORB-SLAM2 keeps bad keyframes'
    /// `Tcp` for the same reason).
    erased: BTreeMap<KeyFrameId, (KeyFrameId, Se3)>,
}

impl Map {
    /// An empty map.
    pub fn new() -> Self {
        Self::default()
    }

    /// Empties the map (ORB-SLAM2's reset after a failed monocular start) but keeps counting ids
    /// from where it was, so an id handed out before never names a different keyframe or point.
    pub fn clear(&mut self) {
        *self = Self { next_keyframe: self.next_keyframe, next_point: self.next_point, ..Self::default() };
    }

    /// Adds a keyframe and returns its id.
    pub fn add_keyframe(&mut self, keyframe: KeyFrame) -> KeyFrameId {
        let id = self.next_keyframe;
        self.next_keyframe += 1;
        self.index_words(id, &keyframe.bow);
        self.keyframes.insert(id, keyframe);
        self.register_root(id);
        id
    }

    /// A keyframe.
    #[inline]
    pub fn keyframe(&self, id: KeyFrameId) -> Option<&KeyFrame> {
        self.keyframes.get(&id)
    }

    /// The current pose (`camera_from_world`) of a keyframe, or of an erased one through the
    /// parents it hung from when erased.
    pub fn keyframe_pose(&self, id: KeyFrameId) -> Option<Se3> {
        let mut relative = Se3::identity();
        let mut k = id;
        for _ in 0..=self.erased.len() {
            if let Some(kf) = self.keyframes.get(&k) {
                return Some(relative * kf.camera_from_world);
            }
            let &(parent, from_parent) = self.erased.get(&k)?;
            relative *= from_parent;
            k = parent;
        }
        None
    }

    /// A keyframe, mutably (its pose and features; observations go through the map's methods).
    pub fn keyframe_mut(&mut self, id: KeyFrameId) -> Option<&mut KeyFrame> {
        self.keyframes.get_mut(&id)
    }

    /// A map point.
    #[inline]
    pub fn point(&self, id: MapPointId) -> Option<&MapPoint> {
        self.points.get(&id)
    }

    /// Moves a map point (after bundle adjustment).
    pub fn set_position(&mut self, id: MapPointId, position: Point3<f64>) -> Result<(), MapError> {
        self.points.get_mut(&id).ok_or(MapError::UnknownPoint(id))?.position = position;
        Ok(())
    }

    /// Number of keyframes.
    pub fn keyframe_count(&self) -> usize {
        self.keyframes.len()
    }

    /// Number of map points.
    pub fn point_count(&self) -> usize {
        self.points.len()
    }

    /// Every map point id, in creation order.
    pub fn point_ids(&self) -> impl Iterator<Item = MapPointId> + use<> {
        ids::sorted_keys(&self.points).into_iter()
    }

    /// Every keyframe id, in creation order.
    pub fn keyframe_ids(&self) -> impl Iterator<Item = KeyFrameId> + use<> {
        ids::sorted_keys(&self.keyframes).into_iter()
    }
}

/// The map shared between threads.
pub type SharedMap = Arc<parking_lot::RwLock<Map>>;

/// Write access for an edit made of many steps, each of which leaves the map consistent: a map
/// the editor has to itself, or a [`SharedMap`]'s write guard, whose [`MapEdit::pause`] hands
/// the lock to a thread waiting for it (tracking, beside local mapping) and takes it back. So a
/// waiting thread waits for one step, not for the whole edit, much as ORB-SLAM2's tracking runs
/// beside local mapping's edits under per-object locks.
pub trait MapEdit {
    /// The map, for the current step.
    fn map(&mut self) -> &mut Map;

    /// Between two steps: lets a waiting thread have the map (nothing without one).
    fn pause(&mut self) {}
}

impl MapEdit for Map {
    fn map(&mut self) -> &mut Map {
        self
    }
}

impl MapEdit for parking_lot::RwLockWriteGuard<'_, Map> {
    fn map(&mut self) -> &mut Map {
        self
    }

    fn pause(&mut self) {
        parking_lot::RwLockWriteGuard::bump(self);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn keyframe(n: usize) -> KeyFrame {
        let features = (0..n)
            .map(|i| Feature { x: i as f32, y: 0.0, octave: 0, angle_deg: 0.0, stereo: None })
            .collect();
        KeyFrame::new(0, 0.0, Se3::identity(), features, vec![[0; 32]; n])
    }

    /// Three keyframes: 0 and 1 share 20 points, 1 and 2 share 16, 0 and 2 share 5.
    fn three() -> (Map, [KeyFrameId; 3], Vec<MapPointId>) {
        let mut map = Map::new();
        let ids =
            [map.add_keyframe(keyframe(60)), map.add_keyframe(keyframe(60)), map.add_keyframe(keyframe(60))];
        let mut points = Vec::new();
        let mut share = |map: &mut Map, kfs: &[KeyFrameId], n: usize, start: usize| {
            for i in 0..n {
                let p = map.add_point(Point3::origin(), [0; 32], kfs[0]).unwrap();
                for &k in kfs {
                    map.add_observation(p, k, start + i).unwrap();
                }
                points.push(p);
            }
        };
        share(&mut map, &[ids[0], ids[1]], 20, 0);
        share(&mut map, &[ids[1], ids[2]], 16, 20);
        share(&mut map, &[ids[0], ids[2]], 5, 40);
        for &k in &ids {
            map.update_connections(k).unwrap();
        }
        (map, ids, points)
    }

    #[test]
    fn covisibility_and_spanning_tree() {
        let (map, [a, b, c], _) = three();
        assert_eq!(map.keyframe(a).unwrap().weight(b), 20);
        assert_eq!(map.keyframe(b).unwrap().weight(c), 16);
        assert_eq!(map.keyframe(a).unwrap().weight(c), 5);
        assert_eq!(map.covisible(b, 5), vec![a, c]);
        // 0 and 2 share only 5 points: below the threshold, not neighbours.
        assert_eq!(map.covisible(a, 5), vec![b]);
        assert_eq!(map.keyframe(a).unwrap().parent(), None);
        assert_eq!(map.keyframe(b).unwrap().parent(), Some(a));
        assert_eq!(map.keyframe(c).unwrap().parent(), Some(b));
        assert!(map.keyframe(a).unwrap().children().contains(&b));
    }

    #[test]
    fn erasing_keeps_both_sides_consistent() {
        let (mut map, [a, b, c], points) = three();
        map.erase_point(points[0]).unwrap();
        assert_eq!(map.keyframe(a).unwrap().point(0), None);
        assert_eq!(map.keyframe(b).unwrap().point(0), None);
        assert_eq!(map.point_count(), 40);
        map.keyframe_mut(b).unwrap().camera_from_world = Se3::translation(1.0, 0.0, 0.0);
        map.erase_keyframe(b).unwrap();
        assert_eq!(map.keyframe(c).unwrap().parent(), Some(a), "the child is handed to the grandparent");
        // An erased keyframe's pose follows its parent's.
        map.keyframe_mut(a).unwrap().camera_from_world = Se3::translation(0.0, 2.0, 0.0);
        let t = map.keyframe_pose(b).unwrap().translation.vector;
        assert!((t - geometry::nalgebra::Vector3::new(1.0, 2.0, 0.0)).norm() < 1e-12, "{t:?}");
        assert_eq!(map.keyframe_pose(99), None);
        assert!(map.keyframe(a).unwrap().children().contains(&c));
        assert_eq!(map.keyframe(a).unwrap().weight(b), 0);
        assert!(map.point(points[25]).unwrap().observations().keys().all(|&k| k != b));
        map.erase_keyframe(a).unwrap();
        assert!(map.keyframe(a).is_some(), "the first keyframe anchors the map");
        assert_eq!(map.add_observation(points[1], 99, 0), Err(MapError::UnknownKeyFrame(99)));
        assert_eq!(map.add_observation(points[1], a, 999), Err(MapError::NoSuchKeypoint(a, 999)));
    }

    fn words(range: std::ops::Range<u32>) -> BowVector {
        BowVector::from_weights(range.map(|w| (w, 1.0)))
    }

    #[test]
    fn the_descriptor_is_the_most_central_observation() {
        let mut map = Map::new();
        let mut ids = Vec::new();
        // Three keyframes see the point: descriptors 0…0, one bit set, 40 bits set.
        let bits = |n: usize| -> [u8; 32] {
            let mut d = [0u8; 32];
            for b in 0..n {
                d[b / 8] |= 1 << (b % 8);
            }
            d
        };
        for d in [bits(40), bits(1), bits(0)] {
            let mut kf = keyframe(4);
            kf.descriptors = vec![d; kf.features.len()];
            ids.push(map.add_keyframe(kf));
        }
        let p = map.add_point(Point3::new(0.0, 0.0, 5.0), bits(40), ids[0]).unwrap();
        for &k in &ids {
            map.add_observation(p, k, 0).unwrap();
        }
        map.update_descriptor(p).unwrap();
        // Medians: 40 bits → 39 (to 1 bit) ; 1 bit → 1 ; 0 bits → 1: the first of the two ties.
        assert_eq!(map.point(p).unwrap().descriptor, bits(1));
        assert!(map.update_descriptor(999).is_err());
    }

    #[test]
    fn bag_of_words_queries() {
        let (mut map, [a, b, c], _) = three();
        map.set_bow(a, words(0..10), FeatureVector::default()).unwrap();
        map.set_bow(b, words(2..10), FeatureVector::default()).unwrap();
        map.set_bow(c, words(100..110), FeatureVector::default()).unwrap();
        // `a` has every word of the query, `b` 8 of 10 (not over 80 %), `c` none.
        assert_eq!(map.relocalization_candidates(&words(0..10)), vec![a]);
        assert_eq!(map.relocalization_candidates(&words(100..108)), vec![c]);
        assert!(map.relocalization_candidates(&words(500..510)).is_empty());
        // `b` is connected to `a` and `c`: no loop candidate; a far keyframe with `a`'s words is one.
        assert_eq!(map.loop_candidates(b, 0.0), Vec::<KeyFrameId>::new());
        let d = map.add_keyframe(keyframe(3).with_bow(words(0..10), FeatureVector::default()));
        assert_eq!(map.loop_candidates(b, 0.0), vec![d]);
        assert_eq!(map.loop_candidates(d, 0.5), vec![a]);
        assert_eq!(map.loop_candidates(d, 1.01), Vec::<KeyFrameId>::new());
        map.erase_keyframe(b).unwrap();
        map.set_bow(c, words(0..10), FeatureVector::default()).unwrap();
        // Equal scores, no covisibility left between them: each is its own group, in index order.
        assert_eq!(map.relocalization_candidates(&words(0..10)), vec![a, d, c]);
        map.erase_keyframe(d).unwrap();
        assert_eq!(
            map.relocalization_candidates(&words(0..10)),
            vec![a, c],
            "erased keyframes leave the index"
        );
    }

    #[test]
    fn shared_map_is_usable_from_threads() {
        let (map, [a, ..], _) = three();
        let shared: SharedMap = Arc::new(parking_lot::RwLock::new(map));
        let reader = {
            let shared = Arc::clone(&shared);
            std::thread::spawn(move || shared.read().covisible(a, 3).len())
        };
        shared.write().add_keyframe(keyframe(3));
        assert_eq!(reader.join().unwrap(), 1);
        assert_eq!(shared.read().keyframe_count(), 4);
    }
}

/// The README's example, compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
