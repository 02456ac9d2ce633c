//! Vocabularies: ORB-SLAM2's text format and the binary form. The first byte picks the form; for
//! binary input it may also ask for the checksum to be made right, so that the fuzzer gets past
//! it to the tree checks. A vocabulary that loads must turn descriptors into words without panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use loop_closing::Vocabulary;
use loop_closing::vocabulary::binary_checksum;

fuzz_target!(|data: &[u8]| {
    let Some((&form, rest)) = data.split_first() else { return };
    let loaded = match form % 3 {
        0 => std::str::from_utf8(rest).ok().map(Vocabulary::from_text),
        1 => Some(Vocabulary::from_binary(rest)),
        _ => {
            let mut bytes = rest.to_vec();
            if bytes.len() >= 8 {
                let body = bytes.len() - 8;
                let checksum = binary_checksum(&bytes[..body]);
                bytes[body..].copy_from_slice(&checksum.to_le_bytes());
            }
            Some(Vocabulary::from_binary(&bytes))
        }
    };
    if let Some(Ok(vocabulary)) = loaded {
        let descriptors: Vec<[u8; 32]> = (0..4u8).map(|k| [k.wrapping_mul(37); 32]).collect();
        let _ = vocabulary.transform(&descriptors);
        let again = Vocabulary::from_binary(&vocabulary.to_binary()).expect("a vocabulary we wrote");
        assert_eq!(again.fingerprint(), vocabulary.fingerprint());
    }
});
