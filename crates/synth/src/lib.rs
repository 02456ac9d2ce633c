//! Synthetic stereo, RGB-D and monocular sequences of a street world, with exact ground truth.
//!
//! A [`Scene`] lays out a textured town (road with markings, facades with windows and doors, cars,
//! poles, trees) along a trajectory — the built-in one ([`builtin_trajectory`]: a block driven twice
//! and a second loop) or any list of poses such as a KITTI `poses/NN.txt` — and renders each frame by
//! rasterization with exact per-pixel depth, mip-mapped textures and edge supersampling, then a
//! sensor model ([`SensorModel`]). [`write_sequence`] writes KITTI or TUM RGB-D folders that
//! `dataset-io` reads back; [`cached_sequence`] does so once per configuration.
//!
//! Two tiers ([`Tier`]): the clean one (a static, evenly lit world) and the hard one, as hard as a
//! real street: traffic that occludes the street (with a per-pixel mask of what moves), the sun's
//! cast shadows, tunnels, leaves that let the background through, no two buildings, windows,
//! cars or trees alike, auto-exposure with a lag and motion blur; optionally facades, road and
//! vegetation tiled from photographs ([`PhotoTextures`]). Each is an option of its own
//! ([`WorldOptions`], [`SensorModel`]).
//!
//! Frames are `world_from_camera` in KITTI axes (x right, y down, z forward); frame 0 is the
//! identity for the built-in trajectory. A frame's pose is the camera's at the middle of its
//! exposure. Everything follows from the seed: same seed, same bytes, on any number of threads.

mod actors;
mod faces;
mod foliage;
mod grid;
mod layout;
mod moment;
mod options;
mod output;
mod parallel;
mod path;
mod photo;
mod render;
mod rng;
mod sensor;
mod shade;
mod shadow;
mod texture;
mod textures;
mod tunnel;
mod world;

pub use options::{Feature, Sun, Tier, Traffic, WorldOptions};
pub use output::{DEPTH_PER_METRE, Layout, SynthError, cached_sequence, write_sequence};
pub use path::builtin_trajectory;
pub use photo::{PhotoTextures, PhotoTile};
pub use render::{CameraMotion, Intrinsics, View, render};
pub use sensor::{AutoExposure, SensorModel};
pub use world::{CAMERA_HEIGHT_M, World};

use std::sync::OnceLock;

use dataset_io::GrayImage;
use geometry::nalgebra::{Translation3, Vector3};
use geometry::{Pinhole, Se3, StereoRig};

use crate::moment::Moment;
use crate::render::render_at;
use crate::shadow::Detail;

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
    /// What the world holds and how it is lit.
    pub world: WorldOptions,
    /// The sensor model applied to every image.
    pub sensor: SensorModel,
}

impl SynthConfig {
    /// KITTI-like stereo (1241×376, fx 718.856, baseline 0.5372 m, 10 Hz) along the built-in
    /// trajectory of `frames` frames, clean tier.
    pub fn kitti_like(frames: usize, seed: u64) -> Self {
        Self {
            seed,
            trajectory: builtin_trajectory(frames),
            intrinsics: Intrinsics::KITTI,
            baseline_m: 386.1448 / 718.856,
            rate_hz: 10.0,
            world: WorldOptions::default(),
            sensor: SensorModel::default(),
        }
    }

    /// The same with the world and sensor of `tier`.
    pub fn with_tier(self, tier: Tier) -> Self {
        Self { world: tier.world(), sensor: tier.sensor(), ..self }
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
    /// Where the left image sees a moving object (255) or the static world (0), when the world
    /// has traffic.
    pub left_mask: Option<GrayImage>,
    /// The same for the right image.
    pub right_mask: Option<GrayImage>,
}

/// Which camera of the rig.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Eye {
    /// The left (reference) camera.
    Left,
    /// The right camera, the baseline to the left camera's right.
    Right,
}

/// A world laid out along a trajectory, ready to render any of its frames.
pub struct Scene {
    config: SynthConfig,
    world: World,
    /// The auto-exposure's gain of every frame, metered on first use.
    gains: OnceLock<Vec<f32>>,
}

/// Metering renders the frame at this fraction of its size.
const METERING_SCALE: f64 = 1.0 / 8.0;

