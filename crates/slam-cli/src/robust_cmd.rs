//! `slam bench robust`: the system on the hard tier of the KITTI 03–06 replays, and on the clean
//! tier beside it: coverage, ATE, RPE, lost frames, relocalizations and loops, and how many of
//! those were false — a relocalization or loop whose pose is more than `--false-m` metres or
//! `--false-deg` degrees from the ground truth.
//!
//! A relocalization is a tracked frame after lost ones; its pose is the frame's relative to the
//! keyframe it was placed against (its reference keyframe, or, where it became a keyframe itself,
//! that keyframe's parent), which a map that drifted still gets right if the place is the right
//! one. A loop's pose is the similarity it found between its two keyframes.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use clap::Args;
use serde_json::{Value, json};
use slam::dataset_io::{self, DatasetFormat, Sequence, Settings, TrajectoryFormat};
use slam::geometry::sim3::Sim3;
use slam::geometry::{Se3, Trajectory};
use slam::loop_closing::Vocabulary;
use slam::synth::{Layout, SynthConfig, Tier, builtin_trajectory, cached_sequence};
use slam::system::{Mode, SequenceSetup, SystemConfig, run_sequence_observed};
use slam::tracking::tracker::TrackingState;

use crate::bench_cmd::write_trajectory_plot;
use crate::progress::Progress;
use crate::run_cmd::{default_cache, evaluate, vocabulary_from};

#[derive(Debug, Args)]
pub(crate) struct RobustArgs {
    /// Where KITTI's `poses/NN.txt` files are; without them, the built-in route.
    #[arg(long, default_value = "../shared/data/kitti/poses")]
    poses_dir: PathBuf,
    /// The replays, comma-separated.
    #[arg(long, default_value = "03,04,05,06")]
    sequences: String,
    /// Tiers, comma-separated: clean, hard.
    #[arg(long, default_value = "clean,hard")]
    tiers: String,
    /// Only the first N frames of each replay.
    #[arg(long)]
    frames: Option<usize>,
    /// Vocabulary: `builtin`, `none` or a file (as `slam run`).
    #[arg(long, default_value = "builtin")]
    vocabulary: String,
    /// A relocalization or loop is false when its pose is further than this from the truth, m.
    #[arg(long, default_value_t = 1.0)]
    false_m: f64,
    /// … or turned by more than this, degrees.
    #[arg(long, default_value_t = 3.0)]
    false_deg: f64,
    /// Where rendered sequences and the built-in vocabulary are kept.
    #[arg(long)]
    cache: Option<PathBuf>,
    /// Output folder: robust.md, results.json, a trajectory plot per sequence.
    #[arg(long, default_value = "out/robust")]
    out: PathBuf,
}

/// A relocalization or a loop, with its pose's error against the ground truth.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Event {
    /// The frame (relocalized, or the loop's new keyframe).
    pub(crate) frame: usize,
    /// The keyframe's frame it was placed against (for a loop, the matched keyframe's).
    pub(crate) against: usize,
    /// Translation and rotation error of its relative pose, m and degrees.
    pub(crate) error_m: f64,
    pub(crate) error_deg: f64,
}

impl Event {
    /// The event of a relative pose `frame_from_against` estimated between two frames, against the
    /// ground truth `world_from_camera` of both.
    pub(crate) fn new(frame: usize, against: usize, frame_from_against: &Se3, truth: &[Se3]) -> Option<Self> {
        let (a, b) = (truth.get(frame)?, truth.get(against)?);
        let error = (a.inverse() * b).inverse() * frame_from_against;
        Some(Self {
            frame,
            against,
            error_m: error.translation.vector.norm(),
            error_deg: error.rotation.angle().to_degrees(),
        })
    }

    fn is_false(&self, metres: f64, degrees: f64) -> bool {
        self.error_m > metres || self.error_deg > degrees
    }

    fn to_json(&self, metres: f64, degrees: f64) -> Value {
        json!({
            "frame": self.frame, "against_frame": self.against, "error_m": self.error_m,
            "error_deg": self.error_deg, "false": self.is_false(metres, degrees),
        })
    }
}

