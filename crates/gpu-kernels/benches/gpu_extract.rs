//! Stereo-pair ORB extraction (1241×376, 2000 features a side; KITTI 00 frame 0 when the shared
//! data is present, else a synthetic pair of that size): the GPU extractor one pair at a time
//! (latency) and with several pairs in flight (throughput, one extractor per thread), against the
//! CPU extractor on one thread and on every core the process may use (run under `taskset -c 0-5`
//! for the 6 cores of the paper's Jetson TX2). Per-pass GPU times from timestamp queries are
//! printed after the benches.
#![allow(missing_docs)] // criterion_group! generates undocumented items
#![allow(clippy::print_stderr)]

use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use gpu_kernels::{CallTimings, GpuContext, GpuOrbExtractor, GpuTimings};
use orb_features::{Features, GrayFrame, ImageView, OrbExtractor, OrbParams};
use vx_graph::{Executor, Pipeline, Profiler};

struct Pair {
    left: Vec<u8>,
    right: Vec<u8>,
    width: usize,
    height: usize,
}

impl Pair {
    fn views(&self) -> [ImageView<'_>; 2] {
        [
            ImageView::packed(&self.left, self.width, self.height).unwrap_or_else(|e| panic!("{e}")),
            ImageView::packed(&self.right, self.width, self.height).unwrap_or_else(|e| panic!("{e}")),
        ]
    }
}

fn stereo_pair() -> Pair {
    let root = std::env::var_os("SLAM_SHARED_DATA").map_or_else(
        || std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"),
        std::path::PathBuf::from,
    );
    let dir = root.join("kitti/00");
    let load = |name: &str| dataset_io::load_gray(&dir.join(name), None).ok();
    if let (Some(l), Some(r)) = (load("image_0/000000.png"), load("image_1/000000.png")) {
        eprintln!("input: KITTI 00 frame 0 stereo pair");
        let (width, height) = (l.width() as usize, l.height() as usize);
        return Pair { left: l.into_raw(), right: r.into_raw(), width, height };
    }
    eprintln!("input: synthetic stereo pair (../shared/data is absent)");
    let scene = synth::Scene::new(synth::SynthConfig::kitti_like(10, 7));
    let frame = scene.render_frame(5, true);
    let right = frame.right.unwrap_or_else(|| frame.left.clone());
    let (width, height) = (frame.left.width() as usize, frame.left.height() as usize);
    Pair { left: frame.left.into_raw(), right: right.into_raw(), width, height }
}

/// Runs `iters` pairs spread over `threads` threads, each with its own extractor from `make`;
/// returns the wall time from the moment all threads are ready.
fn in_flight<E, M, R>(threads: usize, iters: u64, make: M, run: R) -> Duration
where
    M: Fn() -> E + Sync,
    R: Fn(&mut E) + Sync,
{
    let barrier = Barrier::new(threads + 1);
    std::thread::scope(|s| {
        for t in 0..threads {
            let (barrier, make, run) = (&barrier, &make, &run);
            let n = iters / threads as u64 + u64::from((t as u64) < iters % threads as u64);
            s.spawn(move || {
                let mut extractor = make();
                run(&mut extractor); // warm: buffers sized
                barrier.wait();
                for _ in 0..n {
                    run(&mut extractor);
                }
            });
        }
        barrier.wait();
        let start = Instant::now();
        // The scope joins every thread before returning.
        start
    })
    .elapsed()
}

fn median(v: Vec<f64>) -> f64 {
    metrics::Stats::of(&v).map_or(f64::NAN, |s| s.median)
}

