//! `slam run`: SLAM on a dataset folder, or on the built-in synthetic sequence.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use serde_json::json;
use slam::dataset_io::{self, DatasetFormat, Sequence, Settings, TrajectoryFormat};
use slam::geometry::Trajectory;
use slam::loop_closing::Vocabulary;
use slam::mapping::MappingConfig;
use slam::metrics::{self, AlignMode, Delta, EvalOptions, Evaluation};
use slam::synth::{Layout, SynthConfig, builtin_trajectory, cached_sequence};
use slam::system::{Backend, FrameReport, Mode, RunReport, SequenceSetup, SystemConfig, run_sequence};
use slam::tracking::tracker::TrackerConfig;
use slam::vocabulary;
use slam::vx_graph::Profiler;

use crate::progress::Progress;
use crate::run_output::{frames_csv, summary_json, table, write_plot};

#[derive(Clone, Copy, Debug, ValueEnum)]
enum FormatArg {
    Kitti,
    Euroc,
    Tum,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum BackendArg {
    Cpu,
    Gpu,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum ModeArg {
    Stereo,
    Rgbd,
    /// The left images alone (KITTI, EuRoC cam0) or the gray images (TUM).
    Mono,
}

#[derive(Args, Debug)]
pub(crate) struct RunArgs {
    /// Dataset folder (KITTI `sequences/NN`, TUM RGB-D); without it, the built-in synthetic
    /// sequence (rendered once into --cache).
    #[arg(long)]
    pub(crate) dataset: Option<PathBuf>,
    /// Layout of --dataset (default: detected).
    #[arg(long, value_enum)]
    format: Option<FormatArg>,
    /// Sensor.
    #[arg(long, value_enum, default_value = "stereo")]
    mode: ModeArg,
    /// ORB-SLAM2 settings file (default: `settings.yaml` in the dataset folder, if any).
    #[arg(long)]
    settings: Option<PathBuf>,
    /// Extract frame N+1 while frame N is tracked (the default).
    #[arg(long, overrides_with = "no_pipeline")]
    pipeline: bool,
    /// Extract and track one frame after the other.
    #[arg(long)]
    no_pipeline: bool,
    /// Track without local mapping (to measure what it brings).
    #[arg(long)]
    no_mapping: bool,
    /// When local mapping runs beside tracking.
    #[command(flatten)]
    schedule: crate::schedule::ScheduleArgs,
    /// Threads of local bundle adjustment (default: as many as the process may use); the
    /// trajectory does not depend on it.
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..))]
    ba_threads: Option<u16>,
    /// Where ORB extraction runs: `gpu` uses a Vulkan GPU (same features, same trajectory) and
    /// falls back to the CPU, with a warning, when there is none or it fails.
    #[arg(long, value_enum, default_value = "cpu")]
    backend: BackendArg,
    /// Feed frames at the camera rate and drop those that arrive while the system is busy.
    #[arg(long)]
    realtime: bool,
    /// Camera rate for --realtime, Hz (default: from the timestamps).
    #[arg(long, requires = "realtime")]
    rate: Option<f64>,
    /// Process only the frames a paced run kept, read from its frames.csv (the others dropped),
    /// as fast as possible: the paced run replayed exactly.
    #[arg(long, value_name = "FRAMES_CSV", conflicts_with = "realtime")]
    replay_kept: Option<PathBuf>,
    /// Process only the first N frames (for the built-in sequence: render N frames).
    #[arg(long)]
    frames: Option<usize>,
    /// Where the built-in sequence and the built-in vocabulary are made and kept between runs.
    #[arg(long)]
    cache: Option<PathBuf>,
    /// The built-in sequence's world (`--tier hard`: traffic, shadows, tunnels, foliage, motion
    /// blur…; see `slam synth --help`).
    #[command(flatten)]
    world: crate::synth_cmd::WorldArgs,
    /// Bag-of-words vocabulary for relocalization and keyframe matching: `builtin` (trained by
    /// this project on its synthetic frames, built once into --cache), `none`, or a file
    /// (ORB-SLAM2's `ORBvoc.txt` or a binary from `slam vocab`).
    #[arg(long, default_value = "builtin")]
    vocabulary: String,
    /// Report detected loops without correcting the map.
    #[arg(long)]
    no_loop_correction: bool,
    /// Correct loops by the essential graph only, without the global bundle adjustment after.
    #[arg(long)]
    no_global_ba: bool,
    /// Recover from losses as ORB-SLAM2 does, for comparison: a relocalization accepted at once
    /// (not after the frames after it confirm it), no new map when lost (wait for a
    /// relocalization), a loop accepted on the new keyframe alone (not confirmed by its
    /// covisible keyframes), and a frame with no motion to predict from placed by the
    /// optimization from the last pose alone (no second motion among its matches weighed).
    #[arg(long)]
    orbslam2_recovery: bool,
    /// Write the map at the end of the run to this file (atomically; it names the vocabulary,
    /// it does not copy it).
    #[arg(long)]
    save_map: Option<PathBuf>,
    /// Start from the map in this file (made by --save-map with the same camera and
    /// vocabulary): the first frames are relocalized in it, and the run extends it.
    #[arg(long)]
    load_map: Option<PathBuf>,
    /// With --load-map: only localize in the map (ORB-SLAM2's localization mode: no new
    /// keyframes or points, no local mapping, no loop closing).
    #[arg(long, requires = "load_map")]
    localize: bool,
    /// Frames whose timeline goes into `trace.json` (every extraction-graph node, tracking and
    /// keyframe work, per thread; open it in ui.perfetto.dev): the first N; 0 writes none.
    /// `timeline.svg` draws the last three of them.
    #[arg(long, default_value_t = 300)]
    trace_frames: u64,
    /// Also write the run as a recording for the Rerun viewer (`rerun FILE.rrd`): camera,
    /// image with tracked keypoints, trajectory, map points, keyframes, loops, ground truth.
    /// Needs a build with the `rerun` feature (`cargo build --release -p slam-cli -F rerun`).
    #[arg(long, value_name = "FILE.rrd")]
    rerun: Option<PathBuf>,
    /// Output folder.
    #[arg(long, default_value = "out/run")]
    out: PathBuf,
}

