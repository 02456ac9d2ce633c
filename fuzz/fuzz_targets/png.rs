//! Image loading: any bytes as `image.png`, read as 8-bit gray, as 16-bit depth and for its size.
#![no_main]

use dataflow_orb_slam_fuzz::put;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = put("image.png", data);
    let _ = dataset_io::image_size(&path);
    let _ = dataset_io::load_gray(&path, None);
    let _ = dataset_io::load_depth(&path, Some((64, 48)));
});
