//! Fault injection on a short synthetic stereo sequence: each test damages a copy of it the way
//! a real camera or disk does, runs the whole system, and checks that the run ends without a
//! panic, that every frame has its line in the trajectory (tracked or not), and that what the
//! report says happened (warnings, lost frames) is what was injected.
#![allow(clippy::print_stderr)] // the tests print the figures they check

mod support;

use dataset_io::{DatasetFormat, Sequence, TrajectoryFormat};
use slam::synth::{Layout, builtin_trajectory};
use slam::system::{Mode, RunReport};
use support::{copy_sequence, replace_image, run, score, synthetic};

/// Frames of the sequence the faults are injected into.
const FRAMES: usize = 120;

/// The clean sequence (rendered once) and a copy of it to damage.
fn damaged_copy() -> tempfile::TempDir {
    copy_sequence(&synthetic(builtin_trajectory(FRAMES), Layout::KittiStereo))
}

/// The trajectory files a run writes hold one line per processed frame in order (KITTI: every
/// frame, tracked or not; TUM: the tracked ones), and read back.
fn check_trajectory_files(report: &RunReport, n: usize) {
    let dir = tempfile::tempdir_in(env!("CARGO_TARGET_TMPDIR")).expect("folder");
    let kitti = dir.path().join("trajectory_kitti.txt");
    dataset_io::write_trajectory(&kitti, &report.every_frame_trajectory(), TrajectoryFormat::Kitti)
        .expect("write");
    let read = dataset_io::read_trajectory(&kitti, TrajectoryFormat::Kitti).expect("read back");
    assert_eq!(read.len(), n, "one KITTI line per frame");
    let tum = dir.path().join("trajectory_tum.txt");
    dataset_io::write_trajectory(&tum, &report.trajectory(), TrajectoryFormat::Tum).expect("write");
    let read = dataset_io::read_trajectory(&tum, TrajectoryFormat::Tum).expect("read back");
    assert_eq!(read.len(), report.tracked(), "one TUM line per tracked frame");
}

/// Right images of another size (a camera that switched mode) for six frames: each of those
/// frames says so and is tracked from its left image alone; nothing else changes.
#[test]
fn right_images_of_another_size_leave_their_frames_to_the_left_image() {
    let dir = damaged_copy();
    let small = dataset_io::GrayImage::from_pixel(640, 480, [90].into());
    let faulty = 50..56;
    for i in faulty.clone() {
        replace_image(dir.path(), "image_1", i, &small);
    }
    let (sequence, report) = run(dir.path(), DatasetFormat::Kitti, Mode::Stereo, true, None);
    let warned: Vec<usize> =
        report.frames.iter().filter(|f| !f.warnings.is_empty()).map(|f| f.index).collect();
    assert_eq!(warned, faulty.clone().collect::<Vec<_>>());
    for i in faulty {
        let w = &report.frames[i].warnings;
        assert!(w.len() == 1 && w[0].contains("640×480") && w[0].contains("left image alone"), "{w:?}");
    }
    assert_eq!(report.tracked(), FRAMES, "every frame tracked");
    let e = score(&sequence, &report);
    let ate_percent = 100.0 * e.ape_translation.rmse / e.path_length_m;
    eprintln!(
        "right images 640×480 on frames 50–55: ATE {:.4} m ({ate_percent:.3} %)",
        e.ape_translation.rmse
    );
    assert!(ate_percent < 0.5, "ATE {ate_percent} % of the path");
    check_trajectory_files(&report, FRAMES);
}

/// A duplicated timestamp and two frames out of order in `times.txt`: the folder opens with one
/// warning per bad line naming the file, the frames run in the order listed, and the trajectory is
/// the clean folder's to the last bit (the motion model counts frames, not seconds).
#[test]
fn duplicate_and_out_of_order_timestamps_are_reported_and_the_run_goes_on() {
    let dir = damaged_copy();
    let times_path = dir.path().join("times.txt");
    let mut times: Vec<String> =
        std::fs::read_to_string(&times_path).expect("times").lines().map(str::to_string).collect();
    times[30] = times[29].clone();
    times.swap(70, 71);
    std::fs::write(&times_path, times.join("\n") + "\n").expect("write times");
    let sequence = Sequence::open(dir.path(), DatasetFormat::Kitti).expect("open");
    let warnings = sequence.warnings();
    assert_eq!(warnings.len(), 2, "{warnings:?}");
    assert!(warnings[0].contains("times.txt") && warnings[0].contains("frame 30"), "{warnings:?}");
    assert!(warnings[1].contains("frame 71"), "{warnings:?}");
    let (_, damaged) = run(dir.path(), DatasetFormat::Kitti, Mode::Stereo, true, None);
    let clean_dir = synthetic(builtin_trajectory(FRAMES), Layout::KittiStereo);
    let (_, clean) = run(&clean_dir, DatasetFormat::Kitti, Mode::Stereo, true, None);
    assert_eq!(damaged.tracked(), FRAMES);
    assert_eq!(support::poses(&damaged), support::poses(&clean), "the same trajectory");
    check_trajectory_files(&damaged, FRAMES);
}

