//! `metrics` against evo 1.38: the same files scored by both must agree to 1e-4 relative.
//!
//! The real pair is ORB-SLAM2's KITTI 00 estimate from `../shared/data`; the generated pairs are
//! written by this test (set `EVO_PARITY_DUMP=DIR` to keep them), and the pinned numbers are what
//! `evo_ape` / `evo_rpe` 1.38.1 printed for those files (commands beside each case).

use std::path::Path;

use dataset_io::{TrajectoryFormat, read_trajectory, write_trajectory};
use geometry::nalgebra::{Translation3, UnitQuaternion, Vector3};
use geometry::{Se3, Trajectory};
use metrics::{AlignMode, Delta, EvalOptions, Evaluation, evaluate};

fn close(got: f64, want: f64, what: &str) {
    let tolerance = 1e-4 * want.abs().max(1e-3);
    assert!((got - want).abs() <= tolerance, "{what}: got {got:.7}, evo says {want:.7}");
}

fn eval(reference: &Trajectory, estimate: &Trajectory, align: AlignMode, delta: Delta) -> Evaluation {
    let options = EvalOptions { align, delta, ..EvalOptions::default() };
    evaluate(reference, estimate, &options).expect("evaluation")
}

#[test]
fn kitti00_orbslam2_estimate_matches_evo() {
    let Some(data) = test_data::shared_data("") else { return };
    let reference = read_trajectory(&data.join("kitti/00/poses.txt"), TrajectoryFormat::Kitti).unwrap();
    let estimate =
        read_trajectory(&data.join("trajectories/KITTI_00_ORB.txt"), TrajectoryFormat::Kitti).unwrap();

    // evo_ape kitti poses.txt KITTI_00_ORB.txt -a
    let e = eval(&reference, &estimate, AlignMode::Se3, Delta::Metres(100.0));
    close(e.ape_translation.rmse, 1.303450, "APE SE(3) rmse");
    close(e.ape_translation.mean, 1.156997, "APE SE(3) mean");
    close(e.ape_translation.median, 1.065625, "APE SE(3) median");
    close(e.ape_translation.max, 3.587949, "APE SE(3) max");
    // evo_rpe kitti poses.txt KITTI_00_ORB.txt --delta 100 --delta_unit m
    close(e.rpe_translation.unwrap().rmse, 1.193976, "RPE 100 m rmse");
    close(e.rpe_translation.unwrap().mean, 1.054478, "RPE 100 m mean");
    assert_eq!(e.rpe_translation.unwrap().count, 36);
    assert_eq!(e.coverage, 1.0);
    // The ORB-SLAM2 paper's Table II reports 0.70 % and 0.25 deg/100 m for this run on KITTI 00.
    let kitti = e.kitti.unwrap();
    assert!((kitti.t_rel_percent - 0.70).abs() < 0.005, "{kitti:?}");
    assert!((kitti.r_rel_deg_per_100m - 0.25).abs() < 0.005, "{kitti:?}");

    // evo_ape kitti poses.txt KITTI_00_ORB.txt
    let none = eval(&reference, &estimate, AlignMode::None, Delta::Frames(1));
    close(none.ape_translation.rmse, 7.790289, "APE unaligned rmse");
    // evo_ape kitti poses.txt KITTI_00_ORB.txt -a --pose_relation angle_deg
    close(e.ape_rotation_deg.rmse, 0.756301, "APE rotation rmse");
    close(e.ape_rotation_deg.max, 6.752584, "APE rotation max");
    // evo_rpe kitti poses.txt KITTI_00_ORB.txt --delta 10 [--pose_relation angle_deg]
    let frames = eval(&reference, &estimate, AlignMode::Se3, Delta::Frames(10));
    close(frames.rpe_rotation_deg.unwrap().rmse, 0.623410, "RPE 10 frames rotation rmse");
    close(frames.rpe_rotation_deg.unwrap().median, 0.093701, "RPE 10 frames rotation median");
    close(frames.rpe_translation.unwrap().rmse, 0.194008, "RPE 10 frames rmse");
    close(frames.rpe_translation.unwrap().sse, 17.088111, "RPE 10 frames sse");
}

/// A smooth 3-D path at 20 Hz (world z up, like TUM and EuRoC), `n` poses from time `t0`.
fn path(n: usize, t0: f64) -> Trajectory {
    let times: Vec<f64> = (0..n).map(|i| t0 + 0.05 * i as f64).collect();
    let poses = times
        .iter()
        .map(|&t| {
            let s = t - t0;
            let position = Vector3::new(3.0 * (0.3 * s).sin(), 2.0 * (0.2 * s).cos() - 2.0, 0.1 * s);
            let rotation = UnitQuaternion::from_euler_angles(0.2 * (0.5 * s).sin(), 0.1 * s.cos(), 0.3 * s);
            Se3::from_parts(Translation3::from(position), rotation)
        })
        .collect();
    Trajectory::from_stamped(times, poses).unwrap()
}

