//! The tracker over a synthetic stereo sequence: every frame tracked, drift measured against the
//! exact ground truth. The first 36 frames of the built-in route are a straight street; the turn
//! that follows still breaks this tracker (no local mapping yet: see the tracker's module doc).
#![allow(clippy::print_stderr)] // the test prints the figures it checks

use geometry::{Pinhole, StereoRig, Trajectory};
use metrics::{AlignMode, Delta, EvalOptions, evaluate};
use orb_features::{Features, ImageView, OrbExtractor, OrbParams};
use synth::{Scene, SynthConfig};
use tracking::frame::{CameraSetup, Frame};
use tracking::tracker::{Tracker, TrackerConfig, TrackingState};

#[test]
fn tracks_a_synthetic_stereo_sequence() {
    let frames = 36;
    let config = SynthConfig::kitti_like(frames, 4);
    let k = config.intrinsics;
    let setup = CameraSetup {
        rig: StereoRig {
            camera: Pinhole { fx: k.fx, fy: k.fy, cx: k.cx, cy: k.cy },
            baseline_m: config.baseline_m,
        },
        close_depth_m: 35.0 * config.baseline_m,
        size: (k.width as usize, k.height as usize),
    };
    let truth = Trajectory::from_poses(config.trajectory.clone());
    let scene = Scene::new(config);
    let mut tracker = Tracker::new(TrackerConfig::default());
    let (mut left, mut right) =
        (OrbExtractor::new(OrbParams::default()).unwrap(), OrbExtractor::new(OrbParams::default()).unwrap());
    let mut estimates = Vec::new();
    let mut keyframes = 0;
    for index in 0..frames {
        let rendered = scene.render_frame(index, true);
        let (w, h) = setup.size;
        let (mut lf, mut rf) = (Features::default(), Features::default());
        left.extract(ImageView::packed(rendered.left.as_raw(), w, h).unwrap(), &mut lf).unwrap();
        right
            .extract(ImageView::packed(rendered.right.as_ref().unwrap().as_raw(), w, h).unwrap(), &mut rf)
            .unwrap();
        let result = tracker.track(Frame::stereo(index, index as f64 * 0.1, &left, lf, &right, &rf, setup));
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
    assert!(ate_percent < 0.3, "ATE {ate_percent} % of the path");
}
