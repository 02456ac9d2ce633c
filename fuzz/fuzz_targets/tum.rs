//! TUM RGB-D: `rgb.txt`, `depth.txt` and `groundtruth.txt` of a sequence folder.
#![no_main]

use dataflow_orb_slam_fuzz::{put_parts, scratch};
use dataset_io::{DatasetFormat, Sequence, TrajectoryFormat};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = scratch().join("tum");
    put_parts(data, &["tum/rgb.txt", "tum/depth.txt", "tum/groundtruth.txt"]);
    let _ = dataset_io::read_trajectory(&dir.join("groundtruth.txt"), TrajectoryFormat::Tum);
    let _ = Sequence::open(&dir, DatasetFormat::Tum);
});
