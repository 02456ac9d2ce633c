//! The extraction graph gives the plain extractor's output bit for bit, alone and pipelined.

use std::sync::Arc;

use orb_features::{Features, GrayFrame, ImageView, OrbExtractor, OrbGraph, OrbParams};
use vx_graph::{Executor, Pipeline, Profiler, Target};

fn frames() -> Vec<GrayFrame> {
    let mut out = Vec::new();
    if let Some(kitti) = test_data::shared_data("kitti/00") {
        for name in ["image_0/000000.png", "image_1/000000.png", "image_0/000001.png", "image_0/000002.png"] {
            let image = dataset_io::load_gray(&kitti.join(name), None).unwrap();
            out.push(GrayFrame {
                width: image.width() as usize,
                height: image.height() as usize,
                data: image.into_raw(),
            });
        }
    } else {
        // Without the shared data: textured frames of KITTI's size.
        for seed in 0..3usize {
            let (w, h) = (1241, 376);
            let data = (0..w * h)
                .map(|i: usize| {
                    ((((i % w) / 6 + seed) * 73 + ((i / w) / 5) * 131).wrapping_mul(2_654_435_761) >> 13)
                        as u8
                })
                .collect();
            out.push(GrayFrame { data, width: w, height: h });
        }
    }
    out
}

fn sequential(frame: &GrayFrame) -> Features {
    let mut f = Features::default();
    let view = ImageView::packed(&frame.data, frame.width, frame.height).unwrap();
    OrbExtractor::new(OrbParams::default()).unwrap().extract(view, &mut f).unwrap();
    f
}

#[test]
fn graph_equals_the_sequential_extractor() {
    let frames = frames();
    let (w, h) = (frames[0].width, frames[0].height);
    let orb = OrbGraph::new(OrbParams::default(), w, h).unwrap();
    let orb_features::graph::BuiltOrbGraph { graph, input, output, .. } = orb.build(Target::Cpu).unwrap();
    assert_eq!(graph.node_count(), 65, "8 levels × 8 stages and a merge");
    let executor = Executor::new(2, false, Arc::new(Profiler::new(true))).unwrap();
    let instance = Arc::new(graph.instance());
    for (i, frame) in frames.iter().enumerate() {
        *instance.write(input).unwrap() = frame.clone();
        executor.run(&graph, &instance, i as u64).unwrap();
        let got = instance.read(output).unwrap().clone();
        let want = sequential(frame);
        assert!(got.keypoints.len() > 1900);
        assert_eq!(got, want, "frame {i}: the graph differs from the extractor");
    }
    let trace = executor.profiler().to_chrome_trace();
    assert_eq!(trace.matches("\"ph\":\"X\"").count(), 65 * frames.len());
}

#[test]
fn pipelined_outputs_come_back_in_order_and_equal() {
    let frames = frames();
    let (w, h) = (frames[0].width, frames[0].height);
    let orb_features::graph::BuiltOrbGraph { graph, input, output, .. } =
        OrbGraph::new(OrbParams::default(), w, h).unwrap().build(Target::Cpu).unwrap();
    let executor = Executor::new(2, false, Arc::new(Profiler::new(false))).unwrap();
    let mut pipeline: Pipeline<GrayFrame, Features> = Pipeline::new(
        graph,
        executor,
        3,
        move |instance, frame| {
            *instance.write(input).ok_or("input")? = frame;
            Ok(())
        },
        move |instance| Ok(instance.read(output).ok_or("output")?.clone()),
    );
    // Every frame twice, interleaved, as a stereo stream would be.
    let order: Vec<usize> = (0..2 * frames.len()).map(|i| i % frames.len()).collect();
    for &i in &order {
        pipeline.enqueue(frames[i].clone());
    }
    let outputs = pipeline.finish();
    assert_eq!(outputs.len(), order.len());
    for (out, &i) in outputs.into_iter().zip(&order) {
        assert_eq!(out.unwrap(), sequential(&frames[i]));
    }
}

#[test]
fn a_custom_stage_can_replace_a_node() {
    let frames = frames();
    let (w, h) = (frames[0].width, frames[0].height);
    let mut orb = OrbGraph::new(OrbParams::default(), w, h).unwrap();
    // Replace level 7's detection by "no corners": the features of the other levels are unchanged.
    orb.builder.replace("quadtree/7", Target::Cpu, |_ctx| Ok(())).unwrap();
    assert!(orb.builder.replace("no/such/node", Target::Cpu, |_| Ok(())).is_err());
    let orb_features::graph::BuiltOrbGraph { graph, input, output, .. } = orb.build(Target::Cpu).unwrap();
    let executor = Executor::new(1, false, Arc::new(Profiler::new(false))).unwrap();
    let instance = Arc::new(graph.instance());
    *instance.write(input).unwrap() = frames[0].clone();
    executor.run(&graph, &instance, 0).unwrap();
    let got = instance.read(output).unwrap().clone();
    let want = sequential(&frames[0]);
    assert!(got.keypoints.iter().all(|k| k.octave < 7));
    let kept = want.keypoints.iter().filter(|k| k.octave < 7).count();
    assert_eq!(got.keypoints[..], want.keypoints[..kept]);
}
