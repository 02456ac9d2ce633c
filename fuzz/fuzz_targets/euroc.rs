//! EuRoC: the cameras' `sensor.yaml` and `data.csv`, and the ground truth's `data.csv`.
#![no_main]

use dataflow_orb_slam_fuzz::{put_parts, scratch};
use dataset_io::{DatasetFormat, EurocCamera, Sequence, TrajectoryFormat};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = scratch().join("euroc");
    put_parts(
        data,
        &[
            "euroc/mav0/cam0/sensor.yaml",
            "euroc/mav0/cam0/data.csv",
            "euroc/mav0/state_groundtruth_estimate0/data.csv",
            "euroc/mav0/cam1/sensor.yaml",
            "euroc/mav0/cam1/data.csv",
        ],
    );
    let mav = dir.join("mav0");
    let _ = EurocCamera::read(&mav.join("cam0/sensor.yaml"));
    let _ = dataset_io::read_trajectory(
        &mav.join("state_groundtruth_estimate0/data.csv"),
        TrajectoryFormat::Euroc,
    );
    let _ = Sequence::open(&dir, DatasetFormat::Euroc);
});
