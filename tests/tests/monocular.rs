//! Monocular SLAM through the whole system on synthetic sequences (left images only): the
//! two-view start, tracking and triangulating local mapping against the ground truth after a
//! Sim(3) alignment, and degenerate starts that must not make a map.
#![allow(clippy::print_stderr)] // the tests print the figures they check

mod support;

use dataset_io::DatasetFormat;
use geometry::Se3;
use geometry::nalgebra::{Translation3, UnitQuaternion, Vector3};
use metrics::AlignMode;
use slam::synth::{Layout, builtin_trajectory};
use slam::system::{Mode, RunReport};
use slam::tracking::tracker::TrackingState;
use support::{config, copy_sequence, poses, replace_image, run, run_with, score_aligned, synthetic};

/// The first frame with a pose: where the map started.
fn first_tracked(report: &RunReport) -> Option<usize> {
    report.frames.iter().position(|f| f.camera_from_world.is_some())
}

/// The bounds on the built-in route's first 400 frames (a lap and the start of the
/// revisit): initialized within 30 frames, ≥ 99 % of frames with a pose, Sim(3)-aligned ATE
/// ≤ 0.5 % of the path (the pin is tighter: 0.15 %, near the 0.06 % measured), and every
/// detected loop joins two places the ground truth puts within 10 m of each other.
#[test]
fn mono_on_the_builtin_sequence() {
    let dir = synthetic(builtin_trajectory(800), Layout::KittiStereo);
    let (sequence, report) = run(&dir, DatasetFormat::Kitti, Mode::Monocular, true, Some(400));
    let start = first_tracked(&report).expect("initialized");
    let e = score_aligned(&sequence, &report, AlignMode::Sim3);
    let ate_percent = 100.0 * e.ape_translation.rmse / e.path_length_m;
    eprintln!(
        "built-in mono: initialized at frame {start}, {} of {} frames tracked, {} keyframes, {} points, \
         {} loops; path {:.0} m, ATE {:.3} m ({ate_percent:.3} %), scale {:.3}",
        report.tracked(),
        report.frames.len(),
        report.keyframes,
        report.map_points,
        report.loops().count(),
        e.path_length_m,
        e.ape_translation.rmse,
        e.alignment.scale
    );
    assert!(start < 30, "initialized at frame {start}");
    // Of the 400 frames run (the metric's coverage counts the whole sequence's 800).
    let coverage = report.tracked() as f64 / report.frames.len() as f64;
    assert!(coverage >= 0.99, "coverage {coverage}");
    assert!(ate_percent <= 0.15, "ATE {ate_percent} % of the path");
    let truth = sequence.ground_truth().expect("ground truth");
    for l in report.loops() {
        let (a, b) =
            (truth.poses()[l.frames.0].translation.vector, truth.poses()[l.frames.1].translation.vector);
        assert!((a - b).norm() < 10.0, "loop {:?} joins places {:.1} m apart", l.frames, (a - b).norm());
    }
}

/// The initializer's frames are chosen from the tracker's state two frames back, so a pipelined
/// run and a sequential one extract and track the same: the same trajectory to the last bit.
#[test]
fn mono_runs_are_deterministic_with_and_without_pipelining() {
    let dir = synthetic(builtin_trajectory(800), Layout::KittiStereo);
    let (_, a) = run(&dir, DatasetFormat::Kitti, Mode::Monocular, true, Some(60));
    let (_, b) = run(&dir, DatasetFormat::Kitti, Mode::Monocular, false, Some(60));
    assert!(poses(&a).len() >= 58, "{} frames tracked", poses(&a).len());
    assert_eq!(poses(&a), poses(&b));
}

/// A camera turning on the spot (1.5° a frame, no translation) gives no parallax: no map.
#[test]
fn pure_rotation_does_not_initialize() {
    let poses: Vec<Se3> = (0..40)
        .map(|k| {
            let yaw = (1.5 * k as f64).to_radians();
            Se3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw),
            )
        })
        .collect();
    let dir = synthetic(poses, Layout::KittiStereo);
    let (_, report) = run(&dir, DatasetFormat::Kitti, Mode::Monocular, true, None);
    eprintln!(
        "pure rotation: {} of {} frames with a pose, {} keyframes",
        report.tracked(),
        report.frames.len(),
        report.keyframes
    );
    assert_eq!(report.tracked(), 0, "a map from a pure rotation");
    assert!(report.frames.iter().all(|f| f.state == TrackingState::NotInitialized));
}

/// Featureless frames (a uniform gray, as a lens cap or a white wall) never start a map; the
/// first textured frames after them do, and the run is tracked from there.
#[test]
fn featureless_frames_do_not_initialize() {
    let source = synthetic(builtin_trajectory(800), Layout::KittiStereo);
    let dir = copy_sequence(&source);
    let gray = dataset_io::GrayImage::from_raw(1241, 376, vec![128; 1241 * 376]).expect("a gray image");
    for i in 0..20 {
        replace_image(dir.path(), "image_0", i, &gray);
    }
    let (_, report) = run_with(dir.path(), DatasetFormat::Kitti, &config(Mode::Monocular, true, Some(60)));
    let start = first_tracked(&report).expect("initialized after the gray frames");
    eprintln!("featureless start: first pose at frame {start}, {} of 60 tracked", report.tracked());
    assert!(start >= 20, "a map from featureless frames (frame {start})");
    assert!(start < 30, "initialized at frame {start}, 10 textured frames after the gray ones");
    assert_eq!(report.tracked(), report.frames.len() - start, "every frame from the start tracked");
}
