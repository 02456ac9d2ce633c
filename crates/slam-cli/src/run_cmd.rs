//! `slam run`: SLAM on a dataset folder, or on the built-in synthetic sequence.

use std::collections::BTreeSet;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use serde_json::{Value, json};
use slam::dataset_io::{self, DatasetFormat, Sequence, Settings, TrajectoryFormat};
use slam::geometry::Trajectory;
use slam::geometry::nalgebra::Point3;
use slam::loop_closing::Vocabulary;
use slam::mapping::MappingConfig;
use slam::metrics::{self, AlignMode, Delta, EvalOptions, Evaluation, plot};
use slam::synth::{Layout, SynthConfig, builtin_trajectory, cached_sequence};
use slam::system::{Backend, FrameReport, Mode, RunReport, SequenceSetup, SystemConfig, run_sequence};
use slam::tracking::tracker::{TrackerConfig, TrackingState};
use slam::vocabulary;
use slam::vx_graph::Profiler;

use crate::eval::{mean, median};
use crate::progress::Progress;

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
    dataset: Option<PathBuf>,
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
    /// Run local mapping on its own thread beside tracking (ORB-SLAM2's layout) instead of in
    /// lock-step after each keyframe; the trajectory then depends on thread timing.
    #[arg(long, conflicts_with_all = ["no_mapping", "deterministic"])]
    mapping_thread: bool,
    /// Same trajectory to the last bit on every run (local mapping in lock-step; the default).
    #[arg(long)]
    deterministic: bool,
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
    let load_start = std::time::Instant::now();
    let initial_map = match &args.load_map {
        Some(path) => Some(Arc::new(slam::map_file::load_map(path, &setup, vocabulary.as_deref())?)),
        None => None,
    };
    if let Some(map) = &initial_map {
        eprintln!(
            "loaded map: {} keyframes, {} points in {:.0} ms{}",
            map.keyframe_count(),
            map.point_count(),
            load_start.elapsed().as_secs_f64() * 1e3,
            if args.localize { " (localization only)" } else { "" }
        );
    }
    let defaults = TrackerConfig::default();
    let config = SystemConfig {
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
        max_frames: args.frames,
        mapping_thread: args.mapping_thread && !args.deterministic,
        vocabulary,
        loop_correction: !args.no_loop_correction,
        global_ba: !args.no_global_ba,
        confirm_loops: !args.orbslam2_recovery,
        initial_map,
        stop: Some(stop_on_signals()?),
        profiler: (args.trace_frames > 0).then(|| Arc::new(Profiler::bounded(true, args.trace_frames))),
    };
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
    dataset_io::write_trajectory(
        &args.out.join("trajectory_kitti.txt"),
        &report.every_frame_trajectory(),
        TrajectoryFormat::Kitti,
    )?;
    dataset_io::write_trajectory(&args.out.join("trajectory_tum.txt"), &estimate, TrajectoryFormat::Tum)?;
    // Maps of the atlas never merged into the first: their own world, their own files.
    let mut map_files = String::new();
    for m in report.frame_maps().into_iter().filter(|&m| m != 0) {
        let (kitti, tum) = (format!("trajectory_map{m}_kitti.txt"), format!("trajectory_map{m}_tum.txt"));
        let every = report.every_frame_map_trajectory(m);
        dataset_io::write_trajectory(&args.out.join(&kitti), &every, TrajectoryFormat::Kitti)?;
        let own = report.map_trajectory(m);
        dataset_io::write_trajectory(&args.out.join(&tum), &own, TrajectoryFormat::Tum)?;
        map_files += &format!(", {kitti}, {tum}");
    }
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
        dataset_io::write_atomically(&args.out.join("trace.json"), profiler.to_chrome_trace().as_bytes())?;
        written.push_str(", trace.json");
        // The picture: the last three frames of the traced ones (steady state, past the start).
        let end = args.trace_frames.min(report.frames.len() as u64);
        if let Some(svg) = profiler.to_timeline_svg(end.saturating_sub(3)..end, 1400.0) {
            dataset_io::write_atomically(&args.out.join("timeline.svg"), svg.as_bytes())?;
            written.push_str(", timeline.svg");
        }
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