/// A frozen stream: the camera delivers frame 60 again and again for 20 frames, then goes on
/// where it stopped (the vehicle waited). Every frame is tracked and the repeats stay in one
/// place: the first ones settle 11 mm from frame 61's estimate, the rest agree within 4.5 mm
/// (keyframes made during the freeze are still adjusted by local BA, and the repeats follow
/// their reference keyframes). ATE 0.050 % of the path; 0.60 % before map points took their
/// most central descriptor, when the first moving frame after the freeze was tracked 0.65 m off.
#[test]
fn a_frozen_stream_is_tracked_in_place() {
    let source = synthetic(builtin_trajectory(FRAMES), Layout::KittiStereo);
    let (freeze, hold) = (60usize, 20usize);
    let source_of = |i: usize| {
        if i <= freeze {
            i
        } else if i <= freeze + hold {
            freeze
        } else {
            i - hold
        }
    };
    let n = FRAMES + hold;
    let dir = tempfile::tempdir_in(env!("CARGO_TARGET_TMPDIR")).expect("folder");
    for sub in ["image_0", "image_1"] {
        std::fs::create_dir_all(dir.path().join(sub)).expect("folder");
        for i in 0..n {
            let from = source.join(format!("{sub}/{:06}.png", source_of(i)));
            std::fs::copy(from, dir.path().join(format!("{sub}/{i:06}.png"))).expect("copy");
        }
    }
    for file in ["calib.txt", "settings.yaml"] {
        std::fs::copy(source.join(file), dir.path().join(file)).expect("copy");
    }
    let text = std::fs::read_to_string(source.join("poses.txt")).expect("poses");
    let poses: Vec<&str> = text.lines().collect();
    let held: Vec<&str> = (0..n).map(|i| poses[source_of(i)]).collect();
    std::fs::write(dir.path().join("poses.txt"), held.join("\n") + "\n").expect("poses");
    let times: Vec<String> = (0..n).map(|i| format!("{:.6e}", i as f64 * 0.1)).collect();
    std::fs::write(dir.path().join("times.txt"), times.join("\n") + "\n").expect("times");

    let (sequence, report) = run(dir.path(), DatasetFormat::Kitti, Mode::Stereo, true, None);
    assert_eq!(report.tracked(), n, "every frame tracked");
    let centre = |i: usize| {
        let pose = report.frames[i].camera_from_world.expect("tracked");
        pose.inverse().translation.vector
    };
    // Frame `freeze` and its first two repeats are tracked while the motion model still predicts
    // motion and the velocity decays; from then on the repeats must agree with one another.
    let settled = freeze + 3;
    let spread = (settled..=freeze + hold).map(|i| (centre(i) - centre(settled)).norm()).fold(0.0, f64::max);
    let settling = (centre(freeze + 1) - centre(settled)).norm();
    let e = score(&sequence, &report);
    let ate_percent = 100.0 * e.ape_translation.rmse / e.path_length_m;
    eprintln!(
        "frozen for {hold} frames at {freeze}: settled by {settling:.4} m, then held within {spread:.6} m, ATE {:.4} m ({ate_percent:.3} %)",
        e.ape_translation.rmse
    );
    assert!(settling < 0.02, "the first repeats settle {settling} m away");
    assert!(spread < 0.01, "the frozen frames moved {spread} m");
    assert!(ate_percent < 0.2, "ATE {ate_percent} % of the path");
    check_trajectory_files(&report, n);
}

/// The camera covered for 50 frames while the route comes back into its first street (the car
/// goes on moving): lost on exactly those frames, and one relocalization against the first
/// pass's keyframes when the images return; the trajectory after it stays accurate.
#[test]
fn a_camera_covered_for_fifty_frames_relocalizes_when_uncovered() {
    let report = support::blind_then_relocalized(630..680, 720);
    check_trajectory_files(&report, 720);
}
