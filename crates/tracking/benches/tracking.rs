//! Tracking's per-frame steps on KITTI-like synthetic stereo pairs (frames 30 and 32 of the
//! tracking tests' 60-frame street, 1241 × 376, ORB-SLAM2's 2000 features): stereo matching of
//! one pair, and the motion-model step of the later frame — the earlier frame's close stereo
//! points searched by projection in a 7-pixel window, then the motion-only BA on the matches
//! from a perturbed pose.
#![allow(missing_docs)] // criterion_group! generates undocumented items

use bundle_adjust::pose::{Observation, optimize_pose};
use criterion::{Criterion, criterion_group, criterion_main};
use geometry::Se3;
use geometry::nalgebra::{Translation3, UnitQuaternion};
use orb_features::matching::TH_HIGH;
use orb_features::{Features, ImageView, OrbExtractor, OrbParams};
use synth::{Scene, SynthConfig};
use tracking::frame::StereoExtractor;
use tracking::search::{SearchParams, search_by_projection};
use tracking::stereo::{StereoView, match_stereo};

#[path = "../tests/common/mod.rs"]
mod common;

struct Pair {
    left: OrbExtractor,
    right: OrbExtractor,
    left_features: Features,
    right_features: Features,
}

fn image(buffer: &[u8], (w, h): (usize, usize)) -> ImageView<'_> {
    ImageView::packed(buffer, w, h).expect("image size")
}

fn extracted(scene: &Scene, index: usize, size: (usize, usize)) -> Pair {
    let rendered = scene.render_frame(index, true);
    let mut pair = Pair {
        left: OrbExtractor::new(OrbParams::default()).expect("extractor"),
        right: OrbExtractor::new(OrbParams::default()).expect("extractor"),
        left_features: Features::default(),
        right_features: Features::default(),
    };
    pair.left.extract(image(rendered.left.as_raw(), size), &mut pair.left_features).expect("left features");
    let right = rendered.right.as_ref().expect("stereo rendering");
    pair.right.extract(image(right.as_raw(), size), &mut pair.right_features).expect("right features");
    pair
}

fn benches(c: &mut Criterion) {
    let config = SynthConfig::kitti_like(60, 2);
    let setup = common::setup_of(&config);
    let poses: Vec<Se3> = config.trajectory.iter().map(|p| p.inverse()).collect();
    let scene = Scene::new(config);
    let (a, b) = (30, 32);
    let first_pair = extracted(&scene, a, setup.size);

    let left_levels = first_pair.left.pyramid().views();
    let right_levels = first_pair.right.pyramid().views();
    let (left, right) = (
        StereoView { features: &first_pair.left_features, levels: &left_levels },
        StereoView { features: &first_pair.right_features, levels: &right_levels },
    );
    let (bf, baseline) = (setup.rig.bf() as f32, setup.rig.baseline_m as f32);
    let scales = first_pair.left.scales();
    c.bench_function("tracking/match_stereo", |bench| {
        bench.iter(|| match_stereo(left, right, scales, bf, baseline))
    });

    let mut extractor = StereoExtractor::new(OrbParams::default()).expect("extractor");
    let first = common::stereo_frame(&scene, a, setup, &mut extractor);
    let second = common::stereo_frame(&scene, b, setup, &mut extractor);
    let points = common::close_points(&first, &poses[a]);
    let params =
        SearchParams { radius_factor: 7.0, ratio: None, check_rotation: true, max_distance: TH_HIGH };
    let search = || {
        let mut taken = vec![false; second.len()];
        search_by_projection(&second, &poses[b], &points, params, &mut taken)
    };
    c.bench_function(&format!("tracking/search_by_projection_{}_points", points.len()), |bench| {
        bench.iter(search)
    });

    let observations: Vec<Observation> = search()
        .iter()
        .zip(&points)
        .filter_map(|(m, p)| m.map(|i| second.observation(i, p.position)))
        .collect();
    let perturbed = Se3::from_parts(
        Translation3::new(0.15, -0.05, 0.3),
        UnitQuaternion::from_euler_angles(0.01, 0.02, -0.01),
    ) * poses[b];
    let camera = setup.rig.camera;
    c.bench_function(&format!("tracking/optimize_pose_{}_matches", observations.len()), |bench| {
        bench.iter(|| optimize_pose(&camera, setup.rig.bf(), perturbed, &observations))
    });
}

criterion_group!(tracking_benches, benches);
criterion_main!(tracking_benches);
