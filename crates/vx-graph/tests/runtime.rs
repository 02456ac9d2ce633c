//! The runtime on small graphs: results, verification errors, GPU batching, pipelining order,
//! backpressure, real-time dropping, failures, shutdown and profiles.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use vx_graph::{
    DataId, Direction, Executor, Graph, GraphBuilder, GraphError, KernelError, Offer, Pipeline, Profiler,
    Target,
};

struct Diamond {
    graph: Arc<Graph>,
    input: DataId<i64>,
    output: DataId<i64>,
}

/// x → (a = x + 1, b = 2x) → c = a · b, with an optional sleep in `b` of `x % 3` ms.
fn diamond(target_b: Target, sleepy: bool) -> Diamond {
    let mut g = GraphBuilder::new();
    let x = g.input("x", || 0i64);
    let a = g.data("a", || 0i64);
    let b = g.data("b", || 0i64);
    let c = g.data("c", || 0i64);
    g.node("add")
        .reads(x)
        .writes(a)
        .kernel(Target::Cpu, move |ctx| {
            *ctx.write(a)? = *ctx.read(x)? + 1;
            Ok(())
        })
        .add();
    g.node("double")
        .reads(x)
        .writes(b)
        .kernel(target_b, move |ctx| {
            let v = *ctx.read(x)?;
            if sleepy {
                std::thread::sleep(Duration::from_millis((v % 3) as u64 * 3));
            }
            *ctx.write(b)? = 2 * v;
            Ok(())
        })
        .add();
    g.node("mul")
        .reads(a)
        .reads(b)
        .writes(c)
        .kernel(Target::Cpu, move |ctx| {
            let v = *ctx.read(a)? * *ctx.read(b)?;
            if v == 2 * 7 * 8 {
                return Err("seven is refused".into());
            }
            *ctx.write(c)? = v;
            Ok(())
        })
        .add();
    Diamond { graph: Arc::new(g.build(Target::Gpu).unwrap()), input: x, output: c }
}

/// A pipeline that writes each frame's value into `input` and reads `output` back.
fn value_pipeline<I, O>(
    graph: Arc<Graph>,
    input: DataId<I>,
    output: DataId<O>,
    workers: usize,
    depth: usize,
    gpu: bool,
) -> Pipeline<I, O>
where
    I: Send + Sync + 'static,
    O: Copy + Send + Sync + 'static,
{
    let executor = Executor::new(workers, gpu, Arc::new(Profiler::new(false))).unwrap();
    Pipeline::new(
        graph,
        executor,
        depth,
        move |instance, v| {
            *instance.write(input).ok_or("input")? = v;
            Ok(())
        },
        move |instance| Ok(*instance.read(output).ok_or("output")?),
    )
}

fn pipeline(d: &Diamond, workers: usize, depth: usize) -> Pipeline<i64, i64> {
    value_pipeline(Arc::clone(&d.graph), d.input, d.output, workers, depth, true)
}

#[test]
fn runs_a_diamond_and_returns_outputs_in_input_order() {
    let d = diamond(Target::Cpu, true);
    let mut p = pipeline(&d, 2, 3);
    for v in 0..20 {
        p.enqueue(v);
        assert!(p.in_flight() <= 20);
    }
    let outputs = p.finish();
    assert_eq!(outputs.len(), 20);
    for (v, out) in outputs.into_iter().enumerate() {
        let v = v as i64;
        match out {
            Ok(c) => assert_eq!(c, (v + 1) * 2 * v),
            Err(e) => {
                assert_eq!(v, 7, "only frame 7 fails");
                assert!(e.to_string().contains("node `mul` failed: seven is refused"), "{e}");
            }
        }
    }
}

/// A one-node graph `y = x` whose node runs `before` and sleeps `ms`, in a pipeline.
fn slow_pipeline(
    ms: u64,
    workers: usize,
    depth: usize,
    before: impl Fn() + Send + Sync + 'static,
    after: impl Fn() + Send + Sync + 'static,
) -> Pipeline<u32, u32> {
    let mut g = GraphBuilder::new();
    let x = g.input("x", || 0u32);
    let y = g.data("y", || 0u32);
    g.node("slow")
        .reads(x)
        .writes(y)
        .kernel(Target::Cpu, move |ctx| {
            before();
            std::thread::sleep(Duration::from_millis(ms));
            after();
            *ctx.write(y)? = *ctx.read(x)?;
            Ok(())
        })
        .add();
    value_pipeline(Arc::new(g.build(Target::Cpu).unwrap()), x, y, workers, depth, false)
}

