//! What makes a world hard: each option on its own, and the two tiers that bundle them.

use std::sync::Arc;

use crate::photo::PhotoTextures;
use crate::sensor::{AutoExposure, SensorModel};

/// Options of the world a sequence is rendered in. The default is the clean tier's world: static,
/// fixed shading without cast shadows, box trees, eight facade styles per seed, procedural
/// textures. Each option adds to the same street: buildings, parked cars, poles and trees stay
/// where the clean tier has them (a tunnel takes the place of what stood on its site).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WorldOptions {
    /// Cars, cyclists and pedestrians that move on their own paths; `None`: a static world.
    pub traffic: Option<Traffic>,
    /// The sun, with cast shadows of everything that stands; `None`: the clean tier's fixed
    /// shading by face orientation.
    pub sun: Option<Sun>,
    /// Short tunnels over the road (about one per kilometre of path, on straight road no other
    /// street crosses), dark inside, lit by ceiling lamps.
    pub tunnels: bool,
    /// Trees with crowns of leaves that let the background through, and hedges.
    pub foliage: bool,
    /// Surfaces as rough as real ones: the procedural textures of facades, road, sidewalks,
    /// grass and leaves at twice the clean tier's contrast about their mean, and asphalt and
    /// pavers with their stones up close.
    pub rough: bool,
    /// No exact repeats: every building its own facade style, every window, car and tree its
    /// own variation.
    pub unique: bool,
    /// Facades, road and vegetation tiled from photographs instead of procedural textures.
    pub photo_textures: Option<Arc<PhotoTextures>>,
}

/// How much traffic moves through the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Traffic {
    /// Multiplier of the hard tier's density (1: a car every 70 m in the lane beside the camera,
    /// one every 45 m oncoming, a pedestrian every 30 m of each sidewalk, a cyclist every 150 m,
    /// a pedestrian crossing every 120 m of road, one parked car in eight pulling out).
    pub density: f64,
}

impl Default for Traffic {
    fn default() -> Self {
        Self { density: 1.0 }
    }
}

/// The sun's direction, world frame (the trajectory's: y down).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sun {
    /// Azimuth, degrees clockwise from the world's +z axis seen from above (toward +x).
    pub azimuth_deg: f64,
    /// Elevation above the horizon, degrees.
    pub elevation_deg: f64,
}

impl Default for Sun {
    /// A sun 30° high: shadows about 1.7 times as long as what casts them.
    fn default() -> Self {
        Self { azimuth_deg: 130.0, elevation_deg: 30.0 }
    }
}

impl Sun {
    /// Unit vector toward the sun, world frame (y down).
    pub fn direction(&self) -> [f32; 3] {
        let (az, el) = (self.azimuth_deg.to_radians(), self.elevation_deg.to_radians());
        [(el.cos() * az.sin()) as f32, -el.sin() as f32, (el.cos() * az.cos()) as f32]
    }
}

/// A preset of world and sensor options.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Tier {
    /// A static, evenly lit world of procedural textures and a clean global-shutter camera.
    #[default]
    Clean,
    /// Every option: traffic, sun and shadows, tunnels, foliage, rough surfaces, no exact
    /// repeats, auto-exposure and 2 ms of motion blur (KITTI's cameras expose for at most 2 ms); global shutter.
    Hard,
}

impl Tier {
    /// The world options of the tier.
    pub fn world(self) -> WorldOptions {
        match self {
            Self::Clean => WorldOptions::default(),
            Self::Hard => WorldOptions {
                traffic: Some(Traffic::default()),
                sun: Some(Sun::default()),
                tunnels: true,
                foliage: true,
                rough: true,
                unique: true,
                photo_textures: None,
            },
        }
    }

    /// The sensor of the tier.
    pub fn sensor(self) -> SensorModel {
        match self {
            Self::Clean => SensorModel::default(),
            Self::Hard => SensorModel {
                auto_exposure: Some(AutoExposure::default()),
                read_noise: 0.8,
                shot_noise: 0.08,
                exposure_drift: 0.0,
                exposure_ms: 2.0,
                ..SensorModel::default()
            },
        }
    }
}

/// One option of the world or the sensor that can be switched on or off by name (`slam synth
/// --with traffic,sun`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Feature {
    /// [`WorldOptions::traffic`] at the hard tier's density.
    Traffic,
    /// [`WorldOptions::sun`], the default sun.
    Sun,
    /// [`WorldOptions::tunnels`].
    Tunnels,
    /// [`WorldOptions::foliage`].
    Foliage,
    /// [`WorldOptions::rough`].
    Rough,
    /// [`WorldOptions::unique`].
    Unique,
    /// [`SensorModel::auto_exposure`], the default loop.
    AutoExposure,
}

impl Feature {
    /// Every feature, in the order of their names.
    pub const ALL: [Self; 7] = [
        Self::Traffic,
        Self::Sun,
        Self::Tunnels,
        Self::Foliage,
        Self::Rough,
        Self::Unique,
        Self::AutoExposure,
    ];

    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Traffic => "traffic",
            Self::Sun => "sun",
            Self::Tunnels => "tunnels",
            Self::Foliage => "foliage",
            Self::Rough => "rough",
            Self::Unique => "unique",
            Self::AutoExposure => "auto-exposure",
        }
    }

    /// Switches it on or off in a world and a sensor.
    pub fn set(self, world: &mut WorldOptions, sensor: &mut SensorModel, on: bool) {
        match self {
            Self::Traffic => world.traffic = on.then(Traffic::default),
            Self::Sun => world.sun = on.then(Sun::default),
            Self::Tunnels => world.tunnels = on,
            Self::Foliage => world.foliage = on,
            Self::Rough => world.rough = on,
            Self::Unique => world.unique = on,
            Self::AutoExposure => sensor.auto_exposure = on.then(AutoExposure::default),
        }
    }
}

impl std::str::FromStr for Feature {
    type Err = String;

    fn from_str(name: &str) -> Result<Self, Self::Err> {
        Self::ALL.into_iter().find(|f| f.name() == name).ok_or_else(|| {
            let names: Vec<&str> = Self::ALL.iter().map(|f| f.name()).collect();
            format!("unknown feature `{name}`: the features are {}", names.join(", "))
        })
    }
}
