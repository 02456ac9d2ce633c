//! `slam extract`: ORB features of images, one text file per image.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use slam::dataset_io::{self, Settings};
use slam::gpu_kernels::graph::gpu_orb_graph;
use slam::gpu_kernels::{GpuContext, GpuOrbExtractor};
use slam::orb_features::{Features, GrayFrame, ImageView, OrbExtractor, OrbGraph, OrbParams};
use slam::vx_graph::{Executor, Pipeline, Profiler, Target};
use std::sync::Arc;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Backend {
    Cpu,
    Gpu,
}

/// The extractor a plain (graph-less) run uses.
enum Extractor {
    Cpu(Box<OrbExtractor>),
    /// Built for the size of the first image.
    Gpu(Box<GpuOrbExtractor>, Vec<Features>),
}

#[derive(Args, Debug)]
pub(crate) struct ExtractArgs {
    /// Images to process (8-bit gray or colour PNG).
    #[arg(required = true)]
    images: Vec<PathBuf>,
    /// Take the ORBextractor.* parameters from an ORB-SLAM2 settings file.
    #[arg(long)]
    settings: Option<PathBuf>,
    /// Features per image.
    #[arg(long)]
    features: Option<usize>,
    /// Scale factor between pyramid levels.
    #[arg(long)]
    scale: Option<f32>,
    /// Pyramid levels.
    #[arg(long)]
    levels: Option<usize>,
    /// FAST thresholds `INI,MIN`.
    #[arg(long, value_parser = parse_fast)]
    fast: Option<(u8, u8)>,
    /// Output folder for `<image stem>.txt` files.
    #[arg(long, default_value = ".")]
    out: PathBuf,
    /// Where extraction runs: `gpu` uses a Vulkan GPU and writes the same files as `cpu`.
    #[arg(long, value_enum, default_value = "cpu")]
    backend: Backend,
    /// Run the extraction as a dataflow graph on a worker pool (65 CPU nodes; with --backend gpu,
    /// two GPU nodes and one CPU selection per level).
    #[arg(long)]
    graph: bool,
    /// With --graph: images in flight at once.
    #[arg(long, default_value_t = 2, requires = "graph")]
    pipeline: usize,
    /// With --graph: worker threads (default: all cores).
    #[arg(long, requires = "graph")]
    threads: Option<usize>,
    /// With --graph: write the per-node timeline as a Chrome / Perfetto trace (JSON) here.
    #[arg(long, requires = "graph")]
    trace: Option<PathBuf>,
}

fn parse_fast(text: &str) -> Result<(u8, u8), String> {
    let (a, b) = text.split_once(',').ok_or("expected INI,MIN, e.g. 20,7")?;
    let parse = |s: &str| s.trim().parse::<u8>().map_err(|_| format!("`{s}` is not a threshold in 0..=255"));
    Ok((parse(a)?, parse(b)?))
}

fn params(args: &ExtractArgs) -> Result<OrbParams> {
    let mut p = OrbParams::default();
    if let Some(path) = &args.settings {
        let orb = Settings::read(path)?.orb;
        p = OrbParams {
            n_features: orb.n_features,
            scale_factor: orb.scale_factor as f32,
            n_levels: orb.n_levels,
            ini_th_fast: orb.ini_th_fast,
            min_th_fast: orb.min_th_fast,
        };
    }
    if let Some(n) = args.features {
        p.n_features = n;
    }
    if let Some(s) = args.scale {
        p.scale_factor = s;
    }
    if let Some(l) = args.levels {
        p.n_levels = l;
    }
    if let Some((ini, min)) = args.fast {
        p.ini_th_fast = ini;
        p.min_th_fast = min;
    }
    p.validate()?;
    Ok(p)
}

/// One line per keypoint: `x y octave angle_deg response descriptor_hex`.
pub(crate) fn features_text(features: &Features) -> String {
    let mut text = String::with_capacity(features.keypoints.len() * 110);
    for (kp, d) in features.keypoints.iter().zip(&features.descriptors) {
        let _ = write!(text, "{} {} {} {} {} ", kp.x, kp.y, kp.octave, kp.angle_deg, kp.response);
        for byte in d {
            let _ = write!(text, "{byte:02x}");
        }
        text.push('\n');
    }
    text
}

fn output_path(args: &ExtractArgs, image: &std::path::Path) -> Result<PathBuf> {
    let Some(stem) = image.file_stem() else { bail!("{}: not a file name", image.display()) };
    Ok(args.out.join(format!("{}.txt", stem.to_string_lossy())))
}

