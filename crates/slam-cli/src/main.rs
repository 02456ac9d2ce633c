//! The `slam` command-line tool.
#![allow(clippy::print_stdout, clippy::print_stderr)]
#![recursion_limit = "256"] // summary.json is one `json!` literal

mod bench_cmd;
mod eval;
mod extract;
mod kept_frames;
mod posegraph_cmd;
mod progress;
mod robust_cmd;
mod run_cmd;
mod run_output;
mod schedule;
mod synth_cmd;
#[cfg(feature = "rerun")]
mod viewer;
mod vocab_cmd;

use clap::{Parser, Subcommand};

/// Data Flow ORB-SLAM: visual SLAM with a dataflow feature-extraction graph on CPU and GPU.
#[derive(Parser)]
#[command(name = "slam", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Benchmarks: `bench paper` reruns the paper's Table I (FPS) and Table II (ATE, RPE,
    /// coverage); `bench robust` the clean and hard tiers' coverage, accuracy and false places.
    Bench(bench_cmd::BenchArgs),
    /// Score an estimated trajectory against ground truth (APE, RPE, KITTI t_rel/r_rel, coverage).
    Eval(eval::EvalArgs),
    /// Extract ORB features (ORB-SLAM2's extractor) from images into text files.
    Extract(extract::ExtractArgs),
    /// Optimize a 3-D g2o pose graph; prints the initial and final cost (½ Σ eᵀ Ω e) and time.
    Posegraph(posegraph_cmd::PoseGraphArgs),
    /// Run SLAM on a dataset folder, or on the built-in synthetic sequence.
    Run(run_cmd::RunArgs),
    /// Render a synthetic stereo, monocular or RGB-D sequence with exact ground truth.
    Synth(synth_cmd::SynthArgs),
    /// Train, convert or write out a bag-of-words vocabulary.
    Vocab(vocab_cmd::VocabArgs),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Bench(args) => bench_cmd::run(&args),
        Command::Eval(args) => eval::run(&args),
        Command::Run(args) => run_cmd::run(&args),
        Command::Synth(args) => synth_cmd::run(&args),
        Command::Extract(args) => extract::run(&args),
        Command::Vocab(args) => vocab_cmd::run(&args),
        Command::Posegraph(args) => posegraph_cmd::run(&args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
