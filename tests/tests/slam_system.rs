//! The whole system (extraction, tracking, local mapping in lock-step) on synthetic sequences with
//! exact ground truth, and on the real KITTI frames of the shared data.
#![allow(clippy::print_stderr)] // the tests print the figures they check

mod support;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use dataset_io::{DatasetFormat, Sequence, Settings, TrajectoryFormat};
use slam::synth::{Layout, builtin_trajectory};
use slam::system::{
    Backend, FAST_MAPPING_LAG, MappingSchedule, Mode, RunReport, SequenceSetup, SystemConfig, run_sequence,
};
use slam::tracking::tracker::TrackerConfig;
use support::{config, copy_sequence, poses, run, run_with, score, synthetic, vocabulary};

fn check_accuracy(
    name: &str,
    sequence: &Sequence,
    report: &RunReport,
    max_ate_percent: f64,
    max_rpe_percent: f64,
) {
    let e = score(sequence, report);
    let ate_percent = 100.0 * e.ape_translation.rmse / e.path_length_m;
    let rpe = e.rpe_translation.expect("a path over 100 m");
    eprintln!(
        "{name}: {} frames, {} keyframes, {} points; coverage {:.2} %, path {:.0} m, ATE {:.3} m ({ate_percent:.3} %), RPE {:.3} m / 100 m ({} pairs)",
        report.frames.len(),
        report.keyframes,
        report.map_points,
        100.0 * e.coverage,
        e.path_length_m,
        e.ape_translation.rmse,
        rpe.rmse,
        rpe.count
    );
    assert_eq!(report.tracked(), report.frames.len(), "{name}: every frame tracked");
    assert!(e.coverage > 0.9999, "{name}: coverage {}", e.coverage);
    assert!(ate_percent <= max_ate_percent, "{name}: ATE {ate_percent} % of the path");
    // RPE over 100 m in metres is a percentage of the distance.
    assert!(rpe.rmse <= max_rpe_percent, "{name}: RPE {} m per 100 m", rpe.rmse);
}

/// The bounds are ATE ≤ 0.5 % and RPE ≤ 1 %; the pins below are tighter, near what the
/// system does today (ATE 0.03 %, RPE 0.11 % on the built-in route), to catch regressions.
#[test]
fn stereo_on_the_builtin_sequence() {
    let dir = synthetic(builtin_trajectory(800), Layout::KittiStereo);
    let (sequence, report) = run(&dir, DatasetFormat::Kitti, Mode::Stereo, true, None);
    check_accuracy("built-in stereo", &sequence, &report, 0.1, 0.3);
    // The route goes round twice: the second lap revisits the first from frame ~310 on. Once
    // corrected, the two laps share their points and the rest of the revisit is tracked
    // against the first lap's map: no further loop to detect.
    check_loops("built-in stereo", &sequence, &report, 1);
    assert_eq!(report.loop_corrections().count(), 1);
    check_global_ba("built-in stereo", &report, 1..=1);
    // The revisit is tracked in the first lap's map, so it makes far fewer keyframes than the
    // first lap (ORB-SLAM2's local map: every keyframe that sees a tracked point; when only
    // the 80 newest of them were searched, the second lap made half as many as the first).
    let keyframes =
        |frames: std::ops::Range<usize>| report.frames[frames].iter().filter(|f| f.new_keyframe).count();
    let (first_lap, second_lap) = (keyframes(0..315), keyframes(315..630));
    eprintln!(
        "built-in stereo: {first_lap} keyframes on the first lap of the block, {second_lap} on the second"
    );
    assert!(
        second_lap * 10 <= first_lap * 4,
        "the revisit made {second_lap} keyframes, the first lap {first_lap}"
    );
    // Without correction every revisited stretch is detected again, and the ATE is higher.
    let (_, detect_only) = run_with(
        &dir,
        DatasetFormat::Kitti,
        &SystemConfig { loop_correction: false, ..config(Mode::Stereo, true, None) },
    );
    check_loops("built-in stereo, detection only", &sequence, &detect_only, 10);
    let (with, without) = (score(&sequence, &report), score(&sequence, &detect_only));
    eprintln!(
        "built-in stereo: ATE {:.3} m with loop correction, {:.3} m without",
        with.ape_translation.rmse, without.ape_translation.rmse
    );
    assert!(
        with.ape_translation.rmse <= 0.5 * without.ape_translation.rmse,
        "loop correction halves the ATE"
    );
}