fn run_graph(args: &ExtractArgs, params: OrbParams) -> Result<()> {
    let load = |path: &PathBuf| -> Result<GrayFrame> {
        let image = dataset_io::load_gray(path, None)?;
        Ok(GrayFrame {
            width: image.width() as usize,
            height: image.height() as usize,
            data: image.into_raw(),
        })
    };
    let first = load(&args.images[0])?;
    let (width, height) = (first.width, first.height);
    let threads = args.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let profiler = Arc::new(Profiler::new(args.trace.is_some()));
    let (mut pipeline, nodes): (Pipeline<GrayFrame, Features>, usize) = match args.backend {
        Backend::Cpu => {
            let slam::orb_features::graph::BuiltOrbGraph { graph, input, output, .. } =
                OrbGraph::new(params, width, height)?.build(Target::Cpu)?;
            let executor = Executor::new(threads, false, Arc::clone(&profiler))?;
            let nodes = graph.node_count();
            let pipeline = Pipeline::new(
                graph,
                executor,
                args.pipeline,
                move |instance, frame| {
                    *instance.write(input).ok_or("graph input")? = frame;
                    Ok(())
                },
                move |instance| Ok(instance.read(output).ok_or("graph output")?.clone()),
            );
            (pipeline, nodes)
        }
        Backend::Gpu => {
            let ctx = GpuContext::new().context("--backend gpu")?;
            println!("GPU: {}", ctx.name());
            let built = gpu_orb_graph(&ctx, params, (width, height), 1, false, Some(Arc::clone(&profiler)))
                .with_context(|| format!("{}", args.images[0].display()))?;
            let (input, output) = (built.inputs[0], built.output);
            let executor = Executor::new(threads, true, Arc::clone(&profiler))?;
            let nodes = built.graph.node_count();
            let pipeline = Pipeline::new(
                built.graph,
                executor,
                args.pipeline,
                move |instance, frame| {
                    *instance.write(input).ok_or("graph input")? = frame;
                    Ok(())
                },
                move |instance| {
                    Ok(instance.read(output).ok_or("graph output")?.first().cloned().unwrap_or_default())
                },
            );
            (pipeline, nodes)
        }
    };
    let start = Instant::now();
    let mut written = 0;
    let write = |features: Features, path: &PathBuf| -> Result<()> {
        let out = output_path(args, path)?;
        dataset_io::write_atomically(&out, features_text(&features).as_bytes())?;
        println!("{}: {} keypoints -> {}", path.display(), features.keypoints.len(), out.display());
        Ok(())
    };
    let mut frames = vec![first];
    for (i, path) in args.images.iter().enumerate() {
        let frame = if i == 0 { frames.remove(0) } else { load(path)? };
        if (frame.width, frame.height) != (width, height) {
            bail!(
                "{}: {}×{}, but the graph was built for {width}×{height} (the first image)",
                path.display(),
                frame.width,
                frame.height
            );
        }
        pipeline.enqueue(frame);
        while pipeline.in_flight() > args.pipeline {
            let Some(result) = pipeline.dequeue() else { break };
            write(result?, &args.images[written])?;
            written += 1;
        }
    }
    while let Some(result) = pipeline.dequeue() {
        write(result?, &args.images[written])?;
        written += 1;
    }
    let elapsed = start.elapsed().as_secs_f64();
    println!(
        "{written} images through the graph ({nodes} nodes, {threads} threads, {} in flight) in {:.1} ms: {:.1} images/s",
        args.pipeline,
        elapsed * 1e3,
        written as f64 / elapsed.max(1e-9)
    );
    if let Some(path) = &args.trace {
        dataset_io::write_atomically(path, profiler.to_chrome_trace().as_bytes())?;
        println!("trace -> {} (open in ui.perfetto.dev or chrome://tracing)", path.display());
    }
    Ok(())
}

pub(crate) fn run(args: &ExtractArgs) -> Result<()> {
    let params = params(args)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    if args.graph {
        return run_graph(args, params);
    }
    let mut extractor = None;
    let mut features = Features::default();
    let mut times_ms = Vec::with_capacity(args.images.len());
    for path in &args.images {
        let image = dataset_io::load_gray(path, None)?;
        let (w, h) = (image.width() as usize, image.height() as usize);
        let view = ImageView::packed(image.as_raw(), w, h)?;
        let extractor = match &mut extractor {
            Some(e) => e,
            None => extractor.insert(match args.backend {
                Backend::Cpu => Extractor::Cpu(Box::new(OrbExtractor::new(params)?)),
                Backend::Gpu => {
                    let ctx = GpuContext::new().context("--backend gpu")?;
                    println!("GPU: {}", ctx.name());
                    let gpu = GpuOrbExtractor::new(&ctx, params, w, h, 1)
                        .with_context(|| format!("{}", path.display()))?;
                    Extractor::Gpu(Box::new(gpu), Vec::new())
                }
            }),
        };
        let start = Instant::now();
        match extractor {
            Extractor::Cpu(cpu) => {
                cpu.extract(view, &mut features).with_context(|| format!("{}", path.display()))?
            }
            Extractor::Gpu(gpu, out) => {
                gpu.extract(&[view], out).with_context(|| {
                    format!("{} (the GPU extractor takes images of the first one's size)", path.display())
                })?;
                features = std::mem::take(&mut out[0]);
            }
        }
        times_ms.push(start.elapsed().as_secs_f64() * 1e3);
        let out = output_path(args, path)?;
        dataset_io::write_atomically(&out, features_text(&features).as_bytes())?;
        println!("{}: {} keypoints -> {}", path.display(), features.keypoints.len(), out.display());
    }
    times_ms.sort_by(f64::total_cmp);
    let median = times_ms[times_ms.len() / 2];
    println!(
        "{} images, median {median:.2} ms per image ({}, {} features, {} levels)",
        times_ms.len(),
        match args.backend {
            Backend::Cpu => "single thread",
            Backend::Gpu => "GPU, one image at a time",
        },
        params.n_features,
        params.n_levels
    );
    Ok(())
}
