//! `slam synth`: render a synthetic sequence with exact ground truth.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use slam::dataset_io::{self, TrajectoryFormat};
use slam::synth::{Layout, Scene, SensorModel, SynthConfig, builtin_trajectory, write_sequence};

use crate::progress::Progress;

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
    if args.ideal_sensor {
        config.sensor = SensorModel::ideal();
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
    println!(
        "{} frames ({layout:?}) in {total_s:.1} s ({:.1} frames/s, world layout {layout_s:.2} s, {} boxes) -> {}",
        frames,
        frames as f64 / (total_s - layout_s).max(1e-9),
        scene.world().block_count(),
        args.out.display()
    );
    Ok(())
}