/// Every detected loop is true: its two frames are places the ground truth puts within 10 m of
/// each other, and the relative pose the loop estimated agrees with the ground truth's to 0.5 m
/// and 2° (a false loop, matching another place, would be off by the distance between them).
/// There are at least `min_loops`.
fn check_loops(name: &str, sequence: &Sequence, report: &RunReport, min_loops: usize) {
    let truth = sequence.ground_truth().expect("ground truth");
    let loops: Vec<_> = report.loops().collect();
    for l in &loops {
        let (a, b) = (truth.poses()[l.frames.0], truth.poses()[l.frames.1]);
        let relative = a.inverse() * b;
        let (metres, degrees) = (relative.translation.vector.norm(), relative.rotation.angle().to_degrees());
        let error = relative.inverse() * l.current_from_matched.to_se3();
        let (error_m, error_deg) = (error.translation.vector.norm(), error.rotation.angle().to_degrees());
        eprintln!(
            "{name}: loop {} → {} ({} inliers, {} matches): {metres:.2} m, {degrees:.1}° apart; estimated to {error_m:.3} m, {error_deg:.2}°; moves the keyframe {:.3} over a path of {:.1}",
            l.frames.0, l.frames.1, l.inliers, l.matches, l.correction, l.path_length
        );
        assert!(
            metres < 10.0 && error_m < 0.5 && error_deg < 2.0,
            "{name}: false loop {} → {}",
            l.frames.0,
            l.frames.1
        );
    }
    assert!(
        loops.len() >= min_loops,
        "{name}: {} loops detected, expected at least {min_loops}",
        loops.len()
    );
    // A correction fuses the loop keyframe's neighbourhood into the moved keyframes
    // (SearchAndFuse): the two passes over the same place share their points afterwards.
    for c in report.loop_corrections() {
        eprintln!(
            "{name}: correction moved {} keyframes, fused {} matched and {} neighbourhood points",
            c.corrected_keyframes, c.fused_points, c.neighbourhood_fused
        );
        assert!(c.neighbourhood_fused > 0, "{name}: the loop's neighbourhood was not fused");
    }
}

/// A loop correction is followed by a global BA (a newer loop abandons a running one), written
/// back once done: it lowers the reprojection cost of the whole map by more than 10 %.
fn check_global_ba(name: &str, report: &RunReport, expected: std::ops::RangeInclusive<usize>) {
    let done: Vec<_> = report.global_bas().collect();
    for g in &done {
        eprintln!(
            "{name}: global BA after keyframe {}: {} keyframes, {} points, cost {:.0} → {:.0}, {:.0} ms; {} keyframes and {} points followed",
            g.loop_keyframe,
            g.keyframes,
            g.points,
            g.cost.0,
            g.cost.1,
            g.solve_ms,
            g.propagated_keyframes,
            g.propagated_points
        );
        assert!(g.cost.1 < 0.9 * g.cost.0, "{name}: the global BA lowered the cost by less than 10 %");
        assert!(g.keyframes > 0 && g.points > 0);
    }
    assert!(
        expected.contains(&done.len()),
        "{name}: {} global BAs written back, expected {expected:?}",
        done.len()
    );
}

#[test]
fn stereo_on_a_replay_of_kitti_06() {
    let Some(poses) = test_data::shared_data("kitti/poses/06.txt") else { return };
    let poses = dataset_io::read_trajectory(&poses, TrajectoryFormat::Kitti).expect("KITTI 06 poses");
    let dir = synthetic(poses.poses().to_vec(), Layout::KittiStereo);
    let (sequence, report) = run(&dir, DatasetFormat::Kitti, Mode::Stereo, true, None);
    check_accuracy("KITTI 06 replay", &sequence, &report, 0.2, 0.5);
    // KITTI 06 drives its loop twice over: the revisit closes it once.
    check_loops("KITTI 06 replay", &sequence, &report, 1);
    check_global_ba("KITTI 06 replay", &report, 1..=1);
}

