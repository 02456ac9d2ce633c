//! The tracking loop for stereo and RGB-D frames, after ORB-SLAM2's `Tracking`: stereo
//! initialization, tracking with the constant-velocity motion model (and against the reference
//! keyframe when that fails), tracking of the local map, and the keyframe decision, creating map
//! points from close stereo keypoints.
//!
//! What ORB-SLAM2 does in its local mapping thread (triangulation between keyframes, local BA,
//! point and keyframe culling) is not here: tracking only adds keyframes and their stereo points.
//!
//! With a vocabulary ([`Tracker::with_vocabulary`]) tracking is ORB-SLAM2's: the reference
//! keyframe is matched through the bag-of-words direct index (ratio 0.7), every keyframe gets its
//! bag of words (so the map's inverted file finds it), and a lost tracker relocalizes — the
//! map's relocalization candidates, bag-of-words matches (ratio 0.75, at least 15), EPnP in
//! RANSAC on each candidate in turn (5 sets at a time), pose optimization and guided searches
//! until 50 inliers — then tracks the local map, needing 50 inliers and inserting no keyframe for
//! [`TrackerConfig::relocalization_frames`] frames. Without one, the reference keyframe is matched
//! exhaustively (ratio 0.7, rotation check) and a lost tracker only retries from its last pose.
//!
//! Two departures, both where ORB-SLAM2 would lose the frame: when the motion model and the
//! optimization from the last pose both fail (a turn of tens of degrees between two frames),
//! relocalization's RANSAC search runs on the reference keyframe alone before the frame is
//! called lost; and for 10 frames after a loss the same search on the keyframe tracking was lost
//! from follows a failed relocalization, so that bad images on a first pass through a street
//! (nothing else maps it) are resumed from, without relocalization's probation on keyframes.
//!
//! One more where no motion is known (the reference keyframe's step: after a map starts or a
//! relocalization, or when the prediction failed): the pose optimized from the last one is
//! weighed against a second rigid motion among the matches it leaves unexplained, and the one
//! whose own matches cover more of the image is taken (the `rival` module;
//! [`Tracker::rival_motions`], [`TrackerConfig::weigh_rival_motions`]), so that traffic keeping
//! pace with the camera is not taken for the world.
//!
//! Two more, from ORB-SLAM3, so that a loss never ends in a confident wrong pose nor lasts for
//! good: a relocalization gives no pose until the frames after it confirm it
//! ([`TrackerConfig::confirm_relocalization`], [`TrackingState::Relocalizing`]) and searches only
//! the map tracking was lost in; and a tracker lost for [`TrackerConfig::new_map_after`] frames
//! starts a new map of the atlas ([`map::atlas`]) from the next frame with enough stereo points
//! (monocular: from the next two views that reconstruct), which loop closing later merges with
//! the others where the route meets them. The counts ORB-SLAM2's rules read (keyframes in the
//! map) are those of the map being tracked. Each is off at
//! ORB-SLAM2's setting (1 and 0), as the rival motion is at `false`.
//!
//! Known limits (tests pin what works): without local mapping, keyframes are
//! inserted almost every frame and the points of a keyframe keep the noise of its single stereo
//! measurement; on the first 150 frames of the built-in route (two turns) the ATE is 0.28 % of
//! the path (`tests/track_sequence.rs`).

use std::sync::Arc;
use std::time::{Duration, Instant};

use bundle_adjust::pose::{Observation, optimize_pose};
use geometry::nalgebra::{Point3, Vector2};
use geometry::pnp::{Correspondence, PnpRansac, RansacParams};
use geometry::two_view::TwoViewConfig;
use geometry::{Se3, se3_exp, se3_log};
use map::bow::BowEncoder;
use map::{Feature, IdMap, IdSet, KeyFrame, KeyFrameId, Map, MapPointId, SharedMap};
use orb_features::matching::TH_HIGH;
use parking_lot::{RwLockReadGuard, RwLockWriteGuard};

use crate::frame::Frame;
use crate::mapping_status::MappingStatus;
use crate::monocular::{Initializer, MIN_INITIAL_MATCHES};
use crate::rival::rival_motion;
use crate::search::{ProjectedPoint, SearchParams, search_by_bow, search_by_projection};

/// Tracking state after a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrackingState {
    /// No map yet: the first usable stereo frame starts it.
    NotInitialized,
    /// The frame was tracked.
    Ok,
    /// The frame could not be tracked.
    Lost,
    /// A relocalization placed the frame, and the frames after it have not confirmed the place
    /// yet ([`TrackerConfig::confirm_relocalization`]): no pose is given. Once confirmed, the
    /// frames held so come back in [`TrackResult::confirmed`].
    Relocalizing,
}

