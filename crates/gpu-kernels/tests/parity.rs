//! `GpuOrbExtractor` returns exactly what `OrbExtractor` returns: same keypoints in the same
//! order, same angles, same descriptors, on synthetic images of awkward sizes, on frames of the
//! project's synthetic sequence and on real KITTI frames. Runs on any Vulkan adapter (lavapipe in
//! CI); skips with a printed reason when there is none, except in CI, where it fails.
#![allow(clippy::print_stderr)]

use gpu_kernels::{GpuContext, GpuError, GpuOrbExtractor};
use orb_features::{Features, ImageView, OrbExtractor, OrbParams};

fn context() -> Option<GpuContext> {
    match GpuContext::new() {
        Ok(ctx) => {
            eprintln!("GPU: {}", ctx.name());
            Some(ctx)
        }
        Err(GpuError::NoAdapter) => {
            test_data::skip("no Vulkan adapter (install mesa-vulkan-drivers for lavapipe)");
            None
        }
        Err(e) => panic!("{e}"),
    }
}

/// Blocks of gray with texture and noise: corners of every strength, some near the edges.
fn textured(width: usize, height: usize, seed: usize) -> Vec<u8> {
    (0..width * height)
        .map(|i| {
            let (x, y) = (i % width, i / width);
            let block = ((x / 7 + seed) * 31 + (y / 5) * 17).wrapping_mul(2654435761);
            let stripe = ((x * 3 + y * 5 + seed) % 23) as u8;
            ((block >> 9) % 180) as u8 + stripe + (((i ^ seed).wrapping_mul(2246822519) >> 15) % 30) as u8
        })
        .collect()
}

fn assert_same(cpu: &Features, gpu: &Features, what: &str) {
    assert!(!cpu.keypoints.is_empty(), "{what}: the CPU found keypoints");
    assert_eq!(cpu.keypoints.len(), gpu.keypoints.len(), "{what}: keypoint count");
    for (i, (c, g)) in cpu.keypoints.iter().zip(&gpu.keypoints).enumerate() {
        assert_eq!(c, g, "{what}: keypoint {i}");
    }
    for (i, (c, g)) in cpu.descriptors.iter().zip(&gpu.descriptors).enumerate() {
        assert_eq!(c, g, "{what}: descriptor {i} (keypoint {:?})", cpu.keypoints[i]);
    }
    assert_eq!(cpu.descriptors.len(), gpu.descriptors.len(), "{what}: descriptor count");
}

fn check(ctx: &GpuContext, params: OrbParams, images: &[(Vec<u8>, usize, usize)], what: &str) {
    let (w, h) = (images[0].1, images[0].2);
    let mut gpu = GpuOrbExtractor::new(ctx, params, w, h, images.len()).unwrap().with_pyramid_readback();
    let mut cpu = OrbExtractor::new(params).unwrap();
    let views: Vec<ImageView<'_>> =
        images.iter().map(|(d, w, h)| ImageView::packed(d, *w, *h).unwrap()).collect();
    let mut gpu_out = Vec::new();
    // Twice: the second call reuses every buffer.
    for round in 0..2 {
        gpu.extract(&views, &mut gpu_out).unwrap();
        for (i, view) in views.iter().enumerate() {
            let mut want = Features::default();
            cpu.extract(*view, &mut want).unwrap();
            assert_same(&want, &gpu_out[i], &format!("{what}, image {i}, round {round}"));
            let (cpu_levels, gpu_levels) = (cpu.pyramid().views(), gpu.levels(i));
            assert_eq!(cpu_levels.len(), gpu_levels.len(), "{what}: pyramid levels");
            for (l, (c, g)) in cpu_levels.iter().zip(&gpu_levels).enumerate() {
                assert_eq!((c.width(), c.height()), (g.width(), g.height()), "{what}: level {l} size");
                for y in 0..c.height() {
                    assert_eq!(c.row(y), g.row(y), "{what}: level {l} row {y}");
                }
            }
        }
    }
    eprintln!(
        "{what}: {} keypoints per image, identical; GPU passes {:?}",
        gpu_out[0].keypoints.len(),
        gpu.timings()
    );
}

#[test]
fn equals_the_cpu_on_textured_images_of_awkward_sizes() {
    let Some(ctx) = context() else { return };
    for (w, h, params) in [
        (640, 480, OrbParams::default()),
        (333, 211, OrbParams { n_features: 700, ..OrbParams::default() }),
        (
            150,
            97,
            OrbParams { n_features: 300, scale_factor: 1.5, n_levels: 4, ini_th_fast: 30, min_th_fast: 5 },
        ),
    ] {
        let images = vec![(textured(w, h, 1), w, h), (textured(w, h, 7), w, h)];
        check(&ctx, params, &images, &format!("textured {w}×{h}"));
    }
}