/// The KITTI 04 path replayed (271 frames down one street) without frames 112, 236 and 237, as a
/// paced run once dropped them: with those gone, keyframe 235's bag-of-words match with frame 3
/// (the same parked van 340 m back, over the same road markings) passed every check of ORB-SLAM2's
/// detection, and its correction wrecked the map (ATE 104 m). That loop would move the keyframe by
/// the whole path its map travelled since frame 3; `LoopConfig::max_correction_fraction` refuses it.
#[test]
fn no_false_loop_on_the_kitti_04_replay_with_dropped_frames() {
    let Some(poses) = test_data::shared_data("kitti/poses/04.txt") else { return };
    let poses = dataset_io::read_trajectory(&poses, TrajectoryFormat::Kitti).expect("KITTI 04 poses");
    let copy = copy_sequence(&synthetic(poses.poses().to_vec(), Layout::KittiStereo));
    for index in [112, 236, 237] {
        for sub in ["image_0", "image_1"] {
            std::fs::remove_file(copy.path().join(format!("{sub}/{index:06}.png"))).expect("unlink");
        }
    }
    let (sequence, report) = run(copy.path(), DatasetFormat::Kitti, Mode::Stereo, true, None);
    let e = score(&sequence, &report);
    let ate_percent = 100.0 * e.ape_translation.rmse / e.path_length_m;
    eprintln!(
        "KITTI 04 replay, 3 frames missing: {} tracked of {}, {} loops, ATE {:.3} m ({ate_percent:.3} %)",
        report.tracked(),
        report.frames.len(),
        report.loops().count(),
        e.ape_translation.rmse
    );
    assert_eq!(report.tracked(), report.frames.len() - 3, "every frame with images tracked");
    check_loops("KITTI 04 replay, 3 frames missing", &sequence, &report, 0);
    assert!(ate_percent <= 0.1, "ATE {ate_percent} % of the path");
}

/// The KITTI 05 path replayed (2761 frames, 2.2 km, three revisits), with and without loop
/// correction: about 20 minutes on two cores, so run by hand with
/// `cargo test --release -p integration-tests --test slam_system -- --ignored kitti_05`.
#[test]
#[ignore = "about 20 minutes on 2 cores; run with --ignored"]
fn stereo_on_a_replay_of_kitti_05() {
    let Some(poses) = test_data::shared_data("kitti/poses/05.txt") else { return };
    let poses = dataset_io::read_trajectory(&poses, TrajectoryFormat::Kitti).expect("KITTI 05 poses");
    let dir = synthetic(poses.poses().to_vec(), Layout::KittiStereo);
    let (sequence, report) = run(&dir, DatasetFormat::Kitti, Mode::Stereo, true, None);
    // The bound: ATE ≤ 0.3 % of the path with loop closing.
    check_accuracy("KITTI 05 replay", &sequence, &report, 0.3, 1.0);
    check_loops("KITTI 05 replay", &sequence, &report, 3);
    check_global_ba("KITTI 05 replay", &report, 1..=report.loop_corrections().count());
    let (_, detect_only) = run_with(
        &dir,
        DatasetFormat::Kitti,
        &SystemConfig { loop_correction: false, ..config(Mode::Stereo, true, None) },
    );
    let (with, without) = (score(&sequence, &report), score(&sequence, &detect_only));
    eprintln!(
        "KITTI 05 replay: ATE {:.3} m with loop correction, {:.3} m without",
        with.ape_translation.rmse, without.ape_translation.rmse
    );
    assert!(
        with.ape_translation.rmse <= 0.5 * without.ape_translation.rmse,
        "loop correction halves the ATE"
    );
}

#[test]
fn rgbd_on_the_builtin_sequence() {
    let dir = synthetic(builtin_trajectory(300), Layout::TumRgbd);
    let (sequence, report) = run(&dir, DatasetFormat::Tum, Mode::Rgbd, true, None);
    check_accuracy("built-in RGB-D", &sequence, &report, 0.1, 0.3);
}

/// What a viewer sees of a run (`run_sequence_observed`, behind `slam run --rerun`): each
/// tracked frame's matched keypoints are its tracked points, inside the image, and the map it is
/// shown is the one the report counts; the run itself is the unobserved one.
#[test]
fn an_observed_run_shows_each_frame_its_matches_and_the_map() {
    let dir = synthetic(builtin_trajectory(800), Layout::KittiStereo);
    let sequence = Arc::new(Sequence::open(&dir, DatasetFormat::Kitti).expect("open"));
    let setup = SequenceSetup::new(&sequence, None, Mode::Stereo).expect("setup");
    let config = config(Mode::Stereo, true, Some(30));
    let (width, height) = setup.camera.size;
    let mut seen = 0;
    let observed = slam::system::run_sequence_observed(
        Arc::clone(&sequence),
        setup.clone(),
        &config,
        &mut |report, view| {
            let map = view.map.read();
            assert_eq!((map.keyframe_count(), map.point_count()), (report.map_keyframes, report.map_points));
            if report.camera_from_world.is_some() && report.index > 0 {
                assert_eq!(view.matches.len(), report.tracked_points, "frame {}", report.index);
                assert!(view.matches.iter().all(|(xy, _)| {
                    (0.0..width as f32).contains(&xy[0]) && (0.0..height as f32).contains(&xy[1])
                }));
                seen += 1;
            }
        },
    )
    .expect("observed run");
    assert_eq!(seen, 29, "every frame after the first tracked");
    let (_, plain) = run_with(&dir, DatasetFormat::Kitti, &config);
    assert_eq!(poses(&observed), poses(&plain));
}

