//! The paper's four versions end to end on the first 60 frames of the built-in stereo sequence
//! (rendered once into the target folder), lock-step mapping with the built-in vocabulary, so
//! every iteration does the same work: extraction, stereo matching, tracking, local mapping and
//! place recognition. Throughput is in frames. The GPU versions run where a Vulkan adapter
//! exists and say why they are skipped elsewhere. `slam bench paper` gives the same comparison on
//! whole sequences, with accuracy.
#![allow(missing_docs)] // criterion_group! generates undocumented items
#![allow(clippy::print_stderr)]

use std::path::PathBuf;
use std::sync::Arc;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use dataset_io::{DatasetFormat, Sequence};
use slam::synth::{Layout, SynthConfig, builtin_trajectory, cached_sequence};
use slam::system::{Backend, Mode, SequenceSetup, SystemConfig, run_sequence};

const FRAMES: usize = 60;

fn benches(c: &mut Criterion) {
    let cache = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("synth-cache");
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut synth = SynthConfig::kitti_like(0, 1);
    synth.trajectory = builtin_trajectory(FRAMES);
    let (dir, _) = cached_sequence(&cache, &synth, Layout::KittiStereo, threads, &|_| {})
        .unwrap_or_else(|e| panic!("rendering the built-in sequence: {e}"));
    let (vocabulary, _, _) = slam::vocabulary::builtin(&cache, threads, &|_| {})
        .unwrap_or_else(|e| panic!("the built-in vocabulary: {e}"));
    let sequence = Arc::new(Sequence::open(&dir, DatasetFormat::Kitti).unwrap_or_else(|e| panic!("{e}")));
    let setup = SequenceSetup::new(&sequence, None, Mode::Stereo).unwrap_or_else(|e| panic!("{e}"));
    let gpu = slam::gpu_kernels::GpuContext::new();
    if let Err(e) = &gpu {
        eprintln!("gpu and gpu-pipe skipped: {e}");
    }
    let mut group = c.benchmark_group(format!("pipeline_{FRAMES}_frames"));
    group.sample_size(10);
    group.throughput(Throughput::Elements(FRAMES as u64));
    for (name, backend, pipeline) in [
        ("cpu", Backend::Cpu, false),
        ("cpu-pipe", Backend::Cpu, true),
        ("gpu", Backend::Gpu, false),
        ("gpu-pipe", Backend::Gpu, true),
    ] {
        if backend == Backend::Gpu && gpu.is_err() {
            continue;
        }
        let config = SystemConfig {
            backend,
            pipeline,
            vocabulary: Some(Arc::new(vocabulary.clone())),
            ..SystemConfig::default()
        };
        group.bench_function(name, |b| {
            b.iter(|| {
                let report = run_sequence(Arc::clone(&sequence), setup.clone(), &config, &mut |_| {})
                    .unwrap_or_else(|e| panic!("{name}: {e}"));
                assert_eq!(report.tracked(), FRAMES, "{name}: every frame tracked");
                report
            })
        });
    }
    group.finish();
}

criterion_group!(pipeline_benches, benches);
criterion_main!(pipeline_benches);
