//! Fault injection on a short synthetic stereo sequence: each test damages a copy of it the way
//! a real camera or disk does, runs the whole system, and checks that the run ends without a
//! panic, that every frame has its line in the trajectory (tracked or not), and that what the
//! report says happened (warnings, lost frames) is what was injected.
#![allow(clippy::print_stderr)] // the tests print the figures they check

mod support;

use dataset_io::{DatasetFormat, Sequence, TrajectoryFormat};
use slam::metrics::AlignMode;
use slam::synth::{Layout, builtin_trajectory};
use slam::system::SystemConfig;
use slam::system::{Mode, RunReport};
use slam::tracking::tracker::TrackerConfig;
use support::{
    config, copy_sequence, replace_image, run, run_with, score, score_aligned, score_trajectory, synthetic,
};

/// Frames of the sequence the faults are injected into.
const FRAMES: usize = 120;

/// The clean sequence (rendered once) and a copy of it to damage.
fn damaged_copy() -> tempfile::TempDir {
    copy_sequence(&synthetic(builtin_trajectory(FRAMES), Layout::KittiStereo))
}

/// The trajectory files a run writes hold one line per processed frame in order (KITTI: every
/// frame, tracked or not; TUM: the ones with a pose in the first map, which is every tracked one
/// unless a new map started and was never merged), and read back.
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
    let in_first = report.frames.iter().filter(|f| f.camera_from_world.is_some() && f.map == Some(0)).count();
    assert_eq!(read.len(), in_first, "one TUM line per frame posed in the first map");
    if report.frame_maps() == [0] {
        assert_eq!(read.len(), report.tracked(), "one map: every tracked frame in it");
    }
}

/// A 1241×376 frame of sensor noise: uniform random pixels (xorshift from `seed`).
fn noise(mut state: u64) -> dataset_io::GrayImage {
    dataset_io::GrayImage::from_fn(1241, 376, |_, _| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        [(state >> 56) as u8].into()
    })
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

/// 50 frames without a picture while the route comes back into its first street (the car goes
/// on moving): 20 white (the sun in the lens), 10 of sensor noise (uniform random pixels: many
/// corners, descriptors that match nothing), 20 black (the camera covered). Lost on exactly
/// those frames, never placed by the noise, and one relocalization against the first pass's
/// keyframes when the images return; the trajectory after it stays accurate.
#[test]
fn fifty_white_noise_and_black_frames_are_lost_and_relocalized_after() {
    let (start, end) = (630, 680);
    let image = |i: usize| {
        let (w, h) = (1241, 376);
        match i - start {
            0..20 => dataset_io::GrayImage::from_pixel(w, h, [255].into()),
            20..30 => noise(0x9e37_79b9_7f4a_7c15 ^ i as u64),
            _ => dataset_io::GrayImage::new(w, h),
        }
    };
    let report = support::blind_then_relocalized(start..end, 720, &image);
    check_trajectory_files(&report, 720);
}

/// 40 frames down a street at 1 m a frame, a right turn of 90° in `steps` frames (yaw about the
/// camera's down axis, 0.15 m a frame meanwhile), then 50 frames down the cross street at 1 m a
/// frame. Returns the run, its sequence and the frame the turn starts at.
fn quarter_turn(steps: usize, config: &SystemConfig) -> (std::sync::Arc<Sequence>, RunReport, usize) {
    use geometry::Se3;
    use geometry::nalgebra::{Translation3, UnitQuaternion, Vector3};
    const TURN: usize = 40;
    let mut poses = Vec::new();
    let mut at = Vector3::zeros();
    let mut yaw: f64 = 0.0;
    let mut push = |at: Vector3<f64>, yaw: f64| {
        let rotation = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw);
        poses.push(Se3::from_parts(Translation3::from(at), rotation));
    };
    for _ in 0..TURN {
        push(at, yaw);
        at.z += 1.0;
    }
    for _ in 0..steps {
        yaw += std::f64::consts::FRAC_PI_2 / steps as f64;
        at += 0.15 * Vector3::new(yaw.sin(), 0.0, yaw.cos());
        push(at, yaw);
    }
    for _ in 0..50 {
        at.x += 1.0;
        push(at, yaw);
    }
    let n = poses.len();
    let dir = synthetic(poses, Layout::KittiStereo);
    let (sequence, report) = run_with(&dir, DatasetFormat::Kitti, config);
    assert_eq!(report.frames.len(), n, "every frame reported");
    check_trajectory_files(&report, n);
    (sequence, report, TURN)
}