/// Lock-step mapping and a deterministic extractor: pipelined or not, the trajectory is the same
/// to the last bit.
#[test]
fn runs_are_deterministic_with_and_without_pipelining() {
    let dir = synthetic(builtin_trajectory(800), Layout::KittiStereo);
    let (_, a) = run(&dir, DatasetFormat::Kitti, Mode::Stereo, true, Some(120));
    let (_, b) = run(&dir, DatasetFormat::Kitti, Mode::Stereo, false, Some(120));
    assert_eq!(poses(&a).len(), 120);
    assert_eq!(poses(&a), poses(&b));
}

/// The GPU backend extracts exactly what the CPU does (and reads the pyramid back for stereo
/// matching), so a whole run — every pose to the last bit, keyframes, map points — is the same.
/// Runs on lavapipe in CI; skips where there is no Vulkan adapter (fails in CI).
#[test]
fn gpu_backend_gives_the_cpu_trajectory() {
    if let Err(e) = slam::gpu_kernels::GpuContext::new() {
        test_data::skip(&format!("no GPU: {e}"));
        return;
    }
    let dir = synthetic(builtin_trajectory(800), Layout::KittiStereo);
    let cpu_config = config(Mode::Stereo, true, Some(16));
    let (_, cpu) = run_with(&dir, DatasetFormat::Kitti, &cpu_config);
    let (_, gpu) =
        run_with(&dir, DatasetFormat::Kitti, &SystemConfig { backend: Backend::Gpu, ..cpu_config });
    eprintln!("GPU backend: {}", gpu.backend);
    assert!(gpu.backend.starts_with("gpu"), "ran on {}", gpu.backend);
    assert_eq!(poses(&cpu).len(), 16);
    assert_eq!(poses(&cpu), poses(&gpu));
    assert_eq!((cpu.keyframes, cpu.map_points), (gpu.keyframes, gpu.map_points));
    assert!(gpu.frames.iter().all(|f| f.warnings.is_empty()), "no fallback");
}

/// KITTI 00 in the shared data: frame 0 is a stereo pair, frames 1–5 have the left image only.
/// The map of frame 0 localizes the five monocular frames.
///
/// The reference is ORB-SLAM2's own stereo estimate of these frames (`trajectories/KITTI_00_ORB.txt`,
/// which had both images of every frame): KITTI's ground truth says the car moved 0.86 m a frame
/// here, ORB-SLAM2 with stereo says 0.67 m, and the images agree with ORB-SLAM2 (the stereo depths
/// match a dense SAD search to 0.1 px), so the ground truth of these first frames is off by about
/// 22 % in scale. Against it the test only prints the error.
#[test]
fn kitti_00_left_frames_localize_against_the_first_stereo_map() {
    let (Some(dir), Some(orb)) =
        (test_data::shared_data("kitti/00"), test_data::shared_data("trajectories/KITTI_00_ORB.txt"))
    else {
        return;
    };
    let orb = dataset_io::read_trajectory(&orb, TrajectoryFormat::Kitti).expect("ORB-SLAM2 estimate");
    let sequence = Arc::new(Sequence::open(&dir, DatasetFormat::Kitti).expect("open KITTI 00"));
    let setup = SequenceSetup::new(&sequence, None, Mode::Stereo).expect("setup");
    let mut warnings = 0;
    let report = run_sequence(Arc::clone(&sequence), setup, &config(Mode::Stereo, true, Some(6)), &mut |f| {
        warnings += f.warnings.len()
    })
    .expect("run");
    assert_eq!(warnings, 5, "frames 1-5 have no right image and say so");
    let truth = sequence.ground_truth().expect("poses");
    for f in &report.frames[1..] {
        let estimate =
            f.camera_from_world.unwrap_or_else(|| panic!("frame {} not tracked", f.index)).inverse();
        let against = |reference: geometry::Se3| {
            let error = estimate.inverse() * reference;
            let travelled = reference.translation.vector.norm();
            (travelled, error.translation.vector.norm(), error.rotation.angle().to_degrees())
        };
        let (travelled, dt, dr) = against(orb.poses()[0].inverse() * orb.poses()[f.index]);
        let (gt_travelled, gt_dt, gt_dr) = against(truth.poses()[0].inverse() * truth.poses()[f.index]);
        eprintln!(
            "frame {}: vs ORB-SLAM2 stereo {dt:.4} m of {travelled:.3} m ({:.2} %), {dr:.4}°; vs KITTI ground truth {gt_dt:.3} m of {gt_travelled:.3} m, {gt_dr:.3}°",
            f.index,
            100.0 * dt / travelled
        );
        assert!(dt <= 0.02 * travelled, "frame {}: {dt} m of {travelled} m", f.index);
        assert!(dr <= 0.2, "frame {}: {dr}°", f.index);
    }
}

