//! Extraction speed, whole image and per stage, on a real KITTI frame when `../shared/data` is
//! there (else a textured test image of the same size).
#![allow(missing_docs)] // criterion_group! generates undocumented items

use criterion::{Criterion, criterion_group, criterion_main};
use orb_features::blur::BlurScratch;
use orb_features::{
    DetectScratch, Features, ImageView, LevelKeypoint, OrbExtractor, OrbParams, Pyramid, blur_level,
    compute_descriptors, compute_orientations, detect_level, fast_scores,
};

fn frame() -> (Vec<u8>, usize, usize) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/kitti/00/image_0/000000.png");
    if let Ok(image) = dataset_io::load_gray(&path, None) {
        let (w, h) = (image.width() as usize, image.height() as usize);
        return (image.into_raw(), w, h);
    }
    let (w, h) = (1241, 376);
    let data = (0..w * h)
        .map(|i: usize| {
            let (x, y) = (i % w, i / w);
            (((x / 7) * 31 + (y / 5) * 17).wrapping_mul(2_654_435_761usize) >> 9) as u8 ^ ((i * 7) as u8 & 15)
        })
        .collect();
    (data, w, h)
}

fn benches(c: &mut Criterion) {
    let (data, w, h) = frame();
    let image = ImageView::packed(&data, w, h).expect("frame");
    let params = OrbParams::default();
    let mut extractor = OrbExtractor::new(params).expect("params");
    let mut features = Features::default();
    let mut group = c.benchmark_group("orb_1241x376_2000");
    group.bench_function("extract_single_thread", |b| b.iter(|| extractor.extract(image, &mut features)));
    // The same with the AVX2 kernels switched off (identical output; `orb_features::simd`).
    orb_features::simd::force_portable(true);
    group.bench_function("extract_single_thread_baseline_simd", |b| {
        b.iter(|| extractor.extract(image, &mut features))
    });
    orb_features::simd::force_portable(false);

    let scales = params.scales();
    let per_level = params.features_per_level();
    let mut pyramid = Pyramid::default();
    group.bench_function("stage_pyramid", |b| b.iter(|| pyramid.build(image, &scales)));
    pyramid.build(image, &scales);
    // Every stage's input is made here first, so that a filtered run (one stage) measures it too.
    let mut scratch = DetectScratch::default();
    let mut keys: Vec<Vec<LevelKeypoint>> = vec![Vec::new(); scales.len()];
    let (mut blurred, mut blur) = (vec![Vec::new(); scales.len()], BlurScratch::default());
    for (l, level) in pyramid.levels().iter().enumerate() {
        detect_level(level, 20, 7, per_level[l], &mut scratch, &mut keys[l]);
        compute_orientations(level, &mut keys[l]);
        blur_level(level, &mut blurred[l], &mut blur);
    }
    group.bench_function("stage_fast_and_quadtree", |b| {
        b.iter(|| {
            for (l, level) in pyramid.levels().iter().enumerate() {
                keys[l].clear();
                detect_level(level, 20, 7, per_level[l], &mut scratch, &mut keys[l]);
            }
        })
    });
    // The first part of the one above: the FAST score maps of every level (at minThFAST).
    let mut map = Vec::new();
    group.bench_function("stage_fast_score_maps", |b| {
        b.iter(|| {
            for level in pyramid.levels() {
                fast_scores(level, 7, &mut map);
            }
        })
    });
    group.bench_function("stage_orientation", |b| {
        b.iter(|| {
            for (l, level) in pyramid.levels().iter().enumerate() {
                compute_orientations(level, &mut keys[l]);
            }
        })
    });
    group.bench_function("stage_gaussian", |b| {
        b.iter(|| {
            for (l, level) in pyramid.levels().iter().enumerate() {
                blur_level(level, &mut blurred[l], &mut blur);
            }
        })
    });
    let mut descriptors = Vec::new();
    group.bench_function("stage_descriptors", |b| {
        b.iter(|| {
            descriptors.clear();
            for (l, level) in pyramid.levels().iter().enumerate() {
                compute_descriptors(&blurred[l], level.width(), &keys[l], &mut descriptors);
            }
        })
    });
    group.finish();
}

criterion_group!(extract, benches);
criterion_main!(extract);