impl Scene {
    /// Lays out the world of a configuration (about a second for a 2 km path).
    pub fn new(config: SynthConfig) -> Self {
        let world = World::with_options(&config.trajectory, config.rate_hz, config.seed, &config.world);
        Self { config, world, gains: OnceLock::new() }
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

    /// Capture time of frame `index`, seconds.
    pub fn time_s(&self, index: usize) -> f64 {
        index as f64 / self.config.rate_hz
    }

    /// `world_from_camera` of camera `eye` at frame `index`.
    pub fn pose(&self, index: usize, eye: Eye) -> Se3 {
        let left = self.config.trajectory[index];
        match eye {
            Eye::Left => left,
            Eye::Right => left * Translation3::new(self.config.baseline_m, 0.0, 0.0),
        }
    }

    /// `world_from_camera` of the right camera of frame `index`.
    pub fn right_pose(&self, index: usize) -> Se3 {
        self.pose(index, Eye::Right)
    }

    /// The motion of camera `eye` at frame `index`, from the trajectory's central differences
    /// (one-sided at its ends).
    pub fn camera_motion(&self, index: usize, eye: Eye) -> CameraMotion {
        let poses = &self.config.trajectory;
        let (a, b) = (index.saturating_sub(1), (index + 1).min(poses.len() - 1));
        let dt = (b - a).max(1) as f64 / self.config.rate_hz;
        let linear = (poses[b].translation.vector - poses[a].translation.vector) / dt;
        let angular = (poses[b].rotation * poses[a].rotation.inverse()).scaled_axis() / dt;
        let linear = match eye {
            Eye::Left => linear,
            Eye::Right => {
                let lever: Vector3<f64> =
                    poses[index].rotation * Vector3::new(self.config.baseline_m, 0.0, 0.0);
                linear + angular.cross(&lever)
            }
        };
        CameraMotion { linear: [linear.x, linear.y, linear.z], angular: [angular.x, angular.y, angular.z] }
    }

    /// The auto-exposure's gain at frame `index` (1 without auto-exposure).
    pub fn auto_gain(&self, index: usize) -> f32 {
        let Some(auto) = self.config.sensor.auto_exposure else { return 1.0 };
        self.gains.get_or_init(|| auto.schedule(&self.metered()))[index]
    }

    /// Each frame's scene brightness as the auto-exposure meters it: the geometric mean of a
    /// small rendering of the left view, gray levels at unit gain.
    fn metered(&self) -> Vec<f32> {
        let k = self.config.intrinsics;
        let small = Intrinsics {
            fx: k.fx * METERING_SCALE,
            fy: k.fy * METERING_SCALE,
            cx: (k.cx + 0.5) * METERING_SCALE - 0.5,
            cy: (k.cy + 0.5) * METERING_SCALE - 0.5,
            width: ((f64::from(k.width) * METERING_SCALE).round() as u32).max(1),
            height: ((f64::from(k.height) * METERING_SCALE).round() as u32).max(1),
        };
        parallel::map(self.len(), |i| {
            let pose = self.pose(i, Eye::Left);
            let moment = Moment::new(&self.world, self.time_s(i), &pose, false, Detail::METERING);
            let view = render_at(&moment, &pose, &small, None);
            let log_sum: f64 = view.radiance.iter().map(|&r| f64::from(r.max(1.0)).ln()).sum();
            (log_sum / view.radiance.len() as f64).exp() as f32
        })
    }

    /// Renders camera `eye` of frame `index` before the sensor (panics if out of range): the
    /// scene's radiance, depth, the mask of what moves and, when the sensor integrates over time,
    /// the image motion.
    pub fn render_view(&self, index: usize, eye: Eye) -> View {
        self.view_at(&self.moment(index), index, eye)
    }

    /// The world at frame `index`, the same for both cameras (its shadow maps are laid out around
    /// the left one).
    fn moment(&self, index: usize) -> Moment<'_> {
        let with_motion = self.config.sensor.needs_motion();
        Moment::new(&self.world, self.time_s(index), &self.pose(index, Eye::Left), with_motion, Detail::IMAGE)
    }

    fn view_at(&self, moment: &Moment<'_>, index: usize, eye: Eye) -> View {
        let motion = self.config.sensor.needs_motion().then(|| self.camera_motion(index, eye));
        render_at(moment, &self.pose(index, eye), &self.config.intrinsics, motion.as_ref())
    }

    /// Renders frame `index` (panics if out of range): the left view with its depth and, with
    /// `stereo`, the right view, both exposed by the sensor; the masks of what moves when the
    /// world has traffic.
    pub fn render_frame(&self, index: usize, stereo: bool) -> SynthFrame {
        let c = &self.config;
        let k = &c.intrinsics;
        let time_s = self.time_s(index);
        let gain = self.auto_gain(index);
        // One moment for both cameras: the same traffic, the same shadow maps.
        let moment = self.moment(index);
        let traffic = self.config.world.traffic.is_some();
        let mask = |view: &View| {
            let pixels = view.moving.iter().map(|&m| if m { 255 } else { 0 }).collect();
            GrayImage::from_raw(view.width, view.height, pixels).unwrap_or_else(|| unreachable!("w·h pixels"))
        };
        let left_view = self.view_at(&moment, index, Eye::Left);
        let left =
            c.sensor.expose(&left_view, k.cx, k.cy, time_s, gain, rng::hash(&[c.seed, index as u64, 0]));
        let left_mask = traffic.then(|| mask(&left_view));
        let (right, right_mask) = if stereo {
            let view = self.view_at(&moment, index, Eye::Right);
            let image =
                c.sensor.expose(&view, k.cx, k.cy, time_s, gain, rng::hash(&[c.seed, index as u64, 1]));
            (Some(image), traffic.then(|| mask(&view)))
        } else {
            (None, None)
        };
        SynthFrame { left, right, depth_m: left_view.depth_m, left_mask, right_mask }
    }
}

/// The README's example, compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
