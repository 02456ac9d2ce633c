//! The hard tier's frames give ORB-SLAM2's extractor what real KITTI frames give it: the same
//! share of keypoints per pyramid level (within 3 points), a median FAST response of the kept
//! keypoints within 0.8–1.25 times the real one, and the same share of weak keypoints (response
//! under 20, within 3 points). The clean tier's figures are printed beside them.
#![allow(clippy::print_stderr)] // the test prints the table it checks

use image::GrayImage;
use orb_features::{Features, ImageView, OrbExtractor, OrbParams};
use synth::{Scene, SynthConfig, Tier};

/// ORB statistics of a set of frames.
struct Statistics {
    /// Percent of the keypoints found in each level.
    per_level: Vec<f64>,
    median_response: f64,
    /// Percent of the keypoints with a FAST response under 20.
    weak_percent: f64,
    keypoints: usize,
}

fn statistics(images: &[GrayImage]) -> Statistics {
    let params = OrbParams::default();
    let mut extractor = OrbExtractor::new(params).unwrap();
    let mut features = Features::default();
    let mut per_level = vec![0usize; params.n_levels];
    let mut responses = Vec::new();
    for image in images {
        let (w, h) = image.dimensions();
        extractor
            .extract(ImageView::packed(image.as_raw(), w as usize, h as usize).unwrap(), &mut features)
            .unwrap();
        for kp in &features.keypoints {
            per_level[kp.octave as usize] += 1;
            responses.push(kp.response);
        }
    }
    let n = responses.len();
    responses.sort_by(f32::total_cmp);
    Statistics {
        per_level: per_level.iter().map(|&c| 100.0 * c as f64 / n as f64).collect(),
        median_response: f64::from(responses[n / 2]),
        weak_percent: 100.0 * responses.iter().filter(|&&r| r < 20.0).count() as f64 / n as f64,
        keypoints: n,
    }
}

fn row(name: &str, s: &Statistics) -> String {
    let levels: Vec<String> = s.per_level.iter().map(|p| format!("{p:.1}")).collect();
    format!(
        "| {name} | {} | {:.0} | {:.1} % | {} |",
        levels.join(" / "),
        s.median_response,
        s.weak_percent,
        s.keypoints
    )
}

/// The built-in route's frames 40, 120, …, 760: every part of it, turns and straights.
fn frames(config: SynthConfig) -> Vec<GrayImage> {
    let scene = Scene::new(config);
    (0..10).map(|i| scene.render_frame(40 + 80 * i, false).left).collect()
}

#[test]
fn the_hard_tier_has_the_orb_statistics_of_real_kitti_frames() {
    let dir = test_data::require("kitti/00/image_0");
    let real: Vec<GrayImage> =
        (0..6).map(|i| image::open(dir.join(format!("{i:06}.png"))).unwrap().to_luma8()).collect();
    let real = statistics(&real);
    let config = SynthConfig::kitti_like(800, 1);
    let hard = statistics(&frames(config.clone().with_tier(Tier::Hard)));
    let clean = statistics(&frames(config.clone()));
    let mut photo = config.with_tier(Tier::Hard);
    photo.world.photo_textures = Some(std::sync::Arc::new(synth::PhotoTextures::load(&dir).unwrap()));
    let photo = statistics(&frames(photo));
    eprintln!("| frames | keypoints per level, % (0 … 7) | median response | response < 20 | keypoints |");
    eprintln!("| --- | --- | --- | --- | --- |");
    eprintln!("{}", row("KITTI 00, frames 0–5", &real));
    eprintln!("{}", row("hard tier, built-in route, 10 frames", &hard));
    eprintln!("{}", row("clean tier, built-in route, 10 frames", &clean));
    eprintln!("{}", row("hard tier with the KITTI frames as textures", &photo));
    for (level, (h, r)) in hard.per_level.iter().zip(&real.per_level).enumerate() {
        assert!((h - r).abs() <= 3.0, "level {level}: {h:.1} % of the keypoints against {r:.1} %");
    }
    let ratio = hard.median_response / real.median_response;
    assert!(
        (0.8..=1.25).contains(&ratio),
        "median response {} against {}",
        hard.median_response,
        real.median_response
    );
    assert!(
        (hard.weak_percent - real.weak_percent).abs() <= 3.0,
        "{:.1} % of keypoints under response 20 against {:.1} %",
        hard.weak_percent,
        real.weak_percent
    );
}
