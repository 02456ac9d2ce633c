//! `slam synth`: render a synthetic sequence with exact ground truth.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use slam::dataset_io::{self, TrajectoryFormat};
use slam::synth::{
    Feature, Layout, PhotoTextures, Scene, SensorModel, SynthConfig, Tier, builtin_trajectory, write_sequence,
};

use crate::progress::Progress;

/// `--tier`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ValueEnum)]
pub(crate) enum TierArg {
    /// A static, evenly lit world and a clean camera.
    #[default]
    Clean,
    /// Traffic, sun and shadows, tunnels, foliage, rough surfaces, no exact repeats,
    /// auto-exposure and 2 ms of motion blur.
    Hard,
}

impl From<TierArg> for Tier {
    fn from(tier: TierArg) -> Self {
        match tier {
            TierArg::Clean => Tier::Clean,
            TierArg::Hard => Tier::Hard,
        }
    }
}

/// What makes a synthetic world hard, as `slam synth` and `slam run` take it.
#[derive(Args, Debug, Default)]
pub(crate) struct WorldArgs {
    /// The preset: `hard` has every feature below, 2 ms of motion blur and a global shutter.
    #[arg(long, value_enum, default_value = "clean")]
    pub(crate) tier: TierArg,
    /// Features to add to the tier, comma-separated: traffic, sun, tunnels, foliage, rough,
    /// unique, auto-exposure.
    #[arg(long, value_delimiter = ',', value_parser = parse_feature)]
    pub(crate) with: Vec<Feature>,
    /// Features to take away from the tier (the same names).
    #[arg(long, value_delimiter = ',', value_parser = parse_feature)]
    pub(crate) without: Vec<Feature>,
    /// Exposure time, milliseconds: motion blur over it (default: the tier's; 0 for none).
    #[arg(long)]
    pub(crate) motion_blur_ms: Option<f64>,
    /// Rolling shutter: first to last row, milliseconds (default 0: a global shutter).
    #[arg(long)]
    pub(crate) rolling_shutter_ms: Option<f64>,
    /// Tile facades, road and vegetation from the PNG photographs in this folder.
    #[arg(long, value_name = "DIR")]
    pub(crate) textures: Option<PathBuf>,
}

fn parse_feature(name: &str) -> Result<Feature, String> {
    name.parse()
}

impl WorldArgs {
    /// Whether any of the options was given.
    pub(crate) fn is_given(&self) -> bool {
        self.tier != TierArg::Clean
            || !self.with.is_empty()
            || !self.without.is_empty()
            || self.motion_blur_ms.is_some()
            || self.rolling_shutter_ms.is_some()
            || self.textures.is_some()
    }

    /// The tier with the features asked for added or taken away.
    pub(crate) fn apply(&self, config: SynthConfig) -> Result<SynthConfig> {
        let mut config = config.with_tier(self.tier.into());
        let (world, sensor) = (&mut config.world, &mut config.sensor);
        for &feature in &self.with {
            feature.set(world, sensor, true);
        }
        for &feature in &self.without {
            feature.set(world, sensor, false);
        }
        if let Some(ms) = self.motion_blur_ms {
            if !(0.0..=100.0).contains(&ms) {
                bail!("--motion-blur-ms {ms}: an exposure of 0 to 100 ms");
            }
            sensor.exposure_ms = ms;
        }
        if let Some(ms) = self.rolling_shutter_ms {
            if !(0.0..=100.0).contains(&ms) {
                bail!("--rolling-shutter-ms {ms}: a readout of 0 to 100 ms");
            }
            sensor.readout_ms = ms;
        }
        if let Some(dir) = &self.textures {
            world.photo_textures = Some(std::sync::Arc::new(PhotoTextures::load(dir)?));
        }
        Ok(config)
    }
}

#[derive(Args, Debug)]
pub(crate) struct SynthArgs {
    /// Output folder (a KITTI `sequences/NN`-style folder, or TUM RGB-D with --rgbd).
    #[arg(long)]
    out: PathBuf,
    /// Drive along this KITTI poses file instead of the built-in route.
    #[arg(long)]
    trajectory: Option<PathBuf>,
    /// Number of frames (default: 800 for the built-in route, all poses of --trajectory).
    #[arg(long)]
    frames: Option<usize>,
    /// Seed of the world, the textures and the noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Write a TUM RGB-D folder (gray image + 16-bit depth) instead of a stereo KITTI folder.
    #[arg(long, conflicts_with = "mono")]
    rgbd: bool,
    /// Write the left camera only.
    #[arg(long)]
    mono: bool,
    /// A noise-free, vignetting-free sensor.
    #[arg(long)]
    ideal_sensor: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    #[command(flatten)]
    world: WorldArgs,
}

pub(crate) fn run(args: &SynthArgs) -> Result<()> {
    let mut config = SynthConfig::kitti_like(0, args.seed);
    config.trajectory = match &args.trajectory {
        None => builtin_trajectory(args.frames.unwrap_or(800)),
        Some(path) => {
            let poses = dataset_io::read_trajectory(path, TrajectoryFormat::Kitti)?;
            let n = args.frames.unwrap_or(poses.len());
            if n > poses.len() {
                bail!("{}: --frames {n} but the file has {} poses", path.display(), poses.len());
            }
            poses.poses()[..n].to_vec()
        }
    };
    if config.trajectory.is_empty() {
        bail!("--frames must be at least 1");
    }
    let mut config = args.world.apply(config)?;
    if args.ideal_sensor {
        config.sensor = SensorModel {
            exposure_ms: config.sensor.exposure_ms,
            readout_ms: config.sensor.readout_ms,
            ..SensorModel::ideal()
        };
    }
    let layout = if args.rgbd {
        Layout::TumRgbd
    } else if args.mono {
        Layout::KittiMono
    } else {
        Layout::KittiStereo
    };
    let threads = args.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let start = Instant::now();
    let scene = Scene::new(config);
    let layout_s = start.elapsed().as_secs_f64();
    let frames = scene.len();
    let progress = Progress::new("rendering", frames);
    write_sequence(&scene, &args.out, layout, threads, &|done| progress.update(done))
        .with_context(|| format!("writing {}", args.out.display()))?;
    let total_s = start.elapsed().as_secs_f64();
    let world = scene.world();
    println!(
        "{} frames ({layout:?}) in {total_s:.1} s ({:.1} frames/s, world layout {layout_s:.2} s, {} boxes, {} moving objects, {} tunnels) -> {}",
        frames,
        frames as f64 / (total_s - layout_s).max(1e-9),
        world.block_count(),
        world.actor_count(),
        world.tunnel_count(),
        args.out.display()
    );
    Ok(())
}