/// The recording a run is written into with `--rerun`.
#[cfg(feature = "rerun")]
type Recording = crate::viewer::Recording;
#[cfg(not(feature = "rerun"))]
type Recording = ();

/// The run, with every frame also logged into a Rerun recording at `path`.
#[cfg(feature = "rerun")]
fn observed_run(
    path: &Path,
    sequence: &Arc<Sequence>,
    setup: &SequenceSetup,
    config: &SystemConfig,
    on_frame: &mut dyn FnMut(&FrameReport),
) -> Result<(RunReport, Option<Recording>)> {
    let mut recording = Recording::create(path, setup)?;
    let mut failed = None;
    let report = slam::system::run_sequence_observed(
        Arc::clone(sequence),
        setup.clone(),
        config,
        &mut |report, view| {
            on_frame(report);
            if failed.is_none()
                && let Err(e) = recording.frame(sequence, report, view)
            {
                failed = Some(e);
            }
        },
    )?;
    if let Some(e) = failed {
        return Err(e.context(format!("logging into {}", path.display())));
    }
    Ok((report, Some(recording)))
}

/// Without the `rerun` feature, `--rerun` is an error that says how to get it.
#[cfg(not(feature = "rerun"))]
fn observed_run(
    path: &Path,
    _: &Arc<Sequence>,
    _: &SequenceSetup,
    _: &SystemConfig,
    _: &mut dyn FnMut(&FrameReport),
) -> Result<(RunReport, Option<Recording>)> {
    Err(without_rerun(path))
}

/// The error of `--rerun` in a build without the `rerun` feature.
#[cfg(not(feature = "rerun"))]
fn without_rerun(path: &Path) -> anyhow::Error {
    anyhow::anyhow!(
        "--rerun {}: this slam was built without the Rerun viewer; build it with `cargo build --release -p slam-cli -F rerun`",
        path.display()
    )
}