#[test]
fn backpressure_keeps_at_most_depth_frames_running() {
    let running = Arc::new(AtomicUsize::new(0));
    let peak = Arc::new(AtomicUsize::new(0));
    let (r, pk, r2) = (Arc::clone(&running), Arc::clone(&peak), Arc::clone(&running));
    let before = move || {
        let now = r.fetch_add(1, Ordering::SeqCst) + 1;
        pk.fetch_max(now, Ordering::SeqCst);
    };
    let mut p = slow_pipeline(5, 4, 2, before, move || {
        r2.fetch_sub(1, Ordering::SeqCst);
    });
    for v in 0..12 {
        p.enqueue(v);
    }
    let out: Vec<u32> = p.finish().into_iter().map(Result::unwrap).collect();
    assert_eq!(out, (0..12).collect::<Vec<_>>());
    assert_eq!(peak.load(Ordering::SeqCst), 2, "four workers, but only two frames in flight");
}

#[test]
fn realtime_offers_drop_the_older_waiting_frame() {
    let mut p = slow_pipeline(30, 1, 1, || {}, || {});
    let mut outputs = Vec::new();
    let mut offers = Vec::new();
    for v in 0..10 {
        offers.push(p.offer(v));
        std::thread::sleep(Duration::from_millis(2));
        while let Some(o) = p.try_dequeue() {
            outputs.push(o.unwrap());
        }
    }
    let dropped = p.dropped();
    outputs.extend(p.finish().into_iter().map(Result::unwrap));
    assert_eq!(offers[0], Offer::Started);
    assert!(offers.contains(&Offer::ReplacedWaiting));
    assert!(dropped > 0);
    assert_eq!(outputs.len() as u64 + dropped, 10, "every frame is either processed or counted as dropped");
    assert!(outputs.windows(2).all(|w| w[0] < w[1]), "newest frames win, in order: {outputs:?}");
    assert_eq!(outputs.last(), Some(&9), "the last frame offered is processed");
}

#[test]
fn consecutive_gpu_nodes_run_as_one_batch() {
    let mut g = GraphBuilder::new();
    let x = g.input("x", || 0u32);
    let ids: Vec<DataId<u32>> = (0..4).map(|i| g.data(&format!("d{i}"), || 0u32)).collect();
    let mut previous = x;
    for (i, &id) in ids.iter().enumerate() {
        let target = if i == 0 { Target::Cpu } else { Target::Gpu };
        let input = previous;
        g.node(&format!("n{i}"))
            .reads(input)
            .writes(id)
            .kernel(target, move |ctx| {
                *ctx.write(id)? = *ctx.read(input)? + 1;
                Ok(())
            })
            .add();
        previous = id;
    }
    let graph = Arc::new(g.build(Target::Gpu).unwrap());
    let targets: Vec<Target> = graph.nodes().map(|(_, t)| t).collect();
    assert_eq!(targets, vec![Target::Cpu, Target::Gpu, Target::Gpu, Target::Gpu]);
    let profiler = Arc::new(Profiler::new(true));
    let executor = Executor::new(2, true, Arc::clone(&profiler)).unwrap();
    let instance = Arc::new(graph.instance());
    for frame in 0..3 {
        *instance.write(x).unwrap() = frame as u32;
        executor.run(&graph, &instance, frame).unwrap();
        assert_eq!(*instance.read(ids[3]).unwrap(), frame as u32 + 4);
    }
    let events = profiler.events();
    for frame in 0..3 {
        let batches: Vec<Option<u64>> =
            events.iter().filter(|e| e.frame == frame && e.target == Target::Gpu).map(|e| e.batch).collect();
        assert_eq!(batches.len(), 3);
        assert!(batches.iter().all(|b| b.is_some() && *b == batches[0]), "frame {frame}: {batches:?}");
    }
    assert!(
        events.iter().filter(|e| e.target == Target::Gpu).all(|e| e.track == 2),
        "GPU nodes on the GPU track"
    );
    // The trace has one complete event per node run and names the tracks.
    let trace = profiler.to_chrome_trace();
    assert!(trace.starts_with("{\"displayTimeUnit\":\"ms\",\"traceEvents\":["));
    assert_eq!(trace.matches("\"ph\":\"X\"").count(), 12);
    assert!(trace.contains("\"name\":\"gpu queue\""));
    let csv = profiler.to_csv();
    assert_eq!(csv.lines().count(), 13);
    assert!(csv.lines().nth(1).is_some_and(|l| l.starts_with("0,n0,Cpu,")));
}

