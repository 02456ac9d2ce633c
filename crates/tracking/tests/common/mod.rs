//! Shared by the tracking tests: the camera of a synthetic sequence and stereo frames of it.

use geometry::{Pinhole, StereoRig};
use orb_features::{Features, ImageView, OrbExtractor};
use synth::{Scene, SynthConfig};
use tracking::frame::{CameraSetup, Frame};
use tracking::stereo::StereoView;

/// The camera setup of a synthetic configuration, with ORB-SLAM2's KITTI `ThDepth` of 35.
pub(crate) fn setup_of(config: &SynthConfig) -> CameraSetup {
    let k = config.intrinsics;
    CameraSetup {
        rig: StereoRig {
            camera: Pinhole { fx: k.fx, fy: k.fy, cx: k.cx, cy: k.cy },
            baseline_m: config.baseline_m,
        },
        close_depth_m: 35.0 * config.baseline_m,
        size: (k.width as usize, k.height as usize),
    }
}

/// Renders frame `index` of `scene` and builds its stereo frame with the two extractors.
pub(crate) fn stereo_frame(
    scene: &Scene,
    index: usize,
    setup: CameraSetup,
    left: &mut OrbExtractor,
    right: &mut OrbExtractor,
) -> Frame {
    let rendered = scene.render_frame(index, true);
    let (w, h) = setup.size;
    let (mut lf, mut rf) = (Features::default(), Features::default());
    let right_image = rendered.right.as_ref().expect("stereo rendering");
    left.extract(ImageView::packed(rendered.left.as_raw(), w, h).expect("left"), &mut lf)
        .expect("left features");
    right
        .extract(ImageView::packed(right_image.as_raw(), w, h).expect("right"), &mut rf)
        .expect("right features");
    let right_levels = right.pyramid().views();
    Frame::stereo(
        index,
        index as f64 * 0.1,
        lf,
        &left.pyramid().views(),
        StereoView { features: &rf, levels: &right_levels },
        left.scales(),
        setup,
    )
}