/// One run of the benchmark.
struct Outcome {
    coverage_percent: f64,
    ate_m: Option<f64>,
    rpe_100m: Option<f64>,
    lost: usize,
    relocalizations: Vec<Event>,
    /// Relocalizations the frames after them did not confirm.
    refused_relocalizations: usize,
    /// Frames placed by a second motion among their matches (`tracking`'s rival motion).
    rival_motions: usize,
    loops: Vec<Event>,
    /// Loop candidates the neighbourhood check refused, judged as the loops are.
    refused_loops: Vec<Event>,
    corrected: usize,
    aligned: Option<(Trajectory, Trajectory)>,
}

fn run_one(sequence: &Arc<Sequence>, config: &SystemConfig) -> Result<Outcome> {
    let settings = Settings::read(&sequence.root().join("settings.yaml")).ok();
    let setup = SequenceSetup::new(sequence, settings.as_ref(), Mode::Stereo)?;
    let truth: Vec<Se3> = sequence.ground_truth().map(|t| t.poses().to_vec()).unwrap_or_default();
    let mut relocalizations = Vec::new();
    let mut was_lost = false;
    let progress = Progress::new("tracking", sequence.len());
    let report = run_sequence_observed(Arc::clone(sequence), setup, config, &mut |frame, view| {
        progress.update(frame.index + 1);
        if frame.dropped {
            return;
        }
        if frame.state == TrackingState::Ok && was_lost {
            let placed = frame.reference.and_then(|(keyframe, frame_from_reference)| {
                let map = view.map.read();
                let reference = map.keyframe(keyframe)?;
                if reference.frame_index != frame.index {
                    return Event::new(frame.index, reference.frame_index, &frame_from_reference, &truth);
                }
                // The frame became a keyframe itself: it was placed against the keyframe it
                // shares most points with, its parent.
                let parent = map.keyframe(reference.parent()?)?;
                let frame_from_parent =
                    frame_from_reference * reference.camera_from_world * parent.camera_from_world.inverse();
                Event::new(frame.index, parent.frame_index, &frame_from_parent, &truth)
            });
            relocalizations.extend(placed);
        }
        was_lost = frame.state != TrackingState::Ok;
    })?;
    // A loop's (and a refused one's) event: its similarity's rotation and translation.
    let loop_event = |frames: (usize, usize), similarity: &Sim3| {
        let current_from_matched = Se3::from_parts(similarity.translation.into(), similarity.rotation);
        Event::new(frames.0, frames.1, &current_from_matched, &truth)
    };
    let loops = report.loops().filter_map(|l| loop_event(l.frames, &l.current_from_matched)).collect();
    let refused_loops =
        report.refused_loops().filter_map(|l| loop_event(l.frames, &l.current_from_matched)).collect();
    let estimate = report.trajectory();
    let evaluation = sequence.ground_truth().and_then(|gt| evaluate(gt, &estimate, sequence, Mode::Stereo));
    Ok(Outcome {
        coverage_percent: 100.0 * report.tracked() as f64 / report.frames.len().max(1) as f64,
        ate_m: evaluation.as_ref().map(|e| e.ape_translation.rmse),
        rpe_100m: evaluation.as_ref().and_then(|e| e.rpe_translation).map(|s| s.rmse),
        lost: report.frames.iter().filter(|f| f.is_lost()).count(),
        relocalizations,
        refused_relocalizations: report.refused_relocalizations,
        rival_motions: report.rival_motions,
        loops,
        refused_loops,
        corrected: report.loop_corrections().count(),
        aligned: evaluation.map(|e| (e.reference, e.aligned_estimate)),
    })
}

