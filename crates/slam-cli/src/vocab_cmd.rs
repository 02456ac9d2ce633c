//! `slam vocab`: train a bag-of-words vocabulary, convert between its text and binary forms, or
//! write out the built-in one.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use slam::dataset_io;
use slam::loop_closing::{TrainParams, Vocabulary};
use slam::orb_features::OrbParams;
use slam::vocabulary;

use crate::progress::Progress;

#[derive(Args, Debug)]
pub(crate) struct VocabArgs {
    #[command(subcommand)]
    command: VocabCommand,
}

#[derive(Subcommand, Debug)]
enum VocabCommand {
    /// Train a vocabulary (DBoW2's hierarchical k-medians, TF-IDF) on the ORB descriptors of
    /// every PNG/JPEG image in the folders given.
    Train(TrainArgs),
    /// Convert a vocabulary between ORB-SLAM2's text format (`.txt`) and the binary form (any
    /// other extension), by the extension of --out.
    Convert(ConvertArgs),
    /// Write the built-in vocabulary (trained on this project's synthetic frames) to --out.
    Builtin(BuiltinArgs),
}

#[derive(Args, Debug)]
struct TrainArgs {
    /// Folders of training images.
    #[arg(long, num_args = 1.., required = true)]
    images: Vec<PathBuf>,
    /// Branching factor.
    #[arg(long, default_value_t = 10)]
    k: usize,
    /// Depth of the tree.
    #[arg(long, default_value_t = 6)]
    levels: usize,
    /// Seed of the k-means++ draws.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// ORB features per image.
    #[arg(long, default_value_t = 2000)]
    features: usize,
    /// Output file (`.txt`: ORB-SLAM2's text format; else binary).
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args, Debug)]
struct ConvertArgs {
    /// Input vocabulary (text or binary, detected).
    #[arg(long)]
    input: PathBuf,
    /// Output file (`.txt`: ORB-SLAM2's text format; else binary).
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args, Debug)]
struct BuiltinArgs {
    /// Output file (`.txt`: ORB-SLAM2's text format; else binary).
    #[arg(long)]
    out: PathBuf,
}

fn threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

fn describe(v: &Vocabulary) -> String {
    format!("k {}, L {}, {} nodes, {} words", v.k(), v.levels(), v.node_count(), v.word_count())
}

fn image_files(dirs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for dir in dirs {
        let entries = std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))?;
        let mut here: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.extension()
                    .and_then(|e| e.to_str())
                    .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
            })
            .collect();
        if here.is_empty() {
            bail!("{}: no PNG or JPEG images", dir.display());
        }
        here.sort();
        files.extend(here);
    }
    Ok(files)
}

pub(crate) fn run(args: &VocabArgs) -> Result<()> {
    match &args.command {
        VocabCommand::Train(a) => {
            let files = image_files(&a.images)?;
            let progress = Progress::new("reading images", files.len());
            let mut images = Vec::with_capacity(files.len());
            for (i, f) in files.iter().enumerate() {
                images.push(dataset_io::load_gray(f, None)?);
                progress.update(i + 1);
            }
            let orb = OrbParams { n_features: a.features, ..OrbParams::default() };
            let params = TrainParams { k: a.k, levels: a.levels, seed: a.seed, ..TrainParams::default() };
            let start = Instant::now();
            let v = vocabulary::train_on_images(&images, orb, params, threads())?;
            eprintln!(
                "trained on {} images in {:.1} s: {}",
                images.len(),
                start.elapsed().as_secs_f64(),
                describe(&v)
            );
            save(&v, &a.out)
        }
        VocabCommand::Convert(a) => {
            let start = Instant::now();
            let v = Vocabulary::load(&a.input)?;
            eprintln!(
                "read {} in {:.3} s: {}",
                a.input.display(),
                start.elapsed().as_secs_f64(),
                describe(&v)
            );
            save(&v, &a.out)
        }
        VocabCommand::Builtin(a) => {
            let start = Instant::now();
            let progress = Progress::new("rendering training frames", vocabulary::BUILTIN_TRAINING_FRAMES);
            let images = vocabulary::builtin_training_images(threads(), &|d| progress.update(d))?;
            let v = vocabulary::train_on_images(
                &images,
                OrbParams::default(),
                vocabulary::builtin_params(),
                threads(),
            )?;
            eprintln!("built in {:.1} s: {}", start.elapsed().as_secs_f64(), describe(&v));
            save(&v, &a.out)
        }
    }
}

fn save(v: &Vocabulary, out: &Path) -> Result<()> {
    let start = Instant::now();
    vocabulary::save(v, out)?;
    eprintln!("wrote {} in {:.3} s", out.display(), start.elapsed().as_secs_f64());
    Ok(())
}