#[test]
fn cpu_fallback_when_a_node_has_no_gpu_implementation() {
    let d = diamond(Target::Gpu, false);
    let targets: Vec<(&str, Target)> = d.graph.nodes().collect();
    assert_eq!(targets, vec![("add", Target::Cpu), ("double", Target::Gpu), ("mul", Target::Cpu)]);
    let executor = Executor::new(1, true, Arc::new(Profiler::new(false))).unwrap();
    let instance = Arc::new(d.graph.instance());
    *instance.write(d.input).unwrap() = 3;
    executor.run(&d.graph, &instance, 0).unwrap();
    assert_eq!(*instance.read(d.output).unwrap(), 4 * 6);
}

fn noop(_: &vx_graph::Ctx<'_>) -> Result<(), vx_graph::KernelError> {
    Ok(())
}

#[test]
fn verification_errors_name_the_node() {
    // A cycle: p → q → p.
    let mut g = GraphBuilder::new();
    let a = g.data("a", || 0u8);
    let b = g.data("b", || 0u8);
    g.node("p").reads(b).writes(a).kernel(Target::Cpu, noop).add();
    g.node("q").reads(a).writes(b).kernel(Target::Cpu, noop).add();
    assert_eq!(g.build(Target::Cpu).unwrap_err(), GraphError::Cycle(vec!["p".into(), "q".into()]));

    // An input nobody produces.
    let mut g = GraphBuilder::new();
    let a = g.data("orphan", || 0u8);
    let b = g.data("b", || 0u8);
    g.node("reader").reads(a).writes(b).kernel(Target::Cpu, noop).add();
    let e = g.build(Target::Cpu).unwrap_err();
    assert_eq!(e, GraphError::MissingProducer { node: "reader".into(), data: "orphan".into() });
    assert!(e.to_string().contains("node `reader` reads `orphan`"));

    // A type mismatch through a named port.
    let mut g = GraphBuilder::new();
    let x = g.input("x", || 0u8);
    let _y = g.data("y", || 0.0f32);
    g.node("typed").reads(x).writes_named::<u16>("y").kernel(Target::Cpu, noop).add();
    let e = g.build(Target::Cpu).unwrap_err();
    assert!(
        matches!(&e, GraphError::TypeMismatch { node, data, .. } if node == "typed" && data == "y"),
        "{e}"
    );
    assert!(e.to_string().contains("expects `y` to be u16, it is f32"), "{e}");

    // Two producers, an unknown name, a shape mismatch, a written input, no implementation.
    let mut g = GraphBuilder::new();
    let x = g.input("x", || 0u8);
    let y = g.data("y", || 0u8);
    g.set_shape(y, &[640, 480]);
    g.node("w1").reads(x).writes(y).kernel(Target::Cpu, noop).add();
    g.node("w2").reads(x).writes(y).kernel(Target::Cpu, noop).add();
    assert!(matches!(g.build(Target::Cpu).unwrap_err(), GraphError::MultipleProducers { .. }));
    let mut g = GraphBuilder::new();
    let x = g.input("x", || 0u8);
    g.node("lost").reads(x).reads_named::<u8>("nope").kernel(Target::Cpu, noop).add();
    assert_eq!(
        g.build(Target::Cpu).unwrap_err(),
        GraphError::UnknownData { node: "lost".into(), data: "nope".into() }
    );
    let mut g = GraphBuilder::new();
    let x = g.input("x", || 0u8);
    g.set_shape(x, &[640, 480]);
    let z = g.data("z", || 0u8);
    g.node("shaped").reads_shaped(x, &[320, 240]).writes(z).kernel(Target::Cpu, noop).add();
    assert!(
        matches!(g.build(Target::Cpu).unwrap_err(), GraphError::ShapeMismatch { node, .. } if node == "shaped")
    );
    let mut g = GraphBuilder::new();
    let x = g.input("x", || 0u8);
    g.node("clobber").writes(x).kernel(Target::Cpu, noop).add();
    assert!(matches!(g.build(Target::Cpu).unwrap_err(), GraphError::WritesInput { .. }));
    let mut g = GraphBuilder::new();
    let x = g.input("x", || 0u8);
    g.node("empty").reads(x).add();
    assert_eq!(g.build(Target::Cpu).unwrap_err(), GraphError::NoImplementation("empty".into()));
}