/// A frame held by a relocalization's probation, confirmed by the frames after it: where it
/// was placed, relative to its reference keyframe (which moves with the map).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConfirmedFrame {
    /// Sequence index of the frame.
    pub index: usize,
    /// Its reference keyframe.
    pub reference: KeyFrameId,
    /// `frame_from_reference`.
    pub frame_from_reference: Se3,
}

/// What happened to one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackResult {
    /// The state after it.
    pub state: TrackingState,
    /// Its pose, `camera_from_world`, when tracked.
    pub camera_from_world: Option<Se3>,
    /// Map points it tracked (inliers of the last pose optimization).
    pub tracked_points: usize,
    /// Whether it became a keyframe.
    pub new_keyframe: bool,
    /// Time spent waiting for the shared map before tracking could start (local mapping or loop
    /// correction held it); part of the frame's tracking time.
    pub map_wait: Duration,
    /// Earlier frames, held by a relocalization's probation ([`TrackingState::Relocalizing`]),
    /// that this frame confirmed: their poses now stand.
    pub confirmed: Vec<ConfirmedFrame>,
}

impl TrackResult {
    /// A frame that got no pose, with the state after it.
    fn unplaced(state: TrackingState) -> Self {
        Self {
            state,
            camera_from_world: None,
            tracked_points: 0,
            new_keyframe: false,
            map_wait: Duration::ZERO,
            confirmed: Vec::new(),
        }
    }

    /// A frame that started a map at `pose` as its first keyframe (or, monocular, its second),
    /// tracking `tracked` of its points.
    fn map_started(pose: Se3, tracked: usize) -> Self {
        Self {
            state: TrackingState::Ok,
            camera_from_world: Some(pose),
            tracked_points: tracked,
            new_keyframe: true,
            map_wait: Duration::ZERO,
            confirmed: Vec::new(),
        }
    }
}

/// Thresholds of the tracker (ORB-SLAM2's values by default).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerConfig {
    /// Stereo points a first frame needs to start the map (ORB-SLAM2: 500).
    pub min_initial_points: usize,
    /// Matches below which the motion-model search is retried with a window twice as wide, and
    /// below which it then gives way to the reference keyframe (ORB-SLAM2: 20).
    pub min_motion_matches: usize,
    /// Inliers a tracked frame needs (ORB-SLAM2: 30 after the local map).
    pub min_inliers: usize,
    /// Frames after a relocalization during which the local map needs 50 inliers and no
    /// keyframe is inserted (ORB-SLAM2: the camera rate in frames per second; 10 for KITTI).
    pub relocalization_frames: usize,
    /// ORB-SLAM2's localization mode: track against the map (and relocalize in it) without
    /// adding keyframes or points to it.
    pub localization_only: bool,
    /// Frames a relocalization must be tracked for — itself and the ones after it, each with the
    /// local map's 50 inliers — before its pose is given ([`TrackingState::Relocalizing`]
    /// meanwhile, no keyframe made); when one of them fails the relocalization is refused and
    /// tracking is lost again from the frame before the loss. Not in ORB-SLAM2 (1 gives its
    /// behaviour: a relocalization is accepted at once).
    pub confirm_relocalization: usize,
    /// Frames lost, relocalization failing, after which the next frame with enough stereo
    /// points starts a new map beside the old ones ([`map::atlas`]), which place recognition can
    /// later merge with them; 0 stays lost until a relocalization, as ORB-SLAM2 does. A
    /// monocular tracker offers the frames from then on to a new two-view start instead (and
    /// stops relocalizing). Never in [`TrackerConfig::localization_only`].
    pub new_map_after: usize,
    /// Where no motion predicts the pose (the reference keyframe's step), weigh the pose
    /// optimized from the last one against a second rigid motion among the matches it leaves
    /// unexplained and take the one whose own matches cover more of the image (the `rival`
    /// module: traffic that keeps pace with the camera). Not in ORB-SLAM2 (`false`).
    pub weigh_rival_motions: bool,
    /// Frames have no depth: the map starts from two views ([`crate::monocular`]), the
    /// motion-model search window is 15 px (not 7), a keyframe is inserted below 90 % of the
    /// reference keyframe's points (not 75 %), and a tracker lost while the map has at most five
    /// keyframes starts over, as ORB-SLAM2's monocular tracking does.
    pub monocular: bool,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            min_initial_points: 500,
            min_motion_matches: 20,
            min_inliers: 30,
            relocalization_frames: 10,
            confirm_relocalization: 3,
            new_map_after: 3,
            weigh_rival_motions: true,
            localization_only: false,
            monocular: false,
        }
    }
}