/// Distance of each posed frame's camera centre from the truth, metres. Stereo is metric and
/// the world is the first camera's, so no alignment.
fn position_errors(sequence: &Sequence, report: &RunReport) -> Vec<(usize, f64)> {
    let truth = sequence.ground_truth().expect("ground truth").poses();
    report
        .frames
        .iter()
        .filter_map(|f| {
            let centre = f.camera_from_world?.inverse().translation.vector;
            Some((f.index, (centre - truth[f.index].translation.vector).norm()))
        })
        .collect()
}

/// A quarter turn in two frames, 45° each (twelve times the built-in route's sharpest yaw rate,
/// 3.75° a frame): the motion model predicts straight on, the optimization from the last pose
/// cannot reach a pose 45° away, and the search on the reference keyframe by RANSAC places
/// the frame. Every frame is tracked, as accurately as the straight parts.
#[test]
fn a_quarter_turn_in_two_frames_is_tracked_through() {
    use slam::tracking::tracker::TrackingState;
    let (sequence, report, turn) = quarter_turn(2, &config(Mode::Stereo, true, None));
    let errors = position_errors(&sequence, &report);
    let worst = errors.iter().map(|e| e.1).fold(0.0, f64::max);
    eprintln!(
        "quarter turn in 2 frames at frame {turn}: {} of {} frames tracked, worst position error {worst:.3} m",
        report.tracked(),
        report.frames.len()
    );
    assert!(report.frames.iter().all(|f| f.state == TrackingState::Ok), "every frame tracked");
    assert!(worst < 0.15, "a frame placed {worst} m from the truth");
}

/// A quarter turn between two frames: no overlap is left (KITTI's field of view is 81°), and the
/// cross street is a scene the map has never seen. Tracking is lost at the turn; as ORB-SLAM2
/// (`new_map_after` 0: stereo keeps its map and waits to relocalize) it stays lost, and no frame
/// after it gets a wrong pose.
#[test]
fn an_instant_quarter_turn_into_an_unmapped_street_is_lost_never_misplaced_without_new_maps() {
    use slam::tracking::tracker::TrackingState;
    let orbslam2 = SystemConfig {
        tracker: TrackerConfig { new_map_after: 0, ..TrackerConfig::default() },
        ..config(Mode::Stereo, true, None)
    };
    let (sequence, report, turn) = quarter_turn(1, &orbslam2);
    let errors = position_errors(&sequence, &report);
    let lost = report.frames.iter().filter(|f| f.is_lost()).count();
    let worst = errors.iter().map(|e| e.1).fold(0.0, f64::max);
    eprintln!(
        "instant quarter turn at frame {turn}, no new maps: {} of {} frames with a pose, {lost} lost, {} relocalizations, worst position error {worst:.3} m",
        errors.len(),
        report.frames.len(),
        report.relocalizations
    );
    assert!(report.frames[..turn].iter().all(|f| f.state == TrackingState::Ok), "tracked before the turn");
    assert_eq!(report.frames[turn].state, TrackingState::Lost, "the turn is not trackable");
    assert!(worst < 0.15, "a frame placed {worst} m from the truth");
    assert_eq!(lost, report.frames.len() - report.tracked(), "lost frames are the frames without a pose");
}