/// The replays to run: `(name, poses)`.
fn replays(args: &RobustArgs) -> Result<Vec<(String, Vec<Se3>)>> {
    let names: Vec<&str> = args.sequences.split(',').map(str::trim).collect();
    let files: Vec<PathBuf> = names.iter().map(|n| args.poses_dir.join(format!("{n}.txt"))).collect();
    if !files.iter().all(|f| f.is_file()) {
        eprintln!(
            "no KITTI poses {} in {}: the built-in route instead",
            args.sequences,
            args.poses_dir.display()
        );
        return Ok(vec![("built-in".into(), builtin_trajectory(args.frames.unwrap_or(800)))]);
    }
    names
        .iter()
        .zip(&files)
        .map(|(name, file)| {
            let mut poses = dataset_io::read_trajectory(file, TrajectoryFormat::Kitti)?.poses().to_vec();
            if let Some(n) = args.frames {
                poses.truncate(n);
            }
            Ok((format!("KITTI {name} replay"), poses))
        })
        .collect()
}

fn tiers(list: &str) -> Result<Vec<(Tier, &'static str)>> {
    list.split(',')
        .map(|t| match t.trim() {
            "clean" => Ok((Tier::Clean, "clean")),
            "hard" => Ok((Tier::Hard, "hard")),
            other => bail!("--tiers {other}: the tiers are clean and hard"),
        })
        .collect()
}

fn render(cache: &Path, name: &str, tier: &str, config: &SynthConfig) -> Result<PathBuf> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let progress = Progress::new(&format!("rendering {name} ({tier})"), config.trajectory.len());
    let (dir, _) = cached_sequence(cache, config, Layout::KittiStereo, threads, &|d| progress.update(d))
        .with_context(|| format!("rendering {name} ({tier}) into {}", cache.display()))?;
    Ok(dir)
}

