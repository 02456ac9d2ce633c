//! Realism where it matters to SLAM: ORB-SLAM2's extractor finds its 2000 features on synthetic
//! frames, spread over all 8 pyramid levels and every part of the image, as on real KITTI frames.
#![allow(clippy::print_stderr)] // the test prints the distributions it checks

use orb_features::{Features, ImageView, OrbExtractor, OrbParams};
use synth::{Scene, SynthConfig};

#[test]
fn orb_features_cover_every_level_and_region() {
    let scene = Scene::new(SynthConfig::kitti_like(800, 1));
    let params = OrbParams::default();
    let wanted = params.features_per_level();
    let mut extractor = OrbExtractor::new(params).unwrap();
    let mut features = Features::default();
    for index in [0, 150, 330, 520, 700] {
        let frame = scene.render_frame(index, false);
        let (w, h) = frame.left.dimensions();
        let view = ImageView::packed(frame.left.as_raw(), w as usize, h as usize).unwrap();
        extractor.extract(view, &mut features).unwrap();
        let mut per_level = [0usize; 8];
        let mut per_region = [0usize; 8];
        for kp in &features.keypoints {
            per_level[kp.octave as usize] += 1;
            let column = ((kp.x / w as f32) * 4.0).min(3.0) as usize;
            let row = usize::from(kp.y >= h as f32 / 2.0);
            per_region[row * 4 + column] += 1;
        }
        eprintln!(
            "frame {index}: {} features, per level {per_level:?}, per region {per_region:?}",
            features.keypoints.len()
        );
        assert!(features.keypoints.len() >= 1900, "frame {index}: {} features", features.keypoints.len());
        for (level, (&got, &want)) in per_level.iter().zip(&wanted).enumerate() {
            assert!(got * 10 >= want * 9, "frame {index}: level {level} has {got} of {want}");
        }
        for (region, &n) in per_region.iter().enumerate() {
            assert!(n * 100 >= features.keypoints.len() * 3, "frame {index}: region {region} has only {n}");
        }
    }
}