/// The same instant quarter turn with the atlas: lost at the turn, a new map from the third
/// frame after it at the latest, every frame after that tracked in it. The route never returns,
/// so the maps stay apart: the first map's frames are where the truth has them, the new map's
/// are right in its own world (after one SE(3) alignment of it alone), and each has its own
/// trajectory.
#[test]
fn an_instant_quarter_turn_into_an_unmapped_street_starts_a_new_map() {
    use slam::tracking::tracker::TrackingState;
    let (sequence, report, turn) = quarter_turn(1, &config(Mode::Stereo, true, None));
    let maps = report.map.read().maps().to_vec();
    let started = report.frames.iter().position(|f| f.map == Some(1));
    let first_map_error = position_errors(&sequence, &report)
        .into_iter()
        .filter(|&(i, _)| report.frames[i].map == Some(0))
        .map(|e| e.1)
        .fold(0.0, f64::max);
    let second = report.map_trajectory(1);
    let e = score_trajectory(&sequence, &second, AlignMode::Se3);
    eprintln!(
        "instant quarter turn at frame {turn}: {} maps, the new one from frame {started:?} with {} frames (ATE {:.3} m, worst {:.3} m in its own world), first map worst {first_map_error:.3} m",
        maps.len(),
        second.len(),
        e.ape_translation.rmse,
        e.ape_translation.max
    );
    assert!(report.frames[..turn].iter().all(|f| f.state == TrackingState::Ok), "tracked before the turn");
    assert_eq!(report.frames[turn].state, TrackingState::Lost, "the turn is not trackable");
    assert_eq!(maps.len(), 2, "one new map");
    assert!(maps[1].merged_into.is_none(), "nothing to merge with");
    let started = started.expect("a new map");
    assert!(started <= turn + 3, "the new map starts at frame {started}");
    assert!(report.frames[started..].iter().all(|f| f.map == Some(1)), "every later frame tracked in it");
    assert!(first_map_error < 0.15, "a frame of the first map placed {first_map_error} m from the truth");
    assert!(e.ape_translation.max < 0.15, "the new map is {} m off its own alignment", e.ape_translation.max);
}

/// The built-in route's first `frames` frames with its first corner turned in place: on from
/// where the built-in turn begins, straight to the corner at the speed it began at, a quarter
/// turn between two frames there, straight along the cross street to where the built-in turn
/// ends at the speed it ends at, then the built-in route again. Returns the poses and the frame
/// of the quarter turn.
fn builtin_with_an_instant_first_turn(frames: usize) -> (Vec<geometry::Se3>, usize) {
    use geometry::Se3;
    use geometry::nalgebra::{Translation3, Vector3};
    let poses = builtin_trajectory(frames);
    // Heading from the first street (+z) towards the cross street (+x), radians.
    let yaw = |p: &Se3| {
        let forward = p.rotation * Vector3::z();
        forward.x.atan2(forward.z)
    };
    let begin = poses.iter().position(|p| yaw(p) > 0.02).expect("a first turn");
    let end = poses.iter().position(|p| yaw(p) > std::f64::consts::FRAC_PI_2 - 0.02).expect("a first turn");
    let at = |i: usize| poses[i].translation.vector;
    let corner = Vector3::new(at(begin - 1).x, 0.0, at(end).z);
    let (speed_in, speed_out) = ((at(begin - 1) - at(begin - 2)).norm(), (at(end + 1) - at(end)).norm());
    let mut route: Vec<Se3> = poses[..begin].to_vec();
    let mut position = at(begin - 1);
    while position.z + speed_in < corner.z {
        position.z += speed_in;
        route.push(Se3::from_parts(Translation3::from(position), poses[begin - 1].rotation));
    }
    let turn = route.len();
    position = corner;
    while position.x < at(end).x - speed_out {
        route.push(Se3::from_parts(Translation3::from(position), poses[end].rotation));
        position.x += speed_out;
    }
    route.extend_from_slice(&poses[end..]);
    (route, turn)
}

