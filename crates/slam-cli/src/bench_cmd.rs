//! `slam bench paper`: the paper's two tables, rerun. Table I is the speed of each version
//! (frames per second, every frame processed, from the first frame in hand: a GPU's setup before
//! it does not count); Table II its accuracy when frames arrive at the
//! camera rate and a version that falls behind drops them (ATE, RPE per 100 m, % of frames
//! with a pose). Versions: `cpu` (no pipelining), `cpu-pipe`, `gpu`, `gpu-pipe`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use serde_json::{Value, json};
use slam::dataset_io::{self, DatasetFormat, Sequence, Settings, TrajectoryFormat};
use slam::geometry::Trajectory;
use slam::loop_closing::Vocabulary;
use slam::metrics::plot;
use slam::synth::{Layout, SynthConfig, builtin_trajectory, cached_sequence};
use slam::system::{Backend, MappingSchedule, Mode, RunReport, SequenceSetup, SystemConfig, run_sequence};

use crate::eval::median;
use crate::progress::Progress;
use crate::run_cmd::{default_cache, evaluate, vocabulary_from};
use crate::run_output::{pose_array, timings};

/// `slam bench …`.
#[derive(Debug, Args)]
pub(crate) struct BenchArgs {
    #[command(subcommand)]
    command: BenchCommand,
}

#[derive(Debug, Subcommand)]
enum BenchCommand {
    /// The paper's Table I (FPS per version) and Table II (ATE, RPE, coverage at the camera rate).
    Paper(PaperArgs),
    /// The KITTI 03–06 replays in the clean and the hard tier: coverage, ATE, RPE, lost frames,
    /// relocalizations and loops, and how many of them were false.
    Robust(crate::robust_cmd::RobustArgs),
}

#[derive(Debug, Args)]
struct PaperArgs {
    /// KITTI-layout sequence folders (real `dataset/sequences/NN`, or `slam synth` output).
    /// Default: synthetic replays of the KITTI 03–06 paths from --poses-dir, else the built-in
    /// sequence.
    #[arg(long, num_args = 1..)]
    sequences: Vec<PathBuf>,
    /// Where KITTI's `poses/NN.txt` files are, for the default replays.
    #[arg(long, default_value = "../shared/data/kitti/poses")]
    poses_dir: PathBuf,
    /// Sensor modes, comma-separated: `stereo`, `mono` (monocular ATE after a Sim(3) alignment).
    #[arg(long, default_value = "stereo")]
    modes: String,
    /// Versions, comma-separated: cpu, cpu-pipe, gpu, gpu-pipe.
    #[arg(long, default_value = "cpu,cpu-pipe,gpu,gpu-pipe")]
    versions: String,
    /// Runs of each version on each sequence, for each table (the paper: 5).
    #[arg(long, default_value_t = 5)]
    runs: usize,
    /// Tables to make, comma-separated: `1` (every frame, speed; also checks that every version
    /// gives the same trajectory), `2` (frames at the camera rate, accuracy). Table II's runs
    /// take the sequence's length in real time.
    #[arg(long, default_value = "1,2")]
    tables: String,
    /// Camera rate of Table II, Hz (KITTI: 10).
    #[arg(long, default_value_t = 10.0)]
    realtime_rate: f64,
    /// When local mapping runs beside tracking; on the free mapping thread the trajectory
    /// depends on thread timing, so the check that every version gives the same one is not made.
    #[command(flatten)]
    schedule: crate::schedule::ScheduleArgs,
    /// Only the first N frames of each sequence.
    #[arg(long)]
    frames: Option<usize>,
    /// Vocabulary: `builtin`, `none` or a file (as `slam run`).
    #[arg(long, default_value = "builtin")]
    vocabulary: String,
    /// Where rendered sequences and the built-in vocabulary are kept.
    #[arg(long)]
    cache: Option<PathBuf>,
    /// Output folder: table1.md, table2.md, results.json.
    #[arg(long, default_value = "out/paper")]
    out: PathBuf,
}