impl TrackerConfig {
    /// ORB-SLAM2's monocular tracker.
    pub fn monocular() -> Self {
        Self { monocular: true, ..Self::default() }
    }
}

/// Inliers of the pose a frame needs from the motion model or the reference keyframe, before
/// the local map (ORB-SLAM2: 10; the local map then needs [`TrackerConfig::min_inliers`]).
pub const MIN_POSE_INLIERS: usize = 10;

/// Frames after the last tracked one within which [`Tracker::resume`] still searches the
/// reference keyframe (1 s at KITTI's 10 Hz).
const RESUME_FRAMES: usize = 10;

/// RANSAC of the search on the reference keyframe (when the motion model and the optimization
/// from the last pose both fail, and in [`Tracker::resume`]): relocalization's, expecting 30 %
/// inliers rather than 50 % (the frame is known to be near the keyframe, and the 50 inliers the
/// search then needs, and the local map after it, still stand between a wrong pose and the
/// trajectory).
const REFERENCE_RANSAC: RansacParams =
    RansacParams { probability: 0.99, min_inliers: 10, max_iterations: 300, epsilon: 0.3 };

/// A relocalization the frames after it have not confirmed yet.
struct Probation {
    /// The last tracked frame before the loss, with its matches: where tracking goes on from
    /// when the relocalization is refused.
    before: Option<(Frame, Vec<(usize, MapPointId)>)>,
    /// The frames placed since, the relocalized one first, awaiting confirmation.
    held: Vec<ConfirmedFrame>,
}

/// Keyframes up to which a lost monocular map is thrown away and started again (ORB-SLAM2: 5).
pub const RESET_KEYFRAMES: usize = 5;

/// Tracks frames against a map it builds.
///
/// The map is shared ([`SharedMap`]) so that local mapping can run beside tracking on its own
/// thread; [`Tracker::track`] holds its write lock for the frame's whole tracking (a few
/// milliseconds) and works on it as plain data meanwhile.
pub struct Tracker {
    config: TrackerConfig,
    /// The shared map; empty in `map` outside [`Tracker::track`].
    shared: SharedMap,
    /// The map while a frame is tracked (taken out of `shared`, whose lock is held meanwhile).
    map: Map,
    state: TrackingState,
    /// The last tracked frame's `(keypoint, map point)` inlier matches, with its pose.
    last: Option<(Frame, Vec<(usize, MapPointId)>)>,
    /// Motion between the last two tracked frames, `current_from_previous`, with the number of
    /// camera frames it spans (1 unless frames were dropped between them).
    velocity: Option<(Se3, f64)>,
    reference: Option<KeyFrameId>,
    /// The last frame's pose relative to its reference keyframe, `last_from_reference`: local
    /// mapping may move the keyframe, and the last frame moves with it.
    last_relative: Option<(KeyFrameId, Se3)>,
    vocabulary: Option<Arc<dyn BowEncoder>>,
    /// Sequence index of the last relocalized frame.
    last_relocalization: Option<usize>,
    relocalizations: usize,
    /// The relocalization on probation, when there is one.
    probation: Option<Probation>,
    /// Sequence index of the first frame lost since the last tracked one.
    lost_since: Option<usize>,
    /// The velocity tracking had when it was lost (for where a new map starts).
    velocity_at_loss: Option<(Se3, f64)>,
    /// Maps started after the first.
    maps_started: usize,
    refused_relocalizations: usize,
    /// Frames whose pose a second motion among their matches gave ([`rival_motion`]).
    rival_motions: usize,
    /// The monocular start, while the map (or, after a loss, a new map) has none.
    initializer: Initializer,
    resets: usize,
    /// Local mapping's state when it runs on its own thread; `None`: lock-step (always idle).
    mapping: Option<MappingStatus>,
    /// Sequence index of the frame that became the last keyframe.
    last_keyframe_frame: Option<usize>,
}

impl Tracker {
    /// A tracker with an empty map.
    pub fn new(config: TrackerConfig) -> Self {
        Self {
            config,
            shared: Arc::new(parking_lot::RwLock::new(Map::new())),
            map: Map::new(),
            state: TrackingState::NotInitialized,
            last: None,
            velocity: None,
            reference: None,
            last_relative: None,
            vocabulary: None,
            last_relocalization: None,
            relocalizations: 0,
            probation: None,
            lost_since: None,
            velocity_at_loss: None,
            maps_started: 0,
            refused_relocalizations: 0,
            rival_motions: 0,
            initializer: Initializer::new(TwoViewConfig::default()),
            resets: 0,
            mapping: None,
            last_keyframe_frame: None,
        }
    }

