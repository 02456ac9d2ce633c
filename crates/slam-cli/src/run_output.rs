//! What `slam run` writes and prints once the run is done: `frames.csv`, `summary.json`, the top
//! view `trajectory.svg`, the per-stage timings, and the table on stdout.

use std::collections::BTreeSet;
use std::path::Path;

use anyhow::Result;
use serde_json::{Value, json};
use slam::dataset_io::{self, Sequence};
use slam::geometry::Trajectory;
use slam::geometry::nalgebra::Point3;
use slam::metrics::{Evaluation, plot};
use slam::system::{FrameReport, MappingSchedule, Mode, RunReport, SystemConfig};
use slam::tracking::tracker::TrackingState;

use crate::eval::{mean, median};
use crate::run_cmd::{RunArgs, alignment_name};

/// One line per input frame: what happened to it, how long it took, the map's size after it and
/// the process's resident memory (MiB, empty where unknown).
pub(crate) fn frames_csv(report: &RunReport, resident_kib: &[Option<u64>]) -> String {
    let mut out = String::from(
        "index,timestamp_s,state,tracked_points,keyframe,extract_ms,track_ms,map_wait_ms,mapping_ms,local_ba_ms,ba_keyframes,ba_points,culled_keyframes,map_keyframes,map_points,refused_loops,resident_mib\n",
    );
    for (i, f) in report.frames.iter().enumerate() {
        let resident = resident_kib
            .get(i)
            .copied()
            .flatten()
            .map_or(String::new(), |k| format!("{:.1}", k as f64 / 1024.0));
        // The keyframes completed at this frame, summed (more than one only when some were
        // mapped in a hurry behind a lagged local BA).
        let mapping: Vec<_> = f.keyframes.iter().filter_map(|k| k.mapping).collect();
        let sum_ms =
            |ms: fn(&slam::mapping::MappingReport) -> f64| mapping.iter().map(ms).fold(0.0, |a, b| a + b);
        let sum = |n: fn(&slam::mapping::MappingReport) -> usize| mapping.iter().map(n).sum::<usize>();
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
            sum_ms(|m| m.total_ms),
            sum_ms(|m| m.ba_ms),
            sum(|m| m.ba_keyframes),
            sum(|m| m.ba_points),
            sum(|m| m.culled_keyframes),
            f.map_keyframes,
            f.map_points,
            f.keyframes.iter().map(|k| k.refused_loops.len()).sum::<usize>()
        );
    }
    out
}

/// The atlas's maps for `summary.json`.
pub(crate) fn maps_json(report: &RunReport) -> Value {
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
                let mapping_ms =
                    f.keyframes.iter().filter_map(|k| k.mapping).map(|m| m.total_ms).fold(0.0, |a, b| a + b);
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

pub(crate) fn summary_json(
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
        "mapping_thread": config.mapping_schedule == MappingSchedule::Free,
        "mapping_lag": match config.mapping_schedule {
            MappingSchedule::Lagged(lag) => Some(lag),
            MappingSchedule::Free => None,
        },
        "ba_threads": config.mapping.map(|m| m.ba_threads),
        "realtime_rate_hz": config.realtime_rate_hz,
        "replayed_kept_frames": config.kept_frames.as_ref().map(|k| k.len()),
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
pub(crate) fn write_plot(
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

pub(crate) fn table(report: &RunReport, evaluation: Option<&Evaluation>, mode: Mode) -> String {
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
    // With the free mapping thread (which reports every keyframe in the background): how much of
    // tracking went into waiting for the map.
    if !report.background.is_empty() && report.frames.iter().all(|f| f.keyframes.is_empty()) {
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
