//! Light as a camera meets it on a street: the sun casts shadows, and the auto-exposure lags a
//! passage through a tunnel on a KITTI replay — dark on the way in, bright on the way out, right
//! again after about a second each time.
#![allow(clippy::print_stderr)] // the tests print the brightness they check

use dataset_io::{TrajectoryFormat, read_trajectory};
use synth::{Eye, Scene, SensorModel, SynthConfig, Tier};

fn mean_gray(image: &image::GrayImage) -> f64 {
    image.as_raw().iter().map(|&p| f64::from(p)).sum::<f64>() / image.as_raw().len() as f64
}

#[test]
fn a_tunnel_on_a_replay_is_dark_inside_and_the_exposure_follows_with_a_lag() {
    let poses = read_trajectory(&test_data::require("kitti/poses/04.txt"), TrajectoryFormat::Kitti).unwrap();
    let mut config = SynthConfig::kitti_like(0, 1).with_tier(Tier::Hard);
    config.trajectory = poses.poses().to_vec();
    let scene = Scene::new(config);
    assert!(scene.world().tunnel_count() >= 1, "no tunnel on the KITTI 04 replay");
    let inside: Vec<bool> = (0..scene.len())
        .map(|i| {
            let c = scene.pose(i, Eye::Left).translation.vector;
            scene.world().under_tunnel([c.x, c.y, c.z])
        })
        .collect();
    let entry = inside.iter().position(|&b| b).expect("the camera drives through the tunnel");
    let exit = entry + inside[entry..].iter().position(|&b| !b).expect("and out of it");
    eprintln!("in the tunnel from frame {entry} to {}", exit - 1);
    assert!(exit - entry >= 30, "a passage of {} frames", exit - entry);
    let brightness = |i: usize| mean_gray(&scene.render_frame(i, false).left);
    let before = brightness(entry - 30);
    let darkest = (entry + 2..entry + 14).step_by(3).map(brightness).fold(f64::INFINITY, f64::min);
    let brightest = (exit - 18..exit + 3).step_by(3).map(brightness).fold(0.0, f64::max);
    let after = brightness(exit + 20);
    let (gain_before, gain_inside) = (scene.auto_gain(entry - 30), scene.auto_gain(entry + 12));
    eprintln!(
        "mean gray: {before:.1} before, {darkest:.1} darkest inside, {brightest:.1} brightest on the way out, {after:.1} after; gain {gain_before:.2} before, {gain_inside:.2} inside"
    );
    // Dark inside, though the exposure has risen as far as the camera's gain goes.
    assert!(darkest < 0.5 * before, "inside: {darkest:.1} against {before:.1}");
    assert!(gain_inside > 4.0 * gain_before, "gain {gain_inside:.2} inside against {gain_before:.2}");
    // The daylight ahead with the tunnel's exposure: over-exposed, then right again.
    assert!(brightest > 1.2 * after, "leaving: {brightest:.1} against {after:.1}");
    assert!((after / before - 1.0).abs() < 0.2, "recovered: {after:.1} against {before:.1}");
}

#[test]
fn the_sun_casts_shadows_that_darken_the_street() {
    // The same street with and without the sun, ideal sensor, four frames: with the sun, the
    // ground is partly in the shadows of what stands (half as bright as without the sun) and
    // partly sunlit (brighter).
    let mut lit = SynthConfig::kitti_like(200, 2);
    lit.sensor = SensorModel::ideal();
    let plain = Scene::new(lit.clone());
    lit.world.sun = Some(synth::Sun::default());
    let sunny = Scene::new(lit);
    let mut ratios = Vec::new();
    for index in [40, 80, 120, 160] {
        let (a, b) = (plain.render_view(index, Eye::Left), sunny.render_view(index, Eye::Left));
        let w = a.width as usize;
        // Brightness with the sun against without it, over the lower third (the ground).
        let start = 2 * a.radiance.len() / 3;
        ratios.extend(
            (start..a.radiance.len())
                .filter(|&i| a.depth_m[i] > 0.0 && a.radiance[i] > 5.0 && (i % w).is_multiple_of(3))
                .map(|i| b.radiance[i] / a.radiance[i]),
        );
    }
    let shadowed = ratios.iter().filter(|&&r| r < 0.6).count() as f64 / ratios.len() as f64;
    let sunlit = ratios.iter().filter(|&&r| r > 1.0).count() as f64 / ratios.len() as f64;
    eprintln!("ground: {:.1} % in shadow, {:.1} % sunlit", 100.0 * shadowed, 100.0 * sunlit);
    assert!(shadowed > 0.1 && sunlit > 0.1, "{shadowed:.2} in shadow, {sunlit:.2} sunlit");
}
