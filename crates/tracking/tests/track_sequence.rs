//! The tracker over a synthetic stereo sequence: every frame tracked, drift measured against the
//! exact ground truth. The first 150 frames of the built-in route take two right-angle turns.
#![allow(clippy::print_stderr)] // the test prints the figures it checks

use geometry::Trajectory;
use metrics::{AlignMode, Delta, EvalOptions, evaluate};
use orb_features::OrbParams;
use synth::{Scene, SynthConfig};
use tracking::frame::StereoExtractor;
use tracking::tracker::{Tracker, TrackerConfig, TrackingState};

mod common;

#[test]
fn tracks_a_synthetic_stereo_sequence() {
    let frames = 150;
    let config = SynthConfig::kitti_like(frames, 4);
    let setup = common::setup_of(&config);
    let truth = Trajectory::from_poses(config.trajectory.clone());
    let scene = Scene::new(config);
    let mut tracker = Tracker::new(TrackerConfig::default());
    let mut extractor = StereoExtractor::new(OrbParams::default()).unwrap();
    let mut estimates = Vec::new();
    let mut keyframes = 0;
    for index in 0..frames {
        let result = tracker.track(common::stereo_frame(&scene, index, setup, &mut extractor));
        assert_eq!(result.state, TrackingState::Ok, "frame {index} lost");
        keyframes += usize::from(result.new_keyframe);
        estimates.push(result.camera_from_world.unwrap().inverse());
    }
    let estimate = Trajectory::from_poses(estimates);
    let options = EvalOptions { align: AlignMode::Se3, delta: Delta::Frames(10), ..EvalOptions::default() };
    let e = evaluate(&truth, &estimate, &options).unwrap();
    let ate_percent = 100.0 * e.ape_translation.rmse / e.path_length_m;
    eprintln!(
        "{frames} frames, {keyframes} keyframes, {} map points; path {:.1} m, ATE {:.3} m ({ate_percent:.3} %), RPE/10 frames {:.3} m",
        tracker.map().point_count(),
        e.path_length_m,
        e.ape_translation.rmse,
        e.rpe_translation.unwrap().rmse
    );
    assert!(keyframes >= 3);
    // Tracking alone (no local mapping) drifts: 0.118 % on the synthetic world before parked cars
    // varied in size (generator v4), 0.282 % since; the pin sits above the latter.
    assert!(ate_percent < 0.35, "ATE {ate_percent} % of the path");
}

/// Beside a mapping thread (ORB-SLAM2's layout): an idle mapping changes no keyframe decision;
/// one that is busy with three keyframes waiting gets none (stereo) and has its local BA
/// interrupted whenever tracking wanted one.
#[test]
fn a_busy_mapping_thread_holds_keyframes_back() {
    use tracking::mapping_status::MappingStatus;
    let frames = 60;
    let config = SynthConfig::kitti_like(frames, 4);
    let setup = common::setup_of(&config);
    let scene = Scene::new(config);
    // Keyframe frames, whether every frame was tracked, and the maps started after the first.
    let run = |status: Option<MappingStatus>| -> (Vec<usize>, bool, usize) {
        let mut tracker = Tracker::new(TrackerConfig::default());
        if let Some(status) = status {
            tracker = tracker.with_mapping_status(status);
        }
        let mut extractor = StereoExtractor::new(OrbParams::default()).unwrap();
        let (mut keyframes, mut tracked) = (Vec::new(), true);
        for index in 0..frames {
            let result = tracker.track(common::stereo_frame(&scene, index, setup, &mut extractor));
            tracked &= result.state == TrackingState::Ok;
            if result.new_keyframe {
                keyframes.push(index);
            }
        }
        (keyframes, tracked, tracker.maps_started())
    };
    let (lock_step, tracked, _) = run(None);
    assert!(tracked && lock_step.len() >= 3, "keyframes at {lock_step:?}");
    let idle = MappingStatus::new();
    assert_eq!(run(Some(idle.clone())), (lock_step.clone(), true, 0), "an idle mapping thread");
    assert!(!idle.interrupt_flag().load(std::sync::atomic::Ordering::SeqCst));

    let busy = MappingStatus::new();
    for _ in 0..3 {
        busy.queued();
    }
    // Without keyframes the map stops growing and tracking is lost once the camera leaves it, as
    // ORB-SLAM2's would be with a mapping thread that never catches up; lost for three frames, it
    // starts a new map, whose first keyframe no busy mapping holds back.
    let (held, _, started) = run(Some(busy.clone()));
    eprintln!(
        "keyframes in lock-step at {lock_step:?}; beside a busy mapping at {held:?} ({started} new maps)"
    );
    assert_eq!(held[0], 0, "the first frame starts the map");
    assert!(started >= 1, "lost for good without a new map");
    assert_eq!(held.len(), 1 + started, "no keyframe but the first of each map");
    assert!(busy.interrupt_flag().load(std::sync::atomic::Ordering::SeqCst), "local BA interrupted");
}

/// A frame that comes while another thread (local mapping, loop correction) holds the shared map
/// waits for it, and says how long: at least the time the map was held after the frame came;
/// with the map free, no wait.
#[test]
fn a_frame_reports_its_wait_for_the_map() {
    let config = SynthConfig::kitti_like(2, 4);
    let setup = common::setup_of(&config);
    let scene = Scene::new(config);
    let mut tracker = Tracker::new(TrackerConfig::default());
    let mut extractor = StereoExtractor::new(OrbParams::default()).unwrap();
    let first = tracker.track(common::stereo_frame(&scene, 0, setup, &mut extractor));
    assert_eq!(first.state, TrackingState::Ok);
    assert!(first.map_wait < std::time::Duration::from_millis(20), "a free map: {:?}", first.map_wait);
    let frame = common::stereo_frame(&scene, 1, setup, &mut extractor);
    let shared = tracker.shared_map();
    let (held, release) = std::sync::mpsc::channel();
    let holder = std::thread::spawn(move || {
        let _guard = shared.write();
        held.send(()).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(80));
    });
    release.recv().unwrap();
    let asked = std::time::Instant::now();
    let second = tracker.track(frame);
    let elapsed = asked.elapsed();
    holder.join().unwrap();
    assert_eq!(second.state, TrackingState::Ok);
    eprintln!("waited {:?} of {elapsed:?}", second.map_wait);
    assert!(second.map_wait >= std::time::Duration::from_millis(60), "waited {:?}", second.map_wait);
    assert!(second.map_wait <= elapsed);
}
