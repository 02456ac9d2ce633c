//! `slam posegraph`: optimize a g2o pose graph with the solver of the essential graph.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Result, bail};
use clap::Args;
use slam::bundle_adjust::pose_graph::{PoseGraphOptions, optimize};
use slam::dataset_io;
use slam::pose_graph_io::{from_g2o, to_g2o};

#[derive(Args, Debug)]
pub(crate) struct PoseGraphArgs {
    /// A 3-D g2o file (`VERTEX_SE3:QUAT`, `EDGE_SE3:QUAT`, `FIX`).
    #[arg(long)]
    input: PathBuf,
    /// Where to write the optimized graph (g2o).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Most Levenberg–Marquardt iterations.
    #[arg(long, default_value_t = 100)]
    iterations: usize,
}

pub(crate) fn run(args: &PoseGraphArgs) -> Result<()> {
    if args.iterations == 0 {
        bail!("--iterations must be at least 1");
    }
    let start = Instant::now();
    let file = dataset_io::read_g2o(&args.input)?;
    let (mut graph, ids) = from_g2o(&file);
    let read_s = start.elapsed().as_secs_f64();
    let options = PoseGraphOptions { max_iterations: args.iterations, ..PoseGraphOptions::default() };
    let start = Instant::now();
    let summary = optimize(&mut graph, &options)?;
    let solve_s = start.elapsed().as_secs_f64();
    println!(
        "{}: {} vertices, {} edges (read in {read_s:.3} s)",
        args.input.display(),
        graph.poses.len(),
        graph.edges.len()
    );
    println!("initial cost {:.9e}", summary.initial_cost);
    println!("final cost   {:.9e}", summary.final_cost);
    println!(
        "{} iterations{} in {solve_s:.3} s",
        summary.iterations,
        if summary.converged { ", converged" } else { ", stopped at the limit" }
    );
    if let Some(out) = &args.out {
        dataset_io::write_g2o(out, &to_g2o(&graph, &ids))?;
        println!("wrote {}", out.display());
    }
    Ok(())
}