/// EuRoC V1_01 (the first 20 frames, the drone still on the ground): the unrectified
/// radial-tangential pair is rectified from its `sensor.yaml` files, every frame is tracked, and
/// the camera stays where the ground truth says it is (it moves less than 3 mm).
#[test]
fn euroc_clip_is_rectified_and_tracked_without_drift() {
    let Some(dir) = test_data::shared_data("euroc/V1_01_easy_head") else { return };
    let sequence = Arc::new(Sequence::open(&dir, DatasetFormat::Euroc).expect("open the EuRoC clip"));
    let setup = SequenceSetup::new(&sequence, None, Mode::Stereo).expect("setup");
    assert!(setup.rectification.is_some());
    let report = run_sequence(Arc::clone(&sequence), setup, &config(Mode::Stereo, true, None), &mut |_| {})
        .expect("run");
    assert_eq!(report.tracked(), report.frames.len(), "every frame tracked");
    let dataset_io::Calibration::Euroc(calibration) = sequence.calibration() else { panic!("EuRoC") };
    let body = dataset_io::read_trajectory(&dir.join("groundtruth_body_tum.txt"), TrajectoryFormat::Tum)
        .expect("ground truth");
    let truth = dataset_io::camera_trajectory(&body, &calibration.left.body_from_camera);
    let estimate = report.trajectory();
    let start = truth.poses()[0];
    let mut worst = 0.0f64;
    for (t, pose) in estimate.timestamps_s().unwrap_or(&[]).iter().zip(estimate.poses()) {
        // The ground-truth pose nearest in time, relative to the first.
        let stamps = truth.timestamps_s().expect("stamped");
        let k = (0..stamps.len())
            .min_by(|&a, &b| (stamps[a] - t).abs().total_cmp(&(stamps[b] - t).abs()))
            .unwrap();
        let moved_truth = (start.inverse() * truth.poses()[k]).translation.vector;
        let moved = pose.translation.vector;
        worst = worst.max((moved - moved_truth).norm());
    }
    eprintln!("EuRoC clip: {} frames tracked, worst position error {:.4} m", report.tracked(), worst);
    assert!(worst < 0.01, "drift {worst} m");
}

/// A broken left image skips its frame with a warning; a missing right image leaves its frame to
/// the left image alone; either way the run goes on and tracks the rest.
#[test]
fn broken_and_missing_images_do_not_stop_the_run() {
    let source = synthetic(builtin_trajectory(60), Layout::KittiStereo);
    let dir = copy_sequence(&source);
    std::fs::remove_file(dir.path().join("image_0/000020.png")).expect("unlink");
    std::fs::write(dir.path().join("image_0/000020.png"), b"not a png").expect("corrupt");
    std::fs::remove_file(dir.path().join("image_1/000025.png")).expect("remove");
    let (_, report) = run(dir.path(), DatasetFormat::Kitti, Mode::Stereo, true, None);
    let warned: Vec<usize> =
        report.frames.iter().filter(|f| !f.warnings.is_empty()).map(|f| f.index).collect();
    assert_eq!(warned, vec![20, 25]);
    assert!(report.frames[20].dropped && report.frames[20].warnings[0].contains("000020.png"));
    assert!(report.frames[25].camera_from_world.is_some(), "tracked from the left image");
    assert_eq!(report.tracked(), 59);
}

/// Twenty black frames while the route comes back into its first street (the camera goes on
/// moving): tracking is lost on them, and when the images return it relocalizes against the
/// keyframes of the first pass (bag of words, EPnP RANSAC, guided search) and goes on as
/// accurately as before. (Blind for 20 frames in a street never seen, there is nothing to
/// relocalize against: ORB-SLAM2 stays lost there too.)
#[test]
fn relocalizes_after_twenty_blank_frames() {
    support::blind_then_relocalized(640..660, 700, &|_| dataset_io::GrayImage::new(1241, 376));
}

