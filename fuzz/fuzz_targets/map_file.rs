//! Map files. The first byte picks whether the rest is a whole file or a payload that gets a
//! right header and checksum (so the fuzzer reaches the map decoder). A map that loads saves to
//! bytes that load to the same bytes again.
#![no_main]

use libfuzzer_sys::fuzz_target;
use map::Map;
use map::checksum::Checksum;
use map::file::{MAGIC, VERSION};

fuzz_target!(|data: &[u8]| {
    let Some((&form, rest)) = data.split_first() else { return };
    let bytes = if form % 2 == 0 {
        rest.to_vec()
    } else {
        let mut hash = Checksum::default();
        hash.add(rest);
        let mut file = MAGIC.to_vec();
        file.extend_from_slice(&VERSION.to_le_bytes());
        file.extend_from_slice(&[0; 4]);
        file.extend_from_slice(&(rest.len() as u64).to_le_bytes());
        file.extend_from_slice(&hash.finish().to_le_bytes());
        file.extend_from_slice(rest);
        file
    };
    if let Ok((map, info)) = Map::from_file_bytes(&bytes) {
        let saved = map.to_file_bytes(&info);
        let (again, info_again) = Map::from_file_bytes(&saved).expect("a map we saved");
        assert_eq!(again.to_file_bytes(&info_again), saved, "saving a loaded map is not stable");
    }
});
