//! `slam eval`: evo-compatible trajectory scores.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use serde_json::{Value, json};
use slam::dataset_io::{self, TrajectoryFormat};
use slam::geometry::Trajectory;
use slam::metrics::{self, AlignMode, Delta, EvalOptions, Evaluation, Stats, plot};

#[derive(Clone, Copy, Debug, ValueEnum)]
pub(crate) enum FormatArg {
    Kitti,
    Tum,
    Euroc,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub(crate) enum AlignArg {
    Se3,
    Sim3,
    None,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub(crate) enum DeltaUnit {
    Frames,
    M,
}

#[derive(Args, Debug)]
pub(crate) struct EvalArgs {
    /// Ground-truth trajectory.
    #[arg(long)]
    gt: PathBuf,
    /// Estimated trajectory.
    #[arg(long)]
    est: PathBuf,
    /// Format of both files; guessed from each file's first line when absent.
    #[arg(long, value_enum)]
    format: Option<FormatArg>,
    /// Format of the ground truth, overriding --format.
    #[arg(long, value_enum)]
    gt_format: Option<FormatArg>,
    /// Format of the estimate, overriding --format.
    #[arg(long, value_enum)]
    est_format: Option<FormatArg>,
    /// Timestamps (one per line, seconds, KITTI times.txt) for a KITTI-format ground truth.
    #[arg(long)]
    gt_times: Option<PathBuf>,
    /// Timestamps for a KITTI-format estimate.
    #[arg(long)]
    est_times: Option<PathBuf>,
    /// The sequence's frame timestamps for coverage (default: the ground-truth timestamps).
    #[arg(long)]
    times: Option<PathBuf>,
    /// Alignment of the estimate onto the ground truth before scoring.
    #[arg(long, value_enum, default_value = "se3")]
    align: AlignArg,
    /// RPE pair spacing.
    #[arg(long, default_value_t = 1.0)]
    delta: f64,
    /// Unit of --delta.
    #[arg(long, value_enum, default_value = "frames")]
    delta_unit: DeltaUnit,
    /// Choose RPE pairs along the ground truth instead of the aligned estimate (evo's default).
    #[arg(long)]
    pairs_from_reference: bool,
    /// Largest timestamp difference when pairing poses, seconds.
    #[arg(long, default_value_t = metrics::DEFAULT_MAX_DIFFERENCE_S)]
    max_diff: f64,
    /// Write every number as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Draw the aligned estimate over the ground truth (top view) as SVG here.
    #[arg(long)]
    plot: Option<PathBuf>,
}

fn format_of(path: &Path, explicit: Option<FormatArg>) -> Result<TrajectoryFormat> {
    Ok(match explicit {
        Some(FormatArg::Kitti) => TrajectoryFormat::Kitti,
        Some(FormatArg::Tum) => TrajectoryFormat::Tum,
        Some(FormatArg::Euroc) => TrajectoryFormat::Euroc,
        None => dataset_io::detect_trajectory_format(path)?,
    })
}

fn load(path: &Path, format: TrajectoryFormat, times: Option<&Path>) -> Result<Trajectory> {
    let trajectory = dataset_io::read_trajectory(path, format)?;
    match times {
        None => Ok(trajectory),
        Some(times_path) => {
            if format != TrajectoryFormat::Kitti {
                bail!("{}: timestamps can only be attached to a KITTI-format file", times_path.display());
            }
            let times = dataset_io::read_timestamps(times_path)?;
            let n = trajectory.len();
            trajectory
                .with_timestamps(times)
                .with_context(|| format!("{} for the {n} poses of {}", times_path.display(), path.display()))
        }
    }
}

pub(crate) fn run(args: &EvalArgs) -> Result<()> {
    let gt_format = format_of(&args.gt, args.gt_format.or(args.format))?;
    let est_format = format_of(&args.est, args.est_format.or(args.format))?;
    let reference = load(&args.gt, gt_format, args.gt_times.as_deref())?;
    let estimate = load(&args.est, est_format, args.est_times.as_deref())?;
    if !(args.delta > 0.0 && args.delta.is_finite()) {
        bail!("--delta must be positive, got {}", args.delta);
    }
    let delta = match args.delta_unit {
        DeltaUnit::Frames => {
            if args.delta.fract() != 0.0 {
                bail!("--delta in frames must be a whole number, got {}", args.delta);
            }
            Delta::Frames(args.delta as usize)
        }
        DeltaUnit::M => Delta::Metres(args.delta),
    };
    let options = EvalOptions {
        align: match args.align {
            AlignArg::Se3 => AlignMode::Se3,
            AlignArg::Sim3 => AlignMode::Sim3,
            AlignArg::None => AlignMode::None,
        },
        delta,
        pairs_from_reference: args.pairs_from_reference,
        max_difference_s: args.max_diff,
        frame_times_s: args.times.as_deref().map(dataset_io::read_timestamps).transpose()?,
    };
    let evaluation = metrics::evaluate(&reference, &estimate, &options)
        .with_context(|| format!("comparing {} with {}", args.est.display(), args.gt.display()))?;
    print!("{}", table(args, &options, &evaluation));
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report_json(args, &options, &evaluation))?;
        dataset_io::write_atomically(path, format!("{text}\n").as_bytes())?;
    }
    if let Some(path) = &args.plot {
        let title = format!(
            "{} vs {} — APE {:.3} m",
            file_name(&args.est),
            file_name(&args.gt),
            evaluation.ape_translation.rmse
        );
        let svg = plot::top_view_svg(
            &title,
            &[
                plot::Series {
                    label: "ground truth",
                    trajectory: &evaluation.reference,
                    colour: "#666666",
                    dashed: true,
                },
                plot::Series {
                    label: "estimate (aligned)",
                    trajectory: &evaluation.aligned_estimate,
                    colour: "#1f77b4",
                    dashed: false,
                },
            ],
        );
        dataset_io::write_atomically(path, svg.as_bytes())?;
    }
    Ok(())
}

