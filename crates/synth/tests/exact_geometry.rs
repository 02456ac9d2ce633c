//! The synthetic sequences are geometrically exact, in the clean tier and in the hard one (on the
//! pixels that see the static world): the stereo pair agrees with the rendered depth to a fraction
//! of a pixel, depth is consistent between frames under the ground-truth poses, and the same seed
//! gives the same bytes on any number of threads.
#![allow(clippy::print_stderr)] // the reprojection test prints what it counted

use geometry::nalgebra::Point3;
use synth::{Eye, Intrinsics, Layout, Scene, SensorModel, SynthConfig, Tier, View, write_sequence};

fn scene(frames: usize) -> Scene {
    let mut config = SynthConfig::kitti_like(frames, 7);
    config.sensor = SensorModel::ideal();
    Scene::new(config)
}

fn hard_scene(frames: usize) -> Scene {
    Scene::new(SynthConfig::kitti_like(frames, 7).with_tier(Tier::Hard))
}

fn bilinear(view: &View, x: f32, y: f32) -> f32 {
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (tx, ty) = (x - x0 as f32, y - y0 as f32);
    let w = view.width as usize;
    let at = |xx: usize, yy: usize| view.radiance[yy * w + xx];
    let top = at(x0, y0) * (1.0 - tx) + at(x0 + 1, y0) * tx;
    let bottom = at(x0, y0 + 1) * (1.0 - tx) + at(x0 + 1, y0 + 1) * tx;
    top * (1.0 - ty) + bottom * ty
}

/// Pixels of the static world with texture (a horizontal gradient) and depth that is smooth around
/// them, on a grid.
fn textured_pixels(view: &View, step: usize) -> Vec<(usize, usize)> {
    let (w, h) = (view.width as usize, view.height as usize);
    let mut out = Vec::new();
    for y in (8..h - 8).step_by(step) {
        for x in (40..w - 8).step_by(step) {
            let i = y * w + x;
            let z = view.depth_m[i];
            if z <= 0.0 || z > 60.0 || view.moving[i] {
                continue;
            }
            // The whole patch the match compares on one surface (leaves show the background
            // through their holes).
            let smooth = (-3i64..=3).all(|dy| {
                (-3i64..=3).all(|dx| {
                    let j = (i as i64 + dy * w as i64 + dx) as usize;
                    (view.depth_m[j] - z).abs() < 0.01 * z && !view.moving[j]
                })
            });
            let gradient = (view.radiance[i + 1] - view.radiance[i - 1]).abs();
            if smooth && gradient > 6.0 {
                out.push((x, y));
            }
        }
    }
    out
}

/// Disparity errors at textured static pixels of three frames: how far (pixels) the right view's
/// best match lies from `bf / Z`.
fn disparity_errors(scene: &Scene) -> Vec<f32> {
    let k = scene.config().intrinsics;
    let bf = (k.fx * scene.config().baseline_m) as f32;
    let mut errors = Vec::new();
    for index in [5, 60, 110] {
        let left = scene.render_view(index, Eye::Left);
        let right = scene.render_view(index, Eye::Right);
        for (x, y) in textured_pixels(&left, 7) {
            let predicted = bf / left.depth_m[y * k.width as usize + x];
            // Sub-pixel search of the 5×5 patch along the row, ±1.5 px around the prediction.
            let sad = |offset: f32| {
                let mut sum = 0.0;
                for dy in -2i32..=2 {
                    for dx in -2i32..=2 {
                        let (lx, ly) = (x as i32 + dx, y as i32 + dy);
                        let rx = lx as f32 - predicted - offset;
                        if rx < 1.0 || rx > k.width as f32 - 2.0 {
                            return f32::INFINITY;
                        }
                        let l = left.radiance[ly as usize * k.width as usize + lx as usize];
                        sum += (l - bilinear(&right, rx, ly as f32)).abs();
                    }
                }
                sum
            };
            let best =
                (-30..=30).map(|i| i as f32 * 0.05).min_by(|a, b| sad(*a).total_cmp(&sad(*b))).unwrap();
            if sad(best).is_finite() {
                errors.push(best.abs());
            }
        }
    }
    errors.sort_by(f32::total_cmp);
    errors
}

fn assert_disparity_is_exact(scene: &Scene, tier: &str) {
    let errors = disparity_errors(scene);
    let median = errors[errors.len() / 2];
    let within = errors.iter().filter(|&&e| e <= 0.25).count() as f64 / errors.len() as f64;
    assert!(errors.len() > 300, "{tier}: only {} textured pixels", errors.len());
    assert!(median <= 0.05, "{tier}: median disparity error {median} px");
    assert!(within >= 0.9, "{tier}: {:.1}% of pixels within 0.25 px", 100.0 * within);
}

#[test]
fn stereo_disparity_equals_bf_over_depth() {
    assert_disparity_is_exact(&scene(120), "clean");
}

#[test]
fn stereo_disparity_equals_bf_over_depth_on_the_static_pixels_of_the_hard_tier() {
    assert_disparity_is_exact(&hard_scene(120), "hard");
}