/// How a run of `mode` is aligned to the ground truth before scoring: SE(3), or Sim(3) for a
/// monocular run (its map has no metric scale).
pub(crate) fn alignment_of(mode: Mode) -> AlignMode {
    if mode == Mode::Monocular { AlignMode::Sim3 } else { AlignMode::Se3 }
}

/// The alignment's name in what a run prints and writes.
fn alignment_name(mode: Mode) -> &'static str {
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

/// One line per input frame: what happened to it, how long it took, the map's size after it and
/// the process's resident memory (MiB, empty where unknown).
fn frames_csv(report: &RunReport, resident_kib: &[Option<u64>]) -> String {
    let mut out = String::from(
        "index,timestamp_s,state,tracked_points,keyframe,extract_ms,track_ms,map_wait_ms,mapping_ms,local_ba_ms,ba_keyframes,ba_points,culled_keyframes,map_keyframes,map_points,refused_loops,resident_mib\n",
    );
    for (i, f) in report.frames.iter().enumerate() {
        let resident = resident_kib
            .get(i)
            .copied()
            .flatten()
            .map_or(String::new(), |k| format!("{:.1}", k as f64 / 1024.0));
        let mapping = f.keyframe.as_ref().and_then(|k| k.mapping);
        let state = match (f.dropped, f.state) {
            (true, _) => "dropped",
            (false, TrackingState::Ok) => "ok",
            (false, TrackingState::Lost) => "lost",
            (false, TrackingState::Relocalizing) => "relocalizing",
            (false, TrackingState::NotInitialized) => "not_initialized",
        };
        out += &format!(
            "{},{:.6},{state},{},{},{:.3},{:.3},{:.3},{:.3},{:.3},{},{},{},{},{},{},{resident}\n",
            f.index,
            f.timestamp_s,
            f.tracked_points,
            u8::from(f.new_keyframe),
            f.extract_ms,
            f.track_ms,
            f.map_wait_ms,
            mapping.map_or(0.0, |m| m.total_ms),
            mapping.map_or(0.0, |m| m.ba_ms),
            mapping.map_or(0, |m| m.ba_keyframes),
            mapping.map_or(0, |m| m.ba_points),
            mapping.map_or(0, |m| m.culled_keyframes),
            f.map_keyframes,
            f.map_points,
            f.keyframe.as_ref().map_or(0, |k| k.refused_loops.len())
        );
    }
    out
}

/// The atlas's maps for `summary.json`.
fn maps_json(report: &RunReport) -> Value {
    let map = report.map.read();
    let frame_of = |k| map.keyframe(k).map(|kf| kf.frame_index);
    map.maps()
        .iter()
        .enumerate()
        .map(|(i, m)| {
            json!({
                "map": i,
                "first_frame": frame_of(m.root),
                "frames": report.frames.iter().filter(|f| f.map == Some(i) && f.camera_from_world.is_some()).count(),
                "merged_into": m.merged_into.map(|(into, _)| into),
                "merged_at_frame": m.merged_into.and(report.merged_at_frame(i)),
            })
        })
        .collect()
}

/// Per-frame figures of the processed frames.
pub(crate) struct Timings {
    pub(crate) extract_ms: Vec<f64>,
    pub(crate) track_ms: Vec<f64>,
    /// Of the tracking time, the wait for the map.
    pub(crate) map_wait_ms: Vec<f64>,
    /// Local mapping of the frames that made a keyframe.
    pub(crate) mapping_ms: Vec<f64>,
    fps: Vec<f64>,
}

pub(crate) fn timings(report: &RunReport) -> Timings {
    let processed: Vec<&FrameReport> = report.frames.iter().filter(|f| !f.dropped).collect();
    Timings {
        extract_ms: processed.iter().map(|f| f.extract_ms).collect(),
        track_ms: processed.iter().map(|f| f.track_ms).collect(),
        map_wait_ms: processed.iter().map(|f| f.map_wait_ms).collect(),
        mapping_ms: report.mapping_reports().map(|m| m.total_ms).collect(),
        fps: processed
            .iter()
            .map(|f| {
                let mapping_ms = f.keyframe.as_ref().and_then(|k| k.mapping).map_or(0.0, |m| m.total_ms);
                1e3 / (f.extract_ms + f.track_ms + mapping_ms).max(1e-6)
            })
            .collect(),
    }
}

