//! Tracking and local mapping driven by hand, without `slam::system`: a user's own loop over
//! synthetic stereo frames rendered in memory, printing the pose error against the exact ground
//! truth every 20 frames. Swap any stage here — another extractor, a different keyframe policy,
//! local BA off — and the rest still runs.
//!
//! `cargo run --release -p slam --example track_and_map -- [FRAMES]`
#![allow(clippy::print_stdout)] // an example prints what it does

use slam::mapping::{LocalMapper, MapperCamera, MappingConfig};
use slam::orb_features::{ImageView, OrbParams};
use slam::synth::{Scene, SynthConfig, builtin_trajectory};
use slam::tracking::frame::{CameraSetup, StereoExtractor};
use slam::tracking::tracker::{Tracker, TrackerConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let frames: usize = std::env::args().nth(1).map_or(Ok(120), |a| a.parse())?;
    let mut config = SynthConfig::kitti_like(0, 1);
    config.trajectory = builtin_trajectory(frames);
    let setup =
        CameraSetup { rig: config.rig(), close_depth_m: 40.0 * config.baseline_m, size: config.size() };
    let truth = config.trajectory.clone();
    let scene = Scene::new(config);
    let params = OrbParams::default();
    let mut extractor = StereoExtractor::new(params)?;
    let mut tracker = Tracker::new(TrackerConfig::default());
    let scales = extractor.scales().to_vec();
    let mut mapper = LocalMapper::new(
        MapperCamera {
            camera: setup.rig.camera,
            bf: setup.rig.bf(),
            close_depth_m: setup.close_depth_m,
            scales,
            size: setup.size,
            monocular: false,
        },
        MappingConfig::default(),
    );
    let (w, h) = setup.size;
    for (index, world_from_camera) in truth.iter().enumerate() {
        let rendered = scene.render_frame(index, true);
        let right_image = rendered.right.as_ref().ok_or("stereo rendering")?;
        let (left, right) = (
            ImageView::packed(rendered.left.as_raw(), w, h)?,
            ImageView::packed(right_image.as_raw(), w, h)?,
        );
        let frame = extractor.frame(index, index as f64 * 0.1, left, right, setup)?;
        let result = tracker.track(frame);
        if result.new_keyframe
            && let Some(keyframe) = tracker.reference_keyframe()
        {
            mapper.process(&mut tracker.map_mut(), keyframe);
        }
        if index % 20 == 0 || index + 1 == frames {
            let error = result.camera_from_world.map(|p| (world_from_camera * p).translation.vector.norm());
            println!(
                "frame {index:4}: {:?}, {} points tracked, {} keyframes, error {}",
                result.state,
                result.tracked_points,
                tracker.map().keyframe_count(),
                error.map_or_else(|| "-".into(), |e| format!("{e:.3} m"))
            );
        }
    }
    Ok(())
}
