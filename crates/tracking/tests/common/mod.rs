//! Shared by the tracking tests: the camera of a synthetic sequence and stereo frames of it.

use orb_features::ImageView;
use synth::{Scene, SynthConfig};
use tracking::frame::{CameraSetup, Frame, StereoExtractor};
use tracking::search::ProjectedPoint;

/// The camera setup of a synthetic configuration, with ORB-SLAM2's KITTI `ThDepth` of 35.
pub(crate) fn setup_of(config: &SynthConfig) -> CameraSetup {
    CameraSetup { rig: config.rig(), close_depth_m: 35.0 * config.baseline_m, size: config.size() }
}

/// Renders frame `index` of `scene` and builds its stereo frame.
pub(crate) fn stereo_frame(
    scene: &Scene,
    index: usize,
    setup: CameraSetup,
    extractor: &mut StereoExtractor,
) -> Frame {
    let rendered = scene.render_frame(index, true);
    let (w, h) = setup.size;
    let left = ImageView::packed(rendered.left.as_raw(), w, h).expect("left image");
    let right = rendered.right.as_ref().expect("stereo rendering");
    let right = ImageView::packed(right.as_raw(), w, h).expect("right image");
    extractor.frame(index, index as f64 * 0.1, left, right, setup).expect("stereo features")
}

/// The close stereo keypoints of `frame` as points to search for, placed in the world by the
/// frame's true pose `camera_from_world`.
#[allow(dead_code)] // not every test binary that includes this module uses it
pub(crate) fn close_points(frame: &Frame, camera_from_world: &geometry::Se3) -> Vec<ProjectedPoint> {
    (0..frame.len())
        .filter(|&i| frame.is_close(i))
        .filter_map(|i| {
            let kp = &frame.features.keypoints[i];
            Some(ProjectedPoint {
                position: camera_from_world.inverse() * frame.unproject(i)?,
                descriptor: frame.features.descriptors[i],
                octave: kp.octave,
                angle_deg: kp.angle_deg,
            })
        })
        .collect()
}