#[test]
fn equals_the_cpu_on_the_synthetic_sequence() {
    let Some(ctx) = context() else { return };
    let scene = synth::Scene::new(synth::SynthConfig::kitti_like(40, 7));
    let frame = scene.render_frame(30, true);
    let left = frame.left;
    let right = frame.right.expect("a stereo frame has a right image");
    let (w, h) = (left.width() as usize, left.height() as usize);
    let images = vec![(left.into_raw(), w, h), (right.into_raw(), w, h)];
    check(&ctx, OrbParams::default(), &images, "synthetic stereo pair");
}

#[test]
fn equals_the_cpu_on_kitti_frames() {
    let Some(ctx) = context() else { return };
    let Some(kitti) = test_data::shared_data("kitti/00") else { return };
    let load = |name: &str| {
        let image = dataset_io::load_gray(&kitti.join(name), None).unwrap();
        let (w, h) = (image.width() as usize, image.height() as usize);
        (image.into_raw(), w, h)
    };
    // The stereo pair of frame 0, then two more left frames through the same extractor shape.
    for (a, b) in [("image_0/000000.png", "image_1/000000.png"), ("image_0/000003.png", "image_0/000005.png")]
    {
        check(&ctx, OrbParams::default(), &[load(a), load(b)], &format!("KITTI 00 {a} + {b}"));
    }
}

#[test]
fn wrong_input_is_an_error() {
    let Some(ctx) = context() else { return };
    assert!(matches!(GpuOrbExtractor::new(&ctx, OrbParams::default(), 20, 20, 1), Err(GpuError::Input(_))));
    let mut gpu = GpuOrbExtractor::new(&ctx, OrbParams::default(), 100, 80, 1).unwrap();
    let data = vec![0u8; 90 * 80];
    let view = ImageView::packed(&data, 90, 80).unwrap();
    let err = gpu.extract(&[view], &mut Vec::new()).unwrap_err();
    assert!(err.to_string().contains("100×80"), "{err}");
    assert!(gpu.extract(&[view, view], &mut Vec::new()).is_err());
}

/// The GPU extraction graph, pipelined with frames in flight on a GPU queue and CPU workers,
/// returns the CPU extractor's features for every image, in input order; the trace has the GPU
/// nodes, the per-level selections and, where timestamps exist, the GPU passes.
#[test]
fn the_pipelined_graph_equals_the_cpu() {
    use std::sync::Arc;
    use vx_graph::{Executor, Pipeline, Profiler};
    let Some(ctx) = context() else { return };
    let (w, h) = (333, 211);
    let params = OrbParams { n_features: 700, ..OrbParams::default() };
    let frames: Vec<[Vec<u8>; 2]> =
        (0..5).map(|k| [textured(w, h, 3 * k), textured(w, h, 3 * k + 1)]).collect();
    let profiler = Arc::new(Profiler::new(true));
    let built =
        gpu_kernels::graph::gpu_orb_graph(&ctx, params, (w, h), 2, false, Some(Arc::clone(&profiler)))
            .unwrap();
    let executor = Executor::new(2, true, Arc::clone(&profiler)).unwrap();
    let (inputs, output) = (built.inputs.clone(), built.output);
    let mut pipeline = Pipeline::new(
        built.graph,
        executor,
        3,
        move |instance, pair: [Vec<u8>; 2]| {
            for (input, data) in inputs.iter().zip(pair) {
                *instance.write(*input).ok_or("input")? =
                    orb_features::GrayFrame { data, width: w, height: h };
            }
            Ok(())
        },
        move |instance| Ok(instance.read(output).ok_or("output")?.clone()),
    );
    for pair in &frames {
        pipeline.enqueue(pair.clone());
    }
    let results = pipeline.finish();
    let mut cpu = OrbExtractor::new(params).unwrap();
    for (k, (pair, result)) in frames.iter().zip(results).enumerate() {
        let gpu = result.unwrap();
        for (i, data) in pair.iter().enumerate() {
            let mut want = Features::default();
            cpu.extract(ImageView::packed(data, w, h).unwrap(), &mut want).unwrap();
            assert_same(&want, &gpu[i], &format!("graph frame {k}, image {i}"));
        }
    }
    let events = profiler.events();
    for name in ["gpu/detect", "select/1/7", "gpu/describe"] {
        assert_eq!(events.iter().filter(|e| e.name == name).count(), frames.len(), "{name}");
    }
    if ctx.has_timestamps() {
        assert_eq!(
            events.iter().filter(|e| e.name == "fast").count(),
            frames.len(),
            "GPU passes in the trace"
        );
    }
}