/// Local BAs lagged 8 frames beside tracking give the same trajectory to the last
/// bit whatever the threads: one local BA thread and one frame at a time against four BA threads
/// and pipelined extraction, through the loop at frame ~318 and its global BA. Some keyframes are
/// mapped in a hurry behind a BA in flight and some waited for, so both paths are crossed; lag 0
/// is lock-step, which maps every keyframe in full.
#[test]
fn the_lagged_schedule_repeats_whatever_the_threads() {
    let dir = synthetic(builtin_trajectory(400), Layout::KittiStereo);
    let with = |ba_threads: usize, pipeline: bool, lag: usize| {
        let base = config(Mode::Stereo, pipeline, None);
        let mapping = base.mapping.map(|m| slam::mapping::MappingConfig { ba_threads, ..m });
        run_with(
            &dir,
            DatasetFormat::Kitti,
            &SystemConfig { mapping, mapping_schedule: MappingSchedule::Lagged(lag), ..base },
        )
    };
    let (sequence, one) = with(1, false, FAST_MAPPING_LAG);
    let (_, four) = with(4, true, FAST_MAPPING_LAG);
    let poses = |r: &RunReport| {
        r.frames.iter().map(|f| f.camera_from_world.map(|p| p.to_homogeneous())).collect::<Vec<_>>()
    };
    assert_eq!(
        poses(&one),
        poses(&four),
        "same trajectory with 1 and 4 BA threads, with and without pipelining"
    );
    assert_eq!(one.keyframes, four.keyframes);
    assert_eq!(one.map_points, four.map_points);
    let hurried = one.mapping_reports().filter(|m| m.hurried).count();
    let full = one.mapping_reports().filter(|m| m.ba_points > 0).count();
    assert!(hurried > 0 && full > 0, "{hurried} keyframes hurried, {full} with a local BA");
    check_accuracy("built-in stereo, lagged mapping, 400 frames", &sequence, &one, 0.2, 0.5);
    check_loops("built-in stereo, lagged mapping", &sequence, &one, 1);
    let (_, lock_step) = with(1, false, 0);
    assert!(lock_step.mapping_reports().all(|m| !m.hurried), "lock-step maps every keyframe in full");
    assert_eq!(
        lock_step.frames.iter().filter(|f| !f.keyframes.is_empty()).count(),
        lock_step.keyframe_reports().count()
    );
}

/// Which frames a paced run drops depends on timing; nothing after that does: the frames it kept,
/// replayed as fast as possible, give its trajectory to the last bit. The paced run's observer
/// stalls 80 ms on every tenth frame, over two frame periods at 30 Hz, so frames are dropped on
/// any machine.
#[test]
fn a_paced_run_replays_exactly_from_the_frames_it_kept() {
    let dir = synthetic(builtin_trajectory(200), Layout::KittiStereo);
    let sequence = Arc::new(Sequence::open(&dir, DatasetFormat::Kitti).expect("open"));
    let settings = Settings::read(&dir.join("settings.yaml")).ok();
    let setup = SequenceSetup::new(&sequence, settings.as_ref(), Mode::Stereo).expect("setup");
    let paced = SystemConfig { realtime_rate_hz: Some(30.0), ..config(Mode::Stereo, true, None) };
    let stall = |f: &slam::system::FrameReport| {
        if f.index.is_multiple_of(10) {
            std::thread::sleep(std::time::Duration::from_millis(80));
        }
    };
    let first =
        run_sequence(Arc::clone(&sequence), setup.clone(), &paced, &mut |f| stall(f)).expect("paced run");
    let kept: std::collections::BTreeSet<usize> =
        first.frames.iter().filter(|f| !f.dropped).map(|f| f.index).collect();
    assert!(kept.len() < first.frames.len(), "{} of {} frames kept", kept.len(), first.frames.len());
    let replay = SystemConfig { kept_frames: Some(Arc::new(kept)), ..config(Mode::Stereo, true, None) };
    let second = run_sequence(sequence, setup, &replay, &mut |_| {}).expect("replay");
    let poses = |r: &RunReport| {
        r.frames
            .iter()
            .map(|f| (f.dropped, f.camera_from_world.map(|p| p.to_homogeneous())))
            .collect::<Vec<_>>()
    };
    assert!(second.tracked() > 50, "{} frames tracked", second.tracked());
    assert_eq!(poses(&first), poses(&second), "the replay of the kept frames is the paced run");
}

