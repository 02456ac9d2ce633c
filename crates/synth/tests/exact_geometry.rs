//! The synthetic sequences are geometrically exact: the stereo pair agrees with the rendered depth
//! to a fraction of a pixel, depth is consistent between frames under the ground-truth poses, and
//! the same seed gives the same bytes.

use geometry::nalgebra::Point3;
use synth::{Intrinsics, Layout, Scene, SensorModel, SynthConfig, View, render, write_sequence};

fn scene(frames: usize) -> Scene {
    let mut config = SynthConfig::kitti_like(frames, 7);
    config.sensor = SensorModel::ideal();
    Scene::new(config)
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

/// Pixels with texture (a horizontal gradient) and depth that is smooth around them, on a grid.
fn textured_pixels(view: &View, step: usize) -> Vec<(usize, usize)> {
    let (w, h) = (view.width as usize, view.height as usize);
    let mut out = Vec::new();
    for y in (8..h - 8).step_by(step) {
        for x in (40..w - 8).step_by(step) {
            let i = y * w + x;
            let z = view.depth_m[i];
            if z <= 0.0 || z > 60.0 {
                continue;
            }
            let smooth =
                [i - 3, i + 3, i - 3 * w, i + 3 * w].iter().all(|&j| (view.depth_m[j] - z).abs() < 0.01 * z);
            let gradient = (view.radiance[i + 1] - view.radiance[i - 1]).abs();
            if smooth && gradient > 6.0 {
                out.push((x, y));
            }
        }
    }
    out
}

#[test]
fn stereo_disparity_equals_bf_over_depth() {
    let scene = scene(120);
    let k = scene.config().intrinsics;
    let bf = (k.fx * scene.config().baseline_m) as f32;
    let mut errors = Vec::new();
    for index in [5, 60, 110] {
        let left = render(scene.world(), &scene.config().trajectory[index], &k);
        let right = render(scene.world(), &scene.right_pose(index), &k);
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
    let median = errors[errors.len() / 2];
    let within = errors.iter().filter(|&&e| e <= 0.25).count() as f64 / errors.len() as f64;
    assert!(errors.len() > 300, "only {} textured pixels", errors.len());
    assert!(median <= 0.05, "median disparity error {median} px");
    assert!(within >= 0.9, "{:.1}% of pixels within 0.25 px", 100.0 * within);
}

#[test]
fn depth_reprojects_between_frames_with_the_ground_truth_poses() {
    let scene = scene(120);
    let k = scene.config().intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    for index in [10, 70] {
        let poses = &scene.config().trajectory;
        let a = render(scene.world(), &poses[index], &k);
        let b = render(scene.world(), &poses[index + 3], &k);
        let b_from_a = poses[index + 3].inverse() * poses[index];
        let (mut consistent, mut tested) = (0, 0);
        for y in (4..h - 4).step_by(9) {
            for x in (4..w - 4).step_by(9) {
                let z = a.depth_m[y * w + x];
                if z <= 0.0 {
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
                tested += 1;
                // The depth must lie within 1 % of the range spanned by the four pixels around the
                // projection (on a slanted road far away, the nearest pixel alone is > 1 % off).
                let (x0, y0) = (u.floor() as usize, v.floor() as usize);
                let around = [(x0, y0), (x0 + 1, y0), (x0, y0 + 1), (x0 + 1, y0 + 1)]
                    .map(|(xx, yy)| f64::from(b.depth_m[yy * w + xx]));
                let (lo, hi) =
                    around.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &d| (lo.min(d), hi.max(d)));
                if lo > 0.0 && p_b.z > 0.99 * lo && p_b.z < 1.01 * hi {
                    consistent += 1;
                }
            }
        }
        let share = consistent as f64 / tested as f64;
        // The rest are occlusions and depth edges.
        assert!(tested > 2000 && share > 0.95, "frame {index}: {consistent}/{tested} consistent");
    }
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
fn intrinsics_are_honoured() {
    let mut config = SynthConfig::kitti_like(3, 1);
    config.intrinsics = Intrinsics { fx: 500.0, fy: 500.0, cx: 319.5, cy: 239.5, width: 640, height: 480 };
    let frame = Scene::new(config).render_frame(1, true);
    assert_eq!(frame.left.dimensions(), (640, 480));
    assert_eq!(frame.right.unwrap().dimensions(), (640, 480));
    assert_eq!(frame.depth_m.len(), 640 * 480);
}
