//! Stereo visual odometry assembled from the crates alone, without the `slam` facade: ORB
//! features and stereo matching (`orb-features` through `tracking::frame`), frame-to-frame search
//! by projection (`tracking::search`) and motion-only bundle adjustment (`bundle-adjust`), on a
//! KITTI-like synthetic street rendered by `synth`. No map, no keyframes, no loop closing: each
//! frame's close stereo points, placed in the world by the previous estimate, are searched for in
//! the next frame around the constant-velocity prediction, as ORB-SLAM2's motion-model step does.
//!
//! ```sh
//! cargo run --release -p tracking --example stereo_odometry -- 120
//! ```
//!
//! Prints the matches and inliers of every tenth frame and the drift against ground truth
//! (metres, world frame = the first camera's).

#![allow(clippy::print_stdout)] // an example prints what it does

use std::error::Error;

use bundle_adjust::pose::{Observation, PoseEstimate, optimize_pose};
use geometry::{Se3, Trajectory};
use metrics::{PoseRelation, Stats, ape};
use orb_features::matching::TH_HIGH;
use orb_features::{ImageView, OrbParams};
use synth::{Scene, SynthConfig};
use tracking::frame::{CameraSetup, Frame, StereoExtractor};
use tracking::search::{ProjectedPoint, SearchParams, search_by_projection};

/// Fewest inlier matches for a pose to count as tracked (ORB-SLAM2's motion-model threshold).
const MIN_INLIERS: usize = 10;

fn main() -> Result<(), Box<dyn Error>> {
    let frames: usize = match std::env::args().nth(1) {
        Some(arg) => arg.parse().map_err(|_| format!("FRAMES must be a whole number, got {arg:?}"))?,
        None => 60,
    };
    let config = SynthConfig::kitti_like(frames, 2);
    let truth = Trajectory::from_poses(config.trajectory.clone());
    // ORB-SLAM2's KITTI `ThDepth` (35 baselines) separates close stereo points from far ones.
    let setup =
        CameraSetup { rig: config.rig(), close_depth_m: 35.0 * config.baseline_m, size: config.size() };
    let scene = Scene::new(config);
    let mut extractor = StereoExtractor::new(OrbParams::default())?;

    // Poses are `camera_from_world`; the first one is taken from the ground truth.
    let mut camera_from_world = vec![truth.poses()[0].inverse()];
    let mut velocity = Se3::identity();
    let mut previous = stereo_frame(&scene, 0, setup, &mut extractor)?;
    for index in 1..frames {
        let frame = stereo_frame(&scene, index, setup, &mut extractor)?;
        let last = camera_from_world[index - 1];
        let points = close_points(&previous, &last);
        // Without a velocity yet, the first frame is searched in a wider window.
        let window = if index == 1 { 30.0 } else { 7.0 };
        let (estimate, matches) = locate(&frame, setup.rig.bf(), velocity * last, &points, window);
        if estimate.inlier_count < MIN_INLIERS {
            return Err(format!(
                "frame {index}: {} inliers of {matches} matches, tracking lost",
                estimate.inlier_count
            )
            .into());
        }
        if index % 10 == 0 {
            let position = estimate.camera_from_world.inverse().translation.vector;
            let error = (position - truth.poses()[index].translation.vector).norm();
            println!(
                "frame {index:4}: {:4} points, {matches:4} matches, {:4} inliers, position error {error:.3} m",
                points.len(),
                estimate.inlier_count
            );
        }
        velocity = estimate.camera_from_world * last.inverse();
        camera_from_world.push(estimate.camera_from_world);
        previous = frame;
    }

    let estimate = Trajectory::from_poses(camera_from_world.iter().map(Se3::inverse).collect());
    let errors = ape(&truth, &estimate, PoseRelation::Translation);
    let stats = Stats::of(&errors).ok_or("no poses to compare")?;
    println!(
        "{frames} frames, {:.1} m of path: position error median {:.3} m, max {:.3} m, last {:.3} m",
        truth.path_length(),
        stats.median,
        stats.max,
        errors.last().copied().unwrap_or(0.0)
    );
    Ok(())
}

/// Renders frame `index` and builds its stereo frame (ORB features of both images, stereo matches).
fn stereo_frame(
    scene: &Scene,
    index: usize,
    setup: CameraSetup,
    extractor: &mut StereoExtractor,
) -> Result<Frame, Box<dyn Error>> {
    let rendered = scene.render_frame(index, true);
    let (w, h) = setup.size;
    let right = rendered.right.as_ref().ok_or("the synthetic scene rendered no right image")?;
    let left = ImageView::packed(rendered.left.as_raw(), w, h)?;
    let right = ImageView::packed(right.as_raw(), w, h)?;
    Ok(extractor.frame(index, index as f64 * 0.1, left, right, setup)?)
}

/// The close stereo keypoints of `frame`, placed in the world by its estimated pose.
fn close_points(frame: &Frame, camera_from_world: &Se3) -> Vec<ProjectedPoint> {
    let world_from_camera = camera_from_world.inverse();
    (0..frame.len())
        .filter(|&i| frame.is_close(i))
        .filter_map(|i| {
            let keypoint = &frame.features.keypoints[i];
            Some(ProjectedPoint {
                position: world_from_camera * frame.unproject(i)?,
                descriptor: frame.features.descriptors[i],
                octave: keypoint.octave,
                angle_deg: keypoint.angle_deg,
            })
        })
        .collect()
}

/// The pose of `frame` from `points`: they are searched around `predicted` in a window of
/// `window` pixels per scale (doubled when fewer than 20 match) and the pose optimized on the
/// matches, then searched again around that estimate in ORB-SLAM2's stereo window of 7 pixels
/// and the pose optimized once more. Returns the estimate and the matches it used.
fn locate(
    frame: &Frame,
    bf: f64,
    predicted: Se3,
    points: &[ProjectedPoint],
    window: f32,
) -> (PoseEstimate, usize) {
    let coarse = search(frame, &predicted, points, [window, 2.0 * window]);
    let coarse = optimize_pose(frame.camera(), bf, predicted, &coarse).camera_from_world;
    let observations = search(frame, &coarse, points, [7.0, 7.0]);
    (optimize_pose(frame.camera(), bf, coarse, &observations), observations.len())
}

/// The observations of `points` matched in `frame` around `camera_from_world`, in a window of
/// `radii[0]` pixels per scale, or `radii[1]` when fewer than 20 match there.
fn search(
    frame: &Frame,
    camera_from_world: &Se3,
    points: &[ProjectedPoint],
    radii: [f32; 2],
) -> Vec<Observation> {
    let mut matches = Vec::new();
    for radius_factor in radii {
        let params = SearchParams { radius_factor, ratio: None, check_rotation: true, max_distance: TH_HIGH };
        let mut taken = vec![false; frame.len()];
        matches = search_by_projection(frame, camera_from_world, points, params, &mut taken);
        if matches.iter().flatten().count() >= 20 {
            break;
        }
    }
    matches.iter().zip(points).filter_map(|(m, p)| m.map(|i| frame.observation(i, p.position))).collect()
}
