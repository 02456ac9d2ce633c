//! The tracker's thresholds and switches ([`TrackerConfig`], ORB-SLAM2's values by default) and
//! the fixed counts its rules use.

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
    /// local map's 50 inliers — before its pose is given ([`TrackingState::Relocalizing`](super::TrackingState::Relocalizing)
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

/// Keyframes up to which a lost monocular map is thrown away and started again (ORB-SLAM2: 5).
pub const RESET_KEYFRAMES: usize = 5;
