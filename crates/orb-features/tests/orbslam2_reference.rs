//! Faithfulness to ORB-SLAM2: on the KITTI 00 frames of `../shared/data`, our keypoints and
#![allow(clippy::print_stderr)] // the test prints its agreement figures
//! descriptors against what ORB-SLAM2's own `ORBextractor` returned (same parameters).

use std::collections::HashMap;
use std::path::Path;

use orb_features::{Features, ImageView, OrbExtractor, OrbParams};

struct Reference {
    x: f32,
    y: f32,
    octave: u8,
    angle_deg: f32,
    descriptor: [u8; 32],
}

fn read_reference(path: &Path) -> Vec<Reference> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            let hex = f[5];
            let mut descriptor = [0u8; 32];
            for (i, byte) in descriptor.iter_mut().enumerate() {
                *byte = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).unwrap();
            }
            Reference {
                x: f[0].parse().unwrap(),
                y: f[1].parse().unwrap(),
                octave: f[2].parse().unwrap(),
                angle_deg: f[3].parse().unwrap(),
                descriptor,
            }
        })
        .collect()
}

/// Share of our keypoints that coincide with one of ORB-SLAM2's, of those whose descriptor is
/// identical, and of those whose angle agrees within 0.5°.
fn compare(ours: &Features, reference: &[Reference]) -> (f64, f64, f64) {
    let mut index: HashMap<(u8, i64, i64), Vec<usize>> = HashMap::new();
    for (i, r) in reference.iter().enumerate() {
        index
            .entry((r.octave, (r.x * 10.0).round() as i64, (r.y * 10.0).round() as i64))
            .or_default()
            .push(i);
    }
    let (mut coincide, mut same_descriptor, mut same_angle) = (0, 0, 0);
    for (kp, d) in ours.keypoints.iter().zip(&ours.descriptors) {
        let key = (kp.octave, (kp.x * 10.0).round() as i64, (kp.y * 10.0).round() as i64);
        let found = index.get(&key).and_then(|ids| {
            ids.iter()
                .map(|&i| &reference[i])
                .find(|r| (r.x - kp.x).abs() <= 0.01 && (r.y - kp.y).abs() <= 0.01)
        });
        if let Some(r) = found {
            coincide += 1;
            if r.descriptor == *d {
                same_descriptor += 1;
            }
            let diff = (r.angle_deg - kp.angle_deg).abs();
            if diff.min(360.0 - diff) <= 0.5 {
                same_angle += 1;
            }
        }
    }
    let n = ours.keypoints.len() as f64;
    (
        coincide as f64 / n,
        same_descriptor as f64 / coincide.max(1) as f64,
        same_angle as f64 / coincide.max(1) as f64,
    )
}

#[test]
fn matches_orbslam2_on_kitti00() {
    let (Some(kitti), Some(reference_dir)) =
        (test_data::shared_data("kitti/00"), test_data::shared_data("reference/orbslam2-extractor"))
    else {
        return;
    };
    let mut extractor = OrbExtractor::new(OrbParams::default()).unwrap();
    let mut features = Features::default();
    let frames = [
        ("image_0", 0),
        ("image_0", 1),
        ("image_0", 2),
        ("image_0", 3),
        ("image_0", 4),
        ("image_0", 5),
        ("image_1", 0),
    ];
    for (camera, index) in frames {
        let image = dataset_io::load_gray(&kitti.join(format!("{camera}/{index:06}.png")), None).unwrap();
        let view =
            ImageView::packed(image.as_raw(), image.width() as usize, image.height() as usize).unwrap();
        extractor.extract(view, &mut features).unwrap();
        let reference = read_reference(&reference_dir.join(format!("kitti00_{camera}_{index:06}.txt")));
        let (coincide, descriptor, angle) = compare(&features, &reference);
        eprintln!(
            "{camera}/{index:06}: ours {} theirs {}, coincide {:.2}%, same descriptor {:.2}%, angle within 0.5° {:.2}%",
            features.keypoints.len(),
            reference.len(),
            100.0 * coincide,
            100.0 * descriptor,
            100.0 * angle
        );
        assert!(coincide >= 0.98, "{camera}/{index:06}: only {:.2}% of keypoints coincide", 100.0 * coincide);
        assert!(
            descriptor >= 0.98,
            "{camera}/{index:06}: only {:.2}% identical descriptors",
            100.0 * descriptor
        );
        assert!(angle >= 0.98, "{camera}/{index:06}: only {:.2}% of angles within 0.5°", 100.0 * angle);
    }
}