/// At least `min_share` of the points seen by frame `i` land on the same depth in frame `i + 3`,
/// and 99 % of those nothing occludes there.
fn assert_depth_reprojects(scene: &Scene, tier: &str, min_share: f64) {
    let k = scene.config().intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    for index in [10, 70] {
        let poses = &scene.config().trajectory;
        let a = scene.render_view(index, Eye::Left);
        let b = scene.render_view(index + 3, Eye::Left);
        let b_from_a = poses[index + 3].inverse() * poses[index];
        let (mut consistent, mut tested, mut occluded) = (0, 0, 0);
        for y in (4..h - 4).step_by(9) {
            for x in (4..w - 4).step_by(9) {
                let z = a.depth_m[y * w + x];
                if z <= 0.0 || a.moving[y * w + x] {
                    continue;
                }
                let p_a = Point3::new(
                    (x as f64 - k.cx) / k.fx * z as f64,
                    (y as f64 - k.cy) / k.fy * z as f64,
                    z as f64,
                );
                let p_b = b_from_a * p_a;
                if p_b.z < 0.5 {
                    continue;
                }
                let u = k.fx * p_b.x / p_b.z + k.cx;
                let v = k.fy * p_b.y / p_b.z + k.cy;
                if u < 1.0 || v < 1.0 || u > (w - 2) as f64 || v > (h - 2) as f64 {
                    continue;
                }
                // The depth must lie within 1 % of the range spanned by the four pixels around the
                // projection (on a slanted road far away, the nearest pixel alone is > 1 % off),
                // unless something that moves stands there now.
                let (x0, y0) = (u.floor() as usize, v.floor() as usize);
                if b.moving[y0 * w + x0] {
                    continue;
                }
                tested += 1;
                let around = [(x0, y0), (x0 + 1, y0), (x0, y0 + 1), (x0 + 1, y0 + 1)]
                    .map(|(xx, yy)| f64::from(b.depth_m[yy * w + xx]));
                let (lo, hi) =
                    around.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &d| (lo.min(d), hi.max(d)));
                if lo > 0.0 && p_b.z > 0.99 * lo && p_b.z < 1.01 * hi {
                    consistent += 1;
                } else if hi > 0.0 && hi < 0.99 * p_b.z {
                    occluded += 1; // something nearer stands in front of it now
                }
            }
        }
        let share = consistent as f64 / tested as f64;
        let seen = consistent as f64 / (tested - occluded) as f64;
        eprintln!("{tier} frame {index}: {consistent}/{tested} consistent, {occluded} occluded");
        // The rest are depth edges (and, for foliage, leaves seen at another mip level).
        assert!(tested > 2000 && share > min_share, "{tier} frame {index}: {consistent}/{tested} consistent");
        assert!(
            seen > 0.99,
            "{tier} frame {index}: {consistent}/{} of the points not occluded are consistent",
            tested - occluded
        );
    }
}

#[test]
fn depth_reprojects_between_frames_with_the_ground_truth_poses() {
    assert_depth_reprojects(&scene(120), "clean", 0.95);
}

#[test]
fn static_depth_of_the_hard_tier_reprojects_between_frames() {
    // Crowns hide more of the street behind them as the camera moves.
    assert_depth_reprojects(&hard_scene(120), "hard", 0.93);
}

#[test]
fn same_seed_same_bytes_on_any_thread_count() {
    let scene = scene(4);
    let dirs = [tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap()];
    write_sequence(&scene, dirs[0].path(), Layout::KittiStereo, 1, &|_| {}).unwrap();
    write_sequence(&scene, dirs[1].path(), Layout::KittiStereo, 3, &|_| {}).unwrap();
    for name in ["image_0/000003.png", "image_1/000002.png", "poses.txt", "calib.txt", "times.txt"] {
        let a = std::fs::read(dirs[0].path().join(name)).unwrap();
        let b = std::fs::read(dirs[1].path().join(name)).unwrap();
        assert!(a == b, "{name} differs between runs");
    }
    let mut other = scene.config().clone();
    other.seed += 1;
    let a = scene.render_frame(2, false).left;
    let b = Scene::new(other).render_frame(2, false).left;
    assert_ne!(a.as_raw(), b.as_raw(), "another seed, another world");
    // The default sensor adds noise that differs per frame but repeats per seed.
    let noisy = Scene::new(SynthConfig::kitti_like(4, 7));
    assert_eq!(noisy.render_frame(1, false).left.as_raw(), noisy.render_frame(1, false).left.as_raw());
}

#[test]
fn the_hard_tier_gives_the_same_bytes_on_any_thread_count() {
    let scene = hard_scene(6);
    let dirs = [tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap()];
    write_sequence(&scene, dirs[0].path(), Layout::KittiStereo, 1, &|_| {}).unwrap();
    write_sequence(&hard_scene(6), dirs[1].path(), Layout::KittiStereo, 3, &|_| {}).unwrap();
    for name in
        ["image_0/000005.png", "image_1/000002.png", "mask_0/000004.png", "mask_1/000001.png", "poses.txt"]
    {
        let a = std::fs::read(dirs[0].path().join(name)).unwrap();
        let b = std::fs::read(dirs[1].path().join(name)).unwrap();
        assert!(a == b, "{name} differs between runs");
    }
}

#[test]
fn intrinsics_are_honoured() {
    let mut config = SynthConfig::kitti_like(3, 1);
    config.intrinsics = Intrinsics { fx: 500.0, fy: 500.0, cx: 319.5, cy: 239.5, width: 640, height: 480 };
    let frame = Scene::new(config).render_frame(1, true);
    assert_eq!(frame.left.dimensions(), (640, 480));
    assert_eq!(frame.right.unwrap().dimensions(), (640, 480));
    assert_eq!(frame.depth_m.len(), 640 * 480);
}
