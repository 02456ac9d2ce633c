//! Monocular two-view initialization on real KITTI 00 frames (left images only), against the
//! ground truth: the tracker's `Initializer` (ORB-SLAM2's initialization matches — level 0,
//! window 100, distance ≤ 50, ratio 0.9, rotation consistency — on frames extracted with twice
//! the features, then `geometry::two_view::reconstruct`).
#![allow(clippy::print_stderr)] // the test prints the figures it checks

use dataset_io::{DatasetFormat, Sequence};
use geometry::two_view::TwoViewConfig;
use slam::orb_features::{Features, ImageView, OrbExtractor, OrbParams};
use slam::system::{Mode, SequenceSetup};
use slam::tracking::frame::Frame;
use slam::tracking::monocular::Initializer;

/// The bounds: rotation within 0.5° of the ground truth, translation direction within
/// 3°, from frame 0 and the first later frame (of 1–5) that initializes, as ORB-SLAM2 tries.
#[test]
fn kitti_00_initializes_within_half_a_degree() {
    let Some(dir) = test_data::shared_data("kitti/00") else { return };
    let sequence = Sequence::open(&dir, DatasetFormat::Kitti).expect("open KITTI 00");
    let setup = SequenceSetup::new(&sequence, None, Mode::Stereo).expect("setup");
    // ORB-SLAM2's monocular initializer extracts twice the features.
    let params = OrbParams { n_features: 2 * setup.orb.n_features, ..setup.orb };
    let mut extractor = OrbExtractor::new(params).expect("extractor");
    let mut features = |i: usize| {
        let image = dataset_io::load_gray(&sequence.frames()[i].left, None).expect("left image");
        let (w, h) = (image.width() as usize, image.height() as usize);
        let mut f = Features::default();
        extractor.extract(ImageView::new(image.as_raw(), w, h, w).expect("view"), &mut f).expect("extract");
        f
    };
    let mut frame = |i: usize| {
        let f = features(i);
        let timestamp_s = sequence.frames()[i].timestamp_s;
        Frame::monocular(i, timestamp_s, f, &params.scales(), setup.camera)
    };
    let truth = sequence.ground_truth().expect("poses");
    // The tracker's own initializer, offered frame 0 and then each later frame in turn.
    let mut initializer = Initializer::new(TwoViewConfig::default());
    let mut initialized = false;
    for k in 0..6 {
        let Some(start) = initializer.push(&frame(k)) else {
            eprintln!("frame {k}: no start yet (first frame kept: {:?})", initializer.initial_index());
            continue;
        };
        let first = start.initial.index;
        let expected = truth.poses()[k].inverse() * truth.poses()[first];
        let rotation_deg =
            (start.second_from_first.rotation.inverse() * expected.rotation).angle().to_degrees();
        let direction_deg =
            start.second_from_first.translation.vector.angle(&expected.translation.vector).to_degrees();
        eprintln!(
            "frames {first}–{k}: {} points; rotation off by {rotation_deg:.3}°, translation direction by {direction_deg:.2}°",
            start.points.len()
        );
        assert!(rotation_deg < 0.5, "rotation off by {rotation_deg}°");
        assert!(direction_deg < 3.0, "translation direction off by {direction_deg}°");
        initialized = true;
        break;
    }
    assert!(initialized, "no pair of frames 0–5 initialized");
}
