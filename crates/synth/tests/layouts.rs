//! What `synth` writes is read back by `dataset-io` as the real layouts, and the worlds built along
//! real KITTI paths keep buildings in view.

use dataset_io::{Calibration, DatasetFormat, Sequence, TrajectoryFormat, read_trajectory};
use synth::{DEPTH_PER_METRE, Layout, Scene, SynthConfig, cached_sequence, write_sequence};

#[test]
fn kitti_layout_reads_back_with_exact_poses() {
    let dir = tempfile::tempdir().unwrap();
    let scene = Scene::new(SynthConfig::kitti_like(6, 3));
    write_sequence(&scene, dir.path(), Layout::KittiStereo, 2, &|_| {}).unwrap();
    let sequence = Sequence::open(dir.path(), Sequence::detect_format(dir.path()).unwrap()).unwrap();
    assert_eq!(sequence.format(), DatasetFormat::Kitti);
    assert_eq!(sequence.len(), 6);
    assert_eq!(sequence.image_size(), (1241, 376));
    let Calibration::Kitti(calibration) = sequence.calibration() else { panic!("calib.txt") };
    assert!((calibration.baseline_m() - scene.config().baseline_m).abs() < 1e-9);
    let gt = sequence.ground_truth().unwrap();
    for (a, b) in gt.poses().iter().zip(&scene.config().trajectory) {
        assert!((a.translation.vector - b.translation.vector).norm() < 1e-8);
        assert!(a.rotation.angle_to(&b.rotation) < 1e-8);
    }
    assert!((gt.timestamps_s().unwrap()[5] - 0.5).abs() < 1e-9);
    let frame = sequence.load(4).unwrap();
    assert!(frame.right.is_some() && frame.warnings.is_empty());
    let settings = dataset_io::Settings::read(&dir.path().join("settings.yaml")).unwrap();
    assert_eq!(settings.camera.fx, 718.856);
    assert!((settings.baseline_m().unwrap() - scene.config().baseline_m).abs() < 1e-9);
}

#[test]
fn tum_layout_has_metric_depth() {
    let dir = tempfile::tempdir().unwrap();
    let scene = Scene::new(SynthConfig::kitti_like(3, 3));
    write_sequence(&scene, dir.path(), Layout::TumRgbd, 1, &|_| {}).unwrap();
    let sequence = Sequence::open(dir.path(), DatasetFormat::Tum).unwrap();
    assert_eq!(sequence.len(), 3);
    let frame = sequence.load(2).unwrap();
    let depth = frame.depth.expect("depth image");
    let truth = scene.render_frame(2, false).depth_m;
    let (mut checked, width) = (0, depth.width() as usize);
    for (i, &z) in truth.iter().enumerate().step_by(97) {
        let stored = depth.get_pixel((i % width) as u32, (i / width) as u32).0[0];
        if z > 0.0 && z * DEPTH_PER_METRE < 65535.0 {
            // Half a unit of rounding, plus f32 precision at tens of metres.
            assert!((f32::from(stored) / DEPTH_PER_METRE - z).abs() <= 0.5 / DEPTH_PER_METRE + 1e-6 * z);
            checked += 1;
        } else {
            assert_eq!(stored, 0, "beyond 65.5 m or sky has no depth");
        }
    }
    assert!(checked > 100);
    let settings = dataset_io::Settings::read(&dir.path().join("settings.yaml")).unwrap();
    assert_eq!(settings.depth_map_factor, Some(f64::from(DEPTH_PER_METRE)));
}

#[test]
fn cache_renders_once() {
    let dir = tempfile::tempdir().unwrap();
    let config = SynthConfig::kitti_like(2, 5);
    let (first, rendered) = cached_sequence(dir.path(), &config, Layout::KittiMono, 1, &|_| {}).unwrap();
    assert!(rendered);
    assert!(!first.join("image_1").exists());
    let (second, rendered_again) =
        cached_sequence(dir.path(), &config, Layout::KittiMono, 1, &|_| {}).unwrap();
    assert_eq!(first, second);
    assert!(!rendered_again, "the second call reuses the cache");
    let mut other = config.clone();
    other.seed = 6;
    let (third, rendered_other) = cached_sequence(dir.path(), &other, Layout::KittiMono, 1, &|_| {}).unwrap();
    assert!(rendered_other && third != first);
}

#[test]
fn kitti_paths_keep_buildings_in_view() {
    let Some(path) = test_data::shared_data("kitti/poses/06.txt") else { return };
    let poses = read_trajectory(&path, TrajectoryFormat::Kitti).unwrap();
    let mut config = SynthConfig::kitti_like(0, 1);
    config.trajectory = poses.poses().to_vec();
    let scene = Scene::new(config);
    for index in (0..scene.len()).step_by(100) {
        let frame = scene.render_frame(index, false);
        let solid = frame.depth_m.iter().filter(|&&z| z > 0.0).count() as f64 / frame.depth_m.len() as f64;
        // Ground and buildings fill most of the view; a view of sky and an empty plain would not.
        assert!(solid > 0.6, "frame {index}: only {:.0}% of the image is scene", 100.0 * solid);
        let (w, h) = frame.left.dimensions();
        let upper_solid = frame.depth_m[..(w * h / 3) as usize].iter().filter(|&&z| z > 0.0).count() as f64
            / f64::from(w * h / 3);
        assert!(upper_solid > 0.2, "frame {index}: no buildings above the horizon ({upper_solid:.2})");
    }
}
