//! A frame ready for tracking: its features, their stereo or RGB-D depth, the camera, and a
//! feature grid for area searches — ORB-SLAM2's `Frame`.

use bundle_adjust::pose::{CHI2_MONO, Measurement, Observation};
use geometry::nalgebra::{Point3, Vector2};
use geometry::pnp::Correspondence;
use geometry::{Pinhole, Se3, StereoRig};
use map::bow::{BowVector, FeatureVector};
use orb_features::matching::FeatureGrid;
use orb_features::{ExtractError, Features, ImageView, OrbExtractor, OrbParams};

use crate::stereo::{StereoMatch, StereoView, match_stereo};

/// The camera of a sequence and ORB-SLAM2's depth settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraSetup {
    /// The rectified stereo rig (for RGB-D: the virtual baseline ORB-SLAM2 uses, `bf / fx`).
    pub rig: StereoRig,
    /// Close/far threshold, metres (`ThDepth · baseline`): closer stereo points are reliable
    /// enough to create map points from a single frame.
    pub close_depth_m: f64,
    /// Image width and height, pixels.
    pub size: (usize, usize),
}

/// Two ORB extractors, left and right, that make a stereo [`Frame`] of a rectified pair of 8-bit
/// images as ORB-SLAM2's stereo `Frame` constructor does: ORB on each image, then the stereo
/// matching of the left keypoints along the right image's rows ([`Frame::stereo`]). For a loop
/// of one's own around [`crate::tracker::Tracker`]; `slam` runs the same stages as a graph.
#[derive(Clone, Debug)]
pub struct StereoExtractor {
    left: OrbExtractor,
    right: OrbExtractor,
}

impl StereoExtractor {
    /// Extractors for `params`.
    pub fn new(params: OrbParams) -> Result<Self, ExtractError> {
        Ok(Self { left: OrbExtractor::new(params)?, right: OrbExtractor::new(params)? })
    }

    /// The pyramid's scale per level (level 0 first).
    pub fn scales(&self) -> &[f32] {
        self.left.scales()
    }

    /// The stereo frame `index`, captured at `timestamp_s` (seconds), of the pair `left`,
    /// `right` (the size of `setup`).
    pub fn frame(
        &mut self,
        index: usize,
        timestamp_s: f64,
        left: ImageView<'_>,
        right: ImageView<'_>,
        setup: CameraSetup,
    ) -> Result<Frame, ExtractError> {
        let (mut left_features, mut right_features) = (Features::default(), Features::default());
        self.left.extract(left, &mut left_features)?;
        self.right.extract(right, &mut right_features)?;
        let right_levels = self.right.pyramid().views();
        Ok(Frame::stereo(
            index,
            timestamp_s,
            left_features,
            &self.left.pyramid().views(),
            StereoView { features: &right_features, levels: &right_levels },
            self.left.scales(),
            setup,
        ))
    }
}

/// A frame with its features and, once tracked, its pose.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Sequence index.
    pub index: usize,
    /// Capture time, seconds.
    pub timestamp_s: f64,
    /// Keypoints and descriptors (left image).
    pub features: Features,
    /// Per keypoint: its right-image column and depth, when measured.
    pub stereo: Vec<Option<StereoMatch>>,
    /// Scale of each pyramid level.
    pub scales: Vec<f32>,
    /// The camera.
    pub setup: CameraSetup,
    /// Keypoints bucketed for area searches.
    pub grid: FeatureGrid,
    /// The pose once estimated, `camera_from_world`.
    pub camera_from_world: Option<Se3>,
    /// Its bag of words and direct index, once the tracker computed them (it does when it needs
    /// them: reference-keyframe tracking, relocalization, a new keyframe).
    pub bow: Option<(BowVector, FeatureVector)>,
}

impl Frame {
    fn with(
        index: usize,
        timestamp_s: f64,
        features: Features,
        stereo: Vec<Option<StereoMatch>>,
        scales: &[f32],
        setup: CameraSetup,
    ) -> Self {
        let grid = FeatureGrid::new(&features.keypoints, setup.size.0, setup.size.1);
        Self {
            index,
            timestamp_s,
            features,
            stereo,
            scales: scales.to_vec(),
            setup,
            grid,
            camera_from_world: None,
            bow: None,
        }
    }

