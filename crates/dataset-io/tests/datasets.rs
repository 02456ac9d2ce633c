//! Dataset readers on the real files of `../shared/data` (skipped when absent) and on small
//! datasets these tests write themselves.

use std::path::Path;
use std::sync::Arc;

use dataset_io::{
    Calibration, DatasetFormat, DepthImage, GrayImage, Sequence, Settings, TrajectoryFormat,
    camera_trajectory, read_trajectory,
};

#[test]
fn kitti00_frames_calibration_and_ground_truth() {
    let Some(root) = test_data::shared_data("kitti/00") else { return };
    assert_eq!(Sequence::detect_format(&root).unwrap(), DatasetFormat::Kitti);
    let sequence = Sequence::open(&root, DatasetFormat::Kitti).unwrap();
    assert_eq!(sequence.len(), 6);
    assert_eq!(sequence.image_size(), (1241, 376));
    let Calibration::Kitti(calibration) = sequence.calibration() else { panic!("KITTI calibration") };
    assert_eq!(calibration.intrinsics(), (718.856, 718.856, 607.1928, 185.2157));
    assert!((calibration.baseline_m() - 0.537_165_7).abs() < 1e-6);
    let gt = sequence.ground_truth().unwrap();
    assert_eq!(gt.len(), 4541);
    assert!((gt.timestamps_s().unwrap()[1] - 0.1037359).abs() < 1e-9);
    assert!((gt.poses()[1].translation.vector.z - 0.8586941).abs() < 1e-9);

    let first = sequence.load(0).unwrap();
    assert_eq!(first.left.dimensions(), (1241, 376));
    assert!(first.right.is_some() && first.warnings.is_empty());
    // The shared copy has the right image of frame 0 only: later frames are left-only, with a warning.
    let second = sequence.load(1).unwrap();
    assert!(second.right.is_none());
    assert!(second.warnings[0].to_string().contains("image_1/000001.png"), "{:?}", second.warnings);

    let sequence = Arc::new(sequence);
    let indices: Vec<usize> = sequence.prefetch(0..6, 2).unwrap().map(|f| f.unwrap().index).collect();
    assert_eq!(indices, vec![0, 1, 2, 3, 4, 5]);
    // Dropping a prefetcher with frames still queued stops its thread.
    let mut early = sequence.prefetch(0..6, 1).unwrap();
    assert_eq!(early.next().unwrap().unwrap().index, 0);
    drop(early);
}

#[test]
fn euroc_clip_cameras_and_ground_truth() {
    let Some(root) = test_data::shared_data("euroc/V1_01_easy_head") else { return };
    assert_eq!(Sequence::detect_format(&root).unwrap(), DatasetFormat::Euroc);
    let sequence = Sequence::open(&root, DatasetFormat::Euroc).unwrap();
    assert_eq!(sequence.len(), 20);
    assert_eq!(sequence.image_size(), (752, 480));
    let Calibration::Euroc(calibration) = sequence.calibration() else { panic!("EuRoC calibration") };
    assert_eq!(calibration.left.intrinsics, [458.654, 457.296, 367.215, 248.375]);
    assert_eq!(calibration.left.resolution, (752, 480));
    let right = calibration.right.as_ref().expect("cam1");
    // The two cameras are about 11 cm apart.
    let baseline =
        (calibration.left.body_from_camera.inverse() * right.body_from_camera).translation.vector.norm();
    assert!((baseline - 0.110).abs() < 0.002, "{baseline}");
    let frame = sequence.load(19).unwrap();
    assert!(frame.right.is_some() && frame.warnings.is_empty());
    assert!((frame.timestamp_s - 1_403_715_274.212_143).abs() < 1e-5);

    let body = read_trajectory(&root.join("groundtruth_body_tum.txt"), TrajectoryFormat::Tum).unwrap();
    let camera = camera_trajectory(&body, &calibration.left.body_from_camera);
    assert_eq!(camera.len(), 20);
    // The drone is on the ground: the camera moves less than 3 mm over the clip.
    let p = camera.positions();
    assert!((p[19] - p[0]).norm() < 0.003);
    // cam0 sits about 6.5 cm from the body origin.
    let offset = (camera.positions()[0] - body.positions()[0]).norm();
    assert!((offset - 0.0689).abs() < 0.002, "{offset}");
}

fn kitti_layout(dir: &Path, frames: usize, times: usize) {
    std::fs::create_dir_all(dir.join("image_0")).unwrap();
    let p = "718.856 0 607.1928 0 0 718.856 185.2157 0 0 0 1 0";
    std::fs::write(
        dir.join("calib.txt"),
        format!("P0: {p}\nP1: 718.856 0 607.1928 -386.1448 0 718.856 185.2157 0 0 0 1 0\n"),
    )
    .unwrap();
    let lines: String = (0..times).map(|i| format!("{:.6}\n", i as f64 * 0.1)).collect();
    std::fs::write(dir.join("times.txt"), lines).unwrap();
    for i in 0..frames {
        GrayImage::new(16, 8).save(dir.join(format!("image_0/{i:06}.png"))).unwrap();
    }
}

