//! The SE(3) pose-graph solver on sphere graphs (GTSAM's figures for the same graphs are in
//! docs/LOOP.md, from `benches/gtsam_posegraph.py`).
#![allow(missing_docs)] // criterion_group! generates undocumented items

use bundle_adjust::pose_graph::{PoseGraphOptions, optimize, sphere_graph};
use criterion::{Criterion, criterion_group, criterion_main};

fn benches(c: &mut Criterion) {
    let mut group = c.benchmark_group("pose_graph");
    group.sample_size(10);
    for (rings, per_ring) in [(10, 50), (20, 100)] {
        let graph = sphere_graph(rings, per_ring, 0.01, 0.05);
        group.bench_function(format!("sphere_{rings}x{per_ring}"), |b| {
            b.iter(|| {
                let mut g = graph.clone();
                optimize(&mut g, &PoseGraphOptions::default()).unwrap_or_else(|e| panic!("{e}"))
            })
        });
    }
    group.finish();
}

criterion_group!(pose_graph_benches, benches);
criterion_main!(pose_graph_benches);
