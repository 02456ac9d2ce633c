//! Synthetic stereo, RGB-D and monocular sequences of a street world, with exact ground truth.
//!
//! A [`Scene`] lays out a textured town (road with markings, facades with windows and doors, cars,
//! poles, trees) along a trajectory — the built-in one ([`builtin_trajectory`]: a block driven twice
//! and a second loop) or any list of poses such as a KITTI `poses/NN.txt` — and renders each frame by
//! rasterization with exact per-pixel depth, mip-mapped textures and edge supersampling, then a
//! sensor model ([`SensorModel`]). [`write_sequence`] writes KITTI or TUM RGB-D folders that
//! `dataset-io` reads back; [`cached_sequence`] does so once per configuration.
//!
//! Frames are `world_from_camera` in KITTI axes (x right, y down, z forward); frame 0 is the
//! identity for the built-in trajectory. Everything follows from the seed: same seed, same bytes.

mod grid;
mod output;
mod path;
mod render;
mod rng;
mod sensor;
mod texture;
mod textures;
mod world;

pub use output::{DEPTH_PER_METRE, Layout, SynthError, cached_sequence, write_sequence};
pub use path::builtin_trajectory;
pub use render::{Intrinsics, View, render};
pub use sensor::SensorModel;
pub use world::{CAMERA_HEIGHT_M, World};

use dataset_io::GrayImage;
use geometry::nalgebra::Translation3;
use geometry::{Pinhole, Se3, StereoRig};

/// Everything that defines a synthetic sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct SynthConfig {
    /// Seed of the world layout, the textures and the sensor noise.
    pub seed: u64,
    /// Camera poses `world_from_camera` of the left camera, one per frame.
    pub trajectory: Vec<Se3>,
    /// Intrinsics of every camera.
    pub intrinsics: Intrinsics,
    /// Distance from the left to the right camera along the left camera's x axis, metres.
    pub baseline_m: f64,
    /// Frame rate, Hz.
    pub rate_hz: f64,
    /// The sensor model applied to every image.
    pub sensor: SensorModel,
}

impl SynthConfig {
    /// KITTI-like stereo (1241×376, fx 718.856, baseline 0.5372 m, 10 Hz) along the built-in
    /// trajectory of `frames` frames.
    pub fn kitti_like(frames: usize, seed: u64) -> Self {
        Self {
            seed,
            trajectory: builtin_trajectory(frames),
            intrinsics: Intrinsics::KITTI,
            baseline_m: 386.1448 / 718.856,
            rate_hz: 10.0,
            sensor: SensorModel::default(),
        }
    }

    /// The rectified stereo rig the sequence is rendered with (left camera's intrinsics, the
    /// baseline in metres).
    pub fn rig(&self) -> StereoRig {
        let k = self.intrinsics;
        StereoRig { camera: Pinhole { fx: k.fx, fy: k.fy, cx: k.cx, cy: k.cy }, baseline_m: self.baseline_m }
    }

    /// Image width and height, pixels.
    pub fn size(&self) -> (usize, usize) {
        (self.intrinsics.width as usize, self.intrinsics.height as usize)
    }
}

/// One rendered frame.
#[derive(Clone, Debug)]
pub struct SynthFrame {
    /// Left (or only) camera image.
    pub left: GrayImage,
    /// Right camera image, when asked for.
    pub right: Option<GrayImage>,
    /// Depth of the left camera along its optical axis, metres, row-major; 0 for sky.
    pub depth_m: Vec<f32>,
}

/// A world laid out along a trajectory, ready to render any of its frames.
pub struct Scene {
    config: SynthConfig,
    world: World,
}

impl Scene {
    /// Lays out the world of a configuration (about a second for a 2 km path).
    pub fn new(config: SynthConfig) -> Self {
        let world = World::new(&config.trajectory, config.seed);
        Self { config, world }
    }

    /// The configuration.
    pub fn config(&self) -> &SynthConfig {
        &self.config
    }

    /// The world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.config.trajectory.len()
    }

    /// Whether the trajectory is empty.
    pub fn is_empty(&self) -> bool {
        self.config.trajectory.is_empty()
    }

    /// `world_from_camera` of the right camera of frame `index`.
    pub fn right_pose(&self, index: usize) -> Se3 {
        self.config.trajectory[index] * Translation3::new(self.config.baseline_m, 0.0, 0.0)
    }

    /// Renders frame `index` (panics if out of range): the left view with its depth and, with
    /// `stereo`, the right view.
    pub fn render_frame(&self, index: usize, stereo: bool) -> SynthFrame {
        let c = &self.config;
        let k = &c.intrinsics;
        let time_s = index as f64 / c.rate_hz;
        let left_view = render(&self.world, &c.trajectory[index], k);
        let left = c.sensor.expose(&left_view, k.cx, k.cy, time_s, rng::hash(&[c.seed, index as u64, 0]));
        let right = stereo.then(|| {
            let view = render(&self.world, &self.right_pose(index), k);
            c.sensor.expose(&view, k.cx, k.cy, time_s, rng::hash(&[c.seed, index as u64, 1]))
        });
        SynthFrame { left, right, depth_m: left_view.depth_m }
    }
}