/// The built-in sequence: the synthetic route of `slam synth`, seed 1.
const BUILTIN_FRAMES: usize = 800;

fn cache_dir(args: &RunArgs) -> PathBuf {
    default_cache(args.cache.as_deref())
}

/// `--cache`, or the folder in the system's temporary directory every command shares.
pub(crate) fn default_cache(cache: Option<&Path>) -> PathBuf {
    cache.map_or_else(|| std::env::temp_dir().join("dataflow-orb-slam-synth"), Path::to_path_buf)
}

/// The vocabulary of `--vocabulary`, with a line saying which.
fn load_vocabulary(args: &RunArgs) -> Result<(Option<Arc<Vocabulary>>, String)> {
    vocabulary_from(&args.vocabulary, &cache_dir(args))
}

/// The vocabulary `spec` names (`builtin`, `none` or a file), with a line saying which.
pub(crate) fn vocabulary_from(spec: &str, cache: &Path) -> Result<(Option<Arc<Vocabulary>>, String)> {
    match spec {
        "none" => Ok((None, "none".into())),
        "builtin" => {
            let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
            let progress =
                Progress::new("training the built-in vocabulary", vocabulary::BUILTIN_TRAINING_FRAMES);
            let (v, path, built) = vocabulary::builtin(cache, threads, &|d| progress.update(d))
                .context("building the built-in vocabulary")?;
            if !built {
                eprintln!("built-in vocabulary: {} (cached)", path.display());
            }
            Ok((Some(Arc::new(v)), format!("builtin ({})", path.display())))
        }
        file => {
            let v = Vocabulary::load(Path::new(file))?;
            Ok((Some(Arc::new(v)), file.to_string()))
        }
    }
}

fn open_dataset(args: &RunArgs) -> Result<(Arc<Sequence>, Option<PathBuf>)> {
    let (root, format) = match &args.dataset {
        Some(root) if args.world.is_given() => {
            bail!(
                "--tier, --with, --without, --motion-blur-ms, --rolling-shutter-ms and --textures make the built-in sequence; {} is a dataset of its own",
                root.display()
            )
        }
        Some(root) => {
            let format = match args.format {
                Some(FormatArg::Kitti) => DatasetFormat::Kitti,
                Some(FormatArg::Euroc) => DatasetFormat::Euroc,
                Some(FormatArg::Tum) => DatasetFormat::Tum,
                None => Sequence::detect_format(root)?,
            };
            (root.clone(), format)
        }
        None => {
            let frames = args.frames.unwrap_or(BUILTIN_FRAMES);
            if frames == 0 {
                bail!("--frames must be at least 1");
            }
            let mut config = SynthConfig::kitti_like(0, 1);
            config.trajectory = builtin_trajectory(frames);
            let config = args.world.apply(config)?;
            let (layout, format) = match args.mode {
                // Monocular reads the left images of the stereo rendering (one cache for both).
                ModeArg::Stereo | ModeArg::Mono => (Layout::KittiStereo, DatasetFormat::Kitti),
                ModeArg::Rgbd => (Layout::TumRgbd, DatasetFormat::Tum),
            };
            let cache = cache_dir(args);
            let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
            let progress = Progress::new("rendering the built-in sequence", frames);
            let (dir, rendered) = cached_sequence(&cache, &config, layout, threads, &|d| progress.update(d))
                .with_context(|| format!("rendering the built-in sequence into {}", cache.display()))?;
            if !rendered {
                eprintln!("built-in sequence: {} (cached)", dir.display());
            }
            (dir, format)
        }
    };
    let settings = args.settings.clone().or_else(|| {
        let inside = root.join("settings.yaml");
        inside.is_file().then_some(inside)
    });
    let sequence = Sequence::open(&root, format).with_context(|| format!("opening {}", root.display()))?;
    Ok((Arc::new(sequence), settings))
}

