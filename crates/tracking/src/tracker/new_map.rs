//! Starting a map: the first one of a run (stereo / RGB-D from one frame, monocular from two
//! views) and a new one of the atlas after a loss.

use geometry::Se3;
use geometry::nalgebra::Point3;
use map::MapPointId;

use super::{TrackResult, Tracker, TrackingState};
use crate::frame::Frame;
use crate::monocular::MIN_INITIAL_MATCHES;

impl Tracker {
    /// ORB-SLAM2's stereo / RGB-D start: a frame with at least
    /// [`TrackerConfig::min_initial_points`] stereo points becomes the first keyframe of a map, at
    /// `pose`, with a point for each of them. The run's first map starts at the identity; a new
    /// map after a loss ([`TrackerConfig::new_map_after`]) where the motion before the loss puts it.
    pub(super) fn start_map(&mut self, mut frame: Frame, pose: Se3) -> TrackResult {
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

    /// Whether `frame`, which tracking and relocalization could not place, starts a new map
    /// ([`TrackerConfig::new_map_after`]). Not while a relocalization is on probation: that one
    /// is refused first, and a new map starts from the last pose before the loss.
    pub(super) fn starts_new_map(&self, frame: &Frame) -> bool {
        let n = self.config.new_map_after;
        n > 0
            && self.probation.is_none()
            && !self.config.localization_only
            && self.lost_since.is_some_and(|since| frame.index >= since + n)
    }

    /// ORB-SLAM2's monocular start: the [`Initializer`] finds two views that reconstruct, a
    /// bundle adjustment of 20 iterations refines them, the reconstruction is scaled to a median
    /// depth of 1 in the first view, and the two views become a map's first two keyframes with
    /// the triangulated matches as points. A pair with fewer than 100 points (or a median depth
    /// that is not positive) is refused: the run's first map starts over, a later one waits for
    /// the next pair. The run's first map starts at the identity; a new map after a loss
    /// ([`TrackerConfig::new_map_after`]) starts where the motion before the loss puts its first
    /// view, at the scale that motion gives the pair's baseline when it is known.
    pub(super) fn initialize_monocular(&mut self, mut frame: Frame) -> TrackResult {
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
    pub(super) fn begin_monocular_map(&mut self, frame: Frame) -> TrackResult {
        self.initializer.reset();
        self.state = TrackingState::NotInitialized;
        self.initialize_monocular(frame)
    }
}