    /// The same tracker deciding keyframes as ORB-SLAM2's does beside a local mapping thread
    /// whose state `status` reports: while mapping is busy, a keyframe needs
    /// [`TrackerConfig::relocalization_frames`] frames since the last one or weak stereo tracking
    /// (ORB-SLAM2's c1a, c1c), interrupts the running local BA, and is inserted only for stereo /
    /// RGB-D with fewer than 3 keyframes waiting. Whoever hands keyframes to the mapping thread
    /// calls [`MappingStatus::queued`] for each.
    pub fn with_mapping_status(mut self, status: MappingStatus) -> Self {
        self.mapping = Some(status);
        self
    }

    /// The same tracker starting from `map` (a loaded map file) instead of an empty one: with
    /// keyframes in it, the first frames are relocalized in it (which needs a vocabulary, the
    /// one the map's bags of words came from), so a run can start anywhere on the map.
    pub fn with_map(mut self, map: Map) -> Self {
        if map.keyframe_count() > 0 {
            self.state = TrackingState::Lost;
        }
        self.shared = Arc::new(parking_lot::RwLock::new(map));
        self
    }

    /// The same tracker using `vocabulary` for bag-of-words matching, keyframe indexing and
    /// relocalization.
    pub fn with_vocabulary(mut self, vocabulary: Arc<dyn BowEncoder>) -> Self {
        self.vocabulary = Some(vocabulary);
        self
    }

    /// The last tracked frame's reference keyframe and its pose relative to it,
    /// `frame_from_reference` (ORB-SLAM2 keeps this per frame to write the final trajectory:
    /// keyframes move after tracking — local BA, loop correction — and frames move with them).
    pub fn last_reference(&self) -> Option<(KeyFrameId, Se3)> {
        self.last_relative
    }

    /// The last tracked frame's keypoints that tracking matched to map points: `(x, y)` in
    /// level-0 pixels of the left (or only) image, and the point (empty when the last frame was
    /// lost). For viewers: what a frame tracked, drawn over its image.
    pub fn last_matches(&self) -> Vec<([f32; 2], MapPointId)> {
        let Some((frame, matches)) = &self.last else { return Vec::new() };
        if frame.camera_from_world.is_none() {
            return Vec::new();
        }
        matches
            .iter()
            .filter_map(|&(f, p)| frame.features.keypoints.get(f).map(|k| ([k.x, k.y], p)))
            .collect()
    }

    /// How many times the tracker found its place again after being lost (relocalized, or resumed
    /// from the keyframe it was lost from).
    pub fn relocalizations(&self) -> usize {
        self.relocalizations
    }

    /// How many maps were started after the first ([`TrackerConfig::new_map_after`]).
    pub fn maps_started(&self) -> usize {
        self.maps_started
    }

    /// How many relocalizations the frames after them did not confirm
    /// ([`TrackerConfig::confirm_relocalization`]).
    pub fn refused_relocalizations(&self) -> usize {
        self.refused_relocalizations
    }

    /// How many frames took the pose of a second rigid motion among their matches, which covered
    /// more of the image than the motion predicted from the last pose (traffic that keeps pace
    /// with the camera; see the `rival` module).
    pub fn rival_motions(&self) -> usize {
        self.rival_motions
    }

    /// How many times a monocular map was thrown away (lost within its first
    /// [`RESET_KEYFRAMES`] keyframes, or a start whose map came out too thin): poses given to
    /// frames before a reset are in a world that no longer exists.
    pub fn resets(&self) -> usize {
        self.resets
    }

    /// Computes the frame's bag of words once, when there is a vocabulary.
    fn compute_bow(&self, frame: &mut Frame) {
        if frame.bow.is_none()
            && let Some(v) = &self.vocabulary
        {
            frame.bow = Some(v.encode(&frame.features.descriptors));
        }
    }