/// Local mapping and loop closing on their own thread (ORB-SLAM2's layout), the global BA on
/// another: not bit-reproducible, but as accurate, the loop at frame ~318 closed and globally
/// adjusted, and the run ends (the mapping thread drains its queue, waits for the global BA and
/// stops; a hang fails the test).
#[test]
fn mapping_on_its_own_thread() {
    let dir = synthetic(builtin_trajectory(400), Layout::KittiStereo);
    let (done, finished) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let sequence = Arc::new(Sequence::open(&dir, DatasetFormat::Kitti).expect("open"));
        let settings = Settings::read(&dir.join("settings.yaml")).ok();
        let setup = SequenceSetup::new(&sequence, settings.as_ref(), Mode::Stereo).expect("setup");
        let config =
            SystemConfig { mapping_schedule: MappingSchedule::Free, ..config(Mode::Stereo, true, None) };
        let report = run_sequence(Arc::clone(&sequence), setup, &config, &mut |_| {}).expect("run");
        let _ = done.send((sequence, report));
    });
    let (sequence, report) =
        finished.recv_timeout(std::time::Duration::from_secs(600)).expect("the run ends within 10 minutes");
    assert!(report.background.iter().all(|k| k.mapping.is_some()), "keyframes were mapped on the thread");
    assert!(!report.background.is_empty() && report.frames.iter().all(|f| f.keyframes.is_empty()));
    check_accuracy("built-in stereo, mapping thread, 400 frames", &sequence, &report, 0.2, 0.5);
    check_loops("built-in stereo, mapping thread", &sequence, &report, 1);
    check_global_ba("built-in stereo, mapping thread", &report, 1..=report.loop_corrections().count());
}

/// The KITTI folder `dir` of `n` frames played backwards: the same images (linked), in reverse
/// order, with the ground truth reversed and the timestamps kept increasing. (Rendering the
/// reversed path would not do: the synthetic world is laid out along the path from its start.)
fn reversed_copy(dir: &Path, n: usize) -> PathBuf {
    let out = dir.with_extension("reversed");
    let _ = std::fs::remove_dir_all(&out);
    for camera in ["image_0", "image_1"] {
        std::fs::create_dir_all(out.join(camera)).expect("folder");
        for i in 0..n {
            let from = dir.join(camera).join(format!("{:06}.png", n - 1 - i));
            std::os::unix::fs::symlink(from, out.join(camera).join(format!("{i:06}.png"))).expect("link");
        }
    }
    for file in ["calib.txt", "times.txt", "settings.yaml"] {
        std::fs::copy(dir.join(file), out.join(file)).expect("copy");
    }
    let poses = std::fs::read_to_string(dir.join("poses.txt")).expect("poses");
    let reversed: Vec<&str> = poses.lines().rev().collect();
    std::fs::write(out.join("poses.txt"), reversed.join("\n") + "\n").expect("write poses");
    out
}

/// ORB-SLAM2's localization mode on a saved map: a run maps 250 frames of the built-in route and
/// saves the map; the file reloads to the same bytes; then the same stretch driven backwards is
/// localized in the loaded map (the first frame by relocalization, from anywhere on it) without
/// adding to it. A truncated or flipped file is refused with an error naming it.
#[test]
fn saved_map_reloads_and_localizes_the_route_driven_backwards() {
    let route = builtin_trajectory(250);
    let forward = synthetic(route.clone(), Layout::KittiStereo);
    let (sequence, mapped) = run(&forward, DatasetFormat::Kitti, Mode::Stereo, true, None);
    let mapping_ate = score(&sequence, &mapped).ape_translation.rmse;
    let settings = Settings::read(&forward.join("settings.yaml")).ok();
    let setup = SequenceSetup::new(&sequence, settings.as_ref(), Mode::Stereo).expect("setup");
    let file = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("builtin-250.map");
    let v = vocabulary();
    slam::map_file::save_map(&file, &mapped.map.read(), &setup, Some(&v)).expect("save");
    let loaded = slam::map_file::load_map(&file, &setup, Some(&v)).expect("load");
    let again = file.with_extension("again.map");
    slam::map_file::save_map(&again, &loaded, &setup, Some(&v)).expect("save again");
    assert_eq!(std::fs::read(&file).expect("read"), std::fs::read(&again).expect("read"), "save, load, save");
    assert_eq!((loaded.keyframe_count(), loaded.point_count()), (mapped.keyframes, mapped.map_points));

    let backward = reversed_copy(&forward, route.len());
    let config = SystemConfig {
        tracker: TrackerConfig { localization_only: true, ..TrackerConfig::default() },
        initial_map: Some(Arc::new(loaded)),
        ..config(Mode::Stereo, true, None)
    };
    let (reversed, localized) = run_with(&backward, DatasetFormat::Kitti, &config);
    let e = score(&reversed, &localized);
    eprintln!(
        "localization in the saved map, route backwards: {} of {} frames tracked, {} relocalization(s), ATE {:.5} m (mapping run: {mapping_ate:.5} m)",
        localized.tracked(),
        localized.frames.len(),
        localized.relocalizations,
        e.ape_translation.rmse
    );
    assert!(localized.tracked() as f64 >= 0.99 * localized.frames.len() as f64, "frames tracked");
    // The map fixes the accuracy: each frame is placed on it by motion-only BA, as the mapping
    // run placed it relative to its reference keyframe (measured: 0.03799 against 0.03795 m).
    assert!(
        e.ape_translation.rmse <= 1.01 * mapping_ate,
        "ATE {} above the mapping run's",
        e.ape_translation.rmse
    );
    assert!(localized.relocalizations >= 1, "the first frame is found by relocalization");
    assert_eq!(localized.keyframes, mapped.keyframes, "localization adds no keyframes");
    assert_eq!(localized.map_points, mapped.map_points, "localization adds no points");

    let bytes = std::fs::read(&file).expect("read");
    let broken = file.with_extension("broken.map");
    for (what, damaged) in [
        ("truncated", bytes[..bytes.len() / 2].to_vec()),
        ("flipped", {
            let mut b = bytes.clone();
            b[bytes.len() / 3] ^= 1;
            b
        }),
    ] {
        std::fs::write(&broken, damaged).expect("write");
        let error = slam::map_file::load_map(&broken, &setup, Some(&v)).expect_err(what).to_string();
        eprintln!("{what} map file: {error}");
        assert!(error.contains("broken.map"), "{what}: the error names the file: {error}");
    }
}