fn file_name(path: &Path) -> String {
    path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned())
}

fn delta_text(delta: Delta) -> String {
    match delta {
        Delta::Frames(n) => format!("{n} frame{}", if n == 1 { "" } else { "s" }),
        Delta::Metres(m) => format!("{m} m"),
    }
}

fn align_text(mode: AlignMode) -> &'static str {
    match mode {
        AlignMode::None => "none",
        AlignMode::Se3 => "SE(3)",
        AlignMode::Sim3 => "Sim(3)",
    }
}

fn table(args: &EvalArgs, options: &EvalOptions, e: &Evaluation) -> String {
    let row = |name: &str, s: &Option<Stats>| match s {
        Some(s) => format!(
            "{name:<16}{:>11.6}{:>11.6}{:>11.6}{:>11.6}{:>11.6}{:>11.6}\n",
            s.rmse, s.mean, s.median, s.std, s.min, s.max
        ),
        None => format!("{name:<16}{:>11}\n", "no pairs"),
    };
    let mut out = format!(
        "{} vs {}: {} pose pairs over {:.1} m, alignment {} (scale {:.6})\n",
        args.est.display(),
        args.gt.display(),
        e.reference.len(),
        e.path_length_m,
        align_text(options.align),
        e.alignment.scale
    );
    out += &format!(
        "{:<16}{:>11}{:>11}{:>11}{:>11}{:>11}{:>11}\n",
        "", "rmse", "mean", "median", "std", "min", "max"
    );
    out += &row("APE trans (m)", &Some(e.ape_translation));
    out += &row("APE rot (deg)", &Some(e.ape_rotation_deg));
    let pairs = e.rpe_translation.map_or(0, |s| s.count);
    out += &row("RPE trans (m)", &e.rpe_translation);
    out += &row("RPE rot (deg)", &e.rpe_rotation_deg);
    out += &format!("RPE over {}, {pairs} pairs\n", delta_text(options.delta));
    match e.kitti {
        Some(k) => {
            out += &format!(
                "KITTI           t_rel {:.4} %   r_rel {:.4} deg/100 m   ({} segments of 100-800 m)\n",
                k.t_rel_percent, k.r_rel_deg_per_100m, k.segments
            )
        }
        None => out += "KITTI           path shorter than 100 m: no segments\n",
    }
    out += &format!("coverage        {:.2} % of frames have an estimate\n", 100.0 * e.coverage);
    out
}

fn stats_json(s: &Option<Stats>) -> Value {
    match s {
        Some(s) => json!({
            "rmse": s.rmse, "mean": s.mean, "median": s.median, "std": s.std,
            "min": s.min, "max": s.max, "sse": s.sse, "count": s.count,
        }),
        None => Value::Null,
    }
}

fn report_json(args: &EvalArgs, options: &EvalOptions, e: &Evaluation) -> Value {
    let q = e.alignment.rotation.quaternion();
    let t = e.alignment.translation;
    json!({
        "ground_truth": args.gt.display().to_string(),
        "estimate": args.est.display().to_string(),
        "pairs": e.reference.len(),
        "path_length_m": e.path_length_m,
        "alignment": {
            "mode": align_text(options.align),
            "scale": e.alignment.scale,
            "rotation_xyzw": [q.i, q.j, q.k, q.w],
            "translation_m": [t.x, t.y, t.z],
        },
        "ape": stats_json(&Some(e.ape_translation)),
        "ape_rotation_deg": stats_json(&Some(e.ape_rotation_deg)),
        "rpe": stats_json(&e.rpe_translation),
        "rpe_rotation_deg": stats_json(&e.rpe_rotation_deg),
        "rpe_delta": match options.delta {
            Delta::Frames(n) => json!({"value": n, "unit": "frames"}),
            Delta::Metres(m) => json!({"value": m, "unit": "m"}),
        },
        "kitti": e.kitti.map(|k| json!({
            "t_rel": k.t_rel_percent, "r_rel": k.r_rel_deg_per_100m, "segments": k.segments,
        })),
        "coverage": 100.0 * e.coverage,
    })
}

/// The median of `values` as `metrics` defines it (an even count takes the mean of the middle
/// two), NaN when there are none (`null` in JSON).
pub(crate) fn median(values: &[f64]) -> f64 {
    Stats::of(values).map_or(f64::NAN, |s| s.median)
}

/// The mean of `values`, NaN when there are none (`null` in JSON).
pub(crate) fn mean(values: &[f64]) -> f64 {
    Stats::of(values).map_or(f64::NAN, |s| s.mean)
}
