//! Matching on a real stereo pair: rectified KITTI frames put true matches on the same row with
//! the right image's point to the left, so the share of such matches measures the matcher.

use orb_features::matching::{TH_LOW, filter_by_rotation, match_brute_force};
use orb_features::{Features, ImageView, OrbExtractor, OrbParams};

fn features(path: &std::path::Path) -> Features {
    let image = dataset_io::load_gray(path, None).unwrap();
    let view = ImageView::packed(image.as_raw(), image.width() as usize, image.height() as usize).unwrap();
    let mut out = Features::default();
    OrbExtractor::new(OrbParams::default()).unwrap().extract(view, &mut out).unwrap();
    out
}

#[test]
fn stereo_matches_lie_on_epipolar_rows() {
    let Some(kitti) = test_data::shared_data("kitti/00") else { return };
    let left = features(&kitti.join("image_0/000000.png"));
    let right = features(&kitti.join("image_1/000000.png"));
    let raw = match_brute_force(&left.descriptors, &right.descriptors, TH_LOW, Some(0.8));
    let matches = filter_by_rotation(&raw, &left.keypoints, &right.keypoints);
    let on_row = matches
        .iter()
        .filter(|m| {
            let (l, r) = (&left.keypoints[m.query], &right.keypoints[m.train]);
            (l.y - r.y).abs() <= 2.0 * 1.2f32.powi(i32::from(l.octave))
                && l.x - r.x >= -1.0
                && l.x - r.x < 200.0
        })
        .count();
    let share = on_row as f64 / matches.len() as f64;
    assert!(matches.len() >= 400, "{} matches", matches.len());
    assert!(share >= 0.95, "only {:.1}% of {} matches are epipolar", 100.0 * share, matches.len());
    assert!(matches.len() <= raw.len());
}
