//! ORB-SLAM2's monocular initialization (`Tracking::MonocularInitialization`): a first frame with
//! enough keypoints is kept; each later frame is matched against it at level 0 in a window of
//! 100 px around where each keypoint was last matched (descriptor distance ≤ `TH_LOW`, ratio 0.9,
//! rotation consistency); with at least 100 matches the two views go to
//! [`geometry::two_view::reconstruct`]. Too few keypoints or matches start over from the next
//! frame; a pair that does not reconstruct keeps the first frame and waits for the next one.
//!
//! [`Initializer::push`] hands back the two frames' matches and their triangulated points; the
//! tracker builds the initial map from them ([`crate::tracker::Tracker`]).

use bundle_adjust::ba::{BaObservation, Problem};
use geometry::Se3;
use geometry::nalgebra::{Point3, Vector2};
use geometry::two_view::{TwoViewConfig, reconstruct};
use orb_features::matching::{TH_LOW, filter_by_rotation, match_in_window};

use crate::frame::Frame;

/// Keypoints each of the two frames needs, and matches between them (ORB-SLAM2: 100).
pub const MIN_INITIAL_MATCHES: usize = 100;

/// Half-size of the square searched around a keypoint's last match, pixels (ORB-SLAM2: 100).
pub const INITIAL_WINDOW_PX: f32 = 100.0;

/// A successful two-view start.
#[derive(Clone, Debug)]
pub struct Reconstruction {
    /// The first frame of the pair.
    pub initial: Frame,
    /// Pose of the second frame, `second_from_first`, with a unit translation.
    pub second_from_first: Se3,
    /// `(keypoint of the first frame, keypoint of the second, point in the first camera's
    /// frame)` for every match that triangulated.
    pub points: Vec<(usize, usize, Point3<f64>)>,
}

impl Reconstruction {
    /// Refines the two poses and the points by a bundle adjustment of `iterations` (Huber
    /// kernel) with the first frame held still, as ORB-SLAM2 does before the map is built;
    /// `second` is the pair's second frame.
    pub fn refine(&mut self, second: &Frame, iterations: usize) {
        let information = |frame: &Frame, i: usize| {
            let scale = frame
                .features
                .keypoints
                .get(i)
                .map_or(1.0, |k| f64::from(frame.scales.get(k.octave as usize).copied().unwrap_or(1.0)));
            1.0 / (scale * scale)
        };
        let uv = |frame: &Frame, i: usize| {
            frame
                .features
                .keypoints
                .get(i)
                .map_or(Vector2::zeros(), |k| Vector2::new(f64::from(k.x), f64::from(k.y)))
        };
        let mut observations = Vec::with_capacity(2 * self.points.len());
        for (n, &(i, j, _)) in self.points.iter().enumerate() {
            observations.push(BaObservation::new(
                0,
                n,
                uv(&self.initial, i),
                None,
                information(&self.initial, i),
            ));
            observations.push(BaObservation::new(1, n, uv(second, j), None, information(second, j)));
        }
        let mut problem = Problem::new(
            vec![Se3::identity(), self.second_from_first],
            vec![true, false],
            self.points.iter().map(|p| p.2).collect(),
            observations,
        );
        bundle_adjust::ba::solve(&mut problem, second.camera(), second.setup.rig.bf(), iterations, true);
        self.second_from_first = problem.poses[1];
        for (point, refined) in self.points.iter_mut().zip(problem.points) {
            point.2 = refined;
        }
    }

    /// Median depth of the points in the first camera (`None` without points).
    pub fn median_depth(&self) -> Option<f64> {
        let mut depths: Vec<f64> = self.points.iter().map(|p| p.2.z).collect();
        depths.sort_by(f64::total_cmp);
        depths.get(depths.len() / 2).copied()
    }
}

/// The state of a monocular start between frames.
#[derive(Clone, Debug, Default)]
pub struct Initializer {
    config: TwoViewConfig,
    initial: Option<Frame>,
    /// Per keypoint of the first frame, where it was last matched (its own position to begin
    /// with); `None` above level 0, which the search skips.
    previous: Vec<Option<(f32, f32)>>,
}

impl Initializer {
    /// An initializer using `config` for the two-view reconstruction.
    pub fn new(config: TwoViewConfig) -> Self {
        Self { config, initial: None, previous: Vec::new() }
    }

    /// Forgets the first frame: the next frame with enough keypoints starts a new pair.
    pub fn reset(&mut self) {
        self.initial = None;
        self.previous.clear();
    }

    /// Sequence index of the first frame of the pair being tried, if any.
    pub fn initial_index(&self) -> Option<usize> {
        self.initial.as_ref().map(|f| f.index)
    }

    /// Offers the next frame; returns the reconstruction when this frame and the kept one start
    /// the map.
    pub fn push(&mut self, frame: &Frame) -> Option<Reconstruction> {
        let Some(initial) = &self.initial else {
            if frame.len() > MIN_INITIAL_MATCHES {
                self.previous =
                    frame.features.keypoints.iter().map(|k| (k.octave == 0).then_some((k.x, k.y))).collect();
                self.initial = Some(frame.clone());
            }
            return None;
        };
        if frame.len() <= MIN_INITIAL_MATCHES {
            self.reset();
            return None;
        }
        let matches = match_in_window(
            &initial.features.descriptors,
            &self.previous,
            &frame.features.keypoints,
            &frame.features.descriptors,
            &frame.grid,
            INITIAL_WINDOW_PX,
            0..=0,
            TH_LOW,
            Some(0.9),
        );
        let matches = filter_by_rotation(&matches, &initial.features.keypoints, &frame.features.keypoints);
        for m in &matches {
            let k = &frame.features.keypoints[m.train];
            self.previous[m.query] = Some((k.x, k.y));
        }
        if matches.len() < MIN_INITIAL_MATCHES {
            self.reset();
            return None;
        }
        let pixel = |k: &orb_features::Keypoint| Vector2::new(f64::from(k.x), f64::from(k.y));
        let pairs: Vec<(Vector2<f64>, Vector2<f64>)> = matches
            .iter()
            .map(|m| (pixel(&initial.features.keypoints[m.query]), pixel(&frame.features.keypoints[m.train])))
            .collect();
        let view = reconstruct(frame.camera(), &pairs, &self.config).ok()?;
        let points =
            matches.iter().zip(&view.points).filter_map(|(m, p)| p.map(|p| (m.query, m.train, p))).collect();
        let initial = self.initial.take()?;
        self.reset();
        Some(Reconstruction { initial, second_from_first: view.second_from_first, points })
    }
}