/// The estimate of `reference`: every 2nd pose, stamps shifted by up to ±4 ms, a wobble of a few cm
/// and ~1°, then moved by a similarity (scale `scale`), as a monocular SLAM result would be.
fn estimate_of(reference: &Trajectory, scale: f64) -> Trajectory {
    let offset =
        Se3::from_parts(Translation3::new(1.0, -2.0, 0.5), UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0));
    let (mut times, mut poses) = (Vec::new(), Vec::new());
    for (i, (t, p)) in reference.timestamps_s().unwrap().iter().zip(reference.poses()).enumerate().step_by(2)
    {
        let f = i as f64;
        let wobble = Se3::from_parts(
            Translation3::new(0.03 * (0.7 * f).sin(), 0.02 * (1.3 * f).cos(), 0.04 * (0.4 * f).sin()),
            UnitQuaternion::from_euler_angles(
                0.01 * (0.9 * f).sin(),
                0.015 * (0.5 * f).cos(),
                0.01 * (0.3 * f).sin(),
            ),
        );
        let noisy = p * wobble;
        let moved = offset * noisy;
        let scaled = Se3::from_parts(Translation3::from(moved.translation.vector * scale), moved.rotation);
        times.push(t + 0.004 * (0.37 * f).sin());
        poses.push(scaled);
    }
    Trajectory::from_stamped(times, poses).unwrap()
}

fn write_pair(dir: &Path) {
    let reference = path(600, 1_403_715_273.262_143);
    write_trajectory(&dir.join("gt_tum.txt"), &reference, TrajectoryFormat::Tum).unwrap();
    write_trajectory(&dir.join("gt_euroc.csv"), &reference, TrajectoryFormat::Euroc).unwrap();
    write_trajectory(&dir.join("est_sim3.txt"), &estimate_of(&reference, 0.5), TrajectoryFormat::Tum)
        .unwrap();
    write_trajectory(&dir.join("est_se3.txt"), &estimate_of(&reference, 1.0), TrajectoryFormat::Tum).unwrap();
}

fn generated() -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let keep = std::env::var_os("EVO_PARITY_DUMP").map(std::path::PathBuf::from);
    let target = keep.unwrap_or_else(|| dir.path().to_path_buf());
    std::fs::create_dir_all(&target).unwrap();
    write_pair(&target);
    (dir, target)
}

#[test]
fn generated_tum_and_euroc_pairs_match_evo() {
    let (_guard, dir) = generated();
    let gt_tum = read_trajectory(&dir.join("gt_tum.txt"), TrajectoryFormat::Tum).unwrap();
    let gt_euroc = read_trajectory(&dir.join("gt_euroc.csv"), TrajectoryFormat::Euroc).unwrap();
    let sim3 = read_trajectory(&dir.join("est_sim3.txt"), TrajectoryFormat::Tum).unwrap();
    let se3 = read_trajectory(&dir.join("est_se3.txt"), TrajectoryFormat::Tum).unwrap();

    // evo_ape tum gt_tum.txt est_sim3.txt -as [--pose_relation angle_deg]
    let e = eval(&gt_tum, &sim3, AlignMode::Sim3, Delta::Frames(5));
    assert_eq!(e.reference.len(), 300);
    assert!((e.alignment.scale - 2.0).abs() < 1e-3, "the estimate was made at half scale");
    close(e.ape_translation.rmse, 0.038021, "APE Sim(3) rmse");
    close(e.ape_translation.median, 0.037744, "APE Sim(3) median");
    close(e.ape_translation.max, 0.052261, "APE Sim(3) max");
    close(e.ape_rotation_deg.rmse, 0.835470, "APE Sim(3) rotation rmse");
    // evo_rpe tum gt_tum.txt est_sim3.txt -as --delta 5 [--pose_relation angle_deg]
    close(e.rpe_translation.unwrap().rmse, 0.053886, "RPE 5 frames Sim(3) rmse");
    close(e.rpe_translation.unwrap().sse, 0.171318, "RPE 5 frames Sim(3) sse");
    close(e.rpe_rotation_deg.unwrap().rmse, 1.356863, "RPE 5 frames rotation rmse");
    // evo_rpe tum gt_tum.txt est_sim3.txt -as --delta 2 --delta_unit m
    let metres = eval(&gt_tum, &sim3, AlignMode::Sim3, Delta::Metres(2.0));
    close(metres.rpe_translation.unwrap().rmse, 0.056730, "RPE 2 m Sim(3) rmse");
    close(metres.rpe_translation.unwrap().sse, 0.035401, "RPE 2 m Sim(3) sse");
    // evo_ape tum gt_tum.txt est_sim3.txt -a: a rigid alignment cannot undo the scale.
    close(
        eval(&gt_tum, &sim3, AlignMode::Se3, Delta::Frames(1)).ape_translation.rmse,
        1.316876,
        "APE SE(3) of a scaled estimate",
    );
    // evo_ape tum gt_tum.txt est_se3.txt
    close(
        eval(&gt_tum, &se3, AlignMode::None, Delta::Frames(1)).ape_translation.rmse,
        3.745156,
        "APE unaligned",
    );

    // evo_ape euroc gt_euroc.csv est_se3.txt -a [--pose_relation angle_deg]
    let euroc = eval(&gt_euroc, &se3, AlignMode::Se3, Delta::Metres(2.0));
    close(euroc.ape_translation.rmse, 0.038023, "EuRoC APE rmse");
    close(euroc.ape_translation.max, 0.052126, "EuRoC APE max");
    close(euroc.ape_rotation_deg.rmse, 0.835470, "EuRoC APE rotation rmse");
    // evo_rpe euroc gt_euroc.csv est_se3.txt --delta 2 --delta_unit m --pairs_from_reference
    let options =
        EvalOptions { delta: Delta::Metres(2.0), pairs_from_reference: true, ..EvalOptions::default() };
    let from_reference = evaluate(&gt_euroc, &se3, &options).unwrap();
    close(from_reference.rpe_translation.unwrap().rmse, 0.055370, "RPE 2 m from reference rmse");
    close(from_reference.rpe_translation.unwrap().sse, 0.027593, "RPE 2 m from reference sse");
    // Every second ground-truth frame has an estimate.
    close(e.coverage, 0.5, "coverage");
}
