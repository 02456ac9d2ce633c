//! One tracking step on exact synthetic data: stereo points of a frame, searched by projection in a
//! later frame and fed to the motion-only BA from a perturbed pose, give back the true pose.
#![allow(clippy::print_stderr)] // the test prints the figures it checks

use bundle_adjust::pose::{Observation, optimize_pose};
use geometry::Se3;
use geometry::nalgebra::{Translation3, UnitQuaternion};
use orb_features::OrbParams;
use orb_features::matching::TH_HIGH;
use synth::{Scene, SynthConfig};

mod common;
use tracking::frame::StereoExtractor;
use tracking::search::{SearchParams, search_by_projection};

#[test]
fn stereo_points_track_into_a_later_frame() {
    let config = SynthConfig::kitti_like(60, 2);
    let setup = common::setup_of(&config);
    let poses: Vec<Se3> = config.trajectory.iter().map(|p| p.inverse()).collect();
    let scene = Scene::new(config);
    let (a, b) = (30, 32);
    let mut extractor = StereoExtractor::new(OrbParams::default()).unwrap();
    let first = common::stereo_frame(&scene, a, setup, &mut extractor);
    let second = common::stereo_frame(&scene, b, setup, &mut extractor);
    // Map points from the first frame's close stereo keypoints, in the world frame.
    let points = common::close_points(&first, &poses[a]);
    let mut taken = vec![false; second.len()];
    let params =
        SearchParams { radius_factor: 7.0, ratio: None, check_rotation: true, max_distance: TH_HIGH };
    let matches = search_by_projection(&second, &poses[b], &points, params, &mut taken);
    let matched: Vec<(usize, usize)> =
        matches.iter().enumerate().filter_map(|(p, m)| m.map(|i| (p, i))).collect();
    eprintln!("{} close stereo points, {} found in frame {b}", points.len(), matched.len());
    // Two frames on (2.4 m), close points (< 19 m) have grown by up to a quarter and the nearest
    // have left the view at the borders: about 45 % are found again in the 7-pixel window.
    assert!(
        points.len() > 300 && matched.len() * 5 >= points.len() * 2,
        "at least 40 % of the points are found again two frames later"
    );

    let observations: Vec<Observation> =
        matched.iter().map(|&(p, i)| second.observation(i, points[p].position)).collect();
    let perturbed = Se3::from_parts(
        Translation3::new(0.15, -0.05, 0.3),
        UnitQuaternion::from_euler_angles(0.01, 0.02, -0.01),
    ) * poses[b];
    let estimate = optimize_pose(&setup.rig.camera, setup.rig.bf(), perturbed, &observations);
    let error = estimate.camera_from_world * poses[b].inverse();
    eprintln!(
        "pose error {:.4} m, {:.4}°, {} of {} inliers",
        error.translation.vector.norm(),
        error.rotation.angle().to_degrees(),
        estimate.inlier_count,
        observations.len()
    );
    // From 34 cm and 1.4° off to within 5 cm and 0.2°: the map is one stereo frame, whose
    // disparity noise (0.36 px median) puts 20 m points ±0.4 m off (1.2 cm / 0.04° on the frame
    // pair of the first built-in route, 3.7 cm / 0.12° on the steered-turn one).
    assert!(error.translation.vector.norm() < 0.05);
    assert!(error.rotation.angle().to_degrees() < 0.2);
    // Points triangulated from one stereo frame carry its disparity noise, so some residuals
    // exceed the χ² test until local BA refines them.
    assert!(estimate.inlier_count * 10 >= observations.len() * 7);
}
