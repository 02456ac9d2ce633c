//! The AVX2 copies of the kernels give the baseline copies' output bit for bit (own test binary:
//! `force_portable` is process-wide).
#![allow(clippy::print_stderr)] // the reason a test skips

use orb_features::{Features, ImageView, OrbExtractor, OrbParams, simd};

/// Textured frames of KITTI's size and of odd sizes (so that every loop has a remainder), plus
/// KITTI 00's first frames when the shared data is there.
fn frames() -> Vec<(Vec<u8>, usize, usize)> {
    let mut out = Vec::new();
    for (seed, (w, h)) in [(1241usize, 376usize), (641, 203), (97, 83)].into_iter().enumerate() {
        let data = (0..w * h)
            .map(|i: usize| {
                let (x, y) = (i % w, i / w);
                (((x / 5 + seed) * 73 + (y / 4) * 131).wrapping_mul(2_654_435_761) >> 13) as u8
                    ^ ((i.wrapping_mul(40_503) >> 9) as u8 & 15)
            })
            .collect();
        out.push((data, w, h));
    }
    if let Some(kitti) = test_data::shared_data("kitti/00") {
        for name in ["image_0/000003.png", "image_1/000000.png"] {
            let image = dataset_io::load_gray(&kitti.join(name), None).unwrap();
            let (w, h) = (image.width() as usize, image.height() as usize);
            out.push((image.into_raw(), w, h));
        }
    }
    out
}

fn extract(data: &[u8], w: usize, h: usize, portable: bool) -> Features {
    simd::force_portable(portable);
    let mut f = Features::default();
    let view = ImageView::packed(data, w, h).unwrap();
    OrbExtractor::new(OrbParams::default()).unwrap().extract(view, &mut f).unwrap();
    simd::force_portable(false);
    f
}

#[test]
fn avx2_kernels_equal_the_baseline_ones() {
    if !simd::avx2_in_use() {
        eprintln!("skipping: this processor has no AVX2, so only the baseline kernels exist here");
        return;
    }
    for (data, w, h) in frames() {
        let fast = extract(&data, w, h, false);
        let portable = extract(&data, w, h, true);
        assert!(fast.keypoints.len() > 100, "{w}×{h}: {} keypoints", fast.keypoints.len());
        assert_eq!(fast.keypoints, portable.keypoints, "{w}×{h} keypoints");
        assert_eq!(fast.descriptors, portable.descriptors, "{w}×{h} descriptors");
    }
}
