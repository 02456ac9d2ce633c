//! Monocular two-view initialization on real KITTI 00 frames (left images only), against the
//! ground truth: ORB-SLAM2's initialization matches (level 0, window 100, distance ≤ 50, ratio
//! 0.9, rotation consistency; twice the features), then `geometry::two_view::reconstruct`.
#![allow(clippy::print_stderr)] // the test prints the figures it checks

use dataset_io::{DatasetFormat, Sequence};
use geometry::nalgebra::Vector2;
use geometry::two_view::{TwoViewConfig, reconstruct};
use slam::orb_features::matching::{FeatureGrid, filter_by_rotation, match_in_window};
use slam::orb_features::{Features, ImageView, OrbExtractor, OrbParams};
use slam::system::{Mode, SequenceSetup};

/// The bounds: rotation within 0.5° of the ground truth, translation direction within
/// 3°, from frame 0 and the first later frame (of 1–5) that initializes, as ORB-SLAM2 tries.
#[test]
fn kitti_00_initializes_within_half_a_degree() {
    let Some(dir) = test_data::shared_data("kitti/00") else { return };
    let sequence = Sequence::open(&dir, DatasetFormat::Kitti).expect("open KITTI 00");
    let setup = SequenceSetup::new(&sequence, None, Mode::Stereo).expect("setup");
    let camera = setup.camera.rig.camera;
    // ORB-SLAM2's monocular initializer extracts twice the features.
    let params = OrbParams { n_features: 2 * setup.orb.n_features, ..setup.orb };
    let mut extractor = OrbExtractor::new(params).expect("extractor");
    let mut features = |i: usize| {
        let image = dataset_io::load_gray(&sequence.frames()[i].left, None).expect("left image");
        let (w, h) = (image.width() as usize, image.height() as usize);
        let mut f = Features::default();
        extractor.extract(ImageView::new(image.as_raw(), w, h, w).expect("view"), &mut f).expect("extract");
        (f, w, h)
    };
    let (first, w, h) = features(0);
    let truth = sequence.ground_truth().expect("poses");
    let mut initialized = false;
    for k in 1..6 {
        let (second, _, _) = features(k);
        let grid = FeatureGrid::new(&second.keypoints, w, h);
        let predicted: Vec<Option<(f32, f32)>> =
            first.keypoints.iter().map(|p| (p.octave == 0).then_some((p.x, p.y))).collect();
        let matches = match_in_window(
            &first.descriptors,
            &predicted,
            &second.keypoints,
            &second.descriptors,
            &grid,
            100.0,
            0..=0,
            50,
            Some(0.9),
        );
        let matches = filter_by_rotation(&matches, &first.keypoints, &second.keypoints);
        if matches.len() < 100 {
            eprintln!("frames 0–{k}: {} matches, fewer than ORB-SLAM2's 100", matches.len());
            continue;
        }
        let pairs: Vec<(Vector2<f64>, Vector2<f64>)> = matches
            .iter()
            .map(|m| {
                let (a, b) = (&first.keypoints[m.query], &second.keypoints[m.train]);
                (Vector2::new(f64::from(a.x), f64::from(a.y)), Vector2::new(f64::from(b.x), f64::from(b.y)))
            })
            .collect();
        let view = match reconstruct(&camera, &pairs, &TwoViewConfig::default()) {
            Ok(view) => view,
            Err(why) => {
                eprintln!("frames 0–{k}: {} matches, not initialized: {why}", pairs.len());
                continue;
            }
        };
        let expected = truth.poses()[k].inverse() * truth.poses()[0];
        let rotation_deg =
            (view.second_from_first.rotation.inverse() * expected.rotation).angle().to_degrees();
        let direction_deg =
            view.second_from_first.translation.vector.angle(&expected.translation.vector).to_degrees();
        eprintln!(
            "frames 0–{k}: {} matches, {:?} (R_H {:.2}), parallax {:.2}°, {} points; rotation off by {rotation_deg:.3}°, translation direction by {direction_deg:.2}°",
            pairs.len(),
            view.model,
            view.homography_ratio,
            view.parallax_deg,
            view.points.iter().flatten().count()
        );
        assert!(rotation_deg < 0.5, "rotation off by {rotation_deg}°");
        assert!(direction_deg < 3.0, "translation direction off by {direction_deg}°");
        initialized = true;
        break;
    }
    assert!(initialized, "no pair of frames 0–5 initialized");
}
