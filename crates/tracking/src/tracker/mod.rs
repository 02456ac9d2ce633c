//! The tracking loop, after ORB-SLAM2's `Tracking`: [`Tracker::track`] places each frame in the
//! map it builds, in ORB-SLAM2's steps, each in its own module:
//!
//! - a map's start (`new_map`): stereo / RGB-D from one frame with enough stereo points,
//!   monocular from two views that reconstruct ([`crate::monocular`]); after a loss, a new map
//!   of the atlas ([`map::atlas`]);
//! - steps 1–2 (`motion_model`, `reference`): the constant-velocity motion model from the last
//!   frame, else the reference keyframe by bag-of-words matches (exhaustive matching without a
//!   vocabulary), else relocalization's RANSAC search on the reference keyframe;
//! - step 3 (`local_map`): the local keyframes' points searched in the frame and the pose
//!   optimized on all of them (`matches`: the search and the motion-only BA every step uses);
//! - step 4 (`keyframe`): ORB-SLAM2's keyframe decision, and the keyframe with its stereo points;
//! - when lost (`relocalization`): ORB-SLAM2's relocalization — the map's candidates,
//!   bag-of-words matches (ratio 0.75, at least 15), EPnP in RANSAC on each in turn, guided
//!   searches to 50 inliers — then 50 local-map inliers and no keyframe for
//!   [`TrackerConfig::relocalization_frames`] frames; without a vocabulary a lost tracker only
//!   retries from its last pose.
//!
//! Where it departs from ORB-SLAM2, each off at ORB-SLAM2's setting ([`TrackerConfig`]):
//! - where ORB-SLAM2 would lose the frame: when the motion model and the optimization from the
//!   last pose both fail (a turn of tens of degrees between two frames), relocalization's RANSAC
//!   search on the reference keyframe alone; and for 10 frames after a loss the same search on
//!   the keyframe tracking was lost from after a failed relocalization, so that bad images on a
//!   first pass through a street (nothing else maps it) are resumed from;
//! - where no motion is known (the reference keyframe's step), the pose optimized from the last
//!   one is weighed against a second rigid motion among the matches it leaves unexplained, and
//!   the one whose own matches cover more of the image is taken (`rival`;
//!   [`Tracker::rival_motions`], [`TrackerConfig::weigh_rival_motions`]): traffic keeping pace
//!   with the camera is not taken for the world;
//! - from ORB-SLAM3, so that a loss never ends in a confident wrong pose nor lasts for good: a
//!   relocalization gives no pose until the frames after it confirm it
//!   ([`TrackerConfig::confirm_relocalization`], [`TrackingState::Relocalizing`]) and searches
//!   only the map tracking was lost in; a tracker lost for [`TrackerConfig::new_map_after`]
//!   frames starts a new map, which loop closing later merges with the others where the route
//!   meets them. The counts ORB-SLAM2's rules read (keyframes in the map) are those of the map
//!   being tracked.
//!
//! Local mapping (triangulation between keyframes, local BA, culling) is the `mapping` crate's:
//! without it, tracking alone inserts a keyframe almost every frame, each point keeping the noise
//! of its single stereo measurement (`tests/track_sequence.rs` pins its drift).

use std::sync::Arc;
use std::time::{Duration, Instant};

use geometry::Se3;
use geometry::two_view::TwoViewConfig;
use map::bow::BowEncoder;
use map::{KeyFrameId, Map, MapPointId, SharedMap};
use parking_lot::{RwLockReadGuard, RwLockWriteGuard};

use crate::frame::Frame;
use crate::mapping_status::MappingStatus;
use crate::monocular::Initializer;

mod config;
mod keyframe;
mod local_map;
mod matches;
mod motion_model;
mod new_map;
mod reference;
mod relocalization;
mod rival;

pub use config::{MIN_POSE_INLIERS, RESET_KEYFRAMES, TrackerConfig};
use relocalization::Probation;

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
    /// Local mapping's state when it runs on a free thread; `None`: always idle.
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

    /// One frame, the map in hand: a map's start, else steps 1–2 from the last frame (or a
    /// relocalization when lost), a new map or a loss when they fail, step 3 (the local map),
    /// step 4 (the keyframe decision), and a relocalization's probation.
    fn track_locked(&mut self, mut frame: Frame) -> TrackResult {
        if self.state == TrackingState::NotInitialized && self.config.monocular {
            return self.initialize_monocular(frame);
        }
        if self.state == TrackingState::NotInitialized {
            return self.start_map(frame, Se3::identity());
        }
        let last = self.last_frame();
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
        let Some((pose, inliers)) = found else {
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
            self.begin_probation(frame.index, resumed, last.as_ref());
        }
        let recently_relocalized =
            self.last_relocalization.is_some_and(|r| frame.index < r + self.config.relocalization_frames);

        let min_inliers = if recently_relocalized { 50 } else { self.config.min_inliers };
        let Some((pose, inliers)) = self.track_local_map(&frame, pose, &inliers, min_inliers) else {
            return self.lost(frame.index, last);
        };
        frame.camera_from_world = Some(pose);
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

        let new_keyframe = self.needs_keyframe(&frame, &inliers, recently_relocalized);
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
        let confirmed = self.continue_probation(index);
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

    /// The last tracked frame (none yet in a loaded map: then only relocalization can start),
    /// taken out, its pose where its reference keyframe now is (local mapping or a loop
    /// correction may have moved it).
    fn last_frame(&mut self) -> Option<(Frame, Vec<(usize, MapPointId)>)> {
        let mut last = self.last.take();
        if let Some((last_frame, _)) = last.as_mut()
            && let Some((kf, relative)) = self.last_relative
            && let Some(reference) = self.map.keyframe(kf)
        {
            let mut pose = relative * reference.camera_from_world;
            pose.rotation.renormalize();
            last_frame.camera_from_world = Some(pose);
        }
        last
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
}