/// A flag SIGINT and SIGTERM raise, so that the run stops at the next frame and writes what it
/// has; a second signal while it is up ends the process at once (exit status 1).
fn stop_on_signals() -> Result<Arc<std::sync::atomic::AtomicBool>> {
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        // The shutdown check first: it acts when the flag is already up.
        signal_hook::flag::register_conditional_shutdown(signal, 1, Arc::clone(&stop))
            .context("installing the signal handler")?;
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("installing the signal handler")?;
    }
    Ok(stop)
}

/// The median spacing of the timestamps as a rate, or 10 Hz (KITTI) when they say nothing.
pub(crate) fn rate_of(sequence: &Sequence) -> f64 {
    let mut steps: Vec<f64> = sequence
        .frames()
        .windows(2)
        .map(|w| w[1].timestamp_s - w[0].timestamp_s)
        .filter(|d| *d > 0.0)
        .collect();
    steps.sort_by(f64::total_cmp);
    steps.get(steps.len() / 2).map_or(10.0, |d| 1.0 / d)
}

pub(crate) fn run(args: &RunArgs) -> Result<()> {
    #[cfg(not(feature = "rerun"))]
    if let Some(path) = &args.rerun {
        return Err(without_rerun(path));
    }
    let (sequence, settings_path) = open_dataset(args)?;
    for warning in sequence.warnings() {
        eprintln!("warning: {warning}");
    }
    let settings = settings_path.as_deref().map(Settings::read).transpose()?;
    let mode = match args.mode {
        ModeArg::Stereo => Mode::Stereo,
        ModeArg::Rgbd => Mode::Rgbd,
        ModeArg::Mono => Mode::Monocular,
    };
    let setup = SequenceSetup::new(&sequence, settings.as_ref(), mode)
        .with_context(|| format!("setting up {}", sequence.root().display()))?;
    let rate = match args.rate {
        Some(r) if !(r > 0.0 && r.is_finite()) => bail!("--rate must be positive, got {r}"),
        Some(r) => r,
        None => rate_of(&sequence),
    };
    let (vocabulary, vocabulary_name) = load_vocabulary(args)?;
    let initial_map = load_initial_map(args, &setup, vocabulary.as_deref())?;
    let config = system_config(args, mode, rate, vocabulary, initial_map)?;
    let total = args.frames.map_or(sequence.len(), |n| n.min(sequence.len()));
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let progress = Progress::new("tracking", total);
    let mut done = 0;
    // Resident memory after each frame, for frames.csv (where /proc/self/status exists).
    let mut resident_kib = Vec::with_capacity(total);
    let mut on_frame = |report: &FrameReport| {
        done += 1;
        resident_kib.push(process_memory_kib("VmRSS"));
        for warning in &report.warnings {
            // A closed stderr must not stop the run.
            let _ = writeln!(std::io::stderr(), "warning: {warning}");
        }
        progress.update(done);
    };
    let (report, recording) = match &args.rerun {
        None => (run_sequence(Arc::clone(&sequence), setup.clone(), &config, &mut on_frame)?, None),
        Some(path) => observed_run(path, &sequence, &setup, &config, &mut on_frame)?,
    };
    if let Some(path) = &args.save_map {
        slam::map_file::save_map(path, &report.map.read(), &setup, config.vocabulary.as_deref())?;
    }

    let estimate = report.trajectory();
    let map_files = write_trajectories(&args.out, &report, &estimate)?;
    let evaluation = sequence.ground_truth().and_then(|gt| evaluate(gt, &estimate, &sequence, mode));
    let mut summary = summary_json(args, &sequence, &config, &report, evaluation.as_ref());
    summary["vocabulary"] = json!(vocabulary_name);
    summary["peak_resident_mib"] = json!(process_memory_kib("VmHWM").map(|k| k as f64 / 1024.0));
    let text = serde_json::to_string_pretty(&summary)?;
    dataset_io::write_atomically(&args.out.join("summary.json"), format!("{text}\n").as_bytes())?;
    dataset_io::write_atomically(
        &args.out.join("frames.csv"),
        frames_csv(&report, &resident_kib).as_bytes(),
    )?;
    #[cfg(feature = "rerun")]
    if let (Some(recording), Some(path)) = (recording, &args.rerun) {
        let truth = sequence.ground_truth().zip(evaluation.as_ref()).map(|(t, e)| (t, &e.alignment));
        recording.finish(&estimate, truth)?;
        eprintln!("wrote the Rerun recording {}", path.display());
    }
    #[cfg(not(feature = "rerun"))]
    debug_assert!(recording.is_none(), "no recording without the rerun feature");
    let plot_path = args.out.join("trajectory.svg");
    write_plot(&plot_path, &report, sequence.ground_truth(), &estimate, evaluation.as_ref(), mode)?;
    let mut written = format!(
        "trajectory_kitti.txt, trajectory_tum.txt{map_files}, summary.json, frames.csv, trajectory.svg"
    );
    if let Some(profiler) = &config.profiler {
        written += &write_trace(&args.out, profiler, args.trace_frames.min(report.frames.len() as u64))?;
    }
    if report.stopped {
        println!(
            "stopped by a signal after {} of {total} frames; what was done is written",
            report.frames.len()
        );
    }
    print!("{}", table(&report, evaluation.as_ref(), mode));
    if let Some(path) = &args.save_map {
        println!(
            "map    {} keyframes, {} points saved to {}",
            report.keyframes,
            report.map_points,
            path.display()
        );
    }
    println!("wrote {}/{{{written}}}", args.out.display());
    Ok(())
}