    /// The map built so far (a read lock: hold it briefly).
    pub fn map(&self) -> RwLockReadGuard<'_, Map> {
        self.shared.read()
    }

    /// The map, for local mapping to refine between frames (a write lock).
    pub fn map_mut(&self) -> RwLockWriteGuard<'_, Map> {
        self.shared.write()
    }

    /// The shared map, for a local mapping thread.
    pub fn shared_map(&self) -> SharedMap {
        Arc::clone(&self.shared)
    }

    /// The reference keyframe: the newest keyframe after an insertion, else the one sharing most
    /// points with the last tracked frame.
    pub fn reference_keyframe(&self) -> Option<KeyFrameId> {
        self.reference
    }

    /// The state after the last frame.
    pub fn state(&self) -> TrackingState {
        self.state
    }

    /// Makes `frame` a keyframe and creates map points from its stereo keypoints that observe none
    /// yet: every close one, and far ones while there are fewer than 100 (ORB-SLAM2's rule), or
    /// all of them for the first keyframe (`all`).
    fn insert_keyframe(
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

    /// Points to search for: each with the octave and angle of a keypoint that saw it.
    fn projected(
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
    fn search_and_optimize(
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
    fn search_pairs(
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
    fn optimize_matches(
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

    /// Tracks one frame and returns what happened.
    pub fn track(&mut self, frame: Frame) -> TrackResult {
        let shared = Arc::clone(&self.shared);
        let asked = Instant::now();
        let mut guard = shared.write();
        let map_wait = asked.elapsed();
        self.map = std::mem::take(&mut *guard);
        let result = self.track_locked(frame);
        *guard = std::mem::take(&mut self.map);
        TrackResult { map_wait, ..result }
    }

    fn track_locked(&mut self, mut frame: Frame) -> TrackResult {
        if self.state == TrackingState::NotInitialized && self.config.monocular {
            return self.initialize_monocular(frame);
        }
        if self.state == TrackingState::NotInitialized {
            return self.start_map(frame, Se3::identity());
        }
        // The last tracked frame (none yet in a loaded map: then only relocalization can start).
        let mut last = self.last.take();
        if let Some((last_frame, _)) = last.as_mut()
            && let Some((kf, relative)) = self.last_relative
            && let Some(reference) = self.map.keyframe(kf)
        {
            let mut pose = relative * reference.camera_from_world;
            pose.rotation.renormalize();
            last_frame.camera_from_world = Some(pose);
        }
        let last_pose = last.as_ref().and_then(|(f, _)| f.camera_from_world).unwrap_or_else(Se3::identity);

        let relocalizing = self.state == TrackingState::Lost && self.vocabulary.is_some();
        let mut resumed = false;
        let found = match &last {
            _ if relocalizing => self.relocalize(&mut frame).or_else(|| {
                let found = self.resume(&frame, last.as_ref());
                resumed = found.is_some();
                found
            }),
            Some((last_frame, last_matches)) => {
                self.track_from_last(&mut frame, last_frame, last_matches, last_pose)
            }
            None => None,
        };
        let Some((mut pose, mut inliers)) = found else {
            if self.starts_new_map(&frame) {
                self.last = last;
                if self.config.monocular {
                    return self.begin_monocular_map(frame);
                }
                let pose = self.dead_reckoned(&frame);
                return self.start_map(frame, pose);
            }
            return self.lost(frame.index, last);
        };
        if relocalizing {
            // A resumption is not held to relocalization's probation (50 inliers, no keyframe for
            // a while): it is placed where tracking was lost, and on a first pass the car must
            // make keyframes to stay tracked.
            self.last_relocalization = Some(frame.index).filter(|_| !resumed);
            if resumed || self.config.confirm_relocalization <= 1 {
                self.relocalizations += 1;
            } else {
                self.probation = Some(Probation { before: last.clone(), held: Vec::new() });
            }
        }
        let recently_relocalized =
            self.last_relocalization.is_some_and(|r| frame.index < r + self.config.relocalization_frames);

        // 3. Local map (ORB-SLAM2's `UpdateLocalKeyFrames`): every keyframe that sees a tracked
        //    point, most shared points first; then, while there are at most 80, for each of them
        //    its best covisible keyframe not in yet, one child and its parent in the spanning tree.
        let local = self.local_keyframes(&inliers);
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
        let (local_pose, local_inliers) =
            self.search_and_optimize(&frame, pose, &points, &ids, local_params, &inliers);
        let min_inliers = if recently_relocalized { 50 } else { self.config.min_inliers };
        if local_inliers.len() < min_inliers {
            return self.lost(frame.index, last);
        }
        pose = local_pose;
        inliers = local_inliers;
        frame.camera_from_world = Some(pose);
        self.count_sightings(&frame, &pose, &ids, &inliers);
        self.reference = self.best_keyframe(&inliers).or(self.reference);
        // Renormalized: the velocity feeds back into the next pose, so rounding in the quaternion
        // norm would otherwise grow geometrically from frame to frame (≈ 2.4× per frame).
        let mut velocity = pose * last_pose.inverse();
        velocity.rotation.renormalize();
        // After a relocalization the last frame is the one before the loss: no velocity (a
        // resumption spans the loss with the velocity it came back with).
        self.velocity = last
            .as_ref()
            .filter(|_| !relocalizing || resumed)
            .map(|(last_frame, _)| (velocity, frame.index as f64 - last_frame.index as f64));

        // 4. Keyframe decision (ORB-SLAM2's stereo criteria; local mapping is always idle here).
        let mut tracked = vec![false; frame.len()];
        for &(i, _) in &inliers {
            tracked[i] = true;
        }
        let (mut tracked_close, mut untracked_close) = (0, 0);
        for (i, &tracked) in tracked.iter().enumerate() {
            if frame.is_close(i) {
                if tracked { tracked_close += 1 } else { untracked_close += 1 }
            }
        }
        let need_close = tracked_close < 100 && untracked_close > 70;
        // ORB-SLAM2 counts the reference keyframe's points with ≥ 3 observations (2 while the map
        // has at most two keyframes), a stereo observation counting twice.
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
        // ORB-SLAM2 inserts when (c1a: max frames passed ∨ c1b: local mapping idle ∨ c1c: weak
        // tracking) ∧ c2. In lock-step local mapping is always idle, so c1 holds. No keyframe
        // right after a relocalization (once the map has more than that many).
        let blocked = (recently_relocalized && keyframes > self.config.relocalization_frames)
            || self.probation.is_some();
        let c2 = (n < reference_matches as f64 * ratio || need_close) && n > 15.0;
        let wanted = c2 && !blocked && !self.config.localization_only;
        let new_keyframe =
            wanted && self.mapping_accepts(frame.index, n < reference_matches as f64 * 0.25 || need_close);
        if new_keyframe {
            self.compute_bow(&mut frame);
            self.insert_keyframe(&frame, pose, &inliers, false);
        }
        let tracked_points = inliers.len();
        self.last_relative = self
            .reference
            .and_then(|r| self.map.keyframe(r).map(|kf| (r, pose * kf.camera_from_world.inverse())));
        let index = frame.index;
        self.last = Some((frame, inliers));
        self.state = TrackingState::Ok;
        let mut confirmed = Vec::new();
        if let Some(probation) = self.probation.as_mut() {
            if probation.held.len() + 1 < self.config.confirm_relocalization {
                if let Some((reference, frame_from_reference)) = self.last_relative {
                    probation.held.push(ConfirmedFrame { index, reference, frame_from_reference });
                }
                self.state = TrackingState::Relocalizing;
            } else {
                confirmed = std::mem::take(&mut probation.held);
                self.probation = None;
                self.relocalizations += 1;
            }
        }
        let placed = self.state == TrackingState::Ok;
        if placed {
            self.lost_since = None;
        }
        TrackResult {
            state: self.state,
            camera_from_world: placed.then_some(pose),
            tracked_points,
            new_keyframe,
            map_wait: Duration::ZERO,
            confirmed,
        }
    }

    /// ORB-SLAM2's stereo / RGB-D start: a frame with at least
    /// [`TrackerConfig::min_initial_points`] stereo points becomes the first keyframe of a map, at
    /// `pose`, with a point for each of them. The run's first map starts at the identity; a new
    /// map after a loss ([`TrackerConfig::new_map_after`]) where the motion before the loss puts it.
    fn start_map(&mut self, mut frame: Frame, pose: Se3) -> TrackResult {
        let stereo_points = frame.stereo.iter().flatten().count();
        if stereo_points < self.config.min_initial_points {
            return TrackResult::unplaced(self.state);
        }
        if self.map.keyframe_count() > 0 {
            self.map.start_map();
            self.maps_started += 1;
        }
        self.compute_bow(&mut frame);
        self.insert_keyframe(&frame, pose, &[], true);
        let id = self.reference.unwrap_or(0);
        self.last_relative = Some((id, Se3::identity()));
        let matched: Vec<(usize, MapPointId)> =
            self.map.keyframe(id).map(|k| k.points().collect()).unwrap_or_default();
        frame.camera_from_world = Some(pose);
        let tracked = matched.len();
        self.last = Some((frame, matched));
        self.state = TrackingState::Ok;
        (self.velocity, self.lost_since, self.probation, self.last_relocalization) = (None, None, None, None);
        TrackResult::map_started(pose, tracked)
    }

    /// Where a new map after a loss starts: the last tracked pose moved on by the velocity it had,
    /// over the frames since (the last pose itself without one).
    fn dead_reckoned(&self, frame: &Frame) -> Se3 {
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

    /// Keyframes of the map tracking is in (the reference keyframe's, [`Map::keyframes_in_map_of`]):
    /// the counts ORB-SLAM2's rules read are those of the map being tracked, not of the atlas.
    fn active_keyframes(&self) -> usize {
        self.reference.map_or(self.map.keyframe_count(), |r| self.map.keyframes_in_map_of(r))
    }

    /// ORB-SLAM2's c1 and its answer to a busy local mapping, for a frame whose c2 holds:
    /// `weak` is its c1c (few inliers or close points wanted; stereo / RGB-D only).
    fn mapping_accepts(&self, frame_index: usize, weak: bool) -> bool {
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

    /// The constant-velocity prediction from the last tracked frame: its tracked points searched
    /// in a window of 7 (then 14) × scale (15, then 30, monocular) around where `velocity`
    /// (`current_from_previous` over `dt` camera frames) puts them; with at least 20 matches,
    /// the optimized pose and its inliers.
    fn motion_model(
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

    /// Lost for at most [`RESUME_FRAMES`] frames and not relocalized (the frames since are new
    /// ground, which no other keyframe knows yet: bad images on a first pass): relocalization's
    /// search on the reference keyframe tracking was lost from, with [`REFERENCE_RANSAC`]. Not
    /// in ORB-SLAM2, which waits for a relocalization and, on a first pass, stays lost.
    fn resume(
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

    /// Steps 1 and 2 of tracking: the motion model from the last frame, else the reference
    /// keyframe; `None` when neither gives enough matches.
    fn track_from_last(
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

    /// ORB-SLAM2's visible / found counters: every local point in view of the tracked frame was
    /// visible, the inliers were found.
    fn count_sightings(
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

    /// The local keyframes of a frame with these matches, as ORB-SLAM2's
    /// `UpdateLocalKeyFrames`: all that observe a matched point (most shared first), then, until
    /// there are more than 80, one new neighbour of each — its best covisible keyframe not in
    /// yet, one child, its parent.
    fn local_keyframes(&self, inliers: &[(usize, MapPointId)]) -> Vec<KeyFrameId> {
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
    fn shared_points(&self, inliers: &[(usize, MapPointId)]) -> IdMap<usize> {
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
    fn best_keyframe(&self, inliers: &[(usize, MapPointId)]) -> Option<KeyFrameId> {
        self.shared_points(inliers)
            .into_iter()
            .max_by_key(|&(k, c)| (c, std::cmp::Reverse(k)))
            .map(|(k, _)| k)
    }

    /// ORB-SLAM2's `TrackReferenceKeyFrame`; the flag says the pose came from a second motion
    /// ([`rival_motion`]).
    fn track_reference_keyframe(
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
    fn optimize_with_rival(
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

    /// ORB-SLAM2's `Relocalization`: candidates from the inverted file, bag-of-words matches,
    /// EPnP RANSAC on each candidate in turn, then pose optimization and guided searches in the
    /// candidate's points until 50 inliers.
    fn relocalize(&self, frame: &mut Frame) -> Option<(Se3, Vec<(usize, MapPointId)>)> {
        self.compute_bow(frame);
        let mut candidates = self.map.relocalization_candidates(&frame.bow.as_ref()?.0);
        // Within the map tracking was lost in (ORB-SLAM3's too): another map is joined only by
        // a merge, which loop closing verifies.
        if let Some(active) = self.reference.and_then(|r| self.map.map_of(r)) {
            candidates.retain(|&k| self.map.map_of(k) == Some(active));
        }
        self.place_among(frame, &candidates, RansacParams::default())
    }

    /// Relocalization's search on the given keyframes: bag-of-words matches with each (at least
    /// 15), EPnP RANSAC on each in turn, pose optimization and guided searches in the keyframe's
    /// points; the first pose with 50 inliers. Needs the frame's bag of words.
    fn place_among(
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
                .filter_map(|&(i, p)| {
                    let kp = &frame.features.keypoints[i];
                    let s = f64::from(frame.scales[kp.octave as usize]);
                    self.map.point(p).map(|mp| Correspondence {
                        point_in_world: mp.position,
                        pixel: Vector2::new(f64::from(kp.x), f64::from(kp.y)),
                        max_error2: 5.991 * s * s,
                    })
                })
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
    fn search_keyframe(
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

    /// ORB-SLAM2's monocular start: the [`Initializer`] finds two views that reconstruct, a
    /// bundle adjustment of 20 iterations refines them, the reconstruction is scaled to a median
    /// depth of 1 in the first view, and the two views become a map's first two keyframes with
    /// the triangulated matches as points. A pair with fewer than 100 points (or a median depth
    /// that is not positive) is refused: the run's first map starts over, a later one waits for
    /// the next pair. The run's first map starts at the identity; a new map after a loss
    /// ([`TrackerConfig::new_map_after`]) starts where the motion before the loss puts its first
    /// view, at the scale that motion gives the pair's baseline when it is known.
    fn initialize_monocular(&mut self, mut frame: Frame) -> TrackResult {
        let waiting = TrackResult::unplaced(TrackingState::NotInitialized);
        if self.config.localization_only {
            return waiting;
        }
        let Some(mut start) = self.initializer.push(&frame) else { return waiting };
        start.refine(&frame, 20);
        let median = start.median_depth().unwrap_or(-1.0);
        let new_map = self.map.keyframe_count() > 0;
        if median <= 0.0 || start.points.len() < MIN_INITIAL_MATCHES {
            if new_map {
                self.initializer.reset();
            } else {
                self.reset();
            }
            return waiting;
        }
        let (origin, scale) = if new_map {
            let origin = self.dead_reckoned(&start.initial);
            let baseline = start.second_from_first.translation.vector.norm();
            let travelled =
                self.dead_reckoned(&frame).inverse().translation.vector - origin.inverse().translation.vector;
            let scale = if self.velocity_at_loss.is_some() && baseline > 0.0 && travelled.norm() > 0.0 {
                travelled.norm() / baseline
            } else {
                1.0 / median
            };
            self.map.start_map();
            self.maps_started += 1;
            (origin, scale)
        } else {
            (Se3::identity(), 1.0 / median)
        };
        self.compute_bow(&mut start.initial);
        self.compute_bow(&mut frame);
        let mut second_from_first = start.second_from_first;
        second_from_first.translation.vector *= scale;
        let pose = second_from_first * origin;
        let first = self.insert_keyframe(&start.initial, origin, &[], false);
        let second = self.insert_keyframe(&frame, pose, &[], false);
        let world_from_first = origin.inverse();
        for &(i, j, position) in &start.points {
            let descriptor = start.initial.features.descriptors[i];
            let position = world_from_first * Point3::from(position.coords * scale);
            let Ok(point) = self.map.add_point(position, descriptor, first) else { continue };
            let _ = self.map.add_observation(point, first, i);
            let _ = self.map.add_observation(point, second, j);
        }
        let _ = self.map.update_connections(first);
        let _ = self.map.update_connections(second);
        let matched: Vec<(usize, MapPointId)> =
            self.map.keyframe(second).map(|k| k.points().collect()).unwrap_or_default();
        let tracked = matched.len();
        frame.camera_from_world = Some(pose);
        self.last = Some((frame, matched));
        self.last_relative = Some((second, Se3::identity()));
        self.reference = Some(second);
        self.state = TrackingState::Ok;
        (self.velocity, self.lost_since, self.probation, self.last_relocalization) = (None, None, None, None);
        TrackResult::map_started(pose, tracked)
    }

    /// A monocular tracker lost for [`TrackerConfig::new_map_after`] frames: the map is kept and
    /// the next two views that reconstruct start a new one ([`Self::initialize_monocular`]),
    /// `frame` being the first offered.
    fn begin_monocular_map(&mut self, frame: Frame) -> TrackResult {
        self.initializer.reset();
        self.state = TrackingState::NotInitialized;
        self.initialize_monocular(frame)
    }

    /// Throws the map away and waits for a new monocular start.
    fn reset(&mut self) {
        self.map.clear();
        self.initializer.reset();
        self.state = TrackingState::NotInitialized;
        self.last = None;
        self.velocity = None;
        self.reference = None;
        self.last_relative = None;
        self.last_relocalization = None;
        self.probation = None;
        self.lost_since = None;
        self.resets += 1;
    }

    /// Whether `frame`, which tracking and relocalization could not place, starts a new map
    /// ([`TrackerConfig::new_map_after`]). Not while a relocalization is on probation: that one
    /// is refused first, and a new map starts from the last pose before the loss.
    fn starts_new_map(&self, frame: &Frame) -> bool {
        let n = self.config.new_map_after;
        n > 0
            && self.probation.is_none()
            && !self.config.localization_only
            && self.lost_since.is_some_and(|since| frame.index >= since + n)
    }

    fn lost(&mut self, index: usize, last: Option<(Frame, Vec<(usize, MapPointId)>)>) -> TrackResult {
        if self.lost_since.is_none() {
            self.lost_since = Some(index);
            self.velocity_at_loss = self.velocity;
        }
        // Keep the last good frame so that tracking can resume from it; its velocity goes (kept,
        // it resumed wrongly after long gaps in real-time runs at 20–30 Hz). A relocalization
        // on probation is refused: the last good frame is the one before the loss.
        self.last = match self.probation.take() {
            Some(probation) => {
                self.refused_relocalizations += 1;
                probation.before
            }
            None => last,
        };
        self.velocity = None;
        self.state = TrackingState::Lost;
        if self.config.monocular && self.map.keyframe_count() <= RESET_KEYFRAMES {
            self.reset();
        }
        TrackResult::unplaced(self.state)
    }
}