/// `tx ty tz qx qy qz qw` of a pose.
pub(crate) fn pose_array(pose: &slam::geometry::Se3) -> [f64; 7] {
    let (t, q) = (pose.translation.vector, pose.rotation.coords);
    [t.x, t.y, t.z, q.x, q.y, q.z, q.w]
}

fn summary_json(
    args: &RunArgs,
    sequence: &Sequence,
    config: &SystemConfig,
    report: &RunReport,
    evaluation: Option<&Evaluation>,
) -> Value {
    let t = timings(report);
    let lost = report.frames.iter().filter(|f| f.is_lost()).count();
    let dropped = report.frames.len() - report.processed();
    json!({
        "dataset": args.dataset.as_ref().map_or_else(
            || format!("built-in synthetic ({})", sequence.root().display()),
            |d| d.display().to_string(),
        ),
        "mode": format!("{:?}", config.mode).to_lowercase(),
        "backend": report.backend,
        "pipeline": config.pipeline,
        "mapping_thread": config.mapping_thread,
        "ba_threads": config.mapping.map(|m| m.ba_threads),
        "realtime_rate_hz": config.realtime_rate_hz,
        "frames": report.frames.len(),
        "processed": report.processed(),
        "tracked": report.tracked(),
        "dropped": dropped,
        "lost": lost,
        "relocalizations": report.relocalizations,
        "refused_relocalizations": report.refused_relocalizations,
        // Frames placed by a second rigid motion among their matches (traffic keeping pace with
        // the camera outvoting the street) rather than by the motion from the last pose.
        "rival_motions": report.rival_motions,
        // The maps of the atlas: the frame each started at, the frames whose poses ended in it,
        // and the map it was merged into (at which frame's keyframe), if it was.
        "maps": maps_json(report),
        // Loops detected: frame of the new keyframe, frame of the keyframe it matched, RANSAC
        // inliers, matches after projection, how far the loop moves the new keyframe and the
        // path between the two (map units); then what each correction did.
        "loops": report.loops().map(|l| json!({
            "frame": l.frames.0, "matched_frame": l.frames.1, "inliers": l.inliers, "matches": l.matches,
            "correction": l.correction, "path_length": l.path_length,
            // The loop's estimated similarity `current_from_matched`: tx ty tz (m), qx qy qz qw,
            // and its scale (1 unless monocular).
            "current_from_matched": pose_array(&slam::geometry::Se3::from_parts(
                l.current_from_matched.translation.into(),
                l.current_from_matched.rotation,
            )),
            "current_from_matched_scale": l.current_from_matched.scale,
        })).collect::<Vec<_>>(),
        // Loop candidates that held on the new keyframe but not on its best covisible
        // keyframes: frame of the new keyframe, of the matched one, neighbours that confirmed.
        "refused_loops": report.refused_loops().map(|l| json!({
            "frame": l.frames.0, "matched_frame": l.frames.1, "neighbours_confirmed": l.confirmed,
        })).collect::<Vec<_>>(),
        // Seams of merges crossed again away from the merge place, each closed by a global BA:
        // the crossing keyframe's frame, the two maps, the frame of the best keyframe of each
        // side, the points it saw of each.
        "seams": report.seams().map(|s| json!({
            "frame": s.frame_index,
            "maps": [s.seam.into, s.seam.merged],
            "side_frames": [s.side_frames.0, s.side_frames.1],
            "points": [s.points.0, s.points.1],
        })).collect::<Vec<_>>(),
        "loop_corrections": report.loop_corrections().map(|c| json!({
            "keyframes_moved": c.corrected_keyframes, "fused_points": c.fused_points,
            "neighbourhood_fused": c.neighbourhood_fused,
            "graph_vertices": c.graph_vertices, "graph_edges": c.graph_edges,
            "cost_before": c.cost.0, "cost_after": c.cost.1, "ms": c.ms,
        })).collect::<Vec<_>>(),
        // Global BAs written back: the loop keyframe, the optimized copy, what followed it.
        "global_bas": report.global_bas().map(|g| json!({
            "loop_keyframe": g.loop_keyframe, "keyframes": g.keyframes, "points": g.points,
            "propagated_keyframes": g.propagated_keyframes, "propagated_points": g.propagated_points,
            "cost_before": g.cost.0, "cost_after": g.cost.1, "solve_ms": g.solve_ms, "apply_ms": g.apply_ms,
        })).collect::<Vec<_>>(),
        "keyframes": report.keyframes,
        "map_points": report.map_points,
        "setup_s": report.setup_s,
        "wall_s": report.wall_s,
        "fps_mean": report.processed() as f64 / report.wall_s.max(1e-9),
        // 1 / (extraction + tracking + mapping) of the median frame: a latency, not a throughput.
        "fps_median_from_latency": median(&t.fps),
        "stage_ms": {
            "extract_mean": mean(&t.extract_ms), "extract_median": median(&t.extract_ms),
            "track_mean": mean(&t.track_ms), "track_median": median(&t.track_ms),
            "map_wait_mean": mean(&t.map_wait_ms), "map_wait_median": median(&t.map_wait_ms),
            "mapping_per_keyframe_mean": mean(&t.mapping_ms),
            "mapping_per_keyframe_median": median(&t.mapping_ms),
        },
        "evaluation": evaluation.map(|e| json!({
            "alignment": alignment_name(config.mode),
            "path_length_m": e.path_length_m,
            "ate_rmse_m": e.ape_translation.rmse,
            "ate_percent_of_path": 100.0 * e.ape_translation.rmse / e.path_length_m.max(1e-9),
            "ate_rotation_rmse_deg": e.ape_rotation_deg.rmse,
            "rpe_100m_rmse_m": e.rpe_translation.map(|s| s.rmse),
            "rpe_100m_percent": e.rpe_translation.map(|s| s.rmse),
            "rpe_100m_rotation_rmse_deg": e.rpe_rotation_deg.map(|s| s.rmse),
            "rpe_100m_pairs": e.rpe_translation.map_or(0, |s| s.count),
            "coverage_percent": 100.0 * e.coverage,
        })),
    })
}