/// The map to start from (`--load-map`), its size and load time said on stderr.
fn load_initial_map(
    args: &RunArgs,
    setup: &SequenceSetup,
    vocabulary: Option<&Vocabulary>,
) -> Result<Option<Arc<slam::map::Map>>> {
    let Some(path) = &args.load_map else { return Ok(None) };
    let load_start = std::time::Instant::now();
    let map = slam::map_file::load_map(path, setup, vocabulary)?;
    eprintln!(
        "loaded map: {} keyframes, {} points in {:.0} ms{}",
        map.keyframe_count(),
        map.point_count(),
        load_start.elapsed().as_secs_f64() * 1e3,
        if args.localize { " (localization only)" } else { "" }
    );
    Ok(Some(Arc::new(map)))
}

/// The system's configuration from the command line: frames at `rate` Hz with `--realtime`, a
/// stop flag raised by SIGINT and SIGTERM.
fn system_config(
    args: &RunArgs,
    mode: Mode,
    rate: f64,
    vocabulary: Option<Arc<Vocabulary>>,
    initial_map: Option<Arc<slam::map::Map>>,
) -> Result<SystemConfig> {
    let defaults = TrackerConfig::default();
    Ok(SystemConfig {
        mode,
        backend: match args.backend {
            BackendArg::Cpu => Backend::Cpu,
            BackendArg::Gpu => Backend::Gpu,
        },
        tracker: TrackerConfig {
            localization_only: args.localize,
            confirm_relocalization: if args.orbslam2_recovery { 1 } else { defaults.confirm_relocalization },
            new_map_after: if args.orbslam2_recovery { 0 } else { defaults.new_map_after },
            weigh_rival_motions: !args.orbslam2_recovery,
            ..defaults
        },
        mapping: (!args.no_mapping).then(|| {
            let defaults = MappingConfig::default();
            MappingConfig { ba_threads: args.ba_threads.map_or(defaults.ba_threads, usize::from), ..defaults }
        }),
        pipeline: !args.no_pipeline,
        realtime_rate_hz: args.realtime.then_some(rate),
        kept_frames: args.replay_kept.as_deref().map(crate::kept_frames::read).transpose()?.map(Arc::new),
        max_frames: args.frames,
        mapping_schedule: args.schedule.schedule(),
        vocabulary,
        loop_correction: !args.no_loop_correction,
        global_ba: !args.no_global_ba,
        confirm_loops: !args.orbslam2_recovery,
        initial_map,
        stop: Some(stop_on_signals()?),
        profiler: (args.trace_frames > 0).then(|| Arc::new(Profiler::bounded(true, args.trace_frames))),
    })
}