#[test]
fn shutdown_with_frames_in_flight_loses_nothing_and_does_not_hang() {
    let start = Instant::now();
    let handle = std::thread::spawn(|| {
        let d = diamond(Target::Cpu, true);
        let mut p = pipeline(&d, 2, 4);
        for v in 10..30 {
            p.enqueue(v);
        }
        // Dropping with frames in flight waits for them; finishing returns every one of them.
        let out = p.finish();
        assert_eq!(out.len(), 20);
        let mut q = pipeline(&d, 2, 4);
        for v in 0..6 {
            q.enqueue(v);
        }
        drop(q);
    });
    while !handle.is_finished() {
        assert!(start.elapsed() < Duration::from_secs(20), "shutdown hangs");
        std::thread::sleep(Duration::from_millis(10));
    }
    handle.join().unwrap();
}

#[test]
fn kernels_may_only_touch_declared_ports() {
    let mut g = GraphBuilder::new();
    let x = g.input("x", || 1u8);
    let y = g.data("y", || 0u8);
    let z = g.data("z", || 0u8);
    g.node("sneaky")
        .reads(x)
        .writes(y)
        .kernel(Target::Cpu, move |ctx| {
            *ctx.write(z)? = 1;
            Ok(())
        })
        .add();
    g.node("z").reads(y).writes(z).kernel(Target::Cpu, noop).add();
    let graph = Arc::new(g.build(Target::Cpu).unwrap());
    let executor = Executor::new(1, false, Arc::new(Profiler::new(false))).unwrap();
    let e = executor.run(&graph, &Arc::new(graph.instance()), 0).unwrap_err();
    assert!(e.to_string().contains("node `sneaky` did not declare `z` as an output"), "{e}");
    let expected =
        KernelError::Undeclared { node: "sneaky".into(), data: "z".into(), direction: Direction::Output };
    assert_eq!(e, GraphError::NodeFailed { node: "sneaky".into(), source: expected });
}

/// A kernel's own error type, to be found again as the failure's source.
#[derive(Debug, PartialEq, thiserror::Error)]
#[error("the sensor reported {0}")]
struct SensorError(u32);

#[test]
fn a_kernels_own_error_comes_back_as_the_source_of_the_failure() {
    let mut g = GraphBuilder::new();
    let x = g.input("x", || 0u32);
    let y = g.data("y", || 0u32);
    g.node("sensor")
        .reads(x)
        .writes(y)
        .kernel(Target::Cpu, move |ctx| Err(KernelError::failed(SensorError(*ctx.read(x)? + 40))))
        .add();
    let graph = Arc::new(g.build(Target::Cpu).unwrap());
    let executor = Executor::new(1, false, Arc::new(Profiler::new(false))).unwrap();
    let instance = Arc::new(graph.instance());
    *instance.write(x).unwrap() = 2;
    let e = executor.run(&graph, &instance, 0).unwrap_err();
    assert_eq!(e.to_string(), "node `sensor` failed: the sensor reported 42");
    let GraphError::NodeFailed { source: KernelError::Failed(source), .. } = &e else {
        panic!("a kernel failure, got {e:?}")
    };
    assert_eq!(source.downcast_ref::<SensorError>(), Some(&SensorError(42)));
}

#[test]
fn a_panicking_kernel_fails_its_frame_without_hanging() {
    let mut g = GraphBuilder::new();
    let x = g.input("x", || 0u32);
    let y = g.data("y", || 0u32);
    g.node("fragile")
        .reads(x)
        .writes(y)
        .kernel(Target::Cpu, move |ctx| {
            let v = *ctx.read(x)?;
            assert!(v != 3, "three breaks me");
            *ctx.write(y)? = v;
            Ok(())
        })
        .add();
    let mut p = value_pipeline(Arc::new(g.build(Target::Cpu).unwrap()), x, y, 2, 2, false);
    for v in 0..6 {
        p.enqueue(v);
    }
    let out = p.finish();
    assert_eq!(out.len(), 6);
    let e = out[3].as_ref().unwrap_err().to_string();
    assert!(e.contains("node `fragile` failed: panicked: three breaks me"), "{e}");
    let source = match &out[3] {
        Err(GraphError::NodeFailed { source, .. }) => source.clone(),
        other => panic!("a node failure, got {other:?}"),
    };
    assert_eq!(source, KernelError::Panicked("three breaks me".into()));
    assert_eq!(out[5].as_ref().ok(), Some(&5), "later frames still run");
}

