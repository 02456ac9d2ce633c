//! An ORB-SLAM2 / OpenCV YAML settings file.
#![no_main]

use dataset_io::Settings;
use dataset_io::yaml::YamlFile;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let path = std::path::Path::new("settings.yaml");
    if let Ok(file) = YamlFile::parse(path, text) {
        let _ = Settings::from_yaml(&file);
    }
});