    /// A stereo frame from the left image's features and pyramid levels and the right image's
    /// (the levels serve the SAD refinement); `scales` are the pyramid's level scales.
    pub fn stereo(
        index: usize,
        timestamp_s: f64,
        left_features: Features,
        left_levels: &[ImageView<'_>],
        right: StereoView<'_>,
        scales: &[f32],
        setup: CameraSetup,
    ) -> Self {
        let matches = match_stereo(
            StereoView { features: &left_features, levels: left_levels },
            right,
            scales,
            setup.rig.bf() as f32,
            setup.rig.baseline_m as f32,
        );
        Self::with(index, timestamp_s, left_features, matches, scales, setup)
    }

    /// A frame from the left image alone (monocular, or a stereo frame whose right image is
    /// missing): no depth.
    pub fn monocular(
        index: usize,
        timestamp_s: f64,
        features: Features,
        scales: &[f32],
        setup: CameraSetup,
    ) -> Self {
        let n = features.keypoints.len();
        Self::with(index, timestamp_s, features, vec![None; n], scales, setup)
    }

    /// An RGB-D frame: each keypoint takes the depth at its (rounded) pixel of `depth_m`
    /// (row-major, metres, 0 = none) and a virtual right column `u − bf / d`, as ORB-SLAM2's
    /// `ComputeStereoFromRGBD`.
    pub fn rgbd(
        index: usize,
        timestamp_s: f64,
        features: Features,
        depth_m: &[f32],
        scales: &[f32],
        setup: CameraSetup,
    ) -> Self {
        let (w, h) = setup.size;
        let bf = setup.rig.bf() as f32;
        let stereo = features
            .keypoints
            .iter()
            .map(|kp| {
                let (u, v) = (kp.x.round() as usize, kp.y.round() as usize);
                let d = if u < w && v < h { depth_m.get(v * w + u).copied().unwrap_or(0.0) } else { 0.0 };
                (d > 0.0).then(|| StereoMatch { u_right: kp.x - bf / d, depth_m: d })
            })
            .collect();
        Self::with(index, timestamp_s, features, stereo, scales, setup)
    }

    /// Number of keypoints.
    pub fn len(&self) -> usize {
        self.features.keypoints.len()
    }

    /// Whether the frame has no keypoints.
    pub fn is_empty(&self) -> bool {
        self.features.keypoints.is_empty()
    }

    /// The pinhole camera.
    pub fn camera(&self) -> &Pinhole {
        &self.setup.rig.camera
    }

    /// Keypoint `i` back-projected with its depth, in the camera frame (metres).
    pub fn unproject(&self, i: usize) -> Option<Point3<f64>> {
        let m = self.stereo.get(i).copied().flatten()?;
        let kp = &self.features.keypoints[i];
        Some(self.camera().unproject(f64::from(kp.x), f64::from(kp.y), f64::from(m.depth_m)))
    }

    /// Keypoint `i` as an observation of a point at `position` (world, metres) for the
    /// motion-only BA: stereo when it has a right column, with ORB-SLAM2's information `1 / scale²`.
    pub fn observation(&self, i: usize, position: Point3<f64>) -> Observation {
        let kp = &self.features.keypoints[i];
        let uv = Vector2::new(f64::from(kp.x), f64::from(kp.y));
        let measurement = match self.stereo[i] {
            Some(m) => Measurement::Stereo { uv, u_right: f64::from(m.u_right) },
            None => Measurement::Mono(uv),
        };
        let s = f64::from(self.scales[kp.octave as usize]);
        Observation { point_in_world: position, measurement, information: 1.0 / (s * s) }
    }

    /// Keypoint `i` as a PnP correspondence of a point at `position` (world, metres), for EPnP in
    /// RANSAC: its pixel, and an inlier bound of χ² 5.991 (2 dof, 95 %) at its level's scale.
    pub fn correspondence(&self, i: usize, position: Point3<f64>) -> Correspondence {
        let kp = &self.features.keypoints[i];
        let s = f64::from(self.scales[kp.octave as usize]);
        Correspondence {
            point_in_world: position,
            pixel: Vector2::new(f64::from(kp.x), f64::from(kp.y)),
            max_error2: CHI2_MONO * s * s,
        }
    }

    /// Whether keypoint `i` has a depth below the close threshold.
    pub fn is_close(&self, i: usize) -> bool {
        self.stereo.get(i).copied().flatten().is_some_and(|m| f64::from(m.depth_m) < self.setup.close_depth_m)
    }
}