#[test]
fn kitti_layout_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("00");
    kitti_layout(&root, 3, 2);
    let message = Sequence::open(&root, DatasetFormat::Kitti).unwrap_err().to_string();
    assert!(message.contains("times.txt") && message.contains("000002.png"), "{message}");

    kitti_layout(&root, 3, 3);
    std::fs::write(root.join("poses.txt"), "1 0 0 0 0 1 0 0 0 0 1 0\n").unwrap();
    let message = Sequence::open(&root, DatasetFormat::Kitti).unwrap_err().to_string();
    assert!(message.contains("poses.txt: 1 poses for the 3 lines"), "{message}");
    std::fs::remove_file(root.join("poses.txt")).unwrap();

    // An image of another size and a corrupt image are errors at load time, naming the image.
    GrayImage::new(17, 8).save(root.join("image_0/000001.png")).unwrap();
    std::fs::write(root.join("image_0/000002.png"), b"\x89PNG\r\n\x1a\ntruncated").unwrap();
    let sequence = Sequence::open(&root, DatasetFormat::Kitti).unwrap();
    assert!(sequence.load(0).is_ok());
    let message = sequence.load(1).unwrap_err().to_string();
    assert!(message.contains("000001.png: image is 17×8, the sequence's images are 16×8"), "{message}");
    assert!(sequence.load(2).unwrap_err().to_string().contains("000002.png"));
    assert!(sequence.load(3).is_err());

    std::fs::write(root.join("calib.txt"), "P0: 1 2 3\n").unwrap();
    let message = Sequence::open(&root, DatasetFormat::Kitti).unwrap_err().to_string();
    assert!(message.contains("calib.txt:1: expected 12 values, found 3"), "{message}");
    kitti_layout(&root, 3, 3);
    std::fs::write(root.join("times.txt"), "0.0\n0.1\nabc\n").unwrap();
    let message = Sequence::open(&root, DatasetFormat::Kitti).unwrap_err().to_string();
    assert!(message.contains("times.txt:3: column 1: `abc` is not a number"), "{message}");
}

#[test]
fn tum_rgbd_layout_associates_rgb_and_depth() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    std::fs::create_dir_all(root.join("rgb")).unwrap();
    std::fs::create_dir_all(root.join("depth")).unwrap();
    let rgb_times = [1.00, 1.033, 1.066, 1.10];
    let depth_times = [1.005, 1.040, 1.2];
    let mut rgb_txt = String::from("# color images\n# file: 'x'\n# timestamp filename\n");
    for (i, t) in rgb_times.iter().enumerate() {
        image::RgbImage::from_pixel(6, 4, image::Rgb([255, 0, 0]))
            .save(root.join(format!("rgb/{i}.png")))
            .unwrap();
        rgb_txt += &format!("{t:.6} rgb/{i}.png\n");
    }
    let mut depth_txt = String::new();
    for (i, t) in depth_times.iter().enumerate() {
        DepthImage::from_pixel(6, 4, image::Luma([5000])).save(root.join(format!("depth/{i}.png"))).unwrap();
        depth_txt += &format!("{t:.6} depth/{i}.png\n");
    }
    std::fs::write(root.join("rgb.txt"), rgb_txt).unwrap();
    std::fs::write(root.join("depth.txt"), depth_txt).unwrap();
    std::fs::write(
        root.join("groundtruth.txt"),
        "# t tx ty tz qx qy qz qw\n1.0 0 0 0 0 0 0 1\n1.1 0.1 0 0 0 0 0 1\n",
    )
    .unwrap();

    assert_eq!(Sequence::detect_format(root).unwrap(), DatasetFormat::Tum);
    let sequence = Sequence::open(root, DatasetFormat::Tum).unwrap();
    // 1.00↔1.005 and 1.033↔1.040 pair; 1.066 and 1.10 have no depth within 20 ms.
    assert_eq!(sequence.len(), 2);
    assert_eq!(sequence.frames()[1].timestamp_s, 1.033);
    let frame = sequence.load(0).unwrap();
    assert_eq!(frame.left.get_pixel(0, 0).0, [76], "OpenCV's gray level of pure red");
    assert_eq!(frame.depth.unwrap().get_pixel(0, 0).0, [5000]);
    assert_eq!(sequence.ground_truth().unwrap().len(), 2);

    std::fs::write(root.join("depth.txt"), "1.0 depth/0.png extra\n").unwrap();
    let message = Sequence::open(root, DatasetFormat::Tum).unwrap_err().to_string();
    assert!(message.contains("depth.txt:1: expected `timestamp filename`"), "{message}");
}

#[test]
fn euroc_sensor_yaml_is_read_by_the_settings_parser_too() {
    let Some(path) = test_data::shared_data("euroc/V1_01_easy_head/mav0/cam0/sensor.yaml") else { return };
    let file = dataset_io::yaml::YamlFile::read(&path).unwrap();
    let t_bs = file.get("T_BS").unwrap();
    assert_eq!(file.matrix(t_bs, "T_BS").unwrap().0, 4);
    // It is not an ORB-SLAM2 settings file: the error says which key is missing.
    let message = Settings::read(&path).unwrap_err().to_string();
    assert!(message.contains("sensor.yaml: missing required key `Camera.fx`"), "{message}");
}