/// The built-in route with its first corner turned between two frames, into a street the map
/// has never seen: lost at the turn, a new map from the third frame after it at the latest,
/// every frame after that tracked. When the route comes back to its start the new map
/// recognizes the first street and merges into it; when the second lap has turned the corner,
/// its keyframes in the cross street see none of the points the new map made there (nothing
/// links the two in the covisibility graph) until a loop inside the merged map finds them. One
/// world for the whole run, whose ATE is within twice that of the built-in route over the same stretch,
/// and no frame more than 1 m from the truth (one SE(3) alignment of the run).
#[test]
fn an_instant_quarter_turn_at_the_first_corner_starts_a_new_map_that_merges_where_the_route_returns() {
    use slam::tracking::tracker::TrackingState;
    const FRAMES: usize = 500;
    let (poses, turn) = builtin_with_an_instant_first_turn(FRAMES);
    let n = poses.len();
    let dir = synthetic(poses, Layout::KittiStereo);
    let (sequence, report) = run(&dir, DatasetFormat::Kitti, Mode::Stereo, true, None);
    let clean_dir = synthetic(builtin_trajectory(800), Layout::KittiStereo);
    let (clean_sequence, clean_report) =
        run(&clean_dir, DatasetFormat::Kitti, Mode::Stereo, true, Some(FRAMES));
    let clean = score(&clean_sequence, &clean_report).ape_translation.rmse;
    assert_eq!(report.frames.len(), n, "every frame reported");
    check_trajectory_files(&report, n);
    let maps = report.map.read().maps().to_vec();
    let merged_at = report.merged_at_frame(1);
    let loops: Vec<(usize, usize)> = report.loops().map(|l| l.frames).collect();
    let seams: Vec<usize> = report.seams().map(|s| s.frame_index).collect();
    let started =
        report.frames[turn + 1..].iter().position(|f| f.camera_from_world.is_some()).map(|s| s + turn + 1);
    let e = score(&sequence, &report);
    let worst = e.ape_translation.max;
    eprintln!(
        "instant quarter turn at frame {turn} of {n}: {} maps ({maps:?}), tracked again from frame {started:?}, merged at frame {merged_at:?}, loops (frames) {loops:?}, seams crossed at frames {seams:?}, {} frames with a pose, ATE {:.3} m (the built-in route's first {FRAMES} frames: {clean:.3} m), worst {worst:.3} m",
        maps.len(),
        report.tracked(),
        e.ape_translation.rmse,
    );
    assert!(report.frames[..turn].iter().all(|f| f.state == TrackingState::Ok), "tracked before the turn");
    assert_eq!(report.frames[turn].state, TrackingState::Lost, "the turn is not trackable");
    let started = started.expect("tracked again");
    assert!(started <= turn + 3, "the new map starts at frame {started}");
    assert!(
        report.frames[started..].iter().all(|f| f.camera_from_world.is_some()),
        "every later frame tracked"
    );
    assert_eq!(maps.len(), 2, "one new map");
    assert_eq!(maps[1].merged_into.map(|m| m.0), Some(0), "merged where the route returns");
    assert!(report.frames.iter().all(|f| f.camera_from_world.is_none() || f.map == Some(0)), "one world");
    assert!(
        e.ape_translation.rmse <= 2.0 * clean,
        "ATE {} m, the built-in route {clean} m",
        e.ape_translation.rmse
    );
    assert!(worst < 1.0, "a frame placed {worst} m from the truth");
}

/// Frames 90–99 of the built-in route: the first pass through its first street, before any loop.
const BLACK: std::ops::Range<usize> = 90..100;

/// The built-in route's first `frames` frames with [`BLACK`] black, run in `mode`; with the
/// ATE of the same frames without the black ones (SE(3)-aligned, Sim(3) for monocular).
fn blackout(mode: Mode, frames: usize) -> (std::sync::Arc<Sequence>, RunReport, f64) {
    let source = synthetic(builtin_trajectory(800), Layout::KittiStereo);
    let dir = copy_sequence(&source);
    let image = dataset_io::GrayImage::new(1241, 376);
    for i in BLACK {
        for sub in ["image_0", "image_1"] {
            replace_image(dir.path(), sub, i, &image);
        }
    }
    let (sequence, report) = run(dir.path(), DatasetFormat::Kitti, mode, true, Some(frames));
    let (clean_sequence, clean_report) = run(&source, DatasetFormat::Kitti, mode, true, Some(frames));
    let clean = score_aligned(&clean_sequence, &clean_report, align_for(mode)).ape_translation.rmse;
    (sequence, report, clean)
}