/// Writes the first map's trajectories (every frame's in KITTI format, the tracked frames',
/// `estimate`, in TUM) and those of the maps never merged into it; returns the extra files'
/// names, each with a leading `, `.
fn write_trajectories(out: &Path, report: &RunReport, estimate: &Trajectory) -> Result<String> {
    let every = report.every_frame_trajectory();
    dataset_io::write_trajectory(&out.join("trajectory_kitti.txt"), &every, TrajectoryFormat::Kitti)?;
    dataset_io::write_trajectory(&out.join("trajectory_tum.txt"), estimate, TrajectoryFormat::Tum)?;
    // Maps of the atlas never merged into the first: their own world, their own files.
    let mut map_files = String::new();
    for m in report.frame_maps().into_iter().filter(|&m| m != 0) {
        let (kitti, tum) = (format!("trajectory_map{m}_kitti.txt"), format!("trajectory_map{m}_tum.txt"));
        let every = report.every_frame_map_trajectory(m);
        dataset_io::write_trajectory(&out.join(&kitti), &every, TrajectoryFormat::Kitti)?;
        let own = report.map_trajectory(m);
        dataset_io::write_trajectory(&out.join(&tum), &own, TrajectoryFormat::Tum)?;
        map_files += &format!(", {kitti}, {tum}");
    }
    Ok(map_files)
}

/// Writes the dataflow trace (`trace.json`) and the timeline of the last three of the `traced`
/// frames (steady state, past the start); returns the files' names, each with a leading `, `.
fn write_trace(out: &Path, profiler: &Profiler, traced: u64) -> Result<String> {
    dataset_io::write_atomically(&out.join("trace.json"), profiler.to_chrome_trace().as_bytes())?;
    let mut written = String::from(", trace.json");
    if let Some(svg) = profiler.to_timeline_svg(traced.saturating_sub(3)..traced, 1400.0) {
        dataset_io::write_atomically(&out.join("timeline.svg"), svg.as_bytes())?;
        written.push_str(", timeline.svg");
    }
    Ok(written)
}

/// How a run of `mode` is aligned to the ground truth before scoring: SE(3), or Sim(3) for a
/// monocular run (its map has no metric scale).
pub(crate) fn alignment_of(mode: Mode) -> AlignMode {
    if mode == Mode::Monocular { AlignMode::Sim3 } else { AlignMode::Se3 }
}

/// The alignment's name in what a run prints and writes.
pub(crate) fn alignment_name(mode: Mode) -> &'static str {
    if mode == Mode::Monocular { "Sim(3)" } else { "SE(3)" }
}

/// ATE and RPE per 100 m of the tracked frames, aligned as [`alignment_of`] says; `None` when
/// nothing can be paired.
pub(crate) fn evaluate(
    ground_truth: &Trajectory,
    estimate: &Trajectory,
    sequence: &Sequence,
    mode: Mode,
) -> Option<Evaluation> {
    // KITTI ground truth has no timestamps of its own: it takes the frames'.
    let reference = if ground_truth.timestamps_s().is_some() {
        ground_truth.clone()
    } else {
        let times: Vec<f64> = sequence.frames().iter().map(|f| f.timestamp_s).collect();
        ground_truth.clone().with_timestamps(times).ok()?
    };
    if estimate.len() < 2 {
        return None;
    }
    let options = EvalOptions {
        align: alignment_of(mode),
        delta: Delta::Metres(100.0),
        frame_times_s: Some(sequence.frames().iter().map(|f| f.timestamp_s).collect()),
        ..EvalOptions::default()
    };
    metrics::evaluate(&reference, estimate, &options).ok()
}

/// A figure of this process's memory from `/proc/self/status` (`VmRSS`: resident now, `VmHWM`:
/// peak resident), KiB; `None` where the file does not exist (not Linux).
fn process_memory_kib(field: &str) -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find_map(|l| l.strip_prefix(field)?.strip_prefix(':'))?;
    line.trim().trim_end_matches("kB").trim().parse().ok()
}