fn benches(c: &mut Criterion) {
    let pair = stereo_pair();
    let params = OrbParams::default();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut group = c.benchmark_group("stereo_pair");
    group.sample_size(20).measurement_time(Duration::from_secs(4)).throughput(Throughput::Elements(1));

    let mut cpu = OrbExtractor::new(params).unwrap_or_else(|e| panic!("{e}"));
    let mut features = Features::default();
    group.bench_function("cpu_one_thread", |b| {
        b.iter(|| {
            for view in pair.views() {
                cpu.extract(view, &mut features).unwrap_or_else(|e| panic!("{e}"));
            }
        })
    });
    group.bench_function(format!("cpu_{cores}_threads_in_flight"), |b| {
        b.iter_custom(|iters| {
            in_flight(
                cores,
                iters,
                || (OrbExtractor::new(params).unwrap_or_else(|e| panic!("{e}")), Features::default()),
                |(e, f)| {
                    for view in pair.views() {
                        e.extract(view, f).unwrap_or_else(|e| panic!("{e}"));
                    }
                },
            )
        })
    });

    let ctx = match GpuContext::new() {
        Ok(ctx) => ctx,
        Err(e) => {
            eprintln!("skipping the GPU benches: {e}");
            return;
        }
    };
    eprintln!(
        "GPU: {}{}",
        ctx.name(),
        if ctx.is_software() { " — software, not a speed figure" } else { "" }
    );
    let make =
        || GpuOrbExtractor::new(&ctx, params, pair.width, pair.height, 2).unwrap_or_else(|e| panic!("{e}"));
    let mut gpu = make();
    let mut out = Vec::new();
    eprintln!("CPU selection on {} threads", gpu.select_threads());
    group.bench_function("gpu_latency", |b| {
        b.iter(|| gpu.extract(&pair.views(), &mut out).unwrap_or_else(|e| panic!("{e}")))
    });
    let mut two = make().with_select_threads(2);
    group.bench_function("gpu_latency_select_2_threads", |b| {
        b.iter(|| two.extract(&pair.views(), &mut out).unwrap_or_else(|e| panic!("{e}")))
    });
    drop(two);
    for threads in [2, 4, 8] {
        group.bench_function(format!("gpu_{threads}_in_flight"), |b| {
            b.iter_custom(|iters| {
                in_flight(
                    threads,
                    iters,
                    || (make(), Vec::new()),
                    |(e, o): &mut (GpuOrbExtractor, Vec<Features>)| {
                        e.extract(&pair.views(), o).unwrap_or_else(|e| panic!("{e}"))
                    },
                )
            })
        });
    }
    group.bench_function("gpu_8_in_flight_select_1_thread", |b| {
        b.iter_custom(|iters| {
            in_flight(
                8,
                iters,
                || (make().with_select_threads(1), Vec::new()),
                |(e, o): &mut (GpuOrbExtractor, Vec<Features>)| {
                    e.extract(&pair.views(), o).unwrap_or_else(|e| panic!("{e}"))
                },
            )
        })
    });
    // Two pairs per call (four images through each submission), four calls in flight.
    group.bench_function("gpu_2_pairs_a_call_4_in_flight", |b| {
        b.iter_custom(|iters| {
            let [l, r] = pair.views();
            in_flight(
                4,
                iters.div_ceil(2),
                || {
                    let e = GpuOrbExtractor::new(&ctx, params, pair.width, pair.height, 4)
                        .unwrap_or_else(|e| panic!("{e}"));
                    (e, Vec::new())
                },
                |(e, o): &mut (GpuOrbExtractor, Vec<Features>)| {
                    e.extract(&[l, r, l, r], o).unwrap_or_else(|e| panic!("{e}"))
                },
            )
        })
    });
    // The dataflow graph: frames in flight on the GPU queue, selections on every core.
    for depth in [2, 4] {
        let built =
            gpu_kernels::graph::gpu_orb_graph(&ctx, params, (pair.width, pair.height), 2, false, None)
                .unwrap_or_else(|e| panic!("{e}"));
        let executor =
            Executor::new(cores, true, Arc::new(Profiler::new(false))).unwrap_or_else(|e| panic!("{e}"));
        let (inputs, output) = (built.inputs.clone(), built.output);
        let (w, h) = (pair.width, pair.height);
        let mut pipeline = Pipeline::new(
            built.graph,
            executor,
            depth,
            move |instance, images: [Vec<u8>; 2]| {
                for (input, data) in inputs.iter().zip(images) {
                    *instance.write(*input).ok_or("input")? = GrayFrame { data, width: w, height: h };
                }
                Ok(())
            },
            move |instance| Ok(instance.read(output).ok_or("output")?.len()),
        );
        group.bench_function(format!("gpu_graph_{depth}_in_flight_{cores}_workers"), |b| {
            b.iter_custom(|iters| {
                let start = Instant::now();
                for _ in 0..iters {
                    pipeline.enqueue([pair.left.clone(), pair.right.clone()]);
                    while pipeline.try_dequeue().is_some() {}
                }
                while pipeline.in_flight() > 0 {
                    pipeline.dequeue();
                }
                start.elapsed()
            })
        });
    }
    group.finish();

    let mut passes: Vec<GpuTimings> = Vec::new();
    let mut calls: Vec<CallTimings> = Vec::new();
    for _ in 0..200 {
        gpu.extract(&pair.views(), &mut out).unwrap_or_else(|e| panic!("{e}"));
        passes.extend(gpu.timings());
        calls.push(gpu.call_timings());
    }
    report("one pair at a time", &passes, &calls);
    // The same with 8 pairs in flight: the GPU busy, its clocks up, the queue shared.
    let (passes, calls): (Vec<_>, Vec<_>) = std::thread::scope(|s| {
        let handles: Vec<_> = (0..8)
            .map(|_| {
                s.spawn(|| {
                    let (mut e, mut o) = (make(), Vec::new());
                    let mut got = (Vec::new(), Vec::new());
                    for _ in 0..100 {
                        e.extract(&pair.views(), &mut o).unwrap_or_else(|e| panic!("{e}"));
                        got.0.extend(e.timings());
                        got.1.push(e.call_timings());
                    }
                    got
                })
            })
            .collect();
        handles.into_iter().filter_map(|h| h.join().ok()).fold((Vec::new(), Vec::new()), |mut acc, g| {
            acc.0.extend(g.0);
            acc.1.extend(g.1);
            acc
        })
    });
    report("8 pairs in flight", &passes, &calls);
}