/// SE(3) for a metric run, Sim(3) for a monocular one.
fn align_for(mode: Mode) -> AlignMode {
    if mode == Mode::Monocular { AlignMode::Sim3 } else { AlignMode::Se3 }
}

/// The checks both blackout tests make: two maps, the new one from frame `by` at the latest with
/// every frame after it posed, merged into the first; one seam crossing; one world. Returns the
/// run's evaluation.
fn check_blackout(
    sequence: &Sequence,
    report: &RunReport,
    mode: Mode,
    clean: f64,
    by: usize,
) -> slam::metrics::Evaluation {
    let maps = report.map.read().maps().to_vec();
    let seams: Vec<usize> = report.seams().map(|s| s.frame_index).collect();
    let loops: Vec<(usize, usize)> = report.loops().map(|l| l.frames).collect();
    let started =
        report.frames[BLACK.end..].iter().position(|f| f.camera_from_world.is_some()).map(|s| s + BLACK.end);
    let e = score_aligned(sequence, report, align_for(mode));
    eprintln!(
        "{mode:?}, black frames {BLACK:?}: {} maps ({maps:?}), posed again from frame {started:?}, merged at frame {:?}, loops (frames) {loops:?}, seams crossed at frames {seams:?}, {} of {} frames with a pose, ATE {:.3} m ({:.4} % of the path; without the black frames {clean:.3} m), worst {:.3} m",
        maps.len(),
        report.merged_at_frame(1),
        report.tracked(),
        report.frames.len(),
        e.ape_translation.rmse,
        100.0 * e.ape_translation.rmse / e.path_length_m,
        e.ape_translation.max
    );
    assert_eq!(maps.len(), 2, "one new map");
    let started = started.expect("posed again");
    assert!(started <= by, "the new map starts at frame {started}");
    assert!(
        report.frames[started..].iter().all(|f| f.camera_from_world.is_some()),
        "every later frame posed"
    );
    assert_eq!(maps[1].merged_into.map(|m| m.0), Some(0), "the loop merges the new map into the first");
    assert_eq!(seams.len(), 1, "the second lap crosses the seam once");
    assert!(report.frames.iter().all(|f| f.camera_from_world.is_none() || f.map == Some(0)), "one world");
    check_trajectory_files(report, report.frames.len());
    e
}

/// Ten black frames on the first pass through the built-in route's first street (90–99, before
/// any loop): nothing maps the street beyond them, so no relocalization can place the frames
/// after. A new map starts within three frames of the images returning, every frame after is
/// tracked, and when the route comes back to its start the loop merges the new map into the
/// first. The merged map is tied to the first only where the loop fused them until the second
/// lap comes back to the gap: the loop that finds the new map's first keyframes there crosses
/// the seam, bends the new map onto the first (it is the side that drifted) and starts the
/// global BA that closes it. One world for the whole run, whose ATE is within twice that of the
/// same run without the black frames, and no frame more than 0.5 m from the truth (one SE(3)
/// alignment of the run).
#[test]
fn a_blackout_on_a_first_pass_starts_a_new_map_that_the_loop_merges() {
    const FRAMES: usize = 700;
    let (sequence, report, clean) = blackout(Mode::Stereo, FRAMES);
    let e = check_blackout(&sequence, &report, Mode::Stereo, clean, BLACK.end + 2);
    assert_eq!(report.tracked(), FRAMES - BLACK.len());
    let ate = e.ape_translation.rmse;
    assert!(ate <= 2.0 * clean, "ATE {ate} m, without the black frames {clean} m");
    assert!(e.ape_translation.max < 0.5, "a frame placed {} m from the truth", e.ape_translation.max);
}

