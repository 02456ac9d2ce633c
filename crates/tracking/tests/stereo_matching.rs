//! Stereo matching against exact depth (synthetic pairs) and on a real KITTI pair.
#![allow(clippy::print_stderr)] // the tests print the error distributions they check

use orb_features::{Features, ImageView, OrbExtractor, OrbParams};
use synth::{Scene, SensorModel, SynthConfig};
use tracking::stereo::{StereoView, match_stereo};

fn extract(data: &[u8], w: usize, h: usize) -> (OrbExtractor, Features) {
    let mut extractor = OrbExtractor::new(OrbParams::default()).unwrap();
    let mut features = Features::default();
    extractor.extract(ImageView::packed(data, w, h).unwrap(), &mut features).unwrap();
    (extractor, features)
}

#[test]
fn synthetic_depth_is_recovered() {
    let mut config = SynthConfig::kitti_like(400, 3);
    config.sensor = SensorModel::default();
    let bf = (config.intrinsics.fx * config.baseline_m) as f32;
    let baseline = config.baseline_m as f32;
    let scene = Scene::new(config);
    // Disparity errors in pixels of the points whose true depth is known exactly.
    let mut errors = Vec::new();
    let mut level0 = Vec::new();
    let (mut matched, mut total) = (0, 0);
    for index in [20, 140, 260, 380] {
        let frame = scene.render_frame(index, true);
        let right = frame.right.as_ref().unwrap();
        let (w, h) = (frame.left.width() as usize, frame.left.height() as usize);
        let (le, lf) = extract(frame.left.as_raw(), w, h);
        let (re, rf) = extract(right.as_raw(), w, h);
        let matches = match_stereo(
            StereoView { features: &lf, levels: &le.pyramid().views() },
            StereoView { features: &rf, levels: &re.pyramid().views() },
            le.scales(),
            bf,
            baseline,
        );
        total += lf.keypoints.len();
        for (kp, m) in lf.keypoints.iter().zip(&matches) {
            let Some(m) = m else { continue };
            matched += 1;
            // True disparity at the keypoint's exact position: inverse depth is affine in the
            // image on a plane, so bilinear interpolation of it is exact away from depth edges.
            let (x0, y0) = (kp.x.floor() as usize, kp.y.floor() as usize);
            let (tx, ty) = (kp.x - x0 as f32, kp.y - y0 as f32);
            let z = |xx: usize, yy: usize| frame.depth_m[yy * w + xx];
            let corners = [z(x0, y0), z(x0 + 1, y0), z(x0, y0 + 1), z(x0 + 1, y0 + 1)];
            let (lo, hi) = corners.iter().fold((f32::MAX, 0.0f32), |(lo, hi), &v| (lo.min(v), hi.max(v)));
            // Only where the true depth is smooth around the keypoint (not on a depth edge).
            let smooth = lo > 0.0
                && hi < 1.02 * lo
                && [(x0 - 2, y0), (x0 + 3, y0), (x0, y0 - 2), (x0, y0 + 3)]
                    .iter()
                    .all(|&(xx, yy)| (z(xx, yy) - lo).abs() < 0.05 * lo);
            if smooth {
                let inv = |v: f32| 1.0 / v;
                let top = inv(corners[0]) * (1.0 - tx) + inv(corners[1]) * tx;
                let bottom = inv(corners[2]) * (1.0 - tx) + inv(corners[3]) * tx;
                let true_disparity = bf * (top * (1.0 - ty) + bottom * ty);
                let error = (bf / m.depth_m - true_disparity).abs();
                errors.push(error);
                if kp.octave == 0 {
                    level0.push(error);
                }
            }
        }
    }
    errors.sort_by(f32::total_cmp);
    level0.sort_by(f32::total_cmp);
    let median = errors[errors.len() / 2];
    let median0 = level0[level0.len() / 2];
    let p90 = errors[errors.len() * 9 / 10];
    eprintln!(
        "{matched} of {total} keypoints matched; disparity error median {median:.3} px (level 0: {median0:.3}), 90th percentile {p90:.3} px over {} points",
        errors.len()
    );
    assert!(matched * 10 >= total * 4, "only {matched} of {total} matched");
    // The SAD parabola fit is good to about a quarter pixel at the keypoint's level, so the error
    // in level-0 pixels grows with the octave (ORB-SLAM2 behaves the same).
    assert!(median0 <= 0.3, "level-0 median disparity error {median0} px");
    assert!(median <= 0.45, "median disparity error {median} px");
    assert!(p90 <= 1.5, "90th percentile {p90} px");
}

#[test]
fn kitti_pair_gives_plausible_depths() {
    let Some(kitti) = test_data::shared_data("kitti/00") else { return };
    let load = |name: &str| dataset_io::load_gray(&kitti.join(name), None).unwrap();
    let (left, right) = (load("image_0/000000.png"), load("image_1/000000.png"));
    let (w, h) = (left.width() as usize, left.height() as usize);
    let (le, lf) = extract(left.as_raw(), w, h);
    let (re, rf) = extract(right.as_raw(), w, h);
    let matches = match_stereo(
        StereoView { features: &lf, levels: &le.pyramid().views() },
        StereoView { features: &rf, levels: &re.pyramid().views() },
        le.scales(),
        386.1448,
        0.5372,
    );
    let depths: Vec<f32> = matches.iter().flatten().map(|m| m.depth_m).collect();
    eprintln!("{} of {} KITTI keypoints matched", depths.len(), lf.keypoints.len());
    assert!(depths.len() * 10 >= lf.keypoints.len() * 4);
    // Street scene seen from a car: everything beyond the baseline, most within 80 m.
    assert!(depths.iter().all(|&z| z >= 0.53));
    let near = depths.iter().filter(|&&z| z < 80.0).count();
    assert!(near * 10 >= depths.len() * 8);
}
