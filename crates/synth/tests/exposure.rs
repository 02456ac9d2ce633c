//! The sensor integrates over time as a camera does: a blurred frame equals the average of sharp
//! renderings across its exposure, a rolling-shutter row equals a sharp rendering at that row's
//! time, with the camera moving as its trajectory says and the traffic moving on its own.
#![allow(clippy::print_stderr)] // the tests print the differences they check

use geometry::Se3;
use geometry::nalgebra::{Translation3, UnitQuaternion, Vector3};
use synth::{Eye, Scene, SensorModel, SynthConfig, Traffic, render};

/// A street with traffic, seen by an ideal sensor that integrates as `sensor` says.
fn scene(sensor: SensorModel) -> Scene {
    let mut config = SynthConfig::kitti_like(120, 5);
    config.world.traffic = Some(Traffic::default());
    config.sensor = sensor;
    Scene::new(config)
}

/// The left camera of frame `index`, `dt` seconds later, moving as [`Scene::camera_motion`] says.
fn pose_after(scene: &Scene, index: usize, dt: f64) -> Se3 {
    let motion = scene.camera_motion(index, Eye::Left);
    let pose = scene.pose(index, Eye::Left);
    let turn = UnitQuaternion::from_scaled_axis(Vector3::from(motion.angular) * dt);
    let centre = pose.translation.vector + Vector3::from(motion.linear) * dt;
    Se3::from_parts(Translation3::from(centre), turn * pose.rotation)
}

fn percentile(values: &mut [f32], p: f64) -> f32 {
    values.sort_by(f32::total_cmp);
    values[((values.len() - 1) as f64 * p) as usize]
}

#[test]
fn a_blurred_frame_is_the_average_of_sharp_frames_across_its_exposure() {
    let exposure_ms = 20.0;
    let scene = scene(SensorModel { exposure_ms, ..SensorModel::ideal() });
    let k = scene.config().intrinsics;
    let index = 60;
    let blurred = scene.render_frame(index, false).left;
    let steps = 24;
    let mut sum = vec![0.0f32; blurred.as_raw().len()];
    for s in 0..steps {
        let dt = exposure_ms * 1e-3 * ((s as f64 + 0.5) / steps as f64 - 0.5);
        let view = render(scene.world(), &pose_after(&scene, index, dt), &k, scene.time_s(index) + dt);
        for (acc, r) in sum.iter_mut().zip(&view.radiance) {
            *acc += r / steps as f32;
        }
    }
    let sharp = scene.render_view(index, Eye::Left);
    let clamp = |v: f32| v.round().clamp(0.0, 255.0);
    let mut error: Vec<f32> =
        blurred.as_raw().iter().zip(&sum).map(|(&b, &r)| (f32::from(b) - clamp(r)).abs()).collect();
    let mut blur: Vec<f32> =
        sharp.radiance.iter().zip(&sum).map(|(&s, &r)| (clamp(s) - clamp(r)).abs()).collect();
    let (error_50, error_90) = (percentile(&mut error, 0.5), percentile(&mut error, 0.9));
    let (blur_50, blur_90) = (percentile(&mut blur, 0.5), percentile(&mut blur, 0.9));
    eprintln!(
        "blurred vs reference: median {error_50}, 90 % {error_90}; sharp vs reference: median {blur_50}, 90 % {blur_90}"
    );
    // The blur is there, and it is the reference's to within a small fraction of itself.
    assert!(blur_90 >= 5.0, "the exposure blurs little: 90 % of pixels within {blur_90} of sharp");
    assert!(
        error_50 <= 1.0 && error_90 <= 0.3 * blur_90,
        "blurred vs reference: median {error_50}, 90 % {error_90}"
    );
}

#[test]
fn a_rolling_shutter_row_is_the_sharp_frame_at_that_rows_time() {
    let readout_ms = 30.0;
    let scene = scene(SensorModel { readout_ms, ..SensorModel::ideal() });
    let k = scene.config().intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let index = 60;
    let image = scene.render_frame(index, false).left;
    let global = scene.render_view(index, Eye::Left);
    let (mut error, mut shift) = (Vec::new(), Vec::new());
    for row in [20, 80, 140, 240, 300, 360] {
        let dt = readout_ms * 1e-3 * ((row as f64 + 0.5) / h as f64 - 0.5);
        let view = render(scene.world(), &pose_after(&scene, index, dt), &k, scene.time_s(index) + dt);
        for x in 0..w {
            let i = row * w + x;
            error.push((f32::from(image.as_raw()[i]) - view.radiance[i].round().clamp(0.0, 255.0)).abs());
            shift.push((global.radiance[i] - view.radiance[i]).abs());
        }
    }
    let (error_50, error_90) = (percentile(&mut error, 0.5), percentile(&mut error, 0.9));
    let shift_90 = percentile(&mut shift, 0.9);
    eprintln!(
        "rolling shutter vs reference rows: median {error_50}, 90 % {error_90}; global vs reference: 90 % {shift_90}"
    );
    assert!(shift_90 >= 10.0, "the readout moves little: {shift_90}");
    assert!(
        error_50 <= 1.0 && error_90 <= 0.3 * shift_90,
        "rows vs reference: median {error_50}, 90 % {error_90}"
    );
}