/// The same blackout, monocular: lost for three frames, the tracker offers the next frames to a
/// new two-view start, which begins a new map at the first pair that reconstructs (the black
/// frames do not), at the scale the speed before the loss gives its baseline. The loop back at
/// the start merges it into the first by a similarity (the two maps' scales differ by more than
/// 5 %), and on the second lap the loop that finds the new map's first keyframes crosses the
/// seam. One world whose ATE (Sim(3)) is within 4× that of the run without the black frames,
/// and no frame more than 1 m from the truth.
#[test]
fn a_monocular_blackout_on_a_first_pass_starts_a_new_map_that_merges_by_a_similarity() {
    const FRAMES: usize = 700;
    let (sequence, report, clean) = blackout(Mode::Monocular, FRAMES);
    let e = check_blackout(&sequence, &report, Mode::Monocular, clean, BLACK.end + 5);
    let merge =
        report.keyframe_reports().find(|k| k.merged_maps.is_some()).and_then(|k| k.loop_closure.as_ref());
    let scale = merge.expect("the merge's loop").current_from_matched.scale;
    eprintln!("the merge's similarity has scale {scale:.3}");
    assert!((scale - 1.0).abs() > 0.05, "the merge's scale {scale}");
    let ate = e.ape_translation.rmse;
    assert!(ate <= 4.0 * clean, "ATE {ate} m, without the black frames {clean} m");
    assert!(e.ape_translation.max < 1.0, "a frame placed {} m from the truth", e.ape_translation.max);
}

/// Five bad frames on the first pass of a street (60–62 white, 63–64 noise), so the frames after
/// them can only be placed against the keyframes just behind: lost on exactly those five, one
/// relocalization at the first good frame, every later frame tracked.
#[test]
fn a_burst_of_bad_frames_on_a_first_pass_is_lost_then_relocalized() {
    let dir = damaged_copy();
    let (w, h) = (1241, 376);
    let white = dataset_io::GrayImage::from_pixel(w, h, [255].into());
    for i in 60..65 {
        let image = if i < 63 { white.clone() } else { noise(0x2545_f491_4f6c_dd1d ^ i as u64) };
        for sub in ["image_0", "image_1"] {
            replace_image(dir.path(), sub, i, &image);
        }
    }
    let (sequence, report) = run(dir.path(), DatasetFormat::Kitti, Mode::Stereo, true, None);
    let lost: Vec<usize> = report.frames.iter().filter(|f| f.is_lost()).map(|f| f.index).collect();
    let e = score(&sequence, &report);
    let ate_percent = 100.0 * e.ape_translation.rmse / e.path_length_m;
    eprintln!(
        "bad frames 60–64 on a first pass: lost on {lost:?}, {} relocalizations, ATE {:.3} m ({ate_percent:.3} %)",
        report.relocalizations, e.ape_translation.rmse
    );
    assert_eq!(lost, (60..65).collect::<Vec<_>>());
    assert_eq!(report.relocalizations, 1);
    assert!(ate_percent < 0.5, "ATE {ate_percent} % of the path");
    check_trajectory_files(&report, FRAMES);
}