fn report(what: &str, passes: &[GpuTimings], calls: &[CallTimings]) {
    let c = |f: fn(&CallTimings) -> f64| median(calls.iter().map(f).collect());
    eprintln!(
        "{what}: wall time per stereo pair on the calling thread, median of {} (ms): detect {:.4} (upload {:.4}, waiting {:.4}, reading {:.4}), select (CPU) {:.4}, describe {:.4} (waiting {:.4})",
        calls.len(),
        c(|t| t.detect_ms),
        c(|t| t.upload_ms),
        c(|t| t.detect_wait_ms),
        c(|t| t.read_ms),
        c(|t| t.select_ms),
        c(|t| t.describe_ms),
        c(|t| t.describe_wait_ms),
    );
    if passes.is_empty() {
        eprintln!("GPU pass times: the adapter has no timestamp queries");
        return;
    }
    let m = |f: fn(&GpuTimings) -> f64| median(passes.iter().map(f).collect());
    eprintln!(
        "{what}: GPU time per stereo pair, median of {} (ms): total {:.4}, resize {:.4}, fast {:.4}, cells {:.4}, blur {:.4}, descriptors {:.4}; detection span {:.4}",
        passes.len(),
        m(GpuTimings::total_ms),
        m(|t| t.resize_ms),
        m(|t| t.fast_ms),
        m(|t| t.cells_ms),
        m(|t| t.blur_ms),
        m(|t| t.descriptors_ms),
        m(|t| t.detection_span_ms),
    );
}

criterion_group!(gpu_benches, benches);
criterion_main!(gpu_benches);