pub(crate) fn run(args: &RobustArgs) -> Result<()> {
    if !(args.false_m > 0.0 && args.false_deg > 0.0) {
        bail!("--false-m and --false-deg must be positive");
    }
    let tiers = tiers(&args.tiers)?;
    let cache = default_cache(args.cache.as_deref());
    let (vocabulary, vocabulary_name): (Option<Arc<Vocabulary>>, String) =
        vocabulary_from(&args.vocabulary, &cache)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let config = SystemConfig { pipeline: true, vocabulary, ..SystemConfig::default() };
    let (metres, degrees) = (args.false_m, args.false_deg);
    let mut table = String::from(
        "| sequence | tier | frames with a pose | ATE (m) | RPE /100 m (m) | lost frames | relocalizations (false) | relocalizations refused | loops detected (false) | loops corrected | loops refused (would be false) |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    let mut results = Vec::new();
    let mut written = vec!["robust.md".to_string(), "results.json".to_string()];
    for (name, poses) in replays(args)? {
        let mut drawn: Vec<(String, Trajectory)> = Vec::new();
        for &(tier, tier_name) in &tiers {
            let mut synth = SynthConfig::kitti_like(0, 1).with_tier(tier);
            synth.trajectory = poses.clone();
            let dir = render(&cache, &name, tier_name, &synth)?;
            let sequence = Arc::new(
                Sequence::open(&dir, DatasetFormat::Kitti)
                    .with_context(|| format!("opening {}", dir.display()))?,
            );
            eprintln!("{name} ({tier_name}): {} frames", sequence.len());
            let outcome = run_one(&sequence, &config)?;
            let count_false =
                |events: &[Event]| events.iter().filter(|e| e.is_false(metres, degrees)).count();
            let cell = |v: Option<f64>| v.map_or_else(|| "—".to_string(), |v| format!("{v:.3}"));
            let _ = writeln!(
                table,
                "| {name} | {tier_name} | {:.2} % | {} | {} | {} | {} ({}) | {} | {} ({}) | {} | {} ({}) |",
                outcome.coverage_percent,
                cell(outcome.ate_m),
                cell(outcome.rpe_100m),
                outcome.lost,
                outcome.relocalizations.len(),
                count_false(&outcome.relocalizations),
                outcome.refused_relocalizations,
                outcome.loops.len(),
                count_false(&outcome.loops),
                outcome.corrected,
                outcome.refused_loops.len(),
                count_false(&outcome.refused_loops)
            );
            results.push(json!({
                "sequence": name, "tier": tier_name, "dir": dir.display().to_string(),
                "frames": sequence.len(), "coverage_percent": outcome.coverage_percent,
                "ate_m": outcome.ate_m, "rpe_100m_m": outcome.rpe_100m, "lost_frames": outcome.lost,
                "relocalizations": outcome.relocalizations.iter().map(|e| e.to_json(metres, degrees)).collect::<Vec<_>>(),
                "false_relocalizations": count_false(&outcome.relocalizations),
                "refused_relocalizations": outcome.refused_relocalizations,
                "rival_motions": outcome.rival_motions,
                "loops": outcome.loops.iter().map(|e| e.to_json(metres, degrees)).collect::<Vec<_>>(),
                "false_loops": count_false(&outcome.loops),
                "loops_corrected": outcome.corrected,
                "refused_loops": outcome.refused_loops.iter().map(|e| e.to_json(metres, degrees)).collect::<Vec<_>>(),
            }));
            if let Some((reference, estimate)) = outcome.aligned {
                if drawn.is_empty() {
                    drawn.push(("ground truth".into(), reference));
                }
                drawn.push((format!("{tier_name} tier"), estimate));
            }
        }
        if !drawn.is_empty() {
            let title = format!("{name}: clean and hard tier (SE(3)-aligned)");
            written.push(write_trajectory_plot(&args.out, &title, &name, &drawn)?);
        }
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let text = format!(
        "# Robustness: the clean and the hard tier\n\nStereo, CPU extraction, lock-step mapping, every frame; vocabulary {vocabulary_name}; {cores} cores. A relocalization or loop is false when its pose is more than {metres} m or {degrees}° from the ground truth.\n\n{table}"
    );
    dataset_io::write_atomically(&args.out.join("robust.md"), text.as_bytes())?;
    let json =
        json!({ "false_m": metres, "false_deg": degrees, "vocabulary": vocabulary_name, "runs": results });
    dataset_io::write_atomically(
        &args.out.join("results.json"),
        format!("{}\n", serde_json::to_string_pretty(&json)?).as_bytes(),
    )?;
    println!("{text}");
    println!("wrote {}/{{{}}}", args.out.display(), written.join(", "));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use slam::geometry::nalgebra::{Translation3, UnitQuaternion, Vector3};

    fn pose(x: f64, z: f64, yaw_deg: f64) -> Se3 {
        Se3::from_parts(
            Translation3::new(x, 0.0, z),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw_deg.to_radians()),
        )
    }

    #[test]
    fn an_event_is_false_when_its_relative_pose_is_off_the_truth() {
        // Frame 7 placed against the keyframe of frame 2, 30 m behind it along the street.
        let truth = vec![
            pose(0.0, 0.0, 0.0),
            pose(0.0, 10.0, 0.0),
            pose(0.0, 20.0, 0.0),
            pose(0.0, 30.0, 0.0),
            pose(0.0, 40.0, 0.0),
            pose(0.0, 45.0, 0.0),
            pose(0.0, 48.0, 2.0),
            pose(0.0, 50.0, 5.0),
        ];
        let right = truth[7].inverse() * truth[2];
        let event = Event::new(7, 2, &right, &truth).unwrap();
        assert!(event.error_m < 1e-9 && event.error_deg < 1e-9 && !event.is_false(1.0, 3.0));
        // The same place a look-alike 60 m further on: false however well it matched.
        let look_alike = pose(0.0, 110.0, 5.0).inverse() * truth[2];
        let event = Event::new(7, 2, &look_alike, &truth).unwrap();
        assert!((event.error_m - 60.0).abs() < 1e-6 && event.is_false(1.0, 3.0));
        // Right place, turned by 4°: false on the angle alone.
        let turned = pose(0.0, 50.0, 9.0).inverse() * truth[2];
        let event = Event::new(7, 2, &turned, &truth).unwrap();
        // (which, 30 m from the keyframe, also puts it 2 sin 2° · 30 m = 2.1 m off)
        assert!(
            (event.error_deg - 4.0).abs() < 1e-6
                && (event.error_m - 2.094).abs() < 1e-3
                && event.is_false(1.0, 3.0)
        );
        assert!(Event::new(70, 2, &right, &truth).is_none(), "a frame without ground truth");
    }
}