/// The stop flag (what SIGINT / SIGTERM raise in `slam run`) ends a run promptly: raised just
/// after the loop at frame ~318, while its global BA runs and local BA windows are large, the
/// run returns within 2 s (0.1–0.45 s measured with the binary), the global BA abandoned, and the
/// report holds every frame processed, each tracked.
#[test]
fn a_raised_stop_flag_ends_the_run_promptly() {
    let dir = synthetic(builtin_trajectory(400), Layout::KittiStereo);
    let sequence = Arc::new(Sequence::open(&dir, DatasetFormat::Kitti).expect("open"));
    let settings = Settings::read(&dir.join("settings.yaml")).ok();
    let setup = SequenceSetup::new(&sequence, settings.as_ref(), Mode::Stereo).expect("setup");
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let config = SystemConfig { stop: Some(Arc::clone(&stop)), ..config(Mode::Stereo, true, None) };
    let mut raised_at = None;
    let report = run_sequence(Arc::clone(&sequence), setup, &config, &mut |f| {
        if f.index == 325 {
            stop.store(true, std::sync::atomic::Ordering::Relaxed);
            raised_at = Some(std::time::Instant::now());
        }
    })
    .expect("run");
    let took = raised_at.expect("frame 325 reached").elapsed();
    eprintln!("stopped {:.3} s after the flag, {} frames reported", took.as_secs_f64(), report.frames.len());
    assert!(took < std::time::Duration::from_secs(2), "took {took:?} to stop");
    assert!(report.stopped);
    assert!((326..=328).contains(&report.frames.len()), "{} frames", report.frames.len());
    assert_eq!(report.tracked(), report.frames.len(), "every processed frame tracked");
    assert_eq!(report.loop_corrections().count(), 1, "the loop at ~318 was closed");
    assert_eq!(report.global_bas().count(), 0, "its global BA, still running, was abandoned");
}

/// Frames at a camera rate the system cannot follow (1 kHz): late frames are dropped, the
/// newest winning, and the stream starts when the system asks for its first frame, so frame 0
/// is never lost to the setup (on the H100 machine the GPU extractor's setup outlasted a frame
/// period and frame 0 was dropped). Frames per second count from then too.
#[test]
fn a_camera_too_fast_drops_late_frames_but_not_the_first() {
    let dir = synthetic(builtin_trajectory(800), Layout::KittiStereo);
    let mut realtime = config(Mode::Stereo, false, Some(40));
    realtime.realtime_rate_hz = Some(1000.0);
    let (_, report) = run_with(&dir, DatasetFormat::Kitti, &realtime);
    let dropped: Vec<usize> = report.frames.iter().filter(|f| f.dropped).map(|f| f.index).collect();
    eprintln!(
        "1 kHz: {} of {} frames processed, dropped {dropped:?}; setup {:.3} s, stream {:.3} s",
        report.processed(),
        report.frames.len(),
        report.setup_s,
        report.wall_s
    );
    assert_eq!(report.frames.len(), 40, "every frame is reported, processed or dropped");
    assert!(!report.frames[0].dropped, "the first frame is processed");
    assert!(report.frames[0].camera_from_world.is_some(), "and starts the map");
    assert!(dropped.len() >= 20, "a frame takes well over a millisecond: most are dropped");
    assert!(report.frames.last().is_some_and(|f| !f.dropped), "the newest frame wins: the last is processed");
    assert!(report.setup_s > 0.0 && report.wall_s > 0.0);
}