/// Every kind of damage at once, spread over the first pass of a street (nothing maps the road
/// ahead of it): left PNGs cut in half (frames 15 and 75: skipped with a warning), right images
/// missing (25–27: tracked from the left one), both cameras black (40–42) and white (90–91),
/// and duplicated timestamps (frames 60 and 100 with their predecessors'). At least 98 % of the
/// frames with a usable left image get a pose, and no pose is more than 1 m or 3° from the truth
/// (stereo is metric and the world is the first camera's: no alignment; a frame in a map never
/// merged with the first is judged in that map's world, after one SE(3) alignment of it).
#[test]
fn damage_of_every_kind_on_a_first_pass_leaves_no_usable_frame_unposed_nor_misplaced() {
    let dir = damaged_copy();
    for i in [15, 75] {
        let path = dir.path().join(format!("image_0/{i:06}.png"));
        let bytes = std::fs::read(&path).expect("png");
        std::fs::remove_file(&path).expect("unlink");
        std::fs::write(&path, &bytes[..bytes.len() / 2]).expect("truncate");
    }
    for i in 25..28 {
        std::fs::remove_file(dir.path().join(format!("image_1/{i:06}.png"))).expect("remove");
    }
    let (black, white) =
        (dataset_io::GrayImage::new(1241, 376), dataset_io::GrayImage::from_pixel(1241, 376, [255].into()));
    for (frames, image) in [(40..43, &black), (90..92, &white)] {
        for i in frames {
            for sub in ["image_0", "image_1"] {
                replace_image(dir.path(), sub, i, image);
            }
        }
    }
    let times_path = dir.path().join("times.txt");
    let mut times: Vec<String> =
        std::fs::read_to_string(&times_path).expect("times").lines().map(str::to_string).collect();
    times[60] = times[59].clone();
    times[100] = times[99].clone();
    std::fs::write(&times_path, times.join("\n") + "\n").expect("write times");

    let (sequence, report) = run(dir.path(), DatasetFormat::Kitti, Mode::Stereo, true, None);
    let unusable = [15, 75, 40, 41, 42, 90, 91];
    let usable: Vec<usize> = (0..FRAMES).filter(|i| !unusable.contains(i)).collect();
    let posed = usable.iter().filter(|&&i| report.frames[i].camera_from_world.is_some()).count();
    let truth = sequence.ground_truth().expect("ground truth").poses().to_vec();
    // Each map's world against the truth's: the first map's is the truth's, another's is aligned.
    let alignment = |map: usize| -> geometry::Se3 {
        if map == 0 {
            return geometry::Se3::identity();
        }
        let e = score_trajectory(&sequence, &report.map_trajectory(map), AlignMode::Se3);
        e.alignment.to_se3()
    };
    let mut worst = (0.0f64, 0.0f64);
    for f in &report.frames {
        let (Some(pose), Some(map)) = (f.camera_from_world, f.map) else { continue };
        let world_from_camera = alignment(map) * pose.inverse();
        let error = truth[f.index].inverse() * world_from_camera;
        worst.0 = worst.0.max(error.translation.vector.norm());
        worst.1 = worst.1.max(error.rotation.angle().to_degrees());
    }
    let lost: Vec<usize> =
        report.frames.iter().filter(|f| f.camera_from_world.is_none()).map(|f| f.index).collect();
    eprintln!(
        "every kind of damage on a first pass: {posed} of {} usable frames posed (no pose: {lost:?}), {} maps, worst pose error {:.3} m / {:.2}°",
        usable.len(),
        report.map.read().maps().len(),
        worst.0,
        worst.1
    );
    assert!(posed as f64 >= 0.98 * usable.len() as f64, "{posed} of {} usable frames posed", usable.len());
    assert!(worst.0 < 1.0 && worst.1 < 3.0, "a pose {:.3} m / {:.2}° off", worst.0, worst.1);
    check_trajectory_files(&report, FRAMES);
}

/// Dropped frames: the camera delivered nothing for frames 50–55 (both images missing, their
/// timestamps still in `times.txt`, the car 6–7 m further on when images return). Each missing
/// frame is reported dropped with a warning naming its file, never lost; the motion model
/// bridges the gap by the frame count, and every delivered frame is tracked.
#[test]
fn dropped_frames_are_reported_and_bridged() {
    let dir = damaged_copy();
    let gap = 50..56;
    for i in gap.clone() {
        for sub in ["image_0", "image_1"] {
            std::fs::remove_file(dir.path().join(format!("{sub}/{i:06}.png"))).expect("remove");
        }
    }
    let (sequence, report) = run(dir.path(), DatasetFormat::Kitti, Mode::Stereo, true, None);
    let dropped: Vec<usize> = report.frames.iter().filter(|f| f.dropped).map(|f| f.index).collect();
    assert_eq!(dropped, gap.clone().collect::<Vec<_>>());
    for i in gap.clone() {
        let w = &report.frames[i].warnings;
        assert!(w.len() == 1 && w[0].contains(&format!("{i:06}.png")), "frame {i}: {w:?}");
    }
    assert!(report.frames.iter().all(|f| !f.is_lost()), "no frame lost");
    assert_eq!(report.tracked(), FRAMES - gap.len(), "every delivered frame tracked");
    let e = score(&sequence, &report);
    let ate_percent = 100.0 * e.ape_translation.rmse / e.path_length_m;
    eprintln!("frames 50–55 dropped: ATE {:.3} m ({ate_percent:.3} %)", e.ape_translation.rmse);
    assert!(ate_percent < 0.5, "ATE {ate_percent} % of the path");
    check_trajectory_files(&report, FRAMES);
}