pub(crate) fn run(args: &BenchArgs) -> Result<()> {
    match &args.command {
        BenchCommand::Paper(paper) => run_paper(paper),
        BenchCommand::Robust(robust) => crate::robust_cmd::run(robust),
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Version {
    name: &'static str,
    backend: Backend,
    pipeline: bool,
}

const VERSIONS: [Version; 4] = [
    Version { name: "cpu", backend: Backend::Cpu, pipeline: false },
    Version { name: "cpu-pipe", backend: Backend::Cpu, pipeline: true },
    Version { name: "gpu", backend: Backend::Gpu, pipeline: false },
    Version { name: "gpu-pipe", backend: Backend::Gpu, pipeline: true },
];

/// Marks a GPU version's cell whose runs had no GPU and extracted on the CPU.
const FALLBACK_MARK: &str = " (no GPU)";

/// One sequence of the benchmark.
struct Bench {
    name: String,
    dir: PathBuf,
}

fn sequences(args: &PaperArgs, cache: &Path) -> Result<Vec<Bench>> {
    if !args.sequences.is_empty() {
        return Ok(args
            .sequences
            .iter()
            .map(|d| Bench {
                name: d.file_name().map_or_else(|| d.display().to_string(), |n| n.to_string_lossy().into()),
                dir: d.clone(),
            })
            .collect());
    }
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let render = |name: String, poses: Vec<slam::geometry::Se3>| -> Result<Bench> {
        let mut config = SynthConfig::kitti_like(0, 1);
        config.trajectory = poses;
        if let Some(n) = args.frames {
            config.trajectory.truncate(n);
        }
        let progress = Progress::new(&format!("rendering {name}"), config.trajectory.len());
        let (dir, _) = cached_sequence(cache, &config, Layout::KittiStereo, threads, &|d| progress.update(d))
            .with_context(|| format!("rendering {name} into {}", cache.display()))?;
        Ok(Bench { name, dir })
    };
    let replays: Vec<PathBuf> =
        ["03", "04", "05", "06"].iter().map(|n| args.poses_dir.join(format!("{n}.txt"))).collect();
    if replays.iter().all(|p| p.is_file()) {
        replays
            .iter()
            .map(|p| {
                let poses = dataset_io::read_trajectory(p, TrajectoryFormat::Kitti)?;
                let stem = p.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned());
                render(format!("KITTI {stem} replay"), poses.poses().to_vec())
            })
            .collect()
    } else {
        eprintln!("no KITTI 03–06 poses in {}: benchmarking the built-in sequence", args.poses_dir.display());
        render("built-in".into(), builtin_trajectory(args.frames.unwrap_or(800))).map(|b| vec![b])
    }
}

/// What one run measured.
#[derive(Clone, Debug)]
struct Measured {
    fps: f64,
    ate_m: Option<f64>,
    rpe_100m: Option<f64>,
    coverage: f64,
    dropped: usize,
    backend: String,
    trajectory: Vec<[f64; 7]>,
    /// Medians over the processed frames: extraction and tracking per frame, local mapping per
    /// keyframe (ms).
    stage_ms: [f64; 3],
    /// Keyframes made.
    keyframes: usize,
    /// Ground truth and the estimate aligned to it, for the trajectory plot.
    aligned: Option<(Trajectory, Trajectory)>,
}

fn measure(sequence: &Arc<Sequence>, setup: &SequenceSetup, config: &SystemConfig) -> Result<Measured> {
    let report: RunReport = run_sequence(Arc::clone(sequence), setup.clone(), config, &mut |_| {})?;
    let estimate = report.trajectory();
    let evaluation = sequence.ground_truth().and_then(|gt| evaluate(gt, &estimate, sequence, config.mode));
    let total = config.max_frames.map_or(sequence.len(), |n| n.min(sequence.len()));
    Ok(Measured {
        fps: report.processed() as f64 / report.wall_s.max(1e-9),
        ate_m: evaluation.as_ref().map(|e| e.ape_translation.rmse),
        rpe_100m: evaluation.as_ref().and_then(|e| e.rpe_translation).map(|s| s.rmse),
        coverage: report.tracked() as f64 / total.max(1) as f64,
        dropped: report.frames.len() - report.processed(),
        backend: report.backend.clone(),
        trajectory: report
            .frames
            .iter()
            .filter_map(|f| f.camera_from_world.as_ref().map(pose_array))
            .collect(),
        stage_ms: {
            let t = timings(&report);
            [median(&t.extract_ms), median(&t.track_ms), median(&t.mapping_ms)]
        },
        keyframes: report.keyframes,
        aligned: evaluation.map(|e| (e.reference, e.aligned_estimate)),
    })
}

/// Draws the ground truth (first, dashed) and the estimates aligned to it as a top view into
/// `trajectories-<label as a slug>.svg` in `out`; returns the file's name.
pub(crate) fn write_trajectory_plot(
    out: &Path,
    title: &str,
    label: &str,
    drawn: &[(String, Trajectory)],
) -> Result<String> {
    let series: Vec<plot::Series<'_>> = drawn
        .iter()
        .enumerate()
        .map(|(i, (label, trajectory))| plot::Series {
            label,
            trajectory,
            colour: if i == 0 { "#666666" } else { plot::BAR_COLOURS[(i - 1) % plot::BAR_COLOURS.len()] },
            dashed: i == 0,
        })
        .collect();
    let svg = plot::top_view_svg(title, &series);
    let slug: String =
        label.chars().map(|c| if c.is_ascii_alphanumeric() { c.to_ascii_lowercase() } else { '-' }).collect();
    let name = format!("trajectories-{slug}.svg");
    dataset_io::write_atomically(&out.join(&name), svg.as_bytes())?;
    Ok(name)
}

fn run_paper(args: &PaperArgs) -> Result<()> {
    let plan = PaperPlan::of(args)?;
    let cache = default_cache(args.cache.as_deref());
    let (vocabulary, vocabulary_name): (Option<Arc<Vocabulary>>, String) =
        vocabulary_from(&args.vocabulary, &cache)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let benches = sequences(args, &cache)?;
    // One column group per mode and sequence.
    let columns: Vec<((Mode, &str), &Bench)> =
        plan.modes.iter().flat_map(|&m| benches.iter().map(move |b| (m, b))).collect();
    let mut tables = PaperTables::new(&columns, plan.versions.len());
    let mut results = Vec::new();
    // Table I's medians, one group per column, for the bar chart.
    let mut fps_groups: Vec<(String, Vec<f64>)> = Vec::new();
    let mut plots = Vec::new();
    for &((mode, mode_name), b) in &columns {
        let column = run_column(args, &plan, (mode, mode_name), b, &vocabulary, &mut tables)?;
        results.extend(column.results);
        let label = format!("{} {mode_name}", b.name);
        if !column.drawn.is_empty() {
            let paced_note =
                if plan.table2 { format!(", frames at {} Hz", args.realtime_rate) } else { String::new() };
            plots.push(write_trajectory_plot(
                &args.out,
                &format!("{label}{paced_note}"),
                &label,
                &column.drawn,
            )?);
        }
        fps_groups.push((label, column.fps_medians));
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let layout = match args.schedule.schedule() {
        MappingSchedule::Free => "free mapping thread".to_string(),
        MappingSchedule::Lagged(0) => "lock-step mapping".to_string(),
        MappingSchedule::Lagged(lag) => format!("mapping lagged by {lag} frames"),
    };
    let machine =
        format!("{cores} cores; {layout}; median of {} runs; vocabulary {vocabulary_name}", args.runs);
    let (table1, table2) = tables.finish(&plan.versions, &machine, args.realtime_rate);
    let mut written = Vec::new();
    for (make, name, text) in [(plan.table1, "table1.md", &table1), (plan.table2, "table2.md", &table2)] {
        if make {
            dataset_io::write_atomically(&args.out.join(name), text.as_bytes())?;
            println!("{text}");
            written.push(name.to_string());
        }
    }
    if plan.table1 {
        let groups: Vec<plot::BarGroup<'_>> =
            fps_groups.iter().map(|(label, values)| plot::BarGroup { label, values }).collect();
        let names: Vec<&str> = plan.versions.iter().map(|v| v.name).collect();
        let svg = plot::bar_chart_svg(
            &format!("Table I: frames/s, every frame ({cores} cores, {layout}, median of {})", args.runs),
            "frames per second",
            &names,
            &groups,
        );
        dataset_io::write_atomically(&args.out.join("fps.svg"), svg.as_bytes())?;
        written.push("fps.svg".into());
    }
    written.extend(plots);
    let json: Value = json!({ "machine": machine, "runs": results });
    dataset_io::write_atomically(
        &args.out.join("results.json"),
        format!("{}\n", serde_json::to_string_pretty(&json)?).as_bytes(),
    )?;
    written.push("results.json".into());
    println!("wrote {}/{{{}}}", args.out.display(), written.join(", "));
    Ok(())
}

/// What `bench paper` was asked for, checked: the modes, the versions, the tables.
struct PaperPlan {
    modes: Vec<(Mode, &'static str)>,
    versions: Vec<Version>,
    /// Table I: every frame, as fast as possible.
    table1: bool,
    /// Table II: frames at the camera rate, late ones dropped.
    table2: bool,
}

impl PaperPlan {
    fn of(args: &PaperArgs) -> Result<Self> {
        let modes = args
            .modes
            .split(',')
            .map(|m| match m {
                "stereo" => Ok((Mode::Stereo, "stereo")),
                "mono" => Ok((Mode::Monocular, "mono")),
                other => bail!("--modes {other}: the modes are stereo and mono"),
            })
            .collect::<Result<_>>()?;
        let versions = args
            .versions
            .split(',')
            .map(|v| {
                VERSIONS.iter().copied().find(|x| x.name == v).with_context(|| format!("unknown version {v}"))
            })
            .collect::<Result<_>>()?;
        if args.runs == 0 || args.realtime_rate.is_nan() || args.realtime_rate <= 0.0 {
            bail!("--runs must be at least 1 and --realtime-rate positive");
        }
        let (mut table1, mut table2) = (false, false);
        for t in args.tables.split(',') {
            match t.trim() {
                "1" => table1 = true,
                "2" => table2 = true,
                other => bail!("--tables {other}: the tables are 1 and 2"),
            }
        }
        Ok(Self { modes, versions, table1, table2 })
    }
}

/// One column group (a mode on a sequence) of the tables.
struct Column {
    /// A `results.json` entry per version, then the column's own.
    results: Vec<Value>,
    /// Each version's median frames/s (Table I).
    fps_medians: Vec<f64>,
    /// The ground truth, then each version's first run, aligned (the paced one with Table II).
    drawn: Vec<(String, Trajectory)>,
}

/// Runs every version of `plan` on one column, `args.runs` times each, its cells into `tables`.
fn run_column(
    args: &PaperArgs,
    plan: &PaperPlan,
    (mode, mode_name): (Mode, &str),
    b: &Bench,
    vocabulary: &Option<Arc<Vocabulary>>,
    tables: &mut PaperTables,
) -> Result<Column> {
    let sequence = Arc::new(
        Sequence::open(&b.dir, DatasetFormat::Kitti)
            .with_context(|| format!("opening {}", b.dir.display()))?,
    );
    let settings = Settings::read(&b.dir.join("settings.yaml")).ok();
    let setup = SequenceSetup::new(&sequence, settings.as_ref(), mode)?;
    let mut identical: Option<Vec<[f64; 7]>> = None;
    let mut every_version_same = true;
    let mut column = Column { results: Vec::new(), fps_medians: Vec::new(), drawn: Vec::new() };
    for (row, v) in plan.versions.iter().enumerate() {
        let base = SystemConfig {
            mode,
            backend: v.backend,
            pipeline: v.pipeline,
            max_frames: args.frames,
            mapping_schedule: args.schedule.schedule(),
            vocabulary: vocabulary.clone(),
            ..SystemConfig::default()
        };
        let mut speed = Vec::new();
        let mut paced = Vec::new();
        for run in 0..args.runs {
            eprintln!("{} {mode_name}: {} run {}/{}", b.name, v.name, run + 1, args.runs);
            if plan.table1 {
                let m = measure(&sequence, &setup, &base)?;
                // Every deterministic run of every version gives the same trajectory.
                match &identical {
                    None => identical = Some(m.trajectory.clone()),
                    Some(t) => every_version_same &= *t == m.trajectory,
                }
                speed.push(m);
            }
            if plan.table2 {
                let realtime = SystemConfig { realtime_rate_hz: Some(args.realtime_rate), ..base.clone() };
                paced.push(measure(&sequence, &setup, &realtime)?);
            }
        }
        let fps: Vec<f64> = speed.iter().map(|m| m.fps).collect();
        column.fps_medians.push(median(&fps));
        if let Some((reference, estimate)) = paced.first().or(speed.first()).and_then(|m| m.aligned.clone()) {
            if column.drawn.is_empty() {
                column.drawn.push(("ground truth".into(), reference));
            }
            column.drawn.push((v.name.to_string(), estimate));
        }
        let ate: Vec<f64> = paced.iter().filter_map(|m| m.ate_m).collect();
        let rpe: Vec<f64> = paced.iter().filter_map(|m| m.rpe_100m).collect();
        let coverage: Vec<f64> = paced.iter().map(|m| 100.0 * m.coverage).collect();
        // A GPU version without a GPU extracts on the CPU: its cells say so.
        let fell_back =
            v.backend == Backend::Gpu && speed.iter().chain(&paced).any(|m| !m.backend.starts_with("gpu"));
        tables.add(row, &fps, [&ate, &rpe, &coverage], fell_back);
        column.results.push(json!({
            "sequence": b.name, "mode": mode_name, "dir": b.dir.display().to_string(), "version": v.name,
            "backend": speed.first().or(paced.first()).map(|m| m.backend.clone()),
            "fps": fps, "fps_median": median(&fps),
            // Every-frame runs: median extraction and tracking ms a frame, mapping ms a
            // keyframe, keyframes made.
            "stage_ms": speed.iter().map(|m| m.stage_ms).collect::<Vec<_>>(),
            "keyframes": speed.iter().map(|m| m.keyframes).collect::<Vec<_>>(),
            "realtime_rate_hz": args.realtime_rate,
            "ate_m": ate, "rpe_100m_m": rpe, "coverage_percent": coverage,
            "dropped": paced.iter().map(|m| m.dropped).collect::<Vec<_>>(),
        }));
    }
    column.results.push(json!({
        "sequence": b.name, "mode": mode_name,
        "every_version_same_trajectory":
            (plan.table1 && args.schedule.schedule() != MappingSchedule::Free).then_some(every_version_same),
    }));
    Ok(column)
}

/// Tables I and II as they fill: a header per column group, a row per version.
struct PaperTables {
    table1: String,
    table2: String,
    rows1: Vec<String>,
    rows2: Vec<String>,
    /// A GPU version extracted on the CPU somewhere (its cells are marked).
    any_fallback: bool,
}

impl PaperTables {
    fn new(columns: &[((Mode, &str), &Bench)], versions: usize) -> Self {
        let mut table1 = String::from("| version |");
        let mut table2 = String::from("| version |");
        for ((_, mode_name), b) in columns {
            let _ = write!(table1, " {} {mode_name} |", b.name);
            let _ = write!(table2, " {} {mode_name} ATE (m) | RPE /100 m | frames with a pose |", b.name);
        }
        table1 += "\n| --- |";
        table2 += "\n| --- |";
        for _ in columns {
            table1 += " --- |";
            table2 += " --- | --- | --- |";
        }
        Self {
            table1,
            table2,
            rows1: vec![String::new(); versions],
            rows2: vec![String::new(); versions],
            any_fallback: false,
        }
    }

    /// One version's cells in the next column: its frames/s (Table I), its ATE, RPE and
    /// coverage in percent (Table II), marked when a GPU version `fell_back` to the CPU.
    fn add(&mut self, row: usize, fps: &[f64], [ate, rpe, coverage]: [&[f64]; 3], fell_back: bool) {
        let mark = if fell_back { FALLBACK_MARK } else { "" };
        self.any_fallback |= fell_back;
        let _ = write!(self.rows1[row], " {:.1}{mark} |", median(fps));
        let cell = |values: &[f64]| {
            if values.is_empty() { "—".to_string() } else { format!("{:.3}", median(values)) }
        };
        let _ = write!(self.rows2[row], " {}{mark} | {} | {:.2} % |", cell(ate), cell(rpe), median(coverage));
    }

    /// The two tables in Markdown, titled with `machine` and the camera rate.
    fn finish(mut self, versions: &[Version], machine: &str, realtime_rate: f64) -> (String, String) {
        for (row, v) in versions.iter().enumerate() {
            let _ = write!(self.table1, "\n| {} |{}", v.name, self.rows1[row]);
            let _ = write!(self.table2, "\n| {} |{}", v.name, self.rows2[row]);
        }
        let footnote = if self.any_fallback {
            format!(
                "\n{}: no GPU extraction on this machine, so that version extracted on the CPU\n",
                FALLBACK_MARK.trim()
            )
        } else {
            String::new()
        };
        let table1 = format!(
            "# Table I: frames per second, every frame processed ({machine})\n\n{}\n{footnote}",
            self.table1
        );
        let table2 = format!(
            "# Table II: accuracy with frames at {realtime_rate} Hz, late frames dropped ({machine})\n\n{}\n{footnote}",
            self.table2
        );
        (table1, table2)
    }
}