/// The top view: ground truth and estimate (aligned to it when there is one), over the map's
/// points and a line between the two places of each loop, all in the same frame.
fn write_plot(
    path: &Path,
    report: &RunReport,
    ground_truth: Option<&Trajectory>,
    estimate: &Trajectory,
    evaluation: Option<&Evaluation>,
    mode: Mode,
) -> Result<()> {
    let align = |p: Point3<f64>| evaluation.map_or(p, |e| e.alignment.transform_point(&p));
    let points: Vec<Point3<f64>> = {
        let map = report.map.read();
        map.point_ids().filter_map(|p| map.point(p)).map(|mp| align(mp.position)).collect()
    };
    let centre = |frame: usize| {
        let pose = report.frames.get(frame)?.camera_from_world?;
        Some(align(Point3::from(pose.inverse().translation.vector)))
    };
    let loops: Vec<_> =
        report.loops().filter_map(|l| Some((centre(l.frames.0)?, centre(l.frames.1)?))).collect();
    let overlay = plot::Overlay { points: &points, segments: &loops };
    let svg = match (evaluation, ground_truth) {
        (Some(e), _) => plot::top_view_svg_over(
            &format!("slam run — ATE {:.3} m over {:.0} m", e.ape_translation.rmse, e.path_length_m),
            &[
                plot::Series {
                    label: "ground truth",
                    trajectory: &e.reference,
                    colour: "#666666",
                    dashed: true,
                },
                plot::Series {
                    label: &format!("estimate ({}-aligned)", alignment_name(mode)),
                    trajectory: &e.aligned_estimate,
                    colour: "#1f77b4",
                    dashed: false,
                },
            ],
            &overlay,
        ),
        _ => plot::top_view_svg_over(
            "slam run — estimate",
            &[plot::Series { label: "estimate", trajectory: estimate, colour: "#1f77b4", dashed: false }],
            &overlay,
        ),
    };
    Ok(dataset_io::write_atomically(path, svg.as_bytes())?)
}

