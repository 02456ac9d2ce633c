//! Stereo extraction throughput: the plain extractor on one thread; the one-image graph on two
//! workers, one image at a time and pipelined (four in flight); the system's stereo graph (both
//! images in one run) on two workers, one pair at a time and two pairs in flight.
#![allow(missing_docs)] // criterion_group! generates undocumented items

use std::sync::Arc;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use orb_features::{Features, GrayFrame, ImageView, OrbExtractor, OrbGraph, OrbParams};
use vx_graph::{Executor, GraphBuilder, Pipeline, Profiler, Target};

const PAIRS: usize = 4;

fn stereo_frames() -> Vec<GrayFrame> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/kitti/00");
    let load = |name: &str| {
        dataset_io::load_gray(&dir.join(name), None).ok().map(|i| GrayFrame {
            width: i.width() as usize,
            height: i.height() as usize,
            data: i.into_raw(),
        })
    };
    let (left, right) = match (load("image_0/000000.png"), load("image_1/000000.png")) {
        (Some(l), Some(r)) => (l, r),
        _ => {
            let (w, h) = (1241, 376);
            let make = |seed: usize| GrayFrame {
                data: (0..w * h)
                    .map(|i: usize| {
                        ((((i % w) / 6 + seed) * 73 + ((i / w) / 5) * 131).wrapping_mul(2_654_435_761) >> 13)
                            as u8
                    })
                    .collect(),
                width: w,
                height: h,
            };
            (make(0), make(1))
        }
    };
    (0..PAIRS).flat_map(|_| [left.clone(), right.clone()]).collect()
}

fn pipeline(depth: usize, workers: usize, w: usize, h: usize) -> Pipeline<GrayFrame, usize> {
    let orb_features::graph::BuiltOrbGraph { graph, input, output, .. } =
        OrbGraph::new(OrbParams::default(), w, h).unwrap().build(Target::Cpu).unwrap();
    let executor = Executor::new(workers, false, Arc::new(Profiler::new(false))).unwrap();
    Pipeline::new(
        graph,
        executor,
        depth,
        move |i, f| {
            *i.write(input).ok_or("input")? = f;
            Ok(())
        },
        move |i| Ok(i.read(output).ok_or("output")?.keypoints.len()),
    )
}

/// The system's stereo graph: both images' extractions declared into one graph (`left/…`,
/// `right/…`), one run a pair.
fn stereo_pipeline(
    depth: usize,
    workers: usize,
    w: usize,
    h: usize,
) -> Pipeline<(GrayFrame, GrayFrame), usize> {
    let mut g = GraphBuilder::new();
    let left = OrbGraph::declare(&mut g, "left/", OrbParams::default(), w, h).unwrap();
    let right = OrbGraph::declare(&mut g, "right/", OrbParams::default(), w, h).unwrap();
    let graph = Arc::new(g.build(Target::Cpu).unwrap());
    let executor = Executor::new(workers, false, Arc::new(Profiler::new(false))).unwrap();
    Pipeline::new(
        graph,
        executor,
        depth,
        move |i, (l, r): (GrayFrame, GrayFrame)| {
            *i.write(left.input).ok_or("input")? = l;
            *i.write(right.input).ok_or("input")? = r;
            Ok(())
        },
        move |i| {
            let l = i.read(left.output).ok_or("output")?.keypoints.len();
            let r = i.read(right.output).ok_or("output")?.keypoints.len();
            Ok(l + r)
        },
    )
}

fn benches(c: &mut Criterion) {
    let frames = stereo_frames();
    let (w, h) = (frames[0].width, frames[0].height);
    let mut group = c.benchmark_group("stereo_extraction");
    group.sample_size(10);
    group.throughput(Throughput::Elements(PAIRS as u64));
    let mut extractor = OrbExtractor::new(OrbParams::default()).unwrap();
    let mut features = Features::default();
    group.bench_function("sequential_one_thread", |b| {
        b.iter(|| {
            for f in &frames {
                let view = ImageView::packed(&f.data, f.width, f.height).unwrap();
                extractor.extract(view, &mut features).unwrap();
            }
        })
    });
    for (name, depth) in [("graph_two_workers_no_pipelining", 1), ("graph_two_workers_pipelined_4", 4)] {
        let mut p = pipeline(depth, 2, w, h);
        group.bench_function(name, |b| {
            b.iter(|| {
                for f in &frames {
                    p.enqueue(f.clone());
                }
                let mut n = 0;
                while let Some(out) = p.dequeue() {
                    n += out.unwrap();
                }
                n
            })
        });
    }
    for (name, depth) in
        [("stereo_graph_two_workers_no_pipelining", 1), ("stereo_graph_two_workers_pipelined_2", 2)]
    {
        let mut p = stereo_pipeline(depth, 2, w, h);
        group.bench_function(name, |b| {
            b.iter(|| {
                for pair in frames.chunks_exact(2) {
                    p.enqueue((pair[0].clone(), pair[1].clone()));
                }
                let mut n = 0;
                while let Some(out) = p.dequeue() {
                    n += out.unwrap();
                }
                n
            })
        });
    }
    group.finish();
}

criterion_group!(graph, benches);
criterion_main!(graph);
