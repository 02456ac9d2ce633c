//! Local mapping hurries while keyframes wait behind the one it maps (ORB-SLAM2's
//! `CheckNewKeyFrames`): the same keyframe on two copies of one map, with nothing waiting and
//! with one keyframe waiting.

use std::sync::Arc;
use std::sync::atomic::AtomicUsize;

use slam::map::SharedMap;
use slam::mapping::{LocalMapper, MappingConfig};
use slam::orb_features::{ImageView, OrbParams};
use slam::synth::{Scene, SynthConfig, builtin_trajectory};
use slam::tracking::frame::{CameraSetup, StereoExtractor};
use slam::tracking::tracker::{Tracker, TrackerConfig};

#[test]
fn a_waiting_keyframe_leaves_out_fusion_local_ba_and_culling() {
    let frames = 80;
    let mut config = SynthConfig::kitti_like(0, 1);
    config.trajectory = builtin_trajectory(frames);
    let setup =
        CameraSetup { rig: config.rig(), close_depth_m: 40.0 * config.baseline_m, size: config.size() };
    let scene = Scene::new(config);
    let mut extractor = StereoExtractor::new(OrbParams::default()).unwrap();
    let camera = slam::system::mapper_camera(&setup, extractor.scales().to_vec(), false);
    let mut tracker = Tracker::new(TrackerConfig::default());
    let mut mapper = LocalMapper::new(camera.clone(), MappingConfig::default());
    let (w, h) = setup.size;
    let mut compared = 0;
    for index in 0..frames {
        let rendered = scene.render_frame(index, true);
        let left = ImageView::packed(rendered.left.as_raw(), w, h).unwrap();
        let right = ImageView::packed(rendered.right.as_ref().unwrap().as_raw(), w, h).unwrap();
        let frame = extractor.frame(index, index as f64 * 0.1, left, right, setup).unwrap();
        let result = tracker.track(frame);
        let Some(keyframe) = result.new_keyframe.then(|| tracker.reference_keyframe()).flatten() else {
            continue;
        };
        if tracker.map().keyframe_count() > 3 {
            // The same keyframe, mapped on two copies of the map.
            let copy =
                |map: &slam::map::Map| -> SharedMap { Arc::new(parking_lot::RwLock::new(map.clone())) };
            let (calm_map, hurried_map) = (copy(&tracker.map()), copy(&tracker.map()));
            let calm = LocalMapper::new(camera.clone(), MappingConfig::default())
                .with_queue(Arc::new(AtomicUsize::new(0)))
                .process_shared(&calm_map, keyframe);
            let hurried = LocalMapper::new(camera.clone(), MappingConfig::default())
                .with_queue(Arc::new(AtomicUsize::new(1)))
                .process_shared(&hurried_map, keyframe);
            assert!(!calm.hurried && calm.ba_keyframes > 0 && calm.fused > 0, "nothing waiting: {calm:?}");
            assert!(hurried.hurried, "one waiting: {hurried:?}");
            assert_eq!((hurried.fused, hurried.ba_keyframes, hurried.culled_keyframes), (0, 0, 0));
            // What it still does is what the calm mapper did first.
            assert_eq!(hurried.created_points, calm.created_points);
            assert_eq!(hurried.culled_points, calm.culled_points);
            compared += 1;
        }
        mapper.process(&mut tracker.map_mut(), keyframe);
    }
    assert!(compared >= 3, "{compared} keyframes compared");
}