fn table(report: &RunReport, evaluation: Option<&Evaluation>, mode: Mode) -> String {
    let t = timings(report);
    let lost = report.frames.iter().filter(|f| f.is_lost()).count();
    let mut out = format!(
        "frames {}   tracked {}   dropped {}   lost {}   keyframes {}   map points {}\n",
        report.frames.len(),
        report.tracked(),
        report.frames.len() - report.processed(),
        lost,
        report.keyframes,
        report.map_points
    );
    out += &format!(
        "speed  {:.1} frames/s over {:.1} s (after {:.2} s of setup)   extract ({}) {:.1} ms, track {:.1} ms a frame, mapping {:.1} ms a keyframe (medians)\n",
        report.processed() as f64 / report.wall_s.max(1e-9),
        report.wall_s,
        report.setup_s,
        report.backend,
        median(&t.extract_ms),
        median(&t.track_ms),
        median(&t.mapping_ms)
    );
    // With a mapping thread: how much of tracking went into waiting for the map.
    if !report.background.is_empty() {
        out += &format!(
            "       tracking waited {:.2} ms a frame for the map (mean; {:.1} % of tracking)\n",
            mean(&t.map_wait_ms),
            100.0 * t.map_wait_ms.iter().sum::<f64>() / t.track_ms.iter().sum::<f64>().max(1e-9)
        );
    }
    let loops: Vec<String> =
        report.loops().map(|l| format!("{}→{} ({} matches)", l.frames.0, l.frames.1, l.matches)).collect();
    let corrected = report.loop_corrections().count();
    let refused: Vec<String> =
        report.refused_loops().map(|l| format!("{}→{}", l.frames.0, l.frames.1)).collect();
    if report.relocalizations + report.refused_relocalizations > 0 || !loops.is_empty() || !refused.is_empty()
    {
        out += &format!(
            "places relocalized {} (refused {})   loops detected {}{}{}, {corrected} corrected",
            report.relocalizations,
            report.refused_relocalizations,
            loops.len(),
            if loops.is_empty() { "" } else { ": frames " },
            loops.join(", ")
        );
        if !refused.is_empty() {
            out += &format!("   refused {} (unconfirmed): {}", refused.len(), refused.join(", "));
        }
        out.push('\n');
    }
    if report.rival_motions > 0 {
        out += &format!(
            "rival motions {} (frames placed by a second motion among their matches that covered more of the image)\n",
            report.rival_motions
        );
    }
    let map = report.map.read();
    if map.maps().len() > 1 {
        let frame_of = |k| map.keyframe(k).map_or(String::from("?"), |kf| kf.frame_index.to_string());
        let described: Vec<String> = map
            .maps()
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let merged = m.merged_into.map_or(String::new(), |(into, _)| {
                    let at = report.merged_at_frame(i).map_or(String::from("?"), |f| f.to_string());
                    format!(", merged into map {into} at frame {at}")
                });
                format!("{i} from frame {}{merged}", frame_of(m.root))
            })
            .collect();
        out += &format!("maps   {}: {}\n", described.len(), described.join("; "));
        for s in report.seams() {
            out += &format!(
                "       seam of maps {} and {} crossed at frame {} ({} and {} points seen), closed by a global BA\n",
                s.seam.into, s.seam.merged, s.frame_index, s.points.0, s.points.1
            );
        }
    }
    drop(map);
    let seam_keyframes: BTreeSet<_> = report.seams().map(|s| s.keyframe).collect();
    for g in report.global_bas() {
        out += &format!(
            "global BA after the {} at keyframe {}: {} keyframes, {} points in {:.0} ms ({} keyframe{}, {} points made meanwhile followed)\n",
            if seam_keyframes.contains(&g.loop_keyframe) { "seam crossing" } else { "loop" },
            g.loop_keyframe,
            g.keyframes,
            g.points,
            g.solve_ms,
            g.propagated_keyframes,
            if g.propagated_keyframes == 1 { "" } else { "s" },
            g.propagated_points
        );
    }
    if let Some(e) = evaluation {
        out += &format!(
            "ATE    {:.3} m ({:.3} % of {:.0} m, {}-aligned)   rotation {:.3}°\n",
            e.ape_translation.rmse,
            100.0 * e.ape_translation.rmse / e.path_length_m.max(1e-9),
            e.path_length_m,
            alignment_name(mode),
            e.ape_rotation_deg.rmse
        );
        match e.rpe_translation {
            Some(s) => out += &format!("RPE    {:.3} m per 100 m ({} pairs)\n", s.rmse, s.count),
            None => out += "RPE    path shorter than 100 m\n",
        }
        out += &format!("coverage {:.2} % of frames", 100.0 * e.coverage);
        if report.frame_maps().iter().any(|&m| m != 0) {
            let posed = report.tracked() as f64 / report.frames.len().max(1) as f64;
            out += &format!(" in map 0 ({:.2} % with a pose in some map)", 100.0 * posed);
        }
        out.push('\n');
    }
    out
}
