//! Swapping one stage of the extraction graph: here every level's Gaussian is replaced by a 3×3
//! box blur of your own, the rest of the graph is untouched, and the result is compared with the
//! stock extractor.
//!
//! `cargo run --release -p orb-features --example custom_node [IMAGE.png]`
#![allow(clippy::print_stdout)] // an example prints what it did

use std::sync::Arc;

use orb_features::graph::{Blurred, LevelImage};
use orb_features::{Features, GrayFrame, ImageView, OrbExtractor, OrbGraph, OrbParams, distance};
use vx_graph::{DataId, Executor, Profiler, Target};

fn box_blur(level: &LevelImage, out: &mut Blurred) {
    let image = level.image.interior();
    let (w, h) = (image.width(), image.height());
    out.pixels.resize(w * h, 0);
    for y in 0..h {
        for x in 0..w {
            let mut sum = 0u32;
            for dy in [-1isize, 0, 1] {
                for dx in [-1isize, 0, 1] {
                    let yy = (y as isize + dy).clamp(0, h as isize - 1) as usize;
                    let xx = (x as isize + dx).clamp(0, w as isize - 1) as usize;
                    sum += u32::from(image.row(yy)[xx]);
                }
            }
            out.pixels[y * w + x] = (sum / 9) as u8;
        }
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let frame = match std::env::args().nth(1) {
        Some(path) => {
            let image = dataset_io::load_gray(std::path::Path::new(&path), None)?;
            GrayFrame {
                width: image.width() as usize,
                height: image.height() as usize,
                data: image.into_raw(),
            }
        }
        None => {
            let (w, h) = (640, 480);
            let data = (0..w * h)
                .map(|i: usize| {
                    ((((i % w) / 9) * 73 + ((i / w) / 7) * 131).wrapping_mul(2_654_435_761) >> 13) as u8
                })
                .collect();
            GrayFrame { data, width: w, height: h }
        }
    };
    let params = OrbParams::default();
    let mut orb = OrbGraph::new(params, frame.width, frame.height)?;
    for level in 0..params.n_levels {
        // The node reads `level/L` and writes `blurred/L`: the handles come from their names.
        let (input, output): (DataId<LevelImage>, DataId<Blurred>) = (
            orb.builder.handle(&format!("level/{level}"))?,
            orb.builder.handle(&format!("blurred/{level}"))?,
        );
        orb.builder.replace(&format!("gaussian/{level}"), Target::Cpu, move |ctx| {
            let (level, mut blurred) = (ctx.read(input)?, ctx.write(output)?);
            box_blur(&level, &mut blurred);
            Ok(())
        })?;
    }
    let orb_features::graph::BuiltOrbGraph { graph, input, output, .. } = orb.build(Target::Cpu)?;
    let executor = Executor::new(2, false, Arc::new(Profiler::new(false)))?;
    let instance = Arc::new(graph.instance());
    *instance.write(input).ok_or("input")? = frame.clone();
    executor.run(&graph, &instance, 0)?;
    let custom = instance.read(output).ok_or("output")?.clone();

    let mut stock = Features::default();
    OrbExtractor::new(params)?
        .extract(ImageView::packed(&frame.data, frame.width, frame.height)?, &mut stock)?;
    let same_points = custom.keypoints == stock.keypoints;
    let mean_bits: f64 = custom
        .descriptors
        .iter()
        .zip(&stock.descriptors)
        .map(|(a, b)| f64::from(distance(a, b)))
        .sum::<f64>()
        / custom.descriptors.len().max(1) as f64;
    println!(
        "{} keypoints; same keypoints as the stock extractor: {same_points}; descriptors differ by {mean_bits:.1} bits on average",
        custom.keypoints.len()
    );
    Ok(())
}
