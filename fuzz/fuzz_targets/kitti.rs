//! KITTI: `calib.txt`, `times.txt` and a poses file, alone and as a sequence folder.
#![no_main]

use dataflow_orb_slam_fuzz::{put_parts, scratch};
use dataset_io::{DatasetFormat, KittiCalibration, Sequence, TrajectoryFormat};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = scratch().join("kitti");
    put_parts(data, &["kitti/calib.txt", "kitti/times.txt", "kitti/poses.txt"]);
    let _ = KittiCalibration::read(&dir.join("calib.txt"));
    let _ = dataset_io::read_timestamps(&dir.join("times.txt"));
    let _ = dataset_io::read_trajectory(&dir.join("poses.txt"), TrajectoryFormat::Kitti);
    let _ = dataset_io::detect_trajectory_format(&dir.join("poses.txt"));
    let _ = Sequence::open(&dir, DatasetFormat::Kitti);
});
