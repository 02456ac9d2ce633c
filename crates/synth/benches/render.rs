//! Rendering speed of the synthetic stereo sequence, clean and hard tier: one stereo frame on one
//! thread, and two at once on two threads as `write_sequence` renders them (the frame rate a
//! 2-core machine gets).
#![allow(missing_docs)] // criterion_group! generates undocumented items

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use synth::{Scene, SynthConfig, Tier};

fn stereo_frames(c: &mut Criterion) {
    for (tier, name) in [(Tier::Clean, "clean"), (Tier::Hard, "hard")] {
        let scene = Scene::new(SynthConfig::kitti_like(800, 1).with_tier(tier));
        // The exposure is metered over the whole sequence on first use: not part of a frame.
        let _ = scene.auto_gain(0);
        let mut group = c.benchmark_group(format!("synth_{name}"));
        group.sample_size(10);
        group.throughput(Throughput::Elements(1));
        let mut index = 0;
        group.bench_function("stereo_frame_1241x376_one_thread", |b| {
            b.iter(|| {
                index = (index + 37) % scene.len();
                scene.render_frame(index, true)
            })
        });
        group.throughput(Throughput::Elements(2));
        group.bench_function("two_stereo_frames_two_threads", |b| {
            b.iter(|| {
                index = (index + 37) % scene.len();
                let (i, j) = (index, (index + 400) % scene.len());
                std::thread::scope(|s| {
                    let other = s.spawn(|| scene.render_frame(j, true));
                    let mine = scene.render_frame(i, true);
                    (mine, other.join().ok())
                })
            })
        });
        group.finish();
    }
}

criterion_group!(benches, stereo_frames);
criterion_main!(benches);