#[test]
fn a_refused_input_keeps_its_place_in_the_output_order() {
    let d = diamond(Target::Cpu, true);
    let (input, output) = (d.input, d.output);
    let executor = Executor::new(2, false, Arc::new(Profiler::new(false))).unwrap();
    let mut p: Pipeline<i64, i64> = Pipeline::new(
        Arc::clone(&d.graph),
        executor,
        3,
        move |instance, v| {
            if v == 2 {
                return Err("two is not an input".into());
            }
            *instance.write(input).ok_or("input")? = v;
            Ok(())
        },
        move |instance| Ok(*instance.read(output).ok_or("output")?),
    );
    for v in 0..5 {
        p.enqueue(v);
    }
    let out = p.finish();
    assert_eq!(out.len(), 5);
    assert!(out[2].as_ref().unwrap_err().to_string().contains("two is not an input"));
    for v in [0, 1, 3, 4] {
        assert_eq!(out[v as usize].as_ref().ok(), Some(&((v + 1) * 2 * v)), "frame {v}");
    }
}

#[test]
fn a_bounded_profiler_keeps_the_first_frames_and_counts_the_rest() {
    let d = diamond(Target::Cpu, false);
    let profiler = Arc::new(Profiler::bounded(true, 3));
    let executor = Executor::new(2, false, Arc::clone(&profiler)).unwrap();
    let instance = Arc::new(d.graph.instance());
    for frame in 0..5 {
        *instance.write(d.input).unwrap() = frame as i64;
        executor.run(&d.graph, &instance, frame).unwrap();
    }
    profiler.record_span("tracking", "track", Target::Cpu, 2, 0, 1);
    profiler.record_span("tracking", "track", Target::Cpu, 3, 0, 1);
    // Three nodes a frame: frames 0–2 kept with one span, frames 3 and 4 and the other span counted.
    let events = profiler.events();
    assert_eq!(events.len(), 3 * 3 + 1);
    assert!(events.iter().all(|e| e.frame < 3), "{events:?}");
    assert_eq!(profiler.dropped_events(), 2 * 3 + 1);
}

#[test]
fn ready_nodes_run_oldest_run_first_then_in_declaration_order() {
    // root → four independent leaves; with one worker the order of the ready leaves is the
    // executor's choice alone.
    let mut g = GraphBuilder::new();
    let x = g.input("x", || 0i64);
    let r = g.data("r", || 0i64);
    g.node("root")
        .reads(x)
        .writes(r)
        .kernel(Target::Cpu, move |ctx| {
            std::thread::sleep(Duration::from_millis(5));
            *ctx.write(r)? = *ctx.read(x)?;
            Ok(())
        })
        .add();
    for leaf in 0..4 {
        let out = g.data(&format!("out/{leaf}"), || 0i64);
        g.node(&format!("leaf/{leaf}"))
            .reads(r)
            .writes(out)
            .kernel(Target::Cpu, move |ctx| {
                *ctx.write(out)? = *ctx.read(r)? + leaf;
                Ok(())
            })
            .add();
    }
    let graph = Arc::new(g.build(Target::Cpu).unwrap());
    let profiler = Arc::new(Profiler::new(true));
    let executor = Executor::new(1, false, Arc::clone(&profiler)).unwrap();
    let (first, second) = (Arc::new(graph.instance()), Arc::new(graph.instance()));
    // The second run is submitted while the first one's root still runs: a FIFO queue would run
    // its root before the first run's leaves.
    let done = [executor.submit(&graph, &first, 1), executor.submit(&graph, &second, 2)];
    for d in done {
        d.recv().unwrap().unwrap();
    }
    let mut events = profiler.events();
    events.sort_by_key(|e| e.start_ns);
    let order: Vec<String> = events.iter().map(|e| format!("{}:{}", e.frame, e.name)).collect();
    let expected: Vec<String> = [1, 2]
        .iter()
        .flat_map(|f| ["root", "leaf/0", "leaf/1", "leaf/2", "leaf/3"].map(|n| format!("{f}:{n}")))
        .collect();
    assert_eq!(order, expected);
}
