//! Writes the fuzz seeds that are binary files — small PNG images, map files and binary
//! vocabularies — into
//! `fuzz/seeds/` (the text seeds are committed; these are generated, as the project's other
//! synthetic data is). `run-all.sh` runs it first; by hand:
//! `cargo +nightly run --manifest-path fuzz/Cargo.toml --example make_seeds`.

use std::path::Path;

use geometry::Se3;
use geometry::nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use map::bow::{BowVector, FeatureVector};
use map::{Feature, KeyFrame, Map, MapFileInfo};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let seeds = Path::new(env!("CARGO_MANIFEST_DIR")).join("seeds");
    let png = seeds.join("png");
    std::fs::create_dir_all(&png)?;
    image::GrayImage::from_fn(8, 6, |x, y| [(x * 30 + y * 7) as u8].into()).save(png.join("gray8.png"))?;
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(8, 6, |x, y| {
        [(5000 + x * 100 + y) as u16].into()
    })
    .save(png.join("depth16.png"))?;
    image::RgbImage::from_fn(4, 4, |x, y| [(x * 60) as u8, (y * 60) as u8, 90].into())
        .save(png.join("rgb8.png"))?;

    let maps = seeds.join("map_file");
    std::fs::create_dir_all(&maps)?;
    let info = MapFileInfo {
        vocabulary: Some(0x1234_5678_9abc_def0),
        camera: [718.856, 718.856, 607.1928, 185.2157, 386.1448],
        image_size: (1241, 376),
        pyramid: (8, 1.2),
    };
    let bytes = small_map().to_file_bytes(&info);
    Map::from_file_bytes(&bytes)?; // the seed must be a map that loads
    // The target's first byte picks the form: even = a whole file, odd = a payload (after the
    // 32-byte header) that the target gives a right header and checksum.
    std::fs::write(maps.join("three-keyframes"), [&[0u8][..], &bytes].concat())?;
    std::fs::write(maps.join("three-keyframes-payload"), [&[1u8][..], &bytes[32..]].concat())?;
    std::fs::write(maps.join("empty"), [&[0u8][..], &Map::new().to_file_bytes(&info)].concat())?;
    // The binary form of the committed text seed's vocabulary, as read (form byte 1) and with its
    // checksum re-stamped by the target (2).
    let vocabularies = seeds.join("vocabulary");
    let text = std::fs::read(vocabularies.join("text"))?;
    let binary = loop_closing::Vocabulary::from_text(std::str::from_utf8(&text[1..])?)?.to_binary();
    std::fs::write(vocabularies.join("binary"), [&[1u8][..], &binary].concat())?;
    std::fs::write(vocabularies.join("binary-restamped"), [&[2u8][..], &binary].concat())?;
    println!("wrote the PNG, map and binary vocabulary seeds under {}", seeds.display());
    Ok(())
}

/// Three keyframes in a chain sharing points, with stereo keypoints and bags of words, one point
/// erased: every part of the file format, in a few kilobytes.
fn small_map() -> Map {
    let mut map = Map::new();
    let mut previous: Vec<map::MapPointId> = Vec::new();
    for k in 0..3u32 {
        let features: Vec<Feature> = (0..12u32)
            .map(|i| Feature {
                x: 10.0 + i as f32 * 40.0,
                y: 50.0 + k as f32,
                octave: (i % 8) as u8,
                angle_deg: i as f32 * 30.0,
                stereo: (i % 3 != 0).then_some((i as f32 * 40.0, 8.0 + i as f32)),
            })
            .collect();
        let descriptors = (0..12u8).map(|i| [i.wrapping_mul(k as u8 + 3); 32]).collect();
        let pose = Se3::from_parts(
            Translation3::new(0.0, 0.0, -f64::from(k)),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.01 * f64::from(k), 0.0)),
        );
        let bow = BowVector::from_weights((0..6).map(|w| (w * (k + 1), 1.0 + f64::from(w))));
        let fv = FeatureVector::from_assignments((0..12).map(|i| (i % 4, i)));
        let id = map.add_keyframe(
            KeyFrame::new(k as usize, f64::from(k) * 0.1, pose, features, descriptors).with_bow(bow, fv),
        );
        let mut made = Vec::new();
        for (i, &p) in previous.iter().enumerate().take(6) {
            if map.add_observation(p, id, i).is_ok() {
                made.push(p);
            }
        }
        for i in made.len()..12 {
            if let Ok(p) = map.add_point(Point3::new(i as f64, 0.5, 10.0 + f64::from(k)), [i as u8; 32], id)
                && map.add_observation(p, id, i).is_ok()
            {
                made.push(p);
            }
        }
        let _ = map.update_connections(id);
        previous = made.split_off(6);
    }
    if let Some(&p) = previous.first() {
        let _ = map.erase_point(p);
    }
    map
}