/// The hard tier's KITTI 06 replay starts beside traffic that keeps pace with the camera (a
/// vehicle in the right lane holds a third of the image's right part for 110 frames): on frame
/// 1, with no motion to predict from, more of the matches say "standing still" than "moving
/// on", and tracking that took them for the world moved 5 m over the first 95 frames (113 m
/// driven). Tracking and local mapping in lock-step, as the system runs them, over the first 60
/// frames (rendered in memory from the whole replay's world): every position within 0.5 m.
#[test]
fn traffic_keeping_pace_at_the_start_is_not_taken_for_the_world() {
    use slam::mapping::{LocalMapper, MappingConfig};
    use slam::orb_features::{ImageView, OrbParams};
    use slam::synth::{Scene, SynthConfig, Tier};
    use slam::tracking::frame::{CameraSetup, StereoExtractor};
    use slam::tracking::tracker::{Tracker, TrackingState};
    let Some(poses) = test_data::shared_data("kitti/poses/06.txt") else { return };
    let truth = dataset_io::read_trajectory(&poses, TrajectoryFormat::Kitti).expect("KITTI 06 poses");
    let mut synth = SynthConfig::kitti_like(0, 1).with_tier(Tier::Hard);
    synth.trajectory = truth.poses().to_vec();
    let setup = CameraSetup { rig: synth.rig(), close_depth_m: 40.0 * synth.baseline_m, size: synth.size() };
    let scene = Scene::new(synth);
    let mut extractor = StereoExtractor::new(OrbParams { n_features: 2000, ..OrbParams::default() }).unwrap();
    let mut tracker = Tracker::new(TrackerConfig::default()).with_vocabulary(support::vocabulary());
    let camera = slam::system::mapper_camera(&setup, extractor.scales().to_vec(), false);
    let mut mapper = LocalMapper::new(camera, MappingConfig::default());
    let frames = 60;
    let (w, h) = setup.size;
    let origin = truth.poses()[0].inverse();
    let mut worst: f64 = 0.0;
    for index in 0..frames {
        let rendered = scene.render_frame(index, true);
        let right = rendered.right.as_ref().expect("stereo rendering");
        let left = ImageView::packed(rendered.left.as_raw(), w, h).unwrap();
        let right = ImageView::packed(right.as_raw(), w, h).unwrap();
        let frame = extractor.frame(index, index as f64 * 0.1, left, right, setup).unwrap();
        let result = tracker.track(frame);
        assert_eq!(result.state, TrackingState::Ok, "frame {index} lost");
        if result.new_keyframe
            && let Some(keyframe) = tracker.reference_keyframe()
        {
            mapper.process(&mut tracker.map_mut(), keyframe);
        }
        // The first camera is the world's origin: positions compare without alignment.
        let estimated = result.camera_from_world.unwrap().inverse().translation.vector;
        let true_position = (origin * truth.poses()[index]).translation.vector;
        worst = worst.max((estimated - true_position).norm());
    }
    let driven = (origin * truth.poses()[frames - 1]).translation.vector.norm();
    eprintln!(
        "{frames} frames, {driven:.1} m driven, worst position error {worst:.3} m, {} rival motions",
        tracker.rival_motions()
    );
    assert!(tracker.rival_motions() >= 1, "a second motion was weighed against the first");
    assert!(worst < 0.5, "worst position error {worst:.3} m over {driven:.1} m driven");
}
